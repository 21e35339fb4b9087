"""rac_core imports in one direction: each layer imports only the layers below it, and no modules
import each other in a loop.

The graph is read from the source (``ast``), so imports deferred into functions count as much as
module-level ones: a deferred import hides a loop from Python, not from this test. Built-in
plugins are loaded by module name (:data:`rac_core.plugins.BUILTIN_PLUGINS`), like entry points,
and are therefore no import of the plugin host.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import rac_core

ROOT = Path(rac_core.__file__).parent

# Bottom to top. A module belongs to the first layer with a prefix of its name.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("utilities", ("rac_core.io", "rac_core.locks", "rac_core.threads", "rac_core.images", "rac_core.yaml_files", "rac_core.validation",
                   "rac_core.stats", "rac_core.resume", "rac_core.progress")),
    ("geometry", ("rac_core.camera", "rac_core.calibration")),
    ("protocols", ("rac_core.protocols", "rac_core.registry", "rac_core.hookspecs", "rac_core.occlusion", "rac_core.planning",
                   "rac_core.world_memory")),
    ("robots and data", ("rac_core.robot", "rac_core.data")),
    ("plugin host and config", ("rac_core.plugins", "rac_core.config")),
    ("simulation", ("rac_core.sim",)),
    ("world models and control", ("rac_core.world_models", "rac_core.control")),
    ("build", ("rac_core.build",)),
    ("training, evaluation, hardware, contracts", ("rac_core.training", "rac_core.eval", "rac_core.hardware", "rac_core.testing")),
    ("experiments", ("rac_core.experiments",)),
    ("entry points", ("rac_core.gym", "rac_core.cli", "rac_core")),
]


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _owner(name: str) -> str | None:
    """The rac_core module that ``import name`` loads (a package for its submodules' names)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str) -> dict[str, int]:
    """rac_core modules that ``module`` imports anywhere in its source -> first line."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: dict[str, int] = {}
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            # ``from pkg import sub`` imports the submodule; ``from pkg import name`` the package
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
        else:
            continue
        for name in names:
            target = _owner(name)
            if target is not None and target != module:
                found.setdefault(target, node.lineno)
    return found


GRAPH = {module: _imports(module) for module in MODULES}


def _layer(module: str) -> int:
    for index, (_, prefixes) in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return index
    raise AssertionError(f"{module} is in no layer of tests/test_layering.py: add it to LAYERS")


def test_every_module_has_a_layer() -> None:
    for module in MODULES:
        _layer(module)


def test_imports_point_down() -> None:
    upward = [
        f"{MODULES[m].relative_to(ROOT.parent)}:{line} imports {t} "
        f"(layer {LAYERS[_layer(m)][0]!r} must not import layer {LAYERS[_layer(t)][0]!r})"
        for m, targets in GRAPH.items()
        for t, line in targets.items()
        if _layer(t) > _layer(m)
    ]
    assert not upward, "imports against the layering:\n" + "\n".join(upward)


def test_no_import_cycles() -> None:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = [stack.pop()]
            while component[-1] != v:
                component.append(stack.pop())
            if len(component) > 1:
                cycles.append(sorted(component))

    for module in GRAPH:
        if module not in index:
            visit(module)
    assert not cycles, "modules that import each other in a loop: " + "; ".join(" <-> ".join(c) for c in cycles)


@pytest.mark.parametrize("source, expected", [("from rac_core import protocols", "rac_core.protocols"), ("from rac_core.sim import env", "rac_core.sim.env")])
def test_the_reader_sees_deferred_imports(source: str, expected: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An import inside a function is an edge, so the two tests above cannot miss a hidden loop."""
    module = "rac_core.testing.contract"
    path = tmp_path / "deferred.py"
    path.write_text(f"def later():\n    {source}\n")
    monkeypatch.setitem(MODULES, module, path)
    assert expected in _imports(module)


def test_a_long_module_says_why_it_is_one() -> None:
    """Over 400 lines, a module's docstring gives the reason it is not split (``Why one module:``)."""
    long = [
        f"{path.relative_to(ROOT.parent)} ({lines} lines)"
        for path in MODULES.values()
        if (lines := len(path.read_text().splitlines())) > 400 and "Why one module:" not in (ast.get_docstring(ast.parse(path.read_text())) or "")
    ]
    assert not long, "modules over 400 lines without 'Why one module:' in their docstring: " + ", ".join(long)

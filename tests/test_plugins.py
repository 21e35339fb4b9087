"""Plugin discovery through real entry points: pip-installed throwaway distributions."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rac_core.build import build_component
from rac_core.plugins import PluginHost, get_host, reset
from rac_core.registry import BuildContext

REPO = Path(__file__).resolve().parents[1]
TEMPLATE = REPO / "plugins" / "_template"


def pip(*args: str) -> None:
    subprocess.run(
        [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q", *args],
        check=True,
        capture_output=True,
    )


def rac(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    import os

    return subprocess.run(
        [sys.executable, "-c", "from rac_core.cli import app; app()", *args],
        capture_output=True,
        text=True,
        env={**os.environ, "COLUMNS": "200", **(env or {})},
    )


def make_dist(root: Path, name: str, modules: dict[str, str], entry_points: dict[str, str]) -> Path:
    """A minimal setuptools distribution with the given modules and ``rac`` entry points."""
    root.mkdir(parents=True)
    eps = "\n".join(f'{k} = "{v}"' for k, v in entry_points.items())
    (root / "pyproject.toml").write_text(
        textwrap.dedent(
            f"""
            [build-system]
            requires = ["setuptools>=61"]
            build-backend = "setuptools.build_meta"
            [project]
            name = "{name}"
            version = "9.8.7"
            [project.entry-points.rac]
            """
        )
        + eps
        + f"\n[tool.setuptools]\npy-modules = {sorted(modules)!r}\n"
    )
    for module, source in modules.items():
        (root / f"{module}.py").write_text(textwrap.dedent(source))
    return root


@pytest.fixture()
def installed(tmp_path: Path):
    """Install distributions for one test; uninstall them afterwards, whatever happens."""
    names: list[str] = []

    def install(path: Path, dist: str) -> None:
        pip("install", "--no-deps", "--no-build-isolation", str(path))
        names.append(dist)
        reset()

    yield install
    for dist in names:
        subprocess.run([sys.executable, "-m", "pip", "uninstall", "-y", "-q", dist], capture_output=True)
    reset()


def test_template_plugin_installs_lists_builds_and_uninstalls(tmp_path: Path, installed) -> None:
    copy = tmp_path / "template"
    shutil.copytree(TEMPLATE, copy, ignore=shutil.ignore_patterns("*.egg-info", "__pycache__", "build"))
    installed(copy, "rac-cost-example")

    listing = rac("plugins")
    assert listing.returncode == 0, listing.stderr
    assert "example_l1" in listing.stdout and "rac-cost-example" in listing.stdout

    host = PluginHost().load()
    config = host.registry.get("cost", "example_l1").config_model.model_validate({"kind": "example_l1"})
    cost = build_component("cost", config, BuildContext(), host.registry)
    assert callable(cost)

    contract = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(copy / "tests")], capture_output=True, text=True)
    assert contract.returncode == 0, "the template must pass its contract suite:\n" + contract.stdout[-2000:]

    subprocess.run([sys.executable, "-m", "pip", "uninstall", "-y", "-q", "rac-cost-example"], check=True)
    reset()
    assert "example_l1" not in rac("plugins").stdout
    assert "example_l1" not in PluginHost().load().registry.names("cost")


BROKEN_ON_IMPORT = """
raise RuntimeError("this plugin is broken on purpose")
"""

BROKEN_IN_HOOK = """
import rac_core

@rac_core.hookimpl
def rac_register_costs(register):
    register("half_registered", rac_core.ComponentConfig, lambda c, ctx: None, description="x")
    raise ValueError("registration blew up")
"""

GOOD = """
import rac_core

class Cfg(rac_core.ComponentConfig):
    kind: str = "zero"

@rac_core.hookimpl
def rac_register_costs(register):
    register("zero", Cfg, lambda c, ctx: (lambda prediction, goal: 0.0), description="always zero")
"""

DUPLICATE = """
import rac_core

@rac_core.hookimpl
def rac_register_world_models(register):
    register("static", rac_core.ComponentConfig, lambda c, ctx: None, description="clash with the built-in")
"""


def test_broken_plugins_are_reported_and_skipped(tmp_path: Path, installed) -> None:
    dist = make_dist(
        tmp_path / "dist",
        "rac-test-plugins",
        {"rt_broken": BROKEN_ON_IMPORT, "rt_hook": BROKEN_IN_HOOK, "rt_good": GOOD, "rt_dup": DUPLICATE},
        {"rt_broken": "rt_broken", "rt_hook": "rt_hook", "rt_good": "rt_good", "rt_dup": "rt_dup"},
    )
    installed(dist, "rac-test-plugins")
    host = PluginHost().load()
    by_name = {p.name: p for p in host.plugins}

    assert by_name["rt_broken"].status == "failed"
    assert "broken on purpose" in by_name["rt_broken"].error
    assert by_name["rt_broken"].distribution == "rac-test-plugins" and by_name["rt_broken"].version == "9.8.7"
    assert by_name["rt_hook"].status == "failed" and "registration blew up" in by_name["rt_hook"].error
    assert "half_registered" not in host.registry.names("cost"), "a failed plugin's kinds must be withdrawn"
    assert by_name["rt_dup"].status == "failed" and "already registered" in by_name["rt_dup"].error
    assert host.registry.get("world_model", "static").plugin == "builtins"
    assert by_name["rt_good"].status == "loaded" and "zero" in host.registry.names("cost")

    listing = rac("plugins")
    assert listing.returncode == 0
    assert "failed" in listing.stdout and "broken on purpose" in listing.stdout and "zero" in listing.stdout


def test_disable_and_only_select_plugins(tmp_path: Path, installed) -> None:
    dist = make_dist(tmp_path / "dist", "rac-test-select", {"rt_good": GOOD}, {"rt_good": "rt_good"})
    installed(dist, "rac-test-select")

    disabled = PluginHost(disabled={"rt_good"}).load()
    assert "zero" not in disabled.registry.names("cost")
    assert {p.name: p.status for p in disabled.plugins}["rt_good"] == "disabled"

    only = PluginHost(only={"rt_good"}).load()
    assert only.registry.names("cost") == ["zero"]
    assert "static" in only.registry.names("world_model"), "built-ins load unless disabled explicitly"
    assert all(p.status == "disabled" for p in only.plugins if p.name not in ("rt_good", "builtins"))

    out = rac("plugins", env={"RAC_DISABLE_PLUGINS": "rt_good,builtins"}).stdout
    assert "zero" not in out and "static" not in out and "disabled" in out


def test_loading_is_lazy_and_idempotent() -> None:
    reset()
    host = get_host()
    count = len(host.registry)
    assert get_host() is host
    host.load()
    assert len(host.registry) == count
    assert [p.name for p in host.plugins].count("builtins") == 1

"""Docs stay true: every hook has a heading with its exact signature, every CLI command is documented."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

from rac_core import hookspecs

DOCS = Path(__file__).resolve().parents[1] / "docs"


def hook_signature(fn) -> str:
    annotations = fn.__annotations__
    params = ", ".join(f"{name}: {annotations[name]}" for name in inspect.signature(fn).parameters)
    return f"{fn.__name__}({params}) -> {annotations['return']}"


HOOKS = [fn for name, fn in vars(hookspecs).items() if name.startswith("rac_") and callable(fn)]


def test_there_are_hooks() -> None:
    assert len(HOOKS) == 5


@pytest.mark.parametrize("hook", HOOKS, ids=lambda fn: fn.__name__)
def test_hook_documented_with_exact_signature(hook) -> None:
    text = (DOCS / "plugins.md").read_text()
    headings = re.findall(r"^#+ `(.+)`$", text, flags=re.M)
    assert hook_signature(hook) in headings, f"docs/plugins.md needs a heading: ### `{hook_signature(hook)}`"


@pytest.mark.parametrize("hook", HOOKS, ids=lambda fn: fn.__name__)
def test_hook_has_docstring(hook) -> None:
    assert hook.__doc__ and ":param register:" in hook.__doc__


def test_cli_commands_documented() -> None:
    import typer.main

    from rac_core.cli import app

    text = (DOCS / "cli.md").read_text()
    click_app = typer.main.get_command(app)

    def commands(group, prefix):
        for name, command in group.commands.items():
            if hasattr(command, "commands"):
                yield from commands(command, f"{prefix}{name} ")
            else:
                yield f"{prefix}{name}"

    missing = [c for c in commands(click_app, "rac ") if f"## `{c}" not in text]
    assert not missing, f"docs/cli.md lacks a '## `...`' heading for: {missing}"


@pytest.mark.parametrize("model", ["ControllerConfig", "CameraConfig", "ActionSpaceConfig"])
def test_config_fields_documented(model: str) -> None:
    from rac_core import config

    text = (DOCS / "config.md").read_text()
    section = text.split(f"(`{model}`)", 1)
    assert len(section) == 2, f"docs/config.md needs a section titled with (`{model}`)"
    table = section[1].split("\n## ", 1)[0]
    missing = [f for f in getattr(config, model).model_fields if f"| `{f}` |" not in table]
    assert not missing, f"docs/config.md {model} table lacks: {missing}"

"""Plugin discovery through real entry points: pip-installed throwaway distributions."""

from __future__ import annotations

import importlib
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from rac_core.build import build_component
from rac_core.config import ConfigError, load_config
from rac_core.plugins import PluginHost, PluginSelectionWarning, get_host, reset
from rac_core.registry import BuildContext, KindConflictError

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


@pytest.fixture()
def site(tmp_path: Path):
    """Install distributions into a private folder put on ``sys.path``, never into the shared environment.

    Plugins that exit, clash with real kinds or send signals must not reach other processes using the
    environment while a test runs. ``install(*dist_folders)`` returns the ``env`` for subprocesses.
    """
    target = tmp_path / "site"
    modules = set(sys.modules)

    def install(*paths: Path) -> dict[str, str]:
        pip("install", "--no-deps", "--no-build-isolation", "--target", str(target), *map(str, paths))
        if str(target) not in sys.path:
            sys.path.insert(0, str(target))
        importlib.invalidate_caches()
        reset()
        return {"PYTHONPATH": os.pathsep.join(filter(None, [str(target), os.environ.get("PYTHONPATH")]))}

    yield install
    if str(target) in sys.path:
        sys.path.remove(str(target))
    for name in set(sys.modules) - modules:
        if str(getattr(sys.modules[name], "__file__", None) or "").startswith(str(target)):
            del sys.modules[name]
    importlib.invalidate_caches()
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


def test_broken_plugins_are_reported_and_skipped(tmp_path: Path, site) -> None:
    dist = make_dist(
        tmp_path / "dist",
        "rac-test-plugins",
        {"rt_broken": BROKEN_ON_IMPORT, "rt_hook": BROKEN_IN_HOOK, "rt_good": GOOD, "rt_dup": DUPLICATE},
        {"rt_broken": "rt_broken", "rt_hook": "rt_hook", "rt_good": "rt_good", "rt_dup": "rt_dup"},
    )
    env = site(dist)
    host = PluginHost().load()
    by_name = {p.name: p for p in host.plugins}

    assert by_name["rt_broken"].status == "failed"
    assert "broken on purpose" in by_name["rt_broken"].error
    assert by_name["rt_broken"].distribution == "rac-test-plugins" and by_name["rt_broken"].version == "9.8.7"
    assert by_name["rt_hook"].status == "failed" and "registration blew up" in by_name["rt_hook"].error
    assert "half_registered" not in host.registry.names("cost"), "a failed plugin's kinds must be withdrawn"
    # A kind registered twice is used from neither side, built-ins included; the rest of both stays usable.
    assert by_name["rt_dup"].status == "conflicted" and by_name["builtins.static"].status == "conflicted"
    assert by_name["rt_dup"].conflicts == [("world_model", "static")] == by_name["builtins.static"].conflicts
    assert by_name["builtins.simulator"].status == "loaded", "only the built-in that clashes is affected"
    assert "static" not in host.registry.names("world_model") and "simulator" in host.registry.names("world_model")
    clash = (
        r"world model kind 'static' is registered by plugin 'builtins.static' \(distribution rac-core\) "
        r"and plugin 'rt_dup' \(distribution rac-test-plugins\)"
    )
    with pytest.raises(KindConflictError, match=clash):
        host.registry.get("world_model", "static")
    assert "rac-test-plugins" in by_name["builtins.static"].error and "rac-core" in by_name["rt_dup"].error
    assert by_name["rt_good"].status == "loaded" and "zero" in host.registry.names("cost")

    listing = rac("plugins", env=env)
    assert listing.returncode == 0, listing.stderr
    assert "failed" in listing.stdout and "broken on purpose" in listing.stdout and "zero" in listing.stdout
    assert "conflicted" in listing.stdout


def test_disable_and_only_select_plugins(tmp_path: Path, installed) -> None:
    dist = make_dist(tmp_path / "dist", "rac-test-select", {"rt_good": GOOD}, {"rt_good": "rt_good"})
    installed(dist, "rac-test-select")

    disabled = PluginHost(disabled={"rt_good"}).load()
    assert "zero" not in disabled.registry.names("cost")
    assert {p.name: p.status for p in disabled.plugins}["rt_good"] == "disabled"

    only = PluginHost(only={"rt_good"}).load()
    assert only.registry.names("cost") == ["zero"]
    assert "static" in only.registry.names("world_model"), "built-ins load unless disabled explicitly"
    assert all(p.status == "disabled" for p in only.plugins if p.name != "rt_good" and not p.name.startswith("builtins."))

    out = rac("plugins", env={"RAC_DISABLE_PLUGINS": "rt_good,builtins"}).stdout
    assert "zero" not in out and "nothing but the robot moves" not in out and "disabled" in out  # the static kind's description

    one_builtin = PluginHost(disabled={"builtins.simulator"}).load()
    assert "simulator" not in one_builtin.registry.names("world_model") and "static" in one_builtin.registry.names("world_model")
    assert {p.name: p.status for p in one_builtin.plugins}["builtins.simulator"] == "disabled"


def test_loading_is_lazy_and_idempotent() -> None:
    reset()
    host = get_host()
    count = len(host.registry)
    assert get_host() is host
    host.load()
    assert len(host.registry) == count
    assert [p.name for p in host.plugins].count("builtins.learned") == 1


EXITS_ON_IMPORT = """
import sys
sys.exit(3)
"""

INTERRUPTS_ON_IMPORT = """
raise KeyboardInterrupt  # raised by the plugin itself: no Ctrl-C was pressed
"""

GENERATOR_EXIT_IN_HOOK = """
import rac_core

@rac_core.hookimpl
def rac_register_planners(register):
    raise GeneratorExit
"""

CUSTOM_BASE_EXCEPTION_IN_HOOK = """
import rac_core

class Abort(BaseException):
    pass

@rac_core.hookimpl
def rac_register_costs(register):
    register("aborted_half_way", rac_core.ComponentConfig, lambda c, ctx: None, description="x")
    raise Abort("stop everything")
"""

# As a program run from a terminal: Ctrl-C interrupts even when the tests run as a background job,
# which starts its children with SIGINT ignored.
CTRL_C_ABLE = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "

PRESSES_CTRL_C_ON_IMPORT = """
import os, signal, time
os.kill(os.getpid(), signal.SIGINT)  # what the terminal does when the user presses Ctrl-C
time.sleep(30)
"""


def test_plugins_raising_base_exceptions_are_reported_and_skipped(tmp_path: Path, site) -> None:
    modules = {
        "rt_exit": EXITS_ON_IMPORT,
        "rt_kbint": INTERRUPTS_ON_IMPORT,
        "rt_genexit": GENERATOR_EXIT_IN_HOOK,
        "rt_abort": CUSTOM_BASE_EXCEPTION_IN_HOOK,
        "rt_good": GOOD,
    }
    env = site(make_dist(tmp_path / "dist", "rac-test-base-exceptions", modules, {m: m for m in modules}))
    host = PluginHost().load()
    by_name = {p.name: p for p in host.plugins}

    assert (by_name["rt_exit"].status, by_name["rt_exit"].error) == ("failed", "SystemExit: 3")
    assert by_name["rt_kbint"].status == "failed" and by_name["rt_kbint"].error.startswith("KeyboardInterrupt")
    assert by_name["rt_genexit"].status == "failed" and by_name["rt_genexit"].error.startswith("GeneratorExit")
    assert (by_name["rt_abort"].status, by_name["rt_abort"].error) == ("failed", "Abort: stop everything")
    assert "aborted_half_way" not in host.registry.names("cost"), "a failed plugin's kinds must be withdrawn"
    assert "sys.exit(3)" in by_name["rt_exit"].details
    assert by_name["rt_good"].status == "loaded" and "zero" in host.registry.names("cost")

    listing = rac("plugins", env=env)
    assert listing.returncode == 0, listing.stderr
    assert "SystemExit" in listing.stdout and "rt_exit" in listing.stdout and "zero" in listing.stdout
    valid = rac("config", "validate", str(REPO / "configs" / "push_franka.yaml"), env=env)
    assert valid.returncode == 0 and "valid" in valid.stdout, valid.stdout + valid.stderr


def test_ctrl_c_while_plugins_load_still_stops(tmp_path: Path, site) -> None:
    dist = make_dist(tmp_path / "dist", "rac-test-ctrl-c", {"rt_ctrl_c": PRESSES_CTRL_C_ON_IMPORT}, {"rt_ctrl_c": "rt_ctrl_c"})
    env = site(dist)
    started = time.monotonic()
    run = subprocess.run(
        [sys.executable, "-c", CTRL_C_ABLE + "from rac_core.plugins import get_host; get_host(); print('carried on')"],
        capture_output=True, text=True, env={**os.environ, **env}, timeout=60,
    )
    assert time.monotonic() - started < 25, "Ctrl-C must interrupt the plugin's import, not wait for it"
    assert run.returncode != 0 and "carried on" not in run.stdout
    assert run.stderr.rstrip().endswith("KeyboardInterrupt"), run.stderr[-2000:]


DUPLICATE_FRANKA = """
import rac_core

class Cfg(rac_core.ComponentConfig):
    kind: str = "franka"

@rac_core.hookimpl
def rac_register_robots(register):
    register("franka", Cfg, lambda c, ctx: None, description="takes over the Franka")

@rac_core.hookimpl
def rac_register_costs(register):
    register("aaa_zero", rac_core.ComponentConfig, lambda c, ctx: (lambda prediction, goal: 0.0), description="zero")
"""


def test_a_duplicate_kind_is_an_error_naming_both_distributions(tmp_path: Path, site) -> None:
    # "aaa_dup" sorts before "franka", so it loads first: the order must not decide who owns the kind.
    env = site(make_dist(tmp_path / "dist", "aaa-dup", {"aaa_dup": DUPLICATE_FRANKA}, {"aaa_dup": "aaa_dup"}))
    config = REPO / "configs" / "push_franka.yaml"
    host = PluginHost().load()
    by_name = {p.name: p for p in host.plugins}

    assert "franka" not in host.registry.names("robot") and "so101" in host.registry.names("robot")
    assert by_name["aaa_dup"].status == by_name["franka"].status == "conflicted"
    assert by_name["aaa_dup"].kinds == [("cost", "aaa_zero")] and "aaa_zero" in host.registry.names("cost")
    with pytest.raises(ConfigError) as invalid:
        load_config(config, host.registry)
    message = str(invalid.value)
    assert (
        "robot.kind: robot kind 'franka' is registered by plugin 'aaa_dup' (distribution aaa-dup) "
        "and plugin 'franka' (distribution rac-robot-franka)"
    ) in message
    assert "none of them is used" in message and "RAC_DISABLE_PLUGINS=aaa_dup" in message and "pip uninstall aaa-dup" in message
    with pytest.raises(KindConflictError, match="rac-robot-franka"):
        franka = host.registry.conflict("robot", "franka").registrations[0].config_model()
        build_component("robot", franka, BuildContext(), host.registry)

    resolved = PluginHost(disabled={"aaa_dup"}).load()
    assert load_config(config, resolved.registry).robot.kind == "franka"
    assert resolved.registry.get("robot", "franka").distribution == "rac-robot-franka"

    validate = rac("config", "validate", str(config), env=env)
    assert validate.returncode == 1
    assert "aaa-dup" in validate.stdout + validate.stderr and "rac-robot-franka" in validate.stdout + validate.stderr
    listing = rac("plugins", env=env)
    assert listing.returncode == 0 and "conflicted" in listing.stdout and "aaa_dup" in listing.stdout


def test_misspelled_plugin_names_in_the_selection_warn(monkeypatch: pytest.MonkeyPatch) -> None:
    typo = r"only names a plugin that is not installed: 'frankaa' \(did you mean 'franka'\?\); installed plugins: builtins, builtins.cyclegan, builtins.ensemble, builtins.learned, .*franka"
    with pytest.warns(PluginSelectionWarning, match=typo):
        host = PluginHost(only={"frankaa", "so101"}).load()
    assert host.notices and "frankaa" in host.notices[0]
    assert "so101" in host.registry.names("robot") and "franka" not in host.registry.names("robot")
    with pytest.warns(PluginSelectionWarning, match="disabled names plugins that are not installed: 'nope', 'zzz'"):
        PluginHost(disabled={"zzz", "nope"}).load()

    monkeypatch.setenv("RAC_DISABLE_PLUGINS", "frnaka")
    with pytest.warns(PluginSelectionWarning, match=r"^RAC_DISABLE_PLUGINS names a plugin that is not installed: 'frnaka'"):
        assert "franka" in PluginHost.from_env().load().registry.names("robot")

    listing = rac("plugins", env={"RAC_PLUGINS": "so101,frnaka"})
    assert listing.returncode == 0, listing.stderr
    warning = "warning: RAC_PLUGINS names a plugin that is not installed: 'frnaka' (did you mean 'franka'?)"
    assert warning in listing.stderr


SHORT_PUSH = """
import rac_core
from rac_core.sim.tasks import PushTask, PushTaskConfig

class ShortPushConfig(PushTaskConfig):
    kind: str = "push_short"
    steps: int = 2

class ShortPush(PushTask):
    name = "push_short"

@rac_core.hookimpl
def rac_register_tasks(register):
    register("push_short", ShortPushConfig, lambda config, context: ShortPush(config), description="a two-action push")
"""


def test_a_task_plugin_runs_in_rac_control(tmp_path: Path, site) -> None:
    """A new task is a plugin: listed by `rac plugins`, run by `rac control --task`, named in its episodes."""
    import json

    import yaml

    env = site(make_dist(tmp_path / "dist", "rac-test-task", {"rt_task": SHORT_PUSH}, {"rt_task": "rt_task"}))
    listing = rac("plugins", env=env)
    assert listing.returncode == 0 and "push_short" in listing.stdout and "a two-action push" in listing.stdout
    config = yaml.safe_load((REPO / "configs" / "push_franka.yaml").read_text())
    config["planner"] = {"kind": "cem", "samples": 4, "elites": 2, "iterations": 1, "horizon": 2}
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(config))
    out = tmp_path / "episodes"
    run = rac("control", "--config", str(tmp_path / "tiny.yaml"), "--task", "push_short", "--episodes", "1", "--no-gifs", "--out", str(out), env=env)
    assert run.returncode == 0, run.stdout + run.stderr
    episode = json.loads((out / "episode-00000.json").read_text())
    assert episode["task"] == "push_short" and len(episode["actions"]) == 2


def test_a_built_in_that_fails_to_import_is_reported_and_skipped(monkeypatch: pytest.MonkeyPatch) -> None:
    """Built-ins load through the same guard as entry points: one broken built-in costs only its own kinds."""
    from rac_core import plugins

    monkeypatch.setitem(plugins.BUILTIN_PLUGINS, "builtins.broken", "rac_core.no_such_module")
    host = PluginHost().load()
    by_name = {p.name: p for p in host.plugins}
    assert by_name["builtins.broken"].status == "failed" and "no_such_module" in by_name["builtins.broken"].error
    assert {"static", "simulator", "ra"} <= set(host.registry.names("world_model"))
    assert host.registry.names("task") == ["pick_place", "push", "push_other_agent"]

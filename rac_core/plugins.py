"""Plugin manager: loads entry points once, isolates broken plugins, fills the registry.

Environment variables:
    RAC_DISABLE_PLUGINS: comma-separated plugin names never to load: entry points, built-ins
        (``builtins.simulator``, ...) or ``builtins`` for every built-in.
    RAC_PLUGINS: comma-separated plugin names to load exclusively (debugging); built-ins still load
        unless disabled.
    A name in either that no installed plugin has is reported with a :class:`PluginSelectionWarning`
    (and kept in :attr:`PluginHost.notices`).

Built-in plugins (:data:`BUILTIN_PLUGINS`) are modules of rac-core that implement the same hooks as
any plugin. The host loads them by module name, as it loads entry points, so it imports none of
them itself and a built-in that fails to import is reported and skipped like any other plugin.

A plugin that fails to import, fails pluggy's signature validation, or raises while registering is
recorded with its error and skipped; everything it had registered is withdrawn, others keep working.
That holds for any exception, ``SystemExit`` and other ``BaseException`` subclasses included; only a
``KeyboardInterrupt`` from a real Ctrl-C (SIGINT) goes through.

A kind name that two plugins register (built-ins included) is used from neither: the kind is
conflicted, configs naming it fail with a message naming both plugins and their distributions, both
plugins show ``conflicted`` in ``rac plugins``, and their other kinds stay usable.
"""

from __future__ import annotations

import difflib
import importlib
import os
import signal
import threading
import traceback
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from importlib import metadata
from typing import Any, Callable, Literal

import pluggy

from rac_core import hookspecs
from rac_core.registry import (
    BUILTINS,
    BuildContext,
    Component,
    ComponentConfig,
    KindConflict,
    Registration,
    Registry,
    RegistryError,
    is_builtin,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "PluginInfo",
    "PluginHost",
    "PluginSelectionWarning",
    "get_host",
    "get_registry",
    "reset",
]

ENTRY_POINT_GROUP = "rac"
# plugin name -> module: rac-core's own kinds, loaded before the entry points.
BUILTIN_PLUGINS: dict[str, str] = {
    f"{BUILTINS}.static": "rac_core.world_models.static",
    f"{BUILTINS}.simulator": "rac_core.world_models.simulator",
    f"{BUILTINS}.learned": "rac_core.world_models.learned",
    f"{BUILTINS}.cyclegan": "rac_core.world_models.cyclegan.kind",
    f"{BUILTINS}.ensemble": "rac_core.world_models.ensemble",
    f"{BUILTINS}.tasks": "rac_core.sim.tasks",
}

_HOOKS: dict[Component, str] = {
    "robot": "rac_register_robots",
    "world_model": "rac_register_world_models",
    "cost": "rac_register_costs",
    "planner": "rac_register_planners",
    "task": "rac_register_tasks",
}

Status = Literal["loaded", "failed", "disabled", "conflicted"]


class PluginSelectionWarning(UserWarning):
    """``RAC_PLUGINS`` or ``RAC_DISABLE_PLUGINS`` names a plugin that is not installed (likely a typo)."""


@dataclass
class PluginInfo:
    """What ``rac plugins`` reports about one plugin.

    Attributes:
        name: entry point name (or ``builtins.<name>``, see :data:`BUILTIN_PLUGINS`).
        distribution: the pip distribution that provides it.
        version: that distribution's version.
        status: ``loaded``; ``failed`` (import or registration raised: nothing of it is used);
            ``disabled``; or ``conflicted`` (loaded, but another plugin registers some of the same
            kinds, so those are used from neither; its other kinds work).
        error: one line for a failed or conflicted plugin.
        details: full traceback for a failed plugin.
        kinds: (component, kind name) pairs it registered that are usable.
        conflicts: (component, kind name) pairs it registered that another plugin registers too.
    """

    name: str
    distribution: str
    version: str
    status: Status = "loaded"
    error: str | None = None
    details: str | None = None
    kinds: list[tuple[Component, str]] = field(default_factory=list)
    conflicts: list[tuple[Component, str]] = field(default_factory=list)


def _names_from_env(var: str) -> set[str] | None:
    raw = os.environ.get(var, "").strip()
    if not raw:
        return None
    return {name.strip() for name in raw.split(",") if name.strip()}


class PluginHost:
    """Typed wrapper over a pluggy manager: core code never calls hooks by string.

    Args:
        only: load only these entry point names (None: all). Built-ins load regardless.
        disabled: never load these names.

    Attributes:
        registry: the kinds of every loaded plugin.
        plugins: one :class:`PluginInfo` per plugin found, in load order.
        notices: problems with the plugin selection (unknown names in ``only`` / ``disabled``).
    """

    def __init__(self, only: set[str] | None = None, disabled: set[str] | None = None) -> None:
        self.only = only
        self.disabled = disabled or set()
        self._selection_labels = ("only", "disabled")
        self._loaded = False
        self._lock = threading.Lock()
        self._clear()

    @classmethod
    def from_env(cls) -> "PluginHost":
        host = cls(only=_names_from_env("RAC_PLUGINS"), disabled=_names_from_env("RAC_DISABLE_PLUGINS") or set())
        host._selection_labels = ("RAC_PLUGINS", "RAC_DISABLE_PLUGINS")
        return host

    def _clear(self) -> None:
        self.registry = Registry()
        self.plugins: list[PluginInfo] = []
        self.notices: list[str] = []
        self._pm = pluggy.PluginManager(hookspecs.PROJECT)
        self._pm.add_hookspecs(hookspecs)

    def load(self) -> "PluginHost":
        """Load built-ins and entry points; idempotent and thread-safe.

        A Ctrl-C while loading propagates and leaves the host empty, so a later call starts afresh.
        """
        with self._lock:
            if self._loaded:
                return self
            try:
                with _watch_sigint() as sigint:
                    self._load_all(sigint)
            except BaseException:
                self._clear()
                raise
            self._loaded = True
            return self

    def _load_all(self, sigint: "_Sigint") -> None:
        entry_points = _entry_points()
        self._check_selection({BUILTINS, *BUILTIN_PLUGINS} | {ep.name for ep in entry_points})
        version = _version_of("rac-core")
        for name, module in BUILTIN_PLUGINS.items():
            self._add(name, "rac-core", version, partial(importlib.import_module, module), sigint)
        for ep in entry_points:
            dist = ep.dist.name if ep.dist else "?"
            version = ep.dist.version if ep.dist else "?"
            self._add(ep.name, dist, version, ep.load, sigint)
        self._mark_conflicts()

    def _check_selection(self, installed: set[str]) -> None:
        """Warn about names in ``only`` / ``disabled`` that match no installed plugin."""
        for label, names in zip(self._selection_labels, (self.only, self.disabled)):
            unknown = sorted((names or set()) - installed)
            if not unknown:
                continue
            hints = [_with_suggestion(n, installed) for n in unknown]
            subject = "a plugin that is" if len(unknown) == 1 else "plugins that are"
            message = f"{label} names {subject} not installed: {', '.join(hints)}; installed plugins: {', '.join(sorted(installed))}"
            self.notices.append(message)
            warnings.warn(message, PluginSelectionWarning, stacklevel=4)

    def _selected(self, name: str) -> bool:
        if name in self.disabled or (is_builtin(name) and BUILTINS in self.disabled):
            return False
        return is_builtin(name) or self.only is None or name in self.only

    def _add(self, name: str, dist: str, version: str, load: Callable[[], Any], sigint: "_Sigint") -> None:
        info = PluginInfo(name=name, distribution=dist, version=version)
        self.plugins.append(info)
        if not self._selected(name):
            info.status = "disabled"
            return
        if any(p.name == name and p.status in ("loaded", "conflicted") for p in self.plugins[:-1]):
            self._fail(info, ValueError(f"another plugin named {name!r} is already loaded"))
            return
        try:
            staged = self._register(name, dist, load)
        except BaseException as exc:  # a broken plugin must never stop rac, even by sys.exit()
            if isinstance(exc, KeyboardInterrupt) and sigint.received:
                raise  # the user pressed Ctrl-C: stop
            if self._pm.get_plugin(name) is not None:
                self._pm.unregister(name=name)
            self._fail(info, exc)
            return
        for registration in staged:  # validated already: claiming cannot fail
            self.registry.claim(registration)
        info.kinds = [(r.component, r.name) for r in staged]

    def _register(self, name: str, dist: str, load: Callable[[], Any]) -> list[Registration[Any]]:
        """Import the plugin, call its hooks and validate what it registers; nothing reaches the registry yet."""
        module = load()
        self._pm.register(module, name=name)
        staged: list[Registration[Any]] = []
        for component, hook_name in _HOOKS.items():
            for impl in getattr(self._pm.hook, hook_name).get_hookimpls():
                if impl.plugin_name == name:
                    impl.function(register=_make_register(component, name, dist, staged))
        seen: set[tuple[Component, str]] = set()
        for registration in staged:
            self.registry.validate(registration)
            key = (registration.component, registration.name)
            if key in seen:
                raise RegistryError(
                    f"{registration.component} kind {registration.name!r} is registered twice by {registration.source}"
                )
            seen.add(key)
        return staged

    def _mark_conflicts(self) -> None:
        """Move conflicted kinds out of each plugin's ``kinds`` and say who they clash with."""
        by_name = {p.name: p for p in self.plugins if p.status == "loaded"}
        clashes: dict[str, list[KindConflict]] = {}
        for conflict in self.registry.conflicts():
            for plugin in conflict.plugins:
                clashes.setdefault(plugin, []).append(conflict)
        for plugin, conflicts in clashes.items():
            info = by_name[plugin]
            info.status = "conflicted"
            info.conflicts = [(c.component, c.name) for c in conflicts]
            info.kinds = [k for k in info.kinds if k not in info.conflicts]
            info.error = _conflict_summary(info, conflicts)

    @staticmethod
    def _fail(info: PluginInfo, exc: BaseException) -> None:
        info.status = "failed"
        info.error = f"{type(exc).__name__}: {exc}"
        info.details = "".join(traceback.format_exception(exc))

    def failed(self) -> list[PluginInfo]:
        return [p for p in self.plugins if p.status == "failed"]

    def conflicted(self) -> list[PluginInfo]:
        """Plugins some of whose kinds clash with another plugin's."""
        return [p for p in self.plugins if p.status == "conflicted"]

    def owner(self, component: Component, name: str) -> PluginInfo | None:
        """The plugin that registered a usable kind."""
        return next((p for p in self.plugins if (component, name) in p.kinds), None)


def _with_suggestion(name: str, installed: set[str]) -> str:
    """``'frnaka' (did you mean 'franka'?)``, or just ``'frnaka'`` when nothing installed is close."""
    close = difflib.get_close_matches(name, installed, 1)
    return f"{name!r} (did you mean {close[0]!r}?)" if close else repr(name)


def _conflict_summary(info: PluginInfo, conflicts: list[KindConflict]) -> str:
    """One line for ``rac plugins``: which kinds clash with whom, and what still works."""
    parts = []
    for conflict in conflicts:
        others = ", ".join(r.source for r in conflict.registrations if r.plugin != info.name)
        parts.append(f"{conflict.component.replace('_', ' ')} kind {conflict.name!r} is also registered by {others}")
    usable = f"; its other kinds work: {', '.join(f'{c} {n}' for c, n in info.kinds)}" if info.kinds else ""
    return f"{'; '.join(parts)}: used from neither; {conflicts[0].resolution()}{usable}"


def _make_register(component: Component, plugin: str, dist: str, staged: list[Registration[Any]]):
    def register(
        name: str,
        config: type[ComponentConfig],
        factory: Callable[[Any, BuildContext], Any],
        *,
        description: str = "",
    ) -> None:
        staged.append(Registration(component, name, config, factory, description, plugin, dist))

    return register


@dataclass
class _Sigint:
    received: bool = False


@contextmanager
def _watch_sigint() -> Iterator[_Sigint]:
    """Record whether SIGINT arrives, to tell a real Ctrl-C from a plugin raising KeyboardInterrupt itself."""
    flag = _Sigint()
    previous = signal.getsignal(signal.SIGINT) if threading.current_thread() is threading.main_thread() else None
    if not callable(previous):
        # Off the main thread no signal handler runs, and with SIG_IGN / SIG_DFL Ctrl-C raises
        # nothing: any KeyboardInterrupt seen while loading is then a plugin's own.
        yield flag
        return

    def note_and_forward(signum: int, frame: Any) -> None:
        flag.received = True
        previous(signum, frame)

    signal.signal(signal.SIGINT, note_and_forward)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)


def _entry_points() -> list[metadata.EntryPoint]:
    # One entry per name: an editable and a regular install of the same dist can both appear.
    seen: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        seen.setdefault(ep.name, ep)
    return sorted(seen.values(), key=lambda ep: ep.name)


def _version_of(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "source"


_host: PluginHost | None = None
_host_lock = threading.Lock()


def get_host() -> PluginHost:
    """The process-wide plugin host, loaded on first use (from the environment variables)."""
    global _host
    with _host_lock:
        if _host is None:
            _host = PluginHost.from_env()
    return _host.load()


def get_registry() -> Registry:
    """The process-wide registry, with every plugin loaded."""
    return get_host().registry


def reset() -> None:
    """Forget the loaded plugins, e.g. after installing one or changing the environment variables."""
    global _host
    with _host_lock:
        _host = None

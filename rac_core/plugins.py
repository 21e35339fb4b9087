"""Plugin manager: loads entry points once, isolates broken plugins, fills the registry.

Environment variables:
    RAC_DISABLE_PLUGINS: comma-separated plugin names never to load (``builtins`` included).
    RAC_PLUGINS: comma-separated plugin names to load exclusively (debugging); built-ins still load
        unless disabled.

A plugin that fails to import, fails pluggy's signature validation, or raises while registering is
recorded with its error and skipped; everything it had registered is withdrawn, others keep working.
"""

from __future__ import annotations

import os
import threading
import traceback
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any, Callable, Literal

import pluggy

from rac_core import builtins, hookspecs
from rac_core.registry import BuildContext, Component, ComponentConfig, Registration, Registry

__all__ = ["ENTRY_POINT_GROUP", "PluginInfo", "PluginHost", "get_host", "get_registry", "reset"]

ENTRY_POINT_GROUP = "rac"
BUILTINS = "builtins"

_HOOKS: dict[Component, str] = {
    "robot": "rac_register_robots",
    "world_model": "rac_register_world_models",
    "cost": "rac_register_costs",
    "planner": "rac_register_planners",
}

Status = Literal["loaded", "failed", "disabled"]


@dataclass
class PluginInfo:
    """What ``rac plugins`` reports about one plugin.

    Attributes:
        name: entry point name (or ``builtins``).
        distribution: the pip distribution that provides it.
        version: that distribution's version.
        status: ``loaded``, ``failed`` or ``disabled``.
        error: one-line error for a failed plugin.
        details: full traceback for a failed plugin.
        kinds: (component, kind name) pairs it registered.
    """

    name: str
    distribution: str
    version: str
    status: Status = "loaded"
    error: str | None = None
    details: str | None = None
    kinds: list[tuple[Component, str]] = field(default_factory=list)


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
    """

    def __init__(self, only: set[str] | None = None, disabled: set[str] | None = None) -> None:
        self.only = only
        self.disabled = disabled or set()
        self.registry = Registry()
        self.plugins: list[PluginInfo] = []
        self._pm = pluggy.PluginManager(hookspecs.PROJECT)
        self._pm.add_hookspecs(hookspecs)
        self._loaded = False
        self._lock = threading.Lock()

    @classmethod
    def from_env(cls) -> "PluginHost":
        return cls(only=_names_from_env("RAC_PLUGINS"), disabled=_names_from_env("RAC_DISABLE_PLUGINS") or set())

    def load(self) -> "PluginHost":
        """Load built-ins and entry points; idempotent and thread-safe."""
        with self._lock:
            if self._loaded:
                return self
            core_version = _version_of("rac-core")
            self._add(BUILTINS, "rac-core", core_version, lambda: builtins)
            for ep in _entry_points():
                dist = ep.dist.name if ep.dist else "?"
                version = ep.dist.version if ep.dist else "?"
                self._add(ep.name, dist, version, ep.load)
            self._loaded = True
            return self

    def _add(self, name: str, dist: str, version: str, load: Callable[[], Any]) -> None:
        info = PluginInfo(name=name, distribution=dist, version=version)
        self.plugins.append(info)
        if name in self.disabled or (name != BUILTINS and self.only is not None and name not in self.only):
            info.status = "disabled"
            return
        if any(p.name == name and p.status == "loaded" for p in self.plugins[:-1]):
            self._fail(info, ValueError(f"another plugin named {name!r} is already loaded"))
            return
        try:
            module = load()
            self._pm.register(module, name=name)
        except Exception as exc:  # a broken plugin must never stop rac from starting
            self._fail(info, exc)
            return
        staged: list[Registration[Any]] = []
        try:
            for component, hook_name in _HOOKS.items():
                for impl in getattr(self._pm.hook, hook_name).get_hookimpls():
                    if impl.plugin_name == name:
                        impl.function(register=_make_register(component, name, staged))
            for registration in staged:
                self.registry.add(registration)
        except Exception as exc:
            for registration in staged:  # withdraw whatever this plugin got in before failing
                self.registry.discard(registration)
            self._pm.unregister(name=name)
            self._fail(info, exc)
            return
        info.kinds = [(r.component, r.name) for r in staged]

    @staticmethod
    def _fail(info: PluginInfo, exc: BaseException) -> None:
        info.status = "failed"
        info.error = f"{type(exc).__name__}: {exc}"
        info.details = "".join(traceback.format_exception(exc))

    def failed(self) -> list[PluginInfo]:
        return [p for p in self.plugins if p.status == "failed"]

    def owner(self, component: Component, name: str) -> PluginInfo | None:
        """The plugin that registered a kind."""
        return next((p for p in self.plugins if (component, name) in p.kinds), None)


def _make_register(component: Component, plugin: str, staged: list[Registration[Any]]):
    def register(
        name: str,
        config: type[ComponentConfig],
        factory: Callable[[Any, BuildContext], Any],
        *,
        description: str = "",
    ) -> None:
        staged.append(Registration(component, name, config, factory, description, plugin))

    return register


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

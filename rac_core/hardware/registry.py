"""Driver kinds: ``sim`` built in, the rest from the ``rac.drivers`` entry point group.

A lab ships its driver as a package declaring, in its ``pyproject.toml``::

    [project.entry-points."rac.drivers"]
    mylab_arm = "mylab_rac.driver:make_driver"

where ``make_driver(**kwargs) -> RobotDriver``. Entry points are loaded only when drivers are
looked up. One that fails to load (any exception, ``SystemExit`` included), is not callable,
claims the built-in name ``sim`` or shares its name with a different entry point is reported (a
:class:`DriverPluginWarning` naming it, its distribution and the error) and skipped; the other
kinds keep working, as rac's component plugins do (:mod:`rac_core.plugins`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any, Callable

from rac_core.hardware.driver import RobotDriver, protocol_gaps
from rac_core.protocols import ContractError

__all__ = [
    "ENTRY_POINT_GROUP",
    "BUILTIN_DRIVERS",
    "DriverFactory",
    "DriverKinds",
    "DriverPluginWarning",
    "UnknownDriverError",
    "driver_kinds",
    "make_driver",
]

ENTRY_POINT_GROUP = "rac.drivers"

DriverFactory = Callable[..., RobotDriver]
"""``factory(**kwargs) -> RobotDriver``."""


def _simulated(**kwargs: Any) -> RobotDriver:
    from rac_core.hardware.sim_driver import SimulatedDriver  # imports MuJoCo: only when a sim driver is made

    return SimulatedDriver(**kwargs)


BUILTIN_DRIVERS: dict[str, DriverFactory] = {"sim": _simulated}


class DriverPluginWarning(UserWarning):
    """A ``rac.drivers`` entry point that is broken and was skipped."""


class UnknownDriverError(ValueError):
    """No driver kind of that name; the message lists the known ones."""


@dataclass
class DriverKinds:
    """The usable driver kinds and the entry points that were skipped.

    Attributes:
        factories: kind name -> factory, built-ins first.
        sources: kind name -> where it comes from (``rac-core`` or ``<distribution> <version>``).
        problems: one line per skipped entry point, naming it.
    """

    factories: dict[str, DriverFactory] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)


def driver_kinds(entry_points: list[metadata.EntryPoint] | None = None) -> DriverKinds:
    """Load every driver kind; broken entry points are skipped with a :class:`DriverPluginWarning`.

    Args:
        entry_points: the entry points to load (default: the installed ``rac.drivers`` group).
    """
    kinds = DriverKinds(factories=dict(BUILTIN_DRIVERS), sources={name: "rac-core" for name in BUILTIN_DRIVERS})
    found = list(metadata.entry_points(group=ENTRY_POINT_GROUP)) if entry_points is None else list(entry_points)
    by_name: dict[str, list[metadata.EntryPoint]] = {}
    for ep in found:
        if all(other.value != ep.value for other in by_name.get(ep.name, [])):  # an editable and a regular install: one entry
            by_name.setdefault(ep.name, []).append(ep)
    for name in sorted(by_name):
        eps = by_name[name]
        label = f"driver {name!r} ({', '.join(f'{_source(ep)}: {ep.value}' for ep in eps)})"
        if name in BUILTIN_DRIVERS:
            kinds.problems.append(f"{label}: {name!r} is a built-in driver kind; rename the entry point")
            continue
        if len(eps) > 1:
            kinds.problems.append(f"{label}: several entry points share the name, so none is used; uninstall all but one")
            continue
        try:
            factory = eps[0].load()
        except (Exception, SystemExit) as exc:  # a broken plugin must never stop rac
            kinds.problems.append(f"{label} failed to load: {type(exc).__name__}: {exc}")
            continue
        if not callable(factory):
            kinds.problems.append(f"{label} is a {type(factory).__name__}, not a factory (**kwargs) -> RobotDriver")
            continue
        kinds.factories[name] = factory
        kinds.sources[name] = _source(eps[0])
    for problem in kinds.problems:
        warnings.warn(f"skipped {problem}", DriverPluginWarning, stacklevel=2)
    return kinds


def make_driver(kind: str, kinds: DriverKinds | None = None, **kwargs: Any) -> RobotDriver:
    """The driver of kind ``kind``, made by its factory with ``kwargs``.

    Raises:
        UnknownDriverError: no such kind (one line listing the known ones).
        ContractError: the factory returned something that is not a :class:`RobotDriver`.
    """
    kinds = kinds if kinds is not None else driver_kinds()
    if kind not in kinds.factories:
        skipped = f" ({len(kinds.problems)} broken entry point(s) skipped)" if kinds.problems else ""
        raise UnknownDriverError(f"unknown driver kind {kind!r}; known driver kinds: {', '.join(sorted(kinds.factories))}{skipped}")
    driver = kinds.factories[kind](**kwargs)
    missing = protocol_gaps(driver)
    if missing or not isinstance(driver, RobotDriver):
        close = getattr(driver, "close", None)
        if callable(close):
            close()
        raise ContractError(
            f"driver {kind!r} ({kinds.sources.get(kind, '?')}) returned a {type(driver).__name__}, not a RobotDriver: it lacks {missing}"
        )
    return driver


def _source(ep: metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return f"{dist.name} {dist.version}" if dist is not None else "?"

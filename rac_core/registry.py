"""Component kinds: name -> (pydantic config model, factory), filled by plugins through ``register``.

Every component slot of a controller (robot, world model, cost, planner) and the tasks it runs
have their own namespace of kinds. A plugin registers a kind by calling the ``register`` callback its hook receives; it never
touches the registry itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Generic, Literal, Protocol, TypeVar

import torch
from pydantic import BaseModel, ConfigDict

from rac_core.camera import Camera

__all__ = [
    "Component",
    "COMPONENTS",
    "CONTROLLER_COMPONENTS",
    "ComponentConfig",
    "BuildContext",
    "Factory",
    "KindConflict",
    "KindConflictError",
    "Register",
    "Registration",
    "Registry",
    "RegistryError",
    "UnknownKindError",
]

Component = Literal["robot", "world_model", "cost", "planner", "task"]
COMPONENTS: tuple[Component, ...] = ("robot", "world_model", "cost", "planner", "task")
# The sections of a controller config; tasks are what a controller runs, not a part of it.
CONTROLLER_COMPONENTS: tuple[Component, ...] = ("robot", "world_model", "cost", "planner")

T = TypeVar("T")
ConfigT = TypeVar("ConfigT", bound="ComponentConfig", contravariant=True)


class ComponentConfig(BaseModel):
    """Base of every kind's config model. ``kind`` selects the registered implementation.

    Subclasses add their own fields; unknown fields are rejected so a typo fails loudly.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: str


@dataclass
class BuildContext:
    """What a factory may use besides its own config, filled in build order (robot first).

    Attributes:
        device: torch device every component should live on.
        seed: the controller's random seed.
        cameras: the controller's cameras, in view order.
        camera_configs: the configs those cameras were made from (:class:`rac_core.config.CameraConfig`),
            for components that build their own scene from them; empty when assembled by hand.
        robot: the robot model, set once it is built (None while building the robot itself).
        registry: the registry the config was validated against (for components that build others).
    """

    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    seed: int = 0
    cameras: list[Camera] = field(default_factory=list)
    camera_configs: list[Any] = field(default_factory=list)
    robot: Any = None
    registry: "Registry | None" = None


class Factory(Protocol[ConfigT]):
    """Builds a component from its validated config."""

    def __call__(self, config: ConfigT, context: BuildContext, /) -> Any: ...


class Register(Protocol):
    """The callback a registration hook receives."""

    def __call__(
        self,
        name: str,
        config: type[ComponentConfig],
        factory: Callable[[Any, BuildContext], Any],
        *,
        description: str = "",
    ) -> None: ...


@dataclass(frozen=True)
class Registration(Generic[T]):
    """One registered kind.

    Attributes:
        component: the slot it fills (``"robot"``, ``"world_model"``, ``"cost"``, ``"planner"``) or ``"task"``.
        name: the kind name used in configs.
        config_model: pydantic model validating its config section.
        factory: ``factory(config, context) -> component``.
        description: one line for ``rac plugins``.
        plugin: name of the plugin that registered it.
        distribution: the pip distribution providing that plugin (empty when registered by hand).
    """

    component: Component
    name: str
    config_model: type[ComponentConfig]
    factory: Callable[[Any, BuildContext], T]
    description: str
    plugin: str
    distribution: str = ""

    @property
    def source(self) -> str:
        """``plugin 'NAME' (distribution DIST)``, for messages."""
        dist = f" (distribution {self.distribution})" if self.distribution else ""
        return f"plugin {self.plugin!r}{dist}"


BUILTINS = "builtins"  # rac-core's own plugins are named ``builtins.<name>``; this name selects them all


def is_builtin(plugin: str) -> bool:
    """Whether ``plugin`` ships with rac-core (see :data:`rac_core.plugins.BUILTIN_PLUGINS`)."""
    return plugin == BUILTINS or plugin.startswith(BUILTINS + ".")


class RegistryError(ValueError):
    """A registration is invalid (duplicate name, config model not a ComponentConfig, ...)."""


class UnknownKindError(KeyError):
    """A config names a kind nobody registered. The message lists the installed kinds."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class KindConflictError(UnknownKindError):
    """A config names a kind that several plugins register, so none of them is used.

    The message names every plugin and distribution involved and how to resolve the clash.
    """


@dataclass(frozen=True)
class KindConflict:
    """A (component, kind name) registered by more than one plugin: no registration of it is used.

    Attributes:
        component: the slot the kind would fill.
        name: the kind name.
        registrations: every claim, in the order the plugins loaded.
    """

    component: Component
    name: str
    registrations: tuple[Registration[Any], ...]

    @property
    def plugins(self) -> tuple[str, ...]:
        """Names of the plugins that register the kind, in load order."""
        return tuple(r.plugin for r in self.registrations)

    def describe(self) -> str:
        """One line: who registers the kind, that none is used, and how to resolve it."""
        label = self.component.replace("_", " ")
        claims = " and ".join(r.source for r in self.registrations)
        return (
            f"{label} kind {self.name!r} is registered by {claims}, so none of them is used; "
            f"{self.resolution()} (see `rac plugins`)"
        )

    def resolution(self) -> str:
        """How to keep exactly one of the registrations."""
        # Built-ins ship with rac-core: uninstalling that is no remedy, so point at the other side.
        others = [r for r in self.registrations if not is_builtin(r.plugin)] or list(self.registrations)
        uninstall = " or ".join(f"`pip uninstall {d}`" for d in sorted({r.distribution for r in others if r.distribution}))
        disable = " or ".join(f"RAC_DISABLE_PLUGINS={p}" for p in sorted({r.plugin for r in others}))
        steps = f"uninstall one ({uninstall}) or disable one ({disable})" if uninstall else f"disable one ({disable})"
        return f"to use one of them, {steps}"


class Registry:
    """All registered kinds, per component.

    A kind name registered by two plugins is *conflicted* (see :meth:`claim`): it is in neither
    :meth:`names` nor iteration, and :meth:`get` / :meth:`describe_unknown` explain the clash.
    """

    def __init__(self) -> None:
        self._kinds: dict[Component, dict[str, Registration[Any]]] = {c: {} for c in COMPONENTS}
        self._conflicts: dict[Component, dict[str, KindConflict]] = {c: {} for c in COMPONENTS}

    def add(self, registration: Registration[Any]) -> None:
        """Add one kind; a name already taken (or conflicted) in the same component is an error."""
        self.validate(registration)
        claims = self._claims(registration.component, registration.name)
        if claims:
            by = " and ".join(r.source for r in claims)
            raise RegistryError(f"{registration.component} kind {registration.name!r} is already registered by {by}")
        self._kinds[registration.component][registration.name] = registration

    def claim(self, registration: Registration[Any]) -> KindConflict | None:
        """Add one kind from a plugin; if another plugin has the name too, neither is used.

        Which plugin loads first must never decide who owns a kind, so a second claim turns the
        kind into a :class:`KindConflict` (returned) instead of replacing or losing to the first.

        Raises:
            RegistryError: the registration is invalid, or its own plugin already registered the name.
        """
        self.validate(registration)
        component, name = registration.component, registration.name
        claims = self._claims(component, name)
        if any(r.plugin == registration.plugin for r in claims):
            raise RegistryError(f"{component} kind {name!r} is registered twice by {registration.source}")
        if not claims:
            self._kinds[component][name] = registration
            return None
        self._kinds[component].pop(name, None)
        conflict = self._conflicts[component][name] = KindConflict(component, name, claims + (registration,))
        return conflict

    def _claims(self, component: Component, name: str) -> tuple[Registration[Any], ...]:
        """Every registration of ``name``: none, the usable one, or a conflict's."""
        if name in self._kinds[component]:
            return (self._kinds[component][name],)
        conflict = self._conflicts[component].get(name)
        return conflict.registrations if conflict else ()

    def validate(self, registration: Registration[Any]) -> None:
        """Check one registration on its own (component, name, config model, factory); RegistryError if invalid."""
        if registration.component not in COMPONENTS:
            raise RegistryError(f"unknown component {registration.component!r}; expected one of {COMPONENTS}")
        if not registration.name or not registration.name.replace("_", "").replace("-", "").isalnum():
            raise RegistryError(f"{registration.component} kind name {registration.name!r} must be a non-empty identifier")
        if not (isinstance(registration.config_model, type) and issubclass(registration.config_model, ComponentConfig)):
            raise RegistryError(
                f"{registration.component} kind {registration.name!r}: config must be a subclass of "
                f"rac_core.ComponentConfig, got {registration.config_model!r}"
            )
        if not callable(registration.factory):
            raise RegistryError(f"{registration.component} kind {registration.name!r}: factory is not callable")

    def discard(self, registration: Registration[Any]) -> None:
        """Remove exactly this registration if present (not another plugin's kind of the same name).

        Withdrawing one side of a conflict leaves the remaining claim usable again.
        """
        component, name = registration.component, registration.name
        kinds = self._kinds[component]
        if kinds.get(name) is registration:
            del kinds[name]
        conflict = self._conflicts[component].get(name)
        if conflict is None or not any(r is registration for r in conflict.registrations):
            return
        rest = tuple(r for r in conflict.registrations if r is not registration)
        if len(rest) > 1:
            self._conflicts[component][name] = KindConflict(component, name, rest)
        else:
            del self._conflicts[component][name]
            kinds[name] = rest[0]

    def config(self, component: Component, section: str | dict[str, Any]) -> ComponentConfig:
        """A kind's config from its name (its defaults) or its fields with ``kind``, validated by its model.

        Raises:
            UnknownKindError, KindConflictError: as :meth:`get`.
            pydantic.ValidationError: a field is invalid.
        """
        fields = {"kind": section} if isinstance(section, str) else dict(section)
        return self.get(component, str(fields.get("kind"))).config_model.model_validate(fields)

    def get(self, component: Component, name: str) -> Registration[Any]:
        """The registration of ``name``.

        Raises:
            KindConflictError: several plugins register ``name`` (the message names them and the remedy).
            UnknownKindError: nobody registers ``name`` (the message lists the installed kinds).
        """
        try:
            return self._kinds[component][name]
        except KeyError:
            error = KindConflictError if self.conflict(component, name) else UnknownKindError
            raise error(self.describe_unknown(component, name)) from None

    def conflict(self, component: Component, name: str) -> KindConflict | None:
        """The conflict over ``name`` in ``component``, if several plugins register it."""
        return self._conflicts[component].get(name)

    def conflicts(self) -> list[KindConflict]:
        """Every conflicted kind, by component then name."""
        return [self._conflicts[c][n] for c in COMPONENTS for n in sorted(self._conflicts[c])]

    def describe_unknown(self, component: Component, name: str) -> str:
        """Why ``name`` is not a usable kind: conflicted (naming the plugins) or unknown (listing the installed ones)."""
        conflict = self.conflict(component, name)
        if conflict is not None:
            return conflict.describe()
        installed = self.names(component)
        label = component.replace("_", " ")
        if not installed:
            return f"unknown {label} kind {name!r}: no {label} kinds are installed (see `rac plugins`)"
        return f"unknown {label} kind {name!r}; installed {label} kinds: {', '.join(installed)}"

    def names(self, component: Component) -> list[str]:
        """Sorted usable kind names of one component (conflicted kinds are left out)."""
        return sorted(self._kinds[component])

    def __iter__(self):
        for component in COMPONENTS:
            yield from (self._kinds[component][n] for n in sorted(self._kinds[component]))

    def __len__(self) -> int:
        return sum(len(k) for k in self._kinds.values())

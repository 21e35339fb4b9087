"""Component kinds: name -> (pydantic config model, factory), filled by plugins through ``register``.

Every component slot of a controller (robot, world model, cost, planner) has its own namespace of
kinds. A plugin registers a kind by calling the ``register`` callback its hook receives; it never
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
    "ComponentConfig",
    "BuildContext",
    "Factory",
    "Register",
    "Registration",
    "Registry",
    "RegistryError",
    "UnknownKindError",
]

Component = Literal["robot", "world_model", "cost", "planner"]
COMPONENTS: tuple[Component, ...] = ("robot", "world_model", "cost", "planner")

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
        component: the slot it fills (``"robot"``, ``"world_model"``, ``"cost"``, ``"planner"``).
        name: the kind name used in configs.
        config_model: pydantic model validating its config section.
        factory: ``factory(config, context) -> component``.
        description: one line for ``rac plugins``.
        plugin: name of the plugin that registered it.
    """

    component: Component
    name: str
    config_model: type[ComponentConfig]
    factory: Callable[[Any, BuildContext], T]
    description: str
    plugin: str


class RegistryError(ValueError):
    """A registration is invalid (duplicate name, config model not a ComponentConfig, ...)."""


class UnknownKindError(KeyError):
    """A config names a kind nobody registered. The message lists the installed kinds."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class Registry:
    """All registered kinds, per component."""

    def __init__(self) -> None:
        self._kinds: dict[Component, dict[str, Registration[Any]]] = {c: {} for c in COMPONENTS}

    def add(self, registration: Registration[Any]) -> None:
        """Add one kind; a name already taken in the same component is an error."""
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
        kinds = self._kinds[registration.component]
        if registration.name in kinds:
            other = kinds[registration.name].plugin
            raise RegistryError(
                f"{registration.component} kind {registration.name!r} is already registered by plugin {other!r}"
            )
        kinds[registration.name] = registration

    def discard(self, registration: Registration[Any]) -> None:
        """Remove exactly this registration if present (not another plugin's kind of the same name)."""
        kinds = self._kinds[registration.component]
        if kinds.get(registration.name) is registration:
            del kinds[registration.name]

    def get(self, component: Component, name: str) -> Registration[Any]:
        """The registration of ``name``; raises UnknownKindError listing the installed kinds."""
        try:
            return self._kinds[component][name]
        except KeyError:
            raise UnknownKindError(self.describe_unknown(component, name)) from None

    def describe_unknown(self, component: Component, name: str) -> str:
        installed = self.names(component)
        label = component.replace("_", " ")
        if not installed:
            return f"unknown {label} kind {name!r}: no {label} kinds are installed (see `rac plugins`)"
        return f"unknown {label} kind {name!r}; installed {label} kinds: {', '.join(installed)}"

    def names(self, component: Component) -> list[str]:
        """Sorted kind names of one component."""
        return sorted(self._kinds[component])

    def __iter__(self):
        for component in COMPONENTS:
            yield from (self._kinds[component][n] for n in sorted(self._kinds[component]))

    def __len__(self) -> int:
        return sum(len(k) for k in self._kinds.values())

"""``build(config) -> Controller``: validate, then build each component through its registered factory;
``build_task(name)`` and ``registered_spec(name)`` for the tasks and robot specs plugins register."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from pydantic import ValidationError

from rac_core.config import ConfigSource, ControllerConfig, load_config
from rac_core.control import Controller
from rac_core.plugins import get_registry
from rac_core.protocols import ActionBounds, Cost, Planner, RobotModel, WorldModel
from rac_core.registry import BuildContext, Component, ComponentConfig, Registry
from rac_core.robot.arm import ArmRobot
from rac_core.robot.spec import RobotSpec
from rac_core.robot.variants import RobotVariant
from rac_core.sim.tasks.base import Task
from rac_core.validation import ConfigError, validation_problems

__all__ = ["build", "build_component", "build_task", "registered_spec", "BuildError"]

_PROTOCOLS: dict[Component, type] = {
    "robot": RobotModel,
    "world_model": WorldModel,
    "cost": Cost,
    "planner": Planner,
    "task": Task,
}


class BuildError(RuntimeError):
    """A factory failed or returned something that does not satisfy its protocol."""


def build_component(component: Component, config: ComponentConfig, context: BuildContext, registry: Registry) -> Any:
    """Build one component from its validated config and check it satisfies its protocol."""
    registration = registry.get(component, config.kind)
    label = f"{component.replace('_', ' ')} {config.kind!r} (plugin {registration.plugin!r})"
    try:
        obj = registration.factory(config, context)
    except Exception as exc:
        raise BuildError(f"building {label} failed: {type(exc).__name__}: {exc}") from exc
    protocol = _PROTOCOLS[component]
    if not isinstance(obj, protocol):
        raise BuildError(f"{label} built a {type(obj).__name__}, which does not implement rac_core.{protocol.__name__}")
    return obj


def build(config: ConfigSource, *, registry: Registry | None = None) -> Controller:
    """A ready :class:`Controller` from a dict, a YAML path or a :class:`ControllerConfig`.

    Components are built in the order robot, world model, cost, planner; each factory sees the
    cameras, device and seed, and (after the first) the robot.

    Raises:
        ConfigError: the config is invalid (every problem listed with its field path).
        BuildError: a factory failed, naming the component, kind and plugin.
    """
    registry = get_registry() if registry is None else registry
    cfg: ControllerConfig = load_config(config, registry)
    context = BuildContext(
        device=torch.device(cfg.device),
        seed=cfg.seed,
        cameras=[camera.to_camera() for camera in cfg.cameras],
        camera_configs=list(cfg.cameras),
        registry=registry,
    )
    context.robot = build_component("robot", cfg.robot, context, registry)
    world_model = build_component("world_model", cfg.world_model, context, registry)
    cost = build_component("cost", cfg.cost, context, registry)
    planner = build_component("planner", cfg.planner, context, registry)
    bounds = ActionBounds(
        low=torch.tensor(cfg.action.low, device=context.device),
        high=torch.tensor(cfg.action.high, device=context.device),
    )
    if world_model.action_dim != bounds.dim:
        raise BuildError(
            f"world model {cfg.world_model.kind!r} takes {world_model.action_dim}-D actions "
            f"but the action space has {bounds.dim} dimensions (action.low/high)"
        )
    sizes = {(c.width, c.height) for c in context.cameras}
    if sizes != {tuple(world_model.image_size)}:
        raise BuildError(
            f"world model {cfg.world_model.kind!r} predicts {world_model.image_size[0]}x{world_model.image_size[1]} "
            f"images but the cameras are {', '.join(f'{w}x{h}' for w, h in sorted(sizes))}"
        )
    return Controller(context.robot, world_model, cost, planner, context.cameras, bounds, config=cfg,
                      binary_gripper=cfg.action.binary_gripper, gripper_at_deadline=cfg.action.gripper_at_deadline)


def registered_spec(name: str, variant: dict | None = None, registry: Registry | None = None) -> tuple[RobotSpec, RobotVariant | None]:
    """The spec (and variant) of robot kind ``name``, as its plugin registered it.

    Args:
        name: robot kind, e.g. ``"so101"``.
        variant: optional variant fields (see :class:`~rac_core.robot.arm.VariantConfig`).

    Raises:
        UnknownKindError: no such robot (the message lists the installed ones).
        ValueError: the robot is not a spec-based arm (so it cannot be simulated).
    """
    registry = get_registry() if registry is None else registry
    config = registry.config("robot", {"kind": name, **({"variant": variant} if variant else {})})
    robot = build_component("robot", config, BuildContext(registry=registry), registry)
    if not isinstance(robot, ArmRobot):
        raise ValueError(f"robot {name!r} ({type(robot).__name__}) has no RobotSpec, so it cannot be simulated")
    return robot.spec, robot.variant


def build_task(task: str | Mapping[str, Any], registry: Registry | None = None) -> Task:
    """The task kind ``task`` names (its defaults), or a mapping of its config fields with ``kind``.

    Raises:
        UnknownKindError: no such task (the message lists the installed ones).
        ConfigError: a field of the task's config is invalid (named with its path).
        BuildError: the task's factory failed.
    """
    registry = get_registry() if registry is None else registry
    try:
        config = registry.config("task", task if isinstance(task, str) else dict(task))
    except ValidationError as exc:
        raise ConfigError(validation_problems(exc, prefix="task"), source="task") from None
    return build_component("task", config, BuildContext(registry=registry), registry)

"""``build(config) -> Controller``: validate, then build each component through its registered factory."""

from __future__ import annotations

from typing import Any

import torch

from rac_core.config import ConfigSource, ControllerConfig, load_config
from rac_core.control import Controller
from rac_core.protocols import ActionBounds, Cost, Planner, RobotModel, WorldModel
from rac_core.registry import BuildContext, Component, ComponentConfig, Registry

__all__ = ["build", "build_component", "BuildError"]

_PROTOCOLS: dict[Component, type] = {
    "robot": RobotModel,
    "world_model": WorldModel,
    "cost": Cost,
    "planner": Planner,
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
    if registry is None:
        from rac_core.plugins import get_registry

        registry = get_registry()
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

"""Look up a registered robot's spec for simulation."""

from __future__ import annotations

from rac_core.build import build_component
from rac_core.registry import BuildContext, Registry
from rac_core.robot.arm import ArmRobot
from rac_core.robot.spec import RobotSpec
from rac_core.robot.variants import RobotVariant

__all__ = ["simulated_robot"]


def simulated_robot(name: str, variant: dict | None = None, registry: Registry | None = None) -> tuple[RobotSpec, RobotVariant | None]:
    """The spec (and variant) of robot kind ``name``, as its plugin registered it.

    Args:
        name: robot kind, e.g. ``"so101"``.
        variant: optional variant fields (see :class:`rac_core.robot.arm.VariantConfig`).

    Raises:
        UnknownKindError: no such robot (the message lists the installed ones).
        ValueError: the robot is not a spec-based arm, so the simulator cannot build it.
    """
    if registry is None:
        from rac_core.plugins import get_registry

        registry = get_registry()
    registration = registry.get("robot", name)
    config = registration.config_model.model_validate({"kind": name, **({"variant": variant} if variant else {})})
    robot = build_component("robot", config, BuildContext(registry=registry), registry)
    if not isinstance(robot, ArmRobot):
        raise ValueError(f"robot {name!r} ({type(robot).__name__}) has no RobotSpec, so it cannot be simulated")
    return robot.spec, robot.variant

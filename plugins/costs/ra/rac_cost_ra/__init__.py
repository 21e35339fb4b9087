"""rac plugin: the ``ra`` robot-aware cost (world pixels only, plus an optional end-effector term)."""

from rac_core.hookspecs import hookimpl
from rac_core.registry import Register
from rac_cost_ra.cost import RobotAwareCost, RobotAwareCostConfig

__all__ = ["RobotAwareCost", "RobotAwareCostConfig"]


@hookimpl
def rac_register_costs(register: Register) -> None:
    register(
        "ra",
        RobotAwareCostConfig,
        RobotAwareCost.from_config,
        description="robot-aware: pixel error over world pixels only, plus ee_weight x end-effector distance",
    )

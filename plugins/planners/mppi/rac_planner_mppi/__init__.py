"""rac plugin: the ``mppi`` planner (model predictive path integral control)."""

from rac_core.hookspecs import hookimpl
from rac_core.registry import Register
from rac_planner_mppi.config import MppiConfig
from rac_planner_mppi.planner import MppiPlanner

__all__ = ["MppiConfig", "MppiPlanner"]


@hookimpl
def rac_register_planners(register: Register) -> None:
    register(
        "mppi",
        MppiConfig,
        MppiPlanner.from_config,
        description="model predictive path integral: cost-weighted average of perturbed sequences",
    )

"""rac plugin: the ``cem`` planner (the paper's cross-entropy method, with optional iCEM improvements)."""

from rac_core.hookspecs import hookimpl
from rac_core.registry import Register
from rac_planner_cem.config import CemConfig
from rac_planner_cem.noise import coloured_noise, colouring_filter
from rac_planner_cem.planner import CemPlanner

__all__ = ["CemConfig", "CemPlanner", "coloured_noise", "colouring_filter"]


@hookimpl
def rac_register_planners(register: Register) -> None:
    register(
        "cem",
        CemConfig,
        CemPlanner.from_config,
        description="cross-entropy method (paper defaults 300 x 10, top 10); iCEM options for smaller budgets",
    )

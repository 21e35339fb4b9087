"""Implementations shipped with rac-core, registered through the same hooks as any plugin."""

from __future__ import annotations

from rac_core.hookspecs import hookimpl
from rac_core.registry import Register
from rac_core.world_models.learned import register_learned_world_models
from rac_core.world_models.simulator import SimulatorWorldConfig, SimulatorWorldModel
from rac_core.world_models.static import StaticWorldConfig, StaticWorldModel


@hookimpl
def rac_register_world_models(register: Register) -> None:
    register(
        "static",
        StaticWorldConfig,
        StaticWorldModel.from_config,
        description="nothing but the robot moves (baseline, no training)",
    )
    register(
        "simulator",
        SimulatorWorldConfig,
        SimulatorWorldModel.from_config,
        description="ground-truth MuJoCo dynamics, for evaluating costs and planners in isolation",
    )
    register_learned_world_models(register)

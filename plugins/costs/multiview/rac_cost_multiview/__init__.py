"""rac plugin: the ``multiview`` cost (an installed cost per camera, combined with weights)."""

from rac_core.hookspecs import hookimpl
from rac_core.registry import Register
from rac_cost_multiview.cost import MultiviewCost, MultiviewCostConfig

__all__ = ["MultiviewCost", "MultiviewCostConfig"]


@hookimpl
def rac_register_costs(register: Register) -> None:
    register(
        "multiview",
        MultiviewCostConfig,
        MultiviewCost.from_config,
        description="an inner cost evaluated per camera view, combined by weighted mean or sum",
    )

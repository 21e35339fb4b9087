"""rac plugin: the ``pixel`` cost (mean squared pixel error to the goal image)."""

from rac_core.hookspecs import hookimpl
from rac_core.registry import Register
from rac_cost_pixel.cost import PixelCost, PixelCostConfig

__all__ = ["PixelCost", "PixelCostConfig"]


@hookimpl
def rac_register_costs(register: Register) -> None:
    register(
        "pixel",
        PixelCostConfig,
        PixelCost.from_config,
        description="mean squared pixel error to the goal image, robot included (Visual Foresight)",
    )

"""Contract test suites for plugin authors.

Subclass the contract for your component in a pytest module and name your kind::

    from rac_core.testing import CostContract

    class TestMyCost(CostContract):
        kind = "my_cost"

pytest then runs every check of the contract against the kind as installed (through its entry
point), so a passing suite means the plugin works when users ``pip install`` it.
"""

from rac_core.testing.contract import ComponentContract
from rac_core.testing.costs import CostContract
from rac_core.testing.planners import PlannerContract
from rac_core.testing.robots import RobotContract
from rac_core.testing.world_models import WorldModelContract

__all__ = ["ComponentContract", "CostContract", "PlannerContract", "RobotContract", "WorldModelContract"]

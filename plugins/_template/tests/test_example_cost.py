from rac_core.testing import CostContract


class TestExampleCost(CostContract):
    kind = "example_l1"

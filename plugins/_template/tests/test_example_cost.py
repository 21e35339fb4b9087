from rac_core.testing import ComponentContract


class TestExampleCost(ComponentContract):
    component = "cost"
    kind = "example_l1"

from rac_core.testing import RobotContract


class TestUr5(RobotContract):
    kind = "ur5"
    expected_dof = 6

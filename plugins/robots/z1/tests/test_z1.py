from rac_core.testing import RobotContract


class TestZ1(RobotContract):
    kind = "z1"
    expected_dof = 6

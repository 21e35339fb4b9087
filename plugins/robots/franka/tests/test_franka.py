from rac_core.testing import RobotContract


class TestFranka(RobotContract):
    kind = "franka"
    expected_dof = 7

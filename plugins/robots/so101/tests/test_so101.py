from rac_core.testing import RobotContract


class TestSo101(RobotContract):
    kind = "so101"
    expected_dof = 5

from rac_core.testing import RobotContract


class TestKinova(RobotContract):
    kind = "kinova"
    expected_dof = 6

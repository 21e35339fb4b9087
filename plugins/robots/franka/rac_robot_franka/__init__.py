"""Franka Emika Panda: 7-DoF arm with a parallel gripper, the paper's real target robot."""

from rac_core import Register, hookimpl
from rac_core.robot.arm import register_arm
from rac_core.robot.spec import RobotSpec, Workspace, example_robot_data_dir

SPEC = RobotSpec(
    name="franka",
    urdf=example_robot_data_dir() / "panda_description/urdf/panda.urdf",
    ee_link="panda_hand_tcp",
    arm_joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
    gripper_joints=("panda_finger_joint1", "panda_finger_joint2"),
    gripper_open=(0.04, 0.04),
    gripper_closed=(0.0, 0.0),
    home=(0.0, 0.2002, 0.0, -2.4353, 0.0, 2.6355, -0.7854),
    base_position=(-0.55, 0.0, 0.0),
    workspace=Workspace(low=(-0.09, -0.09, 0.015), high=(0.09, 0.09, 0.15)),
    ee_down_rpy=(3.141592653589793, 0.0, 1.5707963267948966),
    push_height=0.02,
    mask_tolerance_px=0.5,
    description="Franka Emika Panda (example-robot-data panda.urdf)",
)


@hookimpl
def rac_register_robots(register: Register) -> None:
    register_arm(register, SPEC)

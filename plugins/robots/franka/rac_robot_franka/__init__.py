"""Franka Emika Panda: 7-DoF arm with a parallel gripper, the paper's real target robot."""

from rac_core.robot.spec import RobotSpec, Workspace, example_robot_data_dir

SPEC = RobotSpec(
    name="franka",
    urdf=example_robot_data_dir() / "panda_description/urdf/panda.urdf",
    ee_link="panda_hand_tcp",
    arm_joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
    gripper_joints=("panda_finger_joint1", "panda_finger_joint2"),
    gripper_open=(0.04, 0.04),
    gripper_closed=(0.0, 0.0),
    home=(0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785),
    base_position=(-0.55, 0.0, 0.0),
    workspace=Workspace(low=(-0.15, -0.15, 0.0), high=(0.15, 0.15, 0.15)),
    description="Franka Emika Panda (example-robot-data panda.urdf)",
)

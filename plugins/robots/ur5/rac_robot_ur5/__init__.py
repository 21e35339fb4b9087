"""Universal Robots UR5: 6-DoF arm without a gripper."""

from rac_core.robot.spec import RobotSpec, Workspace, example_robot_data_dir

SPEC = RobotSpec(
    name="ur5",
    urdf=example_robot_data_dir() / "ur_description/urdf/ur5_robot.urdf",
    ee_link="tool0",
    arm_joints=(
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ),
    home=(0.0, -1.8, 1.8, -1.57, -1.57, 0.0),
    base_position=(-0.5, 0.0, 0.0),
    workspace=Workspace(low=(-0.15, -0.15, 0.0), high=(0.15, 0.15, 0.15)),
    description="Universal Robots UR5 (example-robot-data ur5_robot.urdf)",
)

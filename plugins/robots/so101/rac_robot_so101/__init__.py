"""SO-101: a 5-DoF low-cost arm with a one-jaw gripper, the default source robot."""

from rac_core.robot.spec import RobotSpec, Workspace, example_robot_data_dir

SPEC = RobotSpec(
    name="so101",
    urdf=example_robot_data_dir() / "so_arm_description/urdf/so101.urdf",
    ee_link="gripper_frame_link",
    arm_joints=("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"),
    gripper_joints=("gripper",),
    gripper_open=(1.0,),
    gripper_closed=(0.0,),
    home=(0.0, -1.0, 1.0, 1.2, 0.0),
    base_position=(-0.25, 0.0, 0.0),
    workspace=Workspace(low=(-0.15, -0.15, 0.0), high=(0.15, 0.15, 0.15)),
    description="SO-101 5-DoF arm (example-robot-data so101.urdf)",
)

"""SO-101: a 5-DoF low-cost arm with a one-jaw gripper, the default source robot."""

from rac_core import Register, hookimpl
from rac_core.robot.arm import register_arm
from rac_core.robot.spec import RobotSpec, Workspace, example_robot_data_dir

SPEC = RobotSpec(
    name="so101",
    urdf=example_robot_data_dir() / "so_arm_description/urdf/so101.urdf",
    ee_link="gripper_frame_link",
    arm_joints=("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll"),
    gripper_joints=("gripper",),
    gripper_open=(1.0,),
    gripper_closed=(0.0,),
    home=(-0.004, -0.5348, 1.2882, 0.8174, 0.0447),
    base_position=(-0.19, 0.0, 0.14),
    workspace=Workspace(low=(-0.09, -0.09, 0.015), high=(0.09, 0.09, 0.15)),
    ee_down_rpy=(0.0, 3.141592653589793, 0.0),
    push_height=0.017,
    mask_tolerance_px=0.3,
    description="SO-101 5-DoF arm (example-robot-data so101.urdf)",
)


@hookimpl
def rac_register_robots(register: Register) -> None:
    register_arm(register, SPEC)

"""Universal Robots UR5: 6-DoF arm without a gripper."""

from rac_core import Register, hookimpl
from rac_core.robot.arm import register_arm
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
    home=(-0.2507, -1.3736, 2.2588, -2.456, -1.5708, -0.2507),
    base_position=(-0.5, 0.0, 0.0),
    workspace=Workspace(low=(-0.09, -0.09, 0.015), high=(0.09, 0.09, 0.15)),
    ee_down_rpy=(3.141592653589793, 0.0, -1.5707963267948966),
    push_height=0.015,
    mask_tolerance_px=0.3,
    description="Universal Robots UR5 (example-robot-data ur5_robot.urdf)",
)


@hookimpl
def rac_register_robots(register: Register) -> None:
    register_arm(register, SPEC)

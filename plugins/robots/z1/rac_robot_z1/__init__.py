"""Unitree Z1: a 6-DoF arm with a one-jaw gripper whose tool point is not a link.

The URDF ends at ``gripperStator`` (the fixed jaw, its x axis along the hand) and the moving jaw
``gripperMover``; nothing marks the point between the jaws, so the tool point is set with
``ee_offset`` in the stator's frame. Its joints carry ``<dynamics>`` damping and friction (left out
of the position-controlled MuJoCo model, see docs/robots.md) and its visuals are DAE beside STL
collision meshes.
"""

from rac_core import Register, hookimpl
from rac_core.robot.arm import register_arm
from rac_core.robot.spec import RobotSpec, Workspace, example_robot_data_dir

SPEC = RobotSpec(
    name="z1",
    urdf=example_robot_data_dir() / "z1_description/urdf/z1.urdf",
    ee_link="gripperStator",
    ee_offset=(0.14, 0.0, 0.0),  # between the jaws, 1 cm short of their tips along the hand from the stator's origin
    arm_joints=tuple(f"joint{i}" for i in range(1, 7)),
    gripper_joints=("jointGripper",),
    gripper_open=(-0.8,),
    gripper_closed=(0.0,),
    home=(0.0, 1.6994, -1.4862, 1.3576, 0.0, 0.0),  # tool 15 cm above the workspace centre
    base_position=(-0.27, 0.0, 0.0),  # farther back, the wrist (joint4, +-87 deg) cannot point the long hand down
    workspace=Workspace(low=(-0.09, -0.09, 0.015), high=(0.09, 0.09, 0.15)),
    ee_down_rpy=(0.0, 1.5707963267948966, 0.0),  # the hand's x axis points down, jaws close along world x
    push_height=0.02,
    mask_tolerance_px=0.3,
    max_grip_force=10.0,  # the one jaw wedges the block out of the hand at 20-30 N (scripted pick-and-place)
    description="Unitree Z1 6-DoF arm with a one-jaw gripper (example-robot-data z1.urdf, DAE visuals)",
)


@hookimpl
def rac_register_robots(register: Register) -> None:
    register_arm(register, SPEC)

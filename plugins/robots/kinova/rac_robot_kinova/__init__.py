"""Kinova Jaco 2 (j2s6s200): 6-DoF arm with a two-finger hand, described by DAE meshes only.

It exercises three paths a newcomer's robot often needs: its meshes are COLLADA (converted to STL
for MuJoCo and the masks, see :mod:`rac_core.robot.meshes`); example-robot-data freezes its finger
joints as ``fixed`` in their open pose, a 21 cm span with nothing at the tool point, so
``unfreeze_joints`` makes them revolute again (within their URDF limits, 0 open to 1.51 closed) and
they are the gripper; and its tool point lies 18.5 cm beyond the last link's origin, 8 mm above the
closed fingertips, set with ``ee_offset`` on ``j2s6s200_link_6`` rather than through the URDF's
rotated ``j2s6s200_end_effector`` frame.
"""

from rac_core import Register, hookimpl
from rac_core.robot.arm import register_arm
from rac_core.robot.spec import RobotSpec, Workspace, example_robot_data_dir

SPEC = RobotSpec(
    name="kinova",
    urdf=example_robot_data_dir() / "kinova_description/robots/kinova.urdf",
    ee_link="j2s6s200_link_6",
    ee_offset=(0.0, 0.0, -0.185),  # 8 mm above the closed fingertips, along the last link's -z
    arm_joints=tuple(f"j2s6s200_joint_{i}" for i in range(1, 7)),
    unfreeze_joints=("j2s6s200_joint_finger_1", "j2s6s200_joint_finger_2"),
    gripper_joints=("j2s6s200_joint_finger_1", "j2s6s200_joint_finger_2"),
    gripper_open=(0.0, 0.0),
    gripper_closed=(1.51, 1.51),
    home=(1.5512, 2.5186, 4.6665, 0.0, 2.1479, 1.5512),  # tool 15 cm above the workspace centre
    base_position=(-0.5, 0.0, 0.0),
    workspace=Workspace(low=(-0.09, -0.09, 0.015), high=(0.09, 0.09, 0.15)),
    ee_down_rpy=(0.0, 0.0, 1.5707963267948966),  # link 6 z up when the hand points down; fingers close along world x
    push_height=0.02,
    mask_tolerance_px=0.35,
    description="Kinova Jaco 2 j2s6s200 6-DoF arm (example-robot-data kinova.urdf, DAE meshes)",
)


@hookimpl
def rac_register_robots(register: Register) -> None:
    register_arm(register, SPEC)

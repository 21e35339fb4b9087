"""Cross-check against pytorch-kinematics, an independent URDF kinematics implementation.

rac evaluates FK with its own torch code (float64 URDF constants, mimic joints, faster batched
evaluation; see docs/architecture.md); pytorch-kinematics parses URDF origins in float32, hence the
looser tolerance here than in the pinocchio comparison.
"""

from __future__ import annotations

import math

import pytest
import pytorch_kinematics as pk
import torch

from rac_core.robot.kinematics import Kinematics
from rac_core.robot.urdf import load_urdf


def _robots():
    from rac_robot_franka import SPEC as franka
    from rac_robot_so101 import SPEC as so101
    from rac_robot_ur5 import SPEC as ur5

    return [so101, franka, ur5]


@pytest.mark.parametrize("spec", _robots(), ids=lambda s: s.name)
def test_link_poses_match_pytorch_kinematics(spec) -> None:
    kin = Kinematics.from_spec(spec)
    chain = pk.build_chain_from_urdf(load_urdf(spec).encode()).to(dtype=torch.float64)
    names = chain.get_joint_parameter_names()
    ours = [*spec.arm_joints, *spec.gripper_joints]
    assert set(ours) <= set(names)
    generator = torch.Generator().manual_seed(0)
    lower, upper = (torch.as_tensor(x, dtype=torch.float64) for x in chain.get_joint_limits())
    lower, upper = lower.clamp_min(-math.pi), upper.clamp_max(math.pi)
    q = lower + torch.rand(200, len(names), generator=generator, dtype=torch.float64) * (upper - lower)
    frames = chain.forward_kinematics(q)
    column = {n: i for i, n in enumerate(names)}
    q_arm = q[:, [column[n] for n in spec.arm_joints]]
    q_grip = q[:, [column[n] for n in spec.gripper_joints]] if spec.gripper_joints else None
    poses = kin.link_poses(q_arm, q_grip)
    base = kin.ee_pose(q_arm) @ torch.linalg.inv(frames[spec.ee_link].get_matrix())  # world from URDF root
    for link, pose in poses.items():
        expected = base @ frames[link].get_matrix()
        assert torch.allclose(pose, expected, atol=1e-5), f"{spec.name}: link {link} differs"

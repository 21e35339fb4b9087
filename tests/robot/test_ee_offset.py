"""A tool point that is not a link: ``RobotSpec.ee_offset`` in the ee link's frame.

The Franka's ``panda_hand_tcp`` is ``panda_hand`` moved 0.1034 m along its z: the same robot described
as ``panda_hand`` + ``ee_offset`` must move, solve and simulate exactly like the shipped one.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from rac_core.build import registered_spec
from rac_core.robot.ik import solve_ik
from rac_core.robot.kinematics import Kinematics
from rac_core.robot.spec import RobotSpec
from rac_core.testing.robots import random_joints


@pytest.fixture(scope="module")
def specs() -> tuple[RobotSpec, RobotSpec]:
    tcp = registered_spec("franka")[0]
    return tcp, replace(tcp, ee_link="panda_hand", ee_offset=(0.0, 0.0, 0.1034))


def test_kinematics_and_ik_use_the_tool_point(specs: tuple[RobotSpec, RobotSpec]) -> None:
    tcp, offset = (Kinematics.from_spec(s) for s in specs)
    q = random_joints(tcp, 50, seed=0)
    torch.testing.assert_close(offset.ee_pose(q), tcp.ee_pose(q), atol=1e-9, rtol=0)
    g = torch.Generator().manual_seed(1)
    low, high = torch.tensor(specs[0].workspace.low), torch.tensor(specs[0].workspace.high)
    xyz = (low + torch.rand(100, 3, generator=g) * (high - low)).double()
    target = torch.cat([xyz, (torch.rand(100, 1, generator=g).double() - 0.5) * 2.0], 1)
    result = solve_ik(offset, target, offset.home[None].expand(100, -1).clone())
    reached = tcp.ee_xyzyaw(result.q)  # measured with the shipped tool link
    assert float(result.converged.double().mean()) >= 0.99
    assert float((reached[:, :3] - target[:, :3]).norm(dim=1)[result.converged].max()) < 1e-3


def test_the_simulator_moves_the_tool_point(specs: tuple[RobotSpec, RobotSpec]) -> None:
    from rac_core.sim.env import TabletopEnv

    poses = []
    for spec in specs:
        env = TabletopEnv(spec)
        try:
            env.reset(joints=env.joints_for(np.array([0.0, 0.0, 0.15, 0.3])))
            env.step(np.array([0.02, -0.01, 0.01, 0.0, 0.0]))
            poses.append(env.ee_pose())
        finally:
            env.close()
    np.testing.assert_allclose(poses[1], poses[0], atol=5e-4)


def test_a_bad_offset_is_named() -> None:
    spec = registered_spec("franka")[0]
    with pytest.raises(ValueError, match="ee_offset must be 3 finite numbers"):
        replace(spec, ee_offset=(0.0, float("nan"), 0.0))

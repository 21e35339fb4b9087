"""The robot contract's failures say what failed, and its pinocchio reference finds links by name."""

from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rac_core.build import registered_spec
from rac_core.robot.arm import ArmRobot
from rac_core.robot.kinematics import rpy_matrix
from rac_core.robot.spec import RobotSpec, Workspace
from rac_core.testing.robots import PinocchioReference, RobotContract

# A planar two-joint arm whose joint "shoulder" moves the link "shoulder" and whose fixed joint
# "tip" holds the link "tip": URDF allows a joint and a link to share a name.
SHARED_NAMES_URDF = """<?xml version="1.0"?>
<robot name="shared_names">
  <link name="base"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="shoulder"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <link name="shoulder"/>
  <joint name="elbow" type="revolute">
    <parent link="shoulder"/><child link="forearm"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <link name="forearm"/>
  <joint name="tip" type="fixed">
    <parent link="forearm"/><child link="tip"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tip"/>
</robot>
"""


def _shared_names_spec() -> RobotSpec:
    return RobotSpec(
        name="shared_names",
        urdf=Path("shared_names.urdf"),  # never read: the reference gets the URDF text
        ee_link="tip",
        arm_joints=("shoulder", "elbow"),
        home=(0.0, 0.0),
        base_position=(-0.3, 0.1, 0.0),
        base_yaw=0.5,
        workspace=Workspace(low=(-0.1, -0.1, 0.0), high=(0.1, 0.1, 0.2)),
    )


def _planar_pose(spec: RobotSpec, angle: float, xy: tuple[float, float], z: float = 0.1) -> np.ndarray:
    """[4, 4] world pose of a frame at ``xy`` in the base's plane ``z``, rotated by ``angle`` about z."""
    base = rpy_matrix((0.0, 0.0, spec.base_yaw))
    pose = np.eye(4)
    pose[:3, :3] = base @ rpy_matrix((0.0, 0.0, angle))
    pose[:3, 3] = np.array(spec.base_position) + base @ np.array([*xy, z])
    return pose


def test_pinocchio_reference_finds_links_sharing_a_joint_name() -> None:
    spec = _shared_names_spec()
    reference = PinocchioReference(spec, SHARED_NAMES_URDF)
    names = [f.name for f in reference.model.frames]
    assert names.count("shoulder") == 2 and names.count("tip") == 2, f"the URDF should clash frame names: {names}"

    a, b = 0.7, -1.1
    q = reference.q(np.array([a, b]), {})
    np.testing.assert_allclose(reference.frame(q, "shoulder"), _planar_pose(spec, a, (0.0, 0.0)), atol=1e-12)
    elbow = (0.2 * math.cos(a), 0.2 * math.sin(a))
    np.testing.assert_allclose(reference.frame(q, "forearm"), _planar_pose(spec, a + b, elbow), atol=1e-12)
    tip = (elbow[0] + 0.1 * math.cos(a + b), elbow[1] + 0.1 * math.sin(a + b))
    np.testing.assert_allclose(reference.frame(q, "tip"), _planar_pose(spec, a + b, tip), atol=1e-12)
    np.testing.assert_allclose(reference.all_frames(q)["tip"], reference.frame(q, "tip"), atol=0)


def test_pinocchio_reference_jacobian_of_a_link_sharing_a_joint_name() -> None:
    spec = _shared_names_spec()
    reference = PinocchioReference(spec, SHARED_NAMES_URDF)
    q_arm, step = np.array([0.4, 0.9]), 1e-6
    jacobian = reference.jacobian(reference.q(q_arm, {}))
    for j in range(2):  # linear rows against central differences of the tip position
        dq = np.eye(2)[j] * step
        ahead, behind = (reference.frame(reference.q(q_arm + s * dq, {}), "tip")[:3, 3] for s in (1, -1))
        np.testing.assert_allclose(jacobian[:3, j], (ahead - behind) / (2 * step), atol=1e-8)
    np.testing.assert_allclose(jacobian[3:], [[0, 0], [0, 0], [1, 1]], atol=1e-12)  # both joints turn about world z


def test_pinocchio_reference_names_a_missing_link() -> None:
    reference = PinocchioReference(_shared_names_spec(), SHARED_NAMES_URDF)
    with pytest.raises(KeyError, match=r"no link 'elbow'.*'forearm'"):
        reference.frame(reference.q(np.zeros(2), {}), "elbow")  # a joint, not a link


class _SmallContract(RobotContract):
    """The contract's checks at a size that fails in seconds (not collected: no ``Test`` prefix)."""

    kind = "so101"
    expected_dof = 5
    ik_targets = 40


@pytest.fixture(scope="module")
def out_of_reach() -> RobotSpec:
    """The SO-101 with its workspace box stretched far beyond its reach along +x."""
    spec, _ = registered_spec("so101")
    low, high = spec.workspace.low, spec.workspace.high
    return replace(spec, workspace=Workspace(low=low, high=(0.6, high[1], high[2])))


def test_workspace_failure_lists_unreachable_points(out_of_reach: RobotSpec) -> None:
    with pytest.raises(AssertionError) as failure:
        _SmallContract().test_workspace_reachable_pointing_down(out_of_reach)
    message = str(failure.value)
    total = re.search(r"(\d+) of 125 points unreachable", message)
    assert total is not None, message
    points = re.findall(r"\(x, y, z, yaw\) = \(([^)]*)\): position error ([\d.]+) mm, orientation error ([\d.]+) rad", message)
    assert len(points) == min(10, int(total[1])), message
    if int(total[1]) > 10:
        assert f"... and {int(total[1]) - 10} more" in message, message
    assert all(len(p[0].split(",")) == 4 for p in points), message


def test_ik_round_trip_failure_names_worst_targets(out_of_reach: RobotSpec) -> None:
    with pytest.raises(AssertionError) as failure:
        _SmallContract().test_ik_round_trip(out_of_reach)
    message = str(failure.value)
    missed = re.search(r"IK missed (\d+) of 40 targets", message)
    assert missed is not None, message
    errors = [float(e) for e in re.findall(r"reached \(x, y, z\) \([^)]*\), ([\d.]+) mm off", message)]
    assert len(errors) == min(10, int(missed[1])), message
    assert errors == sorted(errors, reverse=True) and errors[-1] >= 1.0, f"worst first, all >= 1 mm: {message}"


def test_rollout_failure_names_expected_and_final_positions(out_of_reach: RobotSpec) -> None:
    robot = ArmRobot(out_of_reach)
    with pytest.raises(AssertionError) as failure:
        _SmallContract().test_rollout_shapes_and_workspace_clipping(robot, out_of_reach)
    message = str(failure.value)
    assert "corner (x, y) = (+0.600, +0.090)" in message, message
    finals = re.search(r"final \(x, y\) of the 4 candidates: (.*)$", message)
    assert finals is not None and len(re.findall(r"\([^)]*\)", finals[1])) == 4, message

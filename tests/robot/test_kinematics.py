"""Forward kinematics, Jacobian and link poses against pinocchio on the shipped URDFs."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
import torch

from rac_core.build import registered_spec
from rac_core.robot.kinematics import Kinematics, rpy_matrix, yaw_of_rotation
from rac_core.robot.spec import RobotSpec
from rac_core.robot.urdf import load_urdf
from rac_core.robot.variants import RobotVariant

ROBOTS = ("so101", "franka", "ur5")
N_CONFIGS = 1000


def robot_spec(name: str) -> RobotSpec:
    return registered_spec(name)[0]


def random_q(kin: Kinematics, n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return kin.lower + torch.rand(n, kin.dof, generator=g, dtype=torch.float64) * (kin.upper - kin.lower)


class PinocchioReference:
    """World-frame poses and Jacobians from pinocchio for the same spec (base placement applied)."""

    def __init__(self, spec: RobotSpec, urdf: str) -> None:
        self.spec = spec
        self.model = pin.buildModelFromXML(urdf)
        self.data = self.model.createData()
        self.base = pin.SE3(rpy_matrix((0.0, 0.0, spec.base_yaw)), np.array(spec.base_position, dtype=np.float64))

    def q(self, q_arm: np.ndarray, q_gripper: dict[str, float]) -> np.ndarray:
        q = pin.neutral(self.model)
        for name, value in [*zip(self.spec.arm_joints, q_arm), *q_gripper.items()]:
            q[self.model.joints[self.model.getJointId(name)].idx_q] = value
        return q

    def frame(self, q: np.ndarray, name: str) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, q)
        return (self.base * self.data.oMf[self.model.getFrameId(name)]).homogeneous

    def all_frames(self, q: np.ndarray) -> dict[str, np.ndarray]:
        pin.framesForwardKinematics(self.model, self.data, q)
        return {f.name: (self.base * self.data.oMf[i]).homogeneous for i, f in enumerate(self.model.frames)}

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        frame = self.model.getFrameId(self.spec.ee_link)
        jac = pin.computeFrameJacobian(self.model, self.data, q, frame, pin.LOCAL_WORLD_ALIGNED)
        cols = [self.model.joints[self.model.getJointId(n)].idx_v for n in self.spec.arm_joints]
        rb = self.base.rotation
        return np.vstack([rb @ jac[:3, cols], rb @ jac[3:, cols]])


def rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(a.T @ b)))


@pytest.fixture(params=ROBOTS)
def rotated(request) -> RobotSpec:
    """The shipped spec with its base also turned about z, so base placement is fully exercised."""
    return replace(robot_spec(request.param), base_yaw=0.7)


def test_ee_pose_and_jacobian_match_pinocchio(rotated: RobotSpec) -> None:
    kin = Kinematics.from_spec(rotated)
    ref = PinocchioReference(rotated, load_urdf(rotated))
    q = random_q(kin, N_CONFIGS)
    poses, jacobians = kin.ee_pose(q).numpy(), kin.jacobian(q).numpy()
    assert poses.shape == (N_CONFIGS, 4, 4) and jacobians.shape == (N_CONFIGS, 6, kin.dof)
    pos_err = rot_err = jac_err = 0.0
    for i, qi in enumerate(q.numpy()):
        qp = ref.q(qi, {})
        expected = ref.frame(qp, rotated.ee_link)
        pos_err = max(pos_err, float(np.abs(poses[i, :3, 3] - expected[:3, 3]).max()))
        rot_err = max(rot_err, rotation_angle(poses[i, :3, :3], expected[:3, :3]))
        jac_err = max(jac_err, float(np.abs(jacobians[i] - ref.jacobian(qp)).max()))
    assert pos_err < 1e-6 and rot_err < 1e-6 and jac_err < 1e-6, (pos_err, rot_err, jac_err)


def test_link_poses_match_pinocchio_frames(rotated: RobotSpec) -> None:
    kin = Kinematics.from_spec(rotated)
    ref = PinocchioReference(rotated, load_urdf(rotated))
    n = 200
    q = random_q(kin, n, seed=1)
    g = torch.Generator().manual_seed(2)
    closed, opened = torch.tensor(rotated.gripper_closed), torch.tensor(rotated.gripper_open)
    q_gripper = closed + torch.rand(n, len(rotated.gripper_joints), generator=g, dtype=torch.float64) * (opened - closed)
    poses = {k: v.numpy() for k, v in kin.link_poses(q, q_gripper).items()}
    assert set(poses) == set(kin.link_names)
    pos_err = rot_err = 0.0
    for i in range(n):
        expected = ref.all_frames(ref.q(q[i].numpy(), dict(zip(rotated.gripper_joints, q_gripper[i].tolist()))))
        for link, pose in poses.items():
            pos_err = max(pos_err, float(np.abs(pose[i, :3, 3] - expected[link][:3, 3]).max()))
            rot_err = max(rot_err, rotation_angle(pose[i, :3, :3], expected[link][:3, :3]))
    assert pos_err < 1e-6 and rot_err < 1e-6, (pos_err, rot_err)


def test_ee_link_pose_agrees_between_chain_and_tree(rotated: RobotSpec) -> None:
    kin = Kinematics.from_spec(rotated)
    q = random_q(kin, 50, seed=3)
    torch.testing.assert_close(kin.link_poses(q)[rotated.ee_link], kin.ee_pose(q), atol=1e-12, rtol=0)


def test_mimic_joint_follows_its_master() -> None:
    """A Panda spec commanding only finger 1: the URDF <mimic> drives finger 2 to the same opening."""
    spec = replace(
        robot_spec("franka"), gripper_joints=("panda_finger_joint1",), gripper_open=(0.04,), gripper_closed=(0.0,)
    )
    kin = Kinematics.from_spec(spec)
    ref = PinocchioReference(spec, load_urdf(spec))
    q = random_q(kin, 20, seed=4)
    opening = torch.linspace(0.0, 0.04, 20, dtype=torch.float64)[:, None]
    right = kin.link_poses(q, opening)["panda_rightfinger"].numpy()
    for i in range(20):
        w = float(opening[i])
        expected = ref.frame(ref.q(q[i].numpy(), {"panda_finger_joint1": w, "panda_finger_joint2": w}), "panda_rightfinger")
        np.testing.assert_allclose(right[i], expected, atol=1e-9)
    # Without gripper values the fingers are open.
    open_left = kin.link_poses(q[:1])["panda_leftfinger"].numpy()[0]
    np.testing.assert_allclose(open_left, ref.frame(ref.q(q[0].numpy(), {"panda_finger_joint1": 0.04}), "panda_leftfinger"), atol=1e-9)


def test_variant_changes_kinematics_like_pinocchio() -> None:
    spec = robot_spec("so101")
    variant = RobotVariant(name="long_forearm", link_scale={"lower_arm_link": 1.3})
    kin, plain = Kinematics.from_spec(spec, variant), Kinematics.from_spec(spec)
    ref = PinocchioReference(spec, load_urdf(spec, variant))
    q = random_q(kin, 20, seed=5)
    poses = kin.ee_pose(q).numpy()
    for i in range(20):
        np.testing.assert_allclose(poses[i], ref.frame(ref.q(q[i].numpy(), {}), spec.ee_link), atol=1e-9)
    moved = (kin.ee_pose(q)[:, :3, 3] - plain.ee_pose(q)[:, :3, 3]).norm(dim=1)
    assert bool((moved > 1e-3).any())


@pytest.mark.parametrize("name", ROBOTS)
def test_float32_matches_float64(name: str) -> None:
    kin = Kinematics.from_spec(robot_spec(name))
    q = random_q(kin, 100, seed=6)
    pose64, pose32 = kin.ee_pose(q), kin.ee_pose(q.float())
    assert pose32.dtype == torch.float32
    torch.testing.assert_close(pose32.double(), pose64, atol=2e-6, rtol=0)
    torch.testing.assert_close(kin.jacobian(q.float()).double(), kin.jacobian(q), atol=2e-6, rtol=0)
    lp32 = kin.link_poses(q.float())
    for link, pose in kin.link_poses(q).items():
        torch.testing.assert_close(lp32[link].double(), pose, atol=2e-6, rtol=0)


@pytest.mark.parametrize("name", ROBOTS)
def test_jacobian_is_the_derivative_of_the_pose(name: str) -> None:
    """Linear rows = d(position)/dq by autograd; angular rows = vee(dR/dq_j R^T)."""
    kin = Kinematics.from_spec(robot_spec(name))
    q = random_q(kin, 4, seed=7)
    jac = kin.jacobian(q)
    for i in range(4):
        full = torch.autograd.functional.jacobian(lambda x: kin.ee_pose(x[None])[0, :3], q[i])  # [3, 4, J]
        torch.testing.assert_close(full[:, 3], jac[i, :3], atol=1e-10, rtol=0)
        rot = kin.ee_pose(q[i : i + 1])[0, :3, :3]
        omega = torch.einsum("abj,cb->acj", full[:, :3], rot)  # dR/dq_j R^T, skew-symmetric
        vee = torch.stack([omega[2, 1], omega[0, 2], omega[1, 0]])
        torch.testing.assert_close(vee, jac[i, 3:], atol=1e-10, rtol=0)


def test_gradients_pass_gradcheck() -> None:
    kin = Kinematics.from_spec(robot_spec("franka"))
    q = random_q(kin, 3, seed=8).requires_grad_(True)
    fingers = torch.full((3, 2), 0.02, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: kin.ee_pose(x), (q,))
    assert torch.autograd.gradcheck(lambda x: kin.ee_xyzyaw(x), (q,))
    assert torch.autograd.gradcheck(lambda x, f: kin.link_poses(x, f)["panda_leftfinger"], (q, fingers))


@pytest.mark.parametrize("name", ROBOTS)
def test_home_points_down_with_yaw_zero(name: str) -> None:
    spec = robot_spec(name)
    kin = Kinematics.from_spec(spec)
    pose = kin.ee_pose(kin.home[None])[0]
    assert float(pose[2, 2]) < -0.9999  # tool z axis (approach) toward -world z
    x, y, z, yaw = kin.ee_xyzyaw(kin.home[None])[0].tolist()
    low, high = spec.workspace.low, spec.workspace.high
    assert low[0] <= x <= high[0] and low[1] <= y <= high[1] and low[2] <= z <= high[2]
    assert abs(yaw) < 1e-3


def test_yaw_zero_closes_the_grippers_along_world_x() -> None:
    """Same gripper orientation across robots: fingers (Panda, tcp y) and jaw (SO-101, tool x) close along x."""
    closing_axis = {"franka": 1, "so101": 0}
    for name, axis in closing_axis.items():
        r_down = torch.tensor(rpy_matrix(robot_spec(name).ee_down_rpy))
        assert abs(float(r_down[0, axis])) > 0.9999, name
        assert float(r_down[2, 2]) < -0.9999, name


def test_yaw_inverts_the_target_rotation() -> None:
    kin = Kinematics.from_spec(robot_spec("so101"))
    yaw = torch.linspace(-3.1, 3.1, 25, dtype=torch.float64)
    r_down = torch.tensor(rpy_matrix(kin.spec.ee_down_rpy))
    torch.testing.assert_close(yaw_of_rotation(kin.target_rotation(yaw), r_down), yaw, atol=1e-12, rtol=0)


def test_unknown_names_are_reported_with_the_alternatives() -> None:
    spec = robot_spec("ur5")
    with pytest.raises(ValueError, match=r"ee_link 'flange'.*tool0"):
        Kinematics.from_spec(replace(spec, ee_link="flange"))
    bad_joints = (*spec.arm_joints[:-1], "wrist_4_joint")
    with pytest.raises(ValueError, match=r"'wrist_4_joint'.*wrist_3_joint"):
        Kinematics.from_spec(replace(spec, arm_joints=bad_joints))
    with pytest.raises(ValueError, match="base to tip"):
        Kinematics.from_spec(replace(spec, arm_joints=spec.arm_joints[::-1], home=spec.home[::-1]))


def test_bad_joint_values_are_rejected() -> None:
    kin = Kinematics.from_spec(robot_spec("so101"))
    q = kin.home.repeat(4, 1)
    q[2, 1] = math.nan
    q[3, 0] = math.inf
    for fn in (kin.ee_pose, kin.ee_xyzyaw, kin.jacobian, kin.link_poses):
        with pytest.raises(ValueError, match=r"rows \[2, 3\]"):
            fn(q)
    with pytest.raises(ValueError, match=r"shape \[B, 5\]"):
        kin.ee_pose(kin.home)
    with pytest.raises(ValueError, match="q_gripper"):
        kin.link_poses(kin.home[None], torch.zeros(1, 2, dtype=torch.float64))

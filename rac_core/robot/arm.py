"""ArmRobot: the RobotModel every robot plugin gets from its RobotSpec.

It is the paper's analytical robot dynamics P_r: for B candidate action sequences it clips each
end-effector target to the workspace, solves IK warm-started from the previous step, and renders the
robot's masks in every camera from the resulting joints (batched torch renderer).

:class:`LearnedArmRobot` is the same robot with the IK step replaced by a transition learned from
recorded episodes (:mod:`rac_core.robot.learned_dynamics`); a robot config selects it with
``dynamics: {checkpoint: PATH}``, for every spec-based robot kind alike.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, Callable, Protocol, runtime_checkable

import torch
from pydantic import BaseModel, ConfigDict, Field

from rac_core.camera import Camera
from rac_core.protocols import RobotRollout, RobotState
from rac_core.registry import BuildContext, ComponentConfig, Register
from rac_core.robot.ik import solve_ik
from rac_core.robot.kinematics import Kinematics
from rac_core.robot.learned_dynamics import LearnedDynamics, load_dynamics
from rac_core.robot.mask_renderer import TorchMaskRenderer
from rac_core.robot.raster import Scan, resolve_scan
from rac_core.robot.spec import RobotSpec
from rac_core.robot.variants import RobotVariant

__all__ = ["VariantConfig", "DynamicsConfig", "RobotConfig", "ArmRobot", "LearnedArmRobot", "SimulatedRobot", "register_arm"]


class VariantConfig(BaseModel):
    """Appearance / morphology change of a robot (the paper's recoloured and lengthened arms).

    Attributes:
        name: label stored with data collected from it.
        colour: RGBA in [0, 1] for every robot geom.
        link_colours: URDF link name -> RGBA, applied after ``colour``.
        link_scale: URDF link name -> length factor (> 0), e.g. ``{lower_arm_link: 1.3}``.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = "custom"
    colour: tuple[float, float, float, float] | None = None
    link_colours: dict[str, tuple[float, float, float, float]] = Field(default_factory=dict)
    link_scale: dict[str, float] = Field(default_factory=dict)

    def to_variant(self) -> RobotVariant:
        return RobotVariant(name=self.name, colour=self.colour, link_colours=self.link_colours, link_scale=self.link_scale)


class DynamicsConfig(BaseModel):
    """A learned robot dynamics P_r in place of IK (see :class:`LearnedArmRobot`).

    Attributes:
        checkpoint: weights written by ``rac robot train-dynamics`` (:func:`save_dynamics
            <rac_core.robot.learned_dynamics.save_dynamics>`) for this robot kind and variant.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    checkpoint: Path


class RobotConfig(ComponentConfig):
    """Config shared by every arm robot kind.

    Attributes:
        variant: optional colour / link-length change, applied to the simulated robot and its masks.
        mask_tolerance_px: how far the torch mask renderer may simplify the robot's meshes, pixels
            (0: not at all; larger: faster, rougher); default: the robot's own
            (:attr:`RobotSpec.mask_tolerance_px`).
        ik_iterations: IK iterations per attempt.
        dynamics: None (the default): the analytical P_r (IK); ``{checkpoint: PATH}``: the learned
            transition in that file (:class:`LearnedArmRobot`); ``ik_iterations`` is then unused.
    """

    variant: VariantConfig | None = None
    mask_tolerance_px: float | None = Field(None, ge=0)
    ik_iterations: int = Field(60, ge=1)
    dynamics: DynamicsConfig | None = None


@runtime_checkable
class SimulatedRobot(Protocol):
    """A robot model with the spec (and variant) it was built from, so rac's tabletop can simulate
    it: what :class:`ArmRobot` is, and what the episode environment and the ``simulator`` world
    model need.

    Attributes:
        spec: the robot.
        variant: its appearance / morphology variant (None: as specified).
    """

    spec: RobotSpec
    variant: RobotVariant | None


class ArmRobot:
    """A robot arm from its spec: kinematics, IK, masks and workspace normalisation.

    Args:
        spec: the robot.
        variant: appearance / morphology variant.
        device: where rollouts and masks are computed.
        mask_tolerance_px: see :class:`RobotConfig`.
        ik_iterations: see :class:`RobotConfig`.
        mask_scan: the mask rasteriser's scan (:func:`~rac_core.robot.raster.resolve_scan`; None: the
            device's default, ``compiled`` on the CPU).
    """

    def __init__(
        self,
        spec: RobotSpec,
        variant: RobotVariant | None = None,
        *,
        device: torch.device | str = "cpu",
        mask_tolerance_px: float | None = None,
        ik_iterations: int = 60,
        mask_scan: Scan | None = None,
    ) -> None:
        self.spec = spec
        self.variant = variant
        self.name = spec.name
        self.dof = spec.dof
        self.device = torch.device(device)
        self.kinematics = Kinematics.from_spec(spec, variant)
        self.mask_tolerance_px = spec.mask_tolerance_px if mask_tolerance_px is None else mask_tolerance_px
        self.ik_iterations = ik_iterations
        self.mask_scan = resolve_scan(mask_scan, self.device)
        self._renderers: dict[tuple[Any, ...], TorchMaskRenderer] = {}
        self._gripper_open = torch.tensor(spec.gripper_open, dtype=torch.float64)
        self._gripper_closed = torch.tensor(spec.gripper_closed, dtype=torch.float64)

    @classmethod
    def from_config(cls, spec: RobotSpec, config: RobotConfig, context: BuildContext) -> "ArmRobot":
        """The robot of ``config``: analytical, or :class:`LearnedArmRobot` when ``config.dynamics`` is set.

        Raises:
            DynamicsCheckpointError: the dynamics file is missing, unreadable or for another robot.
        """
        variant = config.variant.to_variant() if config.variant else None
        if config.dynamics is not None:
            dynamics = load_dynamics(config.dynamics.checkpoint, map_location=context.device)
            return LearnedArmRobot(spec, dynamics, variant, device=context.device, mask_tolerance_px=config.mask_tolerance_px)
        return cls(
            spec,
            variant,
            device=context.device,
            mask_tolerance_px=config.mask_tolerance_px,
            ik_iterations=config.ik_iterations,
        )

    # ------------------------------------------------------------------ state helpers
    def gripper_joints(self, gripper: torch.Tensor) -> torch.Tensor:
        """Finger joint positions ``[..., G]`` for gripper commands ``[...]`` in [0, 1] (0 open)."""
        g = gripper.clamp(0.0, 1.0)[..., None]
        open_, closed = self._gripper_open.to(g), self._gripper_closed.to(g)
        return open_ + g * (closed - open_)

    def normalise(self, ee_pose: torch.Tensor) -> torch.Tensor:
        """``ee_pose [..., 4]`` (x, y, z, yaw) -> xyz in [0, 1] by the workspace, yaw unchanged."""
        return torch.cat([self.spec.workspace.normalise(ee_pose[..., :3]), ee_pose[..., 3:4]], dim=-1)

    def ee_state(self, ee_pose: torch.Tensor, gripper: torch.Tensor) -> torch.Tensor:
        """Normalised state ``[..., 5]``: :meth:`normalise` of ``ee_pose [..., 4]`` plus the gripper ``[...]``."""
        return torch.cat([self.normalise(ee_pose), gripper[..., None].to(ee_pose)], dim=-1)

    def state_from_joints(self, joint_positions: torch.Tensor, gripper: torch.Tensor) -> RobotState:
        """The :class:`RobotState` of joints ``[J]`` (or ``[B, J]``) and gripper command ``[]`` (``[B]``)."""
        q = joint_positions.to(torch.float64)
        ee = self.kinematics.ee_xyzyaw(q.reshape(-1, self.dof)).reshape(*q.shape[:-1], 4)
        return RobotState(joint_positions=joint_positions, ee_pose=ee.to(joint_positions.dtype), gripper=gripper)

    def targets(self, ee_pose: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Next end-effector targets ``[B, 4]`` from poses ``[B, 4]`` and actions ``[B, A]``, clipped.

        A = 2 moves (x, y) at the current height and yaw (pushing); A = 5 is (dx, dy, dz, dyaw, gripper).
        """
        if action.shape[-1] not in (2, 5):
            raise ValueError(f"actions have 2 (dx, dy) or 5 (dx, dy, dz, dyaw, gripper) dimensions, got {action.shape[-1]}")
        delta = torch.zeros_like(ee_pose)
        delta[:, : min(4, action.shape[-1])] = action[:, :4]
        target = ee_pose + delta
        xyz = self.spec.workspace.clip(target[:, :3])
        low, high = self.spec.yaw_limits
        yaw = target[:, 3].clamp(low, high)
        return torch.cat([xyz, yaw[:, None]], dim=1)

    # ------------------------------------------------------------------ RobotModel
    def rollout(self, state: RobotState, actions: torch.Tensor, cameras: list[Camera]) -> RobotRollout:
        """Apply ``actions [B, T, A]`` from ``state``: targets, IK, masks ``[B, T, V, H, W]``."""
        if actions.ndim != 3:
            raise ValueError(f"actions must be [B, T, A], got shape {tuple(actions.shape)}")
        if not torch.isfinite(actions).all():
            bad = torch.nonzero(~torch.isfinite(actions).all(dim=-1))[:5].tolist()
            raise ValueError(f"actions contain NaN or inf at [b, t] = {bad}")
        B, T, A = actions.shape
        acts = actions.to(torch.float64)
        q = state.joint_positions.to(torch.float64).reshape(1, self.dof).expand(B, self.dof).contiguous()
        ee = state.ee_pose.to(torch.float64).reshape(1, 4).expand(B, 4)
        gripper = torch.as_tensor(state.gripper, dtype=torch.float64).reshape(1).expand(B)
        poses, joints, grippers, reachable = [], [], [], []
        for t in range(T):
            target = self.targets(ee, acts[:, t])
            command = acts[:, t, 4].clamp(0.0, 1.0) if A == 5 else gripper
            q, reached = self.step_joints(q, ee, gripper, target, command)
            ee = self.kinematics.ee_xyzyaw(q)
            gripper = command
            poses.append(ee)
            joints.append(q)
            grippers.append(gripper)
            reachable.append(reached)
        ee_pose = torch.stack(poses, 1)  # [B, T, 4]
        joint_positions = torch.stack(joints, 1)  # [B, T, J]
        gripper_t = torch.stack(grippers, 1)  # [B, T]
        masks = self.masks(joint_positions.reshape(B * T, self.dof), gripper_t.reshape(B * T), cameras)
        dtype = actions.dtype
        return RobotRollout(
            ee_pose=ee_pose.to(dtype),
            ee_state=self.ee_state(ee_pose, gripper_t).to(dtype),
            joint_positions=joint_positions.to(dtype),
            masks=masks.reshape(B, T, *masks.shape[1:]),
            reachable=torch.stack(reachable, 1),
        )

    def step_joints(
        self, q: torch.Tensor, ee_pose: torch.Tensor, gripper: torch.Tensor, target: torch.Tensor, command: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """One step of P_r in joint space: the joints ``[B, J]`` that reach ``target [B, 4]`` from ``q [B, J]``,
        and whether they do ``[B]`` bool. Here IK, warm-started at ``q``.

        Args:
            q: [B, J] current joints (float64).
            ee_pose: [B, 4] their end-effector pose.
            gripper: [B] current gripper command.
            target: [B, 4] the clipped end-effector target (:meth:`targets`).
            command: [B] the gripper command after the action.
        """
        ik = solve_ik(self.kinematics, target, q, max_iterations=self.ik_iterations)
        return ik.q, ik.converged

    def masks(self, joint_positions: torch.Tensor, gripper: torch.Tensor, cameras: list[Camera]) -> torch.Tensor:
        """Robot masks ``[B, V, H, W]`` bool of joints ``[B, J]`` and gripper commands ``[B]``."""
        renderer = self.renderer(cameras)
        q = joint_positions.to(device=self.device, dtype=torch.float32)
        return renderer.render_joints(q, self.gripper_joints(gripper.to(q)))

    def renderer(self, cameras: list[Camera]) -> TorchMaskRenderer:
        """The torch mask renderer for these cameras (built once per camera set and :attr:`mask_scan`)."""
        key = (self.mask_scan, *((c.name, c.width, c.height, c.K.tobytes(), c.world_to_camera.tobytes()) for c in cameras))
        if key not in self._renderers:
            self._renderers[key] = TorchMaskRenderer(
                self.spec,
                cameras,
                self.variant,
                tolerance_px=self.mask_tolerance_px,
                device=self.device,
                scan=self.mask_scan,
            )
        return self._renderers[key]


class LearnedArmRobot(ArmRobot):
    """An :class:`ArmRobot` whose joint step is a learned transition instead of IK.

    Targets (workspace and yaw clipping), end-effector poses (forward kinematics of the predicted
    joints), normalised states and masks (the torch renderer) are the analytical robot's; only
    :meth:`step_joints` differs. Predicted joints outside the joint limits are clamped into them and
    that step is marked not ``reachable``; every other step is reachable.

    Args:
        spec: the robot.
        dynamics: the trained transition (:func:`~rac_core.robot.learned_dynamics.load_dynamics`).
        variant: appearance / morphology variant; must be the one the transitions were recorded on.
        device: where the network, rollouts and masks run.
        mask_tolerance_px: see :class:`RobotConfig`.

    Raises:
        DynamicsCheckpointError: ``dynamics`` were trained on another robot, joint set or variant.
    """

    def __init__(
        self,
        spec: RobotSpec,
        dynamics: LearnedDynamics,
        variant: RobotVariant | None = None,
        *,
        device: torch.device | str = "cpu",
        mask_tolerance_px: float | None = None,
    ) -> None:
        super().__init__(spec, variant, device=device, mask_tolerance_px=mask_tolerance_px)
        dynamics.check_robot(spec, variant.name if variant else "default")
        self.dynamics = dynamics.to(self.device)
        self._warned_outside_data = False

    def rollout(self, state: RobotState, actions: torch.Tensor, cameras: list[Camera]) -> RobotRollout:
        """As :meth:`ArmRobot.rollout`; warns once when ``state`` lies outside the training data,
        where the learned step extrapolates (a push start outside the data's hand yaw: 0/20)."""
        if not self._warned_outside_data:
            ee = state.ee_pose.to(torch.float64).reshape(1, 4)
            gripper = torch.as_tensor(state.gripper, dtype=torch.float64).reshape(1)
            far = self.dynamics.outside_data(state.joint_positions.to(torch.float64), self.ee_state(ee, gripper)[0])
            if far:
                self._warned_outside_data = True
                where = f" ({self.dynamics.path})" if self.dynamics.path else ""
                warnings.warn(
                    f"the learned P_r{where} plans from a state outside its training data: {'; '.join(far)}; "
                    "its predictions there are extrapolations: record training episodes from such starts",
                    RuntimeWarning,
                    stacklevel=2,
                )
        return super().rollout(state, actions, cameras)

    def step_joints(
        self, q: torch.Tensor, ee_pose: torch.Tensor, gripper: torch.Tensor, target: torch.Tensor, command: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The learned step from ``q [B, J]`` toward ``target [B, 4]``, clamped to the joint limits, and
        ``[B]`` False where the prediction left them (or was not finite: then the joints stay at ``q``)."""
        action = torch.cat([target - ee_pose, command[:, None].to(target)], dim=1)  # what is left of the action after clipping
        q_next = self.dynamics.next_joints(q, self.ee_state(ee_pose, gripper), action)
        finite = torch.isfinite(q_next).all(dim=1)
        q_next = torch.where(finite[:, None], q_next, q)
        lower, upper = self.kinematics.lower.to(q_next), self.kinematics.upper.to(q_next)
        inside = ((q_next >= lower) & (q_next <= upper)).all(dim=1)
        return torch.minimum(torch.maximum(q_next, lower), upper), inside & finite


def register_arm(register: Register, spec: RobotSpec, config: type[RobotConfig] = RobotConfig) -> None:
    """Register ``spec`` as a robot kind (what a robot plugin's hook calls)."""
    factory: Callable[[Any, BuildContext], ArmRobot] = lambda cfg, ctx: ArmRobot.from_config(spec, cfg, ctx)  # noqa: E731
    register(spec.name, config, factory, description=spec.description or f"robot arm {spec.name}")

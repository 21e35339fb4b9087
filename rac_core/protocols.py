"""The four component protocols and the small data types they exchange.

Shape letters used throughout rac: B batch (candidate action sequences), T time (planning horizon),
V view (camera), H height, W width, J arm joints, G gripper joints, A action dimension.

Image convention: uint8 [..., H, W, 3] at the edges (environment, files); float [..., 3, H, W] in
[0, 1] inside models. :func:`rac_core.images.to_model` / ``to_uint8`` convert in one place.

Action convention: an action is an end-effector displacement ``(dx, dy, dz, dyaw, gripper)`` in metres
and radians in the world frame; ``gripper`` is an absolute command in [0, 1] (0 open, 1 closed).
Pushing uses the first two entries (A = 2) at a fixed height.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, runtime_checkable

import numpy as np
import torch

from rac_core.camera import Camera
from rac_core.images import to_model
from rac_core.world_memory import WorldMemory

__all__ = [
    "RobotState",
    "SimState",
    "Observation",
    "Goal",
    "RobotRollout",
    "Prediction",
    "ActionBounds",
    "Objective",
    "RobotModel",
    "WorldModel",
    "Cost",
    "Planner",
    "ContractError",
]


class ContractError(RuntimeError):
    """A component returned something its protocol rules out (wrong type, shape or non-finite values).

    The message names the component and what it returned; it is a defect of that component (often a
    plugin), never of the user's input.
    """


@dataclass
class RobotState:
    """Proprioceptive state of one robot, or a batch of them (leading dims ``...``).

    Attributes:
        joint_positions: [..., J] arm joints, radians/metres, in the robot's ``arm_joints`` order.
        ee_pose: [..., 4] end-effector (x, y, z, yaw) in the world frame.
        gripper: [...] gripper command in [0, 1] (0 open, 1 closed).
    """

    joint_positions: torch.Tensor
    ee_pose: torch.Tensor
    gripper: torch.Tensor


@dataclass(frozen=True)
class SimState:
    """A full simulator state to restore later (rac's MuJoCo tabletop takes and restores it).

    Attributes:
        physics: MuJoCo's ``mjSTATE_INTEGRATION`` vector: time, positions, velocities, actuator
            commands and the solver's warm start, everything the next physics step reads.
        gripper: the gripper command in [0, 1].
    """

    physics: np.ndarray
    gripper: float


@dataclass
class Observation:
    """What the controller sees at one time step.

    Attributes:
        images: [V, H, W, 3] uint8 RGB, one per camera, in the order of the controller's cameras.
        robot_state: the robot's current state (unbatched).
        depth: optional [V, H, W] float metres (camera z), used to refine robot masks.
        robot_masks: optional [V, H, W] bool robot pixels; the controller renders them from the
            robot state when absent.
        sim_state: the simulator state the observation was taken in, beside it when it comes
            from rac's MuJoCo tabletop; only the ground-truth ``simulator`` world model reads it.
        world_memory: optional :class:`~rac_core.world_memory.WorldMemory` of the V views: the
            world last seen at each pixel in this episode's frames up to this one; the controller
            keeps it when absent. Robot-aware world models with ``world_memory`` read it.
    """

    images: torch.Tensor
    robot_state: RobotState
    depth: torch.Tensor | None = None
    robot_masks: torch.Tensor | None = None
    sim_state: SimState | None = None
    world_memory: WorldMemory | None = None


@dataclass
class Goal:
    """What the controller should achieve.

    Attributes:
        images: [V, H, W, 3] uint8 goal images; rac's goals show the world without the robot.
        ee_pose: optional [4] goal end-effector (x, y, z, yaw), used by costs with a robot term.
        exclusion_mask: optional [V, H, W] bool pixels to ignore in the goal (e.g. a human arm).
        gripper: optional goal gripper command in [0, 1] (0 open, 1 closed), used by costs with a
            robot term (a pick goal: the hand closed on the object).
    """

    images: torch.Tensor
    ee_pose: torch.Tensor | None = None
    exclusion_mask: torch.Tensor | None = None
    gripper: float | None = None


@dataclass
class RobotRollout:
    """The analytical robot dynamics P_r applied to B candidate action sequences.

    Attributes:
        ee_pose: [B, T, 4] end-effector (x, y, z, yaw) after each action, clipped to the workspace.
        ee_state: [B, T, 5] normalised state (x, y, z in [0, 1] by the workspace, yaw, gripper).
        joint_positions: [B, T, J] joints reached by IK.
        masks: [B, T, V, H, W] bool robot masks per camera.
        reachable: [B, T] bool, False where IK could not reach the clipped target.
    """

    ee_pose: torch.Tensor
    ee_state: torch.Tensor
    joint_positions: torch.Tensor
    masks: torch.Tensor
    reachable: torch.Tensor


@dataclass
class Prediction:
    """A world model's prediction for B candidate action sequences.

    Attributes:
        images: [B, T, V, 3, H, W] float predicted images in [0, 1].
        robot: the robot rollout the prediction was conditioned on (masks, ee poses).
        start_images: optional [V, 3, H, W] float observed images the rollout starts from, so
            costs can tell what the camera saw of pixels the predicted robot hides (see
            :func:`rac_core.occlusion.fill_hidden_pixels`); world models set them with
            :meth:`starting_at`.
        start_masks: optional [V, H, W] bool robot pixels of ``start_images``.
        start_memory: optional world memory of the V views up to the start frame
            (``observation.world_memory``): what the camera saw earlier of the pixels the robot
            hides in ``start_images``.
        members: optional [M, B, T, V, 3, H, W] the predictions of an ensemble's M members
            (:mod:`rac_core.world_models.ensemble`), ``images`` being their mean. The controller then
            scores each member's images and averages the M costs of a candidate; costs need not know.
    """

    images: torch.Tensor
    robot: RobotRollout
    start_images: torch.Tensor | None = None
    start_masks: torch.Tensor | None = None
    start_memory: WorldMemory | None = None
    members: torch.Tensor | None = None

    @classmethod
    def starting_at(cls, observation: Observation, images: torch.Tensor, robot: RobotRollout) -> "Prediction":
        """The prediction ``images [B, T, V, 3, H, W]`` of a rollout from ``observation``: its
        images in model space as ``start_images``, its ``robot_masks`` (None when it has none)
        as ``start_masks`` and its ``world_memory`` as ``start_memory``, on the device of ``images``."""
        device = images.device
        start = to_model(observation.images, images.dtype).to(device)
        masks = None if observation.robot_masks is None else observation.robot_masks.bool().to(device)
        memory = observation.world_memory
        if memory is not None:
            memory = WorldMemory(memory.colours.to(device, images.dtype), memory.known.to(device))
        return cls(images=images, robot=robot, start_images=start, start_masks=masks, start_memory=memory)


@dataclass(frozen=True)
class ActionBounds:
    """Per-dimension bounds of one action, each [A]; ``low == high`` holds a dimension fixed."""

    low: torch.Tensor
    high: torch.Tensor

    def __post_init__(self) -> None:
        if self.low.shape != self.high.shape or self.low.ndim != 1:
            raise ValueError(f"action bounds must be two [A] tensors, got {tuple(self.low.shape)} and {tuple(self.high.shape)}")
        if not bool(torch.all(self.low <= self.high)):
            raise ValueError(f"action bounds need low <= high on every dimension, got low={self.low.tolist()} high={self.high.tolist()}")

    @property
    def dim(self) -> int:
        return int(self.low.shape[0])


Objective = Callable[[torch.Tensor], torch.Tensor]
"""``objective(actions [B, T, A]) -> cost [B]``: all a planner ever sees."""


@runtime_checkable
class RobotModel(Protocol):
    """A robot arm: its analytical dynamics P_r and its pixels.

    Attributes:
        name: registry name.
        dof: number of arm joints J.
    """

    name: str
    dof: int

    def rollout(self, state: RobotState, actions: torch.Tensor, cameras: list[Camera]) -> RobotRollout:
        """Apply B candidate action sequences ``actions [B, T, A]`` from one ``state``: clip, IK, masks."""
        ...

    def masks(self, joint_positions: torch.Tensor, gripper: torch.Tensor, cameras: list[Camera]) -> torch.Tensor:
        """Robot masks ``[B, V, H, W]`` bool for joints ``[B, J]`` and gripper ``[B]``."""
        ...

    def normalise(self, ee_pose: torch.Tensor) -> torch.Tensor:
        """Map ``ee_pose [..., 4]`` to the normalised state ``[..., 4]`` (xyz in [0, 1] by the workspace)."""
        ...


@runtime_checkable
class WorldModel(Protocol):
    """The learned (or simulated) world dynamics P_w.

    Attributes:
        action_dim: A, the action size it was trained on.
        image_size: (W, H) it predicts at.
    """

    action_dim: int
    image_size: tuple[int, int]

    def predict(self, observation: Observation, actions: torch.Tensor, robot: RobotRollout) -> Prediction:
        """Predict images for ``actions [B, T, A]`` from one observation, given the robot's rollout."""
        ...

    def close(self) -> None:
        """Release what the model holds (a renderer, worker threads); may be called more than once."""
        ...


@runtime_checkable
class Cost(Protocol):
    """Scores predictions against a goal; lower is better."""

    def __call__(self, prediction: Prediction, goal: Goal) -> torch.Tensor:
        """Cost ``[B]`` of each candidate."""
        ...


@runtime_checkable
class Planner(Protocol):
    """Optimises action sequences against an objective; knows nothing about images or robots.

    Attributes:
        horizon: T, the length of the planned sequence.
    """

    horizon: int

    def plan(self, objective: Objective, bounds: ActionBounds) -> torch.Tensor:
        """Best action sequence ``[T, A]`` found; may warm-start from the previous call."""
        ...

    def reset(self) -> None:
        """Forget any warm-start state (call at the start of an episode)."""
        ...

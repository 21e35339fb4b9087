"""The robot-aware cost: ``ee_weight * ||ee - ee_goal|| + squared pixel error over world pixels``."""

from __future__ import annotations

import math
from typing import Literal

import torch
from pydantic import Field, model_validator

from rac_core.images import goal_images_for
from rac_core.occlusion import NeverSeen, fill_hidden_pixels
from rac_core.protocols import Goal, Prediction
from rac_core.registry import BuildContext, ComponentConfig

__all__ = ["RobotAwareCostConfig", "RobotAwareCost"]

Steps = Literal["last", "all"]
Hidden = Literal["exclude", "last_seen"]


class RobotAwareCostConfig(ComponentConfig):
    """Config of the ``ra`` cost (the paper's Eq. for the robot-aware cost, lambda = ``ee_weight``).

    Attributes:
        ee_weight: weight of the end-effector term; 0 (pushing) gives the world-only cost, > 0 needs
            goals with an ``ee_pose``.
        yaw_weight: metres of end-effector error one radian of yaw error counts as (0: position
            only, the paper's term); a grasp needs the fingers turned to the object's faces.
        gripper_weight: metres of end-effector error a wrong gripper command (open vs closed)
            counts as, for goals that give a ``gripper``; far above any reachable position error
            by default, so the goal's gripper state is met first.
        steps: ``"last"`` scores the final predicted step only; ``"all"`` sums the per-step costs.
        hidden: world pixels under the predicted robot: ``"exclude"`` drops them (the paper's
            cost); ``"last_seen"`` scores them with the value they had when last visible
            (:func:`rac_core.occlusion.fill_hidden_pixels`), so hiding the object or its goal
            under the hand is no longer cheap; needs the controller's start frame.
        never_seen: with ``hidden="last_seen"``, the pixels hidden at the start and never seen
            before: ``"exclude"`` drops them; ``"inpaint"`` scores them with the start frame
            inpainted from the world around them, so a start with the hand over the object or its
            goal does not make every move that uncovers them look worse than holding still.
    """

    kind: str = "ra"
    ee_weight: float = Field(0.0, ge=0.0)
    yaw_weight: float = Field(0.0, ge=0.0)
    gripper_weight: float = Field(0.1, ge=0.0)
    steps: Steps = "last"
    hidden: Hidden = "exclude"
    never_seen: NeverSeen = "exclude"

    @model_validator(mode="after")
    def _never_seen_needs_last_seen(self) -> "RobotAwareCostConfig":
        if self.never_seen != "exclude" and self.hidden != "last_seen":
            raise ValueError(f"never_seen: {self.never_seen} needs hidden: last_seen (with hidden: {self.hidden} no hidden pixel is filled)")
        return self


class RobotAwareCost:
    """Scores the robot and the world separately, so the robot's pixels never count.

    Per candidate and step the world term is the squared RGB error summed over world pixels, divided
    by ``3 x`` their number, i.e. the mean squared error over world pixels; with no robot and no
    exclusion mask it equals the ``pixel`` cost. World pixels are those outside both the predicted
    robot mask and the goal's exclusion mask (the robot or a human arm in the goal image); with
    ``hidden="last_seen"`` pixels under the predicted robot count with their last visible value
    and only never-seen ones are dropped. A step whose pixels are all excluded has a world term
    of 0. The robot term is the Euclidean distance between predicted and goal end-effector
    positions (x, y, z), in metres, plus ``yaw_weight`` times the yaw error (radians, wrapped) and,
    when the goal gives a gripper command, ``gripper_weight`` times the gripper error.
    """

    def __init__(
        self,
        ee_weight: float = 0.0,
        steps: Steps = "last",
        hidden: Hidden = "exclude",
        yaw_weight: float = 0.0,
        gripper_weight: float = 0.1,
        never_seen: NeverSeen = "exclude",
    ) -> None:
        for name, value in (("ee_weight", ee_weight), ("yaw_weight", yaw_weight), ("gripper_weight", gripper_weight)):
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value}")
        if hidden not in ("exclude", "last_seen"):
            raise ValueError(f"hidden must be 'exclude' or 'last_seen', got {hidden!r}")
        if never_seen not in ("exclude", "inpaint"):
            raise ValueError(f"never_seen must be 'exclude' or 'inpaint', got {never_seen!r}")
        if never_seen != "exclude" and hidden != "last_seen":
            raise ValueError(f"never_seen={never_seen!r} needs hidden='last_seen'")
        self.ee_weight = ee_weight
        self.yaw_weight = yaw_weight
        self.gripper_weight = gripper_weight
        self.steps = steps
        self.hidden = hidden
        self.never_seen = never_seen

    @property
    def fills_hidden(self) -> bool:
        """True when hidden pixels are filled over the whole rollout (a wrapping cost fills first)."""
        return self.hidden == "last_seen"

    @classmethod
    def from_config(cls, config: RobotAwareCostConfig, context: BuildContext) -> "RobotAwareCost":
        return cls(
            ee_weight=config.ee_weight,
            steps=config.steps,
            hidden=config.hidden,
            yaw_weight=config.yaw_weight,
            gripper_weight=config.gripper_weight,
            never_seen=config.never_seen,
        )

    def __call__(self, prediction: Prediction, goal: Goal) -> torch.Tensor:
        """Cost ``[B]``.

        Uses ``prediction.images [B, T, V, 3, H, W]``, ``prediction.robot.masks [B, T, V, H, W]``,
        ``prediction.robot.ee_pose [B, T, 4]`` (only when ``ee_weight > 0``) and the goal's
        ``images [V, H, W, 3]``, ``exclusion_mask [V, H, W]``, ``ee_pose [4]`` and ``gripper``
        (with ``ee_weight > 0``, ``prediction.robot.ee_state [B, T, 5]`` for it); with
        ``hidden="last_seen"`` also ``prediction.start_images`` and ``start_masks``.
        """
        images = prediction.images
        target = goal_images_for(images, goal.images)  # [V, 3, H, W]
        masks = prediction.robot.masks
        if tuple(masks.shape) != tuple(images.shape[:3] + images.shape[4:]):
            raise ValueError(
                f"robot masks have shape {tuple(masks.shape)} but predicted images {tuple(images.shape)} "
                f"need masks [B, T, V, H, W] = {list(images.shape[:3] + images.shape[4:])}"
            )
        if self.fills_hidden:
            prediction = fill_hidden_pixels(prediction, self.never_seen)
            images, masks = prediction.images, prediction.robot.masks
        steps = slice(-1, None) if self.steps == "last" else slice(None)
        images, excluded = images[:, steps], masks[:, steps].bool()
        if goal.exclusion_mask is not None:
            excluded = excluded | _exclusion_mask(goal.exclusion_mask, target).to(images.device)

        # Zero the excluded pixels of the difference in place (it is a fresh tensor): one pass, no float mask.
        difference = images - target  # [B, S, V, 3, H, W]
        difference.masked_fill_(excluded.unsqueeze(3), 0.0)
        squared = torch.linalg.vector_norm(difference.flatten(2), dim=2).square()  # [B, S]
        pixels = excluded.flatten(2).logical_not().sum(dim=2).to(images.dtype)  # world pixels [B, S]
        per_step = squared / (3.0 * pixels.clamp_min(1.0))
        if self.ee_weight > 0:
            per_step = per_step + self.ee_weight * self._robot_term(prediction, goal)[:, steps]
        return per_step.sum(dim=1)

    def _robot_term(self, prediction: Prediction, goal: Goal) -> torch.Tensor:
        """End-effector error ``[B, T]`` in metres: position, weighted yaw and gripper errors."""
        robot = prediction.robot
        batch_time = prediction.images.shape[:2]
        term = _ee_distance(robot.ee_pose, goal, batch_time)
        if self.yaw_weight > 0:
            error = robot.ee_pose[..., 3] - goal.ee_pose[3].to(robot.ee_pose)  # type: ignore[union-attr]
            term = term + self.yaw_weight * torch.remainder(error + math.pi, 2 * math.pi).sub(math.pi).abs()
        if goal.gripper is not None and self.gripper_weight > 0:
            if tuple(robot.ee_state.shape) != (*batch_time, 5):
                raise ValueError(
                    f"the goal gives a gripper command but predicted ee_state has shape {tuple(robot.ee_state.shape)}, "
                    f"expected [B, T, 5] = {[*batch_time, 5]}"
                )
            term = term + self.gripper_weight * (robot.ee_state[..., 4] - float(goal.gripper)).abs()
        return term



def _exclusion_mask(mask: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The goal's exclusion mask ``[V, H, W]`` as bool, checked against the goal images ``[V, 3, H, W]``."""
    expected = (target.shape[0], *target.shape[2:])
    if tuple(mask.shape) != expected:
        raise ValueError(f"goal exclusion_mask has shape {tuple(mask.shape)}, expected [V, H, W] = {list(expected)}")
    return mask.bool()


def _ee_distance(ee_pose: torch.Tensor, goal: Goal, batch_time: torch.Size) -> torch.Tensor:
    """Euclidean distance ``[B, T]`` between predicted and goal end-effector positions."""
    if goal.ee_pose is None:
        raise ValueError(
            "the ra cost has ee_weight > 0 but the goal has no ee_pose; give Goal.ee_pose or set ee_weight: 0"
        )
    if tuple(ee_pose.shape) != (*batch_time, 4):
        raise ValueError(f"predicted ee_pose has shape {tuple(ee_pose.shape)}, expected [B, T, 4] = {[*batch_time, 4]}")
    if tuple(goal.ee_pose.shape) != (4,):
        raise ValueError(f"goal ee_pose has shape {tuple(goal.ee_pose.shape)}, expected [4] (x, y, z, yaw)")
    target = goal.ee_pose[:3].to(ee_pose.device, ee_pose.dtype)
    return torch.linalg.vector_norm(ee_pose[..., :3] - target, dim=-1)

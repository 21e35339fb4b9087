"""What every cost kind must satisfy, checked on random predictions built from the protocol dataclasses."""

from __future__ import annotations

import re
from typing import Any, ClassVar

import pytest
import torch

from rac_core.images import to_model, to_uint8
from rac_core.protocols import Goal, Prediction, RobotRollout
from rac_core.testing.contract import ComponentContract

__all__ = ["CostContract", "make_prediction", "make_goal"]


def make_prediction(
    generator: torch.Generator,
    batch: int,
    steps: int,
    views: int,
    height: int,
    width: int,
    *,
    mask_fraction: float = 0.3,
    joints: int = 7,
) -> Prediction:
    """Random prediction: images ``[B, T, V, 3, H, W]`` in [0, 1], masks covering ~``mask_fraction``,
    and a random observed start frame ``[V, 3, H, W]`` with its robot mask ``[V, H, W]``."""
    images = torch.rand(batch, steps, views, 3, height, width, generator=generator)
    masks = torch.rand(batch, steps, views, height, width, generator=generator) < mask_fraction
    ee_pose = torch.rand(batch, steps, 4, generator=generator) * 0.3 - 0.15
    robot = RobotRollout(
        ee_pose=ee_pose,
        ee_state=torch.rand(batch, steps, 5, generator=generator),
        joint_positions=torch.rand(batch, steps, joints, generator=generator),
        masks=masks,
        reachable=torch.ones(batch, steps, dtype=torch.bool),
    )
    start_images = torch.rand(views, 3, height, width, generator=generator)
    start_masks = torch.rand(views, height, width, generator=generator) < mask_fraction
    return Prediction(images=images, robot=robot, start_images=start_images, start_masks=start_masks)


def make_goal(generator: torch.Generator, views: int, height: int, width: int) -> Goal:
    """Random goal: uint8 images ``[V, H, W, 3]`` and an end-effector pose ``[4]``."""
    images = torch.randint(0, 256, (views, height, width, 3), generator=generator, dtype=torch.uint8)
    return Goal(images=images, ee_pose=torch.rand(4, generator=generator) * 0.3 - 0.15)


def _candidate(prediction: Prediction, index: int) -> Prediction:
    """Candidate ``index`` alone, as a batch of one."""
    robot = prediction.robot
    keep = slice(index, index + 1)
    return Prediction(
        images=prediction.images[keep],
        robot=RobotRollout(
            robot.ee_pose[keep],
            robot.ee_state[keep],
            robot.joint_positions[keep],
            robot.masks[keep],
            robot.reachable[keep],
        ),
        start_images=prediction.start_images,
        start_masks=prediction.start_masks,
        start_memory=prediction.start_memory,
    )


class CostContract(ComponentContract):
    """Contract of a :class:`rac_core.Cost` kind.

    Class attributes a subclass may override:
        views: number of camera views V in the generated predictions and goals.
        batch, steps, height, width: sizes B, T, H, W of the generated predictions.
    """

    component = "cost"
    views: ClassVar[int] = 1
    batch: ClassVar[int] = 6
    steps: ClassVar[int] = 3
    height: ClassVar[int] = 12
    width: ClassVar[int] = 16

    @pytest.fixture
    def generator(self) -> torch.Generator:
        return torch.Generator().manual_seed(1234)

    @pytest.fixture
    def prediction(self, generator: torch.Generator) -> Prediction:
        return make_prediction(generator, self.batch, self.steps, self.views, self.height, self.width)

    @pytest.fixture
    def goal(self, generator: torch.Generator) -> Goal:
        return make_goal(generator, self.views, self.height, self.width)

    def test_returns_one_finite_cost_per_candidate(self, built: Any, prediction: Prediction, goal: Goal) -> None:
        cost = built(prediction, goal)
        assert isinstance(cost, torch.Tensor) and cost.dtype.is_floating_point
        assert tuple(cost.shape) == (self.batch,), f"expected cost [B] = [{self.batch}], got {tuple(cost.shape)}"
        assert bool(torch.isfinite(cost).all()), f"non-finite costs {cost.tolist()}"

    def test_batched_equals_per_candidate(self, built: Any, prediction: Prediction, goal: Goal) -> None:
        batched = built(prediction, goal)
        single = torch.cat([built(_candidate(prediction, b), goal) for b in range(self.batch)])
        torch.testing.assert_close(batched, single, rtol=1e-5, atol=1e-6)

    def test_deterministic(self, built: Any, prediction: Prediction, goal: Goal) -> None:
        torch.testing.assert_close(built(prediction, goal), built(prediction, goal), rtol=0, atol=0)

    def test_does_not_modify_inputs(self, built: Any, prediction: Prediction, goal: Goal) -> None:
        images, masks, goal_images = prediction.images.clone(), prediction.robot.masks.clone(), goal.images.clone()
        built(prediction, goal)
        assert torch.equal(prediction.images, images) and torch.equal(prediction.robot.masks, masks)
        assert torch.equal(goal.images, goal_images)

    def test_goal_match_scores_better_than_perturbed(self, built: Any, generator: torch.Generator, goal: Goal) -> None:
        # Candidate 0 shows exactly the goal (no robot pixels, goal ee pose); candidate 1 is perturbed everywhere.
        prediction = make_prediction(generator, 2, self.steps, self.views, self.height, self.width, mask_fraction=0.0)
        exact = to_model(goal.images).expand(self.steps, *to_model(goal.images).shape)
        noise = 0.3 * torch.randn(self.steps, *exact.shape[1:], generator=generator)
        prediction.images = torch.stack([exact, (exact + noise).clamp(0, 1)])
        assert goal.ee_pose is not None
        poses = [goal.ee_pose.expand(self.steps, 4), (goal.ee_pose + 0.05).expand(self.steps, 4)]
        prediction.robot.ee_pose = torch.stack(poses)
        cost = built(prediction, goal)
        assert cost[0] < cost[1], f"the goal itself should cost less than a perturbed prediction, got {cost.tolist()}"

    def test_single_candidate_single_step(self, built: Any, generator: torch.Generator, goal: Goal) -> None:
        prediction = make_prediction(generator, 1, 1, self.views, self.height, self.width)
        cost = built(prediction, goal)
        assert tuple(cost.shape) == (1,) and bool(torch.isfinite(cost).all())

    def test_goal_with_exclusion_mask(
        self, built: Any, prediction: Prediction, goal: Goal, generator: torch.Generator
    ) -> None:
        goal.exclusion_mask = torch.rand(self.views, self.height, self.width, generator=generator) < 0.2
        cost = built(prediction, goal)
        assert tuple(cost.shape) == (self.batch,) and bool(torch.isfinite(cost).all())

    def test_goal_image_size_mismatch_is_a_value_error(self, built: Any, prediction: Prediction, goal: Goal) -> None:
        images = torch.zeros(self.views, self.height + 2, self.width, 3, dtype=torch.uint8)
        wrong = Goal(images=images, ee_pose=goal.ee_pose)
        with pytest.raises(ValueError, match=str(self.height + 2)):
            built(prediction, wrong)

    def test_goal_view_count_mismatch_is_a_value_error(self, built: Any, prediction: Prediction, goal: Goal) -> None:
        images = to_uint8(torch.rand(self.views + 1, 3, self.height, self.width))
        with pytest.raises(ValueError, match=re.escape(str(tuple(images.shape)))):
            built(prediction, Goal(images=images, ee_pose=goal.ee_pose))

"""What every world-model kind must satisfy, checked on one observation and a batch of candidates.

By default the observation and the robot's rollout are synthetic (random images at the model's
image size, a random robot mask, random states), which is all a learned model reads; the robot in
the build context is the installed robot kind ``robot`` names, or without one a stand-in that
normalises end-effector poses by a 1 m box. A kind that needs a real observation, like the
``simulator`` (its state comes from rac's tabletop), overrides the ``observation`` and ``rollout``
fixtures.
"""

from __future__ import annotations

from typing import Any, ClassVar

import pytest
import torch

from rac_core.build import build_component
from rac_core.config import CameraConfig
from rac_core.images import to_model
from rac_core.protocols import Observation, Prediction, RobotRollout, RobotState, WorldModel
from rac_core.registry import BuildContext, Registry
from rac_core.testing.contract import ComponentContract

__all__ = ["WorldModelContract", "make_observation", "make_rollout"]


def make_observation(generator: torch.Generator, views: int, height: int, width: int, joints: int = 7) -> Observation:
    """Random observation: uint8 images ``[V, H, W, 3]``, a robot mask ``[V, H, W]`` over about a third
    of each view, and a robot state with ``joints`` joints."""
    images = torch.randint(0, 256, (views, height, width, 3), generator=generator, dtype=torch.uint8)
    masks = torch.zeros(views, height, width, dtype=torch.bool)
    masks[:, height // 3 : 2 * height // 3, : width // 2] = True
    state = RobotState(
        joint_positions=torch.zeros(joints, dtype=torch.float64),
        ee_pose=torch.tensor([0.0, 0.0, 0.05, 0.0], dtype=torch.float64),
        gripper=torch.tensor(0.0, dtype=torch.float64),
    )
    return Observation(images=images, robot_state=state, robot_masks=masks)


def make_rollout(generator: torch.Generator, batch: int, steps: int, views: int, height: int, width: int, joints: int = 7) -> RobotRollout:
    """Random rollout of P_r for ``batch`` candidates: masks ``[B, T, V, H, W]`` that move with the step,
    states ``[B, T, 5]`` in [0, 1], every step reachable."""
    masks = torch.zeros(batch, steps, views, height, width, dtype=torch.bool)
    for t in range(steps):
        masks[:, t, :, height // 3 : 2 * height // 3, t : t + width // 2] = True
    return RobotRollout(
        ee_pose=torch.rand(batch, steps, 4, generator=generator) * 0.1,
        ee_state=torch.rand(batch, steps, 5, generator=generator),
        joint_positions=torch.zeros(batch, steps, joints, dtype=torch.float64),
        masks=masks,
        reachable=torch.ones(batch, steps, dtype=torch.bool),
    )


class _UnitBox:
    """The robot a contract builds with when it names none: ``normalise`` of a 1 m box centred on the origin."""

    @staticmethod
    def normalise(ee_pose: torch.Tensor) -> torch.Tensor:
        return torch.cat([ee_pose[..., :3] + 0.5, ee_pose[..., 3:]], -1)


class WorldModelContract(ComponentContract):
    """Contract of a :class:`rac_core.WorldModel` kind.

    Class attributes a subclass may override:
        robot: an installed robot kind for the build context (None: a unit-box normaliser).
        views: camera views V of the observation.
        batch, steps: candidates B and horizon T of the predicted rollouts.
        width, height: the cameras' image size (the model must predict at it).
        deterministic: whether two predictions of the same inputs must be equal (False for a
            model that samples its latent variables).
    """

    component = "world_model"
    robot: ClassVar[str | None] = None
    views: ClassVar[int] = 1
    batch: ClassVar[int] = 3
    steps: ClassVar[int] = 2
    width: ClassVar[int] = 64
    height: ClassVar[int] = 48
    deterministic: ClassVar[bool] = True

    @pytest.fixture(scope="class")
    @classmethod
    def context(cls, registry: Registry) -> BuildContext:
        cameras = [CameraConfig(name=f"view{v}", width=cls.width, height=cls.height, eye=(0.35, 0.1 * v, 0.4)) for v in range(cls.views)]
        context = BuildContext(cameras=[c.to_camera() for c in cameras], camera_configs=cameras, seed=0, registry=registry)
        if cls.robot is None:
            context.robot = _UnitBox()
        else:
            config = registry.get("robot", cls.robot).config_model.model_validate({"kind": cls.robot})
            context.robot = build_component("robot", config, context, registry)
        return context

    @pytest.fixture
    def generator(self) -> torch.Generator:
        return torch.Generator().manual_seed(1234)

    @pytest.fixture
    def observation(self, generator: torch.Generator) -> Observation:
        return make_observation(generator, self.views, self.height, self.width)

    @pytest.fixture
    def rollout(self, generator: torch.Generator) -> RobotRollout:
        return make_rollout(generator, self.batch, self.steps, self.views, self.height, self.width)

    @pytest.fixture
    def actions(self, built: Any, generator: torch.Generator) -> torch.Tensor:
        return torch.randn(self.batch, self.steps, built.action_dim, generator=generator) * 0.01

    def test_implements_the_protocol(self, built: Any) -> None:
        assert isinstance(built, WorldModel)
        assert isinstance(built.action_dim, int) and built.action_dim >= 1, f"action_dim must be a positive int, got {built.action_dim!r}"
        assert tuple(built.image_size) == (self.width, self.height), f"image_size should be the cameras' (W, H) = {(self.width, self.height)}, got {built.image_size}"

    def test_predicts_one_image_per_candidate_step_and_view(
        self, built: Any, observation: Observation, actions: torch.Tensor, rollout: RobotRollout
    ) -> None:
        prediction = built.predict(observation, actions, rollout)
        assert isinstance(prediction, Prediction)
        expected = (self.batch, self.steps, self.views, 3, self.height, self.width)
        assert tuple(prediction.images.shape) == expected, f"images must be [B, T, V, 3, H, W] = {list(expected)}, got {tuple(prediction.images.shape)}"
        assert prediction.images.dtype.is_floating_point
        assert bool(torch.isfinite(prediction.images).all()) and 0.0 <= float(prediction.images.min()) and float(prediction.images.max()) <= 1.0
        assert prediction.robot is rollout, "the prediction carries the robot rollout it was given"

    def test_names_the_frame_it_starts_from(
        self, built: Any, observation: Observation, actions: torch.Tensor, rollout: RobotRollout
    ) -> None:
        # Costs that fill robot-hidden pixels (the ra cost's hidden="last_seen") read the start frame.
        prediction = built.predict(observation, actions, rollout)
        hint = "return Prediction.starting_at(observation, images, robot)"
        assert prediction.start_images is not None, f"set start_images: {hint}"
        torch.testing.assert_close(prediction.start_images.cpu().float(), to_model(observation.images), rtol=0, atol=1e-6)
        if observation.robot_masks is None:
            assert prediction.start_masks is None, "an observation without robot masks gives no start_masks"
        else:
            assert prediction.start_masks is not None and torch.equal(prediction.start_masks.cpu(), observation.robot_masks.bool()), (
                f"start_masks must be the observation's robot_masks: {hint}"
            )

    def test_deterministic(self, built: Any, observation: Observation, actions: torch.Tensor, rollout: RobotRollout) -> None:
        if not self.deterministic:
            pytest.skip("the kind samples its predictions")
        first = built.predict(observation, actions, rollout).images
        torch.testing.assert_close(built.predict(observation, actions, rollout).images, first, rtol=0, atol=0)

    def test_does_not_modify_inputs(self, built: Any, observation: Observation, actions: torch.Tensor, rollout: RobotRollout) -> None:
        images, planned, masks = observation.images.clone(), actions.clone(), rollout.masks.clone()
        built.predict(observation, actions, rollout)
        assert torch.equal(observation.images, images) and torch.equal(actions, planned) and torch.equal(rollout.masks, masks)

    def test_wrong_action_size_is_a_value_error(self, built: Any, observation: Observation, rollout: RobotRollout) -> None:
        wrong = torch.zeros(self.batch, self.steps, built.action_dim + 1)
        with pytest.raises(ValueError, match=str(built.action_dim)):
            built.predict(observation, wrong, rollout)

    def test_close_twice(self, registration: Any, component_config: Any, context: BuildContext) -> None:
        """``close()`` frees what the model holds and may be called again (the controller closes on every exit path)."""
        model = registration.factory(component_config, context)
        model.close()
        model.close()

"""The simulator world model: rac's MuJoCo tabletop as ground-truth dynamics P_w.

It predicts by running the candidates in the simulator itself: from the observation's saved
simulator state, every candidate applies the joints the robot model P_r reached for it
(``robot.joint_positions``) and its gripper commands, and every step is rendered
(:meth:`rac_core.sim.env.TabletopEnv.simulate`). The prediction is what would really happen, so
costs and planners can be evaluated in isolation from any learned model (the paper's appendix
"Evaluating the robot-aware cost in isolation").

The model keeps its own copy of the tabletop, built from the same robot, robot variant, cameras and
task scene as the environment the observations come from (:func:`rac_core.control.episodes.environment_for`
builds that one the same way), so a saved state of one restores exactly in the other.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import torch
from pydantic import Field

from rac_core.images import to_model
from rac_core.protocols import Observation, Prediction, RobotRollout
from rac_core.registry import BuildContext, ComponentConfig

__all__ = ["SimulatorWorldConfig", "SimulatorWorldModel"]


class SimulatorWorldConfig(ComponentConfig):
    """Config of the ``simulator`` world model.

    Attributes:
        action_dim: action size A it accepts (2 for pushing, 5 for the full action space).
        scene: the tabletop scene (:class:`rac_core.sim.scene.SceneConfig` fields); default: the
            default scene seen through the controller's cameras.
        task: the task whose scene the observations come from: ``push`` uses ``scene`` unchanged,
            ``pick_place`` adds its block and platform (as the episode environment does).
        threads: worker threads that run the candidates (0: one per CPU).
    """

    kind: str = "simulator"
    action_dim: int = Field(2, ge=1)
    scene: dict[str, Any] | None = None
    task: Literal["push", "pick_place"] = "push"
    threads: int = Field(0, ge=0)


class SimulatorWorldModel:
    """Predicts by simulating: images ``[B, T, V, 3, H, W]`` of the candidates' true outcomes.

    Args:
        env: the tabletop it simulates in (:class:`rac_core.sim.env.TabletopEnv`), with the robot,
            cameras and scene of the environment the observations come from.
        action_dim: action size A.
        task: label of the scene, for error messages.
    """

    def __init__(self, env: Any, action_dim: int, task: str = "push") -> None:
        self.env = env
        self.action_dim = action_dim
        self.task = task
        self.image_size = (env.width, env.height)

    @classmethod
    def from_config(cls, config: SimulatorWorldConfig, context: BuildContext) -> "SimulatorWorldModel":
        from rac_core.sim.env import TabletopEnv
        from rac_core.sim.scene import SceneConfig
        from rac_core.sim.tasks import PickPlaceTask

        robot = context.robot
        if robot is None or not hasattr(robot, "spec"):
            raise ValueError("the simulator world model needs an arm robot built from a robot plugin (BuildContext.robot.spec)")
        if config.scene is not None:
            base = SceneConfig.model_validate(config.scene)
        elif context.camera_configs:
            base = SceneConfig(cameras=list(context.camera_configs))
        else:
            raise ValueError(
                "the simulator world model needs its scene: give world_model.scene, or build the controller "
                "with rac_core.build so the controller's cameras are known (BuildContext.camera_configs)"
            )
        scene = PickPlaceTask().scene(base) if config.task == "pick_place" else base
        if context.cameras:
            expected = [(c.width, c.height) for c in context.cameras]
            got = [(c.width, c.height) for c in scene.cameras]
            if got != expected:
                raise ValueError(
                    f"the simulator's scene has cameras {got} (width, height) but the controller has {expected}; "
                    "the scene must be seen through the controller's cameras"
                )
        env = TabletopEnv(robot.spec, scene, getattr(robot, "variant", None), threads=config.threads)
        return cls(env, config.action_dim, config.task)

    def predict(self, observation: Observation, actions: torch.Tensor, robot: RobotRollout) -> Prediction:
        """Images ``[B, T, V, 3, H, W]`` in [0, 1]: every candidate simulated from ``observation.sim_state``.

        Raises:
            ValueError: no simulator state in the observation, a state of an incompatible scene,
                or actions / rollout of the wrong shape.
        """
        if actions.ndim != 3 or actions.shape[-1] != self.action_dim:
            raise ValueError(f"actions must be [B, T, {self.action_dim}], got {tuple(actions.shape)}")
        state = observation.sim_state
        if state is None:
            raise ValueError("the simulator world model needs observations from rac's TabletopEnv (Observation.sim_state)")
        B, T = actions.shape[:2]
        joints, ee_state = robot.joint_positions, robot.ee_state
        if joints.shape[:2] != (B, T) or ee_state.shape[:2] != (B, T):
            raise ValueError(
                f"the robot rollout covers {tuple(joints.shape[:2])} candidates x steps but the actions are [B, T] = {[B, T]}"
            )
        try:
            self.env.check_state(state)
        except ValueError as exc:
            raise ValueError(
                f"the observation's simulator state does not fit the simulator world model's {self.task!r} scene "
                f"(check world_model.task and world_model.scene): {exc}"
            ) from None
        simulation = self.env.simulate(
            state,
            joints.detach().cpu().to(torch.float64).numpy(),
            ee_state[..., 4].detach().cpu().to(torch.float64).numpy(),
            render="all",
        )
        images = to_model(torch.from_numpy(np.ascontiguousarray(simulation.images)))  # [B, T, V, 3, H, W]
        return Prediction(images=images.to(actions.device), robot=robot)

    def close(self) -> None:
        """Release the renderer."""
        self.env.close()

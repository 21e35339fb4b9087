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

from typing import Any

import numpy as np
import torch
from pydantic import Field, ValidationInfo, field_validator

from rac_core.config import validate_component
from rac_core.hookspecs import hookimpl
from rac_core.images import to_model
from rac_core.protocols import Observation, Prediction, RobotRollout
from rac_core.registry import BuildContext, ComponentConfig, Register
from rac_core.robot.arm import SimulatedRobot

__all__ = ["SimulatorWorldConfig", "SimulatorWorldModel"]


class SimulatorWorldConfig(ComponentConfig):
    """Config of the ``simulator`` world model.

    Attributes:
        action_dim: action size A it accepts (2 for pushing, 5 for the full action space).
        scene: the tabletop scene (:class:`rac_core.sim.scene.SceneConfig` fields); default: the
            default scene seen through the controller's cameras.
        task: the task kind whose scene the observations come from, or its config fields with
            ``kind`` (a task with changed geometry): ``push`` uses ``scene`` unchanged,
            ``pick_place`` adds its block and platform (as the episode environment does).
        threads: worker threads that run the candidates (0: one per CPU).
    """

    kind: str = "simulator"
    action_dim: int = Field(2, ge=1)
    scene: dict[str, Any] | None = None
    task: str | dict[str, Any] = "push"
    threads: int = Field(0, ge=0)

    @field_validator("task")
    @classmethod
    def _registered_task(cls, task: str | dict[str, Any], info: ValidationInfo) -> str | dict[str, Any]:
        """A task kind of the registry the config is validated against (when there is one)."""
        registry = (info.context or {}).get("registry")
        if registry is not None:
            problems = validate_component("task", task, registry)[1]
            if problems:
                raise ValueError("; ".join(f"{path}: {message}" for path, message in problems))
        return task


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
        robot = context.robot
        if not isinstance(robot, SimulatedRobot):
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
        task = _task(config.task, context)
        scene = task.scene(base)
        if context.cameras:
            expected = [(c.width, c.height) for c in context.cameras]
            got = [(c.width, c.height) for c in scene.cameras]
            if got != expected:
                raise ValueError(
                    f"the simulator's scene has cameras {got} (width, height) but the controller has {expected}; "
                    "the scene must be seen through the controller's cameras"
                )
        env = TabletopEnv(robot.spec, scene, robot.variant, threads=config.threads)
        return cls(env, config.action_dim, task.name)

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
        return Prediction.starting_at(observation, images.to(actions.device), robot)

    def close(self) -> None:
        """Release the renderer."""
        self.env.close()



def _task(task: str | dict[str, Any], context: BuildContext) -> Any:
    """The registered task ``task`` names (or whose config fields it holds), built as ``rac_core.build.build_task`` does."""
    from rac_core.plugins import get_registry

    registry = context.registry if context.registry is not None else get_registry()
    config = registry.config("task", task)
    return registry.get("task", config.kind).factory(config, context)


@hookimpl
def rac_register_world_models(register: Register) -> None:
    """The built-in plugin ``builtins.simulator``."""
    register(
        "simulator",
        SimulatorWorldConfig,
        SimulatorWorldModel.from_config,
        description="ground-truth MuJoCo dynamics, for evaluating costs and planners in isolation",
    )

"""The visual MPC controller: observe, plan against world-model rollouts, act, repeat."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import torch

from rac_core.camera import Camera
from rac_core.config import ControllerConfig
from rac_core.control.stopping import GoalStop, observed_world_error
from rac_core.protocols import ActionBounds, ContractError, Cost, Goal, Objective, Observation, Planner, Prediction, RobotModel, WorldModel
from rac_core.world_memory import WorldMemory

__all__ = ["Controller", "PlanStep"]


@dataclass
class PlanStep:
    """Result of one planning step.

    Attributes:
        action: [A] the action to execute now.
        plan: [T, A] the whole planned sequence.
        cost: cost of ``plan`` under the objective.
        seconds: wall-clock planning time.
        evaluations: number of candidate sequences the objective scored.
    """

    action: torch.Tensor
    plan: torch.Tensor
    cost: float
    seconds: float
    evaluations: int


class Controller:
    """Robot + world model + cost + planner + cameras, as returned by :func:`rac_core.build`.

    The planner only ever sees ``objective(actions [B, T, A]) -> cost [B]``; the controller builds
    that objective from the robot's analytical dynamics P_r (masks, ee states), the world model P_w
    and the cost. It remembers the world seen around the robot in the episode's observations
    (:attr:`world_memory`, cleared by :meth:`reset`) and hands it to the world model with each one.
    With ``binary_gripper`` the gripper command (the 5th action dimension) is rounded to 0 or 1 in
    every candidate and in the executed plan; with ``gripper_at_deadline`` it keeps the observed
    command on every action but the last one before the goal is due, and that one holds the hand
    still when it changes the command. With ``config.stop`` set, :meth:`goal_reached` tells the
    episode loop when the camera sees the goal reached (:mod:`rac_core.control.stopping`).
    """

    def __init__(
        self,
        robot: RobotModel,
        world_model: WorldModel,
        cost: Cost,
        planner: Planner,
        cameras: list[Camera],
        bounds: ActionBounds,
        config: ControllerConfig | None = None,
        binary_gripper: bool = False,
        gripper_at_deadline: bool = False,
    ) -> None:
        if not cameras:
            raise ValueError("a controller needs at least one camera")
        for name, value in (("binary_gripper", binary_gripper), ("gripper_at_deadline", gripper_at_deadline)):
            if value and bounds.dim != 5:
                raise ValueError(f"{name} needs 5-D actions (dx, dy, dz, dyaw, gripper), got {bounds.dim}-D bounds")
        self.robot = robot
        self.world_model = world_model
        self.cost = cost
        self.planner = planner
        self.cameras = cameras
        self.bounds = bounds
        self.config = config  # what it was built from (None when assembled by hand)
        self.binary_gripper = binary_gripper
        self.gripper_at_deadline = gripper_at_deadline
        self.world_memory: WorldMemory | None = None  # the episode's world so far; see rac_core.world_memory
        self.stop = GoalStop(config.stop) if config is not None and config.stop is not None else None
        self._stop_goal: Goal | None = None

    def reset(self) -> None:
        """Start a new episode (drops the planner's warm start, the world memory and the errors the stop rule saw)."""
        self.planner.reset()
        self.world_memory = None
        if self.stop is not None:
            self.stop.reset()
        self._stop_goal = None

    def goal_reached(self, observation: Observation, goal: Goal) -> bool:
        """Whether ``config.stop``'s rule ends the episode at ``observation`` (always False without
        one). Call it once per observation, before :meth:`plan`; a new ``goal`` starts the rule afresh."""
        if self.stop is None:
            return False
        if goal is not self._stop_goal:
            self.stop.reset()
            self._stop_goal = goal
        self._check_images(observation.images, "observation")
        self._check_images(goal.images, "goal")
        observation = self._with_masks(observation)
        # The memory before this observation: its hidden pixels take what was seen there earlier.
        return self.stop.reached(observed_world_error(observation.images, observation.robot_masks, goal, self.world_memory))

    def close(self) -> None:
        """Release what the components hold (the ``simulator`` world model's renderer); idempotent."""
        self.world_model.close()

    def __enter__(self) -> "Controller":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def objective(self, observation: Observation, goal: Goal, horizon: int | None = None) -> Objective:
        """``objective(actions [B, T, A]) -> cost [B]`` for one observation and goal.

        With ``horizon`` only the first ``horizon`` actions of each candidate are predicted and
        scored (a goal due in fewer actions than the planner's horizon: its cost is the outcome at
        the deadline, not after actions that will never be executed for it).
        """
        if horizon is not None and horizon < 1:
            raise ValueError(f"horizon must be at least 1 action, got {horizon}")
        self._check_images(observation.images, "observation")
        self._check_images(goal.images, "goal")
        observation = self._with_masks(observation)
        if observation.world_memory is None:
            observation = replace(observation, world_memory=self._remember(observation))
        gripper = observation.robot_state.gripper

        @torch.no_grad()
        def evaluate(actions: torch.Tensor) -> torch.Tensor:
            actions = self.command(actions if horizon is None else actions[:, :horizon], gripper)
            robot = self.robot.rollout(observation.robot_state, actions, self.cameras)
            prediction = self.world_model.predict(observation, actions, robot)
            if prediction.members is None:
                return self._scored(prediction, goal, actions.shape[0])
            # An ensemble: each member's prediction scored on its own, the costs averaged.
            members = [replace(prediction, images=images, members=None) for images in prediction.members]
            return torch.stack([self._scored(member, goal, actions.shape[0]) for member in members]).mean(0)

        return evaluate

    def plan(self, observation: Observation, goal: Goal, horizon: int | None = None) -> PlanStep:
        """Plan from one observation; the first action of the plan is the one to execute. With
        ``horizon``, the goal is due after that many actions (see :meth:`objective`)."""
        objective = self.objective(observation, goal, horizon)
        evaluations = 0

        def counted(actions: torch.Tensor) -> torch.Tensor:
            nonlocal evaluations
            evaluations += int(actions.shape[0])
            return objective(actions)

        start = time.perf_counter()
        plan = self._checked_plan(self.planner.plan(counted, self.bounds))
        seconds = time.perf_counter() - start
        plan = self.command(plan if horizon is None else plan[:horizon], observation.robot_state.gripper)
        cost = float(objective(plan.unsqueeze(0))[0])
        return PlanStep(action=plan[0], plan=plan, cost=cost, seconds=seconds, evaluations=evaluations)

    def command(self, actions: torch.Tensor, gripper: torch.Tensor | float | None = None) -> torch.Tensor:
        """Planned actions ``[..., T, A]`` as the robot executes them: the binary gripper rounded and,
        with ``gripper_at_deadline``, every action but the last holding the current ``gripper``
        command (needed then) and a last action that changes it not moving the hand."""
        if self.binary_gripper:
            actions = torch.cat([actions[..., :4], (actions[..., 4:] >= 0.5).to(actions.dtype)], dim=-1)
        if self.gripper_at_deadline:
            if gripper is None:
                raise ValueError("gripper_at_deadline needs the current gripper command")
            current = torch.as_tensor(gripper, dtype=actions.dtype, device=actions.device).reshape(())
            actions = actions.clone()
            actions[..., :-1, 4] = current
            # A last action that changes the gripper holds the hand still: the fingers close where
            # the hand arrived instead of sweeping the object away on the way.
            changes = actions[..., -1, 4] != current
            still = torch.zeros(4, dtype=actions.dtype, device=actions.device)
            still = still.clamp(self.bounds.low[:4].to(still), self.bounds.high[:4].to(still))  # nearest to still
            actions[..., -1, :4] = torch.where(changes.unsqueeze(-1), still, actions[..., -1, :4])
        return actions

    def act(self, observation: Observation, goal: Goal) -> torch.Tensor:
        """The action ``[A]`` to execute now."""
        return self.plan(observation, goal).action

    def _scored(self, prediction: Prediction, goal: Goal, batch: int) -> torch.Tensor:
        """The cost [B] of ``prediction``, checked."""
        cost = self.cost(prediction, goal)
        if not isinstance(cost, torch.Tensor) or tuple(cost.shape) != (batch,):
            got = f"shape {list(cost.shape)}" if isinstance(cost, torch.Tensor) else f"a {type(cost).__name__}"
            raise ContractError(f"{self._component('cost')} returned {got}, expected a tensor [B] with B = {batch}")
        return cost

    def _with_masks(self, observation: Observation) -> Observation:
        """``observation`` with its robot masks, rendered by P_r from its joints where it has none."""
        if observation.robot_masks is not None:
            return observation
        state = observation.robot_state
        masks = self.robot.masks(state.joint_positions[None], state.gripper.reshape(1), self.cameras)[0]
        return replace(observation, robot_masks=masks)

    def _remember(self, observation: Observation) -> WorldMemory:
        """:attr:`world_memory` updated with the world pixels of ``observation`` (images and robot masks)."""
        views, height, width = observation.images.shape[:3]
        memory = self.world_memory
        if memory is None or tuple(memory.known.shape) != (views, height, width):
            memory = WorldMemory.empty(views, height, width)
        self.world_memory = memory.update(observation.images, observation.robot_masks)
        return self.world_memory

    def _component(self, component: str) -> str:
        kind = getattr(getattr(self.config, component, None), "kind", None)
        return f"{component} {kind!r}" if kind else f"{component} {type(getattr(self, component)).__name__}"

    def _checked_plan(self, plan: object) -> torch.Tensor:
        """The planner's result if it is a finite float tensor ``[T, A]``; else :class:`ContractError`."""
        expected = f"[T, A] with A = {self.bounds.dim}"
        if not isinstance(plan, torch.Tensor):
            raise ContractError(f"{self._component('planner')} returned a {type(plan).__name__}, expected a tensor {expected}")
        if plan.ndim != 2 or plan.shape[1] != self.bounds.dim or plan.shape[0] < 1 or not plan.is_floating_point():
            raise ContractError(
                f"{self._component('planner')} returned a {plan.dtype} tensor of shape {list(plan.shape)}, expected a float tensor {expected}"
            )
        if not bool(torch.isfinite(plan).all()):
            raise ContractError(f"{self._component('planner')} returned non-finite actions")
        return plan

    def _check_images(self, images: torch.Tensor, what: str) -> None:
        expected = (len(self.cameras), self.cameras[0].height, self.cameras[0].width, 3)
        if tuple(images.shape) != expected:
            raise ValueError(
                f"{what} images have shape {tuple(images.shape)}, expected [V, H, W, 3] = {list(expected)} "
                f"for the controller's {len(self.cameras)} camera(s)"
            )

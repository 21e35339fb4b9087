"""The task protocol: what the episode runner, the gym environment and the simulated driver need
from a tabletop task.

A task is a registered kind (the ``rac_register_tasks`` hook) with a config model, so a new task is
a plugin like a new robot: ``rac control --task NAME`` and ``rac_core.build.build_task(NAME)`` find it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from rac_core.protocols import Goal
from rac_core.robot.spec import RobotSpec
from rac_core.sim.env import EnvObservation, TabletopEnv
from rac_core.sim.scene import SceneConfig

__all__ = ["Task", "TaskActions", "TaskInstance"]


class TaskInstance(Protocol):
    """One seeded instance of a task (where the object starts, where it should go).

    Attributes:
        seed: the seed it was sampled from (stored in every episode result).
    """

    seed: int


@runtime_checkable
class Task(Protocol):
    """A tabletop task: seeded instances, their start and goals, success.

    Attributes:
        name: the kind name (stored in every episode result).
    """

    name: str

    @property
    def steps(self) -> int:
        """Actions per episode."""
        ...

    def scene(self, base: SceneConfig | None = None) -> SceneConfig:
        """The scene the task runs in: ``base`` (cameras, objects) with what the task adds."""
        ...

    def check_robot(self, robot: RobotSpec) -> None:
        """Raise (naming the robot and what is missing) if ``robot`` cannot do the task."""
        ...

    def instance(self, seed: int, robot: RobotSpec) -> TaskInstance:
        """Instance ``seed`` for ``robot``: every controller and robot gets the same one per seed."""
        ...

    def reset(self, env: TabletopEnv, instance: TaskInstance) -> EnvObservation:
        """Set ``instance`` up in ``env``; the first observation."""
        ...

    def goals(self, env: TabletopEnv, instance: TaskInstance) -> list[Goal]:
        """The goals in order (one for a single-goal task)."""
        ...

    def goal_index(self, step: int) -> int:
        """Which goal action ``step`` (0-based) pursues."""
        ...

    def actions_left(self, step: int) -> int | None:
        """Actions until the goal of ``step`` is due, that one included (None: no deadline)."""
        ...

    def distance(self, observation: EnvObservation, instance: TaskInstance) -> float:
        """Object-to-goal distance, metres."""
        ...

    def success(self, observation: EnvObservation, instance: TaskInstance) -> bool:
        """The task's success criterion."""
        ...


@runtime_checkable
class TaskActions(Protocol):
    """A task that says which actions it takes (optional beside :class:`Task`): the transfer
    experiment's ``control`` section plans 2-D actions and runs only tasks that declare them.

    Attributes:
        action_dim: 2 for (dx, dy) at the push height, 5 for (dx, dy, dz, dyaw, gripper).
    """

    action_dim: int

"""Tasks in the tabletop scene: push, push toward goals that show another agent, and
pick-and-place, with seeded instances, goals and success.

This package is the built-in plugin ``builtins.tasks``: it registers the three as task kinds.
"""

from rac_core.hookspecs import hookimpl
from rac_core.registry import BuildContext, Register
from rac_core.sim.tasks.base import Task, TaskActions, TaskInstance
from rac_core.sim.tasks.pick_place import GOALS, PickPlaceInstance, PickPlaceTask, PickPlaceTaskConfig
from rac_core.sim.tasks.push import PushInstance, PushTask, PushTaskConfig
from rac_core.sim.tasks.push_other_agent import PushOtherAgentInstance, PushOtherAgentTask, PushOtherAgentTaskConfig

__all__ = [
    "GOALS",
    "PickPlaceInstance",
    "PickPlaceTask",
    "PickPlaceTaskConfig",
    "PushInstance",
    "PushOtherAgentInstance",
    "PushOtherAgentTask",
    "PushOtherAgentTaskConfig",
    "PushTask",
    "PushTaskConfig",
    "Task",
    "TaskActions",
    "TaskInstance",
]


def _push(config: PushTaskConfig, context: BuildContext) -> PushTask:
    return PushTask(config)


def _push_other_agent(config: PushOtherAgentTaskConfig, context: BuildContext) -> PushOtherAgentTask:
    return PushOtherAgentTask(config)


def _pick_place(config: PickPlaceTaskConfig, context: BuildContext) -> PickPlaceTask:
    return PickPlaceTask(config)


@hookimpl
def rac_register_tasks(register: Register) -> None:
    register("push", PushTaskConfig, _push, description="push an object to a goal position (2-D actions)")
    register(
        "push_other_agent",
        PushOtherAgentTaskConfig,
        _push_other_agent,
        description="push with another agent (a capsule arm) in the goal image, its pixels the goal's exclusion mask (2-D actions)",
    )
    register("pick_place", PickPlaceTaskConfig, _pick_place, description="pick a block up and place it on a platform: three goals (5-D actions)")

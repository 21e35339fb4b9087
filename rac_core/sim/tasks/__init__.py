"""Tasks in the tabletop scene: push and pick-and-place, with seeded instances, goals and success.

This package is the built-in plugin ``builtins.tasks``: it registers both tasks as task kinds.
"""

from rac_core.hookspecs import hookimpl
from rac_core.registry import BuildContext, Register
from rac_core.sim.tasks.base import Task, TaskInstance
from rac_core.sim.tasks.pick_place import GOALS, PickPlaceInstance, PickPlaceTask, PickPlaceTaskConfig
from rac_core.sim.tasks.push import PushInstance, PushTask, PushTaskConfig

__all__ = [
    "GOALS",
    "PickPlaceInstance",
    "PickPlaceTask",
    "PickPlaceTaskConfig",
    "PushInstance",
    "PushTask",
    "PushTaskConfig",
    "Task",
    "TaskInstance",
]


def _push(config: PushTaskConfig, context: BuildContext) -> PushTask:
    return PushTask(config)


def _pick_place(config: PickPlaceTaskConfig, context: BuildContext) -> PickPlaceTask:
    return PickPlaceTask(config)


@hookimpl
def rac_register_tasks(register: Register) -> None:
    register("push", PushTaskConfig, _push, description="push an object to a goal position (2-D actions)")
    register("pick_place", PickPlaceTaskConfig, _pick_place, description="pick a block up and place it on a platform: three goals (5-D actions)")

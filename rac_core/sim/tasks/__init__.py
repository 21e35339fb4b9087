"""Tasks in the tabletop scene: push and pick-and-place, with seeded instances, goals and success."""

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
]

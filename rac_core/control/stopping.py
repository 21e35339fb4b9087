"""Stopping at the goal: hold still once the camera sees the world close to the goal image.

A learned world model that underestimates how far a push moves the object plans pushes through an
object already at its goal, and the episode ends with it pushed past (benchmarks/RESULTS.md, "Why
push episodes fail"). The camera, not the model, tells when the goal is reached: the observed
world error (the mean squared error between the current images and the goal images over world
pixels) falls as the object nears its goal. It must not fall for the wrong reason, though: with
the pixels under the robot simply dropped, a hand parked over the object and its goal hides the
error and looks like success. So the pixels the robot hides take the colour the camera last saw
there (the episode's :class:`~rac_core.world_memory.WorldMemory`, object permanence), and only
pixels never seen are dropped.

The rule is relative, so it needs no scale per task, camera or object: stop once the error falls
to ``ratio`` times the largest error observed for this goal in the episode. The largest rather
than the first, since at the start the hand may hide part of the mismatch that it uncovers later.
"""

from __future__ import annotations

import torch

from rac_core.config import StopConfig
from rac_core.images import to_model
from rac_core.protocols import Goal
from rac_core.world_memory import WorldMemory

__all__ = ["StopConfig", "GoalStop", "observed_world_error"]


def observed_world_error(images: torch.Tensor, robot_masks: torch.Tensor, goal: Goal, memory: WorldMemory | None) -> float:
    """Mean squared error over world pixels between the observed and the goal images.

    Args:
        images: [V, H, W, 3] uint8 observed images.
        robot_masks: [V, H, W] bool robot pixels of ``images``.
        goal: its ``images [V, H, W, 3]`` uint8 and optional ``exclusion_mask [V, H, W]``.
        memory: the world seen earlier in the episode (None: nothing yet); robot pixels it knows
            take their remembered colour, the others are dropped with the goal's excluded pixels.

    Returns:
        The error, 0 when no pixel is left to compare.

    Raises:
        ValueError: the goal, masks or memory do not match the images' [V, H, W].
    """
    shape = tuple(images.shape[:-1])
    if images.ndim != 4 or images.shape[-1] != 3 or tuple(goal.images.shape) != tuple(images.shape):
        raise ValueError(f"observed images {tuple(images.shape)} and goal images {tuple(goal.images.shape)} must both be [V, H, W, 3]")
    if tuple(robot_masks.shape) != shape:
        raise ValueError(f"robot masks have shape {tuple(robot_masks.shape)}, expected [V, H, W] = {list(shape)}")
    observed, hidden = to_model(images), robot_masks.bool()  # [V, 3, H, W], [V, H, W]
    if memory is not None:
        observed, hidden = memory.fill(observed, hidden)
    if goal.exclusion_mask is not None:
        if tuple(goal.exclusion_mask.shape) != shape:
            raise ValueError(f"goal exclusion_mask has shape {tuple(goal.exclusion_mask.shape)}, expected [V, H, W] = {list(shape)}")
        hidden = hidden | goal.exclusion_mask.bool()
    compared = ~hidden
    pixels = int(compared.sum())
    if pixels == 0:
        return 0.0
    squared = (observed - to_model(goal.images)).square().sum(1)  # [V, H, W]
    return float(squared[compared].sum()) / (3.0 * pixels)


class GoalStop:
    """:class:`StopConfig`'s rule over one episode: feed it each observation's error in turn."""

    def __init__(self, config: StopConfig) -> None:
        self.config = config
        self._peak: float | None = None

    def reset(self) -> None:
        """Forget the errors seen (a new episode, or a new goal)."""
        self._peak = None

    def reached(self, error: float) -> bool:
        """Whether ``error`` is low enough to stop, given the errors fed before it (the first never is)."""
        if not error >= 0.0:
            raise ValueError(f"an observed world error must be a number >= 0, got {error}")
        first = self._peak is None
        self._peak = error if first else max(self._peak, error)
        return not first and error <= self.config.ratio * self._peak

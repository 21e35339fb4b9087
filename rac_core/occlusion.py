"""World pixels the robot hides: fill them with what the camera saw there last.

A robot-aware cost that simply drops the pixels under the predicted robot has a blind spot: a plan
that parks the hand over the object, or over the spot where the goal wants it, hides exactly the
pixels that disagree with the goal and so looks cheap. Assuming the world under the robot stays as
it was last seen (object permanence) removes that minimum without looking at robot pixels: each
hidden pixel takes its value from the latest earlier frame in which it was visible, the observed
start frame included and, with the episode's world memory, the observations before it. Pixels
never seen stay excluded, or, with ``never_seen="inpaint"``, take the start frame inpainted from the
world around them: otherwise a start with the hand over the object or its goal hides the mismatch,
and every move that uncovers it looks worse than holding still.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Literal

import torch

from rac_core.images import push_pull_inpaint
from rac_core.protocols import Prediction

__all__ = ["NeverSeen", "fill_hidden_pixels"]

NeverSeen = Literal["exclude", "inpaint"]


def fill_hidden_pixels(prediction: Prediction, never_seen: NeverSeen = "exclude") -> Prediction:
    """The prediction with robot-hidden pixels filled from their last visible value.

    Needs ``prediction.start_images [V, 3, H, W]`` and ``prediction.start_masks [V, H, W]`` (the
    observed frame and its robot mask, set by world models with :meth:`Prediction.starting_at`). Returns a
    prediction whose ``images [B, T, V, 3, H, W]`` hold, at each pixel the robot hides at step t,
    the value of the latest visible step before t (or of the start frame, or, where the robot hid
    it there too, of ``prediction.start_memory`` when given), and whose ``robot.masks [B, T, V, H, W]``
    mark only the pixels not visible at any step up to t, nor at the start, nor in the memory.
    With ``never_seen="inpaint"`` those take the start frame's push-pull inpainting from its visible
    pixels (:func:`rac_core.images.push_pull_inpaint`) and no pixel stays marked. Filling a filled
    prediction changes nothing.

    Raises:
        ValueError: the start frame or its mask is missing or does not match the prediction, or
            ``never_seen`` is neither ``"exclude"`` nor ``"inpaint"``.
    """
    if never_seen not in ("exclude", "inpaint"):
        raise ValueError(f"never_seen must be 'exclude' or 'inpaint', got {never_seen!r}")
    images, masks = prediction.images, prediction.robot.masks
    start, start_masks = prediction.start_images, prediction.start_masks
    if start is None or start_masks is None:
        raise ValueError(
            "filling hidden pixels needs the observed start frame: Prediction.start_images and "
            "Prediction.start_masks are None (a world model sets them with Prediction.starting_at from an "
            "observation with robot_masks; rac_core.control.Controller renders the masks)"
        )
    if tuple(start.shape) != tuple(images.shape[2:]):
        raise ValueError(
            f"Prediction.start_images has shape {tuple(start.shape)}, expected [V, 3, H, W] = {list(images.shape[2:])}"
        )
    if tuple(start_masks.shape) != tuple(masks.shape[2:]):
        raise ValueError(
            f"Prediction.start_masks has shape {tuple(start_masks.shape)}, expected [V, H, W] = {list(masks.shape[2:])}"
        )
    start, start_masks = start.to(images.device, images.dtype), start_masks.to(masks.device).bool()
    memory = prediction.start_memory
    if memory is not None:
        start, start_masks = memory.fill(start, start_masks, "Prediction.start_memory")
    if never_seen == "inpaint" and bool(start_masks.any()):
        keep = (~start_masks).unsqueeze(1).to(start.dtype)  # [V, 1, H, W]
        start = torch.where(start_masks.unsqueeze(1), push_pull_inpaint(start, keep), start)
        start_masks = torch.zeros_like(start_masks)
    seen = start.expand(images.shape[0], *start.shape)  # [B, V, 3, H, W]
    unseen = start_masks.expand(masks.shape[0], *start_masks.shape)  # [B, V, H, W]
    filled, unseen_steps = [], []
    for t in range(images.shape[1]):
        hidden = masks[:, t].bool()
        seen = torch.where(hidden.unsqueeze(2), seen, images[:, t])
        unseen = unseen & hidden
        filled.append(seen)
        unseen_steps.append(unseen)
    robot = replace(prediction.robot, masks=torch.stack(unseen_steps, dim=1))
    return replace(prediction, images=torch.stack(filled, dim=1), robot=robot)

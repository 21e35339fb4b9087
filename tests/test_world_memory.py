from __future__ import annotations

import pytest
import torch

from rac_core.world_memory import WorldMemory

V, H, W = 2, 12, 16


def frames(steps: int = 4, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """[T, V, H, W, 3] uint8 images and [T, V, H, W] masks of a robot block moving right on a fixed base."""
    g = torch.Generator().manual_seed(seed)
    images = torch.randint(0, 256, (steps, V, H, W, 3), generator=g, dtype=torch.uint8)
    masks = torch.zeros(steps, V, H, W, dtype=torch.bool)
    for t in range(steps):
        masks[t, :, 3:9, 2 + 3 * t : 7 + 3 * t] = True
        masks[t, :, 10:, :3] = True
    return images, masks


def test_the_latest_world_colour_of_each_pixel_is_remembered() -> None:
    images, masks = frames()
    memory = WorldMemory.from_frames(images, masks, margin=0)
    assert torch.equal(memory.known, (~masks).any(0)) and not bool(memory.known[:, 10:, :3].any())
    for v in range(V):
        for y, x in [(0, 0), (5, 3), (5, 14), (4, 9), (11, 1)]:
            seen = [t for t in range(len(images)) if not masks[t, v, y, x]]
            expected = images[seen[-1], v, y, x].float() / 255 if seen else torch.zeros(3)
            assert torch.allclose(memory.colours[v, :, y, x], expected)
    assert float(memory.colours.permute(0, 2, 3, 1)[~memory.known].abs().max()) == 0.0


def test_updates_one_frame_at_a_time_equal_the_batch() -> None:
    images, masks = frames()
    memory = WorldMemory.empty(V, H, W)
    for t in range(len(images)):
        memory = memory.update(images[t], masks[t], margin=1)
    batch = WorldMemory.from_frames(images, masks, margin=1)
    assert torch.equal(memory.known, batch.known) and torch.equal(memory.colours, batch.colours)


def test_a_margin_leaves_out_the_pixels_next_to_the_robot() -> None:
    images, masks = frames(steps=1)
    memory = WorldMemory.from_frames(images, masks, margin=1)
    assert not bool(memory.known[:, 2:10, 1:8].any())  # the block 3:9 x 2:7 grown by one pixel
    assert bool(memory.known[:, 1].all()) and bool(memory.known[:, 3:9, 8:].all())


def test_bad_shapes_are_refused_with_what_was_given() -> None:
    images, masks = frames()
    with pytest.raises(ValueError, match=r"\[T, V, H, W, 3\]"):
        WorldMemory.from_frames(images[0], masks[0])
    with pytest.raises(ValueError, match="V, H, W = 2, 12, 16"):
        WorldMemory.empty(V, H, W).update(images[0, :1], masks[0, :1])
    with pytest.raises(ValueError, match="bool known"):
        WorldMemory(torch.zeros(V, 3, H, W), torch.zeros(V, H, W))


def test_fill_takes_the_remembered_colour_only_where_it_is_known() -> None:
    images, masks = frames()
    memory = WorldMemory.from_frames(images[:1], masks[:1], margin=0)
    now = torch.rand(V, 3, H, W)
    hidden = torch.zeros(V, H, W, dtype=torch.bool)
    hidden[:, 3:9, 2:12] = True  # partly where the first frame's robot stood, never seen
    filled, left = memory.fill(now, hidden)
    assert torch.equal(left, hidden & ~memory.known)
    remembered = hidden & memory.known
    assert torch.equal(filled.permute(0, 2, 3, 1)[remembered], memory.colours.permute(0, 2, 3, 1)[remembered])
    assert torch.equal(filled.permute(0, 2, 3, 1)[~remembered], now.permute(0, 2, 3, 1)[~remembered])
    with pytest.raises(ValueError, match=r"Prediction.start_memory holds \[V, H, W\] = \[2, 12, 16\]"):
        memory.fill(now[:, :, :4], hidden[:, :4], "Prediction.start_memory")

"""World-pixel PSNR by pixel set: the sets partition the world pixels, the no-change floor scores them."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from torch.utils.data import Dataset

from rac_core.eval.metrics import PSNR_CAP_DB
from rac_core.eval.world_pixels import PIXEL_SETS, CopyStart, pixel_sets, world_pixel_breakdown
from rac_core.world_models.learned import LearnedWorldModel
from rac_core.world_models.svg import SVG, SVGOptions, make_spec

H, W, T = 12, 16, 3


class SlidingRobot(Dataset):
    """A still, random world; a 4-pixel-wide robot (bright red) moves 3 pixels right per frame."""

    def __init__(self, size: int = 3) -> None:
        g = torch.Generator().manual_seed(0)
        world = torch.randint(0, 200, (size, 1, H, W, 3), generator=g, dtype=torch.uint8).expand(-1, T + 1, -1, -1, -1).clone()
        self.masks = torch.zeros(size, T + 1, H, W, dtype=torch.bool)
        for t in range(T + 1):
            self.masks[:, t, 2:10, 1 + 3 * t : 5 + 3 * t] = True
        world[self.masks] = torch.tensor([255, 0, 0], dtype=torch.uint8)
        self.images = world
        self.states = torch.zeros(size, T + 1, 5)
        self.actions = torch.zeros(size, T, 2)

    def __len__(self) -> int:
        return self.images.shape[0]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {"images": self.images[i], "masks": self.masks[i], "states": self.states[i], "actions": self.actions[i]}


def test_the_sets_partition_the_world_pixels() -> None:
    masks = SlidingRobot().masks
    sets = pixel_sets(masks, margin=1)
    assert "moved" not in sets  # it needs the images
    world, seen, hidden, near, away = (sets[s] for s in PIXEL_SETS if s != "moved")
    assert torch.equal(seen | hidden, world) and not (seen & hidden).any()
    assert torch.equal(near | away, seen) and not (near & away).any()
    assert away.sum() < seen.sum() and near.any()
    assert hidden[:, 0].sum() == masks.shape[0] * 8 * 3  # the first step uncovers 3 of the robot's 4 columns
    assert torch.equal(pixel_sets(masks, margin=0)["away"], seen)


def test_copying_the_start_frame_is_exact_where_the_world_was_seen() -> None:
    """A still world: copying the start frame is perfect on seen pixels and wrong exactly where the
    robot stood at the start (its red is not the world behind it)."""
    data = SlidingRobot()
    results = world_pixel_breakdown({"copy": CopyStart()}, {"slide": data}, margin=1)
    scores = results.psnr["copy"]["slide"]
    assert scores["seen"] == scores["near"] == scores["away"] == PSNR_CAP_DB
    assert scores["disoccluded"] < 15.0 and scores["world"] < scores["seen"]
    errors = results.error_share["copy"]["slide"]  # all of the error is where the robot stood
    assert errors["world"] == 1.0 and math.isclose(errors["disoccluded"], 1.0) and errors["seen"] == errors["away"] == 0.0
    share = results.share["slide"]
    assert math.isclose(share["seen"] + share["disoccluded"], share["world"], rel_tol=1e-6)
    assert math.isclose(share["world"], 1.0 - 32 / (H * W), rel_tol=1e-6)


class PushedBlock(SlidingRobot):
    """:class:`SlidingRobot` on a grey world with a blue 1 x 2 block in the bottom row moving 1 pixel right per frame.

    Each sample's actions carry its index, so :class:`Oracle` can return its true frames.
    """

    def __init__(self, size: int = 3) -> None:
        super().__init__(size)
        self.images[~self.masks] = 128
        for t in range(T + 1):
            self.images[:, t, H - 1, 1 + t : 3 + t] = torch.tensor([0, 0, 255], dtype=torch.uint8)
        self.actions = torch.arange(size, dtype=torch.float32)[:, None, None].expand(-1, T, 2).clone()


class Oracle:
    """Predicts a :class:`PushedBlock` sample's true frames (read through the index in its actions)."""

    stochastic = False

    def __init__(self, data: PushedBlock) -> None:
        self.frames = data.images.permute(0, 1, 4, 2, 3).float() / 255

    def predict_sequences(self, start, actions, masks, states, *, sample, generator=None) -> torch.Tensor:
        return self.frames[actions[:, 0, 0].long(), 1:]


def test_moved_pixels_are_where_the_world_changes_away_from_the_robot() -> None:
    data = PushedBlock()
    images = data.images.permute(0, 1, 4, 2, 3).float() / 255
    sets = pixel_sets(data.masks, margin=1, images=images)
    moved = sets["moved"]
    assert not (moved & ~sets["away"]).any()
    # Step t: the block's columns 1-2 at the start and 1+t..2+t now differ in 2 * min(t, 2) pixels of the bottom row.
    assert moved[0].sum((-2, -1)).tolist() == [2, 4, 4]
    assert moved[0, 0, H - 1, [1, 3]].all() and moved[0, 0].sum() == 2
    results = world_pixel_breakdown({"copy": CopyStart(), "oracle": Oracle(data)}, {"push": data}, margin=1)
    assert results.psnr["copy"]["push"]["moved"] < 10.0 and results.psnr["copy"]["push"]["away"] > 15.0
    assert results.psnr["oracle"]["push"]["moved"] == PSNR_CAP_DB
    assert math.isclose(results.share["push"]["moved"], 10 / 3 / (H * W), rel_tol=1e-6)
    with pytest.raises(ValueError, match=r"images must be \[N, T\+1, 3, H, W\]"):
        pixel_sets(data.masks, images=images[:, :, :, :-1])


def test_a_still_world_has_no_moved_pixels() -> None:
    scores = world_pixel_breakdown({"copy": CopyStart()}, {"slide": SlidingRobot()}, margin=1).psnr
    assert math.isnan(scores["copy"]["slide"]["moved"])


class RememberedSlidingRobot(SlidingRobot):
    """:class:`SlidingRobot` whose samples carry a memory that saw the whole world behind the robot."""

    def __init__(self, size: int = 3) -> None:
        super().__init__(size)
        world = torch.randint(0, 200, (size, H, W, 3), generator=torch.Generator().manual_seed(0), dtype=torch.uint8)
        assert torch.equal(world[~self.masks[:, 0]], self.images[:, 0][~self.masks[:, 0]])  # the same still world
        self.world = world.permute(0, 3, 1, 2).float() / 255

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        sample = super().__getitem__(i)
        sample["memory_colours"], sample["memory_known"] = self.world[i], torch.ones(H, W, dtype=torch.bool)
        return sample


def test_a_model_with_world_memory_fills_what_the_robot_uncovers() -> None:
    torch.manual_seed(0)
    options = SVGOptions(channels=(4, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4, space_to_depth=False)
    network = SVG(make_spec("ra", options, (W, H), 2))
    with torch.no_grad():  # alpha shut: every pixel copies the previous frame, as a still world needs
        network.decoder.out.weight.zero_()
        network.decoder.out.bias[3:] = -30.0
    models = {"RA": LearnedWorldModel("ra", network), "RA+memory": LearnedWorldModel("ra", network, world_memory=True)}
    scores = world_pixel_breakdown(models, {"slide": RememberedSlidingRobot()}, margin=1).psnr
    assert scores["RA"]["slide"]["disoccluded"] < 15.0  # black where the robot stood
    assert scores["RA+memory"]["slide"]["disoccluded"] > 45.0 and scores["RA+memory"]["slide"]["world"] > 45.0
    with pytest.raises(ValueError, match="world_memory=True"):
        world_pixel_breakdown({"RA+memory": models["RA+memory"]}, {"slide": SlidingRobot()})


def test_a_mask_margin_scores_every_row_on_the_grown_masks_world() -> None:
    data = SlidingRobot()
    plain = world_pixel_breakdown({"copy": CopyStart()}, {"slide": data}, margin=1)
    grown = world_pixel_breakdown({"copy": CopyStart()}, {"slide": data}, margin=1, mask_margin=1)
    assert grown.share["slide"]["world"] < plain.share["slide"]["world"]
    assert grown.mask_margin == 1 and "grown by 1 px" in grown.to_markdown()
    # The robot (8 x 4) grown by 1 px is 10 x 6: 60 of the 192 pixels are robot in every frame.
    assert math.isclose(grown.share["slide"]["world"], 1.0 - 60 / (H * W), rel_tol=1e-6)


def test_results_are_written_as_json_and_markdown(tmp_path: Path) -> None:
    results = world_pixel_breakdown({"copy": CopyStart()}, {"slide": SlidingRobot()}, tmp_path, max_sequences=2)
    assert results.sequences == {"slide": 2}
    table = (tmp_path / "world_pixels.md").read_text()
    assert "| copy | " in table and "slide: disoccluded" in table and "share of the image" in table
    assert "Share of the world's squared error" in table and "slide: near" in table
    assert (tmp_path / "world_pixels.json").is_file()


def test_bad_input_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"masks must be \[N, T\+1, H, W\]"):
        pixel_sets(torch.zeros(2, 1, H, W, dtype=torch.bool))
    with pytest.raises(ValueError, match="margin must be >= 0"):
        pixel_sets(torch.zeros(2, 3, H, W, dtype=torch.bool), margin=-1)
    with pytest.raises(ValueError, match="at least one model"):
        world_pixel_breakdown({}, {"slide": SlidingRobot()})

import pytest
import torch

from rac_core.occlusion import fill_hidden_pixels
from rac_core.testing.costs import make_prediction
from rac_core.world_memory import WorldMemory


def _one_pixel_prediction(values, hidden, start_value=0.5, start_hidden=False):
    """A 1x1-pixel, one-view, one-candidate prediction with per-step ``values`` and ``hidden`` flags."""
    prediction = make_prediction(torch.Generator().manual_seed(0), 1, len(values), 1, 1, 1)
    prediction.images = torch.tensor(values).reshape(1, -1, 1, 1, 1, 1).expand(1, -1, 1, 3, 1, 1).clone()
    prediction.robot.masks = torch.tensor(hidden).reshape(1, -1, 1, 1, 1)
    prediction.start_images = torch.full((1, 3, 1, 1), start_value)
    prediction.start_masks = torch.tensor([[[start_hidden]]])
    return prediction


def test_a_hidden_pixel_keeps_its_last_visible_value():
    filled = fill_hidden_pixels(_one_pixel_prediction([0.1, 0.2, 0.3, 0.4], [False, True, True, False]))
    assert filled.images[0, :, 0, 0, 0, 0].tolist() == pytest.approx([0.1, 0.1, 0.1, 0.4])
    assert not filled.robot.masks.any()


def test_a_pixel_hidden_from_the_start_takes_the_observed_value():
    filled = fill_hidden_pixels(_one_pixel_prediction([0.1, 0.2], [True, True], start_value=0.7))
    assert filled.images[0, :, 0, 0, 0, 0].tolist() == pytest.approx([0.7, 0.7])
    assert not filled.robot.masks.any()


def test_only_never_seen_pixels_stay_masked():
    filled = fill_hidden_pixels(_one_pixel_prediction([0.1, 0.2, 0.3], [True, False, True], start_hidden=True))
    assert filled.robot.masks[0, :, 0, 0, 0].tolist() == [True, False, False]
    assert filled.images[0, 2, 0, 0, 0, 0].item() == pytest.approx(0.2)


def test_the_world_memory_fills_what_the_start_frame_hid():
    prediction = _one_pixel_prediction([0.1, 0.2, 0.3], [True, True, False], start_value=0.9, start_hidden=True)
    prediction.start_memory = WorldMemory(torch.full((1, 3, 1, 1), 0.25), torch.tensor([[[True]]]))
    filled = fill_hidden_pixels(prediction)
    assert filled.images[0, :, 0, 0, 0, 0].tolist() == pytest.approx([0.25, 0.25, 0.3])
    assert not filled.robot.masks.any()
    prediction.start_memory = WorldMemory.empty(1, 1, 1)  # nothing remembered: as without a memory
    assert fill_hidden_pixels(prediction).robot.masks[0, :, 0, 0, 0].tolist() == [True, True, False]
    prediction.start_memory = WorldMemory.empty(2, 1, 1)
    with pytest.raises(ValueError, match="start_memory"):
        fill_hidden_pixels(prediction)


def test_never_seen_pixels_can_take_the_start_frame_inpainted_from_around_them():
    prediction = make_prediction(torch.Generator().manual_seed(1), 2, 3, 1, 4, 4)
    start = torch.full((1, 3, 4, 4), 0.25)
    start[..., 1, 1] = 0.9  # under the robot at the start: not what is there
    prediction.start_images = start
    prediction.start_masks = torch.zeros(1, 4, 4, dtype=torch.bool)
    prediction.start_masks[0, 1, 1] = True
    prediction.robot.masks = torch.ones(2, 3, 1, 4, 4, dtype=torch.bool)  # hidden at every step
    excluded = fill_hidden_pixels(prediction)
    assert excluded.robot.masks[..., 1, 1].all() and excluded.robot.masks.sum() == 6
    inpainted = fill_hidden_pixels(prediction, never_seen="inpaint")
    assert not inpainted.robot.masks.any()
    torch.testing.assert_close(inpainted.images[..., 1, 1], torch.full((2, 3, 1, 3), 0.25))  # the table around it
    torch.testing.assert_close(inpainted.images[..., 0, 0], torch.full((2, 3, 1, 3), 0.25))  # seen pixels: their start value
    twice = fill_hidden_pixels(inpainted, never_seen="inpaint")
    assert torch.equal(twice.images, inpainted.images)
    with pytest.raises(ValueError, match="never_seen must be"):
        fill_hidden_pixels(prediction, never_seen="guess")


def test_filling_is_idempotent_and_leaves_the_input_alone():
    prediction = make_prediction(torch.Generator().manual_seed(3), 4, 5, 2, 6, 8, mask_fraction=0.5)
    images, masks = prediction.images.clone(), prediction.robot.masks.clone()
    once = fill_hidden_pixels(prediction)
    twice = fill_hidden_pixels(once)
    assert torch.equal(once.images, twice.images) and torch.equal(once.robot.masks, twice.robot.masks)
    assert torch.equal(prediction.images, images) and torch.equal(prediction.robot.masks, masks)


def test_missing_start_frame_is_a_clear_error():
    prediction = make_prediction(torch.Generator().manual_seed(0), 2, 3, 1, 4, 4)
    prediction.start_images = None
    with pytest.raises(ValueError, match="start_images"):
        fill_hidden_pixels(prediction)


def test_start_frame_of_the_wrong_size_is_a_clear_error():
    prediction = make_prediction(torch.Generator().manual_seed(0), 2, 3, 1, 4, 4)
    prediction.start_images = torch.zeros(1, 3, 5, 4)
    with pytest.raises(ValueError, match=r"\(1, 3, 5, 4\)"):
        fill_hidden_pixels(prediction)

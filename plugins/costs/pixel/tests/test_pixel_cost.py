import pytest
import torch
from pydantic import ValidationError

from rac_core.images import to_model
from rac_core.testing.costs import CostContract, make_goal, make_prediction
from rac_cost_pixel import PixelCost, PixelCostConfig


class TestPixelCost(CostContract):
    kind = "pixel"


class TestPixelCostAllSteps(CostContract):
    kind = "pixel"
    config = {"steps": "all"}
    views = 2


@pytest.fixture
def data():
    generator = torch.Generator().manual_seed(0)
    return make_prediction(generator, 4, 3, 2, 6, 8), make_goal(generator, 2, 6, 8)


def test_is_the_mean_squared_error_of_the_last_image(data):
    prediction, goal = data
    expected = (prediction.images[:, -1] - to_model(goal.images)).square().flatten(1).mean(1)
    torch.testing.assert_close(PixelCost()(prediction, goal), expected)


def test_all_steps_sums_the_per_step_errors(data):
    prediction, goal = data
    per_step = (prediction.images - to_model(goal.images)).square().flatten(2).mean(2)  # [B, T]
    torch.testing.assert_close(PixelCost(steps="all")(prediction, goal), per_step.sum(1))
    assert not torch.allclose(PixelCost(steps="all")(prediction, goal), PixelCost()(prediction, goal))


def test_robot_pixels_count(data):
    prediction, goal = data
    before = PixelCost()(prediction, goal)
    prediction.images = torch.where(prediction.robot.masks.unsqueeze(3), 1.0 - prediction.images, prediction.images)
    assert not torch.allclose(PixelCost()(prediction, goal), before)


def test_earlier_steps_are_ignored_with_last(data):
    prediction, goal = data
    before = PixelCost()(prediction, goal)
    prediction.images[:, :-1] = 0.0
    torch.testing.assert_close(PixelCost()(prediction, goal), before)


def test_config_rejects_unknown_steps():
    with pytest.raises(ValidationError, match="steps"):
        PixelCostConfig(steps="first")


def test_rejects_predictions_that_are_not_six_dimensional(data):
    prediction, goal = data
    prediction.images = prediction.images[:, -1]
    with pytest.raises(ValueError, match=r"\[B, T, V, 3, H, W\]"):
        PixelCost()(prediction, goal)

import pytest
import torch
from pydantic import ValidationError

from rac_core.protocols import Goal
from rac_core.registry import BuildContext
from rac_core.testing.costs import CostContract, make_goal, make_prediction
from rac_cost_multiview import MultiviewCost, MultiviewCostConfig
from rac_cost_pixel import PixelCost
from rac_cost_ra import RobotAwareCost


class TestMultiviewRobotAware(CostContract):
    kind = "multiview"
    config = {"inner": {"kind": "ra"}}
    views = 2


class TestMultiviewPixelWeightedSumAllSteps(CostContract):
    kind = "multiview"
    config = {"inner": {"kind": "pixel"}, "weights": [1.0, 0.5, 2.0], "reduce": "sum", "steps": "all"}
    views = 3


@pytest.fixture
def data():
    generator = torch.Generator().manual_seed(0)
    return make_prediction(generator, 4, 3, 2, 6, 8), make_goal(generator, 2, 6, 8)


def _single_view(prediction, goal, v):
    """The prediction and goal of view ``v`` alone, built independently of the multiview cost."""
    one = make_prediction(torch.Generator(), 4, 3, 1, 6, 8)
    one.images = prediction.images[:, :, v : v + 1]
    one.robot.masks = prediction.robot.masks[:, :, v : v + 1]
    one.robot.ee_pose = prediction.robot.ee_pose
    return one, Goal(images=goal.images[v : v + 1], ee_pose=goal.ee_pose)


def _build(**fields):
    return MultiviewCost.from_config(MultiviewCostConfig(**fields), BuildContext())


def test_weighted_mean_of_per_view_costs(data):
    prediction, goal = data
    inner = RobotAwareCost(ee_weight=0.5)
    per_view = [inner(*_single_view(prediction, goal, v)) for v in range(2)]
    cost = _build(inner={"kind": "ra", "ee_weight": 0.5}, weights=[1.0, 3.0])
    torch.testing.assert_close(cost(prediction, goal), (per_view[0] + 3.0 * per_view[1]) / 4.0)


def test_sum_adds_weighted_views(data):
    prediction, goal = data
    per_view = [PixelCost()(*_single_view(prediction, goal, v)) for v in range(2)]
    cost = _build(inner={"kind": "pixel"}, weights=[2.0, 1.0], reduce="sum")
    torch.testing.assert_close(cost(prediction, goal), 2.0 * per_view[0] + per_view[1])


def test_all_steps_equals_inner_all_steps(data):
    prediction, goal = data
    per_view = [RobotAwareCost(ee_weight=1.0, steps="all")(*_single_view(prediction, goal, v)) for v in range(2)]
    cost = _build(inner={"kind": "ra", "ee_weight": 1.0}, steps="all")
    torch.testing.assert_close(cost(prediction, goal), (per_view[0] + per_view[1]) / 2)


def test_the_goal_gripper_reaches_the_inner_cost(data):
    prediction, goal = data
    prediction.robot.ee_state[..., 4] = 0.0  # open in every candidate
    cost = _build(inner={"kind": "ra", "ee_weight": 1.0, "gripper_weight": 0.2})
    before = cost(prediction, goal)
    goal.gripper = 1.0  # the goal wants it closed
    torch.testing.assert_close(cost(prediction, goal) - before, torch.full((4,), 0.2))


def test_a_change_in_one_view_changes_the_cost(data):
    prediction, goal = data
    cost = _build(inner={"kind": "ra"}, weights=[1.0, 1.0])
    before = cost(prediction, goal)
    prediction.images[:, -1, 1] = 1.0 - prediction.images[:, -1, 1]
    assert not torch.allclose(cost(prediction, goal), before)
    zero_weight = _build(inner={"kind": "ra"}, weights=[1.0, 0.0])
    reference = zero_weight(prediction, goal)
    prediction.images[:, -1, 1] = 0.0
    torch.testing.assert_close(zero_weight(prediction, goal), reference)


def test_inner_config_is_validated_by_its_kind():
    config = MultiviewCostConfig(inner={"kind": "ra", "ee_weight": 2.0})
    assert type(config.inner).__name__ == "RobotAwareCostConfig" and config.inner.ee_weight == 2.0
    assert MultiviewCostConfig.model_validate(config.model_dump()) == config
    with pytest.raises(ValidationError, match="ee_weight"):
        MultiviewCostConfig(inner={"kind": "ra", "ee_weight": -1.0})
    with pytest.raises(ValidationError, match="no_such_field"):
        MultiviewCostConfig(inner={"kind": "ra", "no_such_field": 1})


def test_unknown_inner_kind_lists_installed_costs():
    with pytest.raises(ValidationError, match=r"unknown cost kind 'nope'; installed cost kinds: .*pixel.*ra"):
        MultiviewCostConfig(inner={"kind": "nope"})
    with pytest.raises(ValidationError, match="inner"):
        MultiviewCostConfig(inner={"ee_weight": 1.0})


def test_inner_steps_is_rejected_in_favour_of_the_multiview_steps():
    with pytest.raises(ValidationError, match="set steps on the multiview cost"):
        MultiviewCostConfig(inner={"kind": "pixel", "steps": "all"})


@pytest.mark.parametrize("weights", [[-1.0, 1.0], [0.0, 0.0], []])
def test_config_rejects_bad_weights(weights):
    with pytest.raises(ValidationError, match="weights"):
        MultiviewCostConfig(inner={"kind": "pixel"}, weights=weights)


def test_weight_count_must_match_views(data):
    prediction, goal = data
    with pytest.raises(ValueError, match="3 weights but the prediction has 2 view"):
        _build(inner={"kind": "pixel"}, weights=[1.0, 1.0, 1.0])(prediction, goal)


def test_mask_view_mismatch_names_both_shapes(data):
    prediction, goal = data
    prediction.robot.masks = prediction.robot.masks[:, :, :1]
    with pytest.raises(ValueError, match=r"\(4, 3, 1, 6, 8\).*\(4, 3, 2, 3, 6, 8\)"):
        _build(inner={"kind": "ra"})(prediction, goal)


def test_inner_kinds_come_from_the_registry_in_the_validation_context():
    from rac_core.registry import Registry

    with pytest.raises(ValidationError, match="no cost kinds are installed"):
        MultiviewCostConfig.model_validate({"inner": {"kind": "ra"}}, context={"registry": Registry()})


class TestMultiviewRobotAwareLastSeenAllSteps(CostContract):
    kind = "multiview"
    config = {"inner": {"kind": "ra", "hidden": "last_seen"}, "steps": "all"}
    views = 2


def test_multiview_last_seen_looks_back_along_the_whole_rollout(data):
    prediction, goal = data
    per_view = []
    for v in range(2):
        one, one_goal = _single_view(prediction, goal, v)
        one.start_images, one.start_masks = prediction.start_images[v : v + 1], prediction.start_masks[v : v + 1]
        per_view.append(RobotAwareCost(hidden="last_seen")(one, one_goal))
    cost = _build(inner={"kind": "ra", "hidden": "last_seen"})(prediction, goal)
    torch.testing.assert_close(cost, (per_view[0] + per_view[1]) / 2)

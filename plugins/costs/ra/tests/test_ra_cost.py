import pytest
import torch
from pydantic import ValidationError

from rac_core.images import to_model
from rac_core.protocols import Goal
from rac_core.testing.costs import CostContract, make_goal, make_prediction
from rac_cost_ra import RobotAwareCost, RobotAwareCostConfig


class TestRobotAwareCost(CostContract):
    kind = "ra"


class TestRobotAwareCostWithEndEffector(CostContract):
    kind = "ra"
    config = {"ee_weight": 2.0, "steps": "all"}
    views = 2


@pytest.fixture
def data():
    generator = torch.Generator().manual_seed(0)
    return make_prediction(generator, 4, 3, 2, 6, 8), make_goal(generator, 2, 6, 8)


def _invert_where(prediction, where):
    """Change every pixel selected by ``where [B, T, V, H, W]``."""
    prediction.images = torch.where(where.unsqueeze(3), 1.0 - prediction.images, prediction.images)


def test_ignores_changes_inside_the_robot_mask(data):
    prediction, goal = data
    before = RobotAwareCost()(prediction, goal)
    _invert_where(prediction, prediction.robot.masks)
    torch.testing.assert_close(RobotAwareCost()(prediction, goal), before)


def test_ignores_changes_inside_the_goal_exclusion_mask(data):
    prediction, goal = data
    goal.exclusion_mask = torch.zeros(2, 6, 8, dtype=torch.bool)
    goal.exclusion_mask[1, 2:5, 3:7] = True  # e.g. a human arm in the second view's goal image
    before = RobotAwareCost()(prediction, goal)
    _invert_where(prediction, goal.exclusion_mask.expand_as(prediction.robot.masks))
    torch.testing.assert_close(RobotAwareCost()(prediction, goal), before)


def test_sees_changes_outside_the_masks(data):
    prediction, goal = data
    before = RobotAwareCost()(prediction, goal)
    world = ~prediction.robot.masks
    world[1:] = False  # only candidate 0 changes
    _invert_where(prediction, world)
    after = RobotAwareCost()(prediction, goal)
    assert after[0] != before[0]
    torch.testing.assert_close(after[1:], before[1:])


def test_is_the_mean_squared_error_over_world_pixels(data):
    prediction, goal = data
    world = ~prediction.robot.masks[:, -1]  # [B, V, H, W]
    squared = (prediction.images[:, -1] - to_model(goal.images)).square().sum(2)
    expected = (squared * world).flatten(1).sum(1) / (3 * world.flatten(1).sum(1))
    torch.testing.assert_close(RobotAwareCost()(prediction, goal), expected)


def test_without_masks_equals_the_pixel_mean_squared_error(data):
    prediction, goal = data
    prediction.robot.masks = torch.zeros_like(prediction.robot.masks)
    expected = (prediction.images[:, -1] - to_model(goal.images)).square().flatten(1).mean(1)
    torch.testing.assert_close(RobotAwareCost()(prediction, goal), expected)


def test_no_world_pixels_gives_a_finite_zero_world_term(data):
    prediction, goal = data
    prediction.robot.masks = torch.ones_like(prediction.robot.masks)
    torch.testing.assert_close(RobotAwareCost()(prediction, goal), torch.zeros(4))


def test_ee_term_is_weighted_end_effector_distance(data):
    prediction, goal = data
    world_only = RobotAwareCost()(prediction, goal)
    distance = torch.linalg.vector_norm(prediction.robot.ee_pose[:, -1, :3] - goal.ee_pose[:3], dim=-1)
    torch.testing.assert_close(RobotAwareCost(ee_weight=3.0)(prediction, goal), world_only + 3.0 * distance)


def test_ee_term_ignores_yaw(data):
    prediction, goal = data
    before = RobotAwareCost(ee_weight=1.0)(prediction, goal)
    prediction.robot.ee_pose[..., 3] += 1.0
    torch.testing.assert_close(RobotAwareCost(ee_weight=1.0)(prediction, goal), before)


def test_yaw_term_weighs_the_wrapped_yaw_error(data):
    prediction, goal = data
    position_only = RobotAwareCost(ee_weight=2.0)(prediction, goal)
    error = prediction.robot.ee_pose[:, -1, 3] - goal.ee_pose[3]
    wrapped = torch.remainder(error + torch.pi, 2 * torch.pi) - torch.pi
    with_yaw = RobotAwareCost(ee_weight=2.0, yaw_weight=0.1)(prediction, goal)
    torch.testing.assert_close(with_yaw, position_only + 2.0 * 0.1 * wrapped.abs())
    prediction.robot.ee_pose[..., 3] += 2 * torch.pi  # a full turn is the same yaw
    torch.testing.assert_close(RobotAwareCost(ee_weight=2.0, yaw_weight=0.1)(prediction, goal), with_yaw)


def test_gripper_term_counts_only_for_goals_with_a_gripper(data):
    prediction, goal = data
    prediction.robot.ee_state[..., 4] = torch.tensor([0.0, 1.0, 0.0, 1.0])[:, None]
    no_gripper = RobotAwareCost(ee_weight=2.0, gripper_weight=0.3)(prediction, goal)
    goal.gripper = 1.0
    closed = RobotAwareCost(ee_weight=2.0, gripper_weight=0.3)(prediction, goal)
    torch.testing.assert_close(closed - no_gripper, torch.tensor([0.6, 0.0, 0.6, 0.0]))
    prediction.robot.ee_state = prediction.robot.ee_state[..., :4]
    with pytest.raises(ValueError, match=r"gripper command but predicted ee_state has shape \(4, 3, 4\)"):
        RobotAwareCost(ee_weight=2.0)(prediction, goal)


def test_ee_weight_without_goal_pose_is_a_clear_error(data):
    prediction, goal = data
    with pytest.raises(ValueError, match="ee_pose"):
        RobotAwareCost(ee_weight=1.0)(prediction, Goal(images=goal.images))
    RobotAwareCost()(prediction, Goal(images=goal.images))  # the world-only cost needs none


def test_all_steps_sums_per_step_costs(data):
    prediction, goal = data
    cost = RobotAwareCost(ee_weight=0.5, steps="all")
    per_step = []
    for t in range(3):
        prediction_t = make_prediction(torch.Generator(), 4, 1, 2, 6, 8)
        prediction_t.images = prediction.images[:, t : t + 1]
        prediction_t.robot.masks = prediction.robot.masks[:, t : t + 1]
        prediction_t.robot.ee_pose = prediction.robot.ee_pose[:, t : t + 1]
        per_step.append(RobotAwareCost(ee_weight=0.5)(prediction_t, goal))
    torch.testing.assert_close(cost(prediction, goal), torch.stack(per_step).sum(0))
    last = RobotAwareCost(ee_weight=0.5)(prediction, goal)
    torch.testing.assert_close(last, per_step[-1])


def test_mask_shape_mismatch_names_both_shapes(data):
    prediction, goal = data
    prediction.robot.masks = prediction.robot.masks[..., :-1]
    with pytest.raises(ValueError, match=r"\(4, 3, 2, 6, 7\).*\(4, 3, 2, 3, 6, 8\)"):
        RobotAwareCost()(prediction, goal)


def test_exclusion_mask_shape_mismatch_is_a_value_error(data):
    prediction, goal = data
    goal.exclusion_mask = torch.zeros(1, 6, 8, dtype=torch.bool)
    with pytest.raises(ValueError, match=r"exclusion_mask.*\(1, 6, 8\).*\[2, 6, 8\]"):
        RobotAwareCost()(prediction, goal)


@pytest.mark.parametrize("name", ["ee_weight", "yaw_weight", "gripper_weight"])
def test_config_and_constructor_reject_negative_weights(name):
    with pytest.raises(ValidationError, match=name):
        RobotAwareCostConfig(**{name: -1.0})
    with pytest.raises(ValueError, match=f"{name} must be >= 0"):
        RobotAwareCost(**{name: -1.0})


class TestRobotAwareCostLastSeen(CostContract):
    kind = "ra"
    config = {"hidden": "last_seen", "steps": "all"}
    views = 2


def _occlusion_case():
    """Candidate 0 leaves the world as observed and hides the object's start and goal spots under
    the robot; candidate 1 moves the object to the goal and shows it. One view, 4x4 pixels."""
    prediction = make_prediction(torch.Generator().manual_seed(0), 2, 1, 1, 4, 4)
    start = torch.zeros(1, 3, 4, 4)
    start[..., 0, 0] = 1.0  # the object, seen at its start
    goal_image = torch.zeros(1, 3, 4, 4)
    goal_image[..., 3, 3] = 1.0  # where the goal wants it
    prediction.start_images, prediction.start_masks = start, torch.zeros(1, 4, 4, dtype=torch.bool)
    prediction.images = torch.stack([torch.zeros(1, 1, 3, 4, 4), goal_image[None]])
    masks = torch.zeros(2, 1, 1, 4, 4, dtype=torch.bool)
    masks[0, ..., 0, 0] = masks[0, ..., 3, 3] = True
    prediction.robot.masks = masks
    goal = Goal(images=(goal_image * 255).round().to(torch.uint8).movedim(1, -1))
    return prediction, goal


def test_hiding_the_object_under_the_robot_is_free_when_hidden_pixels_are_excluded():
    prediction, goal = _occlusion_case()
    cost = RobotAwareCost(hidden="exclude")(prediction, goal)
    assert cost[0] <= cost[1]


def test_hiding_the_object_under_the_robot_costs_with_last_seen_pixels():
    prediction, goal = _occlusion_case()
    cost = RobotAwareCost(hidden="last_seen")(prediction, goal)
    assert cost[1] < cost[0]
    # The start spot still shows the object and the goal spot still shows table: 2 wrong pixels of 16.
    torch.testing.assert_close(cost[0], torch.tensor(2 / 16))


def _hand_over_the_goal_case():
    """The observed start hides the goal spot under the hand (never seen before); candidate 0 holds
    still, candidate 1 moves the hand away and shows the table there, the object untouched. 4x4 pixels."""
    prediction = make_prediction(torch.Generator().manual_seed(0), 2, 1, 1, 4, 4)
    table = torch.full((1, 3, 4, 4), 0.5)
    start = table.clone()
    start[..., 0, 0] = 1.0  # the object at its start, in view
    start[..., 3, 3] = 0.0  # the hand, over the goal spot
    start_masks = torch.zeros(1, 4, 4, dtype=torch.bool)
    start_masks[0, 3, 3] = True
    prediction.start_images, prediction.start_masks = start, start_masks
    moved_away = start.clone()
    moved_away[..., 3, 3] = 0.5
    prediction.images = torch.stack([start[None], moved_away[None]])
    masks = torch.zeros(2, 1, 1, 4, 4, dtype=torch.bool)
    masks[0, ..., 3, 3] = True  # the hand stays over the goal spot
    prediction.robot.masks = masks
    goal_image = table.clone()
    goal_image[..., 3, 3] = 1.0
    return prediction, Goal(images=(goal_image * 255).round().to(torch.uint8).movedim(1, -1))


def test_a_hand_over_the_goal_at_the_start_makes_holding_still_cheapest_unless_never_seen_pixels_are_inpainted():
    prediction, goal = _hand_over_the_goal_case()
    excluded = RobotAwareCost(hidden="last_seen")(prediction, goal)
    assert excluded[0] < excluded[1]  # holding still hides the goal spot's mismatch
    inpainted = RobotAwareCost(hidden="last_seen", never_seen="inpaint")(prediction, goal)
    # The hidden goal spot counts as the table around it, which is what moving away shows: a tie.
    torch.testing.assert_close(inpainted[0], inpainted[1], atol=2e-3, rtol=0)
    assert inpainted[0] > excluded[0]


def test_never_seen_inpaint_needs_last_seen():
    with pytest.raises(ValidationError, match="needs hidden: last_seen"):
        RobotAwareCostConfig(never_seen="inpaint")
    with pytest.raises(ValueError, match="needs hidden='last_seen'"):
        RobotAwareCost(never_seen="inpaint")
    with pytest.raises(ValueError, match="never_seen must be"):
        RobotAwareCost(hidden="last_seen", never_seen="guess")


def test_last_seen_without_a_start_frame_says_what_is_missing(data):
    prediction, goal = data
    prediction.start_images = None
    with pytest.raises(ValueError, match="start_images"):
        RobotAwareCost(hidden="last_seen")(prediction, goal)


def test_unknown_hidden_mode_is_rejected():
    with pytest.raises(ValidationError, match="hidden"):
        RobotAwareCostConfig(hidden="blur")

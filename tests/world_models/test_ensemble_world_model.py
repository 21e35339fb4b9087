"""The ``ensemble`` world model: the controller's cost is the mean of its members' costs, and bad
member lists are refused with their index (its WorldModelContract runs in test_world_model_contracts.py)."""

from __future__ import annotations

import os

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

import rac_core  # noqa: E402
from rac_core.build import BuildError, build_task  # noqa: E402
from rac_core.control.episodes import environment_for  # noqa: E402
from rac_core.plugins import get_registry  # noqa: E402
from rac_core.world_models.ensemble import EnsembleWorldModel  # noqa: E402

TINY = dict(channels=(4, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4)
CAMERA = {"name": "front", "width": 64, "height": 48, "eye": (0.32, 0.22, 0.38), "target": (-0.04, 0.0, 0.03), "fovy_deg": 55.0}


def controller_config(world_model: dict) -> dict:
    return {
        "robot": {"kind": "franka"},
        "world_model": world_model,
        "cost": {"kind": "ra"},
        "planner": {"kind": "cem", "samples": 8, "elites": 2, "iterations": 1, "horizon": 3},
        "cameras": [CAMERA],
        "action": {"low": [-0.03, -0.03], "high": [0.03, 0.03]},
    }


def test_the_objective_is_the_mean_of_the_members_objectives() -> None:
    members = [{"kind": "static"}, {"kind": "ra", **TINY}, {"kind": "ra", **TINY, "channels": (4, 8, 12)}]
    controller = rac_core.build(controller_config({"kind": "ensemble", "members": members}))
    assert isinstance(controller.world_model, EnsembleWorldModel) and len(controller.world_model.members) == 3
    task = build_task("push")
    env = environment_for(controller, task)
    try:
        instance = task.instance(0, controller.robot.spec)
        observation = task.reset(env, instance).to_observation()
        goal = task.goals(env, instance)[0]
        actions = torch.rand(5, 3, 2, generator=torch.Generator().manual_seed(0)) * 0.06 - 0.03
        ensemble = controller.objective(observation, goal)(actions)
        each = []
        for member in controller.world_model.members:
            alone = rac_core.Controller(controller.robot, member, controller.cost, controller.planner, controller.cameras, controller.bounds)
            each.append(alone.objective(observation, goal)(actions))
        assert ensemble.shape == (5,)
        assert not torch.allclose(each[0], each[1]), "the members must disagree for the test to mean anything"
        torch.testing.assert_close(ensemble, torch.stack(each).mean(0), rtol=1e-6, atol=1e-9)
        step = controller.plan(observation, goal)
        assert step.plan.shape == (3, 2) and torch.isfinite(torch.tensor(step.cost))
    finally:
        env.close()
        controller.close()


def test_bad_member_lists_are_refused() -> None:
    registry = get_registry()
    with pytest.raises(ValueError, match="at least 2"):
        registry.config("world_model", {"kind": "ensemble", "members": [{"kind": "static"}]})
    with pytest.raises(ValueError, match=r"members\[1\] needs a kind"):
        registry.config("world_model", {"kind": "ensemble", "members": [{"kind": "static"}, {"checkpoint": "a.pt"}]})
    with pytest.raises(ValueError, match=r"members\[0\] is itself an ensemble"):
        registry.config("world_model", {"kind": "ensemble", "members": [{"kind": "ensemble", "members": []}, {"kind": "static"}]})
    with pytest.raises(BuildError, match=r"members\[1\] takes 5-D actions"):
        rac_core.build(controller_config({"kind": "ensemble", "members": [{"kind": "static"}, {"kind": "static", "action_dim": 5}]}))
    with pytest.raises(BuildError, match="checkpoint not found"):
        rac_core.build(controller_config({"kind": "ensemble", "members": [{"kind": "static"}, {"kind": "ra", "checkpoint": "missing.pt"}]}))

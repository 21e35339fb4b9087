from __future__ import annotations

from dataclasses import replace
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from pydantic import ValidationError

from rac_core.build import BuildError, build_component
from rac_core.config import CameraConfig
from rac_core.plugins import PluginHost
from rac_core.protocols import Observation, RobotRollout, RobotState, WorldModel
from rac_core.registry import BuildContext
from rac_core.world_models.checkpoints import Checkpoint, library_versions, save_checkpoint
from rac_core.world_models.learned import LearnedWorldModel, RAWorldConfig, VFStateWorldConfig, VFWorldConfig
from rac_core.world_memory import WorldMemory
from rac_core.world_models.svg import SVG, SVGOptions, make_spec

TINY = dict(channels=(4, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4)
W, H = 64, 48


class Workspace:
    """A tiny robot normaliser: the RobotModel.normalise convention for a 1 m box centred at 0."""

    @staticmethod
    def normalise(ee_pose: torch.Tensor) -> torch.Tensor:
        return torch.cat([ee_pose[..., :3] + 0.5, ee_pose[..., 3:]], -1)


def cameras(views: int = 2, width: int = W, height: int = H) -> list:
    return [CameraConfig(name=f"cam{i}", width=width, height=height, eye=(0.7, 0.1 * i, 0.5)).to_camera() for i in range(views)]


def build(config, views: int = 2, width: int = W, height: int = H) -> LearnedWorldModel:
    registry = PluginHost().load().registry
    context = BuildContext(cameras=cameras(views, width, height), robot=Workspace(), seed=3)
    return build_component("world_model", config, context, registry)


def scene(batch: int = 5, steps: int = 3, views: int = 2, seed: int = 0) -> tuple[Observation, torch.Tensor, RobotRollout]:
    g = torch.Generator().manual_seed(seed)
    images = torch.randint(0, 256, (views, H, W, 3), generator=g, dtype=torch.uint8)
    masks = torch.zeros(batch, steps, views, H, W, dtype=torch.bool)
    for b in range(batch):
        for t in range(steps):
            masks[b, t, :, 10 + t : 20 + t, 5 * b : 5 * b + 12] = True
    current = torch.zeros(views, H, W, dtype=torch.bool)
    current[:, 10:20, 0:12] = True
    state = RobotState(joint_positions=torch.zeros(7), ee_pose=torch.tensor([0.1, -0.2, 0.05, 0.3]), gripper=torch.tensor(0.0))
    rollout = RobotRollout(
        ee_pose=torch.zeros(batch, steps, 4),
        ee_state=torch.rand(batch, steps, 5, generator=g),
        joint_positions=torch.zeros(batch, steps, 7),
        masks=masks,
        reachable=torch.ones(batch, steps, dtype=torch.bool),
    )
    actions = torch.randn(batch, steps, 2, generator=g) * 0.02
    return Observation(images=images, robot_state=state, robot_masks=current), actions, rollout


@pytest.mark.parametrize("config", [RAWorldConfig(**TINY), VFWorldConfig(**TINY), VFStateWorldConfig(**TINY)], ids=lambda c: c.kind)
def test_predict_folds_views_into_the_batch(config) -> None:
    model = build(config)
    assert isinstance(model, WorldModel) and model.image_size == (W, H) and model.action_dim == 2
    observation, actions, rollout = scene()
    prediction = model.predict(observation, actions, rollout)
    assert prediction.images.shape == (5, 3, 2, 3, H, W)
    assert prediction.robot is rollout
    for v in range(2):  # each view on its own gives the same frames
        single = Observation(observation.images[v : v + 1], observation.robot_state, robot_masks=observation.robot_masks[v : v + 1])
        alone = RobotRollout(rollout.ee_pose, rollout.ee_state, rollout.joint_positions, rollout.masks[:, :, v : v + 1], rollout.reachable)
        assert torch.allclose(model.predict(single, actions, alone).images[:, :, 0], prediction.images[:, :, v], atol=1e-5)


def test_predict_matches_the_backbone_rollout_with_the_normalised_current_state() -> None:
    model = build(RAWorldConfig(**TINY), views=1)
    observation, actions, rollout = scene(views=1)
    frames = model.predict(observation, actions, rollout).images[:, :, 0]
    now = torch.tensor([0.6, 0.3, 0.55, 0.3, 0.0])  # Workspace.normalise of ee_pose, then the gripper
    states = torch.cat([now.expand(5, 1, 5), rollout.ee_state], 1)
    masks = torch.cat([observation.robot_masks.expand(5, 1, H, W), rollout.masks[:, :, 0]], 1)
    start = observation.images[0].permute(2, 0, 1).float()[None] / 255
    with torch.inference_mode():
        expected = model.network.rollout(start, actions, masks, states)
    assert torch.allclose(frames, expected, atol=1e-6)


def test_a_mask_margin_zeroes_the_grown_masks_and_hands_them_to_the_cost() -> None:
    model = build(RAWorldConfig(**TINY, mask_margin=1), views=1)
    observation, actions, rollout = scene(views=1)
    prediction = model.predict(observation, actions, rollout)
    grown = prediction.robot.masks
    assert grown.shape == rollout.masks.shape and bool((grown >= rollout.masks).all()) and grown.sum() > rollout.masks.sum()
    ring = grown & ~rollout.masks  # the one-pixel band around each mask: zeroed like the robot itself
    assert float(prediction.images.permute(0, 1, 2, 4, 5, 3)[ring].abs().max()) == 0.0
    assert build(RAWorldConfig(**TINY), views=1).predict(observation, actions, rollout).robot is rollout


def test_predict_explains_missing_inputs() -> None:
    model = build(RAWorldConfig(**TINY))
    observation, actions, rollout = scene()
    with pytest.raises(ValueError, match="needs observation.robot_masks"):
        model.predict(Observation(observation.images, observation.robot_state), actions, rollout)
    with pytest.raises(ValueError, match=r"actions must be \[B, T, 2\]"):
        model.predict(observation, actions[..., :1], rollout)
    registry = PluginHost().load().registry
    no_robot = build_component("world_model", VFStateWorldConfig(**TINY), BuildContext(cameras=cameras()), registry)
    with pytest.raises(ValueError, match="needs the robot's normaliser"):
        no_robot.predict(observation, actions, rollout)


def test_sampling_config_gives_stochastic_predictions() -> None:
    observation, actions, rollout = scene()
    mean_model = build(VFWorldConfig(**TINY))
    sampled = build(VFWorldConfig(**TINY, sample=True))
    a = mean_model.predict(observation, actions, rollout).images
    assert torch.equal(a, mean_model.predict(observation, actions, rollout).images)
    b, c = sampled.predict(observation, actions, rollout).images, sampled.predict(observation, actions, rollout).images
    assert not torch.allclose(b, c)


def write_checkpoint(path: Path, kind: str = "ra", image_size: tuple[int, int] = (W, H), action_dim: int = 2) -> SVG:
    torch.manual_seed(7)
    network = SVG(make_spec(kind, SVGOptions(**TINY), image_size, action_dim))
    save_checkpoint(
        path,
        Checkpoint(kind=kind, spec=network.spec, model=network.state_dict(), step=12, config={}, versions=library_versions()),
    )
    return network


def test_checkpoint_weights_are_loaded(tmp_path: Path) -> None:
    network = write_checkpoint(tmp_path / "ra.pt")
    model = build(RAWorldConfig(checkpoint=tmp_path / "ra.pt"))
    for name, value in network.state_dict().items():
        assert torch.equal(model.network.state_dict()[name], value), name
    loaded = LearnedWorldModel.from_checkpoint(tmp_path / "ra.pt")
    assert loaded.kind == "ra" and loaded.spec == network.spec


@pytest.mark.parametrize(
    ("config", "cams", "message"),
    [
        (dict(), (32, 24), r"predicts 64x48 images, but the cameras are 32x24"),
        (dict(action_dim=5), (W, H), r"takes 2-D actions, but the config says action_dim=5"),
        (dict(g_dim=16), (W, H), r"g_dim: config 16, checkpoint 8"),
    ],
)
def test_checkpoint_mismatches_fail_at_build_time(tmp_path: Path, config: dict, cams: tuple[int, int], message: str) -> None:
    write_checkpoint(tmp_path / "ra.pt")
    with pytest.raises(BuildError, match=message) as info:
        build(RAWorldConfig(checkpoint=tmp_path / "ra.pt", **config), width=cams[0], height=cams[1])
    assert "ra.pt" in str(info.value)


def test_checkpoint_of_another_kind_is_refused(tmp_path: Path) -> None:
    write_checkpoint(tmp_path / "vf.pt", kind="vf")
    with pytest.raises(BuildError, match="holds a 'vf' world model, but the config asks for kind 'ra'"):
        build(RAWorldConfig(checkpoint=tmp_path / "vf.pt"))


def test_world_memory_reaches_the_backbone_for_every_view_and_is_on_by_default() -> None:
    observation, actions, rollout = scene()
    g = torch.Generator().manual_seed(9)
    memory = WorldMemory(torch.rand(2, 3, H, W, generator=g), torch.ones(2, H, W, dtype=torch.bool))
    remembered = replace(observation, world_memory=memory)
    plain = build(RAWorldConfig(**TINY)).predict(observation, actions, rollout).images  # no memory given: nothing filled
    assert torch.equal(build(RAWorldConfig(**TINY, world_memory=False)).predict(remembered, actions, rollout).images, plain)  # off: ignored
    prediction = build(RAWorldConfig(**TINY)).predict(remembered, actions, rollout)
    filled = prediction.images
    assert torch.equal(prediction.start_memory.colours, memory.colours)  # costs that fill hidden pixels read it
    uncovered = observation.robot_masks[None] & ~rollout.masks[:, 0]  # [B, V, H, W]
    got, expected = filled[:, 0].permute(0, 1, 3, 4, 2), memory.colours.permute(0, 2, 3, 1).expand(5, -1, -1, -1, -1)
    assert bool(uncovered.any()) and torch.allclose(got[uncovered], expected[uncovered])
    assert torch.equal(got[~uncovered], plain[:, 0].permute(0, 1, 3, 4, 2)[~uncovered])
    with pytest.raises(ValueError, match="holds 1 view"):
        build(RAWorldConfig(**TINY)).predict(replace(remembered, world_memory=WorldMemory.empty(1, H, W)), actions, rollout)


def test_world_memory_is_a_field_of_the_robot_aware_kind_only() -> None:
    with pytest.raises(ValidationError, match="world_memory"):
        VFStateWorldConfig(**TINY, world_memory=True)
    network = SVG(make_spec("vf", SVGOptions(**TINY), (W, H), 2))
    with pytest.raises(ValueError, match="robot-aware"):
        LearnedWorldModel("vf", network, world_memory=True)
    with pytest.raises(ValueError, match="robot-aware"):
        LearnedWorldModel("vf", network).filling_from_memory()
    plain = build(RAWorldConfig(**TINY, world_memory=False))
    twin = plain.filling_from_memory()
    assert twin.world_memory and not plain.world_memory and twin.network is plain.network
    assert (twin.normalise, twin.sample, twin.seed, twin.compile) == (plain.normalise, plain.sample, plain.seed, plain.compile)


@pytest.mark.skipif(not any(shutil.which(c) for c in ("g++", "c++", "clang++")), reason="torch.compile's CPU backend needs a C++ compiler")
def test_the_compiled_planning_rollout_predicts_what_the_eager_one_does() -> None:
    observation, actions, rollout = scene()
    g = torch.Generator().manual_seed(4)
    remembered = replace(observation, world_memory=WorldMemory(torch.rand(2, 3, H, W, generator=g), torch.rand(2, H, W, generator=g) > 0.5))
    eager, compiled = build(RAWorldConfig(**TINY)), build(RAWorldConfig(**TINY, compile=True))
    assert compiled.compile and not eager.compile and compiled.filling_from_memory().compile
    got = compiled.predict(remembered, actions, rollout).images
    assert compiled._compiled is not None  # it compiled, it did not fall back
    assert torch.allclose(got, eager.predict(remembered, actions, rollout).images, atol=1e-5)
    with pytest.raises(ValueError, match="robot.masks"):  # bad inputs raise as they do uncompiled, and compiling stays on
        compiled.predict(observation, actions, replace(rollout, masks=rollout.masks[:, :, :1]))
    assert compiled._compiled is not None


FAILED_COMPILER = """
import warnings, torch
from test_learned_world_model import RAWorldConfig, TINY, build, scene
observation, actions, rollout = scene()
model = build(RAWorldConfig(**TINY, compile=True))
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    got = model.predict(observation, actions, rollout).images
    again = model.predict(observation, actions, rollout).images
messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning) and "torch.compile" in str(w.message)]
assert len(messages) == 1 and "planning goes on uncompiled" in messages[0], messages
assert model._compiled is None
assert torch.equal(got, build(RAWorldConfig(**TINY)).predict(observation, actions, rollout).images) and torch.equal(got, again)
print("fell back")
"""


def test_a_failed_compilation_warns_once_and_plans_uncompiled(tmp_path: Path) -> None:
    # A real failure: no C++ compiler where inductor looks for one, and an empty cache so nothing compiled is found.
    env = {**os.environ, "CXX": str(tmp_path / "no-such-c++"), "TORCHINDUCTOR_CACHE_DIR": str(tmp_path / "cache")}
    done = subprocess.run(
        [sys.executable, "-c", FAILED_COMPILER], cwd=Path(__file__).parent, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0 and "fell back" in done.stdout, done.stderr[-3000:]

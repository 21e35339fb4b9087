"""The ``cyclegan`` world model: delegation to the inner model, build errors, translation quality
(its WorldModelContract runs in test_world_model_contracts.py)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from rac_core.build import BuildError, build_component
from rac_core.plugins import PluginHost
from rac_core.protocols import Observation
from rac_core.registry import BuildContext, Registry
from rac_core.testing.world_models import make_observation, make_rollout
from rac_core.world_models.cyclegan import CycleGANSpec, TranslatorCheckpoint, save_translator, translation_quality
from rac_core.world_models.cyclegan.networks import ResnetGenerator

TINY_SVG = dict(channels=(4, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4)
INNER = {"kind": "vf_state", **TINY_SVG}


def write_translator(path: Path, image_size: tuple[int, int] = (64, 48), seed: int = 0) -> Path:
    """An untrained tiny translator checkpoint."""
    spec = CycleGANSpec(image_size=image_size, ngf=4, ndf=4, blocks=1, disc_layers=2)
    torch.manual_seed(seed)
    nets = ResnetGenerator(spec), ResnetGenerator(spec)
    return save_translator(path, TranslatorCheckpoint(spec, nets[0].state_dict(), nets[1].state_dict(), {"a": "franka", "b": "so101"}))


@pytest.fixture(scope="module")
def registry() -> Registry:
    return PluginHost().load().registry


@pytest.fixture(scope="module")
def context(registry: Registry) -> BuildContext:
    from rac_core.config import CameraConfig
    from rac_core.testing.world_models import _UnitBox

    return BuildContext(cameras=[CameraConfig().to_camera()], seed=0, registry=registry, robot=_UnitBox())


def _build(registry: Registry, context: BuildContext, **fields):
    config = registry.config("world_model", {"kind": "cyclegan", "world_model": INNER, "action_dim": 5, **fields})
    return build_component("world_model", config, context, registry)


def test_predicts_what_the_inner_model_predicts_from_the_translated_images(registry: Registry, context: BuildContext, tmp_path: Path) -> None:
    model = _build(registry, context, translator=str(write_translator(tmp_path / "t.pt")))
    generator = torch.Generator().manual_seed(0)
    observation = make_observation(generator, 1, 48, 64)
    rollout = make_rollout(generator, 2, 3, 1, 48, 64)
    actions = torch.randn(2, 3, 5, generator=generator) * 0.01
    translated = model.translate(observation)
    assert isinstance(translated, Observation) and translated.images.dtype == torch.uint8
    assert not torch.equal(translated.images, observation.images), "an untrained generator changes the images"
    assert torch.equal(translated.robot_masks, observation.robot_masks)
    prediction = model.predict(observation, actions, rollout)
    torch.testing.assert_close(prediction.images, model.inner.predict(translated, actions, rollout).images, rtol=0, atol=0)


def test_build_errors_name_the_problem(registry: Registry, context: BuildContext, tmp_path: Path) -> None:
    with pytest.raises(BuildError, match="4-D actions"):
        _build(registry, context, translator=str(write_translator(tmp_path / "t.pt")), world_model={**INNER, "action_dim": 4})
    with pytest.raises(BuildError, match="works on 32x24 images, but the cameras are 64x48"):
        _build(registry, context, translator=str(write_translator(tmp_path / "small.pt", (32, 24))))
    with pytest.raises(BuildError, match="checkpoint not found"):
        _build(registry, context, translator=str(tmp_path / "missing.pt"))
    with pytest.raises(ValueError, match="cannot itself be a cyclegan"):
        registry.config("world_model", {"kind": "cyclegan", "translator": "t.pt", "world_model": {"kind": "cyclegan"}})
    with pytest.raises(ValueError, match="needs a kind"):
        registry.config("world_model", {"kind": "cyclegan", "translator": "t.pt", "world_model": {"checkpoint": "x.pt"}})


def _scene(n: int = 2, h: int = 8, w: int = 10) -> tuple[torch.Tensor, torch.Tensor]:
    """Grey frames with a red robot in the left half."""
    frames = torch.full((n, 3, h, w), 0.5)
    masks = torch.zeros(n, h, w, dtype=torch.bool)
    masks[:, :, : w // 2] = True
    frames[:, :, :, : w // 2] = torch.tensor([1.0, 0.0, 0.0]).view(3, 1, 1)
    return frames, masks


def test_identity_translator_keeps_the_world_and_the_distance() -> None:
    target, target_masks = _scene()
    source, source_masks = _scene(3)
    source[:, :, :, :5] = torch.tensor([0.0, 0.0, 1.0]).view(3, 1, 1)  # a blue source robot
    quality = translation_quality(lambda x: x.clone(), target, target_masks, source, source_masks)
    assert math.isinf(quality.world_psnr_db)
    assert quality.robot_colour_distance == pytest.approx(quality.robot_colour_distance_untranslated)
    assert quality.robot_colour_distance_untranslated == pytest.approx(2.0), "(1,0,0) vs (0,0,1): |mu_1 - mu_2|^2 = 2, no spread"
    assert quality.frames == 2 and quality.target_robot_pixels == 2 * 8 * 5 and quality.source_robot_pixels == 3 * 8 * 5
    assert quality.to_dict()["world_psnr_db"] is None


def test_a_translator_that_recolours_the_robot_and_shifts_the_world() -> None:
    target, target_masks = _scene()
    source, source_masks = _scene(3)
    source[:, :, :, :5] = torch.tensor([0.0, 0.0, 1.0]).view(3, 1, 1)

    def recolour(frames: torch.Tensor) -> torch.Tensor:
        out = frames + 0.1  # world pixels 0.5 -> 0.6: MSE 0.01, 20 dB
        out[:, :, :, :5] = torch.tensor([0.0, 0.0, 1.0]).view(3, 1, 1)
        return out

    quality = translation_quality(recolour, target, target_masks, source, source_masks)
    assert quality.world_psnr_db == pytest.approx(20.0)
    assert quality.robot_colour_distance == pytest.approx(0.0, abs=1e-12)
    assert quality.robot_colour_distance_untranslated == pytest.approx(2.0)


def test_colour_distance_counts_the_spread() -> None:
    """Equal means, different spreads: the distance is the covariance term, (s_1 - s_2)^2 per channel."""
    from rac_core.world_models.cyclegan.quality import colour_frechet_distance

    generator = torch.Generator().manual_seed(0)
    x = torch.randn(20000, 3, generator=generator, dtype=torch.float64) * 0.1
    y = torch.randn(20000, 3, generator=generator, dtype=torch.float64) * 0.3
    assert colour_frechet_distance(x, y) == pytest.approx(3 * (0.3 - 0.1) ** 2, rel=0.05)
    assert colour_frechet_distance(x, x) == pytest.approx(0.0, abs=1e-9)

from __future__ import annotations

import json
from pathlib import Path

import imageio.v3 as iio
import pytest
import torch
from torch.utils.data import Dataset

from rac_core.eval import SequencePredictor, evaluate_prediction
from rac_core.eval.metrics import PSNR_CAP_DB, psnr
from rac_core.world_models.learned import LearnedWorldModel
from rac_core.world_models.svg import SVG, SVGOptions, make_spec

H, W, T = 48, 64, 3


class Sequences(Dataset):
    """Random training-format samples; ``still`` makes every frame a copy of the first."""

    def __init__(self, size: int, seed: int, still: bool = False) -> None:
        g = torch.Generator().manual_seed(seed)
        self.images = torch.randint(0, 256, (size, T + 1, H, W, 3), generator=g, dtype=torch.uint8)
        if still:
            self.images[:] = self.images[:, :1]
        self.masks = torch.zeros(size, T + 1, H, W, dtype=torch.bool)
        self.masks[:, :, 30:, 20:30] = True
        self.states = torch.rand(size, T + 1, 5, generator=g)
        self.actions = torch.randn(size, T, 2, generator=g)

    def __len__(self) -> int:
        return self.images.shape[0]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {"images": self.images[i], "masks": self.masks[i], "states": self.states[i], "actions": self.actions[i]}


class CopyLast:
    """Predicts that nothing moves (deterministic)."""

    stochastic = False

    def predict_sequences(self, start, actions, masks, states, *, sample, generator=None):
        return start.unsqueeze(1).expand(-1, actions.shape[1], -1, -1, -1)


class Noisier:
    """Copies the start frame plus noise whose level depends on how often it was called: 0.3, 0.1, 0.2, ..."""

    stochastic = True
    levels = (0.3, 0.1, 0.2)

    def __init__(self) -> None:
        self.calls = 0

    def predict_sequences(self, start, actions, masks, states, *, sample, generator=None):
        level = self.levels[self.calls % 3] if sample else 0.5
        self.calls += 1
        frames = start.unsqueeze(1).expand(-1, actions.shape[1], -1, -1, -1)
        return (frames + level).clamp(0, 2)  # a constant offset: PSNR is known exactly


def tiny_model() -> LearnedWorldModel:
    torch.manual_seed(0)
    spec = make_spec("ra", SVGOptions(channels=(4, 8, 8), g_dim=8, z_dim=2, predictor_dim=8, latent_dim=4), (W, H), 2)
    return LearnedWorldModel("ra", SVG(spec))


def test_table_files_and_grids(tmp_path: Path) -> None:
    models = {"ra": tiny_model(), "copy": CopyLast()}
    assert all(isinstance(m, SequencePredictor) for m in models.values())
    datasets = {"robot_a": Sequences(5, 0), "robot_b": Sequences(3, 1)}
    results = evaluate_prediction(models, datasets, tmp_path, samples=2, batch_size=2, grids=3)
    assert results.sequences == {"robot_a": 5, "robot_b": 3}
    score = results.scores["world_psnr"]["ra"]["robot_b"]
    assert score.count == 3 and score.std >= 0 and 0 < score.mean < PSNR_CAP_DB
    saved = json.loads((tmp_path / "prediction.json").read_text())
    assert saved["scores"]["world_ssim"]["copy"]["robot_a"]["count"] == 5
    table = (tmp_path / "prediction.md").read_text()
    assert "| model | robot_a | robot_b |" in table and "| copy |" in table and "±" in table
    grids = sorted(p.name for p in (tmp_path / "grids").iterdir())
    assert grids == ["robot_a_00.png", "robot_a_01.png", "robot_a_02.png", "robot_b_00.png", "robot_b_01.png", "robot_b_02.png"]
    grid = iio.imread(tmp_path / "grids" / "robot_a_00.png")
    assert grid.shape == (4 * (H + 1) + 1, (T + 1) * (W + 1) + 1, 3)  # truth, masks, two models


def test_a_perfect_prediction_scores_the_cap() -> None:
    results = evaluate_prediction({"copy": CopyLast()}, {"still": Sequences(4, 2, still=True)}, samples=3)
    assert results.scores["world_psnr"]["copy"]["still"].mean == PSNR_CAP_DB
    assert results.scores["world_ssim"]["copy"]["still"].mean == pytest.approx(1.0)


def test_stochastic_models_score_the_best_of_k_samples() -> None:
    data = {"still": Sequences(4, 3, still=True)}
    best = evaluate_prediction({"noisy": Noisier()}, data, samples=3).scores["world_psnr"]["noisy"]["still"]
    single = evaluate_prediction({"noisy": Noisier()}, data, samples=1).scores["world_psnr"]["noisy"]["still"]
    start = to_float(data["still"].images[:, 0])
    # Best of levels 0.3, 0.1, 0.2 is 0.1; one sample means one prior-mean rollout (level 0.5 here).
    expected_best = psnr((start + 0.1).clamp(0, 2), start, data["still"].masks[:, 0]).mean()
    expected_single = psnr((start + 0.5).clamp(0, 2), start, data["still"].masks[:, 0]).mean()
    assert best.mean == pytest.approx(float(expected_best))
    assert single.mean == pytest.approx(float(expected_single))


def to_float(images: torch.Tensor) -> torch.Tensor:
    return images.permute(0, 3, 1, 2).float() / 255

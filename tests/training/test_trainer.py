from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from push_scenes import TINY, PushScenes

from rac_core.training import TrainConfig, finetune, load_checkpoint, train
from rac_core.training.data import EpochBatchSampler, mix_datasets
from rac_core.training.losses import image_l1, world_l1


@pytest.fixture(scope="module")
def scenes() -> PushScenes:
    return PushScenes(size=32, seed=0)


def config(**overrides) -> TrainConfig:
    settings = dict(TINY, kind="ra", steps=4, batch_size=4, log_every=2, image_every=2, checkpoint_every=2, schedule_k=2.0)
    settings.update(overrides)
    return TrainConfig(**settings)


def test_a_run_writes_checkpoint_config_and_tensorboard(tmp_path: Path, scenes: PushScenes) -> None:
    result = train(config(), [scenes], tmp_path, fingerprint={"shards": "abc"}, progress=False)
    assert result.step == 4 and result.kind == "ra"
    assert [h["step"] for h in result.history] == [2, 4]
    assert all(h["samples_per_s"] > 0 and h["loss"] > 0 for h in result.history)
    checkpoint = load_checkpoint(result.checkpoint)
    assert checkpoint.step == 4 and checkpoint.fingerprint == {"shards": "abc"}
    assert checkpoint.versions["torch"] == str(torch.__version__) and "rac-core" in checkpoint.versions
    assert checkpoint.config["lr"] == 3e-4 and checkpoint.optimizer is not None and len(checkpoint.rng) == 1
    assert json.loads((tmp_path / "train_config.json").read_text())["kind"] == "ra"
    events = list((tmp_path / "tb").glob("events.out.tfevents.*"))
    assert events

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logged = EventAccumulator(str(tmp_path / "tb")).Reload().Tags()
    assert {"train/loss", "train/l1", "train/kl", "train/samples_per_s", "train/teacher"} <= set(logged["scalars"])
    assert "train/rollouts" in logged["images"]
    assert not list(tmp_path.glob("*.tmp"))


def test_training_lowers_the_loss(tmp_path: Path, scenes: PushScenes) -> None:
    result = train(config(steps=40, log_every=10, lr=3e-3, checkpoint_every=100, image_every=100), [scenes], tmp_path, progress=False)
    losses = [h["l1"] for h in result.history]
    assert losses[-1] < 0.8 * losses[0], losses


def test_an_interrupted_run_resumes_bit_identical(tmp_path: Path, scenes: PushScenes) -> None:
    whole = train(config(steps=6, schedule_k=3.0), [scenes], tmp_path / "whole", progress=False)
    train(config(steps=3, schedule_k=3.0), [scenes], tmp_path / "split", progress=False)  # "killed" after 3
    resumed = train(config(steps=6, schedule_k=3.0), [scenes], tmp_path / "split", progress=False)
    assert resumed.step == 6 and [h["step"] for h in resumed.history] == [4, 6]
    a, b = load_checkpoint(whole.checkpoint), load_checkpoint(resumed.checkpoint)
    for name, value in a.model.items():
        assert torch.equal(value, b.model[name]), name
    assert whole.history[-1]["loss"] == resumed.history[-1]["loss"]
    assert a.optimizer["state"][0]["step"] == b.optimizer["state"][0]["step"] == 6


def test_resume_refuses_other_settings_or_data(tmp_path: Path, scenes: PushScenes) -> None:
    train(config(steps=2), [scenes], tmp_path, fingerprint="v1", progress=False)
    with pytest.raises(ValueError, match=r"other settings \(lr: 0.0003 -> 0.001\)"):
        train(config(steps=4, lr=1e-3), [scenes], tmp_path, fingerprint="v1", progress=False)
    with pytest.raises(ValueError, match="fingerprint 'v1', not 'v2'"):
        train(config(steps=4), [scenes], tmp_path, fingerprint="v2", progress=False)


def test_data_that_does_not_match_the_config_is_refused(tmp_path: Path, scenes: PushScenes) -> None:
    with pytest.raises(ValueError, match="2-D actions but the config says action_dim=5"):
        train(config(action_dim=5), [scenes], tmp_path, progress=False)
    with pytest.raises(ValueError, match="6 frames but the config expects 1 \\+ n_future = 4"):
        train(config(n_future=3), [scenes], tmp_path, progress=False)
    with pytest.raises(ValueError, match="fewer than one batch of 64"):
        train(config(batch_size=64), [scenes], tmp_path, progress=False)


@pytest.mark.parametrize("kind", ["vf", "vf_state"])
def test_baselines_train(tmp_path: Path, scenes: PushScenes, kind: str) -> None:
    result = train(config(kind=kind, steps=2), [scenes], tmp_path, progress=False)
    assert load_checkpoint(result.checkpoint).kind == kind


def test_several_robots_are_mixed_by_weight(tmp_path: Path) -> None:
    small, large = PushScenes(8, seed=1, robot_colour=(90, 90, 90)), PushScenes(24, seed=2, robot_colour=(60, 160, 60), arm_width=3)
    mixed, weights, info = mix_datasets([small, large], [1.0, 1.0])
    assert len(mixed) == 32 and info.steps == 5
    sampler = iter(EpochBatchSampler(len(mixed), 8, seed=0, weights=weights))
    drawn = torch.tensor([i for _ in range(200) for i in next(sampler)])
    share_small = float((drawn < 8).float().mean())
    assert 0.45 < share_small < 0.55  # equal weights: half the samples from the 8-sample robot
    result = train(config(steps=2, dataset_weights=(1.0, 1.0)), [small, large], tmp_path, progress=False)
    assert result.step == 2
    with pytest.raises(ValueError, match="dataset_weights must be 2 positive numbers"):
        train(config(steps=2, dataset_weights=(1.0,)), [small, large], tmp_path / "other", progress=False)


def test_sampler_resumes_and_shards_like_a_distributed_sampler() -> None:
    straight = iter(EpochBatchSampler(20, 4, seed=5))
    batches = [next(straight) for _ in range(12)]
    resumed = iter(EpochBatchSampler(20, 4, seed=5, start_step=7))
    assert [next(resumed) for _ in range(5)] == batches[7:]
    r0 = iter(EpochBatchSampler(20, 4, seed=5, rank=0, world_size=2))
    r1 = iter(EpochBatchSampler(20, 4, seed=5, rank=1, world_size=2))
    pairs = [(next(r0), next(r1)) for _ in range(6)]
    assert [b for pair in pairs for b in pair] == batches  # replicas take alternate global batches
    epoch = {i for batch in batches[:5] for i in batch}
    assert len(epoch) == 20  # each epoch is a permutation


def test_finetune_starts_from_the_checkpoint_with_paper_settings(tmp_path: Path, scenes: PushScenes) -> None:
    source = train(config(steps=3), [scenes], tmp_path / "pretrain", progress=False)
    tuned = finetune(source.checkpoint, [scenes], tmp_path / "tune", steps=1, lr=1e-12, progress=False, log_every=1)
    saved = json.loads((tmp_path / "tune" / "train_config.json").read_text())
    assert saved["batch_size"] == 10 and saved["init_from"] == str(source.checkpoint) and saved["steps"] == 1
    assert tuned.step == 1
    before, after = load_checkpoint(source.checkpoint).model, load_checkpoint(tuned.checkpoint).model
    weights = [n for n in before if n.endswith("weight")]
    assert all(torch.allclose(before[n], after[n], atol=1e-9) for n in weights)
    defaults = finetune(source.checkpoint, [scenes], tmp_path / "tune2", steps=1, progress=False)
    assert load_checkpoint(defaults.checkpoint).config["lr"] == 1e-4


def test_losses_count_world_pixels_only_for_robot_aware_models() -> None:
    target = torch.rand(2, 3, 8, 8)
    mask = torch.zeros(2, 8, 8, dtype=torch.bool)
    mask[:, :4] = True  # top half is robot
    prediction = target.clone()
    prediction[:, :, :4] += 1.0  # wrong only on the robot
    assert torch.equal(world_l1(prediction, target, mask), torch.zeros(2))
    assert torch.allclose(image_l1(prediction, target), torch.full((2,), 0.5))
    prediction[:, :, 4:] += 0.2  # wrong by 0.2 on the world half
    assert torch.allclose(world_l1(prediction, target, mask), torch.full((2,), 0.2))

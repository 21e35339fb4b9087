"""CycleGAN translator training on tiny real SO-101 and Franka shards: steps, checkpoints, resume, the CLI."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

os.environ.setdefault("MUJOCO_GL", "egl")

from rac_core.build import registered_spec  # noqa: E402
from rac_core.cli import app  # noqa: E402
from rac_core.data import collect  # noqa: E402
from rac_core.resume import ResumeError  # noqa: E402
from rac_core.sim.collection import RandomEpisodes, RandomPolicyConfig  # noqa: E402
from rac_core.sim.scene import FRONT_VIEW, SceneConfig  # noqa: E402
from rac_core.training import cyclegan as cyclegan_training  # noqa: E402
from rac_core.training.cyclegan import CycleGANTrainConfig, DomainError, domain_robot, train_cyclegan  # noqa: E402
from rac_core.world_models.checkpoints import CheckpointError  # noqa: E402
from rac_core.world_models.cyclegan import CycleGANSpec, Translator, TranslatorCheckpoint, load_translator, save_translator  # noqa: E402
from rac_core.world_models.cyclegan.networks import ResnetGenerator  # noqa: E402

TINY = dict(ngf=4, ndf=4, blocks=1, disc_layers=2, val_fraction=0.5, pool_size=2, quality_frames=4, grid_frames=2)
TINY_YAML = "ngf: 4\nndf: 4\nblocks: 1\ndisc_layers: 2\nval_fraction: 0.5\npool_size: 2\nquality_frames: 4\n"


@pytest.fixture(scope="module")
def domains(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Four 3-frame random-policy episodes of each robot at 32 x 24, recorded in the MuJoCo tabletop."""
    root = tmp_path_factory.mktemp("domains")
    scene = SceneConfig(cameras=[FRONT_VIEW.model_copy(update=dict(width=32, height=24))], supersample=1)
    folders = {}
    for robot in ("so101", "franka"):
        spec, variant = registered_spec(robot)
        maker = RandomEpisodes(spec, scene, RandomPolicyConfig(length=3), variant)
        collect(maker, 4, root / robot, episodes_per_shard=4, workers=1, progress=False)
        folders[robot] = root / robot
    return folders


def _config(**fields) -> CycleGANTrainConfig:
    return CycleGANTrainConfig(**{**TINY, **fields})


def test_a_step_runs_and_writes_a_checkpoint_grid_and_figures(domains: dict[str, Path], tmp_path: Path) -> None:
    result = train_cyclegan(_config(steps=2), domains["franka"], domains["so101"], tmp_path, progress=False)
    assert result.step == 2 and result.robots == {"a": "franka", "b": "so101"}
    assert all(torch.isfinite(torch.tensor(v)) for v in result.losses.values())
    saved = load_translator(tmp_path / "checkpoint.pt")
    assert saved.step == 2 and saved.robots == {"a": "franka", "b": "so101"} and saved.spec.image_size == (32, 24)
    assert saved.optimizers is not None and saved.pools["a"].shape == (2, 3, 24, 32)
    assert (tmp_path / "train_config.json").is_file() and (tmp_path / "quality.json").is_file()
    import imageio.v3 as iio

    grid = iio.imread(tmp_path / "translation.png")
    assert grid.shape == (3 * 25 + 1, 2 * 33 + 1, 3), "three rows (input, translated, reconstruction) of grid_frames frames"
    assert result.quality is not None and result.quality.frames >= 1


def test_resume_continues_from_the_saved_step_as_if_uninterrupted(domains: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    config = _config(steps=4, checkpoint_every=2)
    straight = train_cyclegan(config, domains["franka"], domains["so101"], tmp_path / "straight", progress=False)

    calls = []

    def interrupt_at_step_three() -> None:
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(cyclegan_training, "follow_free_cores", interrupt_at_step_three)
    with pytest.raises(KeyboardInterrupt):
        train_cyclegan(config, domains["franka"], domains["so101"], tmp_path / "resumed", progress=False)
    monkeypatch.undo()
    assert load_translator(tmp_path / "resumed" / "checkpoint.pt").step == 2
    resumed = train_cyclegan(config, domains["franka"], domains["so101"], tmp_path / "resumed", progress=False)
    assert resumed.step == 4
    for a, b in zip(straight.translator.forward_net.state_dict().values(), resumed.translator.forward_net.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_resume_refuses_other_settings_and_other_data(domains: dict[str, Path], tmp_path: Path) -> None:
    train_cyclegan(_config(steps=1), domains["franka"], domains["so101"], tmp_path, progress=False)
    with pytest.raises(ResumeError, match="ngf: 4 -> 8"):
        train_cyclegan(_config(steps=2, ngf=8), domains["franka"], domains["so101"], tmp_path, progress=False)
    with pytest.raises(ValueError, match="other data"):
        train_cyclegan(_config(steps=2), domains["so101"], domains["franka"], tmp_path, progress=False)


def test_checkpoint_round_trip_and_refusals(tmp_path: Path) -> None:
    spec = CycleGANSpec(image_size=(32, 24), ngf=4, ndf=4, blocks=1, disc_layers=2)
    g_ab, g_ba = ResnetGenerator(spec), ResnetGenerator(spec)
    path = save_translator(tmp_path / "t.pt", TranslatorCheckpoint(spec, g_ab.state_dict(), g_ba.state_dict(), {"a": "franka", "b": "so101"}))
    loaded = load_translator(path)
    assert loaded.spec == spec and loaded.robots == {"a": "franka", "b": "so101"} and loaded.optimizers is None
    for name, value in g_ab.state_dict().items():
        assert torch.equal(loaded.generator_ab[name], value)
    translator = Translator.from_checkpoint(path)
    frames = torch.rand(2, 3, 24, 32)
    with torch.no_grad():
        expected = (g_ab(frames * 2 - 1) + 1) / 2
    torch.testing.assert_close(translator.translate(frames), expected)
    with pytest.raises(ValueError, match=r"\[N, 3, 24, 32\]"):
        translator.translate(torch.rand(2, 3, 48, 64))

    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(os.urandom(256))
    with pytest.raises(CheckpointError, match=str(corrupt)):
        load_translator(corrupt)
    foreign = tmp_path / "foreign.pt"
    torch.save({"format": "rac-world-model/1", "model": {}}, foreign)
    with pytest.raises(CheckpointError, match=f"{foreign} is not a rac CycleGAN translator checkpoint"):
        load_translator(foreign)
    unsafe = tmp_path / "unsafe.pt"
    torch.save({"format": "rac-cyclegan/1", "spec": spec}, unsafe)  # a pickled dataclass, not plain containers
    with pytest.raises(CheckpointError, match=f"refusing to load translator checkpoint {unsafe}"):
        load_translator(unsafe)
    with pytest.raises(CheckpointError, match="not found"):
        load_translator(tmp_path / "missing.pt")


def test_a_domain_is_one_robot(domains: dict[str, Path], tmp_path: Path) -> None:
    assert domain_robot(domains["franka"], "A") == "franka"
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for robot, folder in domains.items():
        shutil.copy(next(folder.glob("*.h5")), mixed / f"{robot}.h5")
    with pytest.raises(DomainError, match="holds episodes of 2 robots: franka .*so101"):
        domain_robot(mixed, "A")


def test_the_cli_trains_resumes_and_refuses_bad_folders(domains: dict[str, Path], tmp_path: Path) -> None:
    tiny = tmp_path / "tiny.yaml"
    tiny.write_text(TINY_YAML)
    run = tmp_path / "run"
    args = ["train", "--kind", "cyclegan", "--data", str(domains["franka"]), "--data", str(domains["so101"]), "--out", str(run), "--config", str(tiny)]
    result = CliRunner().invoke(app, [*args, "--steps", "1"])
    assert result.exit_code == 0, result.output
    assert "A (translated, test-time robot): franka -> B (look, train-time robot): so101" in result.output
    assert "cyclegan at step 1" in result.output and "world PSNR" in result.output
    result = CliRunner().invoke(app, [*args, "--steps", "2"])
    assert result.exit_code == 0 and "cyclegan at step 2" in result.output, result.output
    assert load_translator(run / "checkpoint.pt").step == 2

    one = CliRunner().invoke(app, ["train", "--kind", "cyclegan", "--data", str(domains["franka"]), "--out", str(tmp_path / "x")])
    assert one.exit_code == 1 and "exactly two --data folders" in one.output and "got 1" in one.output
    three = CliRunner().invoke(app, ["train", "--kind", "cyclegan", *sum((["--data", str(domains[r])] for r in ("franka", "so101", "so101")), []),
                                     "--out", str(tmp_path / "x")])
    assert three.exit_code == 1 and "got 3" in three.output

    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for robot, folder in domains.items():
        shutil.copy(next(folder.glob("*.h5")), mixed / f"{robot}.h5")
    two_robots = CliRunner().invoke(app, ["train", "--kind", "cyclegan", "--data", str(mixed), "--data", str(domains["so101"]), "--out", str(tmp_path / "x")])
    assert two_robots.exit_code == 1, two_robots.output
    assert "error:" in two_robots.output and "holds episodes of 2 robots" in two_robots.output and "Traceback" not in two_robots.output

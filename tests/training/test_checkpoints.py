from __future__ import annotations

import os
import random
import stat
from pathlib import Path

import numpy as np
import pytest
import torch
from push_scenes import TINY

from rac_core.world_models.checkpoints import (
    Checkpoint,
    CheckpointError,
    capture_rng,
    library_versions,
    load_checkpoint,
    restore_rng,
    save_checkpoint,
)
from rac_core.world_models.svg import SVG, SVGOptions, make_spec


def sample_checkpoint() -> Checkpoint:
    network = SVG(make_spec("vf_state", SVGOptions(**TINY), (64, 48), 5))
    return Checkpoint(
        kind="vf_state",
        spec=network.spec,
        model=network.state_dict(),
        step=42,
        config={"lr": 3e-4, "channels": [4, 8, 8]},
        versions=library_versions(),
        fingerprint={"robots": ["franka"], "episodes": 10},
        optimizer=torch.optim.Adam(network.parameters()).state_dict(),
        rng=[capture_rng()],
    )


def test_round_trip(tmp_path: Path) -> None:
    original = sample_checkpoint()
    path = save_checkpoint(tmp_path / "run" / "model.pt", original)
    loaded = load_checkpoint(path)
    assert loaded.kind == "vf_state" and loaded.spec == original.spec and loaded.step == 42
    assert loaded.fingerprint == original.fingerprint and loaded.config == original.config
    assert all(torch.equal(loaded.model[k], v) for k, v in original.model.items())
    assert loaded.path == path
    assert [p.name for p in path.parent.iterdir()] == ["model.pt"]  # no temp file left behind


@pytest.mark.parametrize(("umask", "expected"), [(0o022, 0o644), (0o077, 0o600)])
def test_a_checkpoint_gets_the_permissions_of_the_umask(tmp_path: Path, umask: int, expected: int) -> None:
    previous = os.umask(umask)
    try:
        path = save_checkpoint(tmp_path / "model.pt", sample_checkpoint())
    finally:
        os.umask(previous)
    assert oct(stat.S_IMODE(path.stat().st_mode)) == oct(expected)  # shared with the lab unless the umask says otherwise


class Payload:
    """Pickling this object would create ``marker`` on load: the attack weights_only prevents."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_a_checkpoint_with_a_pickled_object_is_refused_without_running_it(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    payload = {"format": "rac-world-model/1", "model": {}, "extra": Payload(marker)}
    torch.save(payload, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError, match=r"refusing to load checkpoint .*evil\.pt: it contains pickled Python objects"):
        load_checkpoint(tmp_path / "evil.pt")
    assert not marker.exists()


@pytest.mark.parametrize("head", [b"", b"\x80\x02", b"PK\x03\x04"], ids=["random", "pickle-header", "zip-header"])
def test_random_bytes_are_called_corrupt_not_malicious(tmp_path: Path, head: bytes) -> None:
    path = tmp_path / "noise.pt"
    path.write_bytes(head + random.Random(0).randbytes(4096))
    with pytest.raises(CheckpointError, match=r"cannot read checkpoint .*noise\.pt: the file is (not a checkpoint file or is|truncated or) corrupt") as info:
        load_checkpoint(path)
    assert "arbitrary code" not in str(info.value)


def test_a_directory_is_not_called_missing(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match=r"is a directory, not a checkpoint file"):
        load_checkpoint(tmp_path)


def test_a_truncated_checkpoint_names_the_file(tmp_path: Path) -> None:
    path = save_checkpoint(tmp_path / "model.pt", sample_checkpoint())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"cannot read checkpoint .*model\.pt: the file is truncated or corrupt"):
        load_checkpoint(path)


def test_missing_and_foreign_files_are_explained(tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match=r"checkpoint not found: .*nothing\.pt"):
        load_checkpoint(tmp_path / "nothing.pt")
    torch.save({"state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match=r"other\.pt is not a rac world-model checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    torch.save({"format": "rac-world-model/1", "kind": "ra"}, tmp_path / "partial.pt")
    with pytest.raises(CheckpointError, match=r"partial\.pt lacks field\(s\) spec, model"):
        load_checkpoint(tmp_path / "partial.pt")


def test_rng_states_survive_a_checkpoint(tmp_path: Path) -> None:
    checkpoint = sample_checkpoint()
    checkpoint.rng = [capture_rng()]
    expected = (torch.rand(3), random.random(), np.random.rand())
    path = save_checkpoint(tmp_path / "model.pt", checkpoint)
    torch.rand(10), random.random(), np.random.rand(5)  # move every generator on
    restore_rng(load_checkpoint(path).rng[0])
    assert torch.equal(torch.rand(3), expected[0])
    assert random.random() == expected[1] and np.random.rand() == expected[2]

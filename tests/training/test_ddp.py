from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import torch

from rac_core.training import load_checkpoint

HERE = Path(__file__).resolve().parent

SCRIPT = textwrap.dedent(
    """
    import sys
    from pathlib import Path

    import torch
    import torch.distributed as dist

    sys.path.insert(0, {here!r})
    from push_scenes import TINY, PushScenes

    from rac_core.training import TrainConfig, train

    out = Path(sys.argv[1])
    config = TrainConfig(**TINY, kind="ra", steps=3, batch_size=4, log_every=1, checkpoint_every=2, image_every=100)
    result = train(config, [PushScenes(size=16)], out / "run", fingerprint="ddp", progress=False)
    rank = int(__import__("os").environ["RANK"])
    params = {{name: p.detach().clone() for name, p in result.network.named_parameters()}}
    torch.save({{"params": params, "step": result.step, "loss": result.loss}}, out / f"rank{{rank}}.pt")
    """
)


def test_two_cpu_replicas_train_in_lockstep(tmp_path: Path) -> None:
    script = tmp_path / "ddp_train.py"
    script.write_text(SCRIPT.format(here=str(HERE)))
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONWARNINGS="ignore")
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", str(script), str(tmp_path)]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    rank0, rank1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    assert rank0["step"] == rank1["step"] == 3
    assert rank0["loss"] == rank1["loss"]  # logged losses are averaged over replicas
    for name, value in rank0["params"].items():
        assert torch.equal(value, rank1["params"][name]), name
    checkpoint = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert checkpoint.step == 3 and len(checkpoint.rng) == 2
    for name, value in rank0["params"].items():
        assert torch.equal(checkpoint.model[name], value), name

"""World-model throughput: training samples/s and planning rollouts/s per preset (run by hand).

    python benchmarks/bench_world_model.py                      # cpu and paper presets, 2 threads
    python benchmarks/bench_world_model.py --threads 1 2 --append
    python benchmarks/bench_world_model.py --presets --checkpoint old=a.pt --checkpoint new=b.pt

``--checkpoint NAME=PATH`` adds a row with the network sizes of a trained robot-aware checkpoint (its
trained weights for the rollout, fresh ones of the same shape for the training step); rows of one
run alternate their repeats, so a machine that gets busier or quieter affects them alike.

For each preset or checkpoint (robot-aware kind, 64 x 48 images, 2-D actions) and device (CPU, and CUDA when
available) it reports the median over repeats of

* one training step (batch 16 x 5 predicted frames, forward + backward + Adam) as samples/s;
* one planning rollout of B = 300 candidates x T = 5 steps through ``LearnedWorldModel.predict``
  (the call the controller makes), as rollouts/s;
* the same network's bare forward pass (encoder, prior, predictor, decoder called T times on
  prepared tensors), and the ratio rollout / bare: the overhead of the rollout code.

``--append`` adds a "World model throughput" section to benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import torch

from _sections import named_paths

from rac_core.protocols import Observation, RobotRollout, RobotState
from rac_core.world_models.checkpoints import load_checkpoint
from rac_core.world_models.learned import LearnedWorldModel
from rac_core.world_models.svg import SVG, SVGOptions, make_spec

W, H, A = 64, 48, 2
RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def preset_network(preset: str) -> SVG:
    """A fresh robot-aware network of ``preset``'s sizes for 64 x 48 images and 2-D actions."""
    torch.manual_seed(0)
    return SVG(make_spec("ra", SVGOptions(preset=preset), (W, H), A))


def checkpoint_network(path: Path) -> SVG:
    """The trained network of a robot-aware checkpoint for 64 x 48 images and 2-D actions."""
    checkpoint = load_checkpoint(path)
    spec = checkpoint.spec
    if checkpoint.kind != "ra" or spec.image_size != (W, H) or spec.action_dim != A:
        raise SystemExit(f"{path}: a {checkpoint.kind} model for {spec.image_size} images and {spec.action_dim}-D actions; the benchmark needs ra, (64, 48), 2")
    network = SVG(spec)
    network.load_state_dict(checkpoint.model)
    return network


def train_step(network: SVG, device: torch.device, batch: int, steps: int, each_step: Callable[[], None] | None = None) -> Callable[[], None]:
    """One training step (forward + backward + Adam) of fresh weights shaped like ``network`` on random
    inputs (batch x ``steps`` predicted frames); ``each_step`` runs after every step."""
    torch.manual_seed(0)
    network = SVG(network.spec).to(device)
    optimizer = torch.optim.Adam(network.parameters(), lr=3e-4)
    images = torch.rand(batch, steps + 1, 3, H, W, device=device)
    actions = torch.randn(batch, steps, A, device=device)
    masks = torch.rand(batch, steps + 1, H, W, device=device) > 0.8
    states = torch.rand(batch, steps + 1, 5, device=device)

    def step() -> None:
        out = network(images, actions, masks, states)
        loss = out.predictions.mean() + 1e-4 * out.kl.mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if each_step is not None:
            each_step()

    return step


def train_step_seconds(
    network: SVG, device: torch.device, batch: int, steps: int, repeats: int, each_step: Callable[[], None] | None = None
) -> float:
    """Median seconds of :func:`train_step`."""
    return timed_alternating([train_step(network, device, batch, steps, each_step)], [repeats], device)[0]


def planning_rollout(network: SVG, device: torch.device, candidates: int, horizon: int) -> Callable[[], object]:
    """One planning rollout of ``network`` through ``LearnedWorldModel.predict`` (the controller's call)."""
    network = network.to(device).eval()
    model = LearnedWorldModel("ra", network, normalise=lambda pose: pose)
    g = torch.Generator().manual_seed(0)
    masks = torch.rand(candidates, horizon, 1, H, W, generator=g) > 0.8
    observation = Observation(
        images=torch.randint(0, 256, (1, H, W, 3), generator=g, dtype=torch.uint8),
        robot_state=RobotState(torch.zeros(7), torch.rand(4, generator=g), torch.tensor(0.0)),
        robot_masks=torch.rand(1, H, W, generator=g) > 0.8,
    )
    robot = RobotRollout(
        ee_pose=torch.zeros(candidates, horizon, 4),
        ee_state=torch.rand(candidates, horizon, 5, generator=g),
        joint_positions=torch.zeros(candidates, horizon, 7),
        masks=masks.to(device),
        reachable=torch.ones(candidates, horizon, dtype=torch.bool),
    )
    actions = torch.randn(candidates, horizon, A, generator=g).to(device)
    return lambda: model.predict(observation, actions, robot)


def bare_forward(network: SVG, device: torch.device, candidates: int, horizon: int) -> Callable[[], None]:
    """The same network's encoder, prior, predictor and decoder called ``horizon`` times on prepared tensors."""
    network = network.to(device).eval()
    spec = network.spec
    fold = 2 if spec.space_to_depth else 1
    x = torch.rand(candidates, spec.in_channels * spec.subpixels, H // fold, W // fold, device=device)
    cond = torch.rand(candidates, spec.cond_dim, *spec.latent_size, device=device)

    def bare() -> None:
        with torch.inference_mode():
            s_prior = s_pred = None
            for _ in range(horizon):
                g_t, skips = network.encoder(x)
                p, s_prior = network.prior(torch.cat([g_t, cond], 1), s_prior)
                h, s_pred = network.predictor(torch.cat([g_t, cond, p[:, : spec.z_dim]], 1), s_pred)
                network.decoder(torch.tanh(h), skips)

    return bare


def timed_alternating(calls: list[Callable[[], object]], repeats: list[int], device: torch.device) -> list[float]:
    """Median seconds of each call, its ``repeats`` timed runs taken in turns with the others' (after one
    warm-up each), so that a load change on a shared machine falls on every call alike."""

    def sync() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    for call in calls:
        call()
    sync()
    times: list[list[float]] = [[] for _ in calls]
    for round_ in range(max(repeats)):
        for i, call in enumerate(calls):
            if round_ < repeats[i]:
                start = time.perf_counter()
                call()
                sync()
                times[i].append(time.perf_counter() - start)
    return [statistics.median(t) for t in times]


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = f", GPU {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else ""
    return f"{cpu}, {os.cpu_count()} cores, torch {torch.__version__}{gpu}"


def commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="*", default=["cpu", "paper"], choices=["cpu", "paper"])
    parser.add_argument("--checkpoint", action="append", default=[], metavar="NAME=PATH", help="also time a trained ra checkpoint's network; repeat for several")
    parser.add_argument("--threads", type=int, nargs="+", default=[2], help="torch CPU threads; several values run one after the other")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per measurement")
    parser.add_argument("--paper-repeats", type=int, default=3, help="timed runs for the paper preset on CPU (seconds per run)")
    parser.add_argument("--candidates", type=int, default=300)
    parser.add_argument("--horizon", type=int, default=5)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--append", action="store_true", help=f"append the table to {RESULTS}")
    args = parser.parse_args()
    networks = {preset: preset_network(preset) for preset in args.presets}
    try:
        checkpoints = named_paths(args.checkpoint, "--checkpoint")
    except ValueError as error:
        parser.error(str(error))
    networks.update({name: checkpoint_network(path) for name, path in checkpoints.items()})
    if not networks:
        raise SystemExit("nothing to time: give --presets or --checkpoint")
    runs = [(torch.device("cpu"), threads) for threads in args.threads]
    if torch.cuda.is_available():
        runs.append((torch.device("cuda"), args.threads[-1]))
    load_before = os.getloadavg()[0]
    rows = []
    for device, threads in runs:
        torch.set_num_threads(threads)
        repeats = [args.paper_repeats if name == "paper" and device.type == "cpu" else args.repeats for name in networks]
        nets = list(networks.values())
        trains = timed_alternating([train_step(n, device, args.batch, args.horizon) for n in nets], repeats, device)
        predicts = timed_alternating([planning_rollout(n, device, args.candidates, args.horizon) for n in nets], repeats, device)
        forwards = timed_alternating([bare_forward(n, device, args.candidates, args.horizon) for n in nets], repeats, device)
        for name, network, train, predict, forward in zip(networks, nets, trains, predicts, forwards):
            params = sum(p.numel() for p in network.parameters())
            row = (
                f"| {name} | {device.type} | {threads} | {params / 1e6:.2f} M | {args.batch / train:.1f} | {train:.3f} | "
                f"{predict:.3f} | {args.candidates / predict:.0f} | {forward:.3f} | {predict / forward:.2f} |"
            )
            rows.append(row)
            print(row, flush=True)
    load_after = os.getloadavg()[0]
    header = (
        f"| network | device | threads | params | train samples/s | train step s (batch {args.batch} x {args.horizon}) | "
        f"rollout s (B={args.candidates}, T={args.horizon}) | rollouts/s | bare forward s | rollout / forward |\n"
        "|---|---|---|---|---|---|---|---|---|---|"
    )
    table = header + "\n" + "\n".join(rows)
    print(table)
    if args.append:
        date = subprocess.run(["date", "-u"], capture_output=True, text=True).stdout.strip()
        command = "python benchmarks/bench_world_model.py " + " ".join(sys.argv[1:])
        section = (
            f"\n## World model throughput\n\n{date}, commit {commit()}\n\n"
            f"Command: `{command}`\n\nMachine: {machine()}; load average {load_before:.1f} before, {load_after:.1f} after.\n\n"
            f"Medians over {args.repeats} runs after a warm-up ({args.paper_repeats} for the paper preset on CPU), the rows' runs in turns; "
            "robot-aware kind, 64x48 images, 2-D actions. Rollouts go through `LearnedWorldModel.predict`.\n\n"
            f"{table}\n"
        )
        with RESULTS.open("a") as f:
            f.write(section)
        print(f"appended to {RESULTS}")


if __name__ == "__main__":
    main()

"""Learned vs analytical robot dynamics P_r on held-out episodes: end-effector error and mask IoU.

Collects random-policy episodes of one robot in the MuJoCo tabletop with ``rac collect``'s machinery
(``DATA/train`` and, with the next collection seed, ``DATA/test``; finished shards are reused), fits
the learned P_r (:mod:`rac_core.robot.dynamics_training`) once per training horizon, and rolls every
P_r out over every window of ``--window`` recorded actions of the held-out episodes, starting from
the recorded state at the window's first frame:

* ee error: distance (mm) between the rollout's end-effector position and the recorded one after 1
  and after ``--window`` actions, mean and median over windows;
* mask IoU: the rollout's torch masks against the episode's data masks (the masks world models are
  trained on) at the same frames, mean over windows and views;
* ``recorded joints``: the torch masks of the recorded joints, the ceiling of the IoU columns
  (the renderer's own disagreement with the data masks);
* ms per call: one planning call, ``--candidates`` sequences of ``--window`` actions from a held-out
  state, masks included, median of ``--repeats`` calls taken in alternation.

Run by hand::

    nice -n 15 python benchmarks/bench_learned_pr.py --robot franka --append benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # see bench_masks.py: spinning OpenMP waits stall a shared machine

import numpy as np  # noqa: E402
import torch  # noqa: E402

from _sections import cpu_name, emit, header  # noqa: E402
from rac_core.build import registered_spec  # noqa: E402
from rac_core.camera import Camera  # noqa: E402
from rac_core.data import Episode, collect, find_shards, open_shard  # noqa: E402
from rac_core.protocols import RobotState  # noqa: E402
from rac_core.robot.arm import ArmRobot, LearnedArmRobot  # noqa: E402
from rac_core.robot.dynamics_training import DynamicsTrainConfig, fit_dynamics, read_transitions  # noqa: E402
from rac_core.sim.collection import RandomEpisodes, RandomPolicyConfig  # noqa: E402
from rac_core.testing.robots import mask_iou  # noqa: E402


def _collect(spec, folder: Path, episodes: int, length: int, seed: int, workers: int) -> None:
    maker = RandomEpisodes(spec, policy=RandomPolicyConfig(length=length))
    result = collect(maker, episodes, folder, episodes_per_shard=50, workers=workers, seed=seed)
    print(f"{folder}: {len(result.written)} shard(s) written, {len(result.skipped)} reused, {result.seconds:.0f} s", flush=True)


def _episodes(folder: Path) -> list[Episode]:
    episodes = []
    for path in find_shards(folder):
        with open_shard(path) as shard:
            episodes.extend(shard.read_episode(i) for i in range(len(shard)))
    return episodes


def _cameras(episode: Episode) -> list[Camera]:
    W, H = episode.image_size
    return [Camera(name, K, T, W, H) for name, K, T in zip(episode.camera_names, episode.intrinsics, episode.extrinsics)]


def _windows(episodes: list[Episode], K: int) -> dict[str, np.ndarray]:
    """Every window of K actions: start joints, poses, gripper, actions [N, K, 5], true poses [N, K, 4], masks [N, K, V, H, W]."""
    rows: dict[str, list[np.ndarray]] = {k: [] for k in ("joints", "ee_pose", "gripper", "actions", "true_pose", "true_joints", "masks")}
    for e in episodes:
        for t in range(e.length - K):
            rows["joints"].append(e.joints[t])
            rows["ee_pose"].append(e.ee_pose[t])
            rows["gripper"].append(e.gripper[t])
            rows["actions"].append(e.actions[t : t + K])
            rows["true_pose"].append(e.ee_pose[t + 1 : t + K + 1])
            rows["true_joints"].append(e.joints[t + 1 : t + K + 1])
            rows["masks"].append(e.masks[t + 1 : t + K + 1])
    return {k: np.stack(v) for k, v in rows.items()}


def _rollout(robot: ArmRobot, w: dict[str, np.ndarray], cameras: list[Camera]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ee positions [N, K, 3], masks [N, K, V, H, W] and reachable [N, K] of every window, each
    rolled out from its own recorded start state (P_r takes one state per call)."""
    poses, masks, reachable = [], [], []
    for i in range(len(w["joints"])):
        state = RobotState(torch.from_numpy(w["joints"][i]), torch.from_numpy(w["ee_pose"][i]), torch.tensor(float(w["gripper"][i])))
        rollout = robot.rollout(state, torch.from_numpy(w["actions"][i][None]), cameras)
        poses.append(rollout.ee_pose[0, :, :3].numpy())
        masks.append(rollout.masks[0].numpy())
        reachable.append(rollout.reachable[0].numpy())
    return np.stack(poses), np.stack(masks), np.stack(reachable)


def _call_ms(robot: ArmRobot, state: RobotState, actions: torch.Tensor, cameras: list[Camera]) -> float:
    start = time.perf_counter()
    robot.rollout(state, actions, cameras)
    return 1e3 * (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="franka")
    parser.add_argument("--data", type=Path, default=Path("runs/bench_learned_pr"), help="folder for DATA/train and DATA/test shards")
    parser.add_argument("--train-episodes", type=int, default=300)
    parser.add_argument("--test-episodes", type=int, default=50)
    parser.add_argument("--length", type=int, default=30, help="frames per episode")
    parser.add_argument("--steps", type=int, default=3000, help="optimizer steps per fit")
    parser.add_argument("--horizons", type=int, nargs="+", default=[1, 5], help="training horizons to compare")
    parser.add_argument("--window", type=int, default=5, help="actions per evaluated rollout")
    parser.add_argument("--candidates", type=int, default=100, help="sequences per timed planning call")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1: the tiny MLP is fastest alone)")
    parser.add_argument("--seed", type=int, default=0, help="collection seed of the training data; the test data takes seed + 1")
    parser.add_argument("--append", type=Path, help="append the section to this markdown file")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    started = time.monotonic()

    spec, _ = registered_spec(args.robot)
    _collect(spec, args.data / "train", args.train_episodes, args.length, args.seed, args.workers)
    _collect(spec, args.data / "test", args.test_episodes, args.length, args.seed + 1, args.workers)
    train = read_transitions(args.data / "train", spec)

    fit_dynamics(spec, train, DynamicsTrainConfig(steps=1), progress=False)  # torch's one-time set-up, kept out of the fit times
    robots: dict[str, ArmRobot] = {"analytical (IK)": ArmRobot(spec)}
    fits: dict[str, str] = {"analytical (IK)": "-"}
    for horizon in args.horizons:
        config = DynamicsTrainConfig(steps=args.steps, horizon=horizon, seed=args.seed)
        dynamics, report = fit_dynamics(spec, train, config)
        label = f"learned, {horizon}-step training"
        robots[label] = LearnedArmRobot(spec, dynamics)
        fits[label] = f"{report.seconds:.0f} s (loss {report.loss:.4f})"
        print(f"{label}: {report}", flush=True)

    test = _episodes(args.data / "test")
    cameras = _cameras(test[0])
    K = args.window
    w = _windows(test, K)
    truth = w["true_pose"][..., :3]
    rows = [
        f"| P_r | fit ({args.steps} steps) | ee error 1 step, mm (mean / median) | {K} steps | mask IoU 1 step | {K} steps "
        "| reachable | ms per call |",
        "|---|---|---|---|---|---|---|---|",
    ]
    state0 = RobotState(torch.from_numpy(w["joints"][0]), torch.from_numpy(w["ee_pose"][0]), torch.tensor(float(w["gripper"][0])))
    plan = torch.from_numpy(np.random.default_rng(args.seed).normal(0.0, 0.035, (args.candidates, K, 2)).astype(np.float32))
    times: dict[str, list[float]] = {label: [] for label in robots}
    for label, robot in robots.items():
        _call_ms(robot, state0, plan, cameras)  # warm-up: mask renderer built, caches filled
    for _ in range(args.repeats):
        for label, robot in robots.items():
            times[label].append(_call_ms(robot, state0, plan, cameras))
    for label, robot in robots.items():
        poses, masks, reachable = _rollout(robot, w, cameras)
        error = 1e3 * np.linalg.norm(poses - truth, axis=-1)  # [N, K]
        iou = mask_iou(masks, w["masks"])  # [N, K, V]
        rows.append(
            f"| {label} | {fits[label]} | {error[:, 0].mean():.2f} / {np.median(error[:, 0]):.2f} "
            f"| {error[:, -1].mean():.2f} / {np.median(error[:, -1]):.2f} | {iou[:, 0].mean():.3f} | {iou[:, -1].mean():.3f} "
            f"| {reachable.mean():.1%} | {statistics.median(times[label]):.1f} |"
        )
        print(rows[-1], flush=True)
    analytical = robots["analytical (IK)"]
    N = len(w["joints"])
    flat = torch.from_numpy(w["true_joints"].reshape(N * K, -1))
    recorded = analytical.masks(flat, torch.ones(N * K), cameras).reshape(N, K, *w["masks"].shape[2:]).numpy()
    iou = mask_iou(recorded, w["masks"])
    rows.append(f"| recorded joints (renderer ceiling) | - | - | - | {iou[:, 0].mean():.3f} | {iou[:, -1].mean():.3f} | - | - |")

    head = header(
        "Learned vs analytical P_r",
        f"machine note: {cpu_name()}, a VM shared with other jobs (load average {' '.join(f'{v:.1f}' for v in os.getloadavg())} "
        f"at the end), run under `nice -n 15`, {args.threads} torch thread(s)",
        f"{args.robot}: {args.train_episodes} training and {args.test_episodes} held-out random-policy episodes of {args.length} "
        f"frames (`rac collect` defaults: (dx, dy) ~ N(0, 3.5 cm) at the push height, gripper closed), collection seeds "
        f"{args.seed} and {args.seed + 1}; {N} held-out windows of {K} actions, each from its recorded start state",
        f"learned: MLP 2 x 128 SiLU, joint residual, Adam 1e-3 cosine, batch 256; ms per call: {args.candidates} x {K} "
        f"2-D actions from one held-out state, masks of {len(cameras)} {cameras[0].width}x{cameras[0].height} view(s) included, "
        f"median of {args.repeats}; total wall time {(time.monotonic() - started) / 60:.1f} min",
    )
    emit(f"{head}\n" + "\n".join(rows) + "\n", args.append)


if __name__ == "__main__":
    main()

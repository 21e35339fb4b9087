"""Collection throughput: random-policy frames per second on one core, shard writing included;
and the cost of ``TabletopEnv.simulate`` per planning candidate.

    MUJOCO_GL=egl python benchmarks/bench_collect.py [--robots so101 franka] [--episodes 6] [--length 31]
        [--runs 5] [--supersample 2] [--candidates 100] [--horizon 5]

What one collection worker does, in one process with one torch thread: ``RandomEpisodes`` for each
robot (64 x 48, one view, RGB + robot masks) generates ``--episodes`` episodes and a ``ShardWriter``
writes them (gzip 1, the default), ``--runs`` times after a warm-up episode; the table reports the
median frames/s and a per-frame breakdown timed on separate random steps: IK for the action,
physics (``drive``: the substeps of one action), rendering (RGB + masks + state, ``observe``) and the
shard write.

The second table times ``simulate`` for ``--candidates`` sequences of ``--horizon`` random push
actions (joint targets from ``ArmRobot.rollout``, as a planner gets them), rendering the last or
every outcome, with one thread and with one per CPU; median of ``--runs``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from rac_core.build import registered_spec  # noqa: E402
from rac_core.data import ShardWriter  # noqa: E402
from rac_core.robot.arm import ArmRobot  # noqa: E402
from rac_core.sim.collection import RandomEpisodes, RandomPolicyConfig  # noqa: E402
from rac_core.sim.scene import SceneConfig  # noqa: E402


def throughput(maker: RandomEpisodes, episodes: int, runs: int, first_seed: int) -> tuple[float, float]:
    """Median frames/s over ``runs`` of generating and writing ``episodes`` episodes, and the write
    share (ms per frame, median)."""
    rates, writes = [], []
    seed = first_seed
    with tempfile.TemporaryDirectory() as tmp:
        for run in range(runs):
            frames, write_seconds = 0, 0.0
            start = time.perf_counter()
            with ShardWriter(Path(tmp) / f"shard-{run}.h5") as writer:
                for _ in range(episodes):
                    episode = maker(seed)
                    seed += 1
                    t = time.perf_counter()
                    writer.add(episode)
                    write_seconds += time.perf_counter() - t
                    frames += episode.length
                t = time.perf_counter()
            write_seconds += time.perf_counter() - t  # closing compresses and syncs the rest
            rates.append(frames / (time.perf_counter() - start))
            writes.append(1e3 * write_seconds / frames)
    return statistics.median(rates), statistics.median(writes)


def breakdown(maker: RandomEpisodes, steps: int, seed: int) -> dict[str, float]:
    """Milliseconds per step of IK, physics and rendering, over ``steps`` random actions."""
    env, rng = maker.env, np.random.default_rng(seed)
    maker(seed)  # leaves the environment mid-scene
    totals = {"ik": 0.0, "physics": 0.0, "render": 0.0}
    for _ in range(steps):
        action = rng.normal(0.0, maker.policy.xy_sigma, size=2)
        t0 = time.perf_counter()
        q, _ = env.ik_target(action)
        t1 = time.perf_counter()
        env.drive(q)
        t2 = time.perf_counter()
        env.observe()
        t3 = time.perf_counter()
        totals["ik"] += t1 - t0
        totals["physics"] += t2 - t1
        totals["render"] += t3 - t2
    return {k: 1e3 * v / steps for k, v in totals.items()}


def simulate_cost(maker: RandomEpisodes, candidates: int, horizon: int, runs: int) -> dict[tuple[str, int], float]:
    """Milliseconds per candidate of ``simulate`` by (render mode, threads)."""
    from rac_core.protocols import RobotState

    env = maker.env
    maker(0)
    obs = env.observe()
    state = RobotState(
        joint_positions=torch.from_numpy(obs.joints.astype(np.float64)),
        ee_pose=torch.from_numpy(obs.ee_pose.astype(np.float64)),
        gripper=torch.tensor(obs.gripper, dtype=torch.float64),
    )
    actions = torch.from_numpy(np.random.default_rng(0).normal(0.0, 0.02, size=(candidates, horizon, 2)))
    joints = ArmRobot(env.spec).rollout(state, actions, env.cameras).joint_positions.numpy()
    gripper = np.full((candidates, horizon), obs.gripper)
    start = env.get_state()
    out = {}
    for threads in (1, os.cpu_count() or 1):
        env.threads = threads
        for render in ("last", "all"):
            times = []
            for _ in range(runs):
                t = time.perf_counter()
                env.simulate(start, joints, gripper, render=render)  # type: ignore[arg-type]
                times.append(time.perf_counter() - t)
            out[render, threads] = 1e3 * statistics.median(times) / candidates
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", nargs="+", default=["so101", "franka"])
    parser.add_argument("--episodes", type=int, default=6, help="episodes per run (one shard)")
    parser.add_argument("--length", type=int, default=31, help="frames per episode")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--steps", type=int, default=150, help="random steps timed for the breakdown")
    parser.add_argument("--supersample", type=int, default=None, help="antialiasing samples per axis (scene default if unset)")
    parser.add_argument("--candidates", type=int, default=100, help="simulate(): candidate sequences (0 skips)")
    parser.add_argument("--horizon", type=int, default=5, help="simulate(): actions per candidate")
    args = parser.parse_args()
    torch.set_num_threads(1)  # one collection worker = one core

    scene = SceneConfig() if args.supersample is None else SceneConfig(supersample=args.supersample)
    print("| robot | frames/s (median) | IK ms | physics ms | render + masks ms | write ms | frame ms |")
    print("|---|---|---|---|---|---|---|")
    makers = {}
    for name in args.robots:
        spec, variant = registered_spec(name)
        maker = makers[name] = RandomEpisodes(spec, scene, RandomPolicyConfig(length=args.length), variant)
        maker(0)  # warm-up: builds the environment
        rate, write_ms = throughput(maker, args.episodes, args.runs, first_seed=1)
        parts = breakdown(maker, args.steps, seed=10_000)
        print(
            f"| {name} | {rate:.0f} | {parts['ik']:.2f} | {parts['physics']:.2f} | {parts['render']:.2f} "
            f"| {write_ms:.2f} | {1e3 / rate:.2f} |",
            flush=True,
        )
    if args.candidates:
        cpus = os.cpu_count() or 1
        print(f"\nsimulate(), {args.candidates} candidates x {args.horizon} actions, ms per candidate:\n")
        columns = f"render last, 1 thread | render all, 1 thread | render last, {cpus} threads | render all, {cpus} threads"
        print(f"| robot | {columns} |")
        print("|---|---|---|---|---|")
        for name, maker in makers.items():
            c = simulate_cost(maker, args.candidates, args.horizon, args.runs)
            cells = " | ".join(f"{c[render, threads]:.2f}" for threads in (1, cpus) for render in ("last", "all"))
            print(f"| {name} | {cells} |", flush=True)


if __name__ == "__main__":
    main()

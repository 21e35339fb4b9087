"""Robot masks: torch vs MuJoCo masks/s, and IoU against the data renderer's masks, per robot.

Every robot renders the same random joint configurations (uniform within the joint limits, as the robot
contract draws them, grippers between open and closed) in the push task's two 64 x 48 views (front and
side, :func:`~rac_core.testing.robots.contract_cameras`). Three renderers are timed:

* MuJoCo: :class:`~rac_core.robot.masks.MujocoMaskRenderer`, robot-only segmentation (one render per view);
* torch: :class:`~rac_core.robot.mask_renderer.TorchMaskRenderer` at the robot's defaults, joints in
  (forward kinematics included); on the CPU twice, with its compiled scan (the default there) and with
  the batched torch scan a GPU runs;
* old torch (``--old-ref``): the point-splatting ``TorchMaskRenderer`` as of that git commit (read with
  ``git show``), at the spacing the robot's spec had there.

Times are medians over ``--repeats`` runs taken in alternation, so that load from other processes hits
all alike. IoU is the mean per-mask IoU against the *data masks*, the masks the world models are trained
on: :class:`~rac_core.sim.render.SceneRenderer` on the tabletop scene with everything but the robot
hidden (:func:`~rac_core.testing.robots.data_masks`: ``SceneConfig.supersample`` samples per pixel, a
pixel set where the robot covers at least half of them), and against MuJoCo's segmentation. Run by hand::

    python benchmarks/bench_masks.py --robot all --old-ref HEAD --append benchmarks/RESULTS.md
"""

from __future__ import annotations

import argparse
import datetime
import os
import re
import shlex
import statistics
import subprocess
import sys
import time
import types
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
# On a machine shared with other jobs, OpenMP workers that spin while waiting stall each other for whole
# scheduler slices; sleeping waits keep the timings meaningful (must be set before torch loads).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from _sections import cpu_name  # noqa: E402

from rac_core.build import registered_spec
from rac_core.camera import Camera  # noqa: E402
from rac_core.robot.arm import ArmRobot  # noqa: E402
from rac_core.robot.mask_renderer import TorchMaskRenderer  # noqa: E402
from rac_core.robot.masks import MujocoMaskRenderer  # noqa: E402
from rac_core.robot.mujoco_model import robot_scene  # noqa: E402
from rac_core.testing.robots import contract_views, data_masks, mask_iou, random_joints  # noqa: E402

ROBOTS = ("so101", "franka", "ur5", "kinova", "z1")
REPO = Path(__file__).resolve().parents[1]


def old_renderer(ref: str, arm: ArmRobot, cameras: list[Camera]) -> tuple[object, float]:
    """The point-splatting renderer as of git ``ref``, at the spacing the robot's spec had there."""
    source = subprocess.run(
        ["git", "show", f"{ref}:rac_core/robot/mask_renderer.py"], cwd=REPO, check=True, capture_output=True, text=True
    ).stdout
    module = types.ModuleType("rac_old_mask_renderer")
    exec(compile(source, f"{ref}:rac_core/robot/mask_renderer.py", "exec"), module.__dict__)  # noqa: S102
    spacing = 0.5  # RobotSpec's default
    plugin = f"plugins/robots/{arm.name}/rac_robot_{arm.name}/__init__.py"
    shown = subprocess.run(["git", "show", f"{ref}:{plugin}"], cwd=REPO, capture_output=True, text=True, check=False)
    match = re.search(r"mask_tolerance_px\s*=\s*([0-9.]+)", shown.stdout) if shown.returncode == 0 else None
    if match:
        spacing = float(match.group(1))
    return module.TorchMaskRenderer(arm.spec, cameras, arm.variant, tolerance_px=spacing), spacing


def _elapsed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def bench_robot(name: str, args: argparse.Namespace) -> list[str]:
    spec, variant = registered_spec(name)
    arm = ArmRobot(spec, variant, device=args.device, mask_tolerance_px=args.spacing)
    views = contract_views()
    cameras = [view.to_camera() for view in views]
    q = random_joints(arm.kinematics, args.batch, seed=args.seed)
    gripper = torch.rand(args.batch, generator=torch.Generator().manual_seed(args.seed + 1), dtype=torch.float64)
    q_gripper = arm.gripper_joints(gripper) if spec.gripper_joints else None
    q_np, g_np = q.numpy(), None if q_gripper is None else q_gripper.numpy()
    # On a GPU the masks' copy back to the host (.cpu()) waits for the kernels, so the timing is fair.
    q_t, g_t = q.float().to(args.device), None if q_gripper is None else q_gripper.float().to(args.device)

    truth = data_masks(spec, variant, views, q_np, g_np)
    scene = robot_scene(spec, cameras, variant)
    mujoco_renderer = MujocoMaskRenderer(scene.model, scene.ids, cameras)
    new = arm.renderer(cameras)
    runs: dict[str, Callable[[], np.ndarray]] = {"MuJoCo segmentation": lambda: mujoco_renderer.render(q_np, g_np)}
    if new.scan == "compiled":
        # The same rasteriser with its batched torch scan, the one a GPU runs: the side-by-side baseline.
        batched = TorchMaskRenderer(spec, cameras, variant, tolerance_px=arm.mask_tolerance_px, scan="torch")
        runs["torch rasteriser, compiled scan"] = lambda: new.render_joints(q_t, g_t).numpy()
        runs["torch rasteriser, torch scan"] = lambda: batched.render_joints(q_t, g_t).numpy()
    else:
        runs["torch rasteriser"] = lambda: new.render_joints(q_t, g_t).cpu().numpy()
    old_spacing = None
    if args.old_ref:
        old, old_spacing = old_renderer(args.old_ref, arm, cameras)
        runs["old torch splatting"] = lambda: old.render_joints(q_t.cpu(), None if g_t is None else g_t.cpu()).numpy()
    masks = {label: fn() for label, fn in runs.items()}  # also warms up
    times: dict[str, list[float]] = {label: [] for label in runs}
    for _ in range(args.repeats):
        for label, fn in runs.items():
            times[label].append(_elapsed(fn))
    mujoco_renderer.close()
    seconds = {label: statistics.median(t) for label, t in times.items()}
    count = args.batch * len(cameras)
    baseline = seconds["MuJoCo segmentation"]
    segmentation = masks["MuJoCo segmentation"]
    lines = [
        f"### {name}",
        "",
        f"torch: {new.num_triangles['front']} triangles (`mask_tolerance_px` {arm.mask_tolerance_px})"
        + (f"; old: splatting at spacing {old_spacing}" if old_spacing is not None else ""),
        "",
        "| renderer | ms / batch | masks/s | vs MuJoCo | IoU vs data, front | side | IoU vs MuJoCo seg., front | side |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label, s in seconds.items():
        vs_data = mask_iou(masks[label], truth).mean(0)
        vs_seg = mask_iou(masks[label], segmentation).mean(0)
        lines.append(
            f"| {label} | {s * 1e3:.0f} | {count / s:,.0f} | {baseline / s:.1f}x | {vs_data[0]:.3f} | {vs_data[1]:.3f} "
            f"| {vs_seg[0]:.3f} | {vs_seg[1]:.3f} |"
        )
    lines.append("")
    print("\n".join(lines), flush=True)
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--robot", default="all", help=f"a robot kind or 'all' ({', '.join(ROBOTS)})")
    parser.add_argument("--batch", type=int, default=1024, help="configurations (masks per view)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--spacing", type=float, default=None, help="mask_tolerance_px (default: the robot's)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--device", default="cpu", choices=["cpu", "cuda"], help="where the torch rasteriser runs (MuJoCo renders with EGL)")
    parser.add_argument("--old-ref", default=None, help="also time the point-splatting renderer of this git commit")
    parser.add_argument("--note", default="", help="a line on the machine's load, for the record")
    parser.add_argument("--append", type=Path, help="append the section to this markdown file")
    args = parser.parse_args()
    if args.device == "cuda" and not torch.cuda.is_available():
        raise SystemExit("--device cuda: torch sees no CUDA device")
    torch.set_num_threads(args.threads)
    robots = ROBOTS if args.robot == "all" else (args.robot,)

    date = datetime.datetime.now(datetime.timezone.utc).strftime("%a %b %d %H:%M:%S UTC %Y")
    command = "python " + shlex.join(["benchmarks/bench_masks.py", *sys.argv[1:]])
    lines = [
        "## Robot masks: torch vs MuJoCo and IoU against the data masks, every robot",
        "",
        f"- date: {date}",
        f"- command: `{command}`",
        (
            f"- machine: {os.cpu_count()}-core {cpu_name()}, torch {torch.__version__}, "
            f"{args.threads} torch thread(s), mujoco {mujoco.__version__} (EGL){'; ' + args.note if args.note else ''}"
        ),
        (
            f"- per robot: {args.batch} random configurations (seed {args.seed}) in the push task's front and side views, "
            f"64 x 48, masks/s counting both views; median of {args.repeats} alternating runs"
        ),
        "",
    ]
    print("\n".join(lines), flush=True)
    for name in robots:
        lines += bench_robot(name, args)
    if args.append:
        with args.append.open("a") as f:
            f.write("\n" + "\n".join(lines))


if __name__ == "__main__":
    main()

"""Robot masks/s: batched torch splatting vs MuJoCo segmentation rendering, side by side.

Both render the same random joint configurations (uniform within the joint limits) of one robot in
one 64 x 48 camera (the front view of tests/robot/test_masks.py). The torch renderer is timed with
forward kinematics (joint positions in) and without (link poses in). MuJoCo is timed as a bare loop
(write qpos, ``mj_kinematics``, ``mj_camlight``, segmentation render, robot-geom lookup) and through
:class:`~rac_core.robot.masks.MujocoMaskRenderer`; the ratio uses the faster of the two. Times are
medians over ``--repeats`` runs, taken in alternation so that load from other processes hits all alike.
Run by hand::

    python benchmarks/bench_masks.py --robot franka --batch 1500
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
# On a machine shared with other jobs, OpenMP workers that spin while waiting stall each other for whole
# scheduler slices; sleeping waits keep the 2-thread timings meaningful (must be set before torch loads).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from rac_core.camera import Camera  # noqa: E402
from rac_core.robot.kinematics import Kinematics  # noqa: E402
from rac_core.robot.mask_renderer import TorchMaskRenderer  # noqa: E402
from rac_core.robot.masks import MujocoMaskRenderer  # noqa: E402
from rac_core.robot.mujoco_model import RobotScene, robot_scene  # noqa: E402
from rac_core.robot.arm import registered_spec  # noqa: E402
from rac_core.robot.spec import RobotSpec  # noqa: E402


def _robot(name: str) -> RobotSpec:
    try:
        return registered_spec(name)[0]
    except KeyError as exc:
        raise SystemExit(str(exc)) from None


def _elapsed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def _bare_mujoco(scene: RobotScene, camera: Camera) -> Callable[[np.ndarray, np.ndarray | None], np.ndarray]:
    """The least work MuJoCo needs for robot-only segmentation masks of B configurations."""
    model, ids = scene.model, scene.ids
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, camera.height, camera.width)
    renderer.enable_segmentation_rendering()
    robot_geom = np.zeros(model.ngeom + 1, dtype=bool)  # index -1 (background) hits the spare False
    robot_geom[ids.geoms] = True
    model.geom_rgba[~robot_geom[:-1], 3] = 0.0  # hide everything else once
    geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)

    def render(q: np.ndarray, q_gripper: np.ndarray | None) -> np.ndarray:
        out = np.empty((len(q), camera.height, camera.width), dtype=bool)
        for b in range(len(q)):
            data.qpos[ids.arm_qpos] = q[b]
            if q_gripper is not None:
                data.qpos[ids.gripper_qpos] = q_gripper[b]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            renderer.update_scene(data, camera.name)
            seg = renderer.render()
            out[b] = robot_geom[seg[..., 0]] & (seg[..., 1] == geom_type)
        return out

    return render


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--robot", default="franka")
    parser.add_argument("--batch", type=int, default=1500)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--spacing", type=float, default=None, help="point_spacing_px (default: the renderer's)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--append", type=Path, help="append the section to this markdown file")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    spec = _robot(args.robot)
    target = np.array([-0.1, 0.0, 0.1])
    eye = target + [np.cos(0.45), 0.0, np.sin(0.45)]  # 1 m away, 25 degrees up
    camera = Camera.look_at("front", tuple(eye), tuple(target), 50.0, 64, 48)
    kinematics = Kinematics.from_spec(spec)
    rng = np.random.default_rng(0)
    q = rng.uniform(kinematics.lower.numpy(), kinematics.upper.numpy(), size=(args.batch, spec.dof))
    q_gripper = np.tile(np.asarray(spec.gripper_open), (args.batch, 1)) if spec.gripper_joints else None
    q_t = torch.tensor(q, dtype=torch.float32)
    g_t = None if q_gripper is None else torch.tensor(q_gripper, dtype=torch.float32)

    scene = robot_scene(spec, [camera])
    wrapped = MujocoMaskRenderer(scene.model, scene.ids, [camera])
    bare = _bare_mujoco(robot_scene(spec, [camera]), camera)  # its own model: it hides non-robot geoms
    options = {} if args.spacing is None else {"point_spacing_px": args.spacing}
    renderer = TorchMaskRenderer(spec, [camera], **options)
    poses = kinematics.link_poses(q_t, g_t)

    reference = bare(q, q_gripper)
    if not np.array_equal(reference, wrapped.render(q, q_gripper)[:, 0]):
        raise SystemExit("the two MuJoCo loops disagree")
    masks = renderer.render(poses)[:, 0].numpy()  # also warms up
    inter, union = (reference & masks).sum((1, 2)), (reference | masks).sum((1, 2))
    iou = float(np.mean(np.where(union > 0, inter / np.maximum(union, 1), 1.0)))

    runs: dict[str, Callable[[], object]] = {
        "MuJoCo segmentation, bare loop": lambda: bare(q, q_gripper),
        "MuJoCo segmentation, MujocoMaskRenderer": lambda: wrapped.render(q, q_gripper),
        "torch splatting, link poses in (FK excluded)": lambda: renderer.render(poses),
        "torch splatting, joints in (FK included)": lambda: renderer.render_joints(q_t, g_t),
    }
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.repeats):
        for name, fn in runs.items():
            times[name].append(_elapsed(fn))
    seconds = {name: statistics.median(t) for name, t in times.items()}
    baseline = min(seconds[name] for name in runs if name.startswith("MuJoCo"))

    goal = baseline / seconds["torch splatting, joints in (FK included)"]
    date = datetime.datetime.now(datetime.timezone.utc).strftime("%a %b %d %H:%M:%S UTC %Y")
    command = "python " + " ".join(["benchmarks/bench_masks.py", *sys.argv[1:]])
    lines = [
        "## Robot masks/s (torch vs MuJoCo segmentation)",
        "",
        f"- date: {date}",
        f"- command: `{command}`",
        (
            f"- machine: 2-core CPU ({platform.processor() or platform.machine()}), torch {torch.__version__}, "
            f"{args.threads} torch threads, mujoco {mujoco.__version__} (EGL)"
        ),
        (
            f"- robot {args.robot}, one camera 64 x 48, batch of {args.batch} random configurations, "
            f"{renderer.num_points['front']} surface points, median of {args.repeats} alternating runs"
        ),
        f"- mean IoU torch vs MuJoCo over the batch: {iou:.3f}",
        f"- goal, torch (FK included) >= 50x MuJoCo: {'met' if goal >= 50 else 'missed'} ({goal:.1f}x)",
        "",
        "| renderer | ms / batch | masks/s | vs MuJoCo |",
        "|---|---:|---:|---:|",
        *(f"| {name} | {s * 1e3:.1f} | {args.batch / s:,.0f} | {baseline / s:.1f}x |" for name, s in seconds.items()),
        "",
    ]
    print("\n".join(lines))
    if args.append:
        with args.append.open("a") as f:
            f.write("\n" + "\n".join(lines))


if __name__ == "__main__":
    main()

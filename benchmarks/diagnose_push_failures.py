"""Why push episodes fail: each finished episode replayed and put in one class (run by hand).

Diagnostics, not speed. A push run (``rac control --out`` or an experiment's ``control-*`` stage)
records every executed action; the tabletop is deterministic, so replaying them from the same
instance reproduces the episode exactly (the replayed object-to-goal distances are checked against
the recorded ones). Each episode gets the first class that fits:

* ``success``: the object ended within the task's threshold of its goal;
* ``overshoot``: it came within the threshold at some action and was pushed off again;
* ``goal hidden``: at the end the robot covers the goal in the (first) camera: the ``ra`` cost
  drops the pixels under the robot, so a hand parked over the goal hides the error still left there;
* ``object hidden``: at the end the robot covers the object short of its goal (the same blind spot,
  or a push left unfinished under the hand);
* ``unmoved``: the object never came 1 cm closer to its goal (the pixel cost's retracted arm);
* ``short``: anything else, an object pushed part of the way.

"Covers" means at least half of the 3 x 3 pixels around the projected point are robot in the
simulator's own mask of that view.

    python benchmarks/diagnose_push_failures.py --config configs/push_franka.yaml \\
        --run RA/RA=runs/stages/control-franka-ra-ra-... --run VF+State/Pixel=runs/stages/control-franka-vf_state-pixel-...
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import torch
from _sections import emit, header, named_paths

from rac_core.build import build, build_task
from rac_core.camera import Camera
from rac_core.control.episodes import environment_for
from rac_core.eval.control_runs import read_control_run

CLASSES = ("success", "overshoot", "goal hidden", "object hidden", "unmoved", "short")
COVERED = 0.5  # share of the 3 x 3 pixels around a point that must be robot
MOVED_M = 0.01  # closer to the goal than at the start by this much: the object was pushed toward it
REPLAY_TOLERANCE_M = 1e-6


def covered(mask: np.ndarray, camera: Camera, point: np.ndarray) -> bool:
    """Whether the robot ``mask [H, W]`` covers the pixels around the world ``point [3]``."""
    (u, v), depth = camera.project(np.asarray(point, dtype=np.float64))
    row, col = int(round(float(v))), int(round(float(u)))
    patch = mask[max(row - 1, 0) : row + 2, max(col - 1, 0) : col + 2]
    return bool(depth > 0 and patch.size and patch.mean() >= COVERED)


def classify(config: Path, folders: dict[str, Path]) -> dict[str, dict[str, list[int]]]:
    """Run name -> class -> instance seeds, every episode replayed in the tabletop of ``config``."""
    controller = build(config)
    task = build_task("push")
    threshold = task.config.success_threshold
    env = environment_for(controller, task)
    camera = controller.cameras[0]
    out = {}
    try:
        for name, folder in folders.items():
            run = read_control_run(folder, name)
            if run.task != "push":
                raise SystemExit(f"{folder}: a {run.task} run; this diagnosis replays push episodes")
            classes: dict[str, list[int]] = {c: [] for c in CLASSES}
            for seed, episode in run.episodes.items():
                instance = task.instance(seed, controller.robot.spec)
                observation = task.reset(env, instance)
                distances = []
                for action in episode.actions:
                    observation = env.step(np.asarray(action, dtype=np.float64))
                    distances.append(task.distance(observation, instance))
                drift = max(abs(a - b) for a, b in zip(distances, episode.distances))
                if drift > REPLAY_TOLERANCE_M:
                    raise SystemExit(f"{folder}: episode {seed} replays {drift * 100:.2f} cm away from its record (another robot or camera?)")
                closest = min([episode.start_distance, *episode.distances])
                if episode.success:
                    kind = "success"
                elif closest < threshold:
                    kind = "overshoot"
                elif covered(observation.masks[0], camera, instance.object_goal[:3]):
                    kind = "goal hidden"
                elif covered(observation.masks[0], camera, observation.object_poses[0, :3]):
                    kind = "object hidden"
                elif closest > episode.start_distance - MOVED_M:
                    kind = "unmoved"
                else:
                    kind = "short"
                classes[kind].append(seed)
            out[name] = classes
    finally:
        env.close()
        controller.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", type=Path, required=True, help="controller YAML whose robot and cameras the runs used")
    parser.add_argument("--run", action="append", required=True, help="NAME=FOLDER of a finished push run; repeat")
    parser.add_argument("--append", type=Path, help="append the section to this markdown file")
    args = parser.parse_args()
    torch.set_num_threads(1)
    try:
        folders = named_paths(args.run, "--run")
    except ValueError as error:
        parser.error(str(error))
    results = classify(args.config, folders)
    lines = ["| run | episodes | " + " | ".join(CLASSES) + " |", "|---|---|" + "---|" * len(CLASSES)]
    for name, classes in results.items():
        total = sum(len(seeds) for seeds in classes.values())
        lines.append(f"| {name} | {total} | " + " | ".join(str(len(classes[c])) for c in CLASSES) + " |")
    seeds = [f"- {name}, {c}: {', '.join(map(str, classes[c]))}" for name, classes in results.items() for c in CLASSES[1:] if classes[c]]
    section = header("Why push episodes fail: every episode replayed and classed", f"config: {args.config}")
    emit(section + "\n" + "\n".join(lines) + "\n\n" + "\n".join(seeds) + "\n", args.append)


if __name__ == "__main__":
    main()

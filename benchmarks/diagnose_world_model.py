"""Why a world model predicts another robot's scenes worse: one measurement per hypothesis.

Diagnostics, not speed: each row tests one candidate cause of the zero-shot drop in world PSNR on the
same held-out episodes (the shard files of `rac collect`), for every model and robot given.

* ``masks``: the model fed the planner's torch masks (rendered from the recorded joints, as P_r does
  when planning) instead of the data's masks, scored on the pixels that are world in both, with the
  masks' mean IoU. Tests "training masks vs planning masks".
* ``contact``: world PSNR of the windows in which the object moves (> 3 mm) and of those in which it
  stays. Tests "contact dynamics of a different hand": if the drop were the hand's contacts, still
  windows would keep the source robot's figures.
* ``pedestal``: share of the squared world error in the pixels where the source scenes (the first
  ``--data``) show a static dark world geom other robots' scenes lack (the SO-101's pedestal). Tests
  "world pixels that differ between robots' scenes".

The pixel-set breakdown (seen, disoccluded, near the mask border) is ``rac evaluate world-pixels``.

    python benchmarks/diagnose_world_model.py --model RA=runs/.../checkpoint.pt \\
        --data so101=runs/stages/collect-so101-eval-... --data franka=... --data ur5=...
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import h5py
import numpy as np
import torch

from rac_core.build import registered_spec
from rac_core.camera import Camera
from rac_core.eval.metrics import psnr
from rac_core.robot.arm import ArmRobot
from rac_core.testing.robots import mask_iou
from rac_core.world_models.learned import LearnedWorldModel

STEPS = 5  # predicted frames per window, as in the prediction tables
MOVED_M = 0.003


class Episode:
    """One recorded episode of the first view: frames [L, 3, H, W] float, masks [L, H, W], ..."""

    def __init__(self, shard: h5py.File, index: int, start: int, stop: int) -> None:
        frames = shard["frames"]
        self.images = torch.as_tensor(frames["images"][start:stop, 0]).permute(0, 3, 1, 2).float() / 255
        self.masks = torch.as_tensor(frames["masks"][start:stop, 0])
        self.states = torch.as_tensor(frames["ee_state"][start:stop]).float()
        self.actions = torch.as_tensor(frames["actions"][start:stop, :2]).float()
        self.joints = torch.as_tensor(frames["joints"][start:stop]).double()
        self.gripper = torch.as_tensor(frames["gripper"][start:stop]).double()
        self.objects = frames["object_poses"][start:stop, 0, :3]
        height, width = self.masks.shape[-2:]
        episodes = shard["episodes"]
        self.camera = Camera("view0", episodes["intrinsics"][index, 0], episodes["extrinsics"][index, 0], width, height)

    def windows(self, stride: int = 1) -> torch.Tensor:
        """[N, STEPS + 1] frame indices of the windows."""
        return torch.tensor([[s + t for t in range(STEPS + 1)] for s in range(0, len(self.images) - STEPS, stride)])


def episodes(folder: Path) -> list[Episode]:
    out = []
    for path in sorted(folder.glob("*.h5")):
        shard = h5py.File(path, "r")
        bounds = np.r_[0, np.cumsum(shard["episodes/length"][:])]
        out += [Episode(shard, e, int(bounds[e]), int(bounds[e + 1])) for e in range(len(bounds) - 1)]
    return out


def rollout(model: LearnedWorldModel, ep: Episode, idx: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
    return model.predict_sequences(ep.images[idx[:, 0]], ep.actions[idx[:, :STEPS]], masks[idx], ep.states[idx], sample=False).float()


def masks_row(model: LearnedWorldModel, robot: str, eps: list[Episode]) -> str:
    spec, variant = registered_spec(robot)
    arm = ArmRobot(spec, variant)
    scores: dict[str, list[torch.Tensor]] = {"data": [], "P_r": []}
    ious = []
    for ep in eps:
        planned = arm.masks(ep.joints, ep.gripper, [ep.camera])[:, 0].cpu()
        ious.append(mask_iou(planned.numpy(), ep.masks.numpy()))
        idx = ep.windows(stride=STEPS)
        hidden = ep.masks[idx[:, 1:]] | planned[idx[:, 1:]]  # score the pixels that are world for both
        for name, masks in (("data", ep.masks), ("P_r", planned)):
            scores[name].append(psnr(rollout(model, ep, idx, masks), ep.images[idx[:, 1:]], hidden).nanmean(1))
    data, planned_db = (float(torch.cat(scores[k]).mean()) for k in ("data", "P_r"))
    return f"data masks {data:.2f} dB, P_r masks {planned_db:.2f} dB (IoU {np.concatenate(ious).mean():.3f})"


def contact_row(model: LearnedWorldModel, eps: list[Episode]) -> str:
    moving, still = [], []
    for ep in eps:
        idx = ep.windows()
        moved = torch.as_tensor(np.linalg.norm(ep.objects[idx[:, STEPS]] - ep.objects[idx[:, 0]], axis=1) > MOVED_M)
        db = psnr(rollout(model, ep, idx, ep.masks), ep.images[idx[:, 1:]], ep.masks[idx[:, 1:]]).nanmean(1)
        moving.append(db[moved])
        still.append(db[~moved])
    moving_t, still_t = torch.cat(moving), torch.cat(still)
    share = len(moving_t) / (len(moving_t) + len(still_t))
    return f"still {float(still_t.mean()):.2f} dB, moving {float(moving_t.mean()):.2f} dB ({100 * share:.0f} % of windows move the object)"


def pedestal_pixels(source: list[Episode]) -> torch.Tensor:
    """[H, W] bool: world pixels that are dark in most source frames (a static geom the other scenes lack)."""
    images = torch.cat([ep.images for ep in source])
    masks = torch.cat([ep.masks for ep in source])
    dark = ((images.mean(1) < 0.45) & ~masks).float().mean(0) > 0.5
    background = images.mean(1).mean(0) < 0.15
    return dark & ~background


def pedestal_row(model: LearnedWorldModel, eps: list[Episode], region: torch.Tensor) -> str:
    inside = total = 0.0
    for ep in eps:
        idx = ep.windows()
        world = ~ep.masks[idx[:, 1:]]
        error = (rollout(model, ep, idx, ep.masks) - ep.images[idx[:, 1:]]).square().sum(2) * world
        total += float(error.sum())
        inside += float((error * region).sum())
    return f"{100 * inside / total:.1f} % of the squared world error in {int(region.sum())} pixels"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", action="append", required=True, help="NAME=CHECKPOINT (robot-aware or not)")
    parser.add_argument("--data", action="append", required=True, help="ROBOT=FOLDER of shards; the first is the source robot")
    parser.add_argument("--only", nargs="*", default=["masks", "contact", "pedestal"], choices=["masks", "contact", "pedestal"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    models = {name: LearnedWorldModel.from_checkpoint(path) for name, path in (m.split("=", 1) for m in args.model)}
    data = {robot: episodes(Path(folder)) for robot, folder in (d.split("=", 1) for d in args.data)}
    region = pedestal_pixels(next(iter(data.values())))
    for name, model in models.items():
        for robot, eps in data.items():
            if "masks" in args.only and model.spec.robot_aware:
                print(f"{name} {robot} masks: {masks_row(model, robot, eps)}", flush=True)
            if "contact" in args.only:
                print(f"{name} {robot} contact: {contact_row(model, eps)}", flush=True)
            if "pedestal" in args.only:
                print(f"{name} {robot} pedestal: {pedestal_row(model, eps, region)}", flush=True)


if __name__ == "__main__":
    main()

"""Fitting a learned robot dynamics P_r (:class:`~rac_core.robot.learned_dynamics.LearnedDynamics`)
to recorded episodes.

The training windows are ``horizon + 1`` consecutive frames of one episode. The network is unrolled
over the window exactly as :class:`~rac_core.robot.arm.LearnedArmRobot` rolls out: from the first
recorded joints, each step feeds back its own predicted joints, their forward-kinematics
end-effector pose and the action's target clipped from that pose; the loss is the joint error of
every step in units of the per-joint change's standard deviation. ``horizon = 1`` is plain one-step
regression; longer horizons train the model on the inputs its own errors lead it to (gradients
flow back through the predicted joints, not through the forward kinematics of the fed-back pose).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, PositiveInt

from rac_core.data.dataset import in_validation
from rac_core.data.shards import Shard, find_shards, read_shard_infos
from rac_core.progress import step_bar
from rac_core.robot.arm import ArmRobot
from rac_core.robot.learned_dynamics import ACTION_FEATURES, STATE_FEATURES, LearnedDynamics, TransitionNet
from rac_core.robot.spec import RobotSpec
from rac_core.robot.variants import RobotVariant
from rac_core.threads import tick as follow_free_cores

__all__ = ["DynamicsTrainConfig", "FitReport", "Transitions", "evaluate_dynamics", "fit_dynamics", "read_transitions", "unroll"]

class DynamicsTrainConfig(BaseModel):
    """How a learned P_r is fitted.

    Attributes:
        steps: optimizer steps (Adam, cosine-decayed learning rate).
        batch_size: training windows per step.
        lr: initial learning rate.
        horizon: steps each window is unrolled over (1: one-step regression).
        hidden: hidden layer widths of the MLP.
        val_fraction: share of episodes held out for validation (the split of world-model training,
            :func:`rac_core.data.in_validation`).
        seed: seed of the initial weights, the batches and the split.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    steps: int = Field(3000, ge=1)
    batch_size: int = Field(256, ge=1)
    lr: float = Field(1e-3, gt=0)
    horizon: int = Field(5, ge=1)
    hidden: tuple[PositiveInt, ...] = Field((128, 128), min_length=1)
    val_fraction: float = Field(0.1, ge=0, lt=1)
    seed: int = 0


@dataclass
class Transitions:
    """The low-dimensional frames of E recorded episodes of one robot, concatenated (F frames).

    Attributes:
        joints: float64 [F, J] arm joints.
        ee_pose: float64 [F, 4] recorded end-effector (x, y, z, yaw).
        gripper: float64 [F] gripper command in [0, 1].
        actions: float64 [F, 5] row t: the action from frame t to t + 1 (zeros on each episode's last frame).
        lengths: int64 [E] frames per episode.
        sources: E (shard file, episode index) pairs.
    """

    joints: torch.Tensor
    ee_pose: torch.Tensor
    gripper: torch.Tensor
    actions: torch.Tensor
    lengths: torch.Tensor
    sources: list[tuple[Path, int]] = field(default_factory=list)

    @property
    def episodes(self) -> int:
        return int(self.lengths.shape[0])

    def subset(self, episodes: list[int]) -> "Transitions":
        """The episodes with these indices, in this order."""
        offsets = torch.cumsum(self.lengths, 0) - self.lengths
        rows = torch.cat([torch.arange(int(offsets[e]), int(offsets[e] + self.lengths[e])) for e in episodes]) if episodes else torch.zeros(0, dtype=torch.long)
        return Transitions(
            self.joints[rows], self.ee_pose[rows], self.gripper[rows], self.actions[rows],
            self.lengths[episodes] if episodes else torch.zeros(0, dtype=torch.long), [self.sources[e] for e in episodes],
        )

    def split(self, val_fraction: float, seed: int = 0) -> tuple["Transitions", "Transitions | None"]:
        """(training, validation) episodes by :func:`rac_core.data.in_validation` of each episode's
        shard file name and index; validation is None when no episode falls in it."""
        val = [i for i, (path, e) in enumerate(self.sources) if in_validation(path.name, e, seed, val_fraction)]
        held = set(val)
        train = [i for i in range(self.episodes) if i not in held]
        if not train:
            raise ValueError(f"all {self.episodes} episode(s) fell in the validation split (val_fraction {val_fraction}); lower it")
        return self.subset(train), (self.subset(val) if val else None)

    def windows(self, horizon: int) -> torch.Tensor:
        """First frame rows ``[N]`` of every window of ``horizon + 1`` frames inside one episode."""
        offsets = torch.cumsum(self.lengths, 0) - self.lengths
        starts = [torch.arange(int(o), int(o) + int(n) - horizon) for o, n in zip(offsets, self.lengths) if n > horizon]
        return torch.cat(starts) if starts else torch.zeros(0, dtype=torch.long)


def read_transitions(
    paths: str | Path | Iterable[str | Path],
    spec: RobotSpec,
    variant: RobotVariant | None = None,
) -> Transitions:
    """The joints, poses, gripper commands and actions of every episode under ``paths`` (no images).

    Args:
        paths: a folder of shards (searched recursively), a shard file, or a list of them.
        spec: the robot the episodes must show.
        variant: the robot variant they must have been recorded with (None: ``"default"``).

    Raises:
        FileNotFoundError: a path does not exist.
        ValueError: no readable shard, or a shard of another robot, joint count or variant (naming
            the file, the field and the value).
    """
    want_variant = variant.name if variant else "default"
    infos = read_shard_infos(paths)  # unreadable shards are named in a warning and skipped
    if not infos:
        found = ", ".join(str(p) for p in find_shards(paths)) or "none"
        raise ValueError(f"{_describe(paths)}: no readable episode shards (*.h5) (found: {found})")
    arrays: dict[str, list[np.ndarray]] = {"joints": [], "ee_pose": [], "gripper": [], "actions": []}
    lengths: list[int] = []
    sources: list[tuple[Path, int]] = []
    for info in infos:
        if info.robot != spec.name:
            raise ValueError(f"{info.path}: the episodes show robot {info.robot!r} (shard attribute 'robot'), not {spec.name!r}")
        if info.num_joints != spec.dof:
            raise ValueError(
                f"{info.path}: frames/joints has {info.num_joints} columns, but {spec.name!r} has {spec.dof} arm joints "
                f"({', '.join(spec.arm_joints)})"
            )
        with Shard(info.path, info) as shard:
            for e in range(info.episodes):
                if info.variants[e] != want_variant:
                    raise ValueError(
                        f"{info.path}: episode {e} was recorded with robot variant {info.variants[e]!r} "
                        f"(episodes/variant), not {want_variant!r}"
                    )
                episode = shard.read_episode(e)
                if not np.isfinite(episode.joints).all():
                    raise ValueError(
                        f"{info.path}: episode {e}: frames/joints holds NaN or infinite values (a dataset imported "
                        f"without joint positions?); a learned P_r is fitted to recorded joints"
                    )
                arrays["joints"].append(episode.joints)
                arrays["ee_pose"].append(episode.ee_pose)
                arrays["gripper"].append(episode.gripper)
                arrays["actions"].append(np.concatenate([episode.actions, np.zeros((1, episode.actions.shape[1]), np.float32)]))
                lengths.append(episode.length)
                sources.append((info.path, e))
    if not lengths:
        raise ValueError(f"{_describe(paths)}: the shards hold no episodes")
    tensors = {k: torch.from_numpy(np.concatenate(v)).to(torch.float64) for k, v in arrays.items()}
    return Transitions(**tensors, lengths=torch.tensor(lengths, dtype=torch.long), sources=sources)


def _describe(paths: str | Path | Iterable[str | Path]) -> str:
    return str(paths) if isinstance(paths, (str, Path)) else ", ".join(str(p) for p in paths)


def unroll(
    net: TransitionNet,
    robot: ArmRobot,
    q0: torch.Tensor,
    gripper: torch.Tensor,
    actions: torch.Tensor,
    *,
    ee0: torch.Tensor | None = None,
    poses: bool = True,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Roll the network out from joints ``q0 [B, J]`` over ``actions [B, K, 5]``, as P_r does.

    Args:
        net: the transition network (its dtype and device are used).
        robot: the analytical robot whose clipping, normalisation and kinematics surround it.
        q0: [B, J] start joints.
        gripper: [B, K] the gripper command in force before each action.
        actions: [B, K, 5] recorded actions.
        ee0: [B, 4] end-effector pose of ``q0`` when already known (else from forward kinematics).
        poses: return the poses after each action; False skips the last step's forward
            kinematics, which only the poses need (training).

    Returns:
        joints [B, K, J] and end-effector poses [B, K, 4] (None unless ``poses``) after each
        action; not clamped to the joint limits, so training keeps its gradients.
    """
    q = q0
    ee = robot.kinematics.ee_xyzyaw(q) if ee0 is None else ee0
    joints, reached = [], []
    K = actions.shape[1]
    for k in range(K):
        action = actions[:, k]
        clipped = torch.cat([robot.targets(ee, action) - ee, action[:, 4:5]], dim=1)
        q = q + net(q, robot.ee_state(ee, gripper[:, k]), clipped)
        joints.append(q)
        if poses or k < K - 1:
            # The next input pose carries no gradient: the joints' own path does. Measured on 300 Franka
            # episodes, 5-step training with gradients through forward kinematics ended 1.8 mm off after
            # one step and 2.3 mm after five; with the pose detached 0.66 and 1.36, in 60 % of the time.
            ee = robot.kinematics.ee_xyzyaw(q.detach())
            reached.append(ee)
    return torch.stack(joints, 1), torch.stack(reached, 1) if poses else None


def _gather(data: Transitions, starts: torch.Tensor, horizon: int, dtype: torch.dtype) -> tuple[torch.Tensor, ...]:
    """Windows from frame rows ``starts [B]``: q0 [B, J], gripper [B, K], actions [B, K, 5], true q [B, K, J], true ee [B, K, 4]."""
    rows = starts[:, None] + torch.arange(horizon + 1)
    return (
        data.joints[starts].to(dtype),
        data.gripper[rows[:, :-1]].to(dtype),
        data.actions[rows[:, :-1]].to(dtype),
        data.joints[rows[:, 1:]].to(dtype),
        data.ee_pose[rows[:, 1:]].to(dtype),
    )


def _one_step_samples(robot: ArmRobot, data: Transitions, ee: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Input rows ``[N, J + 10]`` and joint changes ``[N, J]`` of every recorded transition (float64),
    from the forward-kinematics poses ``ee [F, 4]`` of every frame."""
    starts = data.windows(1)
    q, gripper, actions, q_next, _ = _gather(data, starts, 1, torch.float64)
    clipped = torch.cat([robot.targets(ee[starts], actions[:, 0]) - ee[starts], actions[:, 0, 4:5]], dim=1)
    inputs = torch.cat([q, robot.ee_state(ee[starts], gripper[:, 0]), clipped], dim=1)
    return inputs, q_next[:, 0] - q


@dataclass(frozen=True)
class FitReport:
    """What :func:`fit_dynamics` did.

    Attributes:
        steps: optimizer steps taken.
        seconds: wall time of the fit.
        loss: mean training loss over the last 100 steps (squared joint error per step, in units of
            the per-joint change's standard deviation).
        episodes: training episodes.
        windows: training windows of ``horizon + 1`` frames.
        constant_inputs: input features that never varied in the training data (the model has not
            learned their effect).
        val_ee_error_mm: mean end-effector position error after each of up to 5 steps on the
            validation episodes, mm (empty without validation data).
    """

    steps: int
    seconds: float
    loss: float
    episodes: int
    windows: int
    constant_inputs: tuple[str, ...]
    val_ee_error_mm: tuple[float, ...] = ()


def fit_dynamics(
    spec: RobotSpec,
    train: Transitions,
    config: DynamicsTrainConfig | None = None,
    *,
    variant: RobotVariant | None = None,
    val: Transitions | None = None,
    progress: bool = True,
) -> tuple[LearnedDynamics, FitReport]:
    """Fit the transition network to ``train`` (see the module docstring for the loss).

    Args:
        spec: the robot the episodes show.
        train: training episodes (:func:`read_transitions`).
        config: the settings (default :class:`DynamicsTrainConfig`).
        variant: the robot variant they were recorded with (its kinematics are used).
        val: validation episodes, scored after training (:func:`evaluate_dynamics`).
        progress: show a progress bar on stderr.

    Raises:
        ValueError: no episode of ``train`` has ``horizon + 1`` frames.
    """
    config = config or DynamicsTrainConfig()
    started = time.monotonic()
    robot = ArmRobot(spec, variant)
    windows = train.windows(config.horizon)
    if len(windows) == 0:
        longest = int(train.lengths.max()) if train.episodes else 0
        raise ValueError(f"no training episode has {config.horizon + 1} frames for horizon {config.horizon} (longest: {longest})")
    generator = torch.Generator().manual_seed(config.seed)
    torch.manual_seed(config.seed)  # the network's initial weights
    net = TransitionNet(spec.dof, config.hidden)
    frame_ee = robot.kinematics.ee_xyzyaw(train.joints)  # [F, 4] each window's start pose, computed once
    inputs, outputs = _one_step_samples(robot, train, frame_ee)
    constant = net.set_normalisation(inputs, outputs)
    names = [*spec.arm_joints, *STATE_FEATURES, *ACTION_FEATURES]
    optimiser = torch.optim.Adam(net.parameters(), lr=config.lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, T_max=config.steps)
    scale = net.output_std
    losses: list[float] = []
    net.train()
    with step_bar(config.steps, progress, desc="fit P_r") as bar:
        for step in range(config.steps):
            pick = windows[torch.randint(len(windows), (config.batch_size,), generator=generator)]
            q0, gripper, actions, q_true, _ = _gather(train, pick, config.horizon, torch.float32)
            q_pred, _ = unroll(net, robot, q0, gripper, actions, ee0=frame_ee[pick].float(), poses=False)
            loss = (((q_pred - q_true) / scale) ** 2).mean()
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            schedule.step()
            losses.append(loss.item())
            bar.update()
            follow_free_cores()  # a tiny network stalls on a thread without a free core (rac_core.threads)
            if step % 50 == 0 or step == config.steps - 1:
                bar.set_postfix(loss=f"{np.mean(losses[-50:]):.4f}", refresh=False)
    net.eval()
    dynamics = LearnedDynamics(
        net,
        robot=spec.name,
        variant=variant.name if variant else "default",
        joints=tuple(spec.arm_joints),
    )
    val_error = tuple(1e3 * e for e in evaluate_dynamics(dynamics, spec, val, variant=variant)) if val is not None else ()
    report = FitReport(
        steps=config.steps,
        seconds=time.monotonic() - started,
        loss=float(np.mean(losses[-100:])),
        episodes=train.episodes,
        windows=len(windows),
        constant_inputs=tuple(names[i] for i in constant),
        val_ee_error_mm=val_error,
    )
    dynamics.training = _training_record(config, report, train, val)
    return dynamics, report


def evaluate_dynamics(
    dynamics: LearnedDynamics, spec: RobotSpec, data: Transitions, steps: int = 5, *, variant: RobotVariant | None = None
) -> list[float]:
    """Mean end-effector position error (m) after each of 1..K steps over every window of ``data``,
    K = ``steps`` or less where the episodes are shorter; empty when no episode has 2 frames."""
    robot = ArmRobot(spec, variant)
    horizon = min(steps, int(data.lengths.max()) - 1) if data.episodes else 0
    starts = data.windows(horizon) if horizon >= 1 else torch.zeros(0, dtype=torch.long)
    if len(starts) == 0:
        return []
    q0, gripper, actions, _, ee_true = _gather(data, starts, horizon, torch.float64)
    with torch.no_grad():  # on the CPU in float64, as P_r's rollouts keep their joints
        net64 = TransitionNet(dynamics.dof, dynamics.net.hidden).double()
        net64.load_state_dict({k: v.detach().cpu().double() for k, v in dynamics.net.state_dict().items()})
        _, ee = unroll(net64, robot, q0, gripper, actions)
    error = (ee[..., :3] - ee_true[..., :3]).norm(dim=-1)  # [N, K]
    return error.mean(0).tolist()


def _training_record(config: DynamicsTrainConfig, report: FitReport, train: Transitions, val: Transitions | None) -> dict[str, Any]:
    """What the weights file keeps about the fit (JSON-able)."""
    shards = sorted({str(path) for path, _ in train.sources})
    return {
        "config": config.model_dump(mode="json"),
        "steps": report.steps,
        "seconds": round(report.seconds, 2),
        "loss": report.loss if math.isfinite(report.loss) else None,
        "episodes": report.episodes,
        "windows": report.windows,
        "val_episodes": val.episodes if val is not None else 0,
        "val_ee_error_mm": list(report.val_ee_error_mm),
        "constant_inputs": list(report.constant_inputs),
        "shards": shards,
    }

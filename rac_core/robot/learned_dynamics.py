"""A learned transition for the robot dynamics P_r, and its weights file.

The paper notes that P_r "may instead simply be learned from a small amount of experience". The
learned part here is only the step from one joint configuration to the next: given the current arm
joints ``q [J]``, the normalised end-effector state ``[5]`` and the commanded displacement ``[5]``,
a small MLP predicts the joint change ``dq [J]``. Everything else P_r returns (end-effector poses,
masks, normalised states) still comes from the robot's kinematics and mask renderer, so a world
model sees the same kind of inputs whichever P_r produced them.

Inputs and outputs are standardised by statistics of the training transitions, stored as buffers in
the network's ``state_dict`` so that they travel with the weights.

Weights file (``torch.save`` of plain containers and tensors, read with ``weights_only=True``):

=================  ==========================================================================
``format``         :data:`DYNAMICS_FORMAT`
``robot``          robot kind the transitions were recorded on, e.g. ``"franka"``
``variant``        robot variant name of the episodes (``"default"`` without one)
``joints``         the J arm joint names, in the order of every joint vector
``hidden``         hidden layer widths of the MLP
``model``          network ``state_dict`` (weights and the normalisation buffers)
``training``       how it was fitted (settings, losses, data), JSON-able
``versions``       ``torch`` and ``rac-core`` versions that wrote it
=================  ==========================================================================
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import torch
from torch import nn

from rac_core.io import atomic_path, read_weights_file
from rac_core.robot.spec import RobotSpec

__all__ = [
    "ACTION_FEATURES",
    "DYNAMICS_FORMAT",
    "STATE_FEATURES",
    "DynamicsCheckpointError",
    "LearnedDynamics",
    "TransitionNet",
    "load_dynamics",
    "save_dynamics",
]

DYNAMICS_FORMAT = "rac-robot-dynamics/1"
STATE_FEATURES = ("x", "y", "z", "yaw", "gripper")
"""Columns of the normalised end-effector state input (x, y, z in [0, 1] by the workspace)."""
ACTION_FEATURES = ("dx", "dy", "dz", "dyaw", "gripper command")
"""Columns of the action input: the displacement left after clipping the target to the workspace
and yaw limits (metres, radians), and the gripper command in [0, 1]."""

_REQUIRED = ("format", "robot", "variant", "joints", "hidden", "model", "training", "versions")
_MIN_STD = 1e-6  # a feature that never varies in the data keeps unit scale instead of blowing up
OUT_OF_DATA_STD = 6.0
"""How many standard deviations of the training data a start state may lie from its mean before
:meth:`LearnedDynamics.outside_data` names it (measured: a push start 12-160 std away gave 0/20)."""


class DynamicsCheckpointError(RuntimeError):
    """A robot-dynamics weights file is missing, unreadable, unsafe, not one, or for another robot;
    the message names the file."""


class TransitionNet(nn.Module):
    """MLP ``(q [B, J], state [B, 5], action [B, 5]) -> dq [B, J]`` on standardised inputs and outputs.

    Args:
        dof: J, the number of arm joints.
        hidden: widths of the hidden layers (SiLU between them).
    """

    def __init__(self, dof: int, hidden: Sequence[int] = (128, 128)) -> None:
        super().__init__()
        if dof < 1 or not hidden or any(width < 1 for width in hidden):
            raise ValueError(f"need dof >= 1 and positive hidden widths, got dof={dof}, hidden={list(hidden)}")
        self.dof = dof
        self.hidden = tuple(int(width) for width in hidden)
        n_in = width_in = width_in_features(dof)
        layers: list[nn.Module] = []
        for width in self.hidden:
            layers += [nn.Linear(width_in, width), nn.SiLU()]
            width_in = width
        out = nn.Linear(width_in, dof)
        # Start at the mean joint change: the first steps fit the residual, not a random offset.
        nn.init.zeros_(out.weight)
        nn.init.zeros_(out.bias)
        self.layers = nn.Sequential(*layers, out)
        self.register_buffer("input_mean", torch.zeros(n_in))
        self.register_buffer("input_std", torch.ones(n_in))
        self.register_buffer("output_mean", torch.zeros(dof))
        self.register_buffer("output_std", torch.ones(dof))

    def set_normalisation(self, inputs: torch.Tensor, outputs: torch.Tensor) -> list[int]:
        """Standardise by the statistics of training ``inputs [N, J + 10]`` and ``outputs [N, J]``.

        Returns:
            indices of input columns that never vary in ``inputs`` (kept at unit scale).
        """
        std = inputs.std(0)
        constant = torch.nonzero(std < _MIN_STD).flatten().tolist()
        self.input_mean.copy_(inputs.mean(0))
        self.input_std.copy_(torch.where(std < _MIN_STD, torch.ones_like(std), std))
        out_std = outputs.std(0)
        self.output_mean.copy_(outputs.mean(0))
        self.output_std.copy_(torch.where(out_std < _MIN_STD, torch.ones_like(out_std), out_std))
        return constant

    def features(self, q: torch.Tensor, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The raw input rows ``[B, J + 10]`` (before standardising)."""
        return torch.cat([q, state, action], dim=-1)

    def forward_standardised(self, q: torch.Tensor, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The network's output ``[B, J]`` in standardised units (what training compares)."""
        x = (self.features(q, state, action) - self.input_mean) / self.input_std
        return self.layers(x)

    def forward(self, q: torch.Tensor, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Joint change ``dq [B, J]`` (radians or metres per joint) for one action."""
        return self.forward_standardised(q, state, action) * self.output_std + self.output_mean


def width_in_features(dof: int) -> int:
    """Input width of the transition network for J = ``dof`` joints."""
    return dof + len(STATE_FEATURES) + len(ACTION_FEATURES)


@dataclass
class LearnedDynamics:
    """A trained transition network and the robot it was trained for.

    Attributes:
        net: the network (on the device it runs on).
        robot: robot kind of the training episodes.
        variant: robot variant name of the training episodes (``"default"`` without one).
        joints: J arm joint names, in the order of the joint vectors.
        training: how it was fitted (see :mod:`rac_core.robot.dynamics_training`), JSON-able.
        path: the file it was loaded from, if any (named in messages).
    """

    net: TransitionNet
    robot: str
    variant: str
    joints: tuple[str, ...]
    training: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def dof(self) -> int:
        return len(self.joints)

    def to(self, device: torch.device | str) -> "LearnedDynamics":
        self.net.to(device)
        return self

    def next_joints(self, q: torch.Tensor, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Joints after one action: ``q [B, J] + dq``, unclamped, in ``q``'s dtype and device.

        Args:
            q: [B, J] current arm joints.
            state: [B, 5] normalised end-effector state (x, y, z in [0, 1], yaw, gripper).
            action: [B, 5] the clipped displacement (dx, dy, dz, dyaw) and the gripper command.
        """
        parameter = next(self.net.parameters())
        with torch.no_grad():
            dq = self.net(*(t.to(device=parameter.device, dtype=parameter.dtype) for t in (q, state, action)))
        return q + dq.to(device=q.device, dtype=q.dtype)  # the residual is added at q's precision

    def outside_data(self, q: torch.Tensor, state: torch.Tensor, limit: float = OUT_OF_DATA_STD) -> list[str]:
        """The joints and state features of one state (``q [J]``, ``state [5]``) that lie more than
        ``limit`` training standard deviations from the training mean, each as ``name = value (data
        mean +- std)``; empty when the state looks like the data. Features that never varied in the
        data are not judged (their scale is unknown)."""
        net = self.net
        x = torch.cat([q.reshape(-1), state.reshape(-1)]).to(net.input_mean)
        n = x.numel()
        mean, std = net.input_mean[:n], net.input_std[:n]
        names = [*self.joints, *STATE_FEATURES]
        far = ((x - mean).abs() > limit * std) & (std != 1.0)  # a std of exactly 1 marks a constant feature
        return [f"{names[i]} = {x[i].item():.3g} (data {mean[i].item():.3g} +- {std[i].item():.2g})" for i in torch.nonzero(far).flatten().tolist()]

    def check_robot(self, spec: RobotSpec, variant: str = "default") -> None:
        """Refuse to drive a robot other than the one the transitions were recorded on.

        Raises:
            DynamicsCheckpointError: another robot kind, joint count or joint order, or another
                variant; naming the file and both sides.
        """
        where = f"robot dynamics {self.path}" if self.path else "robot dynamics"
        if self.robot != spec.name or self.joints != tuple(spec.arm_joints):
            raise DynamicsCheckpointError(
                f"{where} were trained on robot {self.robot!r} ({self.dof} joints: {', '.join(self.joints)}), "
                f"not on {spec.name!r} ({spec.dof} joints: {', '.join(spec.arm_joints)}); "
                f"train them on {spec.name!r} episodes (`rac robot train-dynamics --robot {spec.name}`)"
            )
        if self.variant != variant:
            raise DynamicsCheckpointError(
                f"{where} were trained on variant {self.variant!r} of {self.robot!r}, but the robot is variant {variant!r}"
            )


def _versions() -> dict[str, str]:
    try:
        rac = metadata.version("rac-core")
    except metadata.PackageNotFoundError:
        rac = "unknown"
    return {"torch": str(torch.__version__), "rac-core": rac}


def save_dynamics(path: str | Path, dynamics: LearnedDynamics) -> Path:
    """Write ``dynamics`` to ``path`` atomically (a reader sees the old file or the new one); returns ``path``."""
    path = Path(path)
    payload = {
        "format": DYNAMICS_FORMAT,
        "robot": dynamics.robot,
        "variant": dynamics.variant,
        "joints": list(dynamics.joints),
        "hidden": list(dynamics.net.hidden),
        "model": {k: v.detach().cpu() for k, v in dynamics.net.state_dict().items()},
        "training": dynamics.training,
        "versions": _versions(),
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def load_dynamics(path: str | Path, map_location: str | torch.device = "cpu") -> LearnedDynamics:
    """Read weights written by :func:`save_dynamics`, without running code from the file.

    Raises:
        DynamicsCheckpointError: the file does not exist, is truncated or corrupt, holds pickled
            objects other than tensors and plain containers, is another kind of file (a world-model
            checkpoint, say), lacks a field or its weights do not fit; the message names the file.
    """
    path = Path(path)
    data = read_weights_file(path, DynamicsCheckpointError, what="robot dynamics", kind="robot-dynamics file", format=DYNAMICS_FORMAT,
                             required=_REQUIRED, map_location=map_location)
    joints, hidden, model = data["joints"], data["hidden"], data["model"]
    if not (isinstance(joints, list) and joints and all(isinstance(j, str) for j in joints)):
        raise DynamicsCheckpointError(f"robot dynamics {path}: field 'joints' must be a non-empty list of joint names, got {joints!r}")
    if not (isinstance(hidden, list) and hidden and all(isinstance(w, int) and w >= 1 for w in hidden)):
        raise DynamicsCheckpointError(f"robot dynamics {path}: field 'hidden' must be a list of positive widths, got {hidden!r}")
    for name in ("robot", "variant"):
        if not isinstance(data[name], str) or not data[name]:
            raise DynamicsCheckpointError(f"robot dynamics {path}: field {name!r} must be a non-empty string, got {data[name]!r}")
    if not isinstance(model, Mapping):
        raise DynamicsCheckpointError(f"robot dynamics {path}: field 'model' must be a state_dict, got {type(model).__name__}")
    net = TransitionNet(len(joints), hidden)
    try:
        net.load_state_dict(dict(model))
    except (RuntimeError, TypeError, KeyError) as exc:  # missing keys or shapes that disagree with 'joints' / 'hidden'
        detail = " ".join(str(exc).split())[:300]
        raise DynamicsCheckpointError(f"robot dynamics {path}: the weights do not fit {len(joints)} joints and hidden {hidden} ({detail})") from None
    training = data["training"] if isinstance(data["training"], dict) else {}
    return LearnedDynamics(net.to(map_location).eval(), data["robot"], data["variant"], tuple(joints), training, path)

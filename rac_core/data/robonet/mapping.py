"""Mapping a RoboNet trajectory's states, actions and gripper onto rac's columns, and into one rac episode.

See docs/data.md ("RoboNet") for the mapping and what it loses.
"""

from __future__ import annotations

import hashlib
from typing import Any, Literal

import numpy as np

from rac_core.camera import Camera
from rac_core.data.robonet.format import RobonetFormatError, RobonetTrajectory
from rac_core.data.schema import ACTION_DIM, STATE_DIM, Episode

# RoboNet's states hold x, y, z already normalised by the bounds; values far outside [0, 1] mean the file does
# not follow that convention (e.g. raw metres far from the workspace) and are refused rather than misread.
_NORMALISED_RANGE = (-0.5, 1.5)


def map_robonet_states(states: np.ndarray, low: np.ndarray, high: np.ndarray, where: str = "states") -> dict[str, np.ndarray]:
    """RoboNet ``env/state`` [T, 5] (x, y, z normalised by the bounds, yaw, gripper in [low, high]) -> rac arrays.

    Returns:
        ``ee_pose`` float32 [T, 4] (x, y, z in the robot's frame = low + state (high - low), yaw as recorded),
        ``ee_state`` float32 [T, 5] (x, y, z as recorded, yaw, gripper normalised to [0, 1]) and
        ``gripper`` float32 [T] (that normalised gripper).

    Raises:
        RobonetFormatError: ``where`` named, when S or the bounds are not 5-D, a bound range is not positive,
            or x, y, z lie far outside [0, 1] (not normalised as RoboNet normalises them).
    """
    low, high = _checked_bounds(low, high, where)
    if states.ndim != 2 or states.shape[1] != STATE_DIM:
        raise RobonetFormatError(
            f"{where}: /env/state has {states.shape[-1]} columns; rac maps exactly {STATE_DIM} (x, y, z, yaw, gripper)"
        )
    xyz = states[:, :3].astype(np.float64)
    lo, hi = _NORMALISED_RANGE
    if xyz.min() < lo or xyz.max() > hi:
        raise RobonetFormatError(
            f"{where}: /env/state x, y, z span [{xyz.min():.3g}, {xyz.max():.3g}]; RoboNet stores them normalised to "
            f"[0, 1] by low_bound/high_bound, so this file follows another convention"
        )
    gripper = np.clip((states[:, 4] - low[4]) / (high[4] - low[4]), 0.0, 1.0)
    ee_pose = np.concatenate([low[:3] + xyz * (high[:3] - low[:3]), states[:, 3:4]], axis=1)
    ee_state = np.concatenate([xyz, states[:, 3:4], gripper[:, None]], axis=1)
    return {"ee_pose": ee_pose.astype(np.float32), "ee_state": ee_state.astype(np.float32), "gripper": gripper.astype(np.float32)}


def map_robonet_actions(
    actions: np.ndarray, states: np.ndarray, low: np.ndarray, high: np.ndarray, primitives: Any = None, where: str = "actions"
) -> tuple[np.ndarray, Literal["recorded", "imputed"]]:
    """RoboNet ``policy/actions`` [T - 1, A] -> rac actions float32 [T - 1, 5] (dx, dy, dz, dyaw, gripper in [0, 1]).

    dx, dy, dz and dyaw are copied as recorded. With A = 5 the gripper column (an absolute command in
    [low, high], above the midpoint closes) is normalised to [0, 1]. With A = 4 and ``primitives ==
    "autograsp"`` the gripper was commanded by the autograsp primitive and is imputed as RoboNet's loader does:
    1 where the next state's gripper is above the bounds' midpoint, else 0.

    Returns:
        the actions and ``"recorded"`` or ``"imputed"`` (where the gripper column came from).

    Raises:
        RobonetFormatError: ``where`` named, for any other A or bounds that are not 5-D.
    """
    low, high = _checked_bounds(low, high, where)
    if actions.ndim != 2 or actions.shape[0] != states.shape[0] - 1:
        raise RobonetFormatError(f"{where}: /policy/actions has shape {list(actions.shape)}, expected [{states.shape[0] - 1}, A]")
    A = actions.shape[1]
    out = np.zeros((actions.shape[0], ACTION_DIM), np.float32)
    if A == ACTION_DIM:
        out[:, 4] = np.clip((actions[:, 4] - low[4]) / (high[4] - low[4]), 0.0, 1.0)
        source: Literal["recorded", "imputed"] = "recorded"
    elif A == 4 and primitives == "autograsp":
        out[:, 4] = states[1:, 4] > (low[4] + high[4]) / 2.0
        source = "imputed"
    else:
        raise RobonetFormatError(
            f"{where}: /policy/actions has {A} columns with primitives {primitives!r}; rac maps 5 (x, y, z, theta, gripper) "
            f"or 4 (x, y, z, theta) with primitives 'autograsp', whose gripper it imputes as RoboNet's loader does"
        )
    out[:, :4] = actions[:, :4]
    return out, source


def _checked_bounds(low: np.ndarray, high: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
    if low.shape != (STATE_DIM,) or high.shape != (STATE_DIM,):
        raise RobonetFormatError(
            f"{where}: low_bound / high_bound have {low.shape[-1] if low.ndim else 0} / {high.shape[-1] if high.ndim else 0} "
            f"values; rac maps {STATE_DIM} (x, y, z, yaw, gripper)"
        )
    span = high - low
    if (span[[0, 1, 2, 4]] <= 0).any():
        raise RobonetFormatError(
            f"{where}: high_bound must exceed low_bound in x, y, z and gripper, got low {low.tolist()} high {high.tolist()}"
        )
    return low, high


def robonet_episode(
    trajectory: RobonetTrajectory,
    masks: np.ndarray | None = None,
    calibration: Camera | None = None,
) -> Episode:
    """The rac :class:`Episode` (one view, named ``cam{i}``) for a RoboNet trajectory.

    Args:
        trajectory: from :func:`read_robonet_trajectory`.
        masks: bool [T, H, W] robot pixels of ``trajectory.images``; None: all False (RoboNet has no masks).
        calibration: the camera of this view (scaled to the image size here), or None: intrinsics and
            extrinsics are then all zeros, which no projection can mistake for a camera.

    The seed is a stable 63-bit hash of the file name, the variant the ``gripper`` metadata (or
    ``"default"``), the task ``"robonet"``. Joints are ``qpos``, or NaN [T, 1] when the file has none.

    Raises:
        RobonetFormatError: naming the file, when the mapping (see :func:`map_robonet_states`,
            :func:`map_robonet_actions`) or the episode's own validation fails.
    """
    return _episode(trajectory, masks, calibration)[0]


def _episode(
    trajectory: RobonetTrajectory, masks: np.ndarray | None, calibration: Camera | None
) -> tuple[Episode, Literal["recorded", "imputed"]]:
    """:func:`robonet_episode` and where its gripper actions came from."""
    where = str(trajectory.path)
    T = trajectory.length
    W, H = trajectory.image_size
    low, high = trajectory.low_bound, trajectory.high_bound
    state = map_robonet_states(trajectory.states, low, high, where)
    actions, gripper_action = map_robonet_actions(
        trajectory.actions, trajectory.states, low, high, trajectory.metadata.get("primitives"), where
    )
    if masks is None:
        masks = np.zeros((T, H, W), bool)
    if calibration is None:
        K, world_to_camera = np.zeros((1, 3, 3)), np.zeros((1, 4, 4))
    else:
        camera = calibration.with_resolution(W, H)
        K, world_to_camera = camera.K[None], camera.world_to_camera[None]
    joints = trajectory.qpos if trajectory.qpos is not None else np.full((T, 1), np.nan, np.float32)
    variant = trajectory.metadata.get("gripper")
    try:
        episode = Episode(
            images=trajectory.images[:, None],
            masks=np.asarray(masks)[:, None],
            depth=None,
            ee_pose=state["ee_pose"],
            ee_state=state["ee_state"],
            joints=joints.astype(np.float32),
            gripper=state["gripper"],
            actions=actions,
            object_poses=np.zeros((T, 0, 7), np.float32),
            robot=trajectory.robot,
            variant=variant if isinstance(variant, str) and variant else "default",
            seed=_file_seed(trajectory.path.name),
            camera_names=(f"cam{trajectory.camera}",),
            intrinsics=np.asarray(K, np.float64),
            extrinsics=np.asarray(world_to_camera, np.float64),
            task="robonet",
        )
    except ValueError as exc:
        raise RobonetFormatError(f"{where}: {exc}") from None
    return episode, gripper_action


def _file_seed(name: str) -> int:
    """A stable seed for a RoboNet file: 63 bits of a hash of its name (so it fits in int64)."""
    digest = hashlib.blake2b(name.encode("utf-8"), digest_size=8).digest()
    return int.from_bytes(digest, "little") & (2**63 - 1)

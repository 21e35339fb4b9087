"""Which LeRobot feature holds which rac field, both ways.

Export (rac -> LeRobot), V views named ``cam``, L frames:

    ==============================  =========================================  =====================================
    LeRobot feature                 dtype, shape                               rac field
    ==============================  =========================================  =====================================
    ``observation.images.<cam>``    video [H, W, 3]                            ``images[:, v]`` (lossy mp4)
    ``observation.masks.<cam>``     image [H, W, 1] (PNG, 0 / 255)             ``masks[:, v]`` (lossless)
    ``observation.depth.<cam>``     float32 [H, W]                             ``depth[:, v]`` (only when recorded)
    ``observation.state``           float32 [5] x, y, z, yaw, gripper          ``ee_state``
    ``observation.joints``          float32 [J] joint_0 ...                    ``joints``
    ``observation.ee_pose``         float32 [4] x, y, z, yaw                   ``ee_pose``
    ``observation.gripper``         float32 [1]                                ``gripper``
    ``observation.environment_state`` float32 [N * 7] obj0.px ... obj0.qz ...  ``object_poses`` (only when N > 0)
    ``action``                      float32 [5] dx, dy, dz, dyaw, gripper      ``actions``; frame L - 1 is padding
    ==============================  =========================================  =====================================

LeRobot has one action per frame, rac one per transition (L - 1): the last frame's action is written as a
no-op (zero motion, the last gripper command) and dropped again on import.

Import (LeRobot -> rac) follows a :class:`LerobotMapping`: the columns of rac's ``ee_state`` and ``actions``
(5 each) are named explicitly, or default to rac's own export layout; anything that cannot be mapped raises
:class:`~rac_core.data.lerobot.format.LerobotFormatError` naming the file, the feature and the value.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from rac_core.data.lerobot.format import (
    NUMERIC_DTYPES,
    Feature,
    LerobotFormatError,
    LerobotInfo,
)
from rac_core.data.schema import ACTION_DIM, STATE_DIM, Episode

__all__ = [
    "ACTION_KEY",
    "ColumnSpec",
    "LerobotMapping",
    "ResolvedMapping",
    "export_features",
    "view_name",
]

STATE_KEY = "observation.state"
ACTION_KEY = "action"
JOINTS_KEY = "observation.joints"
EE_POSE_KEY = "observation.ee_pose"
GRIPPER_KEY = "observation.gripper"
OBJECTS_KEY = "observation.environment_state"
IMAGE_PREFIX = "observation.images."
MASK_PREFIX = "observation.masks."
DEPTH_PREFIX = "observation.depth."
STATE_NAMES = ("x", "y", "z", "yaw", "gripper")
ACTION_NAMES = ("dx", "dy", "dz", "dyaw", "gripper")
EE_POSE_NAMES = ("x", "y", "z", "yaw")
_POSE_NAMES = ("px", "py", "pz", "qw", "qx", "qy", "qz")
_IMAGE_AXES = ["height", "width", "channels"]


def _vector(names: list[str]) -> dict[str, object]:
    return {"dtype": "float32", "shape": [len(names)], "names": names}


def export_features(
    views: tuple[str, ...], image_size: tuple[int, int], num_joints: int, num_objects: int, has_depth: bool, video_info: dict
) -> dict[str, Feature]:
    """The features of a rac export (the table above), without LeRobot's index columns.

    Args:
        views: V view names.
        image_size: (W, H).
        num_joints: J.
        num_objects: N (no ``observation.environment_state`` when 0).
        has_depth: add ``observation.depth.<cam>``.
        video_info: the ``info`` of every video feature (see :func:`~rac_core.data.lerobot.video.video_info`).
    """
    width, height = image_size
    raw: dict[str, dict] = {}
    for view in views:
        raw[IMAGE_PREFIX + view] = {"dtype": "video", "shape": [height, width, 3], "names": _IMAGE_AXES, "info": dict(video_info)}
    for view in views:
        raw[MASK_PREFIX + view] = {"dtype": "image", "shape": [height, width, 1], "names": _IMAGE_AXES}
    if has_depth:
        for view in views:
            raw[DEPTH_PREFIX + view] = {"dtype": "float32", "shape": [height, width], "names": ["height", "width"]}
    raw[STATE_KEY] = _vector(list(STATE_NAMES))
    raw[JOINTS_KEY] = _vector([f"joint_{j}" for j in range(num_joints)])
    raw[EE_POSE_KEY] = _vector(list(EE_POSE_NAMES))
    raw[GRIPPER_KEY] = _vector(["gripper"])
    if num_objects:
        raw[OBJECTS_KEY] = _vector([f"obj{n}.{p}" for n in range(num_objects) for p in _POSE_NAMES])
    raw[ACTION_KEY] = _vector(list(ACTION_NAMES))
    return {key: Feature(key, v["dtype"], tuple(v["shape"]), v["names"], v.get("info")) for key, v in raw.items()}


def episode_columns(episode: Episode) -> dict[str, np.ndarray]:
    """The per-frame numeric columns of ``episode`` for :func:`export_features` (keys as there).

    Returns:
        float32 arrays [L, *shape]: state [L, 5], joints [L, J], ee_pose [L, 4], gripper [L, 1],
        environment state [L, N * 7] (when N > 0), action [L, 5] (last row padding) and depth [L, H, W] per view.
    """
    L = episode.length
    actions = np.zeros((L, ACTION_DIM), np.float32)
    actions[:-1] = episode.actions
    actions[-1, 4] = episode.actions[-1, 4]  # the no-op that pads the last frame keeps the gripper command
    columns = {
        STATE_KEY: episode.ee_state,
        JOINTS_KEY: episode.joints,
        EE_POSE_KEY: episode.ee_pose,
        GRIPPER_KEY: episode.gripper[:, None],
        ACTION_KEY: actions,
    }
    if episode.object_poses.shape[1]:
        columns[OBJECTS_KEY] = episode.object_poses.reshape(L, -1)
    if episode.depth is not None:
        for v, view in enumerate(episode.camera_names):
            columns[DEPTH_PREFIX + view] = episode.depth[:, v]
    return columns


def view_name(key: str) -> str:
    """The rac view name of a camera feature: ``observation.images.front`` -> ``front``, ``observation.image`` -> ``image``."""
    for prefix in (IMAGE_PREFIX, "observation."):
        if key.startswith(prefix) and len(key) > len(prefix):
            return key[len(prefix):]
    return key


# ---------------------------------------------------------------------------------------------- import


@dataclass(frozen=True)
class ColumnSpec:
    """Columns of one LeRobot feature: ``KEY`` (all of them) or ``KEY:c1,c2,...`` (indices or names).

    Attributes:
        key: the feature, e.g. ``"observation.state"``.
        columns: column indices (int) or names (str, from the feature's ``names``), or None for all.
    """

    key: str
    columns: tuple[int | str, ...] | None = None

    @classmethod
    def parse(cls, text: str) -> ColumnSpec:
        """``"observation.state"`` or ``"observation.state:0,1,2,5,6"`` / ``"action:dx,dy,dz,dyaw,gripper"``.

        Raises:
            ValueError: an empty key or column list.
        """
        key, sep, rest = text.partition(":")
        key = key.strip()
        if not key:
            raise ValueError(f"column spec {text!r}: expected KEY or KEY:c1,c2,... (indices or names)")
        if not sep:
            return cls(key)
        parts = [p.strip() for p in rest.split(",")]
        if not all(parts):
            raise ValueError(f"column spec {text!r}: empty column in {rest!r}")
        return cls(key, tuple(int(p) if re.fullmatch(r"\d+", p) else p for p in parts))

    def __str__(self) -> str:
        return self.key if self.columns is None else f"{self.key}:{','.join(map(str, self.columns))}"

    def indices(self, info: LerobotInfo, what: str, width: int | None) -> tuple[Feature, list[int]]:
        """The feature and the column indices this spec selects, checked to be ``width`` many (None: any >= 1).

        Raises:
            LerobotFormatError: naming ``info.json``, the feature and the value: a missing or non-numeric
                feature, not 1-D, an unknown column name, an index out of range, or the wrong column count.
        """
        feature = info.feature(self.key, what)
        if feature.dtype not in NUMERIC_DTYPES or len(feature.shape) != 1:
            raise LerobotFormatError(
                f"{info.path}: feature {self.key!r} (for {what}) is {feature.dtype} with shape {list(feature.shape)}; "
                f"rac needs a numeric 1-D feature"
            )
        size = feature.shape[0]
        if self.columns is None:
            chosen = list(range(size))
        else:
            names = feature.column_names
            chosen = []
            for column in self.columns:
                if isinstance(column, int):
                    if not 0 <= column < size:
                        raise LerobotFormatError(f"{info.path}: {what}: column {column} of {self.key!r} is out of range (shape [{size}])")
                    chosen.append(column)
                elif names is not None and column in names:
                    chosen.append(names.index(column))
                else:
                    raise LerobotFormatError(
                        f"{info.path}: {what}: {self.key!r} has no column named {column!r}; its names are {feature.names!r}"
                    )
        if width is not None and len(chosen) != width:
            hint = f"; choose {width} of them as {self.key}:i,j,..." if self.columns is None and size > width else ""
            raise LerobotFormatError(
                f"{info.path}: feature {self.key!r} has shape [{size}] (names {feature.names!r}); {what} needs "
                f"exactly {width} column(s), got {len(chosen)}{hint}"
            )
        if not chosen:
            raise LerobotFormatError(f"{info.path}: {what}: feature {self.key!r} has no columns")
        return feature, chosen


@dataclass(frozen=True)
class LerobotMapping:
    """Which LeRobot features become which rac fields on import.

    Attributes:
        ee_state: 5 columns x, y, z (normalised to [0, 1] by the workspace), yaw, gripper. Copied as recorded:
            a dataset whose state is another quantity (joint angles, raw metres) needs its columns chosen here
            and may need preparing first.
        actions: 5 columns dx, dy, dz (m), dyaw (rad), gripper in [0, 1]; action t takes frame t to t + 1, so
            the last frame's action is dropped.
        joints: J columns, or None: ``observation.joints`` when the dataset has it, else NaN [L, 1].
        ee_pose: 4 columns, or None: ``observation.ee_pose`` when present, else ``ee_state``'s x, y, z, yaw.
        gripper: 1 column, or None: ``observation.gripper`` when present, else ``ee_state``'s gripper.
        cameras: the video or image features that become rac's views (in this order), or None: every video
            and image feature except rac's masks (``observation.masks.*``).
    """

    ee_state: ColumnSpec = field(default_factory=lambda: ColumnSpec(STATE_KEY))
    actions: ColumnSpec = field(default_factory=lambda: ColumnSpec(ACTION_KEY))
    joints: ColumnSpec | None = None
    ee_pose: ColumnSpec | None = None
    gripper: ColumnSpec | None = None
    cameras: tuple[str, ...] | None = None

    def resolve(self, info: LerobotInfo, image_size: tuple[int, int] | None, rac_objects: int | None) -> ResolvedMapping:
        """Check the mapping against a dataset's features.

        Args:
            info: the dataset's ``info.json``.
            image_size: (W, H) to resize every view to, or None to keep the stored size (all views must share it).
            rac_objects: N from rac's own metadata (``meta/rac.json``), whose ``observation.environment_state``
                then holds object poses; None for other datasets (no object poses).

        Raises:
            LerobotFormatError: as :meth:`ColumnSpec.indices`, for a camera that is not a video or image feature,
                or views of different sizes without ``image_size``.
        """
        columns = {
            "ee_state": self.ee_state.indices(info, "rac's ee_state (x, y, z, yaw, gripper)", STATE_DIM),
            "actions": self.actions.indices(info, "rac's actions (dx, dy, dz, dyaw, gripper)", ACTION_DIM),
        }
        optional = (("joints", self.joints, JOINTS_KEY, None), ("ee_pose", self.ee_pose, EE_POSE_KEY, 4), ("gripper", self.gripper, GRIPPER_KEY, 1))
        for name, spec, default, width in optional:
            if spec is None and default in info.features:
                spec = ColumnSpec(default)
            if spec is not None:
                columns[name] = spec.indices(info, f"rac's {name}", width)
        if rac_objects:
            feature, chosen = ColumnSpec(OBJECTS_KEY).indices(info, "rac's object_poses", rac_objects * 7)
            columns["object_poses"] = (feature, chosen)
        cameras = self.cameras if self.cameras is not None else tuple(
            key for key, f in info.features.items() if f.is_visual and not key.startswith(MASK_PREFIX)
        )
        if not cameras:
            raise LerobotFormatError(f"{info.path}: no video or image feature to take rac's images from; the features are {sorted(info.features)}")
        views: list[str] = []
        for key in cameras:
            feature = info.feature(key, "a rac view")
            if not feature.is_visual or feature.shape[2] != 3:
                raise LerobotFormatError(
                    f"{info.path}: feature {key!r} is {feature.dtype} with shape {list(feature.shape)}; a rac view needs "
                    f"a video or image feature of shape [H, W, 3]"
                )
            views.append(view_name(key))
        if len(set(views)) != len(views):
            raise LerobotFormatError(f"{info.path}: cameras {list(cameras)} give the same view name twice: {views}")
        sizes = {key: (info.features[key].shape[1], info.features[key].shape[0]) for key in cameras}
        if image_size is None and len(set(sizes.values())) > 1:
            raise LerobotFormatError(
                f"{info.path}: the cameras have different sizes { {k: f'{w}x{h}' for k, (w, h) in sizes.items()} }; "
                f"rac's views share one size: give an image size to resize them to"
            )
        size = image_size or next(iter(sizes.values()))
        masks = {view: MASK_PREFIX + view for view in views if MASK_PREFIX + view in info.features}
        for key in masks.values():
            f = info.features[key]
            if f.dtype != "image" or f.shape[2] not in (1, 3):
                raise LerobotFormatError(f"{info.path}: mask feature {key!r} is {f.dtype} {list(f.shape)}; expected image [H, W, 1]")
        depth = {view: DEPTH_PREFIX + view for view in views if DEPTH_PREFIX + view in info.features}
        for key in depth.values():
            f = info.features[key]
            if f.dtype not in NUMERIC_DTYPES or len(f.shape) != 2:
                raise LerobotFormatError(f"{info.path}: depth feature {key!r} is {f.dtype} {list(f.shape)}; expected float32 [H, W]")
        if depth and len(depth) != len(views):
            raise LerobotFormatError(f"{info.path}: depth for views {sorted(depth)} only; rac records depth for every view or none")
        return ResolvedMapping(mapping=self, columns=columns, cameras=tuple(cameras), views=tuple(views), image_size=size,
                               mask_keys=masks, depth_keys=depth)


@dataclass(frozen=True)
class ResolvedMapping:
    """A :class:`LerobotMapping` checked against one dataset: features, column indices, views, sizes.

    Attributes:
        mapping: what was asked for.
        columns: rac field -> (feature, column indices) for ``ee_state``, ``actions`` and the optional fields found.
        cameras: the camera features, in view order.
        views: their rac view names.
        image_size: (W, H) of the rac episodes.
        mask_keys: view -> rac mask feature, for the views that have one.
        depth_keys: view -> depth feature (every view, or none).
    """

    mapping: LerobotMapping
    columns: dict[str, tuple[Feature, list[int]]]
    cameras: tuple[str, ...]
    views: tuple[str, ...]
    image_size: tuple[int, int]
    mask_keys: dict[str, str]
    depth_keys: dict[str, str]

    def describe(self) -> dict[str, str]:
        """Where each rac field comes from, e.g. ``{"ee_state": "observation.state:0,1,2,3,4", ...}``."""
        out = {}
        for name in ("ee_state", "actions", "joints", "ee_pose", "gripper", "object_poses"):
            if name in self.columns:
                feature, chosen = self.columns[name]
                out[name] = f"{feature.key}:{','.join(map(str, chosen))}"
        out.setdefault("joints", "NaN (no joints in the dataset)")
        out.setdefault("ee_pose", "ee_state x, y, z, yaw")
        out.setdefault("gripper", "ee_state gripper")
        out.setdefault("object_poses", "none")
        out["images"] = ",".join(self.cameras)
        if self.depth_keys:
            out["depth"] = ",".join(self.depth_keys[view] for view in self.views)
        return out

    @property
    def keys(self) -> set[str]:
        """Every feature an episode must be read with."""
        return {f.key for f, _ in self.columns.values()} | set(self.cameras) | set(self.mask_keys.values()) | set(self.depth_keys.values())

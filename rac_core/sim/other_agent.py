"""Another agent in view: a human arm made of capsules, reaching toward the table, for goal images.

The paper's appendix "Imitating human goal images" records goal images with a human arm in view and
masks the arm out of the robot-aware cost. Here the arm is simulated: an articulated arm (upper arm,
forearm, and a hand of palm, fingers and thumb) whose pose is drawn from a seed. It is no part of
the MuJoCo model: its :class:`~rac_core.sim.render.Capsule` pieces are drawn into goal renders only
(:meth:`rac_core.sim.env.TabletopEnv.render_world_with`), so no episode's physics or observation
contains it, and MuJoCo's segmentation of that render gives its pixels.

Geometry (world frame, metres, human proportions):

- the hand lies flat on the table pointing at the object's goal, from one side of the main view's
  line of sight (the front view's azimuth +- 90 degrees, +- 35 degrees), so from the camera it lies
  beside the goal, never between the camera and it;
- every piece's footprint on the table stays ``standoff`` from the goal's centre (the closest one
  exactly that far): the arm reaches near the goal without covering it;
- the shoulder is 85-95 % of the arm's length from the wrist, 25-40 degrees up, swung up to 20
  degrees off the hand's line, out of the main view, so the arm enters from the image border; the
  elbow comes from two-link inverse kinematics, bent upward and rolled up to 35 degrees sideways.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rac_core.sim.render import Capsule
from rac_core.sim.scene import FRONT_VIEW

__all__ = ["ArmPose", "sample_arm_pose", "capsule_arm", "footprint_distance", "UPPER_ARM", "FOREARM"]

UPPER_ARM = 0.30  # shoulder to elbow
FOREARM = 0.27  # elbow to wrist
PALM = 0.06  # wrist to knuckles, between cap centres
FINGERS = 0.05  # knuckles to fingertips, between cap centres
RADIUS = {"upper_arm": 0.045, "forearm": 0.035, "palm": 0.016, "fingers": 0.012, "thumb": 0.011}
HAND_HALF_WIDTH = 0.02  # the palm and the fingers are two capsules side by side: a hand 7 cm wide, 3 cm thick
# The front view's azimuth seen from its target: the hand comes from 90 degrees either side of it.
_VIEW_AZIMUTH = math.atan2(FRONT_VIEW.eye[1] - FRONT_VIEW.target[1], FRONT_VIEW.eye[0] - FRONT_VIEW.target[0])
_SIDE_SPREAD = math.radians(35.0)


@dataclass(frozen=True)
class ArmPose:
    """Where the arm's joints are (world frame, each a [3] point in metres).

    Attributes:
        shoulder: top of the upper arm (outside the main view).
        elbow: between upper arm and forearm.
        wrist: between forearm and palm.
        knuckles: between palm and fingers (centre line of the hand).
        fingertips: centre of the fingers' tip caps (centre line of the hand).
        thumb_base: where the thumb leaves the palm.
        thumb_tip: centre of the thumb's tip cap.
        lateral: [3] unit vector across the hand (in the table plane).
    """

    shoulder: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    knuckles: np.ndarray
    fingertips: np.ndarray
    thumb_base: np.ndarray
    thumb_tip: np.ndarray
    lateral: np.ndarray


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _in_plane(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle), 0.0])


def sample_arm_pose(goal_xy: np.ndarray, rng: np.random.Generator, standoff: float) -> ArmPose:
    """A pose drawn from ``rng`` with the hand near ``goal_xy [2]`` (the object's goal centre) and
    every piece's footprint ``standoff`` or more from it (:func:`footprint_distance`).

    Raises:
        ValueError: ``standoff`` is not positive and finite, or ``goal_xy`` is not 2 finite values.
    """
    goal = np.asarray(goal_xy, dtype=np.float64)
    if goal.shape != (2,) or not np.isfinite(goal).all():
        raise ValueError(f"goal_xy must be 2 finite values, got {goal.tolist()}")
    if not (math.isfinite(standoff) and standoff > 0):
        raise ValueError(f"standoff must be positive and finite, got {standoff}")
    side = _VIEW_AZIMUTH + (math.pi / 2 if rng.uniform() < 0.5 else -math.pi / 2)
    out = _in_plane(side + rng.uniform(-_SIDE_SPREAD, _SIDE_SPREAD))  # from the goal toward the hand
    swing = rng.uniform(-0.35, 0.35)  # the shoulder off the hand's line, radians
    reach = rng.uniform(0.85, 0.95) * (UPPER_ARM + FOREARM)  # wrist to shoulder
    elevation = math.radians(rng.uniform(25.0, 40.0))
    roll = rng.uniform(-0.6, 0.6)  # the elbow's bend turned sideways from straight up, radians

    # The hand flat on the table (lowest caps 1 mm above it), fingertips toward the goal, the wrist a little raised.
    centre = np.array([*goal, 0.0])
    fingertips = centre + (standoff + RADIUS["fingers"]) * out + np.array([0.0, 0.0, RADIUS["fingers"] + 0.001])
    knuckles = fingertips + FINGERS * out + np.array([0.0, 0.0, RADIUS["palm"] - RADIUS["fingers"]])
    wrist = knuckles + PALM * out + np.array([0.0, 0.0, 0.012])
    lateral = np.cross(np.array([0.0, 0.0, 1.0]), out)
    thumb_base = wrist + 0.45 * (knuckles - wrist) + 0.9 * HAND_HALF_WIDTH * lateral
    thumb_tip = thumb_base + 0.045 * _unit(-0.6 * out + 0.8 * lateral) - np.array([0.0, 0.0, 0.004])

    shoulder = wrist + reach * (math.cos(elevation) * _in_plane(side + swing) + np.array([0.0, 0.0, math.sin(elevation)]))
    elbow = _elbow(shoulder, wrist, roll)
    pose = ArmPose(shoulder, elbow, wrist, knuckles, fingertips, thumb_base, thumb_tip, lateral)
    # Shift the whole arm along ``out`` until its closest piece is ``standoff`` away (the side-by-side
    # fingertip caps are not exactly on the hand's line, so one shift can leave a few micrometres).
    for _ in range(5):
        gap = min(footprint_distance(goal, c) for c in capsule_arm(pose))
        if 0.0 <= gap - standoff < 1e-6:
            break
        pose = _shifted(pose, (standoff - gap + 5e-7) * out)
    return pose


def _elbow(shoulder: np.ndarray, wrist: np.ndarray, roll: float) -> np.ndarray:
    """Two-link inverse kinematics: the elbow [3] joining an upper arm from ``shoulder`` and a forearm
    to ``wrist``, bent upward and turned ``roll`` radians sideways about the shoulder-wrist line."""
    axis = wrist - shoulder
    d = float(np.linalg.norm(axis))
    axis = axis / d
    along = (UPPER_ARM**2 - FOREARM**2 + d**2) / (2 * d)  # from the shoulder, along the shoulder-wrist line
    height = math.sqrt(max(UPPER_ARM**2 - along**2, 0.0))
    up = np.array([0.0, 0.0, 1.0])
    up = _unit(up - (up @ axis) * axis)
    side = np.cross(axis, up)
    return shoulder + along * axis + height * (math.cos(roll) * up + math.sin(roll) * side)


def _shifted(pose: ArmPose, offset: np.ndarray) -> ArmPose:
    points = {name: getattr(pose, name) + offset for name in ("shoulder", "elbow", "wrist", "knuckles", "fingertips", "thumb_base", "thumb_tip")}
    return ArmPose(**points, lateral=pose.lateral)


def capsule_arm(
    pose: ArmPose,
    arm_rgba: tuple[float, float, float, float] = (0.2, 0.3, 0.55, 1.0),
    hand_rgba: tuple[float, float, float, float] = (0.87, 0.67, 0.55, 1.0),
) -> list[Capsule]:
    """The arm at ``pose`` as capsules: upper arm and forearm in ``arm_rgba`` (a sleeve), the palm,
    fingers (two capsules each, side by side) and thumb in ``hand_rgba``."""
    side = HAND_HALF_WIDTH * pose.lateral

    def piece(a: np.ndarray, b: np.ndarray, radius: float, rgba: tuple[float, float, float, float]) -> Capsule:
        return Capsule(tuple(float(x) for x in a), tuple(float(x) for x in b), radius, rgba)  # type: ignore[arg-type]

    return [
        piece(pose.shoulder, pose.elbow, RADIUS["upper_arm"], arm_rgba),
        piece(pose.elbow, pose.wrist, RADIUS["forearm"], arm_rgba),
        *(piece(pose.wrist + s * side, pose.knuckles + s * side, RADIUS["palm"], hand_rgba) for s in (-0.5, 0.5)),
        *(piece(pose.knuckles + s * side, pose.fingertips + s * side, RADIUS["fingers"], hand_rgba) for s in (-0.5, 0.5)),
        piece(pose.thumb_base, pose.thumb_tip, RADIUS["thumb"], hand_rgba),
    ]


def footprint_distance(point_xy: np.ndarray, capsule: Capsule) -> float:
    """Distance (metres) in the table plane from ``point_xy [2]`` to ``capsule``'s footprint (its
    shadow straight down: the segment between its ends, projected, grown by its radius); negative inside."""
    p = np.asarray(point_xy, dtype=np.float64)
    a, b = np.asarray(capsule.start[:2]), np.asarray(capsule.end[:2])
    ab = b - a
    t = 0.0 if not ab.any() else float(np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab))) - capsule.radius

"""The closed loop on a driver: observe, plan, command, repeat; the arm is stopped however it ends.

:func:`run_on_driver` is :func:`rac_core.control.episodes.run_episode` for a robot that only reports
what its cameras see and where its arm is: there are no object poses, so no distance or success,
only what the controller did. Goals come from images (:func:`load_goal_image`): a photo of the scene
with the objects where they should be and the robot out of view.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np
import torch

from rac_core.control.controller import Controller
from rac_core.hardware.camera import ASPECT_TOLERANCE
from rac_core.hardware.driver import DriverObservation, RobotDriver, check_observation
from rac_core.io import atomic_write_text
from rac_core.protocols import Goal
from rac_core.threads import tick as follow_free_cores

__all__ = ["DriverRun", "run_on_driver", "load_goal_image", "check_compatible", "RUN_JSON", "RUN_GIF"]

RUN_JSON = "run.json"
RUN_GIF = "run.gif"


@dataclass
class DriverRun:
    """What one run on a driver did (the JSON written to ``out/run.json``).

    Attributes:
        robot: the driver's robot.
        driver: the driver's class name, e.g. ``SafeDriver(SimulatedDriver)``.
        steps_requested: actions asked for.
        status: ``completed``, ``goal reached`` (the controller's stop rule ended the run before
            ``steps_requested`` actions), ``interrupted`` (Ctrl-C) or ``failed: <error>``;
            ``running`` while it runs.
        actions: [T, A] the controller's actions, as planned.
        sent: [T, A] what reached the arm: the driver's ``last_command`` after each command (a
            :class:`~rac_core.hardware.safety.SafeDriver`: the action after clipping), else the
            planned action; a refused command has no row.
        planning_seconds: [T] wall-clock planning time per action.
        plan_costs: [T] objective value of each executed plan.
        evaluations: [T] candidate sequences scored per action.
        ee_poses: [T + 1, 4] end-effector (x, y, z, yaw) observed before the first action and after each.
        timestamps: [T + 1] the driver's timestamps of those observations, seconds.
    """

    robot: str
    driver: str
    steps_requested: int
    status: str = "running"
    actions: list[list[float]] = field(default_factory=list)
    sent: list[list[float]] = field(default_factory=list)
    planning_seconds: list[float] = field(default_factory=list)
    plan_costs: list[float] = field(default_factory=list)
    evaluations: list[int] = field(default_factory=list)
    ee_poses: list[list[float]] = field(default_factory=list)
    timestamps: list[float] = field(default_factory=list)

    @property
    def steps(self) -> int:
        """Actions sent."""
        return len(self.sent)

    @property
    def clipped(self) -> int:
        """Actions the safety layer changed before sending."""
        return sum(not np.allclose(a, s, rtol=0.0, atol=1e-12) for a, s in zip(self.actions, self.sent))


def check_compatible(controller: Controller, driver: RobotDriver, goal: Goal) -> None:
    """Raise ValueError unless ``controller`` can drive ``driver`` toward ``goal``: the same robot,
    the same number of cameras at the same sizes, goal images of that shape, 2-D or 5-D actions."""
    robot = controller.robot.name
    if robot != driver.spec.name:
        raise ValueError(f"the driver drives robot {driver.spec.name!r} but the controller plans for robot {robot!r}")
    planned = [(c.name, c.width, c.height) for c in controller.cameras]
    seen = [(c.name, c.width, c.height) for c in driver.cameras]
    if [s[1:] for s in planned] != [s[1:] for s in seen]:
        raise ValueError(f"the driver's cameras (name, width, height) {seen} do not match the controller's {planned}")
    expected = (len(controller.cameras), controller.cameras[0].height, controller.cameras[0].width, 3)
    if tuple(goal.images.shape) != expected:
        raise ValueError(f"goal images have shape {list(goal.images.shape)}, expected [V, H, W, 3] = {list(expected)} for the controller's cameras")
    if controller.bounds.dim not in (2, 5):
        raise ValueError(f"a driver executes 2-D or 5-D actions; the controller plans {controller.bounds.dim}-D ones")


def run_on_driver(controller: Controller, driver: RobotDriver, goal: Goal, steps: int, out: Path | None = None, fps: float = 3.0) -> DriverRun:
    """Run ``steps`` closed-loop MPC steps on ``driver`` toward ``goal``.

    ``driver.stop()`` is called when the loop ends, whichever way: finished, an exception (the
    controller's, the driver's, a refused command) or Ctrl-C. With ``out``, ``out/run.json``
    (:class:`DriverRun`) and ``out/run.gif`` (each observation with the goal blended in, beside the
    goal) are written atomically, also for a run that failed or was interrupted (then holding the
    steps done); the error still propagates.

    Raises:
        ValueError: ``steps`` < 1 or controller, driver and goal do not fit (:func:`check_compatible`).
        ContractError: the driver reports an observation its protocol rules out.
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    check_compatible(controller, driver, goal)
    record = DriverRun(robot=driver.spec.name, driver=_driver_name(driver), steps_requested=steps)
    frames: list[np.ndarray] = []
    failure: BaseException | None = None
    try:
        controller.reset()
        observation = _observe(driver, record, frames)
        for _ in range(steps):
            follow_free_cores()  # other work on the machine may have started or stopped
            seen = observation.to_observation()
            if controller.goal_reached(seen, goal):
                record.status = "goal reached"
                break
            plan = controller.plan(seen, goal)
            action = plan.action.detach().cpu().numpy().astype(np.float64)
            record.actions.append(action.tolist())
            record.planning_seconds.append(plan.seconds)
            record.plan_costs.append(plan.cost)
            record.evaluations.append(plan.evaluations)
            driver.command(action)
            sent = getattr(driver, "last_command", None)
            record.sent.append((action if sent is None else np.asarray(sent)).astype(float).tolist())
            observation = _observe(driver, record, frames)
        if record.status == "running":
            record.status = "completed"
    except KeyboardInterrupt as exc:
        failure, record.status = exc, "interrupted"
        raise
    except BaseException as exc:
        failure, record.status = exc, f"failed: {type(exc).__name__}: {exc}"
        raise
    finally:
        try:
            driver.stop()
        finally:
            if out is not None:
                _save(out, record, frames, goal, fps, failure)
    return record


def _driver_name(driver: object) -> str:
    """``SimulatedDriver``, or ``SafeDriver(SimulatedDriver)`` for a wrapper with a ``driver``."""
    inner = getattr(driver, "driver", None)
    return f"{type(driver).__name__}({_driver_name(inner)})" if isinstance(inner, RobotDriver) else type(driver).__name__


def _observe(driver: RobotDriver, record: DriverRun, frames: list[np.ndarray]) -> DriverObservation:
    observation = check_observation(driver.observe(), driver)
    record.ee_poses.append(observation.ee_pose.tolist())
    record.timestamps.append(observation.timestamp)
    frames.append(observation.images.copy())  # a driver may reuse its frame buffer
    return observation


def _save(out: Path, record: DriverRun, frames: list[np.ndarray], goal: Goal, fps: float, failure: BaseException | None) -> None:
    """Write the GIF, then the JSON; while an error propagates, a failed write is a warning so the
    error that ended the run is the one reported."""
    from rac_core.control.episodes import EpisodeFrames, episode_gif_frames, write_gif  # imports MuJoCo: only when writing

    try:
        if frames:
            goals = goal.images.detach().cpu().numpy()[None]
            pictures = EpisodeFrames(frames=np.stack(frames), goals=goals, goal_index=[0] * len(frames))
            write_gif(Path(out) / RUN_GIF, episode_gif_frames(pictures), fps)
        atomic_write_text(Path(out) / RUN_JSON, json.dumps(asdict(record), indent=1))
    except Exception as exc:
        if failure is None:
            raise
        warnings.warn(f"could not write the run's records to {out}: {exc}", stacklevel=3)


def load_goal_image(
    path: str | Path | Sequence[str | Path],
    ee_pose: Sequence[float] | np.ndarray | None = None,
    size: tuple[int, int] | None = None,
) -> Goal:
    """A goal from image files: one per camera, in the controller's camera order (a single path: one view).

    Each image is a photo of the scene with the objects where they should be and the robot out of
    view, taken by that camera. RGBA loses its alpha, grey becomes RGB.

    Args:
        path: the image file(s): PNG, or another format Pillow reads (through imageio).
        ee_pose: optional goal end-effector (x, y, z, yaw) for costs with a robot term.
        size: optional (width, height) to resize to with ``cv2.INTER_AREA``, as
            :class:`~rac_core.hardware.camera.OpenCVCamera` resizes frames; the aspect ratio must match.

    Returns:
        :class:`Goal` with images ``[V, H, W, 3]`` uint8 and ``ee_pose`` ``[4]`` float32 or None.

    Raises:
        FileNotFoundError: a missing file.
        ValueError: not an image, not 8-bit, views of different sizes, a wrong aspect ratio, or a bad
            ``ee_pose`` (each named).
    """
    import imageio.v3 as iio

    paths = [Path(path)] if isinstance(path, (str, Path)) else [Path(p) for p in path]
    if not paths:
        raise ValueError("load_goal_image needs at least one image file")
    images = []
    for file in paths:
        if not file.is_file():
            raise FileNotFoundError(f"goal image {file}: no such file")
        try:
            image = np.asarray(iio.imread(file, plugin="pillow"))
        except Exception as exc:  # imageio raises many kinds for a file that is not an image
            raise ValueError(f"goal image {file}: cannot be read as an image ({type(exc).__name__}: {exc})") from None
        images.append(_goal_rgb(image, file, size))
    shapes = {image.shape for image in images}
    if len(shapes) > 1:
        raise ValueError(f"goal images have different sizes: {[list(i.shape) for i in images]} ({[str(p) for p in paths]})")
    pose = None
    if ee_pose is not None:
        pose_array = np.asarray(ee_pose, dtype=np.float64)
        if pose_array.shape != (4,) or not np.isfinite(pose_array).all():
            raise ValueError(f"ee_pose must be 4 finite values (x, y, z, yaw), got {pose_array.tolist()}")
        pose = torch.from_numpy(pose_array.astype(np.float32))
    return Goal(images=torch.from_numpy(np.stack(images)), ee_pose=pose)


def _goal_rgb(image: np.ndarray, file: Path, size: tuple[int, int] | None) -> np.ndarray:
    """``image`` as ``[H, W, 3]`` uint8 RGB, resized to ``size`` (W, H) if given."""
    if image.dtype != np.uint8:
        raise ValueError(f"goal image {file}: {image.dtype} pixels; save it as 8-bit RGB")
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    elif image.ndim == 3 and image.shape[2] == 4:
        image = image[..., :3]
    elif image.ndim == 3 and image.shape[2] == 1:
        image = np.repeat(image, 3, axis=2)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"goal image {file}: shape {list(image.shape)}, expected one RGB, RGBA or grey image")
    if size is not None:
        width, height = size
        h, w = image.shape[:2]
        if (w, h) != (width, height):
            if abs((w / h) / (width / height) - 1.0) > ASPECT_TOLERANCE:
                raise ValueError(f"goal image {file}: {w}x{h} cannot be resized to the camera's {width}x{height} (aspect {w / h:.3f} vs {width / height:.3f})")
            image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(image)

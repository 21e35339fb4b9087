"""Helpers of the driver tests: a tiny controller config, a fake arm for the safety layer, a test spec."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import yaml

os.environ.setdefault("MUJOCO_GL", "egl")

from rac_core.camera import Camera  # noqa: E402
from rac_core.hardware.driver import DriverObservation, StopOnExit  # noqa: E402
from rac_core.robot.spec import RobotSpec, Workspace  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
TINY_PLANNER = {"kind": "cem", "samples": 8, "elites": 2, "iterations": 1, "horizon": 2}


def tiny_config(tmp_path: Path) -> Path:
    """``configs/push_franka.yaml`` (static world model) with a planner that costs next to nothing."""
    config = yaml.safe_load((REPO / "configs" / "push_franka.yaml").read_text())
    config["planner"] = dict(TINY_PLANNER)
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


class FakeArm(StopOnExit):
    """A point end effector that moves exactly by each command; records every call.

    Attributes:
        pose: [4] current (x, y, z, yaw).
        commands: every action received.
        calls: the names of the methods called, in order.
        fail_command: raise this from ``command`` (after recording the call).
    """

    def __init__(self, spec: RobotSpec, pose: tuple[float, float, float, float] = (0.0, 0.0, 0.05, 0.0)) -> None:
        self.spec = spec
        self.cameras = [Camera.look_at("front", (0.3, 0.2, 0.4), (0.0, 0.0, 0.0), 55.0, 8, 6)]
        self.pose = np.array(pose, dtype=np.float64)
        self.gripper = 0.0
        self.commands: list[np.ndarray] = []
        self.calls: list[str] = []
        self.fail_command: Exception | None = None

    def observe(self) -> DriverObservation:
        self.calls.append("observe")
        images = np.zeros((1, 6, 8, 3), dtype=np.uint8)
        return DriverObservation(images, np.zeros(self.spec.dof), self.gripper, self.pose.copy(), float(len(self.calls)))

    def command(self, action: np.ndarray) -> None:
        self.calls.append("command")
        if self.fail_command is not None:
            raise self.fail_command
        action = np.asarray(action, dtype=np.float64)
        self.commands.append(action.copy())
        self.pose[: min(4, len(action))] += action[:4]
        if len(action) == 5:
            self.gripper = float(action[4])

    def stop(self) -> None:
        self.calls.append("stop")

    def close(self) -> None:
        self.calls.append("close")




def fake_spec(name: str = "fake") -> RobotSpec:
    """A 3-joint arm with workspace x, y in [-0.1, 0.1], z in [0.0, 0.2] (nothing is loaded from it)."""
    return RobotSpec(
        name=name,
        urdf=Path("fake.urdf"),
        ee_link="tool",
        arm_joints=("a", "b", "c"),
        home=(0.0, 0.0, 0.0),
        base_position=(0.0, 0.0, 0.0),
        workspace=Workspace(low=(-0.1, -0.1, 0.0), high=(0.1, 0.1, 0.2)),
    )

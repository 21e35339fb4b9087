"""Fixtures of the driver tests."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from hardware_fakes import FakeArm, fake_spec  # noqa: E402

from rac_core.robot.spec import RobotSpec  # noqa: E402


@pytest.fixture()
def spec() -> RobotSpec:
    """The fake arm's spec: workspace x, y in [-0.1, 0.1], z in [0.0, 0.2]."""
    return fake_spec()


@pytest.fixture()
def arm(spec: RobotSpec) -> FakeArm:
    """A fake arm at (0, 0, 0.05), yaw 0."""
    return FakeArm(spec)

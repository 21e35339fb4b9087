"""The simulated arm reaches its commanded end-effector targets, whatever joint dynamics its URDF declares."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rac_core.robot.arm import registered_spec
from rac_core.testing.tracking import tracking_errors


@pytest.mark.parametrize("kind", ["ur5", "franka"])
def test_urdf_joint_damping_and_friction_do_not_spoil_tracking(kind: str, tmp_path: Path) -> None:
    """example-robot-data declares damping up to 10 N m s/rad and friction 1 N m on some arms: the
    position-controlled model leaves them out, so such a URDF tracks exactly like one without."""
    spec, variant = registered_spec(kind)
    text = Path(spec.urdf).read_text()
    heavy = re.sub(r"<dynamics[^>]*/>", "", text)
    heavy = re.sub(r'(<joint name="([^"]+)"[^>]*type="(revolute|continuous)"[^>]*>)', r'\1<dynamics damping="10.0" friction="1.0"/>', heavy)
    assert heavy.count('damping="10.0"') >= spec.dof
    (tmp_path / "heavy.urdf").write_text(heavy)
    stock = tracking_errors(spec, variant, actions=12)
    damped = tracking_errors(replace(spec, urdf=tmp_path / "heavy.urdf"), variant, actions=12)
    assert float(np.median(damped.position_mm)) <= 2.0, damped.worst()
    np.testing.assert_allclose(damped.position_mm, stock.position_mm, atol=0.2)
    np.testing.assert_allclose(damped.yaw_rad, stock.yaw_rad, atol=0.005)

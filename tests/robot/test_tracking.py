"""The simulated arm reaches its commanded end-effector targets, whatever joint dynamics its URDF declares."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rac_core.build import registered_spec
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


def test_gripper_joints_lose_their_friction_and_keep_their_damping() -> None:
    """The Z1's jaw declares friction 1 N m, more than its servo's force at most openings, so it
    would barely close; the Panda's fingers need their damping to close without knocking the block."""
    import xml.etree.ElementTree as ET

    from rac_core.robot.urdf import mujoco_urdf

    for kind, joint in (("z1", "jointGripper"), ("franka", "panda_finger_joint1"), ("franka", "panda_finger_joint2")):
        spec, variant = registered_spec(kind)
        stock = ET.parse(spec.urdf).getroot().find(f"joint[@name='{joint}']/dynamics")
        kept = ET.fromstring(mujoco_urdf(spec, variant)).find(f"joint[@name='{joint}']/dynamics")
        assert stock is not None and kept is not None, (kind, joint)
        assert "friction" not in kept.attrib and kept.get("damping") == stock.get("damping"), (kind, joint, kept.attrib)
    spec, variant = registered_spec("z1")
    arm = ET.fromstring(mujoco_urdf(spec, variant)).find("joint[@name='joint2']")
    assert arm is not None and arm.find("dynamics") is None

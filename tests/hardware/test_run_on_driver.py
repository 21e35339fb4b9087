"""The closed loop on a driver: the simulated Franka with a tiny controller; stop on every way out."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch
from hardware_fakes import FakeArm, fake_spec, tiny_config

import rac_core
from rac_core.hardware import SafeDriver, SafetyLimits, SimulatedDriver, load_goal_image, run_on_driver
from rac_core.hardware.run import RUN_GIF, RUN_JSON
from rac_core.protocols import Goal


@pytest.fixture(scope="module")
def controller(tmp_path_factory: pytest.TempPathFactory):
    built = rac_core.build(tiny_config(tmp_path_factory.mktemp("config")))
    yield built
    built.close()


class Stops:
    """Counts ``stop()`` calls through to a real driver."""

    def __init__(self, driver: SimulatedDriver) -> None:
        self.driver, self.spec, self.cameras, self.stops = driver, driver.spec, driver.cameras, 0

    def observe(self):
        return self.driver.observe()

    def command(self, action):
        self.driver.command(action)

    def stop(self) -> None:
        self.stops += 1
        self.driver.stop()

    def close(self) -> None:
        self.driver.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
        self.close()


def test_run_moves_the_arm_and_writes_json_and_gif(controller, tmp_path: Path) -> None:
    out = tmp_path / "run"
    with SimulatedDriver("franka", instance=2) as sim:
        start = sim.observe().ee_pose
        safe = SafeDriver(sim, SafetyLimits(max_translation=0.02))
        run = run_on_driver(controller, safe, sim.goal(), steps=3, out=out)
        end = sim.observe().ee_pose
    assert run.status == "completed" and run.steps == 3 and sim.stops >= 1
    assert np.linalg.norm(end[:2] - start[:2]) > 0.005  # the arm moved
    record = json.loads((out / RUN_JSON).read_text())
    assert record["robot"] == "franka" and record["driver"] == "SafeDriver(SimulatedDriver)"
    assert record["status"] == "completed" and record["steps_requested"] == 3
    assert len(record["actions"]) == len(record["sent"]) == len(record["planning_seconds"]) == len(record["plan_costs"]) == 3
    assert len(record["ee_poses"]) == len(record["timestamps"]) == 4
    np.testing.assert_allclose(record["ee_poses"][0], start, atol=1e-6)
    np.testing.assert_allclose(record["ee_poses"][-1], end, atol=1e-6)
    assert all(max(abs(x) for x in a) <= 0.02 + 1e-9 for a in record["sent"])  # the planner's 3 cm steps, limited to 2
    assert sum(a != s for a, s in zip(record["actions"], record["sent"])) == run.clipped
    gif = iio.imread(out / RUN_GIF, index=None)
    assert gif.ndim == 4 and gif.shape[1:3] == (48 * 4, 2 * 64 * 4)


def test_stop_is_called_when_the_controller_raises_mid_run(controller, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    plan, calls = controller.plan, []

    def plan_twice(observation, goal):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("world model diverged")
        return plan(observation, goal)

    monkeypatch.setattr(controller, "plan", plan_twice)
    with Stops(SimulatedDriver("franka")) as driver:
        with pytest.raises(RuntimeError, match="world model diverged"):
            run_on_driver(controller, driver, driver.driver.goal(), steps=5, out=tmp_path)
        assert driver.stops == 1
    record = json.loads((tmp_path / RUN_JSON).read_text())
    assert record["status"] == "failed: RuntimeError: world model diverged" and len(record["sent"]) == 1


def test_a_stop_rule_ends_the_run_before_the_next_action(controller, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    asked = []

    def reached_on_the_third_look(observation, goal):
        asked.append(observation.images.shape)
        return len(asked) == 3

    monkeypatch.setattr(controller, "goal_reached", reached_on_the_third_look)
    with Stops(SimulatedDriver("franka")) as driver:
        run = run_on_driver(controller, driver, driver.driver.goal(), steps=5, out=tmp_path)
        assert driver.stops == 1
    record = json.loads((tmp_path / RUN_JSON).read_text())
    assert run.status == record["status"] == "goal reached" and len(asked) == 3
    assert len(record["actions"]) == len(record["sent"]) == 2 and len(record["ee_poses"]) == 3


def test_stop_is_called_on_ctrl_c(controller, tmp_path: Path) -> None:
    class InterruptedArm(Stops):
        def command(self, action):
            raise KeyboardInterrupt

    with InterruptedArm(SimulatedDriver("franka")) as driver:
        with pytest.raises(KeyboardInterrupt):
            run_on_driver(controller, driver, driver.driver.goal(), steps=3, out=tmp_path)
        assert driver.stops == 1
    assert json.loads((tmp_path / RUN_JSON).read_text())["status"] == "interrupted"


def test_mismatched_driver_controller_or_goal_is_refused_before_moving(controller) -> None:
    arm = FakeArm(fake_spec("so101"))
    goal = Goal(images=torch.zeros(1, 48, 64, 3, dtype=torch.uint8))
    with pytest.raises(ValueError, match="drives robot 'so101' but the controller plans for robot 'franka'"):
        run_on_driver(controller, arm, goal, steps=1)
    with SimulatedDriver("franka") as sim:
        wrong = Goal(images=torch.zeros(1, 24, 32, 3, dtype=torch.uint8))
        with pytest.raises(ValueError, match=r"goal images have shape \[1, 24, 32, 3\], expected \[V, H, W, 3\] = \[1, 48, 64, 3\]"):
            run_on_driver(controller, sim, wrong, steps=1)
        with pytest.raises(ValueError, match="steps must be a positive integer, got 0"):
            run_on_driver(controller, sim, goal, steps=0)
    assert arm.calls == []


def test_goal_images_are_read_converted_and_resized(tmp_path: Path) -> None:
    rgba = np.zeros((96, 128, 4), np.uint8)
    rgba[..., 0], rgba[..., 3] = 200, 255
    iio.imwrite(tmp_path / "goal.png", rgba)
    goal = load_goal_image(tmp_path / "goal.png", ee_pose=[0.0, 0.0, 0.02, 0.0], size=(64, 48))
    assert tuple(goal.images.shape) == (1, 48, 64, 3) and goal.images.dtype == torch.uint8
    assert int(goal.images[0, 10, 10, 0]) == 200 and int(goal.images[0, 10, 10, 1]) == 0
    assert goal.ee_pose.tolist() == pytest.approx([0.0, 0.0, 0.02, 0.0])
    iio.imwrite(tmp_path / "grey.png", np.full((48, 64), 7, np.uint8))
    two = load_goal_image([tmp_path / "grey.png", tmp_path / "grey.png"])
    assert tuple(two.images.shape) == (2, 48, 64, 3) and int(two.images.max()) == 7

    with pytest.raises(FileNotFoundError, match="none.png: no such file"):
        load_goal_image(tmp_path / "none.png")
    (tmp_path / "text.png").write_text("not an image")
    with pytest.raises(ValueError, match="text.png: cannot be read as an image"):
        load_goal_image(tmp_path / "text.png")
    with pytest.raises(ValueError, match=r"128x96 cannot be resized to the camera's 64x64"):
        load_goal_image(tmp_path / "goal.png", size=(64, 64))
    with pytest.raises(ValueError, match=r"ee_pose must be 4 finite values .* got \[0.0, nan\]"):
        load_goal_image(tmp_path / "goal.png", ee_pose=[0.0, float("nan")])
    iio.imwrite(tmp_path / "deep.png", np.zeros((48, 64), np.uint16))
    with pytest.raises(ValueError, match="uint16 pixels; save it as 8-bit RGB"):
        load_goal_image(tmp_path / "deep.png")

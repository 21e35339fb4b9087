"""``rac drive``: a controller config, a driver kind and goal images, run safely on that driver.

Order matters on hardware: everything that can be checked without the robot (config, safety limits,
goal images) is checked before the driver is made, and from the moment it exists the driver is
wrapped in a :class:`~rac_core.hardware.safety.SafeDriver`, Ctrl-C stops it, and it is stopped and
closed however the run ends.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from rac_core.hardware.registry import driver_kinds, make_driver
from rac_core.hardware.run import DriverRun, load_goal_image, run_on_driver
from rac_core.hardware.safety import SafeDriver, SafetyLimits, install_sigint_emergency_stop

__all__ = ["drive", "driver_arguments"]


def driver_arguments(
    kind: str,
    controller: Any,
    sim_robot: str | None = None,
    sim_instance: int | None = None,
    options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The keyword arguments of driver ``kind``'s factory.

    ``sim``: the controller's robot (or ``sim_robot``) seen through the controller's cameras, task
    instance ``sim_instance``; ``options`` (a driver config file's mapping) adds to or overrides
    them. Any other kind gets ``options`` alone.

    Raises:
        ValueError: ``sim_robot`` / ``sim_instance`` given for another kind.
    """
    options = dict(options or {})
    if kind != "sim":
        given = [name for name, value in (("--sim-robot", sim_robot), ("--sim-instance", sim_instance)) if value is not None]
        if given:
            raise ValueError(f"{' and '.join(given)} apply to --driver sim only, not --driver {kind}; put {kind}'s settings in --driver-config")
        return options
    arguments: dict[str, Any] = {"robot": sim_robot or controller.robot.name, "cameras": list(controller.config.cameras)}
    if sim_instance is not None:
        arguments["instance"] = sim_instance
    return {**arguments, **options}


def drive(
    config: Path,
    goals: Sequence[Path],
    steps: int,
    out: Path | None,
    kind: str = "sim",
    sim_robot: str | None = None,
    sim_instance: int | None = None,
    driver_config: Path | None = None,
    safety: Path | None = None,
) -> DriverRun:
    """Build the controller of ``config``, make driver ``kind``, and run :func:`run_on_driver`
    toward the goal images (one per camera) behind a :class:`SafeDriver` with Ctrl-C as emergency stop.

    Args:
        config: controller YAML.
        goals: goal image per controller camera, in camera order.
        steps: actions to run.
        out: folder for ``run.json`` and ``run.gif`` (None: write nothing).
        kind: driver kind (``sim`` or a ``rac.drivers`` entry point).
        sim_robot, sim_instance: the simulated robot and task instance (``sim`` only).
        driver_config: YAML mapping of keyword arguments for the driver's factory.
        safety: YAML of :class:`SafetyLimits` fields (default: the defaults).
    """
    from rac_core.build import build
    from rac_core.validation import load_model_file
    from rac_core.yaml_files import read_yaml_mapping

    kinds = driver_kinds()
    if kind not in kinds.factories:
        make_driver(kind, kinds)  # raises the one-line error listing the known kinds, before anything is built
    limits = load_model_file(SafetyLimits, safety, "safety limits") if safety else SafetyLimits()
    options = read_yaml_mapping(driver_config, "driver config") if driver_config else {}
    controller = build(config)
    try:
        if len(goals) != len(controller.cameras):
            raise ValueError(
                f"give one --goal image per controller camera ({[c.name for c in controller.cameras]}), got {len(goals)}"
            )
        camera = controller.cameras[0]
        goal = load_goal_image(list(goals), size=(camera.width, camera.height))
        arguments = driver_arguments(kind, controller, sim_robot, sim_instance, options)
        robot = make_driver(kind, kinds, **arguments)
        try:
            safe = SafeDriver(robot, limits)
        except BaseException:
            robot.close()
            raise
        with safe, install_sigint_emergency_stop(safe):
            return run_on_driver(controller, safe, goal, steps, out)
    finally:
        controller.close()

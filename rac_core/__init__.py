"""rac: robot-aware visual control.

Public entry points::

    import rac_core
    controller = rac_core.build("config.yaml")
    action = controller.act(observation, goal)
"""

from rac_core.build import BuildError, build
from rac_core.camera import Camera
from rac_core.config import CameraConfig, ConfigError, ControllerConfig, config_schema, load_config
from rac_core.control import Controller, PlanStep
from rac_core.hookspecs import hookimpl
from rac_core.protocols import (
    ActionBounds,
    Cost,
    Goal,
    Objective,
    Observation,
    Planner,
    Prediction,
    RobotModel,
    RobotRollout,
    RobotState,
    WorldModel,
)
from rac_core.registry import BuildContext, ComponentConfig, Register, UnknownKindError

__version__ = "0.1.0"

__all__ = [
    "ActionBounds",
    "BuildContext",
    "BuildError",
    "Camera",
    "CameraConfig",
    "ComponentConfig",
    "ConfigError",
    "Controller",
    "ControllerConfig",
    "Cost",
    "Goal",
    "Objective",
    "Observation",
    "PlanStep",
    "Planner",
    "Prediction",
    "Register",
    "RobotModel",
    "RobotRollout",
    "RobotState",
    "UnknownKindError",
    "WorldModel",
    "build",
    "config_schema",
    "hookimpl",
    "load_config",
]

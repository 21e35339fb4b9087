"""Controller configuration: validation in two steps and the JSON schema of installed kinds.

A config names one kind per component slot; the fields beside ``kind`` belong to that kind::

    robot: {kind: franka}
    world_model: {kind: ra, checkpoint: runs/so101/ra.pt}
    cost: {kind: ra, ee_weight: 0.0}
    planner: {kind: cem, samples: 300}
    cameras: [{name: front, eye: [0.6, 0, 0.5], target: [0, 0, 0]}]

Step one validates the top level and reads each slot's ``kind``; step two validates the slot with
that kind's registered config model. Every problem is collected and reported with its field path.

Validation catches what would otherwise fail at build or run time; the shared field types and error
helpers are in :mod:`rac_core.validation`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal, Union

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    SerializeAsAny,
    ValidationError,
    create_model,
    field_validator,
    model_validator,
)

from rac_core.camera import Camera
from rac_core.registry import CONTROLLER_COMPONENTS, ComponentConfig, Registry
from rac_core.validation import QUOTE_CHARS, ConfigError, Device, Finite, Seed, quote, unique_names, validation_problems
from rac_core.yaml_files import YAMLFileError, read_yaml_mapping

__all__ = [
    "CameraConfig",
    "ActionSpaceConfig",
    "ControllerConfig",
    "StopConfig",
    "ConfigError",
    "load_config",
    "config_schema",
    "validate_component",
    "MAX_IMAGE_SIZE",
    "CameraList",
]

ConfigSource = Union["ControllerConfig", dict[str, Any], str, Path]

MAX_IMAGE_SIZE = 4096
"""Largest image width or height in pixels (the paper's images are 64 x 48)."""
MAX_NAME_CHARS = 64
"""Longest camera name (it names views in files and messages)."""
MIN_EYE_TARGET = 1e-3
"""Closest a look-at camera's eye may be to its target, metres: nearer, the direction is undefined."""

class CameraConfig(BaseModel):
    """One view: a calibrated camera file, or a look-at placement with a vertical field of view.

    Validation loads ``file`` (a missing or invalid camera file fails here, naming the field), and
    checks that a look-at camera can be built: finite ``eye`` and ``target`` at least 1 mm apart, not
    looking straight up or down.

    Attributes:
        name: view name, 1 to 64 characters.
        width, height: image size in pixels (64 x 48 as in the paper), at most 4096.
        file: camera JSON file (e.g. written by ``rac calibrate``); overrides eye/target/fovy_deg.
        eye, target: camera position and the point it looks at, world frame, metres.
        fovy_deg: vertical field of view in degrees.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field("front", min_length=1, max_length=MAX_NAME_CHARS)
    width: int = Field(64, gt=0, le=MAX_IMAGE_SIZE, description=f"image width in pixels, 1 to {MAX_IMAGE_SIZE}")
    height: int = Field(48, gt=0, le=MAX_IMAGE_SIZE, description=f"image height in pixels, 1 to {MAX_IMAGE_SIZE}")
    file: Path | None = None
    eye: tuple[Finite, Finite, Finite] | None = (0.75, 0.0, 0.55)
    target: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)
    fovy_deg: float = Field(45.0, gt=0, lt=180)

    @field_validator("file")
    @classmethod
    def _loadable(cls, file: Path | None) -> Path | None:
        if file is not None:
            Camera.load(file)  # a CameraFileError (a ValueError) names the file and what is wrong in it
        return file

    @model_validator(mode="after")
    def _placeable(self) -> "CameraConfig":
        if self.file is not None:
            return self
        if self.eye is None:
            raise ValueError(f"camera {self.name!r}: give either 'file' or 'eye'")
        distance = math.dist(self.eye, self.target)
        if distance < MIN_EYE_TARGET:
            raise ValueError(
                f"camera {self.name!r}: eye {self.eye} and target {self.target} are {distance:.2g} m apart; "
                f"they must be at least {MIN_EYE_TARGET * 1000:g} mm apart"
            )
        self.to_camera()  # what look_at refuses (e.g. looking straight down) is refused here
        return self

    def to_camera(self) -> Camera:
        """The :class:`Camera` this config describes (loads ``file`` when given)."""
        if self.file is not None:
            return Camera.load(self.file).with_resolution(self.width, self.height)
        if self.eye is None:
            raise ValueError(f"camera {self.name!r}: give either 'file' or 'eye'")
        return Camera.look_at(self.name, self.eye, self.target, self.fovy_deg, self.width, self.height)


CameraList = Annotated[list[CameraConfig], Field(min_length=1), AfterValidator(unique_names)]
"""At least one view; names unique."""


class ActionSpaceConfig(BaseModel):
    """Bounds of one action: (dx, dy) for pushing or (dx, dy, dz, dyaw, gripper).

    Attributes:
        low, high: per-dimension bounds, metres / radians / gripper in [0, 1]. A dimension with
            ``low == high`` is held at that value (e.g. yaw 0 and gripper closed while pushing with
            height changes).
        binary_gripper: the gripper command (5-D actions) is open (0) or closed (1): planned values
            are rounded at 0.5 before the rollout and before execution. A continuous command half
            closes the fingers, which grasps nothing and never occurs in grasping data.
        gripper_at_deadline: the gripper command (5-D actions) may change only on the last action
            before the goal is due (the plan's horizon, or a task goal's deadline); every earlier
            action keeps the current command, and a last action that changes it does not move
            the hand. So the hand closes where a pick goal put it, instead of closing on the way
            down or sweeping the block away, which the world term cannot see under the hand.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    low: tuple[Finite, ...] = (-0.05, -0.05)
    high: tuple[Finite, ...] = (0.05, 0.05)
    binary_gripper: bool = False
    gripper_at_deadline: bool = False

    @model_validator(mode="after")
    def _check(self) -> "ActionSpaceConfig":
        if len(self.low) != len(self.high):
            raise ValueError(f"low has {len(self.low)} values but high has {len(self.high)}")
        if len(self.low) not in (2, 5):
            raise ValueError(f"actions have 2 (dx, dy) or 5 (dx, dy, dz, dyaw, gripper) dimensions, got {len(self.low)}")
        bad = [i for i, (lo, hi) in enumerate(zip(self.low, self.high)) if not lo <= hi]
        if bad:
            raise ValueError(f"low must not exceed high, but does on dimension(s) {bad}: low={self.low} high={self.high}")
        for name in ("binary_gripper", "gripper_at_deadline"):
            if getattr(self, name) and len(self.low) != 5:
                raise ValueError(f"{name} needs 5-D actions (dx, dy, dz, dyaw, gripper), got {len(self.low)}-D")
        return self

    @property
    def dim(self) -> int:
        return len(self.low)


class StopConfig(BaseModel):
    """When the controller ends an episode before its last action (:mod:`rac_core.control.stopping`).

    Attributes:
        ratio: stop once the observed world error, robot pixels filled from the world memory, is at
            most this fraction of the largest one observed for the current goal in the episode.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    ratio: float = Field(gt=0.0, lt=1.0)


class ControllerConfig(BaseModel):
    """A whole visual MPC controller. Build it with :func:`rac_core.build`.

    Attributes:
        robot, world_model, cost, planner: one kind each, with that kind's fields.
        cameras: the views, in order (at least one, names unique).
        action: action-space bounds the planner searches within.
        device: torch device, e.g. ``cpu`` or ``cuda:0`` (the syntax is checked, not that it exists).
        seed: random seed of planning, 0 to 2**32 - 1.
        stop: end an episode once the camera sees the goal reached (None: run every action).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    robot: SerializeAsAny[ComponentConfig]
    world_model: SerializeAsAny[ComponentConfig]
    cost: SerializeAsAny[ComponentConfig]
    planner: SerializeAsAny[ComponentConfig]
    cameras: CameraList = Field(default_factory=lambda: [CameraConfig()])
    action: ActionSpaceConfig = Field(default_factory=ActionSpaceConfig)
    device: Device = "cpu"
    seed: Seed = 0
    stop: StopConfig | None = None

    def recorded(self) -> dict[str, Any]:
        """The config as JSON data for run records; ``stop`` only when set, so that runs recorded
        before it existed still resume."""
        data = self.model_dump(mode="json")
        if data.get("stop") is None:
            data.pop("stop", None)
        return data


def _read(source: ConfigSource) -> tuple[dict[str, Any], str]:
    if isinstance(source, (str, Path)):
        path = Path(source)
        try:
            return read_yaml_mapping(path, "config file"), str(path)
        except FileNotFoundError as exc:
            raise ConfigError([("", str(exc))], str(path)) from None
        except YAMLFileError as exc:
            raise ConfigError([("", exc.problem)], str(path)) from None
    if isinstance(source, dict):
        return source, "<dict>"
    raise TypeError(f"config must be a dict, a YAML path or a ControllerConfig, got {type(source).__name__}")


def validate_component(
    component: str, raw: Any, registry: Registry, prefix: str | None = None
) -> tuple[ComponentConfig | None, list[tuple[str, str]]]:
    """Validate one component section (``{kind: ..., <fields>}``, or the bare kind) with its kind's model.

    Args:
        component: ``robot``, ``world_model``, ``cost`` or ``planner``.
        raw: the section, ``None`` when it is missing.
        registry: the installed kinds.
        prefix: the section's path in messages (default: ``component``).

    Returns:
        The validated section (None when invalid) and its problems; an unknown or missing kind lists
        the installed kinds.
    """
    prefix = component if prefix is None else prefix
    label = component.replace("_", " ")
    if raw is None:
        installed = registry.names(component)
        hint = f"installed {label} kinds: {', '.join(installed)}" if installed else f"no {label} kinds are installed"
        return None, [(prefix, f"missing section; give {{kind: ...}} ({hint})")]
    if isinstance(raw, str):  # shorthand: `planner: cem`
        raw = {"kind": raw}
    if not isinstance(raw, dict) or "kind" not in raw:
        return None, [(f"{prefix}.kind", f"field required ({label} section must name its kind)")]
    kind = raw["kind"]
    if not isinstance(kind, str) or kind not in registry.names(component):
        name = kind if isinstance(kind, str) and len(kind) <= QUOTE_CHARS else quote(kind)
        return None, [(f"{prefix}.kind", registry.describe_unknown(component, name))]
    model = registry.get(component, kind).config_model
    try:
        return model.model_validate(raw, context={"registry": registry}), []
    except ValidationError as exc:
        return None, validation_problems(exc, prefix)


def load_config(source: ConfigSource, registry: Registry | None = None) -> ControllerConfig:
    """Validate a config from a dict, a YAML file path or an existing :class:`ControllerConfig`.

    Raises:
        ConfigError: listing every problem with its field path; an unknown kind lists the installed kinds.
    """
    if isinstance(source, ControllerConfig):
        return source
    if registry is None:
        from rac_core.plugins import get_registry

        registry = get_registry()
    data, origin = _read(source)
    problems: list[tuple[str, str]] = []
    sections: dict[str, Any] = {}
    for component in CONTROLLER_COMPONENTS:
        section, found = validate_component(component, data.get(component), registry)
        problems.extend(found)
        if section is not None:
            sections[component] = section
    rest = {k: v for k, v in data.items() if k not in CONTROLLER_COMPONENTS}
    try:
        # Placeholders stand in for the component sections so the rest is validated in the same pass.
        placeholders = {c: ComponentConfig(kind="?") for c in CONTROLLER_COMPONENTS}
        top = ControllerConfig.model_validate({**placeholders, **rest})
    except ValidationError as exc:
        problems.extend(validation_problems(exc))
        top = None
    if problems or top is None:
        raise ConfigError(problems, origin)
    return top.model_copy(update=sections)


def config_schema(registry: Registry | None = None) -> dict[str, Any]:
    """JSON schema of the whole controller config, with every installed kind of every component."""
    if registry is None:
        from rac_core.plugins import get_registry

        registry = get_registry()
    fields: dict[str, Any] = {}
    for component in CONTROLLER_COMPONENTS:
        variants = [
            create_model(
                f"{component}__{r.name}",
                __base__=r.config_model,
                __doc__=r.description or r.config_model.__doc__,
                kind=(Literal[r.name], r.name),  # type: ignore[valid-type]
            )
            for r in registry
            if r.component == component
        ]
        if not variants:
            fields[component] = (ComponentConfig, ...)
        elif len(variants) == 1:
            fields[component] = (variants[0], ...)
        else:
            fields[component] = (Annotated[Union[tuple(variants)], Field(discriminator="kind")], ...)
    others = {n: (f.annotation, f) for n, f in ControllerConfig.model_fields.items() if n not in CONTROLLER_COMPONENTS}
    model = create_model("ControllerConfig", __doc__=ControllerConfig.__doc__, **fields, **others)  # type: ignore[call-overload]
    return model.model_json_schema()

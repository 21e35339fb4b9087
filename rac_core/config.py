"""Controller configuration: validation in two steps and the JSON schema of installed kinds.

A config names one kind per component slot; the fields beside ``kind`` belong to that kind::

    robot: {kind: franka}
    world_model: {kind: ra, checkpoint: runs/so101/ra.pt}
    cost: {kind: ra, ee_weight: 0.0}
    planner: {kind: cem, samples: 300}
    cameras: [{name: front, eye: [0.6, 0, 0.5], target: [0, 0, 0]}]

Step one validates the top level and reads each slot's ``kind``; step two validates the slot with
that kind's registered config model. Every problem is collected and reported with its field path.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Union

import yaml
from pydantic import BaseModel, ConfigDict, Field, SerializeAsAny, ValidationError, create_model, model_validator

from rac_core.camera import Camera
from rac_core.registry import COMPONENTS, ComponentConfig, Registry

__all__ = ["CameraConfig", "ActionSpaceConfig", "ControllerConfig", "ConfigError", "load_config", "config_schema"]

ConfigSource = Union["ControllerConfig", dict[str, Any], str, Path]


class ConfigError(ValueError):
    """A config is invalid. ``problems`` holds one ``(path, message)`` per problem.

    Args:
        problems: ``(field path, message)`` pairs, e.g. ``("cost.ee_weight", "Input should be a valid number (got 'x')")``.
        source: the file (or ``<dict>``) the config came from.
    """

    def __init__(self, problems: list[tuple[str, str]], source: str = "<dict>") -> None:
        self.problems = problems
        self.source = source
        lines = [f"{path}: {message}" if path else message for path, message in problems]
        head = f"invalid config {source}" + (f" ({len(lines)} problems)" if len(lines) > 1 else "")
        super().__init__(head + ":\n  " + "\n  ".join(lines))


class CameraConfig(BaseModel):
    """One view: a calibrated camera file, or a look-at placement with a vertical field of view.

    Attributes:
        name: view name.
        width, height: image size in pixels (64 x 48 as in the paper).
        file: camera JSON file (e.g. written by ``rac calibrate``); overrides eye/target/fovy_deg.
        eye, target: camera position and the point it looks at, world frame, metres.
        fovy_deg: vertical field of view in degrees.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = "front"
    width: int = Field(64, gt=0)
    height: int = Field(48, gt=0)
    file: Path | None = None
    eye: tuple[float, float, float] | None = (0.75, 0.0, 0.55)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fovy_deg: float = Field(45.0, gt=0, lt=180)

    def to_camera(self) -> Camera:
        """The :class:`Camera` this config describes (loads ``file`` when given)."""
        if self.file is not None:
            return Camera.load(self.file).with_resolution(self.width, self.height)
        if self.eye is None:
            raise ValueError(f"camera {self.name!r}: give either 'file' or 'eye'")
        return Camera.look_at(self.name, self.eye, self.target, self.fovy_deg, self.width, self.height)


class ActionSpaceConfig(BaseModel):
    """Bounds of one action: (dx, dy) for pushing or (dx, dy, dz, dyaw, gripper).

    Attributes:
        low, high: per-dimension bounds, metres / radians / gripper in [0, 1]. A dimension with
            ``low == high`` is held at that value (e.g. yaw 0 and gripper closed while pushing with
            height changes).
        binary_gripper: the gripper command (5-D actions) is open (0) or closed (1): planned values
            are rounded at 0.5 before the rollout and before execution. A continuous command half
            closes the fingers, which grasps nothing and never occurs in grasping data.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    low: tuple[float, ...] = (-0.05, -0.05)
    high: tuple[float, ...] = (0.05, 0.05)
    binary_gripper: bool = False

    @model_validator(mode="after")
    def _check(self) -> "ActionSpaceConfig":
        if len(self.low) != len(self.high):
            raise ValueError(f"low has {len(self.low)} values but high has {len(self.high)}")
        if len(self.low) not in (2, 5):
            raise ValueError(f"actions have 2 (dx, dy) or 5 (dx, dy, dz, dyaw, gripper) dimensions, got {len(self.low)}")
        bad = [i for i, (lo, hi) in enumerate(zip(self.low, self.high)) if not lo <= hi]
        if bad:
            raise ValueError(f"low must not exceed high, but does on dimension(s) {bad}: low={self.low} high={self.high}")
        if self.binary_gripper and len(self.low) != 5:
            raise ValueError(f"binary_gripper needs 5-D actions (dx, dy, dz, dyaw, gripper), got {len(self.low)}-D")
        return self

    @property
    def dim(self) -> int:
        return len(self.low)


class ControllerConfig(BaseModel):
    """A whole visual MPC controller. Build it with :func:`rac_core.build`.

    Attributes:
        robot, world_model, cost, planner: one kind each, with that kind's fields.
        cameras: the views, in order (at least one).
        action: action-space bounds the planner searches within.
        device: torch device, e.g. ``cpu`` or ``cuda:0``.
        seed: random seed of planning.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    robot: SerializeAsAny[ComponentConfig]
    world_model: SerializeAsAny[ComponentConfig]
    cost: SerializeAsAny[ComponentConfig]
    planner: SerializeAsAny[ComponentConfig]
    cameras: list[CameraConfig] = Field(default_factory=lambda: [CameraConfig()], min_length=1)
    action: ActionSpaceConfig = Field(default_factory=ActionSpaceConfig)
    device: str = "cpu"
    seed: int = 0


def _read(source: ConfigSource) -> tuple[dict[str, Any], str]:
    if isinstance(source, (str, Path)):
        path = Path(source)
        if not path.is_file():
            raise ConfigError([("", f"config file not found: {path}")], str(path))
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
            problem = getattr(exc, "problem", None) or str(exc)
            raise ConfigError([("", f"not valid YAML{where}: {problem}")], str(path)) from None
        if not isinstance(data, dict):
            raise ConfigError([("", f"expected a mapping at the top level, got {type(data).__name__}")], str(path))
        return data, str(path)
    if isinstance(source, dict):
        return source, "<dict>"
    raise TypeError(f"config must be a dict, a YAML path or a ControllerConfig, got {type(source).__name__}")


def _problems(error: ValidationError, prefix: str) -> list[tuple[str, str]]:
    out = []
    for e in error.errors():
        path = ".".join(str(p) for p in (prefix, *e["loc"]) if p != "")
        message = e["msg"]
        if e["type"] != "missing" and "input" in e and not isinstance(e["input"], dict):
            message += f" (got {e['input']!r})"
        out.append((path, message))
    return out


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
    for component in COMPONENTS:
        raw = data.get(component)
        label = component.replace("_", " ")
        if raw is None:
            installed = registry.names(component)
            hint = f"installed {label} kinds: {', '.join(installed)}" if installed else f"no {label} kinds are installed"
            problems.append((component, f"missing section; give {{kind: ...}} ({hint})"))
            continue
        if isinstance(raw, str):  # shorthand: `planner: cem`
            raw = {"kind": raw}
        if not isinstance(raw, dict) or "kind" not in raw:
            problems.append((f"{component}.kind", f"field required ({label} section must name its kind)"))
            continue
        if raw["kind"] not in registry.names(component):
            problems.append((f"{component}.kind", registry.describe_unknown(component, str(raw["kind"]))))
            continue
        model = registry.get(component, raw["kind"]).config_model
        try:
            sections[component] = model.model_validate(raw, context={"registry": registry})
        except ValidationError as exc:
            problems.extend(_problems(exc, component))
    rest = {k: v for k, v in data.items() if k not in COMPONENTS}
    try:
        # Placeholders stand in for the component sections so the rest is validated in the same pass.
        placeholders = {c: ComponentConfig(kind="?") for c in COMPONENTS}
        top = ControllerConfig.model_validate({**placeholders, **rest})
    except ValidationError as exc:
        problems.extend(_problems(exc, ""))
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
    for component in COMPONENTS:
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
    others = {n: (f.annotation, f) for n, f in ControllerConfig.model_fields.items() if n not in COMPONENTS}
    model = create_model("ControllerConfig", __doc__=ControllerConfig.__doc__, **fields, **others)  # type: ignore[call-overload]
    return model.model_json_schema()

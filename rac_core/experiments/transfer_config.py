"""The transfer experiment's configuration: every section, validated against the installed kinds.

:class:`TransferConfig` is what ``rac experiment transfer --config`` reads (docs/experiments.md);
:mod:`rac_core.experiments.transfer` runs it.

Why one module: the sections are validated against each other (controllers name trained models,
robots must be targets), so they live beside the TransferConfig that checks them.
"""

from __future__ import annotations

import re
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from rac_core.config import StopConfig, validate_component
from rac_core.registry import Registry
from rac_core.training.trainer import MAX_BATCH_SIZE, MAX_STEPS, TrainConfig
from rac_core.validation import Device, Finite, PositiveFinite, Seed, quote, validation_problems
from rac_core.world_models.svg import KINDS as TRAINABLE

__all__ = [
    "CollectSettings",
    "TrainSettings",
    "ControllerChoice",
    "ControlSettings",
    "VariantColumn",
    "FinetuneSettings",
    "PickPlaceSettings",
    "TransferConfig",
    "MODEL_LABELS",
    "ROBOT_AWARE_FIELDS",
    "COST_LABELS",
]

ROBOT_AWARE_FIELDS = ("inpaint_hidden", "mask_margin", "occluder_probability")
"""Training fields that only a robot-aware kind reads (the others ignore them)."""
MODEL_LABELS = {"ra": "RA", "vf": "VF", "vf_state": "VF+State", "simulator": "Simulator", "cyclegan": "CycleGAN"}
COST_LABELS = {"ra": "RA", "pixel": "Pixel"}
# Bounds far above any real run, below what would exhaust memory or disk.
MAX_EPISODES = 100_000  # collected episodes per robot
MAX_CONTROL_EPISODES = 10_000
MAX_LENGTH = 1000  # frames per collected episode
MAX_ACTIONS = 100  # actions per control episode
MAX_WORKERS = 256
MAX_SAMPLES = 100  # sampled futures per prediction


class _Settings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CollectSettings(_Settings):
    """Random-policy data.

    Attributes:
        episodes: training episodes per robot, at most 100 000.
        eval_episodes: held-out episodes per evaluated robot (never trained on), at most 10 000.
        length: frames per episode, 7 to 1000.
        workers: collection processes, at most 256.
    """

    episodes: int = Field(600, ge=1, le=MAX_EPISODES)
    eval_episodes: int = Field(20, ge=1, le=MAX_CONTROL_EPISODES)
    length: int = Field(30, ge=7, le=MAX_LENGTH)
    workers: int = Field(2, ge=1, le=MAX_WORKERS)


class TrainSettings(_Settings):
    """World-model training (see :class:`rac_core.training.TrainConfig` for every field).

    The defaults fit a 2-core CPU: the ``cpu`` preset, a higher learning rate than the paper's
    3e-4 and a scheduled-sampling constant in the hundreds so multi-step training starts within
    a few thousand steps (the paper's k = 4000 suits its 150k-step runs). Occluder augmentation
    (:mod:`rac_core.training.augment`) is off: it raised the zero-shot Franka world PSNR of a
    3000-step SO-101 RA model by 0.55 dB but lowered its Franka push success (2/6 against 5/6).

    Attributes:
        preset: ``cpu`` or ``paper``.
        steps: optimizer steps per model, at most 10 000 000.
        batch_size: samples per step, at most 4096.
        lr: Adam learning rate (finite, positive).
        schedule_k: scheduled-sampling constant (finite, positive).
        occluder_probability: share of sequences with random occluders added to the robot masks
            (``ra`` only; 0 trains as in the paper).
        device: ``cpu`` or ``cuda`` (any torch device string).
        extra: any further :class:`~rac_core.training.TrainConfig` fields, validated as such, e.g.
            ``{seed: 1}`` (a second training seed on the same data) or ``{inpaint_hidden: true}``.
            The robot-aware options (:data:`ROBOT_AWARE_FIELDS`) reach the ``ra`` models only, so the
            baselines' stages are reused.
    """

    preset: Literal["cpu", "paper"] = "cpu"
    steps: int = Field(3000, ge=1, le=MAX_STEPS)
    batch_size: int = Field(16, ge=1, le=MAX_BATCH_SIZE)
    lr: PositiveFinite = 1e-3
    schedule_k: PositiveFinite = 300.0
    occluder_probability: float = Field(0.0, ge=0.0, le=1.0)
    device: Device = "cpu"
    extra: dict[str, Any] = Field(default_factory=dict)

    @field_validator("extra")
    @classmethod
    def _training_fields(cls, extra: dict[str, Any]) -> dict[str, Any]:
        try:
            TrainConfig.model_validate(extra)  # the other fields at their defaults: each extra field checked
        except ValidationError as exc:
            raise ValueError("; ".join(f"{path}: {message}" for path, message in validation_problems(exc))) from None
        return extra


class ControllerChoice(_Settings):
    """One controller: a world model trained on the source robot(s) and a planning cost.

    Attributes:
        world_model: ``ra``, ``vf``, ``vf_state`` (trained here), ``simulator`` (ground truth) or
            ``cyclegan`` (the source VF+State model on the target's images translated into the source
            robot's look; needs the ``cyclegan`` section).
        cost: cost kind, ``ra`` (world pixels only) or ``pixel``.
        cost_options: further fields of that cost's config, e.g. ``{hidden: last_seen, never_seen:
            inpaint}`` for ``ra``; they show in the label, so two controllers may differ in them alone.
        pretraining: plan with the model trained on this ``mixes`` entry instead of the source
            robots (Table 3's multi-robot pretraining), e.g. ``[so101, ur5]``.
        finetuned: plan with the source model fine-tuned on the controlled robot (``finetune``).
        robots: the section's robots this controller runs on (default: all of them), e.g. only
            ``[franka]`` for a baseline that needs no source-robot sanity row.
    """

    world_model: str
    cost: str
    cost_options: dict[str, Any] = Field(default_factory=dict)
    pretraining: list[str] | None = None
    finetuned: bool = False
    robots: list[str] | None = Field(None, min_length=1)

    @field_validator("cost_options")
    @classmethod
    def _no_kind(cls, options: dict[str, Any]) -> dict[str, Any]:
        if "kind" in options:
            raise ValueError("the cost's kind is the controller's cost field, not a cost option")
        return options

    def runs_on(self, robot: str) -> bool:
        """Whether this controller runs on ``robot``, one of its section's robots."""
        return self.robots is None or robot in self.robots

    @property
    def label(self) -> str:
        """``<model>/<cost>``, e.g. ``RA/RA``; pretrained and fine-tuned models add their training."""
        model = MODEL_LABELS.get(self.world_model, self.world_model)
        if self.pretraining:
            model += f" ({'+'.join(self.pretraining)})"
        if self.finetuned:
            model += " (fine-tuned)"
        options = ", ".join(f"{name}: {value}" for name, value in self.cost_options.items())
        return f"{model}/{COST_LABELS.get(self.cost, self.cost)}" + (f" ({options})" if options else "")

    @property
    def cost_section(self) -> dict[str, Any]:
        """The cost's config section: ``{kind: cost, **cost_options}``."""
        return {**self.cost_options, "kind": self.cost}

    @property
    def stage_cost(self) -> str:
        """The cost part of the control stage's name, e.g. ``pixel``, ``ra+hidden=last_seen``."""
        options = "".join(f"+{name}={value}" for name, value in self.cost_options.items())
        return self.cost + re.sub(r"[^A-Za-z0-9_.=+-]", "_", options)

    @property
    def stage_model(self) -> str:
        """The world-model part of the control stage's name, e.g. ``ra``, ``ra@so101+ur5``, ``ra+ft``."""
        return self.world_model + (f"@{'+'.join(self.pretraining)}" if self.pretraining else "") + ("+ft" if self.finetuned else "")


def _default_controllers() -> list[ControllerChoice]:
    return [ControllerChoice(world_model="ra", cost="ra"), ControllerChoice(world_model="vf_state", cost="pixel")]


def _default_planner() -> dict[str, Any]:
    # The paper's zero-shot Franka budget: 100 sequences of 5 actions, top 10, 3 iterations.
    return {"kind": "cem", "samples": 100, "elites": 10, "iterations": 3, "horizon": 5}


def _default_pick_place_planner() -> dict[str, Any]:
    # The same budget; the elites' mean is a candidate too (iCEM's keep_best): a grasp needs the
    # hand within 5 mm of the block, which the best of 100 samples misses on some instances.
    return {**_default_planner(), "keep_best": True}


class ControlSettings(_Settings):
    """Zero-shot control on the target robots.

    Attributes:
        task: a registered task kind with 2-D (dx, dy) actions (one that declares ``action_dim = 2``,
            :class:`rac_core.sim.tasks.TaskActions`): ``push``, ``push_other_agent``, a plugin's; or
            its config fields with ``kind`` (e.g. ``{kind: push_other_agent, exclusion_mask: false}``),
            ``steps`` excepted (``steps`` below sets it). Pick-and-place has its own section.
        paper: the paper's figure per controller label (e.g. ``{RA/RA: 5/5}``), shown beside the
            measured one in the report.
        episodes: episodes per controller and robot (instances ``instance_seed``,
            ``instance_seed + 1``, ...), at most 10 000.
        instance_seed: the first task instance (default: the experiment's ``seed``). Data, training
            and planning keep the experiment's seed, so a table can be reported on instances that no
            tuning run looked at while every finished model is reused.
        steps: actions per episode (the paper's push: 10), at most 100.
        controllers: the controllers compared.
        planner: planner config (any installed planner kind and its fields).
        action_low, action_high: bounds of one (dx, dy) action, metres (finite, low <= high).
        gifs: write a GIF per episode.
        robots: the targets controlled (default: every target).
        stop: every controller ends an episode once its camera sees the goal reached
            (:class:`rac_core.config.StopConfig`); None runs every action (the paper's protocol).
            The default ratio was chosen on the tuning instances 100-119 of the Franka and the UR5
            (benchmarks/RESULTS.md, "Stopping at the goal").
    """

    task: str | dict[str, Any] = "push"
    episodes: int = Field(20, ge=1, le=MAX_CONTROL_EPISODES)
    instance_seed: Seed | None = None
    steps: int = Field(10, ge=1, le=MAX_ACTIONS)
    controllers: list[ControllerChoice] = Field(default_factory=_default_controllers, min_length=1)
    planner: dict[str, Any] = Field(default_factory=_default_planner)
    action_low: tuple[Finite, Finite] = (-0.03, -0.03)
    action_high: tuple[Finite, Finite] = (0.03, 0.03)
    gifs: bool = True
    robots: list[str] | None = None
    paper: dict[str, str] = Field(default_factory=dict)
    stop: StopConfig | None = Field(default_factory=lambda: StopConfig(ratio=0.65))

    @field_validator("task")
    @classmethod
    def _task_section(cls, task: str | dict[str, Any]) -> str | dict[str, Any]:
        if isinstance(task, dict) and "steps" in task:
            raise ValueError("give the task's actions per episode as control.steps, not as a task field")
        return task  # its kind and fields are checked against the installed tasks with the other kinds

    @model_validator(mode="after")
    def _bounds(self) -> "ControlSettings":
        _check_bounds(self.action_low, self.action_high)
        return self

    @model_validator(mode="after")
    def _paper_names_controllers(self) -> "ControlSettings":
        labels = [c.label for c in self.controllers]
        unknown = sorted(set(self.paper) - set(labels))
        if unknown:
            raise ValueError(f"paper gives figures for {unknown}, which are not among the controllers {labels}")
        return self

    @property
    def task_name(self) -> str:
        """The task's kind name."""
        return self.task if isinstance(self.task, str) else str(self.task.get("kind"))

    @property
    def task_fields(self) -> dict[str, Any]:
        """The task's section with ``kind`` and the episode length (``rac_core.build.build_task`` input)."""
        fields = {"kind": self.task} if isinstance(self.task, str) else dict(self.task)
        return {**fields, "steps": self.steps}


class PickPlaceSettings(_Settings):
    """Zero-shot pick-and-place (Table 2's pick-and-place column) with one and two views (the
    appendix's multi-view table).

    Its world models are trained on source-robot grasping episodes
    (:class:`~rac_core.sim.pick_place_data.PickPlaceEpisodes`) with 5-D actions (dx, dy, dz, dyaw,
    gripper), seen from the main and, when ``views`` asks for two, the side camera. A world model
    folds the views into its batch, so one model trained on both views' sequences serves the
    1-view and the 2-view controllers: the table isolates what the second view adds at planning
    time. The task is :class:`~rac_core.sim.tasks.PickPlaceTask` with its defaults: three goals
    (pick, lift, place), 5 actions each, success within 2.5 cm of the place goal.

    Attributes:
        episodes: grasping training episodes per source robot.
        length: frames per training episode.
        control_episodes: episodes per controller, robot and view count (instances ``instance_seed``,
            ``instance_seed + 1``, ...).
        instance_seed: the first task instance (default: the experiment's ``seed``), as in
            :class:`ControlSettings`.
        views: the view counts compared: 1 (main view) and/or 2 (main + side view).
        controllers: the controllers compared.
        ee_weight: lambda of the ``ra`` cost's end-effector term, sized so that it and the image
            term weigh about the same, as in the paper (measured: the image term spreads 0.02-0.12
            times as much as the end-effector distance in metres; docs/experiments.md). The
            ``pixel`` cost has no such term.
        yaw_weight, gripper_weight: the ``ra`` cost's yaw and gripper terms (metres per radian,
            metres per wrong gripper command; see :class:`rac_cost_ra.RobotAwareCostConfig`): the
            fingers turned to the block's faces, each goal's gripper command met.
        view_cost: the cost of the 2-view rows: a cost kind that scores an ``inner`` cost per
            camera, given here without ``inner`` (the controller's cost goes there), e.g.
            ``{kind: multiview, reduce: sum}``.
        planner: planner config.
        action_low, action_high: bounds of one (dx, dy, dz, dyaw, gripper) action.
        binary_gripper: round the planned gripper command to open / closed, as in the grasping
            data (see :class:`rac_core.config.ActionSpaceConfig`).
        gripper_at_deadline: the gripper changes only on a goal's last action, with the hand
            still (see :class:`rac_core.config.ActionSpaceConfig`); for every controller alike.
        robots: the robots controlled (default: every target); a source robot gives the paper's
            sanity row (the models on the robot they were trained on).
        gifs: write a GIF per episode.
    """

    episodes: int = Field(300, ge=1, le=MAX_EPISODES)
    length: int = Field(30, ge=7, le=MAX_LENGTH)
    control_episodes: int = Field(10, ge=1, le=MAX_CONTROL_EPISODES)
    instance_seed: Seed | None = None
    views: list[int] = Field(default_factory=lambda: [1, 2], min_length=1)
    controllers: list[ControllerChoice] = Field(default_factory=_default_controllers, min_length=1)
    ee_weight: float = Field(0.05, ge=0.0, allow_inf_nan=False)
    yaw_weight: float = Field(0.05, ge=0.0, allow_inf_nan=False)
    gripper_weight: float = Field(0.1, ge=0.0, allow_inf_nan=False)
    view_cost: dict[str, Any] = Field(default_factory=lambda: {"kind": "multiview"})
    planner: dict[str, Any] = Field(default_factory=_default_pick_place_planner)
    action_low: tuple[Finite, Finite, Finite, Finite, Finite] = (-0.03, -0.03, -0.03, -0.4, 0.0)
    action_high: tuple[Finite, Finite, Finite, Finite, Finite] = (0.03, 0.03, 0.03, 0.4, 1.0)
    binary_gripper: bool = True
    gripper_at_deadline: bool = True
    robots: list[str] | None = None
    gifs: bool = True

    @field_validator("views")
    @classmethod
    def _one_or_two(cls, views: list[int]) -> list[int]:
        if not set(views) <= {1, 2}:
            raise ValueError(f"views are 1 (main camera) or 2 (main + side camera), got {quote(views)}")
        return sorted(set(views))

    @field_validator("view_cost")
    @classmethod
    def _no_inner(cls, view_cost: dict[str, Any]) -> dict[str, Any]:
        if not isinstance(view_cost.get("kind"), str):
            raise ValueError(f"view_cost needs a cost kind, e.g. {{kind: multiview}}; got {quote(view_cost)}")
        if "inner" in view_cost:
            raise ValueError("view_cost takes no inner cost: each controller's cost is scored per view")
        return view_cost

    @model_validator(mode="after")
    def _bounds(self) -> "PickPlaceSettings":
        _check_bounds(self.action_low, self.action_high)
        return self

    @property
    def kinds(self) -> list[str]:
        """The 5-D world-model kinds the controllers need trained (the CycleGAN baseline plans with VF+State's)."""
        trained = ("vf_state" if c.world_model == "cyclegan" else c.world_model for c in self.controllers if c.world_model != "simulator")
        return list(dict.fromkeys(trained))


class VariantColumn(_Settings):
    """An extra evaluation dataset: a robot with a colour or link-length change.

    Attributes:
        name: column name, e.g. ``so101-colour``.
        robot: robot kind.
        variant: variant fields (``colour``, ``link_scale``, see :class:`rac_core.robot.arm.VariantConfig`).
    """

    name: str = Field(pattern=r"^[A-Za-z0-9_.+-]+$")
    robot: str
    variant: dict[str, Any]


class FinetuneSettings(_Settings):
    """Few-shot transfer: fine-tune each source model on a few target-robot episodes.

    Attributes:
        episodes: target-robot training episodes, at most 100 000.
        steps: fine-tuning steps (lr 1e-4, batch 10 as in the paper), at most 10 000 000.
        robots: the targets fine-tuned on (default: every target).
    """

    episodes: int = Field(200, ge=1, le=MAX_EPISODES)
    steps: int = Field(1000, ge=1, le=MAX_STEPS)
    robots: list[str] | None = None


class CycleGANSettings(_Settings):
    """The CycleGAN baseline (Table 2): per target, a translator from the target robot's images to
    the source robot's look, trained on target-robot episodes and the source training data.

    Attributes:
        episodes: target-robot episodes the translator sees (the paper: about 1k videos, 12k frames),
            at most 100 000: random-policy episodes for push (the same seeds as ``finetune``'s episodes
            of that count), grasping episodes in the pick-and-place scene for pick_place's translator.
        train: :class:`rac_core.training.cyclegan.CycleGANTrainConfig` fields (``steps``, ``ngf``, ...);
            seed and device come from the experiment.
    """

    episodes: int = Field(300, ge=1, le=MAX_EPISODES)
    train: dict[str, Any] = Field(default_factory=dict)

    @field_validator("train")
    @classmethod
    def _translator_fields(cls, train: dict[str, Any]) -> dict[str, Any]:
        from rac_core.training.cyclegan import CycleGANTrainConfig

        given = sorted({"seed", "device"} & set(train))
        if given:
            raise ValueError(f"{given} come from the experiment's seed and train.device, not from cyclegan.train")
        try:
            CycleGANTrainConfig.model_validate(train)
        except ValidationError as exc:
            raise ValueError("; ".join(f"{path}: {message}" for path, message in validation_problems(exc))) from None
        return train


class TransferConfig(_Settings):
    """The whole experiment.

    Validation also checks the sections against the installed kinds: every robot, the planners and
    the costs, so that a misspelt kind fails here rather than after hours of training.

    Attributes:
        seed: seeds collection, training, planning and the task instances (0 to 2**32 - 1).
        source: robots whose data train the world models.
        targets: robots the models transfer to zero-shot (evaluation data and control only).
        models: world-model kinds trained on the source data.
        collect, train: data and training settings.
        samples: best of K sampled futures in the prediction table, at most 100.
        variants: extra evaluation columns with changed robots.
        mixes: multi-robot pretraining sets, e.g. ``[[so101, ur5]]``; each trains every model kind.
        finetune: few-shot fine-tuning on each target (None: skip).
        cyclegan: the CycleGAN baseline's translators (None: no ``cyclegan`` controller).
        control: zero-shot control (None: prediction only).
        pick_place: zero-shot pick-and-place with its own 5-D world models (None: skip).
        world_memory: robot-aware controllers fill the pixels their predictions uncover from the
            episode's world memory (``world_memory`` of the ``ra`` kind), and the prediction table
            gains a ``<model>+memory`` row for each robot-aware model.
    """

    seed: Seed = 0
    source: list[str] = Field(default_factory=lambda: ["so101"], min_length=1)
    targets: list[str] = Field(default_factory=lambda: ["franka"])
    models: list[str] = Field(default_factory=lambda: ["ra", "vf_state"], min_length=1)
    collect: CollectSettings = Field(default_factory=CollectSettings)
    train: TrainSettings = Field(default_factory=TrainSettings)
    samples: int = Field(3, ge=1, le=MAX_SAMPLES)
    variants: list[VariantColumn] = Field(default_factory=list)
    mixes: list[list[str]] = Field(default_factory=list)
    finetune: FinetuneSettings | None = None
    cyclegan: CycleGANSettings | None = None
    control: ControlSettings | None = Field(default_factory=ControlSettings)
    pick_place: PickPlaceSettings | None = None
    world_memory: bool = True

    def first_instance(self, instance_seed: int | None) -> int:
        """The first task instance of a control section whose ``instance_seed`` is this (None: ``seed``)."""
        return self.seed if instance_seed is None else instance_seed

    @field_validator("models")
    @classmethod
    def _known_models(cls, models: list[str]) -> list[str]:
        unknown = sorted(set(models) - set(TRAINABLE))
        if unknown:
            raise ValueError(f"models must be among the kinds rac trains ({', '.join(TRAINABLE)}); got {unknown}")
        return models

    @model_validator(mode="after")
    def _controllers_use_trained_models(self) -> "TransferConfig":
        sections = {"control": self.control, "finetune": self.finetune, "pick_place": self.pick_place}
        for name, section in sections.items():
            allowed = [*self.targets, *self.source] if name == "pick_place" else self.targets  # pick-and-place: the source-robot row too
            extra = sorted(set((section.robots if section else None) or []) - set(allowed))
            if extra:
                among = f"the targets {self.targets} or the source {self.source}" if name == "pick_place" else f"the targets {self.targets}"
                raise ValueError(f"{name}.robots {extra} are not among {among}")
        for name in ("control", "pick_place"):
            section = sections[name]
            if section is not None:
                section_robots = section.robots or self.targets
                for i, choice in enumerate(section.controllers):
                    outside = sorted(set(choice.robots or []) - set(section_robots))
                    if outside:
                        raise ValueError(f"{name}.controllers.{i}.robots {outside} are not among {name}.robots {section_robots}")
                missing = sorted({c.world_model for c in section.controllers} - set(self.models) - {"simulator", "cyclegan"})
                if missing:
                    raise ValueError(f"{name} uses world models {missing} that are not in models {self.models}")
        for choice in self.control.controllers if self.control else []:
            if choice.pretraining and choice.pretraining not in self.mixes:
                raise ValueError(f"control: controller {choice.label} is pretrained on {choice.pretraining}, which is not among the mixes {self.mixes}")
            if choice.finetuned and self.finetune is None:
                raise ValueError(f"control: controller {choice.label} is fine-tuned but there is no finetune section")
            if choice.finetuned and self.finetune is not None:
                unfitted = sorted(set(choice.robots or self.control.robots or self.targets) - set(self.finetune.robots or self.targets))
                if unfitted:
                    raise ValueError(f"control: controller {choice.label} runs on {unfitted}, which finetune.robots does not fine-tune on")
            if choice.pretraining and choice.finetuned:
                raise ValueError(f"control: controller {choice.label}: fine-tuning starts from the source model; choose pretraining or finetuned")
            if (choice.pretraining or choice.finetuned) and choice.world_model == "simulator":
                raise ValueError("control: the simulator world model is not trained; pretraining and finetuned do not apply")
        self._check_cyclegan()
        for choice in self.pick_place.controllers if self.pick_place else []:
            if choice.pretraining or choice.finetuned:
                raise ValueError(f"pick_place: controller {choice.label}: pick-and-place models are trained on the source robots only")
        return self

    def _check_cyclegan(self) -> None:
        """A ``cyclegan`` controller needs the section, the source VF+State model and one source robot."""
        control = [c for c in (self.control.controllers if self.control else []) if c.world_model == "cyclegan"]
        pick_place = [c for c in (self.pick_place.controllers if self.pick_place else []) if c.world_model == "cyclegan"]
        for name, choices in (("control", control), ("pick_place", pick_place)):
            if not choices:
                continue
            if self.cyclegan is None:
                raise ValueError(f"{name}: a cyclegan controller needs the cyclegan section (its translators' episodes and training)")
            if name == "control" and "vf_state" not in self.models:
                raise ValueError(f"control: the cyclegan controller plans with the source VF+State model; add vf_state to models {self.models}")
            if len(self.source) != 1:
                raise ValueError(f"{name}: the cyclegan controller translates into one source robot's look; source is {self.source}")
            for choice in choices:
                if choice.pretraining or choice.finetuned:
                    raise ValueError(f"{name}: controller {choice.label}: the cyclegan baseline uses the source model as trained")

    @model_validator(mode="after")
    def _kinds_are_installed(self) -> "TransferConfig":
        from rac_core.plugins import get_registry

        problems = _kind_problems(self, get_registry())
        if problems:
            raise ValueError("; ".join(f"{path}: {message}" for path, message in problems))
        return self


def _kind_problems(config: TransferConfig, registry: Registry) -> list[tuple[str, str]]:
    """``(field path, message)`` for every robot, variant, planner and cost of ``config`` that the
    installed kinds cannot build."""
    robots = {"source": config.source, "targets": config.targets, **{f"mixes.{i}": mix for i, mix in enumerate(config.mixes)}}
    problems = []
    for path, names in robots.items():
        for name in dict.fromkeys(names):
            problems += _kind_only(validate_component("robot", {"kind": name}, registry, prefix=path)[1])
    for i, column in enumerate(config.variants):
        found = validate_component("robot", {"kind": column.robot, "variant": column.variant}, registry, prefix=f"variants.{i}")[1]
        problems += [(path.replace(f"variants.{i}.kind", f"variants.{i}.robot"), message) for path, message in found]
    if config.control is not None:
        problems += _control_task_problems(config.control, registry)
    for name in ("control", "pick_place"):
        section = getattr(config, name)
        if section is None:
            continue
        problems += validate_component("planner", section.planner, registry, prefix=f"{name}.planner")[1]
        for i, choice in enumerate(section.controllers):
            problems += _cost_problems(choice, registry, f"{name}.controllers.{i}")
    if config.pick_place is not None:
        problems += _view_cost_problems(config.pick_place, registry)
        problems += _grasp_problems(config, registry)
    return problems


def _control_task_problems(control: ControlSettings, registry: Registry) -> list[tuple[str, str]]:
    """Problems of ``control.task``: a kind that is not installed, fields its config refuses, or a
    task without 2-D (dx, dy) actions (the section plans those)."""
    section = {k: v for k, v in control.task_fields.items() if k != "steps"}
    problems = validate_component("task", section, registry, prefix="control.task")[1]
    if problems:
        return problems
    dim = _action_dim(section, registry)
    if dim == 2:  # and control.steps must suit its config (a task of a fixed length has no steps field)
        return validate_component("task", control.task_fields, registry, prefix="control.task")[1]
    name = control.task_name
    takes = f"takes {dim}-D actions" if dim is not None else "does not declare its actions (action_dim, see rac_core.sim.tasks.TaskActions)"
    others = [n for n in registry.names("task") if _action_dim(n, registry) == 2]
    hint = "; pick-and-place runs in the pick_place section" if name == "pick_place" else ""
    message = (f"task {name!r} {takes}, but the control section plans 2-D (dx, dy) actions: give a task with 2-D actions "
               f"({', '.join(others) or 'none is installed'}){hint}")
    return [("control.task", message)]


def _action_dim(task: str | dict[str, Any], registry: Registry) -> int | None:
    """The action size a task declares (``TaskActions.action_dim``), None when it declares none or cannot be built."""
    from rac_core.build import build_task
    from rac_core.sim.tasks import TaskActions

    try:
        built = build_task(task, registry)
    except Exception:  # noqa: BLE001 - a plugin's task that fails to build is reported by its own section
        return None
    return int(built.action_dim) if isinstance(built, TaskActions) else None


def _view_cost_problems(pick_place: PickPlaceSettings, registry: Registry) -> list[tuple[str, str]]:
    """Problems of ``pick_place.view_cost``: a kind that is not installed or takes no ``inner``
    cost, or fields its kind refuses (checked around each controller's cost)."""
    view_cost = pick_place.view_cost
    kind = view_cost["kind"]
    if kind not in registry.names("cost"):
        return [("pick_place.view_cost.kind", registry.describe_unknown("cost", kind))]
    if "inner" not in registry.get("cost", kind).config_model.model_fields:
        return [("pick_place.view_cost.kind", f"cost {kind!r} takes no inner cost to score per view (e.g. multiview does)")]
    problems = []
    for choice in pick_place.controllers:
        problems += validate_component("cost", {**view_cost, "inner": choice.cost_section}, registry, prefix="pick_place.view_cost")[1]
    return list(dict.fromkeys(problems))


def _grasp_problems(config: TransferConfig, registry: Registry) -> list[tuple[str, str]]:
    """Robots of the ``pick_place`` section (the source robots it collects on, the robots it
    controls) that have no gripper."""
    from rac_core.build import registered_spec
    from rac_core.sim.grasp import GripperError, require_gripper

    pick_place = config.pick_place
    assert pick_place is not None
    roles = {"source": config.source, "pick_place.robots": pick_place.robots or config.targets}
    problems = []
    for path, names in roles.items():
        for name in dict.fromkeys(names):
            if not validate_component("robot", {"kind": name}, registry)[1]:
                try:
                    require_gripper(registered_spec(name, registry=registry)[0])
                except GripperError as exc:
                    problems.append((path, str(exc)))
    return problems


def _cost_problems(choice: ControllerChoice, registry: Registry, prefix: str) -> list[tuple[str, str]]:
    """Problems of a controller's cost: its kind (named ``<prefix>.cost``) or its ``cost_options``."""
    found = validate_component("cost", choice.cost_section, registry, prefix=prefix)[1]
    return [(f"{prefix}.cost" if path == f"{prefix}.kind" else f"{prefix}.cost_options" + path.removeprefix(prefix), message)
            for path, message in found]


def _kind_only(problems: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """Problems of a section given by its kind alone, named by the field that holds the kind."""
    return [(path.removesuffix(".kind"), message) for path, message in problems]


def _check_bounds(low: tuple[float, ...], high: tuple[float, ...]) -> None:
    bad = [i for i, (lo, hi) in enumerate(zip(low, high)) if not lo <= hi]
    if bad:
        raise ValueError(f"action_low must not exceed action_high, but does on dimension(s) {bad}: {low} > {high}")

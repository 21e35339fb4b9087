"""Robot transfer, end to end: collect on the source robot(s), train world models, predict and
control zero-shot on target robots, report.

Stages (each cached by :class:`~rac_core.experiments.stages.StageRunner`):

1. ``collect-<robot>-train`` random-policy episodes of every source robot (and of each
   ``mixes`` robot), ``collect-<robot>-eval`` held-out episodes of every robot evaluated, and
   ``collect-<variant>-eval`` for appearance / morphology variants;
2. ``train-<model>`` one world model per kind (``ra``, ``vf``, ``vf_state``) on the source data,
   plus ``train-<kind>@<robots>`` multi-robot pretraining and ``finetune-<kind>-<target>``
   few-shot fine-tuning when asked for, and ``train-cyclegan-<target>`` the CycleGAN baseline's
   translator from the target's images (``collect-<target>-train<N>``) to the source's look;
3. ``predict`` the prediction table (world-pixel PSNR / SSIM, best of K) of every model on every
   evaluation dataset (the paper's Table 1);
4. ``control-<target>-<world model>-<cost>`` closed-loop push episodes of every controller on
   every target robot, on the same task instances (the paper's Table 2); another task with 2-D
   actions (``control.task``, e.g. ``push_other_agent``) adds its name: ``...-<cost>-<task>``;
5. with a ``pick_place`` section: ``collect-<robot>-pick_place`` grasping episodes of the source
   robots, ``train-<kind>@<robots>-pick_place`` 5-D world models and
   ``control-<target>-<world model>-<cost>-pick_place-<V>view`` pick-and-place episodes with one
   and two views (Table 2's pick-and-place column, the appendix's multi-view table);
6. the report (:mod:`rac_core.experiments.transfer_report`).

The configuration is :mod:`rac_core.experiments.transfer_config`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import BaseModel, Field
from rich.console import Console

from rac_core.config import StopConfig
from rac_core.experiments.stages import Stage, StageRunner
from rac_core.experiments.transfer_config import MODEL_LABELS, ROBOT_AWARE_FIELDS, ControllerChoice, TransferConfig, VariantColumn
from rac_core.world_models.svg import VARIANTS

__all__ = ["TransferResults", "run_transfer"]  # the config models: rac_core.experiments.transfer_config

_EVAL_SEED_OFFSET = 1_000_000  # held-out episodes never share a seed with training episodes


class TransferResults(BaseModel):
    """What the experiment produced (``results.json`` of the run).

    Attributes:
        config: the config it ran.
        prediction: :meth:`rac_core.eval.PredictionResults.to_dict` of the prediction table.
        prediction_folder: where the prediction table's grids are.
        control: one row per (target, controller): summary of :func:`rac_core.control.episodes.summarise`
            plus ``robot``, ``controller``, ``folder``.
        pick_place: one row per (target, controller, view count), like ``control`` plus ``views``.
        models: model name -> checkpoint path.
        stages: the stages of the run (reused or run, minutes).
    """

    config: TransferConfig
    prediction: dict[str, Any]
    prediction_folder: str
    control: list[dict[str, Any]]
    pick_place: list[dict[str, Any]] = Field(default_factory=list)
    models: dict[str, str]
    stages: list[dict[str, Any]]


def run_transfer(config: TransferConfig, stages_root: Path, console: Console | None = None) -> TransferResults:
    """Run (or reuse) every stage of ``config`` under ``stages_root`` and return the results."""
    runner = StageRunner(stages_root, console)
    evaluated = list(dict.fromkeys([*config.source, *config.targets]))
    train_data = {robot: _collect(runner, config, robot, None, "train") for robot in dict.fromkeys([*config.source, *(robot for mix in config.mixes for robot in mix)])}
    eval_data = {robot: _collect(runner, config, robot, None, "eval") for robot in evaluated}
    for column in config.variants:
        eval_data[column.name] = _collect(runner, config, column.robot, column, "eval")

    models: dict[str, Stage] = {}
    for kind in config.models:
        models[_model_name(kind)] = _train(runner, config, kind, [train_data[r] for r in config.source], "+".join(config.source))
        for mix in config.mixes:
            models[_model_name(kind, mix)] = _train(runner, config, kind, [train_data[r] for r in mix], "+".join(mix))
    if config.finetune is not None:
        for target in config.finetune.robots or config.targets:
            shots = _collect(runner, config, target, None, "train", episodes=config.finetune.episodes)
            for kind in config.models:
                models[_model_name(kind, shots=(config.finetune.episodes, target))] = _finetune(runner, config, models[MODEL_LABELS[kind]], shots, target)

    translators: dict[str, Stage] = {}
    if config.cyclegan is not None and config.control is not None:
        for target in _cyclegan_targets(config.control.robots or config.targets, config.control.controllers):
            shots = _collect(runner, config, target, None, "train", episodes=config.cyclegan.episodes)
            translators[target] = _train_translator(runner, config, target, shots, train_data[config.source[0]])

    predict = _predict(runner, config, models, eval_data)
    control = []
    if config.control is not None:
        for target in config.control.robots or config.targets:
            for choice in (c for c in config.control.controllers if c.runs_on(target)):
                few_shot = (config.finetune.episodes, target) if choice.finetuned and config.finetune else None
                translator = translators.get(target) if choice.world_model == "cyclegan" else None
                inner = "vf_state" if translator else choice.world_model  # the baseline plans with the source VF+State model
                checkpoint = None if choice.world_model == "simulator" else models[_model_name(inner, choice.pretraining, few_shot)]
                stage = _control(runner, config, target, choice, checkpoint, translator)
                row = {"robot": target, "controller": choice.label, "task": config.control.task_name, "folder": str(stage.folder), **stage.result}
                if translator is not None:
                    row["translator"] = {"folder": str(translator.folder), **translator.result}
                control.append(row)
    pick_place, grasping_models = _pick_place(runner, config) if config.pick_place is not None else ([], {})
    return TransferResults(
        config=config,
        prediction=predict.result,
        prediction_folder=str(predict.folder),
        control=control,
        pick_place=pick_place,
        models={name: stage.result["checkpoint"] for name, stage in {**models, **grasping_models}.items()},
        stages=runner.summary(),
    )


def _model_name(kind: str, mix: list[str] | None = None, shots: tuple[int, str] | None = None) -> str:
    """The prediction table's name of a model: ``RA``, ``RA (so101+ur5)`` (pretrained on a mix),
    ``RA (+200 franka)`` (fine-tuned on ``shots`` = (episodes, robot))."""
    name = MODEL_LABELS[kind]
    if mix:
        return f"{name} ({'+'.join(mix)})"
    if shots:
        return f"{name} (+{shots[0]} {shots[1]})"
    return name


# ---------------------------------------------------------------------------------------- stages
def _collect(runner: StageRunner, config: TransferConfig, robot: str, column: VariantColumn | None, split: str, episodes: int | None = None) -> Stage:
    c = config.collect
    count = episodes or (c.episodes if split == "train" else c.eval_episodes)
    seed = config.seed + (0 if split == "train" else _EVAL_SEED_OFFSET) + (2 * _EVAL_SEED_OFFSET if episodes else 0)
    variant = column.variant if column else None
    settings = {"robot": robot, "variant": variant, "episodes": count, "length": c.length, "seed": seed}

    def collect_episodes(folder: Path) -> dict:
        from rac_core.build import registered_spec
        from rac_core.data import collect
        from rac_core.sim.collection import RandomEpisodes, RandomPolicyConfig

        spec, robot_variant = registered_spec(robot, variant)
        maker = RandomEpisodes(spec, policy=RandomPolicyConfig(length=c.length), variant=robot_variant)
        result = collect(maker, count, folder, workers=c.workers, seed=seed)
        return {"episodes": result.episodes, "frames": result.frames}

    name = column.name if column else robot
    return runner.run(f"collect-{name}-{split}" + (f"{count}" if episodes else ""), settings, collect_episodes)


def _training_datasets(stages: list[Stage], action_dim: int, n_future: int = 5, views: int = 1) -> tuple[list, dict[str, str]]:
    """One training dataset per stage folder and view (views are separate sequences), and the folders' fingerprints."""
    from rac_core.data import SequenceDataset, fingerprint

    folders = [s.folder for s in stages]
    datasets = [
        SequenceDataset(f, n_past=1, n_future=n_future, action_dims=action_dim, split="train", view=view) for f in folders for view in range(views)
    ]
    return datasets, {str(f): fingerprint(f) for f in folders}


def _train(runner: StageRunner, config: TransferConfig, kind: str, data: list[Stage], robots: str, action_dim: int = 2, views: int = 1,
           suffix: str = "") -> Stage:
    """Train ``kind`` on ``data`` (every view's sequences when ``views`` > 1)."""
    from rac_core.training import TrainConfig, train

    t = config.train
    robot_aware = VARIANTS[kind].robot_aware
    extra = {k: v for k, v in t.extra.items() if robot_aware or k not in ROBOT_AWARE_FIELDS}  # the baselines' keys stay
    settings = {"kind": kind, "preset": t.preset, "steps": t.steps, "batch_size": t.batch_size, "lr": t.lr,
                "schedule_k": t.schedule_k, "device": t.device, "seed": config.seed, "action_dim": action_dim, **extra}
    if robot_aware and t.occluder_probability:
        settings["occluder_probability"] = t.occluder_probability
    train_config = TrainConfig.model_validate(settings)
    settings["network"] = train_config.sizes()  # the preset resolved: when its sizes change, its models train anew
    if views > 1:
        settings["views"] = views  # not a TrainConfig field: which datasets it reads

    def train_model(folder: Path) -> dict:
        datasets, prints = _training_datasets(data, train_config.action_dim, train_config.n_future, views)
        result = train(train_config, datasets, folder, fingerprint=prints)
        return {"checkpoint": str(result.checkpoint), "loss": result.loss, "samples_per_s": result.samples_per_s}

    return runner.run(f"train-{kind}@{robots}{suffix}", settings, train_model, data)


def _cyclegan_targets(robots: list[str], controllers: list[ControllerChoice]) -> list[str]:
    """The section's ``robots`` a ``cyclegan`` controller among ``controllers`` runs on (each needs its own translator)."""
    choices = [c for c in controllers if c.world_model == "cyclegan"]
    return [t for t in robots if any(c.runs_on(t) for c in choices)]


def _train_translator(runner: StageRunner, config: TransferConfig, target: str, target_data: Stage, source_data: Stage, suffix: str = "") -> Stage:
    """The CycleGAN translator from ``target_data``'s images (domain A) to ``source_data``'s look (B)
    (main views: one generator translates every view)."""
    assert config.cyclegan is not None
    settings = {**config.cyclegan.train, "seed": config.seed, "device": config.train.device}

    def train_translator(folder: Path) -> dict:
        from rac_core.training.cyclegan import CycleGANTrainConfig, train_cyclegan

        result = train_cyclegan(CycleGANTrainConfig.model_validate(settings), target_data.folder, source_data.folder, folder)
        return {
            "checkpoint": str(result.checkpoint),
            "target_episodes": target_data.result["episodes"],
            "target_frames": target_data.result["frames"],
            "seconds_per_step": result.seconds_per_step,
            "quality": result.quality.to_dict() if result.quality else None,
            "grid": str(result.grid) if result.grid else None,
        }

    return runner.run(f"train-cyclegan-{target}{suffix}", settings, train_translator, [target_data, source_data])


def _finetune(runner: StageRunner, config: TransferConfig, source: Stage, shots: Stage, target: str) -> Stage:
    assert config.finetune is not None
    settings = {"steps": config.finetune.steps, "lr": 1e-4, "batch_size": 10}

    def finetune_model(folder: Path) -> dict:
        from rac_core.training import finetune

        datasets, prints = _training_datasets([shots], action_dim=2)
        result = finetune(Path(source.result["checkpoint"]), datasets, folder, fingerprint=prints, **settings)
        return {"checkpoint": str(result.checkpoint), "loss": result.loss, "samples_per_s": result.samples_per_s}

    return runner.run(f"finetune-{source.name.removeprefix('train-')}-{target}", settings, finetune_model, [source, shots])


def _predict(runner: StageRunner, config: TransferConfig, models: dict[str, Stage], data: dict[str, Stage]) -> Stage:
    memory = config.world_memory
    settings = {"samples": config.samples, "models": list(models), "columns": list(data), "seed": config.seed, **({"world_memory": True} if memory else {})}

    def predict(folder: Path) -> dict:
        from rac_core.data import SequenceDataset
        from rac_core.eval.prediction import evaluate_prediction
        from rac_core.world_models.learned import LearnedWorldModel

        predictors = {}
        for name, stage in models.items():
            model = predictors[name] = LearnedWorldModel.from_checkpoint(stage.result["checkpoint"], device=config.train.device, sample=config.samples > 1)
            if memory and model.spec.robot_aware:
                predictors[f"{name}+memory"] = model.filling_from_memory()
        datasets = {name: SequenceDataset(stage.folder, n_past=1, n_future=5, action_dims=2, split="all", world_memory=memory) for name, stage in data.items()}
        results = evaluate_prediction(predictors, datasets, folder, samples=config.samples, seed=config.seed, device=config.train.device)
        return results.to_dict()

    return runner.run("predict", settings, predict, [*models.values(), *data.values()])


def _control(runner: StageRunner, config: TransferConfig, target: str, choice: ControllerChoice, model: Stage | None,
             translator: Stage | None = None) -> Stage:
    """The zero-shot episodes of ``choice`` on ``target``; ``translator``: the CycleGAN baseline's
    (``model`` is then the source VF+State model it plans with)."""
    from rac_core.sim.scene import FRONT_VIEW

    control = config.control
    assert control is not None
    controller = _controller(config, target, choice, model, control.task, choice.cost_section, control.planner, [FRONT_VIEW], control.action_low,
                             control.action_high, stop=control.stop)
    if translator is not None:
        _plan_through(controller, translator)
    task = "" if control.task_name == "push" else f"-{control.task_name}"  # push keeps the stage names it always had
    return _run_control(runner, config, f"control-{target}-{choice.stage_model}-{choice.stage_cost}{task}", controller, control.task_fields,
                        control.episodes, control.instance_seed, control.gifs, f"{target} {choice.label}{task.replace('-', ' ')}", model,
                        translator)


def _plan_through(controller: dict[str, Any], translator: Stage) -> None:
    """Make ``controller`` (a ``_controller`` config for the source VF+State model) the CycleGAN
    baseline: its world model becomes that model behind ``translator``."""
    inner = {**controller["world_model"], "kind": "vf_state"}
    controller["world_model"] = {"kind": "cyclegan", "action_dim": inner["action_dim"], "translator": translator.result["checkpoint"], "world_model": inner}


def _controller(config: TransferConfig, target: str, choice: ControllerChoice, model: Stage | None, task_name: str | dict[str, Any],
                cost: dict[str, Any], planner: dict[str, Any], cameras: list, low: tuple[float, ...], high: tuple[float, ...],
                gripper: dict[str, bool] | None = None, stop: StopConfig | None = None) -> dict[str, Any]:
    """The controller config of ``choice`` on ``target`` for the task ``task_name`` (its kind, or its
    fields with ``kind``) (``rac_core.build`` input); ``gripper``: the action space's gripper options
    that are on; ``stop``: the stop rule, given only when set, so stages without one keep their keys."""
    world_model: dict[str, Any] = {"kind": choice.world_model, "action_dim": len(low)}
    if model is not None:
        world_model["checkpoint"] = model.result["checkpoint"]
    if choice.world_model == "ra":
        world_model["world_memory"] = config.world_memory
    task_field = _fields("world_model", choice.world_model).get("task")
    if task_field is not None and task_field.default != task_name:
        world_model["task"] = task_name  # a kind that simulates needs the block and platform of the episodes' scene
    return {
        "robot": {"kind": target},
        "world_model": world_model,
        "cost": cost,
        "planner": planner,
        "cameras": [camera.model_dump(mode="json") for camera in cameras],
        "action": {"low": list(low), "high": list(high), **{name: True for name, on in (gripper or {}).items() if on}},
        "device": config.train.device,
        "seed": config.seed,
        **({} if stop is None else {"stop": stop.model_dump(mode="json")}),
    }


def _run_control(runner: StageRunner, config: TransferConfig, name: str, controller: dict[str, Any], task_fields: dict[str, Any],
                 episodes: int, instance_seed: int | None, gifs: bool, label: str, model: Stage | None, translator: Stage | None = None) -> Stage:
    """Episodes of ``controller`` on the task ``task_fields`` give (its kind and config fields), on the
    instances ``instance_seed``, ``instance_seed + 1``, ... (None: from the experiment's seed)."""
    from rac_core.build import build, build_task

    task = build_task(task_fields)  # a bad task fails before the stage starts
    first = config.first_instance(instance_seed)
    settings = {"controller": controller, "task": task.name, "steps": task.steps, "episodes": episodes, "seed": config.seed}
    if first != config.seed:  # only then: stages on the experiment's own instances keep their keys
        settings["instance_seed"] = first
    fields = {k: v for k, v in task_fields.items() if k not in ("kind", "steps")}
    if fields:  # a task's own fields change its episodes (only then: the stages of tasks at their defaults keep their keys)
        settings["task_fields"] = fields

    def run_control(folder: Path) -> dict:
        from rac_core.control.episodes import environment_for, run_episodes, summarise

        built = build(controller)
        env = environment_for(built, task)
        results = run_episodes(built, env, task, episodes, seed=first, out=folder, gifs=gifs, label=label)
        env.close()
        built.close()
        return summarise(results)

    return runner.run(name, settings, run_control, [stage for stage in (model, translator) if stage is not None])


# -------------------------------------------------------------------------------- pick-and-place
def _pick_place(runner: StageRunner, config: TransferConfig) -> tuple[list[dict[str, Any]], dict[str, Stage]]:
    """Grasping data, 5-D world models and the pick-and-place episodes: (result rows, models)."""
    from rac_core.sim.scene import FRONT_VIEW, SIDE_VIEW
    pp = config.pick_place
    assert pp is not None
    cameras = [FRONT_VIEW, SIDE_VIEW][: max(pp.views)]
    data = [_collect_grasping(runner, config, robot, cameras) for robot in config.source]
    robots = "+".join(config.source)
    models = {kind: _train(runner, config, kind, data, robots, action_dim=5, views=len(cameras), suffix="-pick_place") for kind in pp.kinds}
    translators = {}
    if config.cyclegan is not None:
        for target in _cyclegan_targets(pp.robots or config.targets, pp.controllers):
            shots = _collect_grasping(runner, config, target, cameras, episodes=config.cyclegan.episodes)
            translators[target] = _train_translator(runner, config, target, shots, data[0], suffix="-pick_place")
    rows = []
    for target in pp.robots or config.targets:
        for views in pp.views:
            for choice in (c for c in pp.controllers if c.runs_on(target)):
                translator = translators.get(target) if choice.world_model == "cyclegan" else None
                model = models.get("vf_state" if translator else choice.world_model)
                robot_term = {"ee_weight": pp.ee_weight, "yaw_weight": pp.yaw_weight, "gripper_weight": pp.gripper_weight}
                accepted = _fields("cost", choice.cost)  # a cost with a robot term takes the section's weights
                inner: dict[str, Any] = {**{k: v for k, v in robot_term.items() if k in accepted}, **choice.cost_section}
                cost = inner if views == 1 else {**pp.view_cost, "inner": inner}
                gripper = {"binary_gripper": pp.binary_gripper, "gripper_at_deadline": pp.gripper_at_deadline}
                controller = _controller(config, target, choice, model, "pick_place", cost, pp.planner, cameras[:views], pp.action_low, pp.action_high,
                                         gripper)
                if translator is not None:
                    _plan_through(controller, translator)
                name = f"control-{target}-{choice.world_model}-{choice.stage_cost}-pick_place-{views}view"
                stage = _run_control(runner, config, name, controller, {"kind": "pick_place"}, pp.control_episodes, pp.instance_seed, pp.gifs,
                                     f"{target} {choice.label} pick-and-place, {views} view(s)", model, translator)
                row = {"robot": target, "controller": choice.label, "views": views, "folder": str(stage.folder), **stage.result}
                if translator is not None:
                    row["translator"] = {"folder": str(translator.folder), **translator.result}
                rows.append(row)
    return rows, {f"{MODEL_LABELS[kind]} (pick-and-place)": stage for kind, stage in models.items()}


def _collect_grasping(runner: StageRunner, config: TransferConfig, robot: str, cameras: list, episodes: int | None = None) -> Stage:
    """Grasping episodes of ``robot``: ``pick_place.episodes`` of them, or ``episodes`` (a target's, named by their count)."""
    pp = config.pick_place
    assert pp is not None
    count = episodes or pp.episodes
    seed = config.seed + _EVAL_SEED_OFFSET  # instances never shared with the control episodes (seeds 0, 1, ...)
    views = [camera.model_dump(mode="json") for camera in cameras]
    settings = {"robot": robot, "episodes": count, "length": pp.length, "seed": seed, "cameras": views}

    def collect_episodes(folder: Path) -> dict:
        from rac_core.build import registered_spec
        from rac_core.data import collect
        from rac_core.sim.pick_place_data import PickPlaceEpisodes, PickPlacePolicyConfig
        from rac_core.sim.scene import SceneConfig

        spec, _ = registered_spec(robot, None)
        maker = PickPlaceEpisodes(spec, policy=PickPlacePolicyConfig(length=pp.length), scene=SceneConfig(cameras=cameras))
        result = collect(maker, count, folder, workers=config.collect.workers, seed=seed)
        return {"episodes": result.episodes, "frames": result.frames}

    return runner.run(f"collect-{robot}-pick_place" + (f"{count}" if episodes else ""), settings, collect_episodes)


def _fields(component: str, kind: str) -> dict[str, Any]:
    """The config fields (pydantic ``FieldInfo`` by name) of an installed kind."""
    from rac_core.plugins import get_registry

    return dict(get_registry().get(component, kind).config_model.model_fields)

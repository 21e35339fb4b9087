"""The ``rac`` command: a thin layer over library functions.

Why one module: every command is a thin typer wrapper (options, messages, exit codes) over a library
function; one file keeps the whole command surface that docs/cli.md mirrors in one place.
"""

from __future__ import annotations

import functools
import json
import os
import warnings
from pathlib import Path
from typing import Any, Callable, NoReturn

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from rac_core.config import config_schema, load_config
from rac_core.plugins import get_host

console = Console(markup=False)  # text from files and plugins is never markup
errors = Console(stderr=True, markup=False)

_MESSAGE_LIMIT = 4000  # characters of one error message; the rest is cut (RAC_DEBUG=1 shows it all)


def _debug() -> bool:
    return os.environ.get("RAC_DEBUG", "").strip() not in ("", "0")


def _user_error_types() -> tuple[type[BaseException], ...]:
    """Errors that mean bad input, a missing or unreadable file or a broken plugin, not a bug in rac."""
    import torch
    import yaml

    from rac_core.build import BuildError
    from rac_core.data.collect import CollectError
    from rac_core.data.shards import ShardError
    from rac_core.hardware.safety import EmergencyStopped
    from rac_core.protocols import ContractError
    from rac_core.registry import UnknownKindError
    from rac_core.robot.learned_dynamics import DynamicsCheckpointError
    from rac_core.world_models.checkpoints import CheckpointError

    return (
        ValueError,  # ConfigError, pydantic's ValidationError, UnicodeDecodeError, CalibrationError, ...
        OSError,  # missing, unreadable, read-only, full disk
        MemoryError,
        torch.OutOfMemoryError,
        yaml.YAMLError,
        UnknownKindError,
        BuildError,
        CheckpointError,
        DynamicsCheckpointError,
        CollectError,
        ShardError,
        ContractError,
        EmergencyStopped,  # the arm was stopped; say so in one line
    )


def _is_validation_error(exc: BaseException) -> bool:
    from pydantic import ValidationError

    return isinstance(exc, ValidationError)


def describe_error(exc: BaseException) -> str:
    """The message of a user error, bounded in length: ``OSError`` as "path: reason", others as they say."""
    if isinstance(exc, OSError) and exc.strerror and exc.filename is not None:
        message = f"{exc.filename}: {exc.strerror}"
        if exc.filename2 is not None:
            message += f" ({exc.filename2})"
    elif _is_validation_error(exc):
        from rac_core.validation import ConfigError, validation_problems

        message = str(ConfigError(validation_problems(exc), "<options>"))  # type: ignore[arg-type]
    elif isinstance(exc, MemoryError):
        message = f"out of memory{': ' + str(exc) if str(exc) else ''} (a smaller batch, image or sample count needs less)"
    else:
        message = str(exc).strip() or type(exc).__name__
    if len(message) > _MESSAGE_LIMIT:
        message = f"{message[:_MESSAGE_LIMIT]} ... ({len(message) - _MESSAGE_LIMIT} more characters; RAC_DEBUG=1 shows all)"
    return message


def fail(message: str, code: int = 1) -> NoReturn:
    """Print ``error: message`` in red on stderr (never as markup) and exit with ``code``."""
    errors.print(f"error: {message}", style="red", soft_wrap=True)
    raise typer.Exit(code)


def user_errors(command: Callable[..., Any]) -> Callable[..., Any]:
    """Show a user error (see :func:`_user_error_types`) as one red message and exit 1; Ctrl-C exits 130.

    Anything else is a bug and keeps its traceback. ``--debug`` or ``RAC_DEBUG=1`` re-raises every error.
    """

    @functools.wraps(command)
    def run(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except (typer.Exit, typer.Abort, typer.TyperException):  # the command line's own exits and usage errors
            raise
        except KeyboardInterrupt as exc:
            if _debug():
                raise
            detail = str(exc).strip()
            fail(f"interrupted{': ' + detail if detail else ''}", 130)
        except Exception as exc:
            if _debug() or not isinstance(exc, _user_error_types()):
                raise
            fail(describe_error(exc))

    run.handles_user_errors = True  # type: ignore[attr-defined]
    return run


class _Typer(typer.Typer):
    """A ``Typer`` whose every command goes through :func:`user_errors`."""

    def command(self, *args: Any, **kwargs: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        register = super().command(*args, **kwargs)
        return lambda function: register(user_errors(function))


app = _Typer(help="rac: robot-aware visual control.", no_args_is_help=True, add_completion=False)
config_app = _Typer(help="Validate configs and print their schema.", no_args_is_help=True)
app.add_typer(config_app, name="config")
dataset_app = _Typer(help="Inspect collected datasets.", no_args_is_help=True)
app.add_typer(dataset_app, name="dataset")
evaluate_app = _Typer(help="Evaluate trained models.", no_args_is_help=True)
app.add_typer(evaluate_app, name="evaluate")
experiment_app = _Typer(help="Run the paper's experiments and write their reports.", no_args_is_help=True)
app.add_typer(experiment_app, name="experiment")
robot_app = _Typer(help="Look at installed robots in the tabletop scene; fit a learned robot dynamics P_r.", no_args_is_help=True)
app.add_typer(robot_app, name="robot")


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int, file: Any = None, line: str | None = None) -> None:
    """Warnings as one yellow line, ``warning: ...``, instead of Python's file and line."""
    errors.print(f"warning: {message}", style="yellow", soft_wrap=True)


_threads: int | None = None  # rac --threads


@app.callback()
def options(
    debug: bool = typer.Option(False, "--debug", help="Show the traceback of every error (same as RAC_DEBUG=1)."),
    threads: int | None = typer.Option(
        None, "--threads", min=1, help="Torch CPU threads (default: the free CPUs; RAC_THREADS sets it too)."
    ),
) -> None:
    """rac: robot-aware visual control."""
    global _threads
    if debug:
        os.environ["RAC_DEBUG"] = "1"
    _threads = threads
    warnings.showwarning = _show_warning


def _use_threads() -> None:
    """Set torch's thread count for a compute command and say which (see :mod:`rac_core.threads`)."""
    from rac_core.threads import configure_threads

    choice = configure_threads(_threads)
    errors.print(f"torch threads: {choice.threads} ({choice.reason})", style="dim")


@app.command("plugins")
def plugins_command(
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Show full tracebacks of failed plugins."),
) -> None:
    """List installed plugins and the kinds they register."""
    host = get_host()
    table = Table(title="rac plugins")
    for column in ("kind", "name", "plugin", "distribution", "status", "description"):
        table.add_column(column, overflow="fold")
    for info in host.plugins:
        dist = f"{info.distribution} {info.version}"
        if info.status not in ("loaded", "conflicted"):
            status = Text(info.status, style="red" if info.error is not None else "")
            table.add_row("-", "-", info.name, dist, status, info.error or "")
            continue
        for component, name in info.conflicts:
            table.add_row(component, name, info.name, dist, Text("conflicted", style="red"), host.registry.conflict(component, name).describe())
        if not info.kinds and not info.conflicts:
            table.add_row("-", "-", info.name, dist, "loaded", "registers nothing")
        for component, name in info.kinds:
            table.add_row(component, name, info.name, dist, "ok", host.registry.get(component, name).description)
    wide = Console(width=max(console.width, 140), markup=False) if not console.is_terminal else console
    wide.print(table)
    if verbose:
        for info in host.failed():
            errors.print(Text.assemble((info.name, "bold"), f" ({info.distribution} {info.version}):\n{info.details}"))


@config_app.command("validate")
def config_validate(file: Path = typer.Argument(..., help="YAML config file.")) -> None:
    """Check a controller config against the installed kinds."""
    cfg = load_config(file)
    kinds = ", ".join(f"{c}={getattr(cfg, c).kind}" for c in ("robot", "world_model", "cost", "planner"))
    console.print(f"{file}: valid ({kinds}; {len(cfg.cameras)} camera(s))")


@config_app.command("schema")
def config_schema_command(
    out: Path | None = typer.Option(None, "--out", "-o", help="Write the schema here instead of stdout."),
) -> None:
    """Print the JSON schema of the whole config, including installed plugins' kinds."""
    text = json.dumps(config_schema(), indent=2)
    if out is None:
        typer.echo(text)
    else:
        from rac_core.io import atomic_write_text

        atomic_write_text(out, text + "\n")
        console.print(f"wrote {out}")


@app.command("calibrate")
def calibrate_command(
    correspondences: Path = typer.Argument(..., help="CSV (x,y,z,u,v) or JSON of end-effector positions and their pixels."),
    intrinsics: Path = typer.Option(..., "--intrinsics", "-i", help="Camera JSON or {K, width, height} JSON."),
    out: Path = typer.Option(..., "--out", "-o", help="Camera file to write (JSON)."),
    name: str | None = typer.Option(None, help="View name (default: the output file's stem)."),
) -> None:
    """Estimate a camera's extrinsics from >= 6 annotated end-effector positions."""
    from rac_core.calibration import CalibrationError, run_calibration

    try:
        result = run_calibration(correspondences, intrinsics, out, name=name)
    except CalibrationError as exc:
        fail(f"calibration failed: {describe_error(exc)}")
    centre = ", ".join(f"{v:.3f}" for v in result.camera.center)
    console.print(
        f"wrote {out}: {len(result.residuals_px)} points, reprojection RMSE {result.rmse_px:.2f} px, "
        f"max {result.residuals_px.max():.2f} px; camera centre ({centre}) m",
    )


def _shard(value: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in value.split("/"))
    except ValueError:
        raise typer.BadParameter(f"expected i/N, e.g. 0/4, got {value!r}") from None
    if not 0 <= i < n:
        raise typer.BadParameter(f"need 0 <= i < N, got {value!r}")
    return i, n


@app.command("collect")
def collect_command(
    robot: str = typer.Option("so101", help="Robot kind (see `rac plugins`)."),
    episodes: int = typer.Option(..., min=1, help="Number of episodes."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder of HDF5 shards."),
    length: int = typer.Option(30, min=2, help="Frames per episode."),
    xy_sigma: float = typer.Option(0.035, help="Std of (dx, dy) per action, metres."),
    correlation: float = typer.Option(0.0, min=0.0, max=0.99, help="AR(1) coefficient of the actions (0: independent)."),
    start_yaw: float = typer.Option(0.0, min=0.0, max=3.14159, help="Start yaws uniform in +-this, radians (1.5708 covers the push task's starts)."),
    scene: Path | None = typer.Option(None, help="YAML scene config (objects, cameras)."),
    variant: Path | None = typer.Option(None, help="YAML robot variant (colour, link_scale)."),
    depth: bool = typer.Option(False, help="Also record depth images."),
    workers: int = typer.Option(2, min=1, help="Worker processes."),
    per_shard: int = typer.Option(50, min=1, help="Episodes per shard."),
    shard: str = typer.Option("0/1", help="Take shards i, i+N, ... of the collection (split across machines)."),
    seed: int = typer.Option(0, help="Collection seed."),
) -> None:
    """Collect random-policy episodes in the MuJoCo tabletop (resumable)."""
    _use_threads()
    from rac_core.build import registered_spec
    from rac_core.data import collect
    from rac_core.sim.collection import RandomEpisodes, RandomPolicyConfig
    from rac_core.sim.scene import SceneConfig
    from rac_core.validation import load_model_file
    from rac_core.yaml_files import read_yaml_mapping

    scene_config = load_model_file(SceneConfig, scene, "scene config") if scene else SceneConfig()
    variant_fields = read_yaml_mapping(variant, "robot variant", allow_empty=False) if variant else None
    spec, robot_variant = registered_spec(robot, variant_fields)
    policy = RandomPolicyConfig(length=length, xy_sigma=xy_sigma, correlation=correlation, start_yaw=start_yaw)
    maker = RandomEpisodes(spec, scene_config, policy, robot_variant, depth)
    result = collect(maker, episodes, out, episodes_per_shard=per_shard, workers=workers, shard=_shard(shard), seed=seed)
    console.print(
        f"{out}: wrote {len(result.written)} shard(s), skipped {len(result.skipped)} finished; "
        f"{result.episodes} episodes, {result.frames} frames in {result.seconds:.1f} s",
    )


def _datasets(data: list[Path], n_future: int, action_dim: int) -> tuple[list, dict[str, str]]:
    from rac_core.data import SequenceDataset, fingerprint

    datasets = [SequenceDataset(d, n_past=1, n_future=n_future, action_dims=action_dim, split="train") for d in data]
    return datasets, {str(d): fingerprint(d) for d in data}


def _report(result, out: Path) -> None:
    console.print(
        f"{out}: {result.kind} at step {result.step}, loss {result.loss:.4f}, "
        f"{result.samples_per_s:.1f} samples/s; checkpoint {result.checkpoint}",
        soft_wrap=True,
    )


@app.command("train")
def train_command(
    data: list[Path] = typer.Option(..., "--data", "-d", help="Dataset folder; repeat to mix robots (cyclegan: TARGET then SOURCE)."),
    out: Path = typer.Option(..., "--out", "-o", help="Run folder (an existing run there is resumed)."),
    kind: str = typer.Option("ra", help="World model kind: ra, vf or vf_state; cyclegan trains the CycleGAN translator."),
    preset: str = typer.Option("cpu", help="Network size preset: cpu or paper (not for cyclegan)."),
    steps: int | None = typer.Option(None, min=1, help="Total optimizer steps (default 20 000; cyclegan 5 000)."),
    batch_size: int | None = typer.Option(None, min=1, help="Samples per step (default 16; cyclegan 1 frame per domain)."),
    action_dim: int = typer.Option(2, min=1, help="Action dimensions used (2: push dx, dy; not for cyclegan)."),
    config: Path | None = typer.Option(None, help="YAML with any further training settings."),
    device: str = typer.Option("cpu"),
    seed: int = typer.Option(0),
) -> None:
    """Train a world model on collected data (Adam 3e-4, scheduled sampling, KL 1e-4), or a CycleGAN translator."""
    _use_threads()
    from rac_core.validation import validate_model
    from rac_core.yaml_files import read_yaml_mapping

    extra = read_yaml_mapping(config, "training config") if config else {}
    if kind == "cyclegan":
        sizes = {"steps": steps, "batch_size": batch_size}
        settings = {**{k: v for k, v in sizes.items() if v is not None}, "device": device, "seed": seed, **extra}
        _train_cyclegan(data, out, settings, str(config) if config else "<options>")
        return
    from rac_core.training import TrainConfig, train

    settings = {"kind": kind, "preset": preset, "steps": 20_000 if steps is None else steps, "batch_size": 16 if batch_size is None else batch_size,
                "action_dim": action_dim, "device": device, "seed": seed, **extra}
    train_config = validate_model(TrainConfig, settings, str(config) if config else "<options>")
    datasets, prints = _datasets(data, train_config.n_future, train_config.action_dim)
    _report(train(train_config, datasets, out, fingerprint=prints), out)


def _train_cyclegan(data: list[Path], out: Path, settings: dict[str, Any], source: str) -> None:
    """``rac train --kind cyclegan``: the translator from the first --data folder's robot to the second's."""
    from rac_core.training.cyclegan import CycleGANTrainConfig, describe_robots, domain_robot, train_cyclegan
    from rac_core.validation import validate_model

    if len(data) != 2:
        fail(
            f"--kind cyclegan takes exactly two --data folders, the robot to translate (test-time, domain A) "
            f"then the robot whose look it takes (train-time, domain B); got {len(data)}"
        )
    config = validate_model(CycleGANTrainConfig, settings, source)
    robots = {"a": domain_robot(data[0], "A"), "b": domain_robot(data[1], "B")}
    console.print(f"cyclegan: {describe_robots(robots)} ({data[0]} -> {data[1]})", soft_wrap=True)
    result = train_cyclegan(config, data[0], data[1], out)
    console.print(
        f"{out}: cyclegan at step {result.step}, generator loss {result.losses['generators']:.4f}, "
        f"discriminator loss {result.losses['discriminators']:.4f}, {result.seconds_per_step:.3f} s/step; "
        f"checkpoint {result.checkpoint}",
        soft_wrap=True,
    )
    if result.quality is None:
        console.print(f"no held-out episodes in one of the folders (val_fraction {config.val_fraction}): no quality figures or grid", soft_wrap=True)
    else:
        console.print(f"held-out frames: {result.quality.describe()}; wrote {result.grid} and {out / 'quality.json'}", soft_wrap=True)


@app.command("finetune")
def finetune_command(
    checkpoint: Path = typer.Argument(..., help="Checkpoint of a trained world model."),
    data: list[Path] = typer.Option(..., "--data", "-d", help="Target-robot dataset folder."),
    out: Path = typer.Option(..., "--out", "-o", help="Run folder (an existing run there is resumed)."),
    steps: int = typer.Option(10_000, min=1),
    lr: float = typer.Option(1e-4, min=0.0),
    batch_size: int = typer.Option(10, min=1),
) -> None:
    """Few-shot transfer: continue training a checkpoint on a few target-robot episodes."""
    _use_threads()
    from rac_core.training import finetune, load_checkpoint

    source = load_checkpoint(checkpoint)
    datasets, prints = _datasets(data, int(source.config.get("n_future", 5)), int(source.config.get("action_dim", 2)))
    _report(finetune(checkpoint, datasets, out, steps=steps, lr=lr, batch_size=batch_size, fingerprint=prints), out)


def _named(values: list[str], what: str) -> dict[str, Path]:
    named = {}
    for value in values:
        name, sep, path = value.partition("=")
        if not sep or not name or not path:
            raise typer.BadParameter(f"{what} must be NAME=PATH, got {value!r}")
        named[name] = Path(path)
    return named


def _models_and_datasets(
    model: list[str], data: list[str], split: str, device: str, sample: bool, memory: bool = False
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The ``--model NAME=CHECKPOINT`` world models and the ``--data NAME=DIR`` datasets windowed to
    the models' (shared) prediction length and action size; with ``memory`` every robot-aware model
    gets a second row ``NAME+memory`` that fills uncovered pixels from the episode's world memory."""
    from rac_core.data import SequenceDataset
    from rac_core.training import load_checkpoint
    from rac_core.world_models.learned import LearnedWorldModel

    checkpoints = _named(model, "--model")
    configs = {name: load_checkpoint(path).config for name, path in checkpoints.items()}
    shapes = {(int(c.get("n_future", 5)), int(c.get("action_dim", 2))) for c in configs.values()}
    if len(shapes) != 1:
        raise ValueError(f"the models were trained on different (n_future, action_dim): {sorted(shapes)}")
    ((n_future, action_dim),) = shapes
    models: dict[str, Any] = {}
    for name, path in checkpoints.items():
        models[name] = LearnedWorldModel.from_checkpoint(path, device=device, sample=sample)
        if memory and models[name].spec.robot_aware:
            models[f"{name}+memory"] = models[name].filling_from_memory()
    datasets: dict[str, Any] = {
        name: SequenceDataset(path, n_past=1, n_future=n_future, action_dims=action_dim, split=split, world_memory=memory)
        for name, path in _named(data, "--data").items()
    }
    return models, datasets


MEMORY_HELP = "Also score each robot-aware model filling uncovered pixels from the episode's world memory (row NAME+memory)."


@evaluate_app.command("prediction")
def evaluate_prediction_command(
    model: list[str] = typer.Option(..., "--model", "-m", help="NAME=CHECKPOINT; repeat for each table row."),
    data: list[str] = typer.Option(..., "--data", "-d", help="NAME=DATASET_DIR; repeat for each table column."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for prediction.json, prediction.md and image grids."),
    samples: int = typer.Option(3, min=1, help="Best of K sampled futures (1: prior mean)."),
    split: str = typer.Option("all", help="Dataset split: all, train or val."),
    max_sequences: int | None = typer.Option(None, min=1, help="Score at most this many sequences per dataset."),
    memory: bool = typer.Option(False, "--memory", help=MEMORY_HELP),
    device: str = typer.Option("cpu"),
) -> None:
    """World-pixel PSNR / SSIM of models on datasets (the paper's Table 1), best of K samples."""
    _use_threads()
    from rac_core.eval.prediction import evaluate_prediction

    models, datasets = _models_and_datasets(model, data, split, device, sample=samples > 1, memory=memory)
    results = evaluate_prediction(models, datasets, out, samples=samples, max_sequences=max_sequences, device=device)
    console.print(results.to_markdown(), soft_wrap=True)


@evaluate_app.command("world-pixels")
def evaluate_world_pixels_command(
    model: list[str] = typer.Option(..., "--model", "-m", help="NAME=CHECKPOINT; repeat for each table row (a copy-the-start-frame row is added)."),
    data: list[str] = typer.Option(..., "--data", "-d", help="NAME=DATASET_DIR; repeat for each dataset."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for world_pixels.json and world_pixels.md."),
    margin: int = typer.Option(2, min=0, help="Pixels from the robot within which a seen pixel is 'near' rather than 'away'."),
    mask_margin: int | None = typer.Option(
        None, min=0, help="Grow the recorded masks by this many pixels for every row (default: the largest mask_margin of the models)."
    ),
    split: str = typer.Option("all", help="Dataset split: all, train or val."),
    max_sequences: int | None = typer.Option(None, min=1, help="Score at most this many sequences per dataset."),
    memory: bool = typer.Option(False, "--memory", help=MEMORY_HELP),
    device: str = typer.Option("cpu"),
) -> None:
    """World-pixel PSNR split by pixel set: seen at the start, disoccluded by the robot, near it, away from it."""
    _use_threads()
    from rac_core.eval.world_pixels import CopyStart, world_pixel_breakdown

    models, datasets = _models_and_datasets(model, data, split, device, sample=False, memory=memory)
    if mask_margin is None:
        mask_margin = max(m.spec.mask_margin for m in models.values())
    models["copy start frame"] = CopyStart()
    results = world_pixel_breakdown(models, datasets, out, margin=margin, mask_margin=mask_margin, max_sequences=max_sequences, device=device)
    console.print(results.to_markdown(), soft_wrap=True)


@evaluate_app.command("control")
def evaluate_control_command(
    run: list[str] = typer.Option(..., "--run", "-r", help="NAME=FOLDER of a finished control run (`rac control --out`); repeat; the first is the reference."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Also write the tables to this markdown file."),
) -> None:
    """Success with its 95% Wilson interval per run, and the first run against each other one on their shared instances (exact McNemar)."""
    from rac_core.eval.control_runs import compare_control_runs

    text = compare_control_runs(_named(run, "--run"))
    console.print(text, soft_wrap=True, markup=False)
    if out is not None:
        from rac_core.io import atomic_write_text

        atomic_write_text(out, text + "\n")


@app.command("control")
def control_command(
    config: Path = typer.Option(..., "--config", "-c", help="Controller YAML (robot, world model, cost, planner, cameras)."),
    task: str = typer.Option("push", help="Task kind: push, pick_place or a plugin's (see `rac plugins`)."),
    episodes: int = typer.Option(10, min=1, help="Number of episodes (instances seed, seed + 1, ...)."),
    seed: int = typer.Option(0, help="Seed of the first task instance."),
    out: Path = typer.Option(Path("runs/control"), "--out", "-o", help="Folder for episode JSON, GIFs and summary.json."),
    gifs: bool = typer.Option(True, "--gifs/--no-gifs", help="Write a GIF per episode with the goal overlaid."),
) -> None:
    """Run closed-loop visual MPC episodes in the MuJoCo tabletop (resumes finished episodes)."""
    _use_threads()
    from rac_core.build import build, build_task
    from rac_core.control.episodes import environment_for, run_episodes, summarise

    chosen = build_task(task)  # an unknown task fails before the controller is built
    controller = build(config)
    env = environment_for(controller, chosen)
    try:
        results = run_episodes(controller, env, chosen, episodes, seed=seed, out=out, gifs=gifs, label=task)
    finally:
        env.close()
        controller.close()
    summary = summarise(results)
    low, high = summary["success_ci95"]
    console.print(
        f"{out}: {summary['successes']}/{summary['episodes']} succeeded ({summary['success_rate']:.0%}, 95% CI "
        f"{low:.0%}-{high:.0%}); final distance mean {100 * summary['final_distance_mean']:.1f} cm; "
        f"{summary['planning_seconds_per_action']:.2f} s planning per action"
        + (f"; {summary['stopped']} ended by the stop rule" if "stopped" in summary else ""),
        soft_wrap=True,
    )


@app.command("drive")
def drive_command(
    config: Path = typer.Option(..., "--config", "-c", help="Controller YAML (robot, world model, cost, planner, cameras)."),
    goal: list[Path] = typer.Option(..., "--goal", "-g", help="Goal image (PNG), robot out of view; one per camera, in camera order."),
    steps: int = typer.Option(..., min=1, help="Actions to run."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for run.json and run.gif."),
    driver: str = typer.Option("sim", help="Driver kind: sim, or one a package registers under the rac.drivers entry points."),
    driver_config: Path | None = typer.Option(None, help="YAML mapping of keyword arguments for the driver's factory."),
    safety: Path | None = typer.Option(None, help="YAML safety limits (workspace box, max step, rate; see docs/hardware.md)."),
    sim_robot: str | None = typer.Option(None, help="Simulated robot kind (--driver sim; default: the controller's robot)."),
    sim_instance: int | None = typer.Option(None, min=0, help="Task instance the simulated robot starts in (--driver sim; default 0)."),
) -> None:
    """Run a controller on a robot driver (the MuJoCo tabletop by default) behind the safety layer."""
    _use_threads()
    from rac_core.hardware.drive import drive

    run = drive(config, goal, steps, out, driver, sim_robot, sim_instance, driver_config, safety)
    start, end = run.ee_poses[0], run.ee_poses[-1]
    moved = 100 * sum((a - b) ** 2 for a, b in zip(start[:3], end[:3])) ** 0.5
    console.print(
        f"{out}: {run.steps} action(s) on {run.driver} ({run.robot}), {run.clipped} clipped by the safety limits; "
        f"end effector moved {moved:.1f} cm; {sum(run.planning_seconds) / max(run.steps, 1):.2f} s planning per action"
        + ("; the stop rule saw the goal reached" if run.status == "goal reached" else ""),
        soft_wrap=True,
    )


@app.command("demo")
def demo_command(
    seed: int = typer.Option(0, help="Seed of data, training, planning and task instances (same seed: finished stages reused)."),
    runs: Path = typer.Option(Path("runs"), help="Runs folder: stages in RUNS/stages, the report in RUNS/<timestamp>/."),
    config: Path | None = typer.Option(None, "--config", "-c", help="YAML overriding the demo's embedded defaults."),
) -> None:
    """SO-101 -> Franka zero-shot transfer, end to end on a CPU: collect, train RA and VF+State, push, report."""
    _use_threads()
    from rac_core.experiments import load_transfer_config, run_experiment

    run_experiment(load_transfer_config(config, seed=seed), runs, "rac demo: zero-shot transfer from the SO-101 to the Franka", console)


@experiment_app.command("transfer")
def experiment_transfer_command(
    config: Path = typer.Option(Path("configs/transfer.yaml"), "--config", "-c", help="Experiment YAML (see docs/experiments.md)."),
    runs: Path = typer.Option(Path("runs"), help="Runs folder: stages in RUNS/stages, the report in RUNS/<timestamp>/."),
    seed: int | None = typer.Option(None, help="Override the config's seed."),
    preset: str | None = typer.Option(None, help="Override the network preset (cpu, or paper on a GPU)."),
    device: str | None = typer.Option(None, help="Override the training/planning device (cpu, cuda)."),
) -> None:
    """The paper's transfer tables: zero-shot prediction and control, multi-robot pretraining, few-shot, variants."""
    _use_threads()
    from rac_core.experiments import load_transfer_config, run_experiment

    experiment = load_transfer_config(config, seed=seed, train={"preset": preset, "device": device})
    run_experiment(experiment, runs, "rac experiment transfer", console)


@experiment_app.command("cost-isolation")
def experiment_cost_isolation_command(
    config: Path = typer.Option(Path("configs/cost_isolation.yaml"), "--config", "-c", help="Study YAML (see docs/experiments.md)."),
    out: Path = typer.Option(Path("runs/cost_isolation"), "--out", "-o", help="Folder for results.json, the plot, the report and each cost's episodes."),
    episodes: int | None = typer.Option(None, min=1, help="Override the number of task instances."),
) -> None:
    """Robot-aware vs pixel cost with ground-truth dynamics on the same push instances (resumable)."""
    _use_threads()
    from rac_core.eval.cost_isolation import load_study_config, run_cost_isolation

    results = run_cost_isolation(load_study_config(config, episodes=episodes), out)
    for name, r in results["costs"].items():
        low, high = r["success_ci95"]
        console.print(
            f"{name}: {r['successes']}/{r['episodes']} succeeded ({r['success_rate']:.0%}, 95% CI {low:.0%}-{high:.0%}); "
            f"final distance mean {100 * r['final_distance_mean']:.2f} cm; {r['planning_seconds_per_action']:.2f} s per planning step",
                soft_wrap=True,
        )
    console.print(f"wrote {out / 'results.json'}, {out / 'final_distances.png'} and {out / 'report.html'}")


@dataset_app.command("info")
def dataset_info_command(
    directory: Path = typer.Argument(..., help="Folder of HDF5 shards (or one shard)."),
    verify: bool = typer.Option(False, "--verify", help="Read every byte through the checksums."),
) -> None:
    """Summarise a dataset: episodes, frames, robots, image size, views, corrupt shards.

    Exits 1 when a shard is corrupt or there is no shard at all.
    """
    from rac_core.data import dataset_info

    info = dataset_info(directory, verify=verify)
    console.print(info.to_table())
    if info.corrupt:
        raise typer.Exit(1)
    if info.shards == 0:
        unfinished = f" ({len(info.partial)} unfinished temp file(s): a collection may be running)" if info.partial else ""
        fail(f"no dataset shards in {directory}{unfinished}")


def _image_size(value: str) -> tuple[int, int]:
    try:
        width, height = (int(x) for x in value.lower().split("x"))
    except ValueError:
        raise typer.BadParameter(f"expected WxH, e.g. 64x48, got {value!r}", param_hint="'--image-size'") from None
    if width < 1 or height < 1:
        raise typer.BadParameter(f"width and height must be positive, got {value!r}", param_hint="'--image-size'")
    return width, height


@dataset_app.command("import-robonet")
def dataset_import_robonet_command(
    src: list[Path] = typer.Argument(..., metavar="SRC", help="RoboNet folder (every *.hdf5 below it) or .hdf5 files."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder of HDF5 shards."),
    camera: int = typer.Option(0, min=0, help="Camera index to convert (cam{i}_video)."),
    image_size: str = typer.Option("64x48", "--image-size", help="Converted image size, WxH."),
    masks: str = typer.Option("none", help="Robot masks: 'none' (all False) or a folder of <file stem>.npz."),
    calibration: str = typer.Option("none", help="Camera calibration: 'none' or a camera JSON (rac calibrate)."),
    per_shard: int = typer.Option(50, min=1, help="Episodes per shard."),
    skip_bad: bool = typer.Option(False, "--skip-bad", help="Warn about and leave out unreadable files."),
) -> None:
    """Convert RoboNet trajectories (one HDF5 file each) into rac shards."""
    from rac_core.data.robonet import convert_robonet

    result = convert_robonet(
        src, out, camera=camera, image_size=_image_size(image_size), robot_masks=masks, calibration=calibration,
        episodes_per_shard=per_shard, skip_bad=skip_bad,
    )
    robots = ", ".join(f"{robot} {n}" for robot, n in sorted(result.robots.items()))
    skipped = f"; skipped {len(result.skipped)} unreadable file(s)" if result.skipped else ""
    console.print(
        f"{out}: wrote {len(result.shards)} shard(s), {result.episodes} episodes, {result.frames} frames ({robots}) "
        f"in {result.seconds:.1f} s{skipped}; masks: {result.masks}, calibration: {result.calibration}",
        soft_wrap=True,
    )
    if result.masks == "none":
        errors.print(
            "warning: no robot masks (all False): robot-aware training needs real masks (--masks DIR)", style="yellow", soft_wrap=True
        )


def _lerobot_extra() -> None:
    """Stop with one line naming the extra when pyarrow (needed for LeRobot's parquet files) is missing."""
    from rac_core.data.lerobot import MissingExtraError, require_pyarrow

    try:
        require_pyarrow()
    except MissingExtraError as exc:
        fail(str(exc))


@dataset_app.command("export")
def dataset_export_command(
    src: Path = typer.Argument(..., help="Folder of rac shards (every *.h5 below it) or one shard."),
    out: Path = typer.Argument(..., help="Dataset folder to create (must not exist yet)."),
    fmt: str = typer.Option(..., "--format", help="Export format: lerobot (a LeRobot v3.0 dataset)."),
    fps: int = typer.Option(10, min=1, help="Frames per second the episodes were recorded at."),
) -> None:
    """Export rac shards as a dataset of another format (LeRobot v3.0)."""
    if fmt != "lerobot":
        raise typer.BadParameter(f"unknown format {fmt!r}; rac exports: lerobot", param_hint="'--format'")
    _lerobot_extra()
    from rac_core.data.lerobot import export_lerobot

    result = export_lerobot(src, out, fps=fps)
    console.print(
        f"{out}: wrote a LeRobot v3.0 dataset of {result.episodes} episodes, {result.frames} frames from "
        f"{len(result.shards)} shard(s) in {result.seconds:.1f} s; robot {result.robot}, views {', '.join(result.views)}, {fps} fps",
        soft_wrap=True,
    )


def _calibration_arg(values: list[str]) -> str | dict[str, str]:
    if not values:
        return "auto"
    if len(values) == 1 and "=" not in values[0]:
        return values[0]
    pairs = [value.partition("=") for value in values]
    if any(not view or not sep or not path for view, sep, path in pairs):
        raise typer.BadParameter("expected auto, none, CAMERA.json or VIEW=CAMERA.json for each view", param_hint="'--calibration'")
    return {view: path for view, _, path in pairs}


@dataset_app.command("import-lerobot")
def dataset_import_lerobot_command(
    src: Path = typer.Argument(..., help="LeRobot dataset folder (with meta/info.json), v3.0 or v2.1."),
    out: Path = typer.Argument(..., help="Output folder of HDF5 shards."),
    state: str = typer.Option("observation.state", help="rac's ee_state (x, y, z, yaw, gripper): KEY or KEY:c1,...,c5 (indices or names)."),
    action: str = typer.Option("action", help="rac's actions (dx, dy, dz, dyaw, gripper): KEY or KEY:c1,...,c5."),
    joints: str | None = typer.Option(None, help="rac's joints: KEY[:columns] (default: observation.joints if present, else NaN)."),
    ee_pose: str | None = typer.Option(None, "--ee-pose", help="rac's ee_pose, 4 columns (default: observation.ee_pose, else ee_state's)."),
    gripper: str | None = typer.Option(None, help="rac's gripper, 1 column (default: observation.gripper, else ee_state's)."),
    camera: list[str] = typer.Option([], "--camera", help="Video or image feature to take as a view; repeat (default: all)."),
    image_size: str | None = typer.Option(None, "--image-size", help="Resize the views to WxH (default: the stored size)."),
    robot: str | None = typer.Option(None, help="Robot name (default: rac's metadata, else info.json robot_type)."),
    masks: str = typer.Option("auto", help="Robot masks: auto, dataset, none, or a folder of episode_XXXXXX.npz."),
    calibration: list[str] = typer.Option([], help="auto, none, CAMERA.json (one view) or VIEW=CAMERA.json per view (repeat)."),
    per_shard: int = typer.Option(50, min=1, help="Episodes per shard."),
) -> None:
    """Convert a LeRobot dataset into rac shards (what `rac train` reads)."""
    _lerobot_extra()
    from rac_core.data.lerobot import ColumnSpec, LerobotMapping, import_lerobot

    optional = {name: ColumnSpec.parse(value) if value else None for name, value in (("joints", joints), ("ee_pose", ee_pose), ("gripper", gripper))}
    mapping = LerobotMapping(ee_state=ColumnSpec.parse(state), actions=ColumnSpec.parse(action), cameras=tuple(camera) or None, **optional)
    result = import_lerobot(
        src, out, mapping=mapping, image_size=_image_size(image_size) if image_size else None, robot=robot, masks=masks,
        calibration=_calibration_arg(calibration), episodes_per_shard=per_shard,
    )
    console.print(
        f"{out}: wrote {len(result.shards)} shard(s), {result.episodes} episodes, {result.frames} frames of {result.robot} "
        f"from LeRobot {result.codebase_version} in {result.seconds:.1f} s; views {', '.join(result.views)}; "
        f"masks: {result.masks}, calibration: {result.calibration}",
        soft_wrap=True,
    )
    console.print("mapping: " + ", ".join(f"{field} <- {where}" for field, where in result.mapping.items()), soft_wrap=True)
    if result.masks == "none":
        errors.print(
            "warning: no robot masks (all False): robot-aware training needs real masks (--masks DIR)", style="yellow", soft_wrap=True
        )


@robot_app.command("show")
def robot_show_command(
    kind: str = typer.Argument(..., help="Robot kind (see `rac plugins`)."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for one PNG per view (<view>.png)."),
    variant: Path | None = typer.Option(None, help="YAML robot variant (colour, link_scale)."),
    scene: Path | None = typer.Option(None, help="YAML scene config whose cameras are the views (default: front and side)."),
    scale: int = typer.Option(6, min=1, help="Nearest-neighbour upscaling of the PNGs."),
) -> None:
    """Render a robot at home: torch mask over MuJoCo's image and segmentation outline; the IoU per view."""
    _use_threads()
    from rac_core.eval.robot_show import show_robot
    from rac_core.sim.scene import SceneConfig
    from rac_core.validation import load_model_file
    from rac_core.yaml_files import read_yaml_mapping

    scene_config = load_model_file(SceneConfig, scene, "scene config") if scene else None
    variant_fields = read_yaml_mapping(variant, "robot variant", allow_empty=False) if variant else None
    for report in show_robot(kind, out, variant_fields, scene_config, scale):
        console.print(report.describe(), soft_wrap=True)


@robot_app.command("train-dynamics")
def robot_train_dynamics_command(
    robot: str = typer.Option(..., help="Robot kind the episodes show (see `rac plugins`)."),
    data: list[Path] = typer.Option(..., "--data", "-d", help="Folder of HDF5 shards (or a shard); repeat to add more."),
    out: Path = typer.Option(..., "--out", "-o", help="Weights file to write (atomically), e.g. pr.pt."),
    steps: int = typer.Option(3000, min=1, help="Optimizer steps."),
    horizon: int = typer.Option(5, min=1, help="Steps each training window is unrolled over (1: one-step)."),
    batch_size: int = typer.Option(256, min=1),
    lr: float = typer.Option(1e-3, min=0.0, help="Initial learning rate (Adam, cosine decay)."),
    hidden: list[int] = typer.Option([128, 128], help="Hidden layer widths of the MLP; repeat for more layers (--hidden 256 --hidden 256)."),
    val_fraction: float = typer.Option(0.1, min=0.0, max=0.99, help="Share of episodes held out and scored."),
    variant: Path | None = typer.Option(None, help="YAML robot variant the episodes were recorded with."),
    seed: int = typer.Option(0),
) -> None:
    """Fit a learned robot dynamics P_r (joint step MLP) to recorded episodes of one robot."""
    _use_threads()
    from rac_core.build import registered_spec
    from rac_core.robot.dynamics_training import DynamicsTrainConfig, fit_dynamics, read_transitions
    from rac_core.robot.learned_dynamics import save_dynamics
    from rac_core.validation import validate_model
    from rac_core.yaml_files import read_yaml_mapping

    if out.is_dir():
        fail(f"--out {out} is a directory; give the weights file to write, e.g. {out / 'pr.pt'}")
    settings = {"steps": steps, "horizon": horizon, "batch_size": batch_size, "lr": lr, "hidden": tuple(hidden), "val_fraction": val_fraction,
                "seed": seed}
    config = validate_model(DynamicsTrainConfig, settings, "<options>")
    variant_fields = read_yaml_mapping(variant, "robot variant", allow_empty=False) if variant else None
    spec, robot_variant = registered_spec(robot, variant_fields)
    train, val = read_transitions(data, spec, robot_variant).split(config.val_fraction, config.seed)
    dynamics, report = fit_dynamics(spec, train, config, variant=robot_variant, val=val)
    save_dynamics(out, dynamics)
    held_out = (
        f"; held-out ee error {report.val_ee_error_mm[0]:.2f} mm after 1 step, "
        f"{report.val_ee_error_mm[-1]:.2f} mm after {len(report.val_ee_error_mm)} ({val.episodes} episodes)"
        if val is not None and report.val_ee_error_mm else "; no held-out episodes"
    )
    console.print(
        f"{out}: P_r for {robot!r} from {report.episodes} episodes ({report.windows} windows), {report.steps} steps "
        f"in {report.seconds:.0f} s, loss {report.loss:.4f}{held_out}",
        soft_wrap=True,
    )
    if report.constant_inputs:
        errors.print(
            f"warning: never varied in the training episodes, so the model has not learned their effect: "
            f"{', '.join(report.constant_inputs)}",
            style="yellow", soft_wrap=True,
        )

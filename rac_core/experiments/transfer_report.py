"""The transfer experiment's report: success table, prediction table, episode frames and GIFs,
predicted-vs-true rollouts (Markdown + self-contained HTML via :class:`rac_core.eval.report.Report`)."""

from __future__ import annotations

import json
import platform
import subprocess
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rac_core.eval.control_runs import paired_counts, read_control_run
from rac_core.eval.report import Report
from rac_core.experiments.transfer import TransferResults

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from rac_core.experiments.transfer_config import TransferConfig

__all__ = [
    "write_transfer_report",
    "summary_lines",
    "success_rows",
    "prediction_rows",
    "machine_line",
    "plot_success_rates",
    "plot_world_psnr",
    "paired_rows",
]

_METRIC_LABELS = {"world_psnr": "world PSNR (dB)", "world_ssim": "world SSIM", "zeroed_psnr": "PSNR, robot zeroed (paper's variant, dB)"}
_EXAMPLES = 2  # episodes shown per controller


def machine_line() -> str:
    """``<date> · <commit> · <cpu count>-core <machine> · torch <version>`` for result records."""
    import os

    import torch

    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True, cwd=Path(__file__).parent
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown commit"
    device = torch.cuda.get_device_name(0) if torch.cuda.is_available() else f"{os.cpu_count()}-core {platform.machine()} CPU"
    return f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC · {commit} · {device} · torch {torch.__version__}"


def success_rows(results: TransferResults, section: str = "control") -> list[list[str]]:
    """Rows of a control table (``control`` or ``pick_place``): controller (and views), robot,
    successes, rate [95% CI], final distance, closest distance, seconds."""
    rows = []
    for row in getattr(results, section):
        low, high = row["success_ci95"]
        label = row["controller"] + (f", {row['views']} view{'s' if row['views'] > 1 else ''}" if "views" in row else "")
        rows.append([
            label,
            row["robot"],
            f"{row['successes']}/{row['episodes']}",
            f"{row['success_rate']:.0%} [{low:.0%}, {high:.0%}]",
            f"{100 * row['final_distance_mean']:.1f} (from {100 * row['start_distance_mean']:.1f})",
            f"{100 * row['closest_distance_mean']:.1f}" if "closest_distance_mean" in row else "-",  # not in rows of older runs
            f"{row['planning_seconds_per_action']:.1f}",
        ])
    return rows


SUCCESS_HEADER = ["controller (model/cost)", "robot", "successes", "rate [95% CI]", "final distance, cm (start)", "closest, cm",
                  "planning s/action"]
PAIRED_HEADER = ["robot", "task", "RA/RA vs", "instances", "both", "RA/RA only", "other only", "neither", "exact McNemar p"]
REFERENCE = "RA/RA"  # the controller every other one is tested against, on the same instances


def paired_rows(rows: list[dict]) -> list[list[str]]:
    """RA/RA against every other controller of the same robot and task (and view count), on the
    instances both ran: the 2 x 2 counts and the exact McNemar p of the discordant pairs."""
    out = []
    for ref in (r for r in rows if r["controller"] == REFERENCE):
        task = f"pick-and-place, {ref['views']} view(s)" if "views" in ref else ref.get("task", "push")
        first = read_control_run(Path(ref["folder"])).outcomes()
        for other in rows:
            if other is ref or other["robot"] != ref["robot"] or other.get("views") != ref.get("views"):
                continue
            c = paired_counts(first, read_control_run(Path(other["folder"])).outcomes())
            out.append([ref["robot"], task, other["controller"], str(c.instances), str(c.both), str(c.only_first), str(c.only_second), str(c.neither),
                        f"{c.p:.3g}"])
    return out


def prediction_rows(results: TransferResults, metric: str) -> tuple[list[str], list[list[str]]]:
    """Header and rows (model x evaluation dataset, mean ± std) of one prediction metric."""
    scores = results.prediction["scores"][metric]
    columns = list(results.prediction["sequences"])
    rows = [[model, *(f"{per[c]['mean']:.3f} ± {per[c]['std']:.3f}" for c in columns)] for model, per in scores.items()]
    return ["model", *columns], rows


def write_transfer_report(results: TransferResults, folder: Path, title: str, minutes: float) -> tuple[Path, Path]:
    """Write ``report.md``, ``report.html`` and ``results.json`` into ``folder``."""
    config = results.config
    report = Report(title, folder)
    report.paragraph(
        f"World models trained on **{', '.join(config.source)}** random-policy data only, transferred zero-shot to "
        f"**{', '.join(config.targets) or 'no target'}** (no target data, no training). "
        f"{config.collect.episodes} training episodes per robot, `{config.train.preset}` preset, {config.train.steps} steps per model; "
        f"{minutes:.1f} min in all. {machine_line()}."
    )
    if results.control:
        control = config.control
        assert control is not None
        planner = ", ".join(f"{k} {v}" for k, v in control.planner.items())
        report.heading("Zero-shot control")
        fields = {k: v for k, v in control.task_fields.items() if k not in ("kind", "steps")}
        if control.task_name != "push" or fields:
            given = f" with {', '.join(f'`{k}: {v}`' for k, v in fields.items())}" if fields else ""
            report.paragraph(f"Task `{control.task_name}`{given}: {_task_description(control.task_name)}.")
        header, rows = SUCCESS_HEADER, success_rows(results)
        caption = (f"{control.task_name}, {control.episodes} episodes per controller on the same instances "
                   f"({_instances(config, control.instance_seed, control.episodes)}); planner: {planner}")
        if control.stop is not None:
            caption += f"; every controller stops once its observed world error is {control.stop.ratio:g} of its largest"
        if control.paper:
            header = [*header, "paper"]
            rows = [[*cells, control.paper.get(row["controller"], "-")] for cells, row in zip(rows, results.control)]
            caption += "; paper: the paper's figure for that controller (its own setting and instances)"
        report.table(header, rows, caption=caption)
        report.figure(plot_success_rates(results.control, f"zero-shot {control.task_name}"), "success_control", caption="success rate with its 95% Wilson interval")
        for row in (r for r in results.control if "translator" in r):
            _translator(report, row)
    if results.pick_place:
        pp = config.pick_place
        assert pp is not None
        planner = ", ".join(f"{k} {v}" for k, v in pp.planner.items())
        report.heading("Zero-shot pick-and-place")
        report.paragraph(
            f"5-D world models trained on {pp.episodes} {', '.join(config.source)} grasping episodes per robot (main and side view); "
            f"three goals (pick, lift, place), 5 actions each; success: block within 2.5 cm of the place goal; "
            f"`ra` cost with ee_weight {pp.ee_weight}; 2 views: the `{pp.view_cost['kind']}` cost over the main and the side camera."
        )
        rows = [[*row, f"{r['lifted']}/{r['episodes']}" if "lifted" in r else "-"] for row, r in zip(success_rows(results, "pick_place"), results.pick_place)]
        report.table([*SUCCESS_HEADER, "block lifted"], rows,
                     caption=f"{pp.control_episodes} episodes per controller and view count on the same instances "
                             f"({_instances(config, pp.instance_seed, pp.control_episodes)}); planner: {planner}")
        report.figure(plot_success_rates(results.pick_place, "zero-shot pick-and-place"), "success_pick_place", caption="success rate with its 95% Wilson interval")
        shown = set()  # one translator serves a target's 1- and 2-view rows
        for row in (r for r in results.pick_place if "translator" in r and r["translator"]["folder"] not in shown):
            shown.add(row["translator"]["folder"])
            _translator(report, row, "pick-and-place")
    paired = paired_rows([*results.control, *results.pick_place])
    if paired:
        report.heading("Paired comparisons")
        report.table(PAIRED_HEADER, paired, caption="the same instances for both controllers; two-sided exact McNemar test on the instances only one of them solved")
    report.heading("Prediction (world pixels only)")
    for metric, label in _METRIC_LABELS.items():
        if metric in results.prediction["scores"]:
            header, rows = prediction_rows(results, metric)
            report.table(header, rows, caption=f"{label}, best of {results.prediction['samples']}, mean ± std over sequences")
    if "world_psnr" in results.prediction["scores"]:
        report.figure(plot_world_psnr(results.prediction["scores"]["world_psnr"]), "world_psnr", caption="world PSNR per evaluation dataset (mean ± std)")
    _rollout_grids(report, Path(results.prediction_folder), list(results.prediction["scores"].get("world_psnr", results.models)))
    for row in [*results.control, *results.pick_place]:
        _episodes(report, row)
    report.heading("Stages")
    report.table(["stage", "reused", "minutes", "folder"], [[s["stage"], "yes" if s["reused"] else "no", f"{s['minutes']:.1f}", s["folder"]] for s in results.stages])
    paths = report.write()
    from rac_core.io import atomic_write_text

    atomic_write_text(folder / "results.json", json.dumps(results.model_dump(mode="json"), indent=1))
    return paths


def plot_success_rates(rows: list[dict], title: str) -> "Figure":
    """Bar per controller row (``controller``, ``robot``, ``success_rate``, ``success_ci95``, and
    ``views`` for pick-and-place) with its 95 % interval as an error bar."""
    from matplotlib.figure import Figure

    # long labels such as "VF+State (so101+ur5)/Pixel" wrap before their training set
    labels = [
        r["controller"].replace(" (", "\n(") + (f"\n{r['views']} view(s)" if "views" in r else "") + f"\n{r['robot']}: {r['successes']}/{r['episodes']}"
        for r in rows
    ]
    rates = np.array([100 * r["success_rate"] for r in rows])
    ci = np.array([[100 * r["success_ci95"][0] for r in rows], [100 * r["success_ci95"][1] for r in rows]])
    figure = Figure(figsize=(max(4.0, 1.3 * len(rows) + 1.5), 3.6))
    axes = figure.add_subplot()
    x = np.arange(len(rows))
    axes.bar(x, rates, color="#4a7ab5", yerr=np.abs(ci - rates), capsize=4)
    axes.set_xticks(x, labels, fontsize=8)
    axes.set_ylim(0, 100)
    axes.set_ylabel("success (%)")
    axes.set_title(title)
    axes.grid(axis="y", alpha=0.3)
    figure.tight_layout()
    return figure


def plot_world_psnr(scores: dict[str, dict[str, dict[str, float]]]) -> "Figure":
    """Grouped bars: world PSNR (mean ± std) of every model (``scores[model][dataset]``) per evaluation dataset."""
    from matplotlib.figure import Figure

    models = list(scores)
    columns = list(next(iter(scores.values())))
    width = 0.8 / max(1, len(models))
    figure = Figure(figsize=(max(5.0, 1.2 * len(columns) * max(1, len(models)) / 2 + 2), 3.6))
    axes = figure.add_subplot()
    x = np.arange(len(columns))
    for i, model in enumerate(models):
        means = [scores[model][c]["mean"] for c in columns]
        stds = [scores[model][c]["std"] for c in columns]
        axes.bar(x + (i - (len(models) - 1) / 2) * width, means, width, yerr=stds, capsize=2, label=model)
    axes.set_xticks(x, columns, fontsize=8)
    low = min(scores[m][c]["mean"] - scores[m][c]["std"] for m in models for c in columns)
    axes.set_ylim(bottom=max(0.0, low - 3))
    axes.set_ylabel("world PSNR (dB)")
    axes.legend(fontsize=7, ncol=2)
    axes.grid(axis="y", alpha=0.3)
    figure.tight_layout()
    return figure


def summary_lines(results: TransferResults, title: str) -> list[str]:
    """One line per figure (each controller's success rate, each model's world PSNR per dataset)
    with date, commit and machine, for an experiment's results file."""
    stamp = machine_line()
    push = results.config.control.task_name if results.config.control else ""
    lines = []
    for row in [*results.control, *results.pick_place]:
        low, high = row["success_ci95"]
        task = f"pick_place, {row['views']} view(s)" if "views" in row else push
        lines.append(
            f"- {stamp} · {title} · {row['controller']} on {row['robot']} {task}: "
            f"{row['successes']}/{row['episodes']} ({row['success_rate']:.0%}, 95% CI {low:.0%}-{high:.0%})"
        )
    for model, per in results.prediction["scores"].get("world_psnr", {}).items():
        cells = ", ".join(f"{column} {score['mean']:.2f}" for column, score in per.items())
        lines.append(f"- {stamp} · {title} · world PSNR (dB) of {model}: {cells}")
    return lines


def _rollout_grids(report: Report, folder: Path, results_models: list[str]) -> None:
    """The prediction stage's predicted-vs-true grids, one per evaluation dataset."""
    import imageio.v3 as iio

    grids = sorted((folder / "grids").glob("*_00.png"))
    if not grids:
        return
    report.heading("Predicted vs true rollouts", level=3)
    models = ", ".join(results_models)
    report.paragraph(f"Rows: true frames, true robot masks, then each model's 5-step prediction from the first frame ({models}).")
    for path in grids:
        report.image(iio.imread(path)[..., :3], f"rollout_{path.stem}", caption=path.stem.removesuffix("_00"), scale=2)


def _episodes(report: Report, row: dict) -> None:
    """Start / goal / end frames and the GIF of the first episodes of one controller."""
    from rac_core.control.episodes import episode_gif_frames, load_frames

    folder = Path(row["folder"])
    paths = sorted(folder.glob("episode-*.npz"))[:_EXAMPLES]
    if not paths:
        return
    other = row.get("task", "push") if "views" not in row else "pick_place"
    task = f" (pick-and-place, {row['views']} view(s))" if "views" in row else ("" if other == "push" else f" ({other})")
    goal_caption = "goal (object only)" if other in ("push", "pick_place") else "goal"
    report.heading(f"{row['controller']} on {row['robot']}{task}", level=3)
    for path in paths:
        episode = json.loads(path.with_suffix(".json").read_text())
        pictures = load_frames(path)
        start, end = pictures.frames[0], pictures.frames[-1]
        goal = pictures.goals[pictures.goal_index[-1]]
        outcome = "success" if episode["success"] else "failure"
        name = f"{row['robot']}_{row['controller']}{'_pp' + str(row['views']) if 'views' in row else ''}_{path.stem}".replace("/", "-").replace("+", "plus")
        report.gallery(
            [(_row_of_views(start), "start"), (_row_of_views(goal), goal_caption), (_row_of_views(end), f"end: {outcome}, {100 * episode['final_distance']:.1f} cm")],
            name,
            scale=4,
        )
        report.gif(episode_gif_frames(pictures, scale=1), f"{name}_gif", caption=f"{path.stem}: observation with the goal blended in | goal", scale=4, fps=3)


def _translator(report: Report, row: dict, task: str = "push") -> None:
    """What the CycleGAN baseline's translator for ``task`` used and how well it translates, with its grid."""
    translator = row["translator"]
    text = (f"{row['controller']} on {row['robot']} ({task}): its translator saw {translator['target_frames']} {row['robot']} frames "
            f"({translator['target_episodes']} episodes) besides the source training data")
    quality = translator.get("quality")
    if quality:
        psnr = "inf" if quality["world_psnr_db"] is None else f"{quality['world_psnr_db']:.2f}"
        text += (f"; on {quality['frames']} held-out frames the scene is kept at {psnr} dB world PSNR, and the robot's colours "
                 f"come {quality['robot_colour_distance']:.4f} from the source robot's (Frechet distance in RGB; untranslated: "
                 f"{quality['robot_colour_distance_untranslated']:.4f})")
    report.paragraph(text + ".")
    grid = translator.get("grid")
    if grid and Path(grid).is_file():
        import imageio.v3 as iio

        name = f"translation_{row['robot']}_{task}"
        report.image(iio.imread(grid)[..., :3], name, caption="held-out frames: input | translated | reconstructed", scale=4)


def _instances(config: TransferConfig, instance_seed: int | None, episodes: int) -> str:
    """``seeds A-B``: the task instances of a control section (from the experiment's seed unless given)."""
    first = config.first_instance(instance_seed)
    return f"seeds {first}-{first + episodes - 1}"


def _task_description(name: str) -> str:
    """The registered one-line description of task ``name`` (its name when it has none)."""
    from rac_core.plugins import get_registry

    return get_registry().get("task", name).description or name


def _row_of_views(images: np.ndarray) -> np.ndarray:
    """[V, H, W, 3] -> [H, V * W, 3]."""
    return np.concatenate(list(images), axis=1)

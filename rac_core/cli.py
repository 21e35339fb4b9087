"""The ``rac`` command: a thin layer over library functions."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from rac_core.config import ConfigError, config_schema, load_config
from rac_core.plugins import get_host

app = typer.Typer(help="rac: robot-aware visual control.", no_args_is_help=True, add_completion=False)
config_app = typer.Typer(help="Validate configs and print their schema.", no_args_is_help=True)
app.add_typer(config_app, name="config")

console = Console()
errors = Console(stderr=True)


@app.command("plugins")
def plugins_command(
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Show full tracebacks of failed plugins."),
) -> None:
    """List installed plugins and the kinds they register."""
    host = get_host()
    table = Table(title="rac plugins")
    for column in ("kind", "name", "plugin", "distribution", "version", "status"):
        table.add_column(column)
    for info in host.plugins:
        if info.status != "loaded":
            status = info.status if info.error is None else f"[red]{info.status}[/red]: {info.error}"
            table.add_row("-", "-", info.name, info.distribution, info.version, status)
            continue
        if not info.kinds:
            table.add_row("-", "-", info.name, info.distribution, info.version, "loaded (registers nothing)")
        for component, name in info.kinds:
            description = host.registry.get(component, name).description
            status = "ok" + (f" - {description}" if description else "")
            table.add_row(component, name, info.name, info.distribution, info.version, status)
    console.print(table)
    if verbose:
        for info in host.failed():
            errors.print(f"[bold]{info.name}[/bold] ({info.distribution} {info.version}):\n{info.details}")


@config_app.command("validate")
def config_validate(file: Path = typer.Argument(..., help="YAML config file.")) -> None:
    """Check a controller config against the installed kinds."""
    try:
        cfg = load_config(file)
    except ConfigError as exc:
        errors.print(f"[red]{exc}[/red]", highlight=False)
        raise typer.Exit(1) from None
    kinds = ", ".join(f"{c}={getattr(cfg, c).kind}" for c in ("robot", "world_model", "cost", "planner"))
    console.print(f"{file}: valid ({kinds}; {len(cfg.cameras)} camera(s))", highlight=False)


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
        errors.print(f"[red]calibration failed: {exc}[/red]", highlight=False)
        raise typer.Exit(1) from None
    centre = ", ".join(f"{v:.3f}" for v in result.camera.center)
    console.print(
        f"wrote {out}: {len(result.residuals_px)} points, reprojection RMSE {result.rmse_px:.2f} px, "
        f"max {result.residuals_px.max():.2f} px; camera centre ({centre}) m",
        highlight=False,
    )


def main() -> None:  # pragma: no cover - console entry point
    app()

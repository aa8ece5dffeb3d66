"""``liquifab sweep`` and ``liquifab compare`` (registered on the main app by :func:`register_report_commands`)."""

from pathlib import Path
from typing import Annotated

import typer

from bricks.errors import LiquifabError

__all__ = ["register_report_commands"]


def _sweep(file: Path, output: Path, volume: str | None, radius: str | None, brick: str | None, marks: bool) -> None:
    from rich.console import Console
    from rich.table import Table

    from liquifab.output import staged_output
    from liquifab.project import load_project
    from liquifab.report.sweep import parse_range, run_sweep, write_sweep

    if (volume is None) == (radius is None):
        raise LiquifabError("sweep: give exactly one of --volume START:STOP:N or --radius START:STOP:N")
    parameter, text = ("volume", volume) if volume is not None else ("radius", radius)
    values = parse_range(text, f"--{parameter}")
    project = load_project(file)
    names = [b.name for b in project.bricks]
    if brick is None:
        if len(names) > 1:
            raise LiquifabError(f"--brick: the project has several bricks ({', '.join(names)}); choose one")
        chosen = project.bricks[0]
    else:
        if brick not in names:
            raise LiquifabError(f"--brick: no brick {brick!r} (bricks: {', '.join(names)})")
        chosen = project.bricks[names.index(brick)]
    console = Console()

    def progress(k, value, row):
        if row is None:
            console.print(f"[bold]{parameter} {k + 1}/{len(values)}[/bold]: {value:g} …", highlight=False)
        else:
            console.print(f"  {'ok' if row['converged'] else 'no solution'}: {row.get('reason', '')}", highlight=False)

    result = run_sweep(chosen.spec, project.solver, parameter, values, progress=progress, marks=marks)
    with staged_output(output) as staging:
        paths = write_sweep(staging, result, source=str(file))
    table = Table(title=f"sweep over {parameter}: wrote {', '.join(p.name for p in paths)} to {output}",
                  title_justify="left")
    for column in (parameter, "solved", "H 1/mm", "wall min–max mm"):
        table.add_column(column)
    for row in result.rows:
        wall = ("—" if row.get("thickness_min_mm") is None else
                f"{row['thickness_min_mm']:.3g}–{row['thickness_max_mm']:.3g}")
        H = "—" if row.get("mean_curvature_per_mm") is None else f"{row['mean_curvature_per_mm']:.4g}"
        table.add_row(f"{row['value']:g}", "yes" if row["converged"] else "no", H, wall)
    console.print(table)
    for name, value in result.marks.items():
        console.print(f"{name}: {value:.6g} mm³", highlight=False)


def _compare(scan: Path, model_dir: Path, output: Path | None, brick: str | None) -> None:
    from rich.console import Console
    from rich.table import Table

    from liquifab.output import staged_output
    from liquifab.report.compare import compare, load_scan, write_compare_outputs
    from liquifab.report.model import read_model

    model = read_model(model_dir, brick)
    vertices, faces = load_scan(scan)
    result = compare(vertices, faces, model)
    output = output or scan.with_name(f"{scan.stem}-compare")
    with staged_output(output) as staging:
        paths = write_compare_outputs(staging, result, scan_name=scan.name)
    summary = result.summary()
    ext = summary["external_surface"]
    console = Console()
    table = Table(title=f"{scan.name} against {model_dir}: wrote {', '.join(p.name for p in paths)} to {output}",
                  title_justify="left")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    a = summary["alignment"]
    table.add_row("alignment RMS (mm)", f"{a['rms_mm']:.3f}")
    table.add_row("rotation applied (deg)", f"{a['rotation_deg']:.3f}")
    table.add_row("translation applied (mm)", ", ".join(f"{v:.3f}" for v in a["translation_mm"]))
    if ext.get("points"):
        table.add_row("external surface: max |deviation| (mm)", f"{ext['max_abs_mm']:.3f}")
        table.add_row("external surface: mean |deviation| (mm)", f"{ext['mean_abs_mm']:.3f}")
        table.add_row("external surface: RMS deviation (mm)", f"{ext['rms_mm']:.3f}")
    for circle in summary["pinning_circles"]:
        table.add_row(f"pinning circle {circle['face']} (r {circle['radius_mm']:.1f}): mean / max |d| (mm)",
                      f"{circle['mean_signed_mm']:+.3f} / {circle['max_abs_mm']:.3f}")
    console.print(table)
    if "warning" in summary:
        console.print(f"[yellow]warning[/yellow]: {summary['warning']}", highlight=False)


def register_report_commands(app: typer.Typer) -> None:
    """Add ``sweep`` and ``compare`` to the ``liquifab`` app (errors and exit codes as in :mod:`liquifab.cli`)."""
    from liquifab.cli_common import DebugOption, FileArgument, OutOption, guarded

    @app.command()
    def sweep(file: FileArgument, output: OutOption,
              volume: Annotated[str | None, typer.Option("--volume", metavar="START:STOP:N",
                                                         help="Liquid volumes to solve, mm³ (N evenly spaced).")] = None,
              radius: Annotated[str | None, typer.Option("--radius", metavar="START:STOP:N", help=(
                  "Outer radius r_out of every ring, mm (ring thickness kept; r for the sheet model)."))] = None,
              brick: Annotated[str | None, typer.Option("--brick", help="Brick to sweep (needed with several).")] = None,
              marks: Annotated[bool, typer.Option("--marks/--no-marks", help=(
                  "Find and mark the closing and uniform-thickness volumes (volume sweep of a shell)."))] = True,
              debug: DebugOption = False) -> None:
        """Solve one brick over a series of volumes or ring radii: sweep.csv, sweep.json, sweep.png."""
        guarded(debug, lambda: _sweep(file, output, volume, radius, brick, marks))

    @app.command()
    def compare(scan: Annotated[Path, typer.Argument(help="3D scan of the fabricated brick (STL, PLY, OBJ).",
                                                     metavar="SCAN", show_default=False)],
                model: Annotated[Path, typer.Option("--model", help=(
                    "Output folder of a solve/build (holding solution.ply, or solutions/<brick>/)."), show_default=False)],
                output: Annotated[Path | None, typer.Option("--output", "-o", help=(
                    "Output folder (default: <SCAN without suffix>-compare next to the scan)."), show_default=False)] = None,
                brick: Annotated[str | None, typer.Option("--brick", help="Brick of a several-brick build.")] = None,
                debug: DebugOption = False) -> None:
        """Align a 3D scan to the solved model and report the deviation (compare.json, deviation.png)."""
        guarded(debug, lambda: _compare(scan, model, output, brick))

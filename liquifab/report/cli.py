"""``liquifab sweep`` and ``liquifab compare`` (registered on the main app by :func:`register_report_commands`)."""

from pathlib import Path
from typing import Annotated

import typer

from bricks.errors import LiquifabError

__all__ = ["register_report_commands"]


def _sweep(file: Path, output: Path, volume: str | None, radius: str | None, brick: str | None, marks: bool,
           scheduler: str | None = None) -> None:
    from rich.console import Console
    from rich.table import Table

    from liquifab.compute import resolve_settings
    from liquifab.output import staged_output
    from liquifab.project import load_project
    from liquifab.report.sweep import parse_range, run_sweep, write_sweep
    from liquifab.result_cache import open_cache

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

    def progress(k, value, row):  # a line per point as it is done (the progress bar shows the rest)
        if row is not None:
            console.print(f"[bold]{parameter} {k + 1}/{len(values)}[/bold] {value:g}: "
                          f"{'ok' if row['converged'] else 'no solution'}: {row.get('reason', '')}", highlight=False)

    compute = resolve_settings(project.compute, scheduler)
    result = run_sweep(chosen.spec, project.solver, parameter, values, progress=progress, marks=marks,
                       compute=compute, console=console)
    with staged_output(output) as staging:
        paths = write_sweep(staging, result, source=str(file), cache=open_cache(compute.cache))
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


def _mismatch(result, model, model_dir: Path) -> dict | None:
    """The density mismatch that best explains the scan's deviation, when the build wrote the brick's response
    (``mismatch-<brick>.npy``, the tolerance stage); None otherwise."""
    import numpy as np

    from liquifab.report.compare import mismatch_explanation

    field = Path(model_dir) / f"mismatch-{model.name}.npy"
    if not field.is_file():  # a lone brick's solution sits at the top, under whatever name the project gave it
        lone = sorted(Path(model_dir).glob("mismatch-*.npy")) if not (Path(model_dir) / "solutions").is_dir() else []
        if len(lone) != 1:
            return None
        field = lone[0]
    return mismatch_explanation(result, model, np.load(field, allow_pickle=False))


def _compare(scan: Path, model_dir: Path, output: Path | None, brick: str | None) -> None:
    from rich.console import Console
    from rich.table import Table

    from liquifab.output import staged_output
    from liquifab.report.compare import compare, load_scan, write_compare_outputs
    from liquifab.report.model import read_model

    model = read_model(model_dir, brick)
    vertices, faces = load_scan(scan)
    result = compare(vertices, faces, model)
    mismatch = _mismatch(result, model, model_dir)
    output = output or scan.with_name(f"{scan.stem}-compare")
    with staged_output(output) as staging:
        paths = write_compare_outputs(staging, result, scan_name=scan.name, mismatch=mismatch)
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
    if mismatch is not None:
        table.add_row("density mismatch explaining the sag (kg/m³)", f"{mismatch['mismatch_kg_m3']:.3g}")
        table.add_row("  gravity direction (model frame)", ", ".join(f"{v:+.2f}" for v in mismatch["gravity_direction"]))
        table.add_row("  deviation explained", f"{100 * mismatch['explained_fraction']:.1f} %")
        table.add_row("  RMS deviation left (mm)", f"{mismatch['rms_after_mm']:.3f}")
    console.print(table)
    if "warning" in summary:
        console.print(f"[yellow]warning[/yellow]: {summary['warning']}", highlight=False)


def register_report_commands(app: typer.Typer) -> None:
    """Add ``sweep`` and ``compare`` to the ``liquifab`` app (errors and exit codes as in :mod:`liquifab.cli`)."""
    from liquifab.cli_common import DebugOption, FileArgument, OutOption, SchedulerOption, guarded

    @app.command()
    def sweep(file: FileArgument, output: OutOption,
              volume: Annotated[str | None, typer.Option("--volume", metavar="START:STOP:N",
                                                         help="Liquid volumes to solve, mm³ (N evenly spaced).")] = None,
              radius: Annotated[str | None, typer.Option("--radius", metavar="START:STOP:N", help=(
                  "Outer radius r_out of every ring, mm (ring thickness kept; r for the sheet model)."))] = None,
              brick: Annotated[str | None, typer.Option("--brick", help="Brick to sweep (needed with several).")] = None,
              marks: Annotated[bool, typer.Option("--marks/--no-marks", help=(
                  "Find and mark the closing and uniform-thickness volumes (volume sweep of a shell)."))] = True,
              debug: DebugOption = False, scheduler: SchedulerOption = None) -> None:
        """Solve one brick over a series of volumes or ring radii: sweep.csv, sweep.json, sweep.png."""
        guarded(debug, lambda: _sweep(file, output, volume, radius, brick, marks, scheduler))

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


CacheOption = Annotated[Path | None, typer.Option("--cache", help=(
    "Cache folder (default: $LIQUIFAB_CACHE, else ~/.cache/liquifab)."), show_default=False)]


def _cache_root(path: Path | None) -> Path:
    from liquifab.compute import ComputeError
    from liquifab.result_cache import CACHE_ENV, cache_root

    found = path or cache_root()
    if found is None:
        raise ComputeError(f"cache: disabled ({CACHE_ENV}=off); give --cache PATH")
    return found


def _cache_info(path: Path | None) -> None:
    from liquifab.result_cache import ResultCache

    found = ResultCache(_cache_root(path)).info()
    typer.echo(f"cache: {found.path}\nentries: {found.entries}\nsize: {found.bytes / 1e6:.1f} MB")


def _cache_clear(path: Path | None) -> None:
    from liquifab.result_cache import ResultCache

    folder = _cache_root(path)
    typer.echo(f"removed {ResultCache(folder).clear()} entries from {folder}")


def register_cache_commands(app: typer.Typer) -> None:
    """Add ``liquifab cache info`` and ``liquifab cache clear`` (the result cache, :mod:`liquifab.result_cache`)."""
    from liquifab.cli_common import DebugOption, guarded

    cache_app = typer.Typer(no_args_is_help=True, help="The result cache: solutions kept between runs.")

    @cache_app.command("info")
    def info(cache: CacheOption = None, debug: DebugOption = False) -> None:
        """Print where the cache is, how many solutions it holds and their size."""
        guarded(debug, lambda: _cache_info(cache))

    @cache_app.command("clear")
    def clear(cache: CacheOption = None, debug: DebugOption = False) -> None:
        """Remove every entry of the cache."""
        guarded(debug, lambda: _cache_clear(cache))

    app.add_typer(cache_app, name="cache")

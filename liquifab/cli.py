"""The ``liquifab`` command.

    liquifab check FILE                  validate a project file and print a summary table
    liquifab build FILE -o DIR           run every available stage into DIR, atomically
    liquifab solve FILE -o DIR           one stage (plus the stages it requires); likewise fixator, plan, rig
    liquifab rig send|simulate ...       talk to a rig (when the rig tools are installed)

Exit codes: 0 success; 1 user error (one line ``error: ...`` on stderr, no traceback unless ``--debug``);
2 usage error; 3 internal error (a bug: one line, ``--debug`` for the traceback); 130 interrupted.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from liquifab.cli_common import (
    EXIT_INTERRUPTED,
    EXIT_USER_ERROR,
    STATE,
    DebugOption,
    FileArgument,
    OutOption,
    SchedulerOption,
    fail,
    guarded,
)

# ---------------------------------------------------------------------------------------------- check


def _range(values: list[float]) -> str:
    if not values:
        return "—"
    low, high = min(values), max(values)
    return f"{low:g}" if low == high else f"{low:g}–{high:g}"


def summary_table(project: Any) -> Table:
    """The table ``liquifab check`` prints: one row per brick."""
    from bricks import Face, mm3_to_ml

    table = Table(title=f"{project.source}: {len(project.bricks)} brick(s)", title_justify="left")
    for column in ("brick", "position", "model", "size mm", "volume", "rings +x -x +y -y +z -z", "r_in mm", "r_out mm"):
        table.add_column(column, overflow="fold")
    for placed in project.bricks:
        spec = placed.spec
        if isinstance(spec.volume, float):
            volume = f"{spec.volume:g} mm³ = {mm3_to_ml(spec.volume):g} ml"
        else:
            volume = spec.volume or "free (H = 0)"
        per_face = "  ".join(str(len(spec.rings_on(f))) for f in Face)
        r_in = [r.r_in for r in spec.rings if r.r_in is not None] or [r.pinning_radius for r in spec.rings]
        r_out = [r.r_out for r in spec.rings if r.r_out is not None] or [r.pinning_radius for r in spec.rings]
        table.add_row(placed.name, ",".join(map(str, placed.position)), spec.model, f"{spec.size:g}", volume, per_face,
                      _range(r_in), _range(r_out))
    return table


def _check(file: Path, all_errors: bool) -> None:
    from liquifab.project import ProjectError, load_project

    try:
        project = load_project(file)
    except ProjectError as error:
        if not all_errors:
            raise
        for message in error.messages:
            fail(f"error: {error.source}: {message}")
        raise typer.Exit(EXIT_USER_ERROR) from None
    from liquifab.planning import check_project

    habitat, problems = check_project(project)
    if problems:
        for message in problems:
            for line in str(message).splitlines():
                fail(f"error: {file}: {line}")
        raise typer.Exit(EXIT_USER_ERROR)
    from liquifab.planning import check_warnings, fit_warnings

    console = Console()
    console.print(summary_table(project))
    for warning in check_warnings(project) + fit_warnings(project, habitat):
        console.print(f"[yellow]warning[/yellow]: {warning}", highlight=False)
    if habitat is not None and habitat.is_assembly:
        plan = habitat.plan
        console.print(f"plan: {len(plan.steps)} steps, {plan.fixator_variants} fixator variant(s); first brick "
                      f"{plan.steps[0].brick}", highlight=False)
    distinct = len(project.distinct_specs())
    tables = [name for name in ("solver", "printer", "fixator", "rig", "assembly", "compute") if name in project.raw]
    console.print(f"{distinct} distinct brick shape(s) up to rotation; tables: {', '.join(tables) or 'none'} "
                  f"(defaults for the rest)", highlight=False)
    console.print(f"[green]ok[/green]: {file} is valid", highlight=False)


# ---------------------------------------------------------------------------------------------- build


def run_build(file: Path, out: Path, only: list[str] | None, debug: bool, scheduler: str | None = None) -> int:
    """Load the project, run the stages into a staging folder, commit it to ``out``; the exit code. ``scheduler``
    (``--scheduler``) overrides ``[compute] scheduler``."""
    from liquifab import stages as registry
    from liquifab.compute import resolve_settings
    from liquifab.output import render_summary_json, render_summary_md, staged_output, write_text_atomic
    from liquifab.project import dumps_project, load_project

    project = load_project(file)
    available = registry.available_stages()
    not_ready: dict[str, tuple[str, ...]] = {}
    if only is None:  # everything that can run; a stage whose requirement is not in this version is skipped
        not_ready = registry.missing_requirements(available)
        wanted = [name for name in available if name not in not_ready]
    else:
        wanted = only
    selected = registry.resolve(wanted, available)
    if "plan" in selected:  # what needs no solve fails before any solve: the plan and every fixator layout
        from liquifab.planning import check_project
        from liquifab.stages import StageError

        _, problems = check_project(project, layouts="fixator" in selected)
        if problems:
            raise StageError("\n".join(f"{project.source}: {p}" for p in problems))
    console = Console()
    with staged_output(out) as staging:
        context = registry.Context(project=project, out_dir=staging, console=console, debug=debug,
                                   compute=resolve_settings(project.compute, scheduler))
        reports = [(name, registry.StageReport(skipped=True, message=f"requires {', '.join(gaps)}, "
                                               f"which is not in this version"))
                   for name, gaps in not_ready.items()]
        for name in selected:
            console.rule(f"[bold]{name}", style="dim")
            reports += registry.run_stages(context, [name], available)
        write_text_atomic(staging / "project.toml", dumps_project(project))
        produced = sorted(str(p.relative_to(staging)) for p in staging.rglob("*") if p.is_file())
        files = sorted({*produced, "summary.json", "summary.md"})
        write_text_atomic(staging / "summary.json", render_summary_json(project, reports, files, context.habitat))
        write_text_atomic(staging / "summary.md", render_summary_md(project, reports, files, context.habitat))
    table = Table(title=f"wrote {len(files)} file(s) to {out}", title_justify="left")
    table.add_column("stage")
    table.add_column("status")
    table.add_column("files", overflow="fold")
    for name, report in reports:
        status = "skipped" if report.skipped else "ok" if report.ok else "[red]failed[/red]"
        table.add_row(name, f"{status}: {report.message}" if report.message else status, ", ".join(report.files))
    table.add_row("summary", "ok", "project.toml, summary.json, summary.md")
    console.print(table)
    failed = [(name, report) for name, report in reports if not report.ok]
    if failed:
        name, report = failed[0]
        fail(f"error: stage {name} failed: {report.message or 'no message'}; see {out / 'summary.md'}")
        return EXIT_USER_ERROR
    return 0


def _split_only(only: str | None) -> list[str] | None:
    from liquifab.stages import STAGE_ORDER

    if only is None:
        return None
    names = [n.strip() for n in only.split(",") if n.strip()]
    unknown = [n for n in names if n not in STAGE_ORDER]
    if unknown or not names:
        raise typer.BadParameter(f"unknown stage {', '.join(unknown) or '(none given)'} "
                                 f"(stages: {', '.join(STAGE_ORDER)})", param_hint="--only")
    return names


def _stage_command(name: str) -> Callable[..., None]:
    def command(file: FileArgument, output: OutOption, debug: DebugOption = False,
                scheduler: SchedulerOption = None) -> None:
        code = guarded(debug, lambda: run_build(file, output, [name], debug or STATE["debug"], scheduler))
        if code:
            raise typer.Exit(code)

    command.__name__ = f"stage_{name}"
    return command


# ---------------------------------------------------------------------------------------------- the app


def _version(value: bool) -> None:
    if value:
        from liquifab import __version__

        typer.echo(f"liquifab {__version__}")
        raise typer.Exit()


def make_app() -> typer.Typer:
    """Build the command tree (one command per stage module that exists, the rig tools if installed)."""
    from liquifab import stages as registry

    app = typer.Typer(name="liquifab", no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                      rich_markup_mode=None, help="LiquiFab CAD: liquid bricks shaped by surface tension, their "
                      "fixators, assembly plans and rig programs, from one project file (TOML).")

    @app.callback()
    def root(
        debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks of errors (all commands).")] = False,
        version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                              help="Print the version and exit.")] = False,
    ) -> None:
        """LiquiFab CAD."""
        STATE["debug"] = debug

    @app.command()
    def check(file: FileArgument, debug: DebugOption = False,
              all_errors: Annotated[bool, typer.Option("--all", help="List every problem, not only the first.")] = False,
              ) -> None:
        """Validate a project file and print a summary of its bricks."""
        guarded(debug, lambda: _check(file, all_errors))

    @app.command()
    def build(file: FileArgument, output: OutOption, debug: DebugOption = False,
              only: Annotated[str | None, typer.Option(
                  "--only", help="Comma-separated stages to run (plus what they require), of: solve, plan, fixator, "
                                 "rig, report; default: all.")] = None,
              scheduler: SchedulerOption = None) -> None:
        """Run every stage into one output folder, atomically (a run that fails or is killed writes nothing)."""
        names = _split_only(only)
        code = guarded(debug, lambda: run_build(file, output, names, debug or STATE["debug"], scheduler))
        if code:
            raise typer.Exit(code)

    from liquifab.report.cli import register_report_commands

    rig_app = importlib.import_module("liquifab.rig_cli").app  # by name: the tests swap in a fake rig app
    for name in registry.STAGE_ORDER:
        help_text = registry.STAGE_HELP.get(name, f"Run the {name} stage.") + " Runs the stages it requires too."
        if name == "rig":
            taken = {c.name or (c.callback.__name__ if c.callback else "") for c in rig_app.registered_commands}
            if "program" not in taken:
                rig_app.command("program", help=help_text)(_stage_command(name))
            continue
        app.command(name, help=help_text)(_stage_command(name))
    app.add_typer(rig_app, name="rig", help="Rig tools: send a program to a rig, simulate a rig, write programs.")
    register_report_commands(app)  # sweep, compare
    importlib.import_module("liquifab.report.cli").register_cache_commands(app)  # cache info, cache clear
    return app


app = make_app()


BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""Set to ``"1"`` by :func:`main` unless already set, before NumPy or SciPy load their BLAS (they read these once,
as they load). The solver's work is sparse and gains nothing from BLAS threads, which spin and take cores from other
processes: a serial solve of the reference brick took 3.9 s on one thread against 4.1 s on two (2 cores), and two
solves at once 4.4 s on one thread each against 5.7 s with the default (measured 2026-12-16). Parallel work is the
compute engine's: one process per core (:mod:`liquifab.compute`)."""


def one_blas_thread(environ=None) -> None:
    """Default every :data:`BLAS_THREAD_VARIABLES` to one thread in ``environ`` (``os.environ``); a value the user
    set is kept.

        >>> env = {"OMP_NUM_THREADS": "4"}; one_blas_thread(env); env["OMP_NUM_THREADS"], env["OPENBLAS_NUM_THREADS"]
        ('4', '1')
    """
    environ = os.environ if environ is None else environ
    for name in BLAS_THREAD_VARIABLES:
        environ.setdefault(name, "1")


def main() -> None:
    """Console entry point (``liquifab``)."""
    one_blas_thread()
    try:
        app(prog_name="liquifab")
    except KeyboardInterrupt:
        fail("interrupted; nothing written")
        sys.exit(EXIT_INTERRUPTED)

"""The stage registry: each computing step of a build is a :class:`Stage` in ``liquifab/stages/<name>.py``.

A stage module defines ``STAGE = Stage(name=..., help=..., requires=(...), run=...)`` and is listed in
:func:`available_stages`. ``run(context)`` writes
its files into ``context.out_dir`` (the staging folder of the run) and returns a :class:`StageReport` listing
them (paths relative to ``out_dir``) with the key numbers for ``summary.md``. A user error (bad input, a
target that cannot be met) raises :class:`StageError`: the run stops and nothing is written. A result that
is complete but failed (e.g. a solve that did not converge) returns ``ok=False`` with a ``message``: its files
are still written and marked failed in the summary, stages that require it are not run, and the command
exits with 1. ``build`` skips (``skipped=True``, exit 0) a stage whose requirement is not in this version.

Stages hand each other typed results on the :class:`Context`: ``solutions`` (solve), ``habitat`` (plan: the
placed bricks and their :class:`assembly.Plan`), ``fixators`` (fixator, one per variant), and can read the
reports of the stages before them in ``context.reports``. The plan is the one source of per-step facts (held
faces, ports, placement): the fixator and rig stages read them from ``context.habitat``, never decide them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bricks.errors import LiquifabError

if TYPE_CHECKING:
    from assembly.cache import SolutionCache
    from firmware_cfg.program import ProcessProgram
    from fixators.model import Fixator
    from liquifab.planning import Habitat
    from liquifab.project import Project
    from liquifab.tolerance import ToleranceReport
    from solver.result import SolveResult

__all__ = [
    "STAGE_HELP", "STAGE_ORDER", "Context", "Stage", "StageError", "StageReport", "available_stages",
    "missing_requirements", "resolve", "run_stages",
]

STAGE_ORDER: tuple[str, ...] = ("solve", "plan", "tolerance", "fixator", "rig", "report")
"""Every stage name this version knows, in build order."""

STAGE_HELP: dict[str, str] = {
    "solve": "Solve the liquid body of every distinct brick (surfaces, volumes, wall thickness).",
    "fixator": "Design the fixator hardware for every brick (STEP, STL/3MF, bill of materials).",
    "plan": "Plan the assembly order of the bricks and check shared faces.",
    "tolerance": "How well the tank and rings must match: deviation per density mismatch, volume and ring error.",
    "rig": "Write the rig firmware settings and process programs.",
    "report": "Render thickness maps, sections and plots, and write the self-contained report.html.",
}
"""One-line help of each stage, shown without importing the stage module (keeps ``--help`` fast)."""


class StageError(LiquifabError):
    """A user error found by a stage; the CLI prints ``error: <message>`` and exits with 1."""


@dataclass(frozen=True)
class StageReport:
    """What a stage produced: files (relative to the output folder), key numbers, and whether it succeeded."""

    files: tuple[str, ...] = ()
    summary: dict[str, object] = field(default_factory=dict)
    ok: bool = True
    message: str = ""
    skipped: bool = False
    """Set by the registry for a stage that did not run (a requirement failed or is not in this version)."""


@dataclass
class Context:
    """Everything a stage gets. ``out_dir`` is the staging folder: write there, nowhere else.

    The typed results of earlier stages: ``solutions`` (``{project brick name: SolveResult}`` in each brick's own
    frame) and ``solution_cache`` (one solve per canonical brick) from solve; ``habitat`` (placements and plan)
    from plan; ``fixators`` (``{variant name: Fixator}`` in the variant's frame) from fixator; ``tolerance`` (the
    deviation answers per distinct brick) from tolerance; ``program`` (the rig's process program, one step per plan
    step) from rig.
    """

    project: Project
    out_dir: Path
    console: Any
    debug: bool = False
    reports: dict[str, StageReport] = field(default_factory=dict)
    solutions: dict[str, SolveResult] = field(default_factory=dict)
    solution_cache: SolutionCache | None = None
    habitat: Habitat | None = None
    fixators: dict[str, Fixator] = field(default_factory=dict)
    program: ProcessProgram | None = None
    tolerance: ToleranceReport | None = None
    compute: Any = None
    """The resolved ``[compute]`` settings (``liquifab.compute.ComputeSettings``, the command's ``--scheduler``
    applied); None: the project's table and the environment."""


@dataclass(frozen=True)
class Stage:
    """A computing step of a build."""

    name: str
    help: str
    requires: tuple[str, ...]
    run: Callable[[Context], StageReport]
    runs_after_failure: bool = False
    """Run even when a requirement produced a FAILED result (the report: pictures of what did not converge)."""
    shell_only: str = ""
    """Set for a stage with nothing to do for the sheet model (zero thickness: no hardware, no process); the text
    says why, and the registry skips the stage (ok) with it when the plan has a sheet-model brick."""


def available_stages() -> dict[str, Stage]:
    """Every stage, by name, in build order: a static list (the stage modules import their heavy pieces only
    when they run, so this is cheap)."""
    from liquifab.stages import fixator, plan, report, rig, solve, tolerance

    stages = {module.STAGE.name: module.STAGE for module in (solve, plan, tolerance, fixator, rig, report)}
    assert tuple(stages) == STAGE_ORDER
    return stages


def resolve(wanted: Iterable[str], stages: dict[str, Stage]) -> list[str]:
    """``wanted`` plus everything they require, in the registry's order. StageError if one is missing."""
    needed: set[str] = set()

    def visit(name: str, chain: tuple[str, ...]) -> None:
        if name in chain:
            raise StageError(f"stage {name}: requires itself through {' → '.join((*chain, name))}")
        if name not in stages:
            why = f"needed by {chain[-1]}; " if chain else ""
            raise StageError(f"stage {name} is not available in this version ({why}available: "
                             f"{', '.join(stages) or 'none'})")
        if name in needed:
            return
        for required in stages[name].requires:
            visit(required, (*chain, name))
        needed.add(name)

    for name in wanted:
        visit(name, ())
    order = list(stages)
    return sorted(needed, key=order.index)


def missing_requirements(stages: dict[str, Stage]) -> dict[str, tuple[str, ...]]:
    """Stages that cannot run because something they need (directly or not) is not in this version."""
    missing: dict[str, tuple[str, ...]] = {}

    def lacking(name: str, chain: tuple[str, ...]) -> tuple[str, ...]:
        if name not in stages:
            return (name,)
        if name in chain:
            return ()
        found: list[str] = []
        for required in stages[name].requires:
            found += [m for m in lacking(required, (*chain, name)) if m not in found]
        return tuple(found)

    for name in stages:
        gaps = lacking(name, ())
        if gaps:
            missing[name] = gaps
    return missing


def run_stages(context: Context, names: Iterable[str], stages: dict[str, Stage]) -> list[tuple[str, StageReport]]:
    """Run ``names`` (already resolved, in order). A stage whose requirement failed is skipped (ok=False)."""
    done: list[tuple[str, StageReport]] = []
    for name in names:
        stage = stages[name]
        failed = [r for r in stage.requires if r in context.reports and not context.reports[r].ok
                  and not (stage.runs_after_failure and not context.reports[r].skipped)]
        if failed:
            broken = [r for r in failed if not context.reports[r].skipped]
            idle = [r for r in failed if context.reports[r].skipped]
            why = "; ".join(x for x in (f"{', '.join(broken)} failed" if broken else "",
                                        f"{', '.join(idle)} did not run" if idle else "") if x)
            report = StageReport(ok=False, skipped=True, message=f"not run: {why}")
        elif stage.shell_only and _has_sheet_bricks(context):
            report = StageReport(summary={"skipped": "sheet model"}, skipped=True, message=f"skipped: {stage.shell_only}")
        else:
            report = stage.run(context)
            if not isinstance(report, StageReport):
                raise TypeError(f"stage {name} returned {type(report).__name__}, not a StageReport")
            missing = [f for f in report.files if not (context.out_dir / f).is_file()]
            if missing:
                raise RuntimeError(f"stage {name} reported files it did not write: {', '.join(missing)}")
        context.reports[name] = report
        done.append((name, report))
    return done


def _has_sheet_bricks(context: Context) -> bool:
    habitat = context.habitat
    bricks = habitat.placements if habitat is not None else context.project.bricks
    return any(b.spec.model != "shell" for b in bricks)


def distinct_solved_bricks(context: Context) -> list:
    """The project's bricks with a solution, one per distinct shape (the first of each canonical form), in project
    order: what the tolerance analysis and the report pictures run on once."""
    seen, distinct = set(), []
    for brick in context.project.bricks:
        key = brick.spec.canonical()[0]
        if brick.name in context.solutions and key not in seen:
            seen.add(key)
            distinct.append(brick)
    return distinct

"""The ``solve`` stage: the liquid body of every distinct brick, solved once and rotated into place.

Writes ``solution.json``, ``solution.ply`` and ``solution.stl`` (a single brick) or the same under
``solutions/<brick>/`` (several bricks), and leaves ``context.solutions`` as ``{brick name: SolveResult}`` in
each brick's own frame, and ``context.solution_cache`` (one solve per canonical brick), for the later stages.
"""

from __future__ import annotations

from liquifab.stages import Context, Stage, StageError, StageReport

THIN_WALL_WARNING_MM = 1.0
"""A solved wall thinner than this is reported as a warning: the paper's prototypes have 3–5 mm walls, and a
sub-millimetre shell (the closing volume gives ~0.1 mm) is unlikely to survive demolding."""


def _progress_reporter(context: Context, label: str):
    """A rich progress bar over the refinement levels (iterations shown in the description)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                        TimeElapsedColumn(), console=context.console, transient=True)
    task = progress.add_task(f"solve {label}", total=None, info="")

    def report(kind: str, data: dict) -> None:
        if kind == "iteration":
            progress.update(task, total=data["levels"], completed=data["level"],
                            info=f"level {data['level'] + 1}/{data['levels']} it {data['iteration']} "
                                 f"area {data['area']:.6g} force {data['force']:.1e}")
        elif kind in ("closing", "uniform"):
            progress.update(task, info=f"{kind} search: V = {data['volume']:.6g} mm³")

    return progress, report


def _solve_distinct(context: Context, labels: dict) -> dict:
    """Every distinct canonical spec of the project solved once: from the result cache, else as tasks on the
    compute engine (in this process when only one is left). ``{canonical spec: SolveResult}``."""
    from liquifab.compute import Task, TaskFailure, engine_for, resolve_settings, run_tasks
    from liquifab.result_cache import open_cache, solve_cached, solve_key

    project = context.project
    compute = context.compute or resolve_settings(project.compute)
    cache = open_cache(compute.cache)
    root = str(cache.root) if cache is not None else None
    solved: dict = {}
    tasks: list[Task] = []
    for canonical, members in project.distinct_specs().items():
        labels[canonical] = members[0].name
        key = solve_key(canonical, project.solver)
        found = cache.get(key) if cache is not None else None
        if found is not None:
            solved[canonical] = found
            continue
        tasks.append(Task(key=f"liquifab-solve-{key}", label=members[0].name, function=solve_cached,
                          args=(canonical, project.solver, root, key)))
    engine = engine_for(compute, len(tasks))
    if context.console is not None:
        hits = len(solved)
        context.console.print(f"{hits + len(tasks)} distinct solve(s): {hits} from the cache"
                              f"{f' ({cache.root})' if cache is not None and hits else ''}, {len(tasks)} to compute"
                              f"{f' ({engine})' if tasks else ''}", highlight=False)
    if len(tasks) == 1 and engine == "serial":  # alone, in this process: show its levels
        progress, report = _progress_reporter(context, tasks[0].label)
        tasks[0].local_kwargs["progress"] = report
        with progress:
            outcomes = run_tasks(tasks, compute, console=context.console, title="solve")
    else:
        outcomes = run_tasks(tasks, compute, console=context.console, title="solve")
    for task, outcome in zip(tasks, outcomes, strict=True):
        if isinstance(outcome, TaskFailure):
            raise StageError(f"{outcome.label}: {outcome.message}")
        canonical = task.args[0]
        solved[canonical] = outcome
        if cache is not None:
            cache.put(task.args[3], outcome, canonical)  # a remote worker may not have reached this cache
    return solved


def run(context: Context) -> StageReport:
    from assembly.cache import SolutionCache
    from liquifab.solving import SolveError, cure_distance, solution_summary, solve_brick, write_solution

    project = context.project
    settings = project.solver
    labels: dict = {}
    solved = {} if context.solution_cache is not None else _solve_distinct(context, labels)

    def solve_one(spec):
        if spec in solved:
            return solved[spec]
        name = labels.get(spec, "brick")  # a spec the stage did not see (a later stage's): solve it here
        progress, report = _progress_reporter(context, name)
        with progress:
            try:
                return solve_brick(spec, settings, progress=report)
            except SolveError as error:
                raise StageError(f"{name}: {error}") from error

    cache = context.solution_cache or SolutionCache(solve_one)
    context.solution_cache = cache
    solutions = {}
    files = []
    summary = {}
    several = len(project.bricks) > 1
    failed: list[str] = []
    warnings: list[str] = []
    for brick in project.bricks:
        result = cache.get(brick.spec)
        if not result.converged:
            failed.append(f"{brick.name}: the solve did not converge: {result.reason}")
        solutions[brick.name] = result
        directory = context.out_dir / "solutions" / brick.name if several else context.out_dir
        for path in write_solution(directory, result, brick.spec):
            files.append(str(path.relative_to(context.out_dir)))
        numbers = solution_summary(result, brick.spec)
        prefix = f"{brick.name}." if several else ""
        for key in ("area_mm2", "volume_mm3", "mean_curvature_per_mm", "inflation_volume_mm3", "thickness_min_mm",
                    "thickness_max_mm", "thickness_mean_mm", "vertices"):
            summary[prefix + key] = numbers[key]
        summary[prefix + "cure_distance_mm"] = cure_distance(result)
        thin = numbers.get("thickness_min_mm")
        if result.converged and thin is not None and thin < THIN_WALL_WARNING_MM:
            warnings.append(f"{brick.name}: thinnest wall {thin:.2f} mm < {THIN_WALL_WARNING_MM:g} mm: the cured shell "
                            f"may break when demolded; a larger volume thickens it")
    summary["distinct_solves"] = cache.solves
    if warnings:
        summary["warnings"] = "; ".join(warnings)
        for warning in warnings:
            if context.console is not None:
                context.console.print(f"[yellow]warning[/yellow]: {warning}", highlight=False)
    context.solutions = solutions
    if failed:  # written (solution.json says converged: false and why), marked FAILED; nothing is built on it
        return StageReport(files=tuple(files), summary=summary, ok=False, message="; ".join(failed))
    return StageReport(files=tuple(files), summary=summary)


STAGE = Stage(name="solve", help="Solve the liquid body of every brick (solution.json, .ply, .stl).",
              requires=(), run=run)

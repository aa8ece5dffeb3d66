"""Solve a series of one brick over its liquid volume or its ring radius: a CSV and plots.

    liquifab sweep FILE --volume 40000:80000:5 -o DIR     # 5 volumes, mm³
    liquifab sweep FILE --radius 20:28:5 -o DIR           # r_out of every ring (ring thickness t kept)

For a volume sweep the closing and the uniform-thickness volumes are found too (on the coarse mesh, like a
named volume of the solve stage) and marked on the plots.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bricks.errors import LiquifabError

__all__ = ["COLUMNS", "SweepResult", "parse_range", "run_sweep", "spec_at", "write_sweep"]

COLUMNS = ("parameter", "value", "converged", "reason", "volume_mm3", "area_mm2", "mean_curvature_per_mm",
           "thickness_min_mm", "thickness_max_mm", "thickness_mean_mm", "inflation_volume_mm3", "iterations", "seconds")

LABELS = {"volume": "liquid volume V (mm³)", "radius": "outer ring radius r_out (mm; r for the sheet model)"}


def parse_range(text: str, option: str) -> list[float]:
    """``START:STOP:N`` → N evenly spaced values (N ≥ 1; START for N = 1). ValueError naming ``option``."""
    parts = text.split(":")
    if len(parts) != 3:
        raise LiquifabError(f"{option}: expected START:STOP:N, got {text!r}")
    try:
        start, stop = float(parts[0]), float(parts[1])
        count = int(parts[2])
    except ValueError:
        raise LiquifabError(f"{option}: expected numbers START:STOP:N, got {text!r}") from None
    if not (math.isfinite(start) and math.isfinite(stop)) or start <= 0 or stop <= 0:
        raise LiquifabError(f"{option}: START and STOP must be positive numbers, got {text!r}")
    if not 1 <= count <= 200:
        raise LiquifabError(f"{option}: N must be between 1 and 200, got {count}")
    return [start] if count == 1 else [float(v) for v in np.linspace(start, stop, count)]


def spec_at(spec, parameter: str, value: float):
    """The brick with its volume, or every ring's outer radius (ring thickness kept), set to ``value``."""
    from bricks import BrickSpec

    data = spec.model_dump()
    if parameter == "volume":
        data["volume"] = float(value)
    elif parameter == "radius":
        rings = []
        for ring in data["rings"]:
            ring = dict(ring)
            if ring.get("r") is not None and ring.get("r_out") is None:
                ring["r"] = float(value)
            else:
                thickness = ring["r_out"] - ring["r_in"]
                if value <= thickness:
                    raise LiquifabError(f"--radius: r_out = {value:g} mm leaves no inner radius (ring thickness "
                                     f"{thickness:g} mm)")
                ring["r_out"], ring["r_in"] = float(value), float(value) - thickness
            rings.append(ring)
        data["rings"] = rings
    else:
        raise LiquifabError(f"unknown sweep parameter {parameter!r}")
    try:
        return BrickSpec.model_validate(data)
    except ValueError as error:  # pydantic's ValidationError is a ValueError: name the swept value
        details = error.errors() if callable(getattr(error, "errors", None)) else None
        message = details[0]["msg"].removeprefix("Value error, ") if details else str(error)
        raise LiquifabError(f"--{parameter} {value:g}: {message}") from None


@dataclass(frozen=True)
class SweepResult:
    parameter: str
    rows: tuple[dict, ...]
    marks: dict[str, float]


def run_sweep(spec, settings, parameter: str, values: list[float], *,
              progress: Callable[[int, float, dict | None], None] | None = None, marks: bool = True,
              compute=None, console=None) -> SweepResult:
    """Solve ``spec`` at every value; a value without a solution is a row with ``converged = False`` and why.

    Every point (and the closing/uniform search for the marks) is a task on the compute engine (``compute``: a
    :class:`liquifab.compute.ComputeSettings`, default the environment's), served from the result cache when it
    was solved before; rows come back in the order of ``values``. ``progress(k, value, None)`` and
    ``progress(k, value, row)`` are called as each point is done.

        >>> coarse = SolverSettings(edge_length_mm=8.0)
        >>> run_sweep(spec, coarse, "volume", [50000.0, 70000.0]).rows[1]["converged"]  # doctest: +SKIP
    """
    from liquifab.compute import Task, TaskFailure, resolve_settings, run_tasks
    from liquifab.result_cache import json_key, open_cache, solve_key
    from solver.settings import SolverSettings

    settings = settings or SolverSettings()
    compute = compute or resolve_settings(None)
    cache = open_cache(compute.cache)
    root = str(cache.root) if cache is not None else None
    specs = [spec_at(spec, parameter, v) for v in values]  # every value is checked before the first solve
    outcomes: dict[int, object] = {}
    tasks: list[Task] = []
    points: list[int] = []  # the point of each task (-1: the marks)
    if marks and parameter == "volume" and spec.model == "shell":
        key = json_key("named-volumes", spec=spec.model_dump(mode="json"), settings=settings.model_dump(mode="json"))
        found = cache.get_json(key) if cache is not None else None
        if found is not None:
            outcomes[-1] = found
        else:
            tasks.append(Task(f"liquifab-marks-{key}", "closing and uniform volumes", _marks_task,
                              (spec, settings, root, key)))
            points.append(-1)
    for k, one in enumerate(specs):
        canonical = one.canonical()[0]
        key = solve_key(canonical, settings)
        found = cache.get(key) if cache is not None else None
        if found is not None:
            outcomes[k] = found
        else:
            tasks.append(Task(f"liquifab-solve-{key}", f"{parameter} {values[k]:g}", _point_task,
                              (canonical, settings, root, key)))
            points.append(k)
    rows: dict[int, dict] = {}

    def finish(k: int, outcome) -> None:
        outcomes[k] = outcome
        if k >= 0:
            rows[k] = _row(parameter, values[k], specs[k], outcome)
            if progress:
                progress(k, values[k], None)
                progress(k, values[k], rows[k])

    for k in sorted(i for i in outcomes if i >= 0):
        finish(k, outcomes[k])
    run_tasks(tasks, compute, console=console, title=f"sweep over {parameter}",
              on_done=lambda index, outcome: finish(points[index], outcome))
    if cache is not None:  # a remote worker may not have reached this cache
        for index, k in enumerate(points):
            outcome = outcomes[k]
            if k < 0 and isinstance(outcome, dict):
                cache.put_json(tasks[index].args[3], outcome)
            elif k >= 0 and not isinstance(outcome, TaskFailure):
                cache.put(tasks[index].args[3], outcome, tasks[index].args[0])
    found_marks = outcomes.get(-1)
    return SweepResult(parameter, tuple(rows[k] for k in range(len(specs))),
                       found_marks if isinstance(found_marks, dict) else {})


def _row(parameter: str, value: float, spec, outcome) -> dict:
    """One row of the table: the solution's numbers, or ``converged = False`` and why."""
    from liquifab.compute import TaskFailure
    from liquifab.solving import solution_summary

    row = {"parameter": parameter, "value": value}
    if isinstance(outcome, TaskFailure):
        row.update(converged=False, reason=outcome.message)
        return row
    numbers = solution_summary(outcome, spec)
    row.update({key: numbers.get(key) for key in COLUMNS if key in numbers})
    row["converged"], row["reason"] = bool(outcome.converged), outcome.reason
    return row


def _point_task(spec, settings, root, key):
    """A sweep point (on a worker or here): the cached solve; a ValueError (no solution) is the row's reason."""
    from liquifab.compute import TaskFailure
    from liquifab.result_cache import solve_cached

    try:
        return solve_cached(spec, settings, root, key)
    except ValueError as error:  # SolveError (a LiquifabError) and the solver's own ValueErrors: a row, not a crash
        return TaskFailure("", type(error).__name__, str(error))


def _marks_task(spec, settings, root, key) -> dict[str, float]:
    """The marks (closing and uniform volume) through the cache at ``root``."""
    from liquifab.result_cache import ResultCache

    cache = ResultCache(Path(root)) if root else None
    found = cache.get_json(key) if cache is not None else None
    if found is not None:
        return found
    marks = named_volumes(spec, settings)
    if cache is not None:
        try:
            cache.put_json(key, marks)
        except (OSError, LiquifabError):  # a worker that cannot write the client's cache path: the client stores it
            pass
    return marks


def named_volumes(spec, settings) -> dict[str, float]:
    """The closing and the uniform-thickness volume of ``spec`` (coarse mesh, as the solve stage finds them)."""
    from liquifab import solving

    try:
        found = solving.named_volumes(spec, settings)
    except ValueError:  # no closing volume (the uniform search itself does not raise)
        return {}
    return {"closing volume": float(found.closing), "uniform volume": float(found.uniform)}


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.10g}"
    return str(value)


def csv_text(result: SweepResult) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in result.rows:
        writer.writerow([_cell(row.get(c)) for c in COLUMNS])
    return buffer.getvalue()


def write_sweep(directory: Path, result: SweepResult, *, source: str = "", cache=None) -> list[Path]:
    """``sweep.csv`` (one row per value), ``sweep.json`` (rows and marks) and ``sweep.png`` (plots). With ``cache``
    (a :class:`liquifab.result_cache.ResultCache`) the plot's bytes are served from it when the same rows and marks
    were drawn before by the same plotting code (drawing it is most of a sweep answered from the cache).

        >>> write_sweep(Path("out/sweep"), result, cache=open_cache(None))      # doctest: +SKIP
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = [directory / "sweep.csv", directory / "sweep.json", directory / "sweep.png"]
    paths[0].write_text(csv_text(result), encoding="utf-8")
    paths[1].write_text(json.dumps({"source": source, "parameter": result.parameter, "marks": result.marks,
                                    "rows": list(result.rows)}, indent=2) + "\n", encoding="utf-8")
    key = _plot_key(result) if cache is not None else None
    png = cache.get_bytes(key) if cache is not None else None
    if png is not None:
        paths[2].write_bytes(png)
        return paths
    from liquifab.report import render

    render.sweep_plots(list(result.rows), paths[2], parameter="value", label=LABELS[result.parameter],
                       marks={k: v for k, v in result.marks.items()})
    if cache is not None:
        cache.put_bytes(key, paths[2].read_bytes())
    return paths


PLOT_SOURCES = ("render.py", "sweep.py")
"""The modules whose code decides ``sweep.png``'s pixels (with matplotlib's version): part of the plot's cache key,
so an edited plot is never served from an old entry."""


def _plot_key(result: SweepResult) -> str:
    """The content address of ``sweep.png``: its rows, marks and label, the plotting code and matplotlib's version
    (read from its metadata: importing matplotlib is what the cache saves)."""
    import hashlib
    from importlib.metadata import version

    from liquifab.result_cache import json_key

    here = Path(__file__).resolve().parent
    code = hashlib.sha256(b"".join((here / name).read_bytes() for name in PLOT_SOURCES)).hexdigest()
    return json_key("sweep-plot", rows=list(result.rows), marks=dict(result.marks), label=LABELS[result.parameter],
                    plot_code=code, matplotlib=version("matplotlib"))

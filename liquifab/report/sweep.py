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
              progress: Callable[[int, float, dict | None], None] | None = None, marks: bool = True) -> SweepResult:
    """Solve ``spec`` at every value; a value without a solution is a row with ``converged = False`` and why."""
    from liquifab.solving import SolveError, solution_summary, solve_brick

    rows = []
    specs = [spec_at(spec, parameter, v) for v in values]  # every value is checked before the first solve
    for k, (value, one) in enumerate(zip(values, specs, strict=True)):
        if progress:
            progress(k, value, None)
        row = {"parameter": parameter, "value": value}
        try:
            result = solve_brick(one, settings)
        except (SolveError, ValueError) as error:
            row.update(converged=False, reason=str(error))
        else:
            numbers = solution_summary(result, one)
            row.update({key: numbers.get(key) for key in COLUMNS if key in numbers})
            row["converged"], row["reason"] = bool(result.converged), result.reason
        rows.append(row)
        if progress:
            progress(k, value, row)
    found: dict[str, float] = {}
    if marks and parameter == "volume" and spec.model == "shell":
        found = named_volumes(spec, settings)
    return SweepResult(parameter, tuple(rows), found)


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


def write_sweep(directory: Path, result: SweepResult, *, source: str = "") -> list[Path]:
    """``sweep.csv`` (one row per value), ``sweep.json`` (rows and marks) and ``sweep.png`` (plots)."""
    from liquifab.report import render

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = [directory / "sweep.csv", directory / "sweep.json", directory / "sweep.png"]
    paths[0].write_text(csv_text(result), encoding="utf-8")
    paths[1].write_text(json.dumps({"source": source, "parameter": result.parameter, "marks": result.marks,
                                    "rows": list(result.rows)}, indent=2) + "\n", encoding="utf-8")
    render.sweep_plots(list(result.rows), paths[2], parameter="value", label=LABELS[result.parameter],
                       marks={k: v for k, v in result.marks.items()})
    return paths

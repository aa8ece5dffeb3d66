"""Test and bench support: our solver and Surface Evolver on the same Problem, and the reference values.

Not part of the solver's API (:mod:`solver` does not import it). The one Surface Evolver harness of the
project: ``tests/test_solver_vs_evolver.py``, ``tests/test_brick_variety.py``, ``tests/test_evolver_bridge.py``
and ``bench/bench_solver.py`` take the schedule, the closed-form references and the "both solvers on one
Problem" runner from here::

    >>> from solver import shapes
    >>> from solver.testing import CATENOID_H1_AREA, extrapolate_levels, rel, solve_both
    >>> ours, ev = solve_both(shapes.catenoid(radius=1.0, height=1.0, edge=0.25), levels=3,
    ...                       schedule={})                                      # doctest: +SKIP
    >>> rel(extrapolate_levels(ev.levels, "area")[0], CATENOID_H1_AREA) < 1e-5  # doctest: +SKIP
    True
    >>> round(rel(ours.area, CATENOID_H1_AREA), 6)                              # doctest: +SKIP
    0.0
    >>> round(rel(1.01, 1.0), 6)
    0.01

Like the rest of :mod:`solver` it knows Problems, not bricks: the brick problems are built by the callers.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

import numpy as np

from solver.evolver import EvolverResult, run_evolver
from solver.problem import Problem
from solver.result import SolveResult
from solver.richardson import extrapolate
from solver.settings import SolverSettings
from solver.solve import solve

__all__ = ["BRIDGE_AREA", "BRIDGE_DP", "CATENOID_H1_AREA", "EVOLVER_BRICK_SCHEDULE", "EVOLVER_CAMPAIGN_SCHEDULE",
           "EVOLVER_TIMEOUT_S", "evolver_levels", "extrapolate_levels", "hausdorff", "rel", "solve_both"]

CATENOID_H1_AREA = 5.991797
"""Area of the catenoid between unit rings at height h = 1 (``reference/benchmarks.md``, γ = 1)."""
BRIDGE_AREA = 13.931751
"""Free area of the liquid bridge R = 1, L = 2, V = 1.2 πR²L (``reference/benchmarks.md``)."""
BRIDGE_DP = 1.168541
"""Its pressure jump Δp = 2H (γ = 1)."""

EVOLVER_BRICK_SCHEDULE: Mapping[str, Any] = MappingProxyType(dict(coarse_iterations=1000, tiny_edge=0.8, hessian_normal=True,
                                                                   cycles=2, pressure_tolerance=1e-8))
"""Surface Evolver's converged schedule for brick shells (``run_evolver`` keywords; see solver/EVOLVER.md):
1000 conjugate-gradient steps on the box-shaped coarse start (without them Evolver's Newton stalls 8 %
above the minimum area), tiny edges (< 0.8 mm at level 0, halved per level) deleted; normal-only Newton
(converges in 3 steps per cycle, pressure to ~1e-11) and two relaxation cycles per level (the first leaves
Δp 2e-4 / 4e-5 / 2e-5 relative from the second at levels 0 / 1 / 2), every Newton loop run until Δp changes
by less than 1e-8 relative. Every level converges, so a timing is that of a converged answer. About 35 s of
CPU on the reference brick."""
EVOLVER_CAMPAIGN_SCHEDULE: Mapping[str, Any] = MappingProxyType(dict(EVOLVER_BRICK_SCHEDULE, coarse_iterations=300,
                                                                      cycles=1))
"""The brick schedule made cheaper for the random campaign at two levels (``tests/test_solver_campaign.py``): 300
coarse conjugate-gradient steps instead of 1000 and one relaxation cycle. Measured on a random brick (levels 0-1):
the extrapolated area moves by 8e-6 and H by 5e-6 relative from the full schedule (100 steps: 7e-6 / 3e-5), at
a third of the time (~10 s of CPU instead of ~30)."""
EVOLVER_TIMEOUT_S = 900.0
"""Wall-time limit of one Evolver run in the tests (the reference brick at three levels takes ~35 s)."""


def rel(value: float, reference: float) -> float:
    """Relative difference ``|value - reference| / |reference|``: ``rel(1.01, 1.0)`` ≈ 0.01."""
    return abs(value - reference) / abs(reference)


def hausdorff(V1: np.ndarray, F1: np.ndarray, V2: np.ndarray, F2: np.ndarray) -> float:
    """Two-sided Hausdorff distance between two triangle meshes: the vertices of each to the triangles of the
    other (``igl.point_mesh_squared_distance``); only vertices used by the faces count."""
    import igl

    d12, _, _ = igl.point_mesh_squared_distance(V1[np.unique(F1)], V2, F2)
    d21, _, _ = igl.point_mesh_squared_distance(V2[np.unique(F2)], V1, F1)
    return math.sqrt(max(float(d12.max()), float(d21.max())))


def extrapolate_levels(levels: Sequence[Mapping[str, float]], key: str) -> tuple[float, float]:
    """Richardson extrapolation (:func:`solver.richardson.extrapolate`) of ``key`` over per-level records, ours
    (``SolveResult.levels``: ``"area"``, ``"multiplier"``) or Evolver's (``EvolverResult.levels``: ``"area"``,
    ``"pressure"``): ``(estimate, error estimate)``."""
    return extrapolate([lv[key] for lv in levels])


def evolver_levels(problem: Problem, levels: int, *, schedule: Mapping[str, Any] | None = None,
                   timeout_s: float = EVOLVER_TIMEOUT_S) -> EvolverResult:
    """Surface Evolver on ``problem`` with as many levels as our ``solve(..., levels=levels)`` (``levels - 1``
    refinements), with ``schedule`` (``run_evolver`` keywords, e.g. :data:`EVOLVER_BRICK_SCHEDULE`)."""
    return run_evolver(problem, refine_levels=levels - 1, timeout_s=timeout_s, **dict(schedule or {}))


def solve_both(problem: Problem, levels: int, settings: SolverSettings | None = None, *,
               schedule: Mapping[str, Any] | None = EVOLVER_BRICK_SCHEDULE,
               timeout_s: float = EVOLVER_TIMEOUT_S) -> tuple[SolveResult, EvolverResult]:
    """Ours (``solve(problem, settings, levels=levels)``) and Evolver's (:func:`evolver_levels`) on the same
    ``problem``, concurrently (Evolver is a subprocess; it runs from a thread while ours runs here). An
    exception in the Evolver run is re-raised here, after our solve finished."""
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["evolver"] = evolver_levels(problem, levels, schedule=schedule, timeout_s=timeout_s)
        except Exception as error:  # re-raised in the caller's thread
            box["error"] = error

    thread = threading.Thread(target=run)
    thread.start()
    ours = solve(problem, settings or SolverSettings(), levels=levels)
    thread.join()
    if "error" in box:
        raise box["error"]
    return ours, box["evolver"]

"""A generic constant-mean-curvature (Plateau) solver on triangle meshes.

It knows circles, planes and volumes, not bricks::

    >>> from solver import shapes, solve
    >>> result = solve(shapes.liquid_bridge(radius=1.0, length=2.0, volume=7.539823, edge=0.25))
    >>> result.converged, round(2 * result.mean_curvature, 3)
    (True, 1.169)

The public API is what this module exports: a :class:`Problem` (with its :class:`Circle` and :class:`Plane`
constraints; :class:`MeshError` when it is not a valid mesh), :func:`solve` with its :class:`SolverSettings`,
returning a frozen :class:`SolveResult` (face labels :data:`OUTER`, :data:`INNER`, :data:`WETTED`,
:data:`CLOSURE`), and :class:`Interrupted` (raised when ``should_stop`` says so). The modules behind it:
:mod:`solver.shapes` (problem builders, ``with_circle_radii``), :mod:`solver.solve` (first-level starts,
named volumes, wall thickness, continuation in the circle radii ``continue_radii``),
:mod:`solver.geometry`, :mod:`solver.newton`, :mod:`solver.refine`, :mod:`solver.adapt` (pure functions on
``(V, F)`` arrays), :mod:`solver.richardson` (extrapolation), :mod:`solver.io` (PLY / STL),
:mod:`solver.gravity` (a density mismatch's body force), :mod:`solver.sensitivity` (linear response), and
:mod:`solver.evolver`, which drives Surface Evolver on the same :class:`Problem`. :mod:`solver.testing` holds
what only the tests and the bench use (the Surface Evolver harness).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

from solver.settings import SolverSettings

if TYPE_CHECKING:
    from solver.gravity import Gravity
    from solver.newton import Interrupted
    from solver.problem import Circle, MeshError, Plane, Problem
    from solver.result import CLOSURE, INNER, OUTER, WETTED, SolveResult
    from solver.solve import solve

__all__ = [
    "CLOSURE", "Circle", "Gravity", "INNER", "Interrupted", "MeshError", "OUTER", "Plane", "Problem", "SolveResult",
    "SolverSettings", "WETTED", "solve",
]

_LAZY = {
    "Gravity": "solver.gravity", "Interrupted": "solver.newton", "Circle": "solver.problem",
    "MeshError": "solver.problem", "Plane": "solver.problem", "Problem": "solver.problem", "CLOSURE": "solver.result",
    "INNER": "solver.result", "OUTER": "solver.result", "WETTED": "solver.result", "SolveResult": "solver.result",
}
"""Names loaded on first use: a project file reads ``SolverSettings`` (pydantic only) and must not pay for NumPy
and SciPy (~0.5 s of start-up for ``liquifab check`` and ``--help``)."""


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'solver' has no attribute {name!r}")


class _SolverPackage(types.ModuleType):
    """``solver.solve`` is both a submodule and the function exported here. The import system sets the package's
    attribute to the submodule when it first loads it; this property keeps the attribute the function (as the
    eager ``from solver.solve import solve`` did), and the submodule stays reachable as ``solver.solve`` in
    ``sys.modules`` (``from solver.solve import wall_thickness``)."""

    @property
    def solve(self):
        return importlib.import_module("solver.solve").solve

    @solve.setter
    def solve(self, value) -> None:
        if not isinstance(value, types.ModuleType):
            raise AttributeError("solver.solve is the solver's entry point; patch solver.solve.solve instead")


sys.modules[__name__].__class__ = _SolverPackage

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

from solver.gravity import Gravity
from solver.newton import Interrupted
from solver.problem import Circle, MeshError, Plane, Problem
from solver.result import CLOSURE, INNER, OUTER, WETTED, SolveResult
from solver.settings import SolverSettings
from solver.solve import solve

__all__ = [
    "CLOSURE", "Circle", "Gravity", "INNER", "Interrupted", "MeshError", "OUTER", "Plane", "Problem", "SolveResult",
    "SolverSettings", "WETTED", "solve",
]

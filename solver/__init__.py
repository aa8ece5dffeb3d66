"""A generic constant-mean-curvature (Plateau) solver on triangle meshes.

It knows circles, planes and volumes, not bricks::

    >>> from solver import shapes, solve
    >>> result = solve(shapes.liquid_bridge(radius=1.0, length=2.0, volume=7.539823, edge=0.25))
    >>> result.converged, round(2 * result.mean_curvature, 3)
    (True, 1.169)

Internals are pure functions on ``(V, F)`` arrays (:mod:`solver.geometry`, :mod:`solver.newton`,
:mod:`solver.refine`); :func:`solve` runs the refinement schedule and returns a frozen
:class:`SolveResult`. :mod:`solver.evolver` drives Surface Evolver on the same :class:`Problem`.
"""

from solver.newton import Interrupted
from solver.problem import Circle, Plane, Problem
from solver.result import CLOSURE, INNER, LABEL_NAMES, OUTER, WETTED, SolveResult
from solver.settings import SolverSettings
from solver.shapes import BoxRing
from solver.solve import cavity_volume, closing_volume, solve, uniform_volume, wall_thickness

__all__ = [
    "BoxRing", "CLOSURE", "Circle", "INNER", "Interrupted", "LABEL_NAMES", "OUTER", "Plane", "Problem", "SolveResult",
    "SolverSettings", "WETTED", "cavity_volume", "closing_volume", "solve", "uniform_volume", "wall_thickness",
]

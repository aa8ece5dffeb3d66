"""What a default brick solve promises (issue 3, README): 2·10⁻⁴ relative area, 10⁻³ relative ``H`` and
0.05 mm in wall thickness — checked on the reference brick against the same solve one level finer.

The default solve runs levels 0..2 (edges 8, 4, 2 mm, 47k triangles); the reference runs levels 0..3
(1 mm, 188k triangles), whose extrapolated area is about 20× more accurate (its own error estimate is
2·10⁻⁶). Both are Richardson extrapolations of O(h²) sequences, so their difference bounds the default's
discretisation error. This is self-convergence, not an independent number: the independent check
against Surface Evolver is ``test_solver_vs_evolver.py``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bricks import BrickSpec, Ring
from liquifab.solving import brick_levels, brick_problem
from solver import SolverSettings
from solver.solve import solve

pytestmark = pytest.mark.slow

AREA_RTOL = 2e-4
H_RTOL = 1e-3
THICKNESS_MM = 0.05


@pytest.fixture(scope="module")
def default_and_finer():
    spec = BrickSpec(size=80.0, volume=60000.0,
                     rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    settings = SolverSettings()
    problem = replace(brick_problem(spec, settings), volume=60000.0)
    levels = brick_levels(spec, settings)
    assert levels == 3
    default = solve(problem, settings, levels=levels)
    finer = solve(problem, settings, levels=levels + 1)
    return default, finer


def test_both_converge(default_and_finer):
    default, finer = default_and_finer
    assert default.converged, default.reason
    assert finer.converged, finer.reason
    assert len(finer.levels) == len(default.levels) + 1


def test_area_within_the_default_accuracy(default_and_finer):
    default, finer = default_and_finer
    assert abs(default.area - finer.area) / finer.area <= AREA_RTOL, (default.area, finer.area)


def test_mean_curvature_within_the_default_accuracy(default_and_finer):
    default, finer = default_and_finer
    assert abs(default.mean_curvature - finer.mean_curvature) / abs(finer.mean_curvature) <= H_RTOL


def test_wall_thickness_within_the_default_accuracy(default_and_finer):
    default, finer = default_and_finer
    for name in ("thickness_min", "thickness_mean", "thickness_max"):
        assert abs(getattr(default, name) - getattr(finer, name)) <= THICKNESS_MM, name


def test_wall_thickness_field_within_the_default_accuracy(default_and_finer):
    """Not only the summary numbers: the whole thickness field, default vertices against the finer surface."""
    import igl

    from solver.result import INNER, OUTER

    default, finer = default_and_finer
    inner = np.unique(default.faces[default.face_labels == INNER])
    # the finer solve's wall at the default's inner vertices: distance from them to the finer outer surface
    d2, _, _ = igl.point_mesh_squared_distance(default.vertices[inner], finer.vertices,
                                               finer.faces[finer.face_labels == OUTER])
    finer_wall = np.sqrt(d2)
    assert np.max(np.abs(default.vertex_thickness[inner] - finer_wall)) <= THICKNESS_MM

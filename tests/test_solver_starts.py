"""Starts that do not decide the answer, honest verdicts, fast refusals (issue 13, items 2, 3, 6 and 7).

The issue-13 brick (a different ring on every face, L = 80 mm) used to be refused in its canonical frame: its
first level pinched off after twelve remeshes and the refusal blamed a closing volume below the asked volume.
The first level now tries more than one start (``solver.solve.FIRST_LEVEL_STARTS``) and keeps the first stable
equilibrium whose walls do not cross; the brick solves and agrees with Surface Evolver on the same problem.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from bricks import BrickSpec, Ring
from liquifab.solving import SolveError, brick_problem, solution_summary, solve_brick
from solver import WETTED, SolverSettings, shapes, solve
from solver.problem import check_mesh
from solver.solve import FIRST_LEVEL_STARTS

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
ISSUE_RADII = ((23.3, 27.2), (14.3, 20.2), (15.5, 20.5), (16.3, 22.0), (12.0, 17.3), (21.6, 29.7))
"""(r_in, r_out) per face +x, −x, +y, −y, +z, −z of the brick of issue 13, mm."""
TWO_LEVELS = SolverSettings(edge_length_mm=3.2, tolerance=1e-2)
"""Two levels (6.24 mm from its 3.9 mm ring, then 3.12 mm) and no extra level: enough for the tolerances below
(measured at 63.8 ml: area 1.6e-5, H 1.8e-4, wall 0.018 mm from Evolver's), ~8 s of CPU."""
COARSE = SolverSettings(edge_length_mm=8.0, tolerance=1e-2)
"""The first level only: behaviour, not accuracy."""

EVOLVER = {
    58000.0: (29734.2208, -0.00591162),
    63800.0: (29667.41, -0.0056137),
    70000.0: (29599.6362, -0.00531891),
}
"""Surface Evolver on the same problems (``solver.testing.EVOLVER_BRICK_SCHEDULE``, levels 0-2, area and
H Richardson-extrapolated): (area mm², H 1/mm). 63.8 ml from the issue (wall ≥ 1.41 mm, no negative
eigenvalue); 58 and 70 ml measured with ``solver.testing.evolver_levels`` (their own error estimates 0.26 and 0.14 mm²)."""
AREA_RTOL = 2e-4
"""Issue 13's promise for a brick Evolver solves (measured at two levels: 1.6e-5 at 63.8 ml)."""
H_RTOL = 1e-3
"""... and for H, relative to max(|H|, 1e-3 /mm) (measured 1.8e-4)."""
WALL_ATOL_MM = 0.05
"""... and for the thinnest wall against Evolver's 1.41 mm at 63.8 ml (measured 1.392 mm: 0.018)."""
REFUSAL_CPU_S = 10.0
"""Issue 13: a refusal within 10 s. Measured as CPU time of this process (the CI machine is shared, so wall
time depends on the neighbours): 7.5-8.5 s for the refusals below (the pinch-off includes the radius
continuation that is tried first)."""


def issue_brick(volume: float) -> BrickSpec:
    return BrickSpec(size=80.0, volume=volume, rings=[Ring(face=f, r_in=a, r_out=b) for f, (a, b) in
                                                      zip(FACES, ISSUE_RADII)])


def six(r_in: float, r_out: float, volume: float = 60000.0) -> BrickSpec:
    return BrickSpec(size=80.0, volume=volume, rings=[Ring(face=f, r_in=r_in, r_out=r_out) for f in FACES])


@pytest.mark.parametrize("volume", sorted(EVOLVER))
def test_issue_brick_solves_and_agrees_with_evolver(volume):
    result = solve_brick(issue_brick(volume), TWO_LEVELS)
    assert result.converged, result.reason
    area, H = EVOLVER[volume]
    assert abs(result.area - area) / area <= AREA_RTOL, (result.area, area)
    assert abs(result.mean_curvature - H) / max(abs(H), 1e-3) <= H_RTOL, (result.mean_curvature, H)
    assert result.thickness_min > 0
    if volume == 63800.0:
        assert abs(result.thickness_min - 1.41) <= WALL_ATOL_MM, result.thickness_min
    assert result.stable is not False
    assert result.levels[0]["start"] in FIRST_LEVEL_STARTS


def test_crossing_walls_are_not_converged_in_the_solver():
    """5 ml between six 20/25 rings (the closing volume is about 32 ml): ``solver.solve`` itself says no,
    naming why (a 16 mm mesh: the verdict, not the accuracy, is checked)."""
    rings = []
    for axis in range(3):
        for sign in (1, -1):
            normal, u_axis = np.zeros(3), np.zeros(3)
            normal[axis], u_axis[(axis + 1) % 3] = sign, 1.0
            rings.append(shapes.BoxRing(tuple(40.0 * normal), tuple(normal), tuple(u_axis), 20.0, 25.0))
    result = solve(shapes.box_rings(80.0, rings, volume=5000.0, edge=16.0), COARSE, levels=1)
    assert not result.converged
    assert result.thickness_min < 0
    assert "walls cross at V = 5000 mm³" in result.reason, result.reason


def test_refusal_below_the_closing_volume_is_fast_and_says_why():
    started = time.process_time()
    with pytest.raises(SolveError) as refused:
        solve_brick(six(20.0, 25.0, 5000.0), COARSE)
    spent = time.process_time() - started
    message = str(refused.value)
    assert "walls cross at V = 5000 mm³" in message
    # the closing volume was computed for this message, and 5 ml is below it: said so, with the number
    closing = float(message.split("closing volume is about ")[1].split(" ")[0])
    assert 5000.0 < closing < 60000.0
    assert spent <= REFUSAL_CPU_S, spent


def test_pinch_off_is_refused_fast_and_names_the_level():
    """Six 15/20 rings at 60 ml: a fold (see tests/test_brick_variety.py), reported at the first level."""
    started = time.process_time()
    result = solve_brick(six(15.0, 20.0), COARSE)
    spent = time.process_time() - started
    assert not result.converged
    assert result.reason.startswith("level 0:") and "pinches off" in result.reason, result.reason
    assert "radius continuation from rings 5 mm wider" in result.reason  # tried, and lost on the last step
    assert spent <= REFUSAL_CPU_S, spent


def test_radius_continuation_reaches_rings_the_box_start_misses():
    """Six 15.25/20.25 rings at 60 ml: both box starts pinch off at the first level; continuation from 20.25/25.25
    rings (1 mm steps) follows the shell down to them (the README's known limit, now automatic)."""
    result = solve_brick(six(15.25, 20.25), COARSE)
    assert result.converged, result.reason
    assert result.thickness_min > 0 and result.stable is not False
    assert result.reason.endswith("first level by radius continuation from rings 5 mm wider"), result.reason


def test_named_volume_keeps_the_mesh_area_and_its_own_field():
    """``volume = "closing"``: the named volume is its own field, the levels are levels only, and
    solution.json's ``area_mesh_mm2`` is the finest level's area (it was 0.0)."""
    result = solve_brick(BrickSpec(size=80.0, volume="closing", rings=[Ring(face=f, r_in=20.0, r_out=25.0)
                                                                        for f in FACES]), COARSE)
    assert set(result.named_volumes) == {"closing_volume_mm3"}
    assert all("level" in level for level in result.levels)
    summary = solution_summary(result)
    assert len(result.levels) == 1  # one level: the mesh area is the area
    assert summary["area_mesh_mm2"] == pytest.approx(result.area, rel=1e-12)
    assert summary["closing_volume_mm3"] == pytest.approx(result.volume, rel=1e-6)


def test_moving_the_rims_keeps_the_wetted_annuli_between_them():
    """``solver.shapes.with_circle_radii`` (the continuation's step): pinned vertices on the new circles, the
    wetted annuli's vertices between the new rims, the mesh still valid."""
    problem = brick_problem(six(20.0, 25.0))
    moved = shapes.with_circle_radii(problem, [c.radius - 1.5 for c in problem.circles])
    check_mesh(moved, 1e-12)
    wetted = np.unique(moved.faces[moved.face_labels == WETTED])
    points = moved.vertices[wetted]
    axis = np.argmax(np.abs(points), axis=1)
    in_plane = points.copy()
    in_plane[np.arange(len(points)), axis] = 0.0
    rho = np.linalg.norm(in_plane, axis=1)  # every ring is centred on its face
    assert rho.min() == pytest.approx(18.5, abs=1e-9) and rho.max() == pytest.approx(23.5, abs=1e-9)
    free = ~moved.fixed
    assert np.array_equal(moved.vertices[free], problem.vertices[free])

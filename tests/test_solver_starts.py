"""Starts that do not decide the answer, honest verdicts, refusals that say why (issue 13, items 2, 3, 6 and 7).

How fast a refusal is (issue 13: within 10 s) is a benchmark, not a test: ``python -m bench solver``, table (c).

The issue-13 brick (a different ring on every face, L = 80 mm) used to be refused in its canonical frame: its
first level pinched off after twelve remeshes and the refusal blamed a closing volume below the asked volume.
The first level now tries more than one start (``solver.solve.FIRST_LEVEL_STARTS``) and keeps the first stable
equilibrium whose walls do not cross; the brick solves and agrees with Surface Evolver on the same problem.
"""

from __future__ import annotations

import numpy as np
import pytest

from bricks import BrickSpec, Ring
from liquifab.solving import CLOSING_HINT_RTOL, SolveError, brick_problem, coarse_edge, solution_summary, solve_brick
from solver import INNER, WETTED, SolverSettings, evolver, shapes, solve
from solver.problem import Problem, check_mesh
from solver.solve import FIRST_LEVEL_STARTS, closing_volume, closing_volume_estimate, wall_thickness
from solver.testing import EVOLVER_CAMPAIGN_SCHEDULE, evolver_levels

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


CAMPAIGN_03 = ((18.85, 26.83), (17.77, 24.26), (11.28, 19.08), (14.7, 21.86), (12.94, 19.62), (14.62, 19.53))
"""(r_in, r_out) per face of campaign brick 03 (tests/test_solver_campaign.py, seed 13 003), V = 64 300 mm³."""
CAMPAIGN_03_EVOLVER = (29834.881, -0.0077994, 0.790, 7.873)
"""Surface Evolver on brick 03's coarse problem, levels 0-1 (the campaign's schedule), area and H extrapolated,
walls on its finest mesh: (area mm², H 1/mm, thinnest, thickest wall mm), measured by the campaign 2026-12-16."""
CAMPAIGN_03_H_RTOL = 2e-3
"""H of two coarse levels against Evolver's: measured 1.06e-3 (the campaign's 1e-3 is missed: a strict xfail
there); the shape itself is checked by the area and walls to the campaign's tolerances."""


def test_a_thinner_start_finds_the_shell_the_default_start_loses():
    """Campaign brick 03 pinches off at level 0 from both ways of the default box start; the thinner start
    (``solver.shapes.THIN_INSET_FRACTIONS``) converges to Evolver's shell."""
    spec = BrickSpec(size=80.0, volume=64300.0, rings=[Ring(face=f, r_in=a, r_out=b) for f, (a, b) in
                                                       zip(FACES, CAMPAIGN_03)])
    result = solve_brick(spec, SolverSettings(edge_length_mm=coarse_edge(spec) / 2, tolerance=1e-2))
    assert result.converged, result.reason
    assert result.levels[0]["start"] == "start 2" and result.stable is not False
    area, H, thinnest, thickest = CAMPAIGN_03_EVOLVER
    assert abs(result.area - area) / area <= AREA_RTOL, result.area
    assert abs(result.mean_curvature - H) / abs(H) <= CAMPAIGN_03_H_RTOL, result.mean_curvature
    assert abs(result.thickness_min - thinnest) <= WALL_ATOL_MM, result.thickness_min
    assert abs(result.thickness_max - thickest) <= WALL_ATOL_MM, result.thickness_max


def _six_rings_box(volume: float | None, edge: float = 16.0) -> Problem:
    """Six 20/25 rings on an 80 mm cube as a generic ``solver`` problem (16 mm edges: 538 vertices)."""
    rings = []
    for axis in range(3):
        for sign in (1, -1):
            normal, u_axis = np.zeros(3), np.zeros(3)
            normal[axis], u_axis[(axis + 1) % 3] = sign, 1.0
            rings.append(shapes.BoxRing(tuple(40.0 * normal), tuple(normal), tuple(u_axis), 20.0, 25.0))
    return shapes.box_rings(80.0, rings, volume=volume, edge=edge)


def test_crossing_walls_are_not_converged_in_the_solver():
    """5 ml between six 20/25 rings (the closing volume is about 32 ml): ``solver.solve`` itself says no,
    naming why (a 16 mm mesh: the verdict, not the accuracy, is checked)."""
    result = solve(_six_rings_box(5000.0), COARSE, levels=1)
    assert not result.converged
    assert result.thickness_min < 0
    assert "walls cross at V = 5000 mm³" in result.reason, result.reason


def test_a_remeshed_start_that_never_remeshed_is_the_plain_start():
    """What lets a refusal skip the plain start (``solver.solve._never_remeshed``): a remeshed start whose remesh
    check never fired ran exactly the plain start's iterations, so both end on the same vertices and verdict (5 ml
    on the 8 mm mesh of the bench's refusal; on 16 mm the remeshed start remeshes twice)."""
    from solver.solve import _never_remeshed, _try_start

    problem = _six_rings_box(5000.0, edge=8.0)
    remeshed = _try_start(problem, "remeshed", COARSE, lambda record: None, None, 0.5)
    plain = _try_start(problem, "plain", COARSE, lambda record: None, None, 0.5)
    assert _never_remeshed(remeshed[1]) and remeshed[2] is not None and "walls cross" in remeshed[2]
    assert np.array_equal(remeshed[0].vertices, plain[0].vertices) and np.array_equal(remeshed[0].faces, plain[0].faces)
    assert (remeshed[1].iterations, remeshed[2], remeshed[4]) == (plain[1].iterations, plain[2], plain[4])


def test_closing_volume_estimate_agrees_with_the_bisection():
    """The closing volume a refusal names (``closing_volume_estimate``: secant steps, 5 averaging iterations per
    solve, bracketed to 1 %) against ``closing_volume`` (fixed steps then bisection, each solve fully averaged,
    bracketed to 0.1 %) on the same mesh: measured 37239 against 37171 mm³ (1.8e-3) on this 16 mm mesh, 32284
    against 32164 (3.7e-3) on 8 mm; the estimate's own bracket, 1 %, is the tolerance."""
    problem = _six_rings_box(None)
    reference, _ = closing_volume(problem, start_volume=61440.0, relative_tolerance=1e-3)
    estimate = closing_volume_estimate(problem, start_volume=61440.0, relative_tolerance=CLOSING_HINT_RTOL)
    assert estimate == pytest.approx(reference, rel=CLOSING_HINT_RTOL)


def test_refusal_below_the_closing_volume_says_why():
    with pytest.raises(SolveError) as refused:
        solve_brick(six(20.0, 25.0, 5000.0), COARSE)
    message = str(refused.value)
    assert "walls cross at V = 5000 mm³" in message
    assert "start 2" not in message  # crossed deeply from the first start: no further start is tried
    # the closing volume was computed for this message, and 5 ml is below it: said so, with the number
    closing = float(message.split("closing volume is about ")[1].split(" ")[0])
    assert 5000.0 < closing < 60000.0


def test_pinch_off_is_refused_and_names_the_level():
    """Six 15/20 rings at 60 ml: a fold (see tests/test_brick_variety.py), reported at the first level."""
    result = solve_brick(six(15.0, 20.0), COARSE)
    assert not result.converged
    assert result.reason.startswith("level 0:") and "pinches off" in result.reason, result.reason
    assert "start 2: mesh degenerated" in result.reason  # the thinner start was tried
    assert "radius continuation from rings 5 mm wider" in result.reason  # tried, and lost on the last step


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


def four(r_in: float, r_out: float, volume: float) -> BrickSpec:
    """Rings on the four side faces (+x, −x, +y, −y); ±z bare."""
    return BrickSpec(size=80.0, volume=volume, rings=[Ring(face=f, r_in=r_in, r_out=r_out) for f in FACES[:4]])


def _evolver_shell_verdict(spec: BrickSpec) -> str | None:
    """None when Surface Evolver reaches a valid shell on the brick's coarse problem (converged, walls apart, every
    face once), else what it reached instead."""
    problem = brick_problem(spec, COARSE, volume=float(spec.volume))
    try:
        theirs = evolver_levels(problem, 1, schedule=EVOLVER_CAMPAIGN_SCHEDULE)
    except evolver.EvolverFailed as error:
        return f"failed: {str(error).splitlines()[0]}"
    if not theirs.converged:
        return f"not converged: {theirs.reason}"
    keys = np.sort(theirs.faces, axis=1)
    if len(np.unique(keys, axis=0)) < len(keys):
        return "a face twice (a neck collapsed onto itself)"
    thickness = wall_thickness(theirs, theirs.vertices)
    thinnest = float(np.nanmin(thickness[np.unique(theirs.faces[theirs.face_labels == INNER])]))
    return f"walls cross ({thinnest:.1f} mm)" if thinnest < 0 else None


@pytest.mark.evolver
@pytest.mark.skipif(not evolver.available(), reason="Surface Evolver ('evolver') not on PATH")
@pytest.mark.parametrize("spec", [six(15.0, 20.0), four(20.0, 25.0, 60000.0), four(20.0, 25.0, 100000.0)],
                         ids=["six-15/20", "four-20/25-60ml", "four-20/25-100ml"])
def test_evolver_finds_no_shell_where_ours_refuses(spec):
    """The bricks still refused (six 15/20 rings; 20/25 rings on four faces, README "Known limits"): Surface Evolver
    from the same start reaches no valid shell either (measured: not converged, walls crossed by 15 mm; not
    converged, walls 3.2-17 mm; converged only with one inner face doubled, its inner surface shrunk from 1156 to
    278 faces). Ours pinches off on all three (the test above for six 15/20; the four-face ones measured at ~7 s
    each, not repeated here)."""
    verdict = _evolver_shell_verdict(spec)
    assert verdict is not None, "Evolver found a valid shell: this brick is feasible, and ours refuses it"

"""Brick variants beyond the reference: smaller rings, two rings on a face, bare faces, the sheet model.

The behaviour tests use coarse meshes (``edge_length_mm = 8``: the first level only); the last test solves
three variants with default settings (three levels) and checks them against Surface Evolver on the same
problem. The numbers in the comments were measured on the 2-core CI machine.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bricks import BrickSpec, Ring
from liquifab.solving import brick_problem, solve_brick
from solver import SolverSettings, evolver
from solver import geometry as geo
from solver.adapt import solve_level_adaptive
from solver.newton import solve_level
from solver.problem import check_mesh
from solver.solve import wall_thickness
from solver.testing import extrapolate_levels, solve_both

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
COARSE = SolverSettings(edge_length_mm=8.0, tolerance=1e-2)

pytestmark = pytest.mark.slow


def six(r_in: float, r_out: float) -> BrickSpec:
    return BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=r_in, r_out=r_out) for f in FACES])


def two_on_x() -> BrickSpec:
    rings = [Ring(face="+x", center=(18.0, 0.0), r_in=10.0, r_out=14.0),
             Ring(face="+x", center=(-18.0, 0.0), r_in=10.0, r_out=14.0)]
    return BrickSpec(size=80.0, volume=60000.0, rings=rings + [Ring(face=f, r_in=20.0, r_out=25.0) for f in FACES[1:]])


def five_faces() -> BrickSpec:
    return BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in FACES[:5]])


def four_faces_wide() -> BrickSpec:
    """Rings on the four side faces only (±z bare), wide enough for the junction to exist (see below)."""
    return BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=30.0, r_out=35.0) for f in FACES[:4]])


def sheet_five() -> BrickSpec:
    return BrickSpec(size=80.0, model="sheet", rings=[Ring(face=f, r=22.5) for f in FACES[:5]])


def test_small_rings_used_to_cross_and_now_solve():
    """r_in = 16 on all six faces: without remeshing the coarse level ends with the inner and outer surfaces
    crossed (measured minimum wall −1.8 mm, which the brick solve misreported as "below the closing
    volume"); with remeshing it converges with a positive wall (area 29848.8 mm², H −0.0055656 /mm)."""
    problem = replace(brick_problem(six(16.0, 21.0)), volume=60000.0)
    plain = solve_level(problem)
    assert np.nanmin(wall_thickness(problem, plain.vertices)) < 0
    remeshed, level = solve_level_adaptive(problem)
    assert level.converged, level.reason
    check_mesh(remeshed, 1e-12)
    assert np.nanmin(wall_thickness(remeshed, remeshed.vertices)) > 0
    assert geo.volume(remeshed.vertices, remeshed.faces) == pytest.approx(60000.0, rel=1e-9)
    # its area and H are checked against Surface Evolver on the same mesh in the next test, not against our own run


def test_two_rings_on_one_face():
    result = solve_brick(two_on_x(), COARSE)
    assert result.converged, result.reason
    assert result.thickness_min > 0
    assert result.volume == pytest.approx(60000.0, rel=1e-9)


def test_bare_face():
    result = solve_brick(five_faces(), COARSE)
    assert result.converged, result.reason
    assert result.thickness_min > 0


def test_sheet_model_on_five_faces():
    result = solve_brick(sheet_five(), COARSE)
    assert result.converged, result.reason
    assert result.mean_curvature == 0.0


def test_genuine_pinch_off_still_reported():
    """r_in = 15, r_out = 20 at 60 ml: continuation in the ring radius from the reference (20/25) follows the
    family down to r_in = 15.25 (the tunnels' necks narrowing below the ring radius, 14.4 mm) and loses it
    before 15.0 — a fold, not a mesh artefact. The solve must say so rather than return a surface."""
    result = solve_brick(six(15.0, 20.0), COARSE)
    assert not result.converged
    assert "pinches off" in result.reason


@pytest.mark.evolver
@pytest.mark.skipif(not evolver.available(), reason="Surface Evolver ('evolver') not on PATH")
def test_small_rings_against_evolver():
    """Surface Evolver on the same problem and mesh (our remeshed, converged coarse level as its start):
    measured area 29822.31 against ours 29848.77 (8.9e-4), H −0.0054968 against −0.0055656 (1.2 %); Evolver's
    own energy tolerance (1e-10) is not met on this level, so the H tolerance is loose."""
    problem = replace(brick_problem(six(16.0, 21.0)), volume=60000.0)
    remeshed, level = solve_level_adaptive(problem)
    assert level.converged, level.reason
    ours = geo.area(remeshed.vertices, remeshed.faces, remeshed.tension)
    theirs = evolver.run_evolver(remeshed, refine_levels=0, timeout_s=300)
    assert theirs.area == pytest.approx(ours, rel=1e-3)
    assert theirs.mean_curvature == pytest.approx(0.5 * level.multiplier, rel=0.02)


# ---- default settings (three levels), against Surface Evolver on the same problem --------------------------
VARIETY_AREA_RTOL = 3e-5
VARIETY_H_RTOL = 1e-3
"""About 10× the largest measured disagreement (areas within 3.4e-6, H within 1e-4 on the bare face; each case's
docstring has its numbers)."""


def _default_against_evolver(spec: BrickSpec):
    """Ours with default settings and Evolver (``solver.testing.EVOLVER_BRICK_SCHEDULE``) on the same problem."""
    from liquifab.solving import brick_levels

    settings = SolverSettings()
    levels = brick_levels(spec, settings)
    volume = None if spec.volume is None else float(spec.volume)
    problem = replace(brick_problem(spec, settings), volume=volume)
    ours, ev = solve_both(problem, levels, settings)
    assert ours.converged, ours.reason
    assert ev.converged, ev.reason
    ev_area, _ = extrapolate_levels(ev.levels, "area")
    assert abs(ours.area - ev_area) / ev_area <= VARIETY_AREA_RTOL, (ours.area, ev_area)
    if volume is not None:
        ev_H = 0.5 * extrapolate_levels(ev.levels, "pressure")[0]
        assert abs(ours.mean_curvature - ev_H) / abs(ev_H) <= VARIETY_H_RTOL, (ours.mean_curvature, ev_H)
    return ours, ev


@pytest.mark.parametrize("make", [two_on_x, five_faces, four_faces_wide, sheet_five],
                         ids=["two-rings-on-a-face", "bare-face", "two-bare-faces", "sheet"])
@pytest.mark.evolver
@pytest.mark.skipif(not evolver.available(), reason="Surface Evolver ('evolver') not on PATH")
def test_default_solve_agrees_with_evolver(make):
    """Measured with default settings, ours against Evolver (extrapolated, levels 0..2 each): two rings 10/14
    on +x (coarse 6.4 mm): 30446.70 / 30446.60 mm² (3e-6), H −0.0041057 both (7e-6); one bare face:
    27999.08 / 27998.98 mm² (3e-6), H −0.0036235 / −0.0036231 (1e-4); the sheet on five faces (H = 0):
    14106.83 / 14106.80 mm² (2e-6). Ours 18 / 7 / 2 s, Evolver 39 / 23 / 4 s. Rings 30/35 on the four side
    faces only: 29455.33 / 29455.26 mm² (2e-6), H −0.0016444 / −0.0016443 (2e-5)."""
    ours, _ = _default_against_evolver(make())
    assert ours.thickness_min is None or ours.thickness_min > 0


def test_four_rings_in_a_plane_need_wide_rings():
    """Rings on the four side faces only: the inner surface is a four-armed junction in one plane with nothing
    holding it open across the bare ±z faces. Its zero-thickness analogue (the sheet model, H = 0) pinches off
    at r = 22.5 mm and converges at r = 30 mm, as a catenoid does past and before its fold; the shell 20/25
    pinches off at 60 ml (and at 100 ml), while 30/35 converges (see the Evolver test above)."""
    def sheet(r):
        spec = BrickSpec(size=80.0, model="sheet", rings=[Ring(face=f, r=r) for f in FACES[:4]])
        return solve_brick(spec, COARSE)

    assert "pinches off" in sheet(22.5).reason
    assert sheet(30.0).converged
    narrow = solve_brick(BrickSpec(size=80.0, volume=60000.0,
                                   rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in FACES[:4]]), COARSE)
    assert not narrow.converged and "pinches off" in narrow.reason

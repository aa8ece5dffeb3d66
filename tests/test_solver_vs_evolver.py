"""Our solver against Surface Evolver on the reference brick (issue 3): the same coarse ``brick_problem`` (80 mm
cube, six rings r_in = 20, r_out = 25, shell, V = 60000 mm³) handed to both.

What is compared, and why:

* **Area: the Richardson-extrapolated values**, each solver extrapolating its own levels 0..LEVEL. The
  level-k meshes are *not* the same discretisation: our Newton moves vertices along the normal with
  tangential smoothing, Evolver alternates 3D gradient steps, vertex averaging (``V``) and equiangulation
  (``u``) with normal-only Newton steps - at level 0 Evolver's discrete area is 0.15 % below ours, at
  level 2 0.009 %. Equal level-k areas
  would be a coincidence, not a check; both extrapolations estimate the same continuum area.
* **H = Δp/2**: our extrapolated multiplier against Evolver's extrapolated body pressure (both sign
  conventions: Δp > 0 when the surface bulges out of the liquid; the brick's H is negative).
* **Surfaces**: two-sided Hausdorff distance between the free surfaces (outer to outer, inner to inner)
  of the two finest meshes, vertices of one to the triangles of the other (``igl.point_mesh_squared_distance``).

LEVEL = 2 is the finest level of a default brick solve (23.5k vertices, 47k faces), so this is the
comparison "at the finest level both reach". The two solvers run concurrently (Evolver is a subprocess).

Evolver's schedule (``solver.testing.EVOLVER_BRICK_SCHEDULE``, shared with the bench and
tests/test_brick_variety.py) uses ``hessian_normal=True``: with the full 3D Newton
(``hessian_normal off``, the bridge's default) the brick's Hessian is indefinite on tangential modes, the
pressure jumps by ~0.3 % per Newton step and no level converges; the old comparison (H 7e-4 apart,
surfaces 0.052 / 0.055 mm) measured that, not a disagreement: the old Evolver level-2 surface lies 0.051 /
0.055 mm from the converged one. Measured with the schedule below (evolver 2.70; Δp per level, pressure
change of the last Newton step < 1e-11 relative, over the last relaxation cycle 2.4e-4, 4.8e-5, 1.9e-5):

=====  =======  ==============  ==============  ==============  ==============
level  facets   Evolver area    Evolver Δp      ours area       ours Δp
=====  =======  ==============  ==============  ==============  ==============
0      2864     29503.452       -0.00865888     29548.584       -0.00872360
1      11456    29384.711       -0.00850364     29395.509       -0.00851059
2      45824    29355.398       -0.00846271     29358.139       -0.00846388
3      183296   29348.120       -0.00845224     29348.818       -0.00845253
=====  =======  ==============  ==============  ==============  ==============

(level 3 is not run here: Evolver 2.5 CPU-minutes, ours 5). Δp differences level to level: Evolver 1.55e-4,
4.09e-5, 1.05e-5 (ratios 3.8, 3.9: O(h²)); ours 2.13e-4, 4.67e-5, 1.14e-5 (ratios 4.56, 4.11: an h⁴ term
at the coarse levels). Extrapolated H = Δp/2: Evolver from levels 1-2 -0.00422454, from 2-3 -0.00422438
(± 4e-5 relative: the change between the two); ours from 1-2 -0.00422416, from 2-3 -0.00422437. Ours
against Evolver: 9e-5 from levels 1-2 (what this module tests), 2e-6 from levels 2-3. Areas: ours
29345.682 (1-2) / 29345.712 (2-3), Evolver 29345.63 / 29345.70: within 2e-6.

Surfaces at level 2: Hausdorff 0.037 mm (outer), 0.026 mm (inner); 99th percentiles 0.013 / 0.021 mm.
Part of it is discretisation: the same comparison between Evolver's own levels 2 and 3 gives 0.019 /
0.023 mm (the chord sag of the 2 mm rim polygon on the r = 25 / 20 mm circles, h²/(8r) = 0.020 / 0.025 mm,
and an O(h²) outward offset of the vertices, median 0.008 mm, that makes up the volume the triangles'
sag loses). Our level-2 vertices lie within 0.015 mm of Evolver's level-3 surface, and the two level-3
surfaces are 0.012 / 0.008 mm apart (99th percentiles 0.003 / 0.005 mm): the difference shrinks as h².
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from bricks import BrickSpec, Ring
from liquifab.solving import brick_problem
from solver import evolver
from solver.result import INNER, OUTER
from solver.settings import SolverSettings
from solver.testing import extrapolate_levels, hausdorff, rel, solve_both

pytestmark = [pytest.mark.evolver, pytest.mark.slow,
              pytest.mark.skipif(not evolver.available(), reason="Surface Evolver ('evolver') not on PATH")]

LEVEL = 2
"""Finest common level (0 = the coarse size/10 mesh)."""
AREA_RTOL = 6e-5
"""Measured 6e-6 between the extrapolated areas (10× margin)."""
H_RTOL = 2e-4
"""The issue's target for H against Evolver: measured 9e-5 (see the module docstring)."""
H_RTOL_DEFAULT = 1e-3
"""The accuracy a default brick solve promises for H (README): this one must hold."""
HAUSDORFF_MM = 0.05
"""The issue's target. Measured 0.037 (outer) and 0.026 mm (inner) at level 2, of which up to ~0.02 mm is
discretisation (Evolver's levels 2 and 3 differ by 0.019 / 0.023 mm)."""
EVOLVER_PRESSURE_RTOL = 1e-8
"""Every Evolver level must have converged: the last Newton step changes Δp by less than this."""


def reference_problem():
    spec = BrickSpec(size=80.0, volume=60000.0, model="shell",
                     rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    return replace(brick_problem(spec, SolverSettings()), volume=60000.0)


@pytest.fixture(scope="module")
def both():
    """Ours (levels 0..LEVEL) and Evolver's on the reference brick, concurrently."""
    return solve_both(reference_problem(), LEVEL + 1)


def test_same_problem_same_meshes(both):
    ours, ev = both
    assert all(level["converged"] for level in ours.levels), ours.levels
    assert [lv["level"] for lv in ev.levels] == list(range(LEVEL + 1))
    # tiny-edge deletion removes ~10 % of the coarse facets in Evolver: the same refinement, not the same count
    assert 0.8 * ours.levels[-1]["faces"] <= ev.levels[-1]["facets"] <= ours.levels[-1]["faces"]
    assert ev.volume == pytest.approx(60000.0, rel=1e-9)
    assert ours.volume == pytest.approx(60000.0, rel=1e-9)


def test_evolver_levels_converged(both):
    _, ev = both
    assert ev.converged, ev.reason
    for lv in ev.levels:
        assert lv["indefinite_hessians"] == 0, lv
        assert lv["pressure_change"] <= EVOLVER_PRESSURE_RTOL * abs(lv["pressure"]), lv
        assert lv["cycle_pressure_change"] <= 1e-3 * abs(lv["pressure"]), lv
    # Δp converges as O(h²): the level-to-level differences shrink by about 4
    p = [lv["pressure"] for lv in ev.levels]
    ratio = (p[1] - p[0]) / (p[2] - p[1])
    assert 3.0 <= ratio <= 5.0, p


def test_extrapolated_area_agrees(both):
    ours, ev = both
    ev_area, _ = extrapolate_levels(ev.levels, "area")
    assert rel(ours.area, ev_area) <= AREA_RTOL, (ours.area, ev_area, [lv["area"] for lv in ev.levels])


def test_mean_curvature_agrees_to_the_default_accuracy(both):
    ours, ev = both
    ev_dp, _ = extrapolate_levels(ev.levels, "pressure")
    assert ours.mean_curvature < 0 and ev_dp < 0  # the same sign convention: this shell is concave overall
    assert rel(ours.mean_curvature, ev_dp / 2) <= H_RTOL_DEFAULT, (ours.mean_curvature, ev_dp / 2)


def test_mean_curvature_agrees(both):
    ours, ev = both
    ev_dp, _ = extrapolate_levels(ev.levels, "pressure")
    assert rel(ours.mean_curvature, ev_dp / 2) <= H_RTOL, (ours.mean_curvature, ev_dp / 2,
                                                            [lv["pressure"] / 2 for lv in ev.levels],
                                                            [lv["multiplier"] / 2 for lv in ours.levels])


def _distance(both, label) -> float:
    ours, ev = both
    return hausdorff(ours.vertices, ours.faces[ours.face_labels == label], ev.vertices, ev.faces[ev.face_labels == label])


@pytest.mark.parametrize("label", [OUTER, INNER], ids=["outer", "inner"])
def test_surfaces_within_hausdorff(both, label):
    assert _distance(both, label) <= HAUSDORFF_MM


def test_schedule_script_options():
    kw = dict(refine_levels=1, iterations_per_level=20, use_hessian=True, energy_tolerance=1e-10,
              max_hessian_steps=30, area_tolerance=None, has_body=True, average=True, equiangulate=True)
    default = evolver._script(**kw)
    assert "hessian_normal off" in default and "g 2;" in default and "lqf_cycle <= 1 " in default
    assert "lqf_ptol := -1.0" in default
    normal = evolver._script(**kw, hessian_normal=True, cycles=2, pressure_tolerance=1e-8)
    assert "hessian_normal on" in normal and "g 2;" not in normal and "lqf_cycle <= 2 " in normal
    assert "lqf_ptol := 1e-08" in normal


# ---- the asymmetric example (a different ring on every face, two off-centre, a 3 mm ring on +z) ----------
ASYMMETRIC_AREA_RTOL = 8e-6
ASYMMETRIC_H_RTOL = 1e-5
"""Measured (both from the same 4.8 mm coarse start, levels 0..2 extrapolated): areas 29597.161 (ours) and
29597.138 mm² (Evolver), 8e-7 apart; H −0.0047111 /mm for both (1e-6). Evolver ≈ 90 s, ours ≈ 20 s. The
tolerances are 10× what was measured."""


@pytest.fixture(scope="module")
def asymmetric_both():
    from liquifab.project import load_project

    spec = load_project(Path(__file__).resolve().parent.parent / "examples" / "asymmetric-brick.toml").bricks[0].spec
    problem = replace(brick_problem(spec, SolverSettings()), volume=float(spec.volume))
    return solve_both(problem, LEVEL + 1)


def test_asymmetric_area_and_H_agree(asymmetric_both):
    ours, ev = asymmetric_both
    assert ours.converged, ours.reason
    assert ev.converged, ev.reason
    ev_area, _ = extrapolate_levels(ev.levels, "area")
    ev_dp, _ = extrapolate_levels(ev.levels, "pressure")
    assert rel(ours.area, ev_area) <= ASYMMETRIC_AREA_RTOL, (ours.area, ev_area)
    assert rel(ours.mean_curvature, ev_dp / 2) <= ASYMMETRIC_H_RTOL, (ours.mean_curvature, ev_dp / 2)

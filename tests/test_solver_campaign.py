"""Seeded random campaign against Surface Evolver (issue 13, item 4).

:data:`CASES` random one-ring-per-face bricks (80 mm cube; per face a ring ``r_out`` in :data:`R_OUT_RANGE_MM`,
width in :data:`WIDTH_RANGE_MM`; a volume in :data:`VOLUME_RANGE_MM3`), each drawn from its own seed
(``numpy.random.default_rng(SEED_BASE + index)``). Each brick runs first with Surface Evolver on the same coarse
``brick_problem`` (``solver.testing.evolver_levels`` with :data:`solver.testing.EVOLVER_CAMPAIGN_SCHEDULE`), then
with ours through the front door's ``solve_brick`` (two levels each: the coarse edge and half of it, so both sides
extrapolate from the same refinements: matched accuracy). Never concurrently: one test is one brick, and
``pytest -n 2`` spreads the bricks over the two workers.

On every brick on which Evolver converges with walls that do not cross, ours must converge and agree with
it: area to :data:`AREA_RTOL`, H to :data:`H_RTOL` relative to ``max(|H|, H_FLOOR_PER_MM)``, the thinnest and
thickest wall to :data:`WALL_ATOL_MM`; where the two-level answers disagree, ours runs again with one level more
(the level its own error estimate asks for) against the same two-level Evolver answer, after checking that the
disagreement lies within both runs' error estimates (why that is fair, measured:
:func:`test_random_brick_agrees_with_evolver`). A brick on which Evolver does not converge, or ends with crossed walls, is
skipped with Evolver's reason (it says nothing about ours); the README's "Solver campaign" gives the pass rate.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from bricks import BrickSpec, Ring
from liquifab.solving import SolveError, brick_problem, coarse_edge, solve_brick
from solver import SolverSettings, evolver
from solver.result import INNER
from solver.solve import wall_thickness
from solver.testing import EVOLVER_CAMPAIGN_SCHEDULE, evolver_levels, extrapolate_levels, rel

pytestmark = [pytest.mark.evolver, pytest.mark.slow,
              pytest.mark.skipif(not evolver.available(), reason="Surface Evolver ('evolver') not on PATH")]

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
SIZE_MM = 80.0
CASES = 20
"""Random bricks in the campaign (the issue asks for at least 20; each costs ~15 s of CPU, a refusal ~100 s)."""
SEED_BASE = 13_000
"""Brick ``i`` is drawn from ``numpy.random.default_rng(SEED_BASE + i)`` (issue 13)."""
R_OUT_RANGE_MM = (18.0, 30.0)
"""Outer ring radius, uniform: from a little below the thinnest rings that converge in the default start (16 mm
inner radius) to 9 mm inside a face edge."""
WIDTH_RANGE_MM = (4.0, 8.0)
"""Ring width ``r_out - r_in``, uniform. At least 4 mm: the coarse edge is then ≥ 6.4 mm (``RING_EDGE_FACTOR``),
which keeps two levels of both solvers within the test budget (a 2 mm ring costs ~25× more: see the bench)."""
VOLUME_RANGE_MM3 = (52_000.0, 76_000.0)
"""Liquid volume, uniform: around the paper's 60 ml prototype, above the closing volume of most draws."""
LEVELS = 2
"""Levels on both sides: the coarse mesh and one refinement; the area and H are extrapolated from the pair."""
CAMPAIGN_TOLERANCE = 1e-2
"""Our solve's area tolerance: a two-level error estimate is ~7e-4 on these meshes, so the default 1e-4 would add
levels (and Evolver would no longer run the same ones); the check against Evolver is what this test is about.
Where the matched levels disagree, the test adds ours' extra level itself (one, not the solver's up to
``solver.solve.EXTRA_LEVELS``: one was enough on every brick measured, and each further one costs ~4× more)."""
AREA_RTOL = 2e-4
"""Issue 13: extrapolated areas within 2e-4 (measured at most ~3e-5 at two levels)."""
H_RTOL = 1e-3
"""Issue 13: H within 1e-3 relative to ``max(|H|, H_FLOOR_PER_MM)``."""
H_FLOOR_PER_MM = 1e-3
"""Issue 13: the floor of the H scale (a brick near zero pressure is compared absolutely)."""
WALL_ATOL_MM = 0.05
"""Issue 13: thinnest and thickest wall within 0.05 mm (each measured on its own finest mesh by
``wall_thickness``: ~4 mm, or ours' ~2 mm when it adds a level)."""


def random_brick(index: int) -> BrickSpec:
    """The ``index``-th brick of the campaign: one ring per face and a volume, from its own seed.

        >>> random_brick(0).size
        80.0
    """
    rng = np.random.default_rng(SEED_BASE + index)
    rings = []
    for face in FACES:
        r_out = round(float(rng.uniform(*R_OUT_RANGE_MM)), 2)
        width = round(float(rng.uniform(*WIDTH_RANGE_MM)), 2)
        rings.append(Ring(face=face, r_in=round(r_out - width, 2), r_out=r_out))
    volume = round(float(rng.uniform(*VOLUME_RANGE_MM3)), -2)
    return BrickSpec(size=SIZE_MM, volume=volume, model="shell", rings=rings)


def describe(spec: BrickSpec) -> str:
    """``"+x 17.3/23.1, ... V 61200"``: the brick in one line, for messages and the README."""
    rings = ", ".join(f"{r.face.value if hasattr(r.face, 'value') else r.face} {r.r_in:g}/{r.r_out:g}" for r in spec.rings)
    return f"{rings}, V {spec.volume:g}"


def evolver_walls(result) -> tuple[float, float]:
    """Thinnest and thickest wall of Evolver's final mesh (inner-surface vertices to the outer surface, signed:
    negative where the surfaces crossed), measured as ours is (``solver.solve.wall_thickness``)."""
    mesh = SimpleNamespace(faces=result.faces, face_labels=result.face_labels)
    thickness = wall_thickness(mesh, result.vertices)
    values = thickness[np.unique(result.faces[result.face_labels == INNER])]
    return float(np.nanmin(values)), float(np.nanmax(values))


KNOWN_FAILURES: dict[int, str] = {}
"""Campaign bricks on which Evolver converges and ours does not agree, even with its extra level
(``xfail(strict=True)`` with the reason). None since 2026-12-16: bricks 02, 03 and 07, strict xfails at two levels,
agree once ours adds the level its error estimate asks for (see :func:`test_random_brick_agrees_with_evolver`);
brick 14, near its closing volume, passes since the first level keeps a crossing within the coarse mesh's
resolution for the finer levels to decide (``solver.solve.SHALLOW_CROSSING_EDGES``)."""


def _params():
    for index in range(CASES):
        marks = [pytest.mark.xfail(strict=True, reason=KNOWN_FAILURES[index])] if index in KNOWN_FAILURES else []
        yield pytest.param(index, marks=marks, id=f"brick{index:02d}")


def misses(ours, reference: dict[str, float]) -> list[str]:
    """The issue-13 checks ours misses against Evolver's ``reference`` (keys ``area``, ``H``, ``wall_min``,
    ``wall_max``): ``[]`` when ours agrees, e.g. ``["H 1.1e-03 > 0.001"]``."""
    found = []
    area_rel = rel(ours.area, reference["area"])
    if area_rel > AREA_RTOL:
        found.append(f"area {area_rel:.1e} > {AREA_RTOL:g}")
    h_rel = abs(ours.mean_curvature - reference["H"]) / max(abs(reference["H"]), H_FLOOR_PER_MM)
    if h_rel > H_RTOL:
        found.append(f"H {h_rel:.1e} > {H_RTOL:g}")
    for name, value in (("wall_min", ours.thickness_min), ("wall_max", ours.thickness_max)):
        if abs(value - reference[name]) > WALL_ATOL_MM:
            found.append(f"{name} {abs(value - reference[name]):.3f} > {WALL_ATOL_MM:g} mm")
    return found


def area_error_estimate(levels) -> float:
    """The relative error a run estimates for its own extrapolated area from its per-level records
    (``solver.richardson.extrapolate``, what ``solver.solve`` compares with its tolerance)."""
    estimate, error = extrapolate_levels(levels, "area")
    return error / abs(estimate)


@pytest.mark.parametrize("index", list(_params()))
def test_random_brick_agrees_with_evolver(index):
    """Ours against Evolver at matched levels (two each); where they disagree, ours with one level more.

    Why the second chance is fair (measured 2026-12-16 on the three bricks that disagreed at two levels, 02, 03
    and 07, with both solvers run to three levels): at three levels both sides agree to 3e-6 area, 1.3e-4 H and
    0.017 mm wall, and the two-level disagreement was a coarse-level discretisation error, mostly ours. Brick 02:
    ours' two-level area and H are 2.3e-4 / 8e-3 from its own three-level answer, Evolver's 1.5e-5 / 1.3e-5
    (ours' remeshed level 0 is not yet in the h² regime there; its own estimate, 1.5e-3, says so and would
    add a level at the issue's 2e-4). Brick 03: H errors of opposite sign, ours 5.6e-4 and Evolver 3.7e-4 from
    their three-level answers, 1.06e-3 apart. Brick 07: the thinnest wall is measured at inner-surface vertices on
    the finest mesh of each run (``wall_thickness``, the same function on both); on 4 mm meshes ours reads
    1.562 mm against its 2 mm 1.629, Evolver 1.637 against 1.646 (ours' level 0 has ~18 % fewer triangles).
    Evolver's two-level answer is the reference either way: it is within 1.7e-5 area, 3.7e-4 H and 0.041 mm wall
    of its three-level one on those bricks, and running Evolver at three levels on every brick would cost ~20 s
    each. What keeps this honest: the two-level disagreement in area must lie within the two runs' own
    error estimates (ours' estimate is what ``solver.solve`` acts on), and the extra level is what ours runs
    by itself when that estimate misses the tolerance (the campaign sets :data:`CAMPAIGN_TOLERANCE` only to keep
    the levels matched in the first comparison)."""
    spec = random_brick(index)
    settings = SolverSettings(edge_length_mm=coarse_edge(spec) / 2, tolerance=CAMPAIGN_TOLERANCE)
    problem = brick_problem(spec, settings, volume=float(spec.volume))
    try:
        theirs = evolver_levels(problem, LEVELS, schedule=EVOLVER_CAMPAIGN_SCHEDULE)
    except evolver.EvolverFailed as error:
        pytest.skip(f"Evolver failed on {describe(spec)}: {str(error).splitlines()[0]}")
    if not theirs.converged:
        pytest.skip(f"Evolver did not converge on {describe(spec)}: {theirs.reason}")
    ev_min, ev_max = evolver_walls(theirs)
    if ev_min <= 0:
        pytest.skip(f"Evolver's walls cross on {describe(spec)} (minimum wall {ev_min:.2f} mm)")
    reference = {"area": extrapolate_levels(theirs.levels, "area")[0],
                 "H": 0.5 * extrapolate_levels(theirs.levels, "pressure")[0], "wall_min": ev_min, "wall_max": ev_max}
    ours = _solve_ours(spec, settings, f"Evolver converges (walls {ev_min:.2f}-{ev_max:.2f} mm)")
    assert len(ours.levels) == len(theirs.levels) == LEVELS
    if not misses(ours, reference):
        return
    honest = area_error_estimate(ours.levels) + area_error_estimate(theirs.levels)
    assert rel(ours.area, reference["area"]) <= honest, (
        f"{_numbers(spec, ours, reference)}: the area disagreement exceeds the two runs' own error estimates")
    finer = SolverSettings(edge_length_mm=coarse_edge(spec) / 2**LEVELS, tolerance=CAMPAIGN_TOLERANCE)
    ours = _solve_ours(spec, finer, f"Evolver converges and ours did at {LEVELS} levels")
    assert len(ours.levels) == LEVELS + 1
    assert not misses(ours, reference), f"{_numbers(spec, ours, reference)} at {LEVELS + 1} levels: {misses(ours, reference)}"


def _solve_ours(spec: BrickSpec, settings: SolverSettings, context: str):
    """``solve_brick``, failing the test (with ``context``) when ours refuses or does not converge."""
    try:
        ours = solve_brick(spec, settings)
    except SolveError as error:
        pytest.fail(f"{describe(spec)}: {context}, ours refuses: {error}")
    assert ours.converged, f"{describe(spec)}: {context}, ours does not converge: {ours.reason}"
    return ours


def _numbers(spec: BrickSpec, ours, reference: dict[str, float]) -> str:
    """Ours against Evolver's reference in one line, for the failure messages."""
    return (f"{describe(spec)}: area {ours.area:.3f} / {reference['area']:.3f}, H {ours.mean_curvature:.7f} / "
            f"{reference['H']:.7f}, walls {ours.thickness_min:.3f}-{ours.thickness_max:.3f} / "
            f"{reference['wall_min']:.3f}-{reference['wall_max']:.3f} mm")

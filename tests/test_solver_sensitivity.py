"""The linear response of solver.sensitivity against full re-solves (issue 18).

The weightless liquid bridge R = 1, L = 2, V = 1.2 πR²L is solved once; each parameter is then changed by δ and
the same mesh re-solved (``solve_level`` without averaging or flips, so vertices move along their normals only)
and the normal displacement compared with ``δ × response``. The difference is the linearisation error: it must
be small against the deviation and shrink as δ² (halving δ divides it by ~4), which a wrong right-hand side (a
missing term, a wrong sign) cannot do. Measured (levels 0..1, finest edge 0.125; δ as parametrised below): error over
the largest deviation 0.2 % (density k = 0.05), 0.4 % (volume +1 %), 1.9 % (top ring 0.01 up), 0.4 % (0.01 sideways),
0.3 % (radius +0.01); error(δ) / error(δ/2) = 4.00, 4.00, 3.98, 3.98, 3.73.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from solver import SolverSettings, shapes, solve
from solver import gravity as gr
from solver import sensitivity as sn
from solver.newton import motion_directions, solve_level

BRIDGE = dict(radius=1.0, length=2.0, volume=1.2 * np.pi * 2.0)
RELATIVE_ERROR = {"density": 0.01, "volume": 0.02, "ring shift z": 0.05, "ring shift x": 0.02, "ring radius": 0.02}
"""Linearisation error over the largest deviation at the larger δ, per parameter: about 5× the measured 0.22 %,
0.38 %, 1.9 %, 0.44 %, 0.34 % (a second-order effect)."""
QUADRATIC_RATIO = (3.0, 5.5)
"""error(δ) / error(δ/2): 4 for a second-order remainder (measured 3.73-4.00); 2 would be a first-order mistake."""


@pytest.fixture(scope="module")
def bridge():
    start = shapes.liquid_bridge(**BRIDGE, edge=0.25)
    result = solve(start, SolverSettings(tolerance=1e-2), levels=2)
    assert result.converged, result.reason
    return sn.res_problem(start, result)


def _resolve(P, Q):
    level = solve_level(Q, smoothing_iterations=0, flips=False, force_tolerance=1e-10)
    assert level.converged, level.reason
    return np.einsum("ij,ij->i", level.vertices - P.vertices, motion_directions(P, P.vertices)), level.multiplier


def _perturbed(P, name: str, delta: float):
    """The problem with parameter ``name`` changed by ``delta``, and its response."""
    if name == "density":
        return replace(P, gravity=gr.Gravity(k=delta)), sn.density_response(P)
    if name == "volume":
        return replace(P, volume=P.volume + delta), sn.volume_response(P)
    translation, dilation = {"ring shift z": ((0, 0, 1.0), 0.0), "ring shift x": ((1.0, 0, 0), 0.0),
                             "ring radius": ((0, 0, 0), 1.0)}[name]
    motion = sn.circle_motion(P, 1, translation=translation, dilation=dilation)
    c = P.circles[1]
    moved = replace(c, center=tuple(np.asarray(c.center) + delta * np.asarray(translation)), radius=c.radius + delta * dilation)
    return replace(P, circles=(P.circles[0], moved), vertices=P.vertices + delta * motion), sn.boundary_response(P, motion, name)


@pytest.mark.parametrize("name, delta", [("density", 0.05), ("volume", 0.075), ("ring shift z", 0.01),
                                         ("ring shift x", 0.01), ("ring radius", 0.01)])
def test_linear_response_matches_resolves(bridge, name, delta):
    P = bridge
    free = ~P.fixed
    errors = []
    for step in (delta, delta / 2):
        Q, response = _perturbed(P, name, step)
        assert response.converged, response.reason
        moved, _ = _resolve(P, Q)
        errors.append(np.abs(moved[free] - step * response.normal[free]).max())
        if step == delta:
            assert errors[0] <= RELATIVE_ERROR[name] * step * response.max_abs, (errors[0], step * response.max_abs)
    assert QUADRATIC_RATIO[0] <= errors[0] / errors[1] <= QUADRATIC_RATIO[1], errors


def test_pressure_response_and_symmetry(bridge):
    P = bridge
    r = sn.volume_response(P)
    Q, _ = _perturbed(P, "volume", 0.01)
    _, lam = _resolve(P, Q)
    _, lam0 = _resolve(P, P)
    assert (lam - lam0) / 0.01 == pytest.approx(r.multiplier, rel=1e-2)
    # gravity along the axis of a symmetric bridge: the bottom bulges, the top narrows, λ(0) unchanged to first order
    d = sn.density_response(P)
    z = P.vertices[:, 2]
    assert d.normal[(z < -0.5) & ~P.fixed].min() > 0 > d.normal[(z > 0.5) & ~P.fixed].max()
    assert abs(d.multiplier) < 1e-6
    # a radial shift of a ring is antisymmetric about the plane x = 0
    s = sn.boundary_response(P, sn.circle_motion(P, 1, translation=(1.0, 0, 0)), "x")
    x = P.vertices[:, 0]
    assert s.normal[(x > 0.5) & ~P.fixed].max() > 0 > s.normal[(x < -0.5) & ~P.fixed].min()


def test_envelope_and_errors(bridge):
    P = bridge
    responses = [sn.volume_response(P), sn.density_response(P)]
    env = sn.envelope(responses, [0.1, 0.02])
    assert env.converged
    assert env.max_abs == pytest.approx(np.max(np.abs(responses[0].normal) * 0.1 + np.abs(responses[1].normal) * 0.02))
    assert env.max_abs <= sum(value for _, value in env.contributions) + 1e-15
    with pytest.raises(ValueError, match="tolerances"):
        sn.envelope(responses, [0.1])
    bad = np.zeros_like(P.vertices)
    bad[np.flatnonzero(~P.fixed)[0]] = 1.0
    with pytest.raises(ValueError, match="motion"):
        sn.boundary_response(P, bad, "bad")


# --- the reference brick: liquifab.tolerance against a full re-solve in gravity ----------------------------------

MISMATCH_KG_M3 = 0.1
"""Against 20 mN/m: Bo = 0.31 at 80 mm, a 0.23 mm deviation (small enough for the linear response)."""
BRICK_RTOL = 0.05
"""Re-solved deviation (Hausdorff distance between the weightless and the gravity surfaces) against the linear
prediction: measured 1.8 % at 0.1 kg/m³ and 0.3 % at 0.05 kg/m³ (the Hausdorff distance is not exactly the largest
normal distance, and the response is linear only to first order). On the coarser 4 mm mesh the two differ by
8-10 % whatever the mismatch: the re-solved coarse mesh discretises the surface differently (about 0.012 mm)."""


@pytest.fixture(scope="module")
def brick():
    from pathlib import Path

    from liquifab.project import loads_project
    from liquifab.solving import solve_brick

    text = (Path(__file__).resolve().parent.parent / "examples" / "reference-brick.toml").read_text()
    project = loads_project(text.replace("[solver]", "[solver]\ninterfacial_tension_mN_m = 20"))
    spec = project.bricks[0].spec
    result = solve_brick(spec, project.solver)
    assert result.converged, result.reason
    return text, spec, project.solver, result


@pytest.fixture(scope="module")
def heavy(brick):
    """The same brick solved with a mismatch of :data:`MISMATCH_KG_M3` (an independent full re-solve)."""
    from liquifab.project import loads_project
    from liquifab.solving import solve_brick

    text, spec, _, _ = brick
    gravity = loads_project(text.replace("[solver]", f"[solver]\ninterfacial_tension_mN_m = 20\n"
                                                     f"density_mismatch_kg_m3 = {MISMATCH_KG_M3}")).solver
    result = solve_brick(spec, gravity)
    assert result.converged, result.reason
    return result


def test_brick_tolerances_match_a_resolve(brick, heavy, tmp_path):
    from dataclasses import replace as dc_replace

    from liquifab import tolerance as tl
    from solver.result import INNER, OUTER
    from solver.testing import hausdorff

    _, spec, settings, result = brick
    report = tl.write_tolerance_report(tmp_path, [("reference", spec, result)], settings)
    assert [p.name for p in report.paths] == ["tolerance.md", "mismatch-reference.png", "mismatch-reference.npy"]
    assert np.load(report.paths[2]).shape == (len(result.vertices), 3)
    answers = report.entries[0][1]
    assert answers.converged and not answers.tension_assumed
    moved = max(hausdorff(result.vertices, result.faces[result.face_labels == label], heavy.vertices,
                          heavy.faces[heavy.face_labels == label]) for label in (OUTER, INNER))
    assert moved == pytest.approx(answers.deviation_per_kg_m3 * MISMATCH_KG_M3, rel=BRICK_RTOL)
    assert answers.mismatch_for(moved) == pytest.approx(MISMATCH_KG_M3, rel=BRICK_RTOL)
    # the L³ law: a brick twice the size tolerates an eighth of the mismatch
    assert answers.largest_size_mm(answers.deviation_per_kg_m3 * 0.1 / 8, 0.1) == pytest.approx(40.0, rel=1e-12)
    # ±1 ml: a deviation well below the paper's 2.75 mm (the volume sets the wall, not the shape)
    assert 0 < answers.deviation_for_volume(1.0) < 0.5
    path = report.paths[0]
    first = path.read_bytes()
    assert b"match densities to" in first and b"interfacial tension: 20 mN/m ([solver])\n" in first
    assert tl.write_tolerance_md(path, [("reference", answers)]).read_bytes() == first
    # with a tank rig's bath expansion the answers come in °C too
    from firmware_cfg.config import RigConfig

    slope = tl._bath_slope(RigConfig())
    assert 0.3 < slope < 0.6  # water–glycerol near 1100 kg/m³ and 20 °C: about 0.44 kg/m³ per °C
    warm = dc_replace(answers, bath_slope_kg_m3_per_c=slope)
    assert warm.temperature_for(1.0) == pytest.approx(answers.mismatch_for(1.0) / slope, rel=1e-12)
    assert "°C" in tl.render_tolerance_md([("reference", warm)])


def test_tolerance_refuses_an_unconverged_result(brick):
    from dataclasses import replace as dc_replace

    from liquifab import tolerance as tl

    _, spec, settings, result = brick
    with pytest.raises(tl.ToleranceError, match="result"):
        tl.tolerance_answers(spec, dc_replace(result, converged=False, reason="budget"), settings)


EXPLAINED_MISMATCH_RTOL = 1e-3
"""The mismatch fitted from a "scan" that is the re-solved heavy brick against the true 0.1 kg/m³: measured 1.2e-4
(the fit sees the first-order field; the re-solve has the second-order terms too)."""
EXPLAINED_FRACTION = 0.995
"""Share of Σ d² the fit removes: measured 0.9994 (RMS 0.120 mm before, 0.003 mm after; the rest is second order
and the two meshes' discretisation)."""


def test_compare_explains_a_mismatch(brick, heavy, tmp_path):
    """liquifab compare's alignment (which may turn the scan by a cube rotation and absorbs a rigid sag) and the fit
    of the mismatch field recover the mismatch of a re-solved brick."""
    from liquifab import tolerance as tl
    from liquifab.report.compare import compare, mismatch_explanation
    from liquifab.report.model import from_result
    from solver.result import CLOSURE

    _, spec, settings, result = brick
    model = from_result(result)
    field = tl.mismatch_field(spec, result, settings)
    assert field.shape == (len(result.vertices), 3)
    scan = compare(heavy.vertices, heavy.faces[heavy.face_labels != CLOSURE], model)
    explained = mismatch_explanation(scan, model, field)
    assert explained["mismatch_kg_m3"] == pytest.approx(MISMATCH_KG_M3, rel=EXPLAINED_MISMATCH_RTOL)
    assert max(abs(c) for c in explained["gravity_direction"]) == pytest.approx(1.0, abs=1e-3)
    assert explained["explained_fraction"] >= EXPLAINED_FRACTION
    assert explained["rms_after_mm"] < 0.1 * explained["rms_before_mm"]
    from bricks.errors import LiquifabError

    with pytest.raises(LiquifabError, match="response"):
        mismatch_explanation(scan, model, field[:, 0])
    picture = tl.write_mismatch_map(tmp_path / "map.png", result, field, 0.5)
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not list(tmp_path.glob(".*tmp*"))

"""Gravity (a density mismatch) in the solver (issue 18): exact derivatives, and two independent references.

* :mod:`solver.gravity` against the divergence theorem (a tetrahedron, a perturbed closed mesh: ``∫ z dV`` from
  trimesh's centre of mass) and against central finite differences (gradient, Hessian, directional blocks).
* The liquid bridge R = 1, L = 2, V = 1.2 πR²L with gravity along its axis (Bo = k R² = 1) against the
  axisymmetric Young–Laplace ODE (tests/_young_laplace.py, scipy at rtol 1e-12). Measured (levels 0..2, finest
  edge 1/16): extrapolated area 1.3e-6, 2H(0) = λ 2.5e-6, energy 7e-7 from the ODE; the profile (radius of every
  free vertex against r(z)) 6.8e-4 at the finest level, 7.3e-6 extrapolated from levels 1 and 2. Gravity changes
  λ by 2.3 % here, so the agreement checks the body force, not only the weightless bridge.
* Surface Evolver (``gravity_constant 1``, body ``density k``) on the reference brick at Bo = 1 and 2
  (``evolver`` marked). On the bridge (Bo = 1, 4 levels) Evolver's extrapolated energy is 1e-7 and its
  extrapolated pressure 2e-6 from the ODE: Evolver's body pressure is the multiplier at z = 0, as ours.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp

from solver import SolverSettings, geometry, shapes, solve
from solver import gravity as gr
from solver.problem import MeshError
from tests._young_laplace import bridge_profile

FD_STEP = 1e-6
"""Central-difference step (coordinates O(1)): truncation ~1e-12, round-off ~1e-10."""
FD_ATOL = 1e-8
"""Finite differences of O(1) energies at :data:`FD_STEP` agree to ~1e-10 (measured 3e-11 / 6e-11)."""


def _tetra():
    V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return V, F


@pytest.fixture(scope="module")
def wobbly():
    """A closed bridge mesh (tube and closure discs) with every vertex moved at random, and a tilted gravity."""
    p = shapes.liquid_bridge(radius=1.0, length=2.0, volume=7.5, edge=0.5)
    rng = np.random.default_rng(1)
    return p.vertices + 0.05 * rng.standard_normal(p.vertices.shape), p.faces, gr.Gravity((0.3, -0.2, -1.0), k=0.7)


def test_height_integral_is_the_moment_of_the_volume(wobbly):
    V, F = _tetra()
    for up in ((0, 0, 1), (1, 0, 0), (0.6, 0.0, 0.8)):
        assert gr.height_integral(V, F, up) == pytest.approx(geometry.volume(V, F) * (V.mean(axis=0) @ up), rel=1e-14)
    import trimesh

    V, F, g = wobbly
    mesh = trimesh.Trimesh(V, F, process=False)
    assert gr.height_integral(V, F, g.up) == pytest.approx(mesh.volume * (mesh.center_mass @ g.up), rel=1e-12)
    # translating along "up" by t adds t × volume
    assert gr.height_integral(V + 0.3 * g.up, F, g.up) == pytest.approx(
        gr.height_integral(V, F, g.up) + 0.3 * geometry.volume(V, F), rel=1e-12)


def test_gradient_and_hessian_match_finite_differences(wobbly):
    V, F, g = wobbly
    x = V.ravel()
    ids = np.random.default_rng(2).choice(len(x), 24, replace=False)
    unit = np.eye(len(x))

    def energy(y):
        return gr.energy(y.reshape(-1, 3), F, g)

    def gradient(y):
        return gr.energy_gradient(y.reshape(-1, 3), F, g).ravel()

    fd = np.array([(energy(x + FD_STEP * unit[j]) - energy(x - FD_STEP * unit[j])) / (2 * FD_STEP) for j in ids])
    assert np.abs(fd - gradient(x)[ids]).max() < FD_ATOL
    H = gr.energy_hessian(V, F, g)
    assert sp.issparse(H) and abs(H - H.T).max() < 1e-14
    fd_h = np.array([(gradient(x + FD_STEP * unit[j]) - gradient(x - FD_STEP * unit[j])) / (2 * FD_STEP) for j in ids])
    assert np.abs(fd_h - H.toarray()[:, ids].T).max() < FD_ATOL
    d = np.random.default_rng(3).standard_normal(V.shape)
    blocks = gr.directional_hessian(V, F, d, g)
    dF = d[F]
    full = g.k * np.einsum("mia,mijab,mjb->mij", dF, gr._height_blocks(V, F, g.up), dF)
    assert np.abs(blocks - full).max() < 1e-13
    assert blocks.sum() == pytest.approx(d.ravel() @ H @ d.ravel(), rel=1e-12)


def test_no_gravity_is_zero_and_units():
    V, F = _tetra()
    assert gr.energy(V, F, None) == 0.0 and not gr.energy_gradient(V, F, None).any()
    assert gr.energy_hessian(V, F, None).nnz == 0
    # 1 kg/m³ against 10 mN/m: k = 9.80665 / 0.01 1/m² = 980.665 1/m² = 9.80665e-4 1/mm²
    g = gr.Gravity.from_mismatch(1.0, 10.0)
    assert g.k == pytest.approx(9.80665e-4, rel=1e-12) and g.direction == (0.0, 0.0, -1.0)
    assert g.scaled(2.0).bond_number(160.0) == pytest.approx(g.bond_number(80.0), rel=1e-12)
    problem = replace(shapes.liquid_bridge(radius=1.0, length=2.0, volume=7.5, edge=0.5), gravity=gr.Gravity(k=1.0))
    assert problem.scaled(2.0).gravity.k == 0.25 and problem.scaled(2.0).gravity.direction == (0.0, 0.0, -1.0)
    with pytest.raises(ValueError, match="direction"):
        gr.Gravity(direction=(0, 0, 0), k=1.0)
    with pytest.raises(ValueError, match="interfacial_tension_mN_m"):
        gr.Gravity.from_mismatch(1.0, 0.0)


# --- the liquid bridge in gravity against the Young–Laplace ODE ----------------------------------------------

BRIDGE = dict(radius=1.0, length=2.0, volume=1.2 * np.pi * 2.0)
BRIDGE_BOND = 1.0
"""k R² of the ODE comparison: 2H changes by ±k L/2 = ±1 from the bottom to the top ring (the weightless λ is 1.17),
so a wrong sign or factor in the body force would miss by far more than the tolerances below."""
BRIDGE_RTOL = 1e-4
"""The issue's target for the extrapolated area, energy and λ (measured 1e-6 to 3e-6 at Bo = 0.3)."""
PROFILE_ATOL = 1.5e-3
"""The finest level's vertices against r(z), in units of R: O(h²) at h = 1/16 (measured 6.3e-4 at Bo = 0.3);
the solver does not extrapolate vertex positions."""
PROFILE_EXTRAPOLATED_ATOL = 5e-5
"""The same, Richardson-extrapolated at the level-1 vertices (refined levels keep their parent's vertices, moved along
the normals, so each has an O(h²) error sequence): measured 7.3e-6 (from 2.7e-3 and 6.8e-4 at levels 1 and 2)."""
HEIGHT_INTEGRAL_RTOL = 2e-2
"""∫ z dV of the finest mesh against the ODE (O(h²), measured 5e-3 at Bo = 0.3: the pinned polygons)."""


@pytest.fixture(scope="module")
def bridge():
    ref = bridge_profile(**BRIDGE, k=BRIDGE_BOND)
    problem = replace(shapes.liquid_bridge(**BRIDGE, edge=0.25), gravity=gr.Gravity(k=BRIDGE_BOND))
    coarser = solve(problem, SolverSettings(tolerance=1e-2), levels=2)  # exactly levels 0..1
    return ref, solve(problem, SolverSettings(), levels=3), coarser


def _height(res) -> float:
    return gr.height_integral(res.vertices, res.faces, (0, 0, 1))


def test_bridge_matches_young_laplace(bridge):
    ref, res, coarser = bridge
    assert ref.converged and res.converged and coarser.converged, (res.reason, coarser.reason)
    assert len(res.levels) == 3 and len(coarser.levels) == 2
    assert res.area == pytest.approx(ref.area, rel=BRIDGE_RTOL)
    assert 2 * res.mean_curvature == pytest.approx(ref.multiplier, rel=BRIDGE_RTOL)
    G = _height(res)
    assert G == pytest.approx(ref.height_integral, rel=HEIGHT_INTEGRAL_RTOL)
    # the solver extrapolates the area; ∫ z dV of levels 1 and 2 extrapolated the same way (O(h²), h halved)
    G_extrapolated = G + (G - _height(coarser)) / 3
    assert res.area + BRIDGE_BOND * G_extrapolated == pytest.approx(ref.energy, rel=BRIDGE_RTOL)
    free = np.unique(res.faces[res.face_labels == 0])

    def profile_error(V):
        return np.hypot(V[:, 0], V[:, 1]) - ref.radius_at(V[:, 2])

    assert np.abs(profile_error(res.vertices[free])).max() < PROFILE_ATOL
    shared = np.unique(coarser.faces[coarser.face_labels == 0])  # level-1 vertices, the first ones of level 2
    fine, coarse = profile_error(res.vertices[shared]), profile_error(coarser.vertices[shared])
    assert np.abs(fine + (fine - coarse) / 3).max() < PROFILE_EXTRAPOLATED_ATOL
    # the heavy liquid sags: the bottom half holds more than the top half, by what the ODE says
    weightless = bridge_profile(**BRIDGE, k=0.0)
    assert ref.height_integral < -0.1 and abs(weightless.height_integral) < 1e-9
    assert abs(2 * res.mean_curvature - weightless.multiplier) > 100 * BRIDGE_RTOL * ref.multiplier


VERTEX_PRESSURE_RTOL = 5e-3
"""Per-vertex discrete 2H against λ + k x·d away from the rings (|z| < 0.8), relative to λ: measured 1.7e-3 (the
discrete vertex curvature of the finest mesh; 2H itself varies by ±1 = 86 % of λ over the bridge)."""


def test_bridge_pressure_varies_with_height(bridge):
    """``vertex_pressure`` = λ + k x·d against the discrete per-vertex mean curvature: 2H falls by k per mm up."""
    ref, res, _ = bridge
    p = gr.vertex_pressure(res.vertices, 2 * res.mean_curvature, gr.Gravity(k=BRIDGE_BOND))
    H = res.vertex_mean_curvature
    ok = np.isfinite(H) & (np.abs(res.vertices[:, 2]) < 0.8)
    assert np.abs(2 * H[ok] - p[ok]).max() < VERTEX_PRESSURE_RTOL * ref.multiplier


# --- Surface Evolver on the reference brick --------------------------------------------------------------------

EVOLVER_BONDS = (1.0, 2.0)
"""Bo = k L² at L = 80 mm (k = Bo / 6400 1/mm²; 1 is a mismatch of ~0.33 kg/m³ against 20 mN/m). Measured at Bo = 1:
energy 7e-6, pressure 4.7e-5, surfaces 0.027 / 0.035 mm (outer / inner) apart, while gravity moved them 0.57 / 0.76 mm
from the weightless brick; at Bo = 2 energy 8.5e-6, pressure 4.3e-5, surfaces 0.031 / 0.034 mm, moved 1.16 / 1.55 mm.
Two Bond numbers (one Evolver run of the brick at three levels costs 35-70 s each). The range is narrow: the
wall (3.2 mm weightless) thins to 1.9 mm at Bo = 1, 0.6 mm at Bo = 2, and the
inner and outer surfaces cross near Bo = 2.4 (our solver then refuses the level; Evolver, which does not check,
returns the crossed surfaces)."""
BRICK_LEVELS = 3
"""Levels 0..2 of both solvers (the finest of a default brick solve), as tests/test_solver_vs_evolver.py."""
EVOLVER_CYCLES = 1
"""Relaxation cycles per Evolver level (``solver.testing.EVOLVER_BRICK_SCHEDULE`` has 2, for pressures to ~2e-5):
one cycle leaves the pressure 2e-4 / 4e-5 / 2e-5 off at levels 0 / 1 / 2, well inside :data:`PRESSURE_RTOL`, and
takes 30 % less time. Measured with it at Bo = 1: energy 4.7e-6, pressure 3.3e-5, surfaces 0.028 / 0.033 mm."""
ENERGY_RTOL = 2e-4
"""The issue's target for area + gravity energy (extrapolated)."""
PRESSURE_RTOL = 1e-3
"""The issue's target for the pressure (the extrapolated multipliers at z = 0)."""
SURFACE_MM = 0.05
"""The issue's target for the two-sided Hausdorff distance between the level-2 free surfaces."""


@pytest.mark.evolver
@pytest.mark.slow
@pytest.mark.parametrize("bond", EVOLVER_BONDS)
def test_brick_in_gravity_matches_evolver(bond):
    from solver import evolver
    from solver.result import INNER, OUTER
    from solver.testing import EVOLVER_BRICK_SCHEDULE, extrapolate_levels, hausdorff, rel, solve_both

    if not evolver.available():
        pytest.skip("Surface Evolver ('evolver') not on PATH")
    problem = replace(_reference_brick(), gravity=gr.Gravity(k=bond / 80.0**2))
    ours, ev = solve_both(problem, BRICK_LEVELS, schedule={**EVOLVER_BRICK_SCHEDULE, "cycles": EVOLVER_CYCLES})
    assert ours.converged and ev.converged, (ours.reason, ev.reason)
    ours_energy = ours.area + gr.energy(ours.vertices, ours.faces, problem.gravity)
    ev_energy, _ = extrapolate_levels(ev.levels, "area")  # Evolver's level "area" is its total energy
    assert rel(ours_energy, ev_energy) <= ENERGY_RTOL, (ours_energy, ev_energy)
    ev_dp, _ = extrapolate_levels(ev.levels, "pressure")
    assert rel(2 * ours.mean_curvature, ev_dp) <= PRESSURE_RTOL, (2 * ours.mean_curvature, ev_dp)
    for label in (OUTER, INNER):
        d = hausdorff(ours.vertices, ours.faces[ours.face_labels == label], ev.vertices, ev.faces[ev.face_labels == label])
        assert d <= SURFACE_MM, (label, d)


def _reference_brick():
    from bricks import BrickSpec, Ring
    from liquifab.solving import brick_problem

    spec = BrickSpec(size=80.0, volume=60000.0, model="shell",
                     rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    return replace(brick_problem(spec, SolverSettings()), volume=60000.0)


def test_evolver_datafile_carries_gravity():
    import io

    from solver.evolver import write_datafile

    problem = replace(shapes.liquid_bridge(**BRIDGE, edge=0.5), gravity=gr.Gravity(k=0.25))
    out = io.StringIO()
    write_datafile(problem, out)
    text = out.getvalue()
    assert "gravity_constant 1\n" in text and " density 0.25\n" in text
    out = io.StringIO()
    write_datafile(replace(problem, gravity=gr.Gravity((0, 0, 1), k=0.25)), out)
    assert " density -0.25\n" in out.getvalue()
    with pytest.raises(MeshError, match="gravity.direction"):
        write_datafile(replace(problem, gravity=gr.Gravity((1, 0, 0), k=0.25)), io.StringIO())


# --- the front door: [solver] ------------------------------------------------------------------------------------

def test_project_solver_table_names_gravity_fields():
    from pathlib import Path

    from liquifab.project import ProjectError, loads_project
    from liquifab.solving import brick_problem

    text = (Path(__file__).resolve().parent.parent / "examples" / "reference-brick.toml").read_text()
    project = loads_project(text.replace("[solver]", "[solver]\ndensity_mismatch_kg_m3 = 0.5\ninterfacial_tension_mN_m = 20"))
    g = project.solver.gravity()
    assert g.k == pytest.approx(0.5 * 9.80665 / 20e-3 * 1e-6, rel=1e-12)
    assert brick_problem(project.bricks[0].spec, project.solver).gravity == g
    pair = loads_project(text.replace("[solver]", "[solver]\nliquid_density_kg_m3 = 1100.5\nbath_density_kg_m3 = 1100.0\n"
                                                  "interfacial_tension_mN_m = 20"))
    assert pair.solver.gravity().k == pytest.approx(g.k, rel=1e-9)
    assert loads_project(text).solver.gravity() is None
    for extra, field in (("density_mismatch_kg_m3 = 0.5", "interfacial_tension_mN_m"),
                         ("density_mismatch_kg_m3 = 5000\ninterfacial_tension_mN_m = 20", "density_mismatch_kg_m3"),
                         ("liquid_density_kg_m3 = 1100\ninterfacial_tension_mN_m = 20", "bath_density_kg_m3"),
                         ("density_mismatch_kg_m3 = 1\ninterfacial_tension_mN_m = 20\ngravity_direction = [0, 0, 0]",
                          "gravity_direction")):
        with pytest.raises(ProjectError, match=f"solver.*{field}"):
            loads_project(text.replace("[solver]", "[solver]\n" + extra))


def test_stability_includes_the_gravity_hessian(bridge):
    """The stability test (solver.newton) examines the Hessian of area + gravity, not of the area alone."""
    from solver import geometry as geo
    from solver.newton import _stability_system, stability
    from solver.sensitivity import res_problem

    _, res, _ = bridge
    heavy = replace(shapes.liquid_bridge(**BRIDGE, edge=0.25), gravity=gr.Gravity(k=BRIDGE_BOND))
    problem = res_problem(heavy, res)
    V, lam = problem.vertices, 2 * res.mean_curvature
    with_gravity = _stability_system(problem, V, lam)[0]
    weightless = _stability_system(replace(problem, gravity=None), V, lam)[0]
    movable = np.flatnonzero(~problem.fixed)
    normals = np.zeros_like(V)
    gV = geo.volume_gradient(V, problem.faces)
    normals[movable] = gV[movable] / np.linalg.norm(gV[movable], axis=1)[:, None]
    expected = geo.PairPattern(problem.faces, movable, len(V)).matrix(
        gr.directional_hessian(V, problem.faces, normals, problem.gravity))
    assert abs(expected).max() > 1e-3
    assert abs(with_gravity - weightless - expected).max() < 1e-12
    assert stability(problem, V, lam) is True  # this bridge hangs stably

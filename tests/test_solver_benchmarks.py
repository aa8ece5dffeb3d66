"""The solver against the reference results of ``reference/benchmarks.md`` (γ = 1, Δp = 2H).

Every tolerance is a named constant; the reference values are copied from the table, never computed
from the solver. Edges and levels are chosen to reach the tolerances without waste: a coarse start
(level 0) refined twice, area and H Richardson-extrapolated by :func:`solver.solve`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver import shapes, solve

# --- tolerances (issue 3, "Done when") --------------------------------------------------------------
AREA_RTOL = 2e-4
"""Relative error of the (extrapolated) area against the table."""
H_ATOL = 1e-3
"""|H| of a zero-mean-curvature surface (1/length, ring radius 1)."""
PRESSURE_RTOL = 1e-3
"""Relative error of Δp = 2H against the table."""
VERTEX_H_ATOL = 1e-6
"""Largest per-vertex |H| of a solved soap film: at a discrete equilibrium every ∇ᵢA·n̂ᵢ vanishes."""
SHAPE_RTOL = 5e-3
"""Neck / mid-plane radius of the finest mesh (not extrapolated, O(edge²)) against the table."""
VOLUME_RTOL = 1e-9
"""The volume constraint holds to round-off."""

LEVELS = 3

# h, neck c, area, V between the ring planes (R = 1)
CATENOIDS = [
    (0.2, 0.994970, 1.254535, 0.624113),
    (0.5, 0.967521, 3.108112, 1.503582),
    (1.0, 0.848338, 5.991797, 2.541534),
    (1.1, 0.804578, 6.511674, 2.619574),
    (1.2, 0.745071, 6.999643, 2.607616),
    (1.3, 0.641608, 7.439781, 2.386710),
]

# R, L, V/(πR²L), V, mid-plane radius, Δp, free area
BRIDGES = [
    (1, 2, 0.8, 5.026548, 0.835535, 0.826213, 11.421291),
    (1, 2, 1.0, 6.283185, 1.0, 1.0, 12.566371),
    (1, 2, 1.2, 7.539823, 1.142786, 1.168541, 13.931751),
    (1, 2, 1.5, 9.424780, 1.325712, 1.351255, 16.321385),
    (1, 1, 0.9, 2.827432, 0.922372, 0.454139, 6.054878),
    (1, 1, 1.1, 3.455753, 1.072686, 1.505968, 6.678897),
    pytest.param(3, 10, 1.768388, 500.0, 4.450270, 0.339866, 261.2357, marks=pytest.mark.slow, id="R=3,L=10,v=1.77"),
]

SCHWARZ_P_AREA = 2.34510
"""Area of the Schwarz P surface in one cubic cell of side 1 (Gandy & Klinowski 2000)."""
SCHWARZ_P_RTOL = 5e-4


def _edge(height: float, radius: float = 1.0, per_gap: int = 2) -> float:
    """Coarse edge: 0.35 R (coarse is cheap and the extrapolation carries the accuracy), and at least
    ``per_gap`` segments across the gap (two: level 0 has free vertices; five for the short, strongly
    bulging L = 1 bridges, whose three-level error estimate is 3.6e-4 at L/3)."""
    return min(0.35 * radius, height / per_gap)


def _mid_plane_radii(result) -> np.ndarray:
    V = result.vertices
    free = np.unique(result.faces_labelled(0))
    on = free[np.abs(V[free, 2]) < 1e-9]
    return np.hypot(V[on, 0], V[on, 1])


def _rel(value: float, reference: float) -> float:
    return abs(value - reference) / abs(reference)


@pytest.mark.parametrize(("h", "neck", "area", "volume"), CATENOIDS, ids=[f"h={c[0]}" for c in CATENOIDS])
def test_catenoid_soap_film(h, neck, area, volume):
    result = solve(shapes.catenoid(radius=1.0, height=h, edge=_edge(h)), levels=LEVELS)
    assert result.converged, result.reason
    assert _rel(result.area, area) <= AREA_RTOL, (result.area, area)
    assert abs(result.mean_curvature) <= H_ATOL
    # no volume: H of the result is 0 by construction, so also check every vertex is at equilibrium
    assert np.nanmax(np.abs(result.vertex_mean_curvature)) <= VERTEX_H_ATOL
    radii = _mid_plane_radii(result)
    assert len(radii) > 0 and _rel(radii.mean(), neck) <= SHAPE_RTOL, (radii.mean(), neck)


@pytest.mark.parametrize(("h", "neck", "area", "volume"), CATENOIDS, ids=[f"h={c[0]}" for c in CATENOIDS])
def test_catenoid_as_liquid_body_at_its_volume_has_zero_mean_curvature(h, neck, area, volume):
    """A liquid body on both rings, closed by discs, at V = c·A/2: the catenoid with H = 0."""
    result = solve(shapes.liquid_bridge(radius=1.0, length=h, volume=volume, edge=_edge(h)), levels=LEVELS)
    assert result.converged, result.reason
    assert abs(result.mean_curvature) <= H_ATOL, result.mean_curvature
    assert _rel(result.area_outer, area) <= AREA_RTOL, (result.area_outer, area)
    assert _rel(result.volume, volume) <= VOLUME_RTOL


def test_catenoid_h1_is_reported_stable():
    result = solve(shapes.catenoid(radius=1.0, height=1.0, edge=_edge(1.0)), levels=1)
    assert result.stable is True


@pytest.mark.parametrize("h", [1.33, 1.4])
def test_no_catenoid_past_the_fold_is_reported_not_converged(h):
    """No catenoid exists for h/R > 1.3254868: the solver must say so, with a reason."""
    result = solve(shapes.catenoid(radius=1.0, height=h, edge=_edge(h)), levels=LEVELS)
    assert result.converged is False
    assert result.reason and "converged" not in result.reason.split(":")[0]
    assert "degenerat" in result.reason or "no stable" in result.reason or "stalled" in result.reason, result.reason


@pytest.mark.parametrize(("R", "L", "relative", "volume", "mid_radius", "pressure", "area"), BRIDGES,
                         ids=[f"R={b[0]},L={b[1]},v={b[2]}" if isinstance(b, tuple) else None for b in BRIDGES])
def test_liquid_bridge(R, L, relative, volume, mid_radius, pressure, area):
    assert math.isclose(volume, relative * math.pi * R * R * L, rel_tol=1e-6)  # the table is self-consistent
    result = solve(shapes.liquid_bridge(radius=R, length=L, volume=volume, edge=_edge(L, R, per_gap=5)), levels=LEVELS)
    assert result.converged, result.reason
    assert _rel(result.area_outer, area) <= AREA_RTOL, (result.area_outer, area)
    assert _rel(2 * result.mean_curvature, pressure) <= PRESSURE_RTOL, (2 * result.mean_curvature, pressure)
    assert _rel(result.volume, volume) <= VOLUME_RTOL
    radii = _mid_plane_radii(result)
    assert len(radii) > 0 and _rel(radii.mean(), mid_radius) <= SHAPE_RTOL, (radii.mean(), mid_radius)
    assert result.stable is True  # every row is short of the Plateau–Rayleigh limit L = 2πR


@pytest.mark.parametrize("volume", [4 * math.pi / 3, 0.05])
def test_free_drop_is_a_sphere(volume):
    r = (3 * volume / (4 * math.pi)) ** (1 / 3)
    result = solve(shapes.free_drop(volume=volume, edge=0.6 * r), levels=LEVELS)
    assert result.converged, result.reason
    assert _rel(result.area, (36 * math.pi) ** (1 / 3) * volume ** (2 / 3)) <= AREA_RTOL
    assert _rel(2 * result.mean_curvature, 2 / r) <= PRESSURE_RTOL
    assert _rel(result.volume, volume) <= VOLUME_RTOL
    distance = np.linalg.norm(result.vertices - result.vertices.mean(axis=0), axis=1)
    assert (distance.max() - distance.min()) / r <= SHAPE_RTOL


SCHWARZ_P_EDGE = 0.1
"""Coarse edge of the P cell (a = 1); 0.15 reaches the area too (measured -2.8e-7) but its three-level
error estimate, 1.2e-4, is just above the solver's default 1e-4 tolerance, so the solve says "not converged"."""


@pytest.mark.slow
def test_schwarz_p_cell_area():
    """Sliding-plane problem: six loops slide on the cell faces, labyrinth volume a³/2, H = 0 by symmetry."""
    result = solve(shapes.schwarz_p_cell(size=1.0, edge=SCHWARZ_P_EDGE), levels=LEVELS)
    assert result.converged, result.reason
    assert _rel(result.area, SCHWARZ_P_AREA) <= SCHWARZ_P_RTOL, result.area
    assert abs(result.mean_curvature) <= H_ATOL, result.mean_curvature
    assert _rel(result.volume, 0.5) <= VOLUME_RTOL
    # the loops stay on the cell faces (|coordinate| ≤ a/2) and the surface inside the cell
    assert np.abs(result.vertices).max() <= 0.5 + 1e-12


def test_schwarz_p_cell_starts_on_the_level_set():
    """The builder's start: sliding vertices in their planes, free vertices on Σ cos 2πxᵢ = 0, area within
    2 % of P (the level set is only an approximation of P)."""
    problem = shapes.schwarz_p_cell(size=1.0, edge=0.15)
    problem.check()
    V = problem.vertices
    for index, plane in enumerate(problem.planes):
        on = problem.vertex_plane == index
        assert on.sum() >= 8
        assert np.abs((V[on] - np.asarray(plane.point)) @ np.asarray(plane.normal)).max() <= 1e-12
    movable = ~problem.fixed
    assert np.abs(np.cos(2 * np.pi * V[movable]).sum(axis=1)).max() <= 1e-9
    from solver import geometry as geo

    assert _rel(geo.area(V, problem.faces, problem.tension), SCHWARZ_P_AREA) <= 0.02


PLATEAU_RAYLEIGH_LENGTH = 7.0
"""A cylindrical bridge R = 1 longer than 2πR ≈ 6.28 is unstable at fixed volume (Plateau–Rayleigh, the table's
"Stability limits"); L = 2 is stable."""


@pytest.mark.parametrize(("length", "stable"), [(2.0, True), (PLATEAU_RAYLEIGH_LENGTH, False)])
def test_stability_inertia_test_agrees_with_the_dense_eigenproblem(length, stable):
    """:func:`solver.newton.stability` decides by the inertia of one sparse factorisation; the dense eigenvalue
    test (:func:`solver.newton.stability_dense`) and Plateau–Rayleigh must agree with it."""
    from solver.newton import solve_level, stability, stability_dense

    problem = shapes.liquid_bridge(radius=1.0, length=length, volume=math.pi * length, edge=0.3)
    level = solve_level(problem)
    assert level.converged, level.reason
    assert stability(problem, level.vertices, level.multiplier) is stable
    assert stability_dense(problem, level.vertices, level.multiplier) is stable


def test_newton_steps_do_not_depend_on_the_factorisation(monkeypatch):
    """qdldl's LDLᵀ refactorisation (the default) and SuperLU (without qdldl) give the same level to round-off."""
    from solver import newton

    problem = shapes.liquid_bridge(radius=1.0, length=2.0, volume=1.2 * 2 * math.pi, edge=0.25)
    fast = newton.solve_level(problem)
    monkeypatch.setattr(newton, "qdldl", None)
    plain = newton.solve_level(problem)
    assert fast.converged and plain.converged
    assert fast.iterations == plain.iterations
    assert np.abs(fast.vertices - plain.vertices).max() <= 1e-12
    assert _rel(fast.multiplier, plain.multiplier) <= 1e-12

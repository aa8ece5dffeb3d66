"""Unit tests of the solver internals: exact derivatives, refinement on circles, Problem.check, the sign
of H, the stability verdict."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from solver import geometry as geo
from solver import shapes, solve
from solver.refine import refine
from solver.topology import edge_faces

FD_STEP = 1e-6
"""Central finite-difference step (mesh of unit size)."""
GRADIENT_RTOL = 1e-7
"""Exact gradient vs central differences: O(step²) truncation plus round-off/step ≈ 1e-10 relative."""
HESSIAN_RTOL = 1e-6
"""Exact Hessian vs central differences of the exact gradient."""
CIRCLE_ATOL = 1e-12
"""Distance of a pinned vertex from its circle after three refinements (radius 1)."""
VOLUME_ATOL = 1e-12
"""Relative volume change by refinement of a closed mesh without circles (round-off only); with circles
the midpoints move onto the circle and the solve restores the volume, also to round-off."""


def _random_mesh(seed: int = 0):
    """A perturbed closed icosphere-like mesh (outward) and per-face weights."""
    rng = np.random.default_rng(seed)
    problem = shapes.free_drop(volume=1.0, edge=0.4)
    V = problem.vertices + 0.05 * rng.standard_normal(problem.vertices.shape)
    weights = rng.uniform(0.5, 1.5, len(problem.faces))
    return V, problem.faces, weights


def _fd_gradient(f, V, step=FD_STEP):
    g = np.zeros_like(V)
    for i in range(V.shape[0]):
        for k in range(3):
            Vp, Vm = V.copy(), V.copy()
            Vp[i, k] += step
            Vm[i, k] -= step
            g[i, k] = (f(Vp) - f(Vm)) / (2 * step)
    return g


@pytest.mark.parametrize("weighted", [False, True])
def test_area_gradient_matches_finite_differences(weighted):
    V, F, w = _random_mesh(1)
    w = w if weighted else None
    exact = geo.area_gradient(V, F, w)
    numeric = _fd_gradient(lambda X: geo.area(X, F, w), V)
    assert np.abs(exact - numeric).max() <= GRADIENT_RTOL * np.abs(exact).max()


def test_volume_gradient_matches_finite_differences():
    V, F, _ = _random_mesh(2)
    exact = geo.volume_gradient(V, F)
    numeric = _fd_gradient(lambda X: geo.volume(X, F), V)
    assert np.abs(exact - numeric).max() <= GRADIENT_RTOL * np.abs(exact).max()


def _fd_hessian(gradient, V, columns, step=FD_STEP):
    out = []
    for c in columns:
        i, k = divmod(int(c), 3)
        Vp, Vm = V.copy(), V.copy()
        Vp[i, k] += step
        Vm[i, k] -= step
        out.append(((gradient(Vp) - gradient(Vm)) / (2 * step)).ravel())
    return np.stack(out, axis=1)


@pytest.mark.parametrize("which", ["area", "weighted area", "volume"])
def test_hessians_match_finite_differences_of_the_gradient(which):
    V, F, w = _random_mesh(3)
    if which == "volume":
        H, grad = geo.volume_hessian(V, F), (lambda X: geo.volume_gradient(X, F))
    else:
        ww = w if which == "weighted area" else None
        H, grad = geo.area_hessian(V, F, ww), (lambda X: geo.area_gradient(X, F, ww))
    columns = np.random.default_rng(4).choice(3 * len(V), 40, replace=False)
    exact = H.toarray()[:, columns]
    numeric = _fd_hessian(grad, V, columns)
    assert np.abs(exact - numeric).max() <= HESSIAN_RTOL * np.abs(exact).max()
    assert abs(H - H.T).max() <= 1e-12 * abs(H).max()


def test_volume_of_unit_tetrahedron_and_orientation():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    assert geo.volume(V, F) == pytest.approx(1 / 6, rel=1e-15)
    assert geo.volume(V, F[:, ::-1]) == pytest.approx(-1 / 6, rel=1e-15)
    assert geo.area(V, F) == pytest.approx(1.5 + math.sqrt(3) / 2, rel=1e-15)


def _pinned_radius_error(problem) -> float:
    on = np.flatnonzero(problem.vertex_circle >= 0)
    worst = 0.0
    for i in on:
        c = problem.circles[problem.vertex_circle[i]]
        d = problem.vertices[i] - np.asarray(c.center)
        n = np.asarray(c.normal)
        planar = d - (d @ n) * n
        worst = max(worst, abs(np.linalg.norm(planar) - c.radius), abs(d @ n))
    return worst


@pytest.mark.parametrize("builder", ["bridge", "catenoid"])
def test_refinement_keeps_pinned_vertices_on_circles_and_orientation(builder):
    if builder == "bridge":
        problem = shapes.liquid_bridge(radius=1.0, length=1.5, volume=5.0, edge=0.5)
    else:
        problem = shapes.catenoid(radius=1.0, height=1.0, edge=0.5)
    n_pinned = [int((problem.vertex_circle >= 0).sum())]
    for _ in range(3):
        problem = refine(problem)
        n_pinned.append(int((problem.vertex_circle >= 0).sum()))
        problem.check()
    assert _pinned_radius_error(problem) < CIRCLE_ATOL
    # each refinement doubles the vertices on each circle (no polygon left behind)
    assert n_pinned[1:] == [2 * n for n in n_pinned[:-1]]
    half = np.concatenate([problem.faces[:, [0, 1]], problem.faces[:, [1, 2]], problem.faces[:, [2, 0]]])
    directed = set(map(tuple, half.tolist()))
    assert len(directed) == len(half)  # no directed edge twice: consistent orientation
    E, _, count = edge_faces(problem.faces)
    interior = {tuple(e) for e, c in zip(E.tolist(), count) if c == 2}
    assert all((a, b) in directed and (b, a) in directed for a, b in interior)


def test_refinement_preserves_the_volume_of_a_closed_mesh_without_circles():
    """Free midpoints stay at the chord midpoints, which lie in the parent faces: the four children
    enclose exactly the parent's volume (and keep the outward orientation)."""
    V, F, _ = _random_mesh(5)
    problem = replace(shapes.free_drop(volume=1.0, edge=0.4), vertices=V)
    refined = refine(refine(problem))
    before, after = geo.volume(V, F), geo.volume(refined.vertices, refined.faces)
    assert before > 0
    assert abs(after - before) <= VOLUME_ATOL * before
    assert geo.area(refined.vertices, refined.faces) == pytest.approx(geo.area(V, F), rel=1e-12)


def test_refined_solve_keeps_the_volume():
    result = solve(shapes.liquid_bridge(radius=1.0, length=1.0, volume=3.0, edge=0.35), levels=2)
    assert abs(result.volume - 3.0) <= VOLUME_ATOL * 3.0
    for level in result.levels:
        assert level["converged"]


def test_check_catches_a_vertex_off_its_circle():
    problem = shapes.liquid_bridge(radius=1.0, length=1.0, volume=3.0, edge=0.5)
    problem.check()
    i = int(np.flatnonzero(problem.vertex_circle >= 0)[0])
    V = problem.vertices.copy()
    V[i, 0] += 1e-6
    with pytest.raises(ValueError, match="not on circle"):
        problem.with_vertices(V).check()
    angle = problem.vertex_angle.copy()
    angle[i] += 1e-6
    with pytest.raises(ValueError, match="not on circle"):
        replace(problem, vertex_angle=angle).check()
    with pytest.raises(ValueError, match="fixed"):
        replace(problem, fixed=problem.fixed[:-1]).check()


def test_check_catches_a_refined_vertex_moved_off_its_circle():
    problem = refine(refine(shapes.catenoid(radius=1.0, height=1.0, edge=0.5)))
    problem.check()
    i = int(np.flatnonzero(problem.vertex_circle >= 0)[-1])  # a vertex created by refinement
    V = problem.vertices.copy()
    V[i] *= 1.0 + 1e-7
    with pytest.raises(ValueError, match="not on circle"):
        problem.with_vertices(V).check()


def _broken(problem, what: str):
    """``problem`` with one defect of kind ``what``."""
    F = problem.faces.copy()
    if what == "degenerate":
        F[0, 1] = F[0, 0]
    elif what == "repeated":
        F[1] = F[0]
    elif what == "orientation":
        F[0] = F[0, ::-1]
    elif what == "range":
        F[0, 0] = len(problem.vertices)
    elif what == "not fixed":
        fixed = problem.fixed.copy()
        fixed[np.flatnonzero(problem.vertex_circle >= 0)[0]] = False
        return replace(problem, fixed=fixed)
    elif what == "labels":
        return replace(problem, face_labels=problem.face_labels[:-1])
    return replace(problem, faces=F)


@pytest.mark.parametrize("what, message", [("degenerate", "degenerate"), ("repeated", "repeated"),
                                           ("orientation", "orientation"), ("range", "outside"),
                                           ("not fixed", "not fixed"), ("labels", "face_labels")])
def test_check_mesh_raises_a_named_error_saying_what_is_wrong(what, message):
    from solver import MeshError
    from solver.problem import check_mesh

    problem = shapes.catenoid(radius=1.0, height=1.0, edge=0.5)
    check_mesh(problem)
    with pytest.raises(MeshError, match=message):
        check_mesh(_broken(problem, what))
    with pytest.raises(ValueError, match=message):  # MeshError is a ValueError, as Problem.check's errors were
        _broken(problem, what).check()


def test_check_mesh_catches_a_non_manifold_edge_and_a_vertex_off_its_plane():
    from solver import MeshError, Problem
    from solver.problem import check_mesh
    from tests._problems import half_bridge

    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    n = len(V)
    fan = Problem(vertices=V, faces=F, face_labels=np.zeros(3, int), fixed=np.zeros(n, bool),
                         vertex_circle=np.full(n, -1), vertex_angle=np.zeros(n), vertex_plane=np.full(n, -1))
    with pytest.raises(MeshError, match="non-manifold"):
        check_mesh(fan)
    problem = half_bridge(n_theta=12, n_z=2)
    V = problem.vertices.copy()
    V[np.flatnonzero(problem.vertex_plane == 0)[0], 2] += 1e-6
    with pytest.raises(MeshError, match="off plane 0"):
        check_mesh(problem.with_vertices(V))


def test_no_assert_statements_in_the_solver():
    """Validation must survive ``python -O``: the solver raises named errors, it does not assert."""
    import ast
    from pathlib import Path

    import solver

    for path in Path(solver.__file__).parent.glob("*.py"):
        asserts = [node.lineno for node in ast.walk(ast.parse(path.read_text())) if isinstance(node, ast.Assert)]
        assert not asserts, f"{path.name}: assert at line(s) {asserts}"


def test_richardson_helper_is_the_one_both_solvers_use():
    import importlib

    from solver import evolver
    from solver.richardson import extrapolate, extrapolate_pair, pair_error

    solve_module = importlib.import_module("solver.solve")  # ``solver.solve`` the attribute is the function

    assert extrapolate([2.0]) == (2.0, math.inf)
    assert extrapolate([1.0, 1.75]) == (2.0, 0.25)
    estimate, error = extrapolate([0.0, 1.5, 1.875])
    assert estimate == pytest.approx(2.0) and error == pytest.approx(0.0)
    assert extrapolate_pair(1.0, 1.75) == 2.0 and pair_error(1.0, 1.75) == 0.25
    assert solve_module.extrapolate is extrapolate
    assert evolver.extrapolate_pair is extrapolate_pair and evolver.pair_error is pair_error


# --- sign of H: positive when the surface bulges out of the liquid -------------------------------------

def test_sphere_has_positive_mean_curvature():
    result = solve(shapes.free_drop(volume=4 * math.pi / 3, edge=0.6), levels=1)
    assert result.converged
    assert result.mean_curvature > 0


@pytest.mark.parametrize(("relative", "compare"), [(0.8, "below"), (1.2, "above")])
def test_bridge_pressure_against_the_cylinder(relative, compare):
    """Δp of the cylinder is 1/R: a thinner bridge (V < πR²L) has smaller, a fatter one larger Δp."""
    result = solve(shapes.liquid_bridge(radius=1.0, length=2.0, volume=relative * 2 * math.pi, edge=0.35), levels=1)
    assert result.converged
    pressure = 2 * result.mean_curvature
    assert (pressure < 1.0) if compare == "below" else (pressure > 1.0)
    assert pressure > 0


def test_inverted_orientation_flips_the_sign_of_h():
    """Reversing every face (the liquid on the other side) with the reversed volume flips H."""
    problem = shapes.free_drop(volume=4 * math.pi / 3, edge=0.6)
    flipped = replace(problem, faces=problem.faces[:, ::-1].copy(), volume=-problem.volume)
    a = solve(problem, levels=1)
    b = solve(flipped, levels=1)
    assert a.converged and b.converged
    assert b.mean_curvature == pytest.approx(-a.mean_curvature, rel=1e-6)


def test_stability_verdict_of_a_stable_catenoid():
    result = solve(shapes.catenoid(radius=1.0, height=1.0, edge=0.25), levels=1)
    assert result.converged
    assert result.stable is True


def test_bridge_past_plateau_rayleigh_is_not_reported_stable():
    """A cylindrical bridge longer than 2πR at the cylinder volume is unstable (Plateau–Rayleigh)."""
    R, L = 1.0, 7.5
    result = solve(shapes.liquid_bridge(radius=R, length=L, volume=math.pi * R * R * L, edge=0.5), levels=1)
    assert not (result.converged and result.stable is True), (result.converged, result.stable, result.reason)


def test_further_starts_are_built_only_when_tried():
    """``solve(..., starts=factory)``: the factory runs only after every way of the first start failed, and not
    at all when they crossed their walls deeply (``solver.solve._start_plan``); the names say which start."""
    from solver.solve import FIRST_LEVEL_STARTS, _start_plan

    calls = []

    def factory():
        calls.append(1)
        return ["thin-a", "thin-b"]

    plan = _start_plan("first", factory, lambda: False)
    firsts = [next(plan) for _ in FIRST_LEVEL_STARTS]
    assert [name for _, _, name in firsts] == list(FIRST_LEVEL_STARTS) and not calls
    assert [(mesh, name) for mesh, _, name in plan] == [("thin-a", "start 2"), ("thin-b", "start 3")] and calls == [1]
    skipped = list(_start_plan("first", factory, lambda: True))
    assert len(skipped) == len(FIRST_LEVEL_STARTS) and calls == [1]

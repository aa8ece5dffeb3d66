"""Remeshing (solver.adapt): split / collapse invariants on generic problems and on a brick start."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from solver import geometry as geo
from solver import shapes
from solver.adapt import (
    collapse_short_edges,
    free_edge_length,
    mesh_quality,
    remesh,
    solve_level_adaptive,
    split_long_edges,
)
from solver.problem import Problem, check_mesh
from solver.result import WETTED
from solver.topology import edge_faces


def _brick_start() -> Problem:
    rings = []
    for axis in range(3):
        for sign in (1, -1):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            rings.append(shapes.BoxRing(tuple(40.0 * n), tuple(n), tuple(u), 20.0, 25.0))
    return shapes.box_rings(80.0, rings, model="shell", volume=60000.0, edge=8.0)


def _bridge() -> Problem:
    return shapes.liquid_bridge(radius=1.0, length=2.0, volume=1.2 * np.pi * 2.0, edge=0.3)


def _genus_chi(p: Problem) -> int:
    E = geo.edges_unique(p.faces)
    return len(np.unique(p.faces)) - len(E) + len(p.faces)


@pytest.mark.parametrize("make", [_bridge, _brick_start], ids=["bridge", "brick"])
def test_split_keeps_circles_orientation_and_volume(make):
    p = make()
    target = 0.5 * free_edge_length(p)
    q, splits = split_long_edges(p, target)
    assert splits > 0
    check_mesh(q, 1e-12)
    assert len(q.vertices) == len(p.vertices) + splits
    # old vertices (and their constraints) are untouched and come first
    n = len(p.vertices)
    assert np.array_equal(q.vertices[:n], p.vertices)
    for name in ("fixed", "vertex_circle", "vertex_angle", "vertex_plane"):
        assert np.array_equal(getattr(q, name)[:n], getattr(p, name))
    # a split at a chord midpoint keeps the volume; only circle splits move a vertex (onto the arc)
    on_arc = np.flatnonzero(q.vertex_circle[n:] >= 0)
    assert len(on_arc) > 0
    assert abs(geo.volume(q.vertices, q.faces) - geo.volume(p.vertices, p.faces)) < 0.02 * abs(geo.volume(p.vertices, p.faces))
    assert _genus_chi(q) == _genus_chi(p)
    # labels: as many wetted / closure faces as before, each split into two or more
    assert np.all(np.isin(np.unique(q.face_labels), np.unique(p.face_labels)))
    assert (q.face_labels == WETTED).sum() >= (p.face_labels == WETTED).sum()


def test_split_circle_vertices_at_mid_angle():
    p = _bridge()
    q, _ = split_long_edges(p, 0.25 * free_edge_length(p))
    for c in range(len(q.circles)):
        angles = np.sort(np.mod(q.vertex_angle[q.vertex_circle == c], 2 * np.pi))
        gaps = np.diff(np.concatenate([angles, angles[:1] + 2 * np.pi]))
        # evenly spaced circle vertices stay evenly spaced after bisection
        assert gaps.max() - gaps.min() < 1e-9


@pytest.mark.parametrize("make", [_bridge, _brick_start], ids=["bridge", "brick"])
def test_collapse_keeps_pinned_vertices_and_manifold(make):
    p = make()
    target = 2.0 * free_edge_length(p)
    q, collapses = collapse_short_edges(p, target)
    assert collapses > 0
    check_mesh(q, 1e-12)
    # every pinned / fixed vertex survives, exactly where it was
    before = p.vertices[p.fixed]
    after = q.vertices[q.fixed]
    assert len(before) == len(after)
    assert np.abs(np.sort(before, axis=0) - np.sort(after, axis=0)).max() == 0.0
    assert _genus_chi(q) == _genus_chi(p)
    # orientation: the body still has positive volume, close to the original
    v0, v1 = geo.volume(p.vertices, p.faces), geo.volume(q.vertices, q.faces)
    assert v1 > 0 and abs(v1 - v0) < 0.1 * v0
    # no face normal flipped against its neighbours: every interior edge is traversed both ways
    _, _, count = edge_faces(q.faces)
    assert count.max() <= 2


def test_collapse_refuses_what_would_flip_a_normal():
    # a flat fan with a vertex whose removal toward a neighbour would fold a face
    V = np.array([[0, 0, 0], [1, 0, 0], [0.3, 1, 0], [-1, 0.05, 0], [0.3, -1, 0], [0.95, 0.0, 0.0]], float)
    F = np.array([[0, 5, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5], [5, 1, 2], [5, 4, 1]])
    n = len(V)
    p = Problem(vertices=V, faces=F, face_labels=np.zeros(len(F), int), fixed=np.array([0, 1, 1, 1, 1, 0], bool),
                vertex_circle=np.full(n, -1), vertex_angle=np.zeros(n), vertex_plane=np.full(n, -1))
    q, _ = collapse_short_edges(p, target=1.5)
    normals = geo.face_vectors(q.vertices, q.faces)
    assert np.all(normals[:, 2] > 0), "a collapse flipped a face"
    check_mesh(q, 1e-12)


def test_remesh_reaches_target_and_keeps_constraints():
    p = _brick_start()
    q = remesh(p, 4.0)
    check_mesh(q, 1e-12)
    quality = mesh_quality(q)
    assert quality["min_angle"] > 20.0
    E = geo.edges_unique(q.faces[q.tension > 0])
    lengths = np.linalg.norm(q.vertices[E[:, 0]] - q.vertices[E[:, 1]], axis=1)
    assert np.median(lengths) == pytest.approx(4.0, rel=0.25)
    assert _genus_chi(q) == _genus_chi(p)
    q.check()


def test_adaptive_level_matches_plain_level_on_a_bridge():
    """A problem that never degenerates is solved exactly as before (no remesh is triggered)."""
    from solver.newton import solve_level

    p = _bridge()
    plain = solve_level(p)
    problem, adaptive = solve_level_adaptive(p)
    assert plain.converged and adaptive.converged
    assert len(problem.vertices) == len(p.vertices)
    assert geo.area(problem.vertices, problem.faces) == pytest.approx(geo.area(plain.vertices, plain.faces), rel=1e-12)
    assert max(r.get("remeshes", 0) for r in adaptive.history) == 0


def test_adaptive_level_reports_a_real_pinch_off():
    """A catenoid past its fold (h/R = 1.4 > 1.3255) has no surface: remeshing must not hide that."""
    p = shapes.catenoid(radius=1.0, height=1.4, edge=0.2)
    problem, level = solve_level_adaptive(p, max_iterations=300)
    assert not level.converged
    assert "pinch" in level.reason or "degenerat" in level.reason
    check_mesh(problem, 1e-12)


def test_brick_start_remesh_volume_restorable():
    p = _brick_start()
    q = remesh(p, 6.0)
    assert q.volume == p.volume and q.circles == p.circles
    v0, v1 = geo.volume(p.vertices, p.faces), geo.volume(q.vertices, q.faces)
    assert abs(v1 - v0) < 0.02 * v0
    assert replace(q).check() is None


def test_collapse_retries_only_edited_neighbourhoods_with_the_same_result(monkeypatch):
    """``collapse_short_edges`` skips an edge refused in an earlier pass whose neighbourhood was not edited since:
    the same mesh, vertex for vertex, as retrying every edge every pass (a fine catenoid coarsened 3×: many
    passes, many refusals)."""
    from solver import adapt as adapt_module

    fine = shapes.catenoid(radius=1.0, height=1.0, edge=0.08)
    target = 0.24
    skipping, collapsed = adapt_module.collapse_short_edges(fine, target)
    monkeypatch.setattr(adapt_module._Mesh, "changed_since", lambda self, a, b, clock: True)
    retrying, collapsed_again = adapt_module.collapse_short_edges(fine, target)
    assert collapsed == collapsed_again > 0
    assert np.array_equal(skipping.faces, retrying.faces) and np.array_equal(skipping.vertices, retrying.vertices)

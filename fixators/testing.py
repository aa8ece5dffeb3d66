"""Test doubles of the fixators package: a stand-in liquid body shaped like the solved shell, for fast fixator
tests and benchmarks (no solver needed).

Outer solid: a cylinder of radius ``r_out`` from each ring's face plane to the mid plane, plus a central
ball; inner cavity: the same with ``r_in`` (cylinders poking out through the face) and a smaller ball.
The body (outer − cavity, clipped to the cube) meets each face plane exactly in the ring's annulus, which is
labelled WETTED; the rest is OUTER or INNER. ``filled=True`` makes a body that fills most of the cube (for
clearance-violation tests).
"""

from __future__ import annotations

import manifold3d as m3
import numpy as np

from bricks import BrickSpec
from solver.result import INNER, OUTER, WETTED, SolveResult


def _frame(normal, u, v, center) -> np.ndarray:
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = u, v, normal, center
    return M


def _cylinder(radius: float, z0: float, z1: float, M: np.ndarray, segments: int) -> m3.Manifold:
    cyl = m3.Manifold.cylinder(z1 - z0, radius, radius, segments).translate((0.0, 0.0, z0))
    return cyl.transform(M[:3, :4])


def standin_liquid(spec: BrickSpec, *, filled: bool = False, segments: int = 96) -> SolveResult:
    half = spec.size / 2.0
    ball = 0.36 * spec.size
    thickness = min(r.thickness for r in spec.rings)
    outer = m3.Manifold.sphere(ball, segments)
    inner = m3.Manifold.sphere(ball - thickness, segments)
    if filled:
        outer = m3.Manifold.cube((spec.size * 0.98,) * 3, center=True)
    for g in spec.ring_geometries():
        M = _frame(np.array(g.normal, float), np.array(g.u_axis, float), np.array(g.v_axis, float), np.array(g.center, float))
        outer = outer + _cylinder(g.r_out, -half, 0.0, M, segments)
        inner = inner + _cylinder(g.r_in, -half, 1.0, M, segments)
    cube = m3.Manifold.cube((spec.size,) * 3, center=True)
    body = (outer ^ cube) - inner
    mesh = body.to_mesh()
    V = np.asarray(mesh.vert_properties[:, :3], dtype=float)
    F = np.asarray(mesh.tri_verts, dtype=np.int64)
    # Labels: facets in a face plane within a ring's annulus are wetted; others inner if on the cavity.
    centroids = V[F].mean(axis=1)
    labels = np.full(len(F), OUTER, dtype=np.int64)
    inner_mesh = inner.to_mesh()
    Vi = np.asarray(inner_mesh.vert_properties[:, :3], float)
    Fi = np.asarray(inner_mesh.tri_verts, np.int64)
    import igl

    d_in, _, _ = igl.point_mesh_squared_distance(centroids, Vi, Fi)
    labels[d_in < 1e-6] = INNER
    for g in spec.ring_geometries():
        n = np.array(g.normal, float)
        rel = centroids - np.array(g.center, float)
        on_plane = np.abs(rel @ n) < 1e-6
        radial = np.linalg.norm(rel - np.outer(rel @ n, n), axis=1)
        labels[on_plane & (radial < g.r_out + 1e-6) & (radial > g.r_in - 1e-6)] = WETTED
    e = V[F[:, 1]] - V[F[:, 0]]
    area_vec = np.cross(e, V[F[:, 2]] - V[F[:, 0]]) / 2
    areas = np.linalg.norm(area_vec, axis=1)
    volume = float(np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0)
    return SolveResult(
        converged=True, reason="stand-in body (tests)", vertices=V, faces=F, face_labels=labels,
        area=float(areas[labels != WETTED].sum()), area_outer=float(areas[labels == OUTER].sum()),
        area_inner=float(areas[labels == INNER].sum()), volume=volume, mean_curvature=0.0, mean_curvature_spread=0.0,
        vertex_mean_curvature=np.zeros(len(V)), iterations=0, seconds=0.0)

"""Shared helpers of the assembly tests: reference bricks, a fast stand-in solver, a brute-force plan checker."""

from __future__ import annotations

from collections import deque

import numpy as np
import trimesh

from bricks import BrickSpec, Face, Ring
from solver.result import OUTER, WETTED, SolveResult

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")


def reference(size: float = 80.0, faces=FACES, r_in: float = 20.0, r_out: float = 25.0) -> BrickSpec:
    return BrickSpec(size=size, volume="uniform", rings=[Ring(face=f, r_in=r_in, r_out=r_out) for f in faces])


def fake_solve(spec: BrickSpec) -> SolveResult:
    """A coarse closed body that depends on the rings: the convex hull of the outer ring circles (and a small
    core), labelled outer except the faces lying in a cube face plane (wetted)."""
    points = [np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * spec.size * 0.05]
    t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    for g in spec.ring_geometries():
        c, u, v = (np.array(a, float) for a in (g.center, g.u_axis, g.v_axis))
        points.append(c + g.r_out * (np.outer(np.cos(t), u) + np.outer(np.sin(t), v)))
    hull = trimesh.convex.convex_hull(np.vstack(points))
    centroids = hull.triangles_center
    on_face = np.isclose(np.abs(centroids).max(axis=1), spec.size / 2, atol=1e-6)
    labels = np.where(on_face, WETTED, OUTER)
    return SolveResult(converged=True, reason="fake", vertices=np.asarray(hull.vertices, float),
                       faces=np.asarray(hull.faces, np.int64), face_labels=labels, area=float(hull.area),
                       area_outer=float(hull.area), area_inner=0.0, volume=float(hull.volume), mean_curvature=0.0,
                       mean_curvature_spread=0.0, vertex_mean_curvature=np.zeros(len(hull.vertices)), iterations=0,
                       seconds=0.0)


def offsets(face: Face) -> tuple[int, int, int]:
    return tuple(int(c) for c in face.normal)


def validate_plan(plan, placements) -> None:
    """Independent, brute-force check of every step of a plan (flood fill per step)."""
    by_name = {p.name: p for p in placements}
    assert sorted(s.brick for s in plan.steps) == sorted(by_name), "every brick exactly once"
    positions = [tuple(p.position) for p in placements]
    lo = [min(p[i] for p in positions) - 1 for i in range(3)]
    hi = [max(p[i] for p in positions) + 1 for i in range(3)]
    cured: set = set()
    for step in plan.steps:
        pl = by_name[step.brick]
        p = tuple(pl.position)
        occupied = cured | {p}
        outside = set()
        start = tuple(lo)
        queue = deque([start])
        outside.add(start)
        while queue:
            c = queue.popleft()
            for f in Face:
                d = offsets(f)
                q = (c[0] + d[0], c[1] + d[1], c[2] + d[2])
                if all(lo[i] <= q[i] <= hi[i] for i in range(3)) and q not in occupied and q not in outside:
                    outside.add(q)
                    queue.append(q)
        ring_faces = set(pl.spec.faces_with_rings)
        cured_faces = set()
        for f in Face:
            d = offsets(f)
            q = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
            if q in cured:
                cured_faces.add(f)
        bonded = {c.face for c in step.cured_neighbours}
        assert bonded == cured_faces & ring_faces, f"step {step.index}: cured neighbours {bonded} vs {cured_faces}"
        if step.index > 1:
            assert bonded, f"step {step.index} ('{step.brick}') does not attach to a cured brick"
        assert set(step.held_faces) == ring_faces - cured_faces, f"step {step.index}: held faces"
        for f in (step.port_faces.inlet, step.port_faces.illumination):
            d = offsets(f)
            q = (p[0] + d[0], p[1] + d[1], p[2] + d[2])
            assert f in ring_faces and f not in cured_faces, f"step {step.index}: port {f} not a free ring face"
            assert q in outside, f"step {step.index} ('{step.brick}'): port {f.value} not reachable from outside"
        cured.add(p)

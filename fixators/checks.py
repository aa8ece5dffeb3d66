"""Mesh checks of the fixture: watertightness, wall thickness, build volume, clearance to the liquid, UV line
of sight, interference between parts. Pure numpy/libigl/trimesh/manifold3d (no CAD kernel)."""

from __future__ import annotations

import itertools

import igl
import numpy as np
import trimesh

from solver.result import CLOSURE, INNER, OUTER

SAMPLE_DENSITY_PER_MM2 = 0.4
WALL_DENSITY_PER_MM2 = 0.02
WALL_TOLERANCE_MM = 0.05


def samples(mesh: trimesh.Trimesh, density: float = SAMPLE_DENSITY_PER_MM2, lo: int = 1500, hi: int = 30000):
    """Deterministic surface samples (points, unit outward normals)."""
    count = int(np.clip(mesh.area * density, lo, hi))
    points, index = trimesh.sample.sample_surface(mesh, count, seed=7)
    # the centres of small triangles too, so small features are never missed
    small = np.flatnonzero(mesh.area_faces < max(1.0 / density, 1.0))
    if len(small) > hi:
        small = small[np.linspace(0, len(small) - 1, hi).astype(int)]
    points = np.vstack([points, mesh.triangles_center[small]])
    normals = np.vstack([mesh.face_normals[index], mesh.face_normals[small]])
    return np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(normals, dtype=float)


def annulus_distance(points: np.ndarray, ring) -> np.ndarray:
    """Distance from points to a ring's wetted annulus (the flat region r_in ≤ ρ ≤ r_out in the face plane)."""
    n = np.asarray(ring.geo.normal, float)
    rel = points - np.asarray(ring.geo.center, float)
    z = rel @ n
    rho = np.linalg.norm(rel - np.outer(z, n), axis=1)
    d_rho = np.maximum(np.maximum(ring.r_in - rho, rho - ring.r_out), 0.0)
    return np.hypot(z, d_rho)


WALL_OPPOSITE_COS = 0.5
"""A wall is material between two surfaces facing away from each other: a ray's hit counts as the wall's other side
only if its outward normal is within 60° of the opposite of the sample's (cos ≤ −0.5). A hit on a surface at a right angle is
the side of a corner next to the sample (e.g. a pry notch's wall seen from the cylinder beside it), not a wall."""


def wall_thickness(mesh: trimesh.Trimesh, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Thickness along the inward normal from each sample to the opposite surface (inf if no hit): the nearest hit
    whose surface faces away (:data:`WALL_OPPOSITE_COS`)."""
    V = np.ascontiguousarray(mesh.vertices, dtype=float)
    F = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    face_normals = np.asarray(mesh.face_normals)
    out = np.full(len(points), np.inf)
    eps = 1e-4
    for i, (p, nrm) in enumerate(zip(points, normals, strict=True)):
        hits = igl.ray_mesh_intersect(p - nrm * eps, -nrm, V, F, False)
        opposite = [h[1] for h in hits if face_normals[h[0]] @ nrm <= -WALL_OPPOSITE_COS]
        if opposite:
            out[i] = min(opposite) + eps
    return out


def liquid_meshes(liquid):
    V = np.ascontiguousarray(liquid.vertices, dtype=float)
    labels = np.asarray(liquid.face_labels)
    F_free = np.ascontiguousarray(liquid.faces[np.isin(labels, (OUTER, INNER))], dtype=np.int64)
    F_body = np.ascontiguousarray(liquid.faces[labels != CLOSURE], dtype=np.int64)
    return V, F_free, F_body


def clearance(mesh: trimesh.Trimesh, hw_points: np.ndarray, liquid, exempt_ring=None, pin_zone: float = 0.0,
              liquid_points: np.ndarray | None = None):
    """Signed least distance (mm) between a part and the liquid's free surface, and where (negative: they overlap).

    Both ways: hardware samples against the liquid surface (inside the liquid counts negative) and liquid samples
    against the part (inside the part counts negative). Points within ``pin_zone`` of ``exempt_ring``'s annulus
    are skipped: the ring's knife edges touch the liquid there by design.
    """
    V, F_free, F_body = liquid_meshes(liquid)
    P = hw_points
    if exempt_ring is not None:
        P = P[annulus_distance(P, exempt_ring) >= pin_zone]
    best = (np.inf, (np.nan, np.nan, np.nan))
    if len(P):
        d2, _, closest = igl.point_mesh_squared_distance(P, V, F_free)
        d = np.sqrt(d2)
        inside = igl.fast_winding_number(V, F_body, P) > 0.5
        d[inside] *= -1.0
        i = int(np.argmin(d))
        best = (float(d[i]), tuple(float(x) for x in P[i]))
    Q = liquid_points if liquid_points is not None else liquid_surface_points(liquid)
    if exempt_ring is not None:
        Q = Q[annulus_distance(Q, exempt_ring) >= pin_zone]
    if len(Q):
        lo, hi = mesh.bounds
        reach = abs(best[0]) + 1.0
        near = np.all((Q > lo - reach) & (Q < hi + reach), axis=1) if np.isfinite(best[0]) else slice(None)
        Qn = Q[near]
        if len(Qn):
            Vh = np.ascontiguousarray(mesh.vertices, dtype=float)
            Fh = np.ascontiguousarray(mesh.faces, dtype=np.int64)
            d2, _, _ = igl.point_mesh_squared_distance(Qn, Vh, Fh)
            d = np.sqrt(d2)
            inside = igl.fast_winding_number(Vh, Fh, Qn) > 0.5
            d[inside] *= -1.0
            i = int(np.argmin(d))
            if d[i] < best[0]:
                best = (float(d[i]), tuple(float(x) for x in Qn[i]))
    return best


def liquid_surface_points(liquid) -> np.ndarray:
    V, F_free, _ = liquid_meshes(liquid)
    used = np.unique(F_free)
    return np.ascontiguousarray(np.vstack([V[used], V[F_free].mean(axis=1)]), dtype=float)


def uv_line_of_sight(liquid, start, diameter: float, steps: int = 200) -> float:
    """Least clearance radius (mm) of the segment from ``start`` (the ring centre) to the brick centre."""
    V, F_free, F_body = liquid_meshes(liquid)
    t = np.linspace(0.0, 1.0, steps)[:, None]
    P = np.ascontiguousarray(np.asarray(start, float)[None, :] * (1.0 - t), dtype=float)
    d2, _, _ = igl.point_mesh_squared_distance(P, V, F_free)
    d = np.sqrt(d2)
    d[igl.fast_winding_number(V, F_body, P) > 0.5] *= -1.0
    return float(d.min())


def interference(meshes: dict[str, trimesh.Trimesh]) -> list[tuple[str, str, float]]:
    """Pairs of parts whose solids overlap by more than 1 mm³ (manifold3d booleans)."""
    import manifold3d as m3

    manifolds = {}
    for name, mesh in meshes.items():
        manifolds[name] = m3.Manifold(m3.Mesh(vert_properties=np.asarray(mesh.vertices, np.float32),
                                              tri_verts=np.asarray(mesh.faces, np.uint32)))
    out = []
    names = list(meshes)
    for a, b in itertools.combinations(names, 2):
        la, ha = meshes[a].bounds
        lb, hb = meshes[b].bounds
        if np.any(ha < lb) or np.any(hb < la):
            continue
        vol = (manifolds[a] ^ manifolds[b]).volume()
        if vol > 1.0:
            out.append((a, b, float(vol)))
    return out

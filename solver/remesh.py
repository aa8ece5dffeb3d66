"""Edge flips that restore the Delaunay property on free surfaces (Surface Evolver's equiangulation).

A flip changes connectivity only, never the vertex positions; edges between faces of different labels
(the pinning circles) and edges whose two faces meet at a sharp fold are never flipped.
"""

from __future__ import annotations

import numpy as np

from solver.topology import edge_faces

EQUIANGULATE_PASSES = 6
"""Flip passes at most: each pass flips every non-Delaunay edge whose faces no earlier flip of that pass
touched, so a mesh that left a level's averaging needs one or two; the bound only stops a cycle."""
FOLD_COS = 0.7
"""An edge whose two faces' normals differ by more than ~45° (cosine below this) is a fold or a crease, not a
badly cut flat patch: it is never flipped (a flip there would change the surface, not only its triangles)."""
DELAUNAY_SLACK = 1e-9
"""Opposite angles must exceed π by this (radians) for a flip: co-circular quads (exactly π) are left alone,
so round-off cannot flip an edge back and forth."""


def _opposite_angles(V: np.ndarray, F: np.ndarray, faces: np.ndarray, corners: np.ndarray) -> np.ndarray:
    tri = F[faces]
    apex = V[tri[np.arange(len(faces)), corners]]
    p = V[tri[np.arange(len(faces)), (corners + 1) % 3]]
    q = V[tri[np.arange(len(faces)), (corners + 2) % 3]]
    u, w = p - apex, q - apex
    cos = np.einsum("ij,ij->i", u, w) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1), 1e-300)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def _flip_pass(V: np.ndarray, F: np.ndarray, E: np.ndarray, owner: np.ndarray, corner: np.ndarray,
               order: np.ndarray, fold_cos: float) -> int:
    """Flip the candidate edges ``order`` (best first) in place in ``F``, each unless one of its faces was flipped
    already in this pass, the new edge exists, the two faces meet at a fold (``fold_cos``) or a new face would
    turn over. The geometric tests are evaluated for every candidate at once (vertex positions do not change
    and a candidate's own faces are untouched until it is reached); the loop only keeps the flips disjoint."""
    f0, f1 = owner[order, 0], owner[order, 1]
    k0, k1 = corner[order, 0], corner[order, 1]
    c0, c1 = F[f0, k0], F[f1, k1]
    a, b = F[f0, (k0 + 1) % 3], F[f0, (k0 + 2) % 3]
    n0 = np.cross(V[a] - V[c0], V[b] - V[c0])
    n1 = np.cross(V[b] - V[c1], V[a] - V[c1])
    cos = np.einsum("ij,ij->i", n0, n1) / np.maximum(np.linalg.norm(n0, axis=1) * np.linalg.norm(n1, axis=1), 1e-300)
    # new faces (c0, a, c1) and (c1, b, c0) keep the orientation of (c0, a, b) and (c1, b, a)
    m0 = np.cross(V[a] - V[c0], V[c1] - V[c0])
    m1 = np.cross(V[b] - V[c1], V[c0] - V[c1])
    total = n0 + n1
    ok = (cos >= fold_cos) & (np.einsum("ij,ij->i", m0, total) > 0) & (np.einsum("ij,ij->i", m1, total) > 0) & (c0 != c1)
    n = int(F.max()) + 1
    existing = set((E[:, 0] * n + E[:, 1]).tolist())
    used = np.zeros(len(F), bool)
    flips = 0
    for i in np.flatnonzero(ok).tolist():
        if used[f0[i]] or used[f1[i]]:
            continue
        key = int(min(c0[i], c1[i])) * n + int(max(c0[i], c1[i]))
        if key in existing:
            continue
        F[f0[i]] = (c0[i], a[i], c1[i])
        F[f1[i]] = (c1[i], b[i], c0[i])
        used[f0[i]] = used[f1[i]] = True
        existing.add(key)
        flips += 1
    return flips


def _interior_edges(F: np.ndarray, labels: np.ndarray, tension: np.ndarray):
    """``(E, owner, corner, ids)`` of :func:`equiangulate`: the unique edges, the two faces and their corners
    opposite each edge, and the edges inside one free surface (the flip candidates); connectivity only."""
    E, FE, count = edge_faces(F)
    owner = np.full((len(E), 2), -1)
    corner = np.full((len(E), 2), -1)
    for k in range(3):
        edges = FE[:, k]
        first = owner[edges, 0] < 0
        faces = np.arange(len(F))
        owner[edges[first], 0], corner[edges[first], 0] = faces[first], k
        second = ~first
        owner[edges[second], 1], corner[edges[second], 1] = faces[second], k
    interior = (count == 2) & (owner[:, 1] >= 0)
    interior &= labels[np.maximum(owner[:, 0], 0)] == labels[np.maximum(owner[:, 1], 0)]
    interior &= tension[np.maximum(owner[:, 0], 0)] > 0
    return E, owner, corner, np.flatnonzero(interior)


def equiangulate(V: np.ndarray, F: np.ndarray, labels: np.ndarray, tension: np.ndarray, *,
                 passes: int = EQUIANGULATE_PASSES, fold_cos: float = FOLD_COS,
                 cache: dict | None = None) -> tuple[np.ndarray, int]:
    """Flip interior edges of free faces whose opposite angles sum beyond π. Returns (faces, flips)::

        >>> F, flips = equiangulate(V, F, problem.face_labels, problem.tension)     # doctest: +SKIP

    ``cache`` (a dict the caller keeps, with the same ``labels`` and ``tension`` every call) holds the connectivity
    of the last ``F`` given: called again with that same array object (no flip since), the first pass reuses it
    instead of rebuilding the edge table (the same numbers; only the vertices moved)."""
    topology = cache.get("topology") if cache is not None and cache.get("faces") is F else None
    if topology is None:
        topology = _interior_edges(F, labels, tension)
        if cache is not None:
            cache["faces"], cache["topology"] = F, topology
    F = F.copy()
    total = 0
    for _ in range(passes):
        E, owner, corner, ids = topology if total == 0 else _interior_edges(F, labels, tension)
        if len(ids) == 0:
            break
        a0 = _opposite_angles(V, F, owner[ids, 0], corner[ids, 0])
        a1 = _opposite_angles(V, F, owner[ids, 1], corner[ids, 1])
        candidates = ids[a0 + a1 > np.pi + DELAUNAY_SLACK]
        if len(candidates) == 0:
            break
        order = candidates[np.argsort(-(a0 + a1)[np.searchsorted(ids, candidates)], kind="stable")]
        flips = _flip_pass(V, F, E, owner, corner, order, fold_cos)
        total += flips
        if flips == 0:
            break
    return F, total

"""Edge flips that restore the Delaunay property on free surfaces (Surface Evolver's equiangulation).

A flip changes connectivity only, never the vertex positions; edges between faces of different labels
(the pinning circles) and edges whose two faces meet at a sharp fold are never flipped.
"""

from __future__ import annotations

import numpy as np

from solver.topology import edge_faces


def _opposite_angles(V: np.ndarray, F: np.ndarray, faces: np.ndarray, corners: np.ndarray) -> np.ndarray:
    tri = F[faces]
    apex = V[tri[np.arange(len(faces)), corners]]
    p = V[tri[np.arange(len(faces)), (corners + 1) % 3]]
    q = V[tri[np.arange(len(faces)), (corners + 2) % 3]]
    u, w = p - apex, q - apex
    cos = np.einsum("ij,ij->i", u, w) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1), 1e-300)
    return np.arccos(np.clip(cos, -1.0, 1.0))


def equiangulate(V: np.ndarray, F: np.ndarray, labels: np.ndarray, tension: np.ndarray, *, passes: int = 6,
                 fold_cos: float = 0.7) -> tuple[np.ndarray, int]:
    """Flip interior edges of free faces whose opposite angles sum beyond π. Returns (faces, flips)."""
    F = F.copy()
    total = 0
    for _ in range(passes):
        E, FE, count = edge_faces(F)
        # the two faces and their corners opposite each interior edge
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
        ids = np.flatnonzero(interior)
        if len(ids) == 0:
            break
        a0 = _opposite_angles(V, F, owner[ids, 0], corner[ids, 0])
        a1 = _opposite_angles(V, F, owner[ids, 1], corner[ids, 1])
        candidates = ids[a0 + a1 > np.pi + 1e-9]
        if len(candidates) == 0:
            break
        existing = {tuple(e) for e in E}
        used = np.zeros(len(F), bool)
        flips = 0
        order = candidates[np.argsort(-(a0 + a1)[np.searchsorted(ids, candidates)], kind="stable")]
        for e in order:
            f0, f1 = owner[e]
            if used[f0] or used[f1]:
                continue
            c0 = F[f0, corner[e, 0]]
            c1 = F[f1, corner[e, 1]]
            a, b = F[f0, (corner[e, 0] + 1) % 3], F[f0, (corner[e, 0] + 2) % 3]
            if (min(c0, c1), max(c0, c1)) in existing or c0 == c1:
                continue
            n0 = np.cross(V[a] - V[c0], V[b] - V[c0])
            n1 = np.cross(V[b] - V[c1], V[a] - V[c1])
            cos = n0 @ n1 / max(np.linalg.norm(n0) * np.linalg.norm(n1), 1e-300)
            if cos < fold_cos:
                continue
            # new faces (c0, a, c1) and (c1, b, c0) keep the orientation of (c0, a, b) and (c1, b, a)
            new0 = np.array([c0, a, c1])
            new1 = np.array([c1, b, c0])
            m0 = np.cross(V[new0[1]] - V[new0[0]], V[new0[2]] - V[new0[0]])
            m1 = np.cross(V[new1[1]] - V[new1[0]], V[new1[2]] - V[new1[0]])
            if m0 @ (n0 + n1) <= 0 or m1 @ (n0 + n1) <= 0:
                continue
            F[f0], F[f1] = new0, new1
            used[f0] = used[f1] = True
            existing.add((min(c0, c1), max(c0, c1)))
            flips += 1
        total += flips
        if flips == 0:
            break
    return F, total

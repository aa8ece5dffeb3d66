"""Discrete area and volume of triangle meshes, with exact gradients and Hessians.

Pure functions on ``(V, F)`` arrays in the libigl manner::

    >>> import numpy as np
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> round(volume(V, F), 12)
    0.166666666667

Faces are oriented outward: the volume of a closed, outward mesh is positive. ``weights`` are per-face
surface tensions (0 for wetted or virtual facets).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (..., 3) arrays; several times faster than ``np.cross`` on large arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def _cross_matrices(e: np.ndarray) -> np.ndarray:
    """``[e]×`` for each row of ``e`` (m, 3) → (m, 3, 3)."""
    m = np.zeros(e.shape[:-1] + (3, 3))
    m[..., 0, 1], m[..., 0, 2] = -e[..., 2], e[..., 1]
    m[..., 1, 0], m[..., 1, 2] = e[..., 2], -e[..., 0]
    m[..., 2, 0], m[..., 2, 1] = -e[..., 1], e[..., 0]
    return m


def face_vectors(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area vectors ``(b - a) × (c - a)`` (twice the area times the unit normal), (m, 3)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return cross(b - a, c - a)


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area of every face, (m,)."""
    return 0.5 * np.linalg.norm(face_vectors(V, F), axis=1)


def area(V: np.ndarray, F: np.ndarray, weights: np.ndarray | None = None) -> float:
    """Total (tension-weighted) area."""
    areas = face_areas(V, F)
    return float(areas.sum() if weights is None else areas @ weights)


def volume(V: np.ndarray, F: np.ndarray) -> float:
    """Signed enclosed volume ``Σ a·(b×c)/6`` of a closed oriented mesh."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->", a, cross(b, c)) / 6.0)


def _scatter(F: np.ndarray, per_face: np.ndarray, n: int) -> np.ndarray:
    """Sum per-corner vectors (m, 3 corners, 3) onto vertices, (n, 3). ``bincount`` is many times faster
    than ``np.add.at`` on large meshes."""
    index = F.ravel()
    values = per_face.reshape(-1, 3)
    return np.stack([np.bincount(index, weights=values[:, k], minlength=n) for k in range(3)], axis=1)


def area_gradient(V: np.ndarray, F: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """∂A/∂V (n, 3): for corner i, ``½ n̂ × e_i`` with ``e_i`` the opposite edge."""
    x = V[F]  # (m, 3, 3)
    normal = face_vectors(V, F)
    length = np.linalg.norm(normal, axis=1)
    unit = normal / np.where(length > 0, length, 1.0)[:, None]
    if weights is not None:
        unit = unit * weights[:, None]
    edges = np.stack([x[:, 2] - x[:, 1], x[:, 0] - x[:, 2], x[:, 1] - x[:, 0]], axis=1)
    per_face = 0.5 * cross(unit[:, None, :], edges)
    return _scatter(F, per_face, len(V))


def volume_gradient(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """∂Vol/∂V (n, 3): for corner a of face (a, b, c), ``(b × c)/6``."""
    x = V[F]
    per_face = np.stack([cross(x[:, 1], x[:, 2]), cross(x[:, 2], x[:, 0]), cross(x[:, 0], x[:, 1])],
                        axis=1) / 6.0
    return _scatter(F, per_face, len(V))


def _assemble(F: np.ndarray, blocks: np.ndarray, n: int) -> sp.csr_matrix:
    """Sparse (3n, 3n) matrix from per-face 9×9 blocks laid out as (m, 3, 3, 3, 3) [i, j, row, col]."""
    m = len(F)
    dof = (3 * F[:, :, None] + np.arange(3)[None, None, :])  # (m, 3 corners, 3 coords)
    rows = np.broadcast_to(dof[:, :, None, :, None], (m, 3, 3, 3, 3))
    cols = np.broadcast_to(dof[:, None, :, None, :], (m, 3, 3, 3, 3))
    return sp.csr_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * n, 3 * n))


def area_hessian(V: np.ndarray, F: np.ndarray, weights: np.ndarray | None = None) -> sp.csr_matrix:
    """Exact Hessian of the (weighted) area, sparse (3n, 3n)."""
    x = V[F]
    normal = face_vectors(V, F)
    length = np.linalg.norm(normal, axis=1)
    safe = np.where(length > 0, length, 1.0)
    unit = normal / safe[:, None]
    edges = np.stack([x[:, 2] - x[:, 1], x[:, 0] - x[:, 2], x[:, 1] - x[:, 0]], axis=1)
    ex = _cross_matrices(edges)  # (m, 3, 3, 3)
    projector = np.eye(3)[None] - unit[:, :, None] * unit[:, None, :]
    # ½ [e_i]×ᵀ P [e_j]× / |n|
    first = np.einsum("miba,mbc,mjcd->mijad", ex, projector, ex, optimize=True) / safe[:, None, None, None, None]
    nx = _cross_matrices(unit)
    second = np.zeros_like(first)
    for i in range(3):
        second[:, i, (i + 1) % 3] = -nx
        second[:, i, (i + 2) % 3] = nx
    blocks = 0.5 * (first + second)
    if weights is not None:
        blocks = blocks * weights[:, None, None, None, None]
    return _assemble(F, blocks, len(V))


def volume_hessian(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """Exact Hessian of the enclosed volume, sparse (3n, 3n)."""
    x = V[F]
    xx = _cross_matrices(x)  # (m, 3, 3, 3)
    blocks = np.zeros((len(F), 3, 3, 3, 3))
    for i in range(3):
        blocks[:, i, (i + 1) % 3] = -xx[:, (i + 2) % 3] / 6.0
        blocks[:, i, (i + 2) % 3] = xx[:, (i + 1) % 3] / 6.0
    return _assemble(F, blocks, len(V))


def directional_hessian(V: np.ndarray, F: np.ndarray, directions: np.ndarray, weights: np.ndarray | None = None,
                        multiplier: float = 0.0) -> np.ndarray:
    """Per-face blocks ``k[f, i, j] = d_iᵀ (∇²A - multiplier ∇²Vol)_ij d_j`` (m, 3, 3) for one motion
    direction ``d`` (n, 3) per vertex: the Hessian of ``A - λ Vol`` restricted to ``x + t_i d_i``.

    The same numbers as contracting :func:`area_hessian` and :func:`volume_hessian` with the directions,
    without forming the 9×9 blocks (the solver moves every vertex along one direction only)::

        >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0]]); F = np.array([[0, 1, 2]])
        >>> d = np.tile([0., 0, 1], (3, 1))
        >>> k = directional_hessian(V, F, d)
        >>> bool(np.allclose(k.sum(), 0.0))   # lifting the flat triangle rigidly changes nothing
        True
    """
    x = V[F]
    d = directions[F]  # (m, 3, 3)
    normal = face_vectors(V, F)
    length = np.linalg.norm(normal, axis=1)
    safe = np.where(length > 0, length, 1.0)
    unit = normal / safe[:, None]
    edges = np.stack([x[:, 2] - x[:, 1], x[:, 0] - x[:, 2], x[:, 1] - x[:, 0]], axis=1)
    w = cross(edges, d)  # [e_i]× d_i
    uw = np.einsum("mk,mik->mi", unit, w)
    first = (np.einsum("mik,mjk->mij", w, w) - uw[:, :, None] * uw[:, None, :]) / safe[:, None, None]
    u_cross_d = cross(unit[:, None, :], d)  # u × d_j
    couple = np.einsum("mik,mjk->mij", d, u_cross_d)  # d_i · (u × d_j)
    blocks = 0.5 * first
    for i in range(3):
        blocks[:, i, (i + 1) % 3] -= 0.5 * couple[:, i, (i + 1) % 3]
        blocks[:, i, (i + 2) % 3] += 0.5 * couple[:, i, (i + 2) % 3]
    if weights is not None:
        blocks *= weights[:, None, None]
    if multiplier != 0.0:
        for i in range(3):
            a, b = (i + 1) % 3, (i + 2) % 3
            # ∂²Vol/∂x_i∂x_a = -[x_b]×/6, ∂²Vol/∂x_i∂x_b = [x_a]×/6
            blocks[:, i, a] += multiplier * np.einsum("mk,mk->m", d[:, i], cross(x[:, b], d[:, a])) / 6.0
            blocks[:, i, b] -= multiplier * np.einsum("mk,mk->m", d[:, i], cross(x[:, a], d[:, b])) / 6.0
    return blocks


class PairPattern:
    """The sparsity pattern of vertex–vertex couplings of a face list, restricted to some vertices, built
    once per connectivity so that assembling a matrix is one ``bincount``.

        >>> F = np.array([[0, 1, 2], [0, 2, 3]])
        >>> pattern = PairPattern(F, np.array([0, 2, 3]), n=4)
        >>> pattern.matrix(np.ones((2, 3, 3))).toarray().tolist()
        [[2.0, 2.0, 1.0], [2.0, 2.0, 1.0], [1.0, 1.0, 1.0]]
    """

    def __init__(self, F: np.ndarray, vertices: np.ndarray, n: int):
        index = np.full(n, -1)
        index[vertices] = np.arange(len(vertices))
        rows = index[np.repeat(F, 3, axis=1).ravel()]
        cols = index[np.tile(F, (1, 3)).ravel()]
        self.keep = np.flatnonzero((rows >= 0) & (cols >= 0))
        k = len(vertices)
        keys = rows[self.keep].astype(np.int64) * k + cols[self.keep]
        unique, self.inverse = np.unique(keys, return_inverse=True)
        self.indices = (unique % k).astype(np.int32)
        self.indptr = np.searchsorted(unique // k, np.arange(k + 1)).astype(np.int32)
        self.shape = (k, k)

    def matrix(self, blocks: np.ndarray) -> sp.csr_matrix:
        """The (k, k) matrix summing per-face blocks (m, 3, 3) over the pattern."""
        data = np.bincount(self.inverse, weights=blocks.ravel()[self.keep], minlength=len(self.indices))
        return sp.csr_matrix((data, self.indices, self.indptr), shape=self.shape)


def vertex_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Barycentric (one third of incident faces) area per vertex, (n,)."""
    third = np.repeat(face_areas(V, F)[:, None] / 3.0, 3, axis=1)
    return np.bincount(F.ravel(), weights=third.ravel(), minlength=len(V))


def edges_unique(F: np.ndarray) -> np.ndarray:
    """Unique undirected edges (sorted vertex pairs), (e, 2)."""
    from solver.topology import unique_pairs

    return unique_pairs(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1))[0]


def triangle_quality(V: np.ndarray, F: np.ndarray) -> tuple[float, float]:
    """(smallest angle in degrees, largest edge-length ratio within a face)."""
    x = V[F]
    lengths = np.stack([np.linalg.norm(x[:, (k + 1) % 3] - x[:, (k + 2) % 3], axis=1) for k in range(3)], axis=1)
    a, b, c = lengths[:, 0], lengths[:, 1], lengths[:, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.stack([(b * b + c * c - a * a) / (2 * b * c), (a * a + c * c - b * b) / (2 * a * c),
                        (a * a + b * b - c * c) / (2 * a * b)], axis=1)
    angles = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    ratio = lengths.max(axis=1) / np.maximum(lengths.min(axis=1), 1e-300)
    return float(np.nanmin(angles)), float(ratio.max())

"""Mesh connectivity helpers: edges with their faces, and which edges run along a pinning circle."""

from __future__ import annotations

import numpy as np


def unique_pairs(pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique rows of (k, 2) vertex pairs, each already sorted: ``(E, inverse, count)``, E in lexicographic
    order. One int64 key per pair: a 1-D unique is many times faster than ``unique(axis=0)``."""
    pairs = pairs.astype(np.int64)
    n = int(pairs.max()) + 1 if len(pairs) else 1
    key, inverse, count = np.unique(pairs[:, 0] * n + pairs[:, 1], return_inverse=True, return_counts=True)
    return np.stack([key // n, key % n], axis=1), inverse, count


def edge_faces(F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique edges ``E (e, 2)`` (sorted pairs), the edge of each face corner ``FE (m, 3)`` (edge opposite
    corner k is ``FE[:, k]``), and the number of faces on each edge ``count (e,)``."""
    half = np.concatenate([F[:, [1, 2]], F[:, [2, 0]], F[:, [0, 1]]])
    E, inverse, count = unique_pairs(np.sort(half, axis=1))
    FE = inverse.reshape(3, len(F)).T
    return E, FE, count


def edge_circles(E: np.ndarray, FE: np.ndarray, count: np.ndarray, face_labels: np.ndarray,
                 vertex_circle: np.ndarray, differs: np.ndarray | None = None) -> np.ndarray:
    """The pinning circle each edge of ``edge_faces`` runs along, -1 for none (e,).

    An edge lies along circle c when both ends are pinned on c and it bounds the surface there: it is a
    boundary edge, or the labels of its two faces differ (free surface against a wetted or closure facet).
    ``differs`` is :func:`labels_differ` when the caller has it already.
    """
    if differs is None:
        differs = labels_differ(FE, face_labels, len(E))
    same = (vertex_circle[E[:, 0]] >= 0) & (vertex_circle[E[:, 0]] == vertex_circle[E[:, 1]])
    along = same & ((count == 1) | differs)
    return np.where(along, vertex_circle[E[:, 0]], -1)


def circle_edges(faces: np.ndarray, face_labels: np.ndarray, vertex_circle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edges that run along a pinning circle (by :func:`edge_circles`), and the circle of each."""
    E, FE, count = edge_faces(faces)
    circle = edge_circles(E, FE, count, face_labels, vertex_circle)
    along = circle >= 0
    return E[along], circle[along]


def labels_differ(FE: np.ndarray, face_labels: np.ndarray, n_edges: int) -> np.ndarray:
    """For each edge, whether its faces carry different labels."""
    low = np.full(n_edges, np.iinfo(np.int64).max)
    high = np.full(n_edges, np.iinfo(np.int64).min)
    for k in range(3):
        np.minimum.at(low, FE[:, k], face_labels)
        np.maximum.at(high, FE[:, k], face_labels)
    return low != high

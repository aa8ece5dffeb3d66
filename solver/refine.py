"""Midpoint refinement (each triangle into four) that keeps pinned vertices exactly on their circles."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from solver.problem import Problem
from solver.topology import edge_circles, edge_faces, labels_differ


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


def refine(problem: Problem) -> Problem:
    """Split every edge at its midpoint; a new vertex on an edge along a circle goes onto the circle
    (at the mid angle), on a sliding boundary edge it slides on the same plane, inside fixed facets it
    is fixed; elsewhere it is free at the chord midpoint."""
    V, F = problem.vertices, problem.faces
    E, FE, count = edge_faces(F)
    n = len(V)
    tension = problem.tension
    edge_tension = np.zeros(len(E))
    for k in range(3):
        np.maximum.at(edge_tension, FE[:, k], tension)
    differs = labels_differ(FE, problem.face_labels, len(E))
    along_circle = edge_circles(E, FE, count, problem.face_labels, problem.vertex_circle, differs)
    mid = 0.5 * (V[E[:, 0]] + V[E[:, 1]])
    new_circle = np.full(len(E), -1)
    new_angle = np.zeros(len(E))
    new_plane = np.full(len(E), -1)
    new_fixed = edge_tension == 0
    plane_a, plane_b = problem.vertex_plane[E[:, 0]], problem.vertex_plane[E[:, 1]]
    boundaryish = count == 1
    sliding = (plane_a >= 0) & (plane_a == plane_b) & (boundaryish | differs) & ~new_fixed
    new_plane[sliding] = plane_a[sliding]
    on_circle = np.flatnonzero(along_circle >= 0)
    if len(on_circle):
        start = problem.vertex_angle[E[on_circle, 0]]
        angle = start + 0.5 * _wrap(problem.vertex_angle[E[on_circle, 1]] - start)
        new_circle[on_circle], new_angle[on_circle], new_fixed[on_circle] = along_circle[on_circle], angle, True
        for c in np.unique(along_circle[on_circle]):
            ids = on_circle[along_circle[on_circle] == c]
            mid[ids] = problem.circles[c].point(new_angle[ids])
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = n + FE[:, 2], n + FE[:, 0], n + FE[:, 1]
    faces = np.concatenate([np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1), np.stack([ca, bc, c], 1),
                            np.stack([ab, bc, ca], 1)])
    labels = np.tile(problem.face_labels, 4)
    order = np.argsort(np.tile(np.arange(len(F)), 4), kind="stable")  # keep children next to their parent
    return replace(problem, vertices=np.concatenate([V, mid]), faces=faces[order], face_labels=labels[order],
                   fixed=np.concatenate([problem.fixed, new_fixed]),
                   vertex_circle=np.concatenate([problem.vertex_circle, new_circle]),
                   vertex_angle=np.concatenate([problem.vertex_angle, new_angle]),
                   vertex_plane=np.concatenate([problem.vertex_plane, new_plane]))

"""A surface problem: a triangle mesh with pinned circles, sliding planes, fixed facets and a volume.

Everything is plain arrays plus small frozen value objects, so a problem can be built by hand::

    >>> circle = Circle.make(center=(0, 0, 0), normal=(0, 0, 1), radius=1.0, e1=(1, 0, 0))
    >>> circle.point(0.0).round(6).tolist()
    [1.0, 0.0, 0.0]
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from solver.gravity import Gravity
from solver.result import CLOSURE, INNER, OUTER, WETTED


def _orthonormal_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A deterministic in-plane basis ``(e1, e2)`` with ``e1 × e2 = normal``."""
    n = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(helper, n)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


@dataclass(frozen=True)
class Circle:
    """A circle in 3D: ``center + radius (cos θ e1 + sin θ e2)``."""

    center: tuple[float, float, float]
    normal: tuple[float, float, float]
    radius: float
    e1: tuple[float, float, float]
    e2: tuple[float, float, float]

    @classmethod
    def make(cls, center, normal, radius: float, e1=None) -> Circle:
        """A circle with a deterministic in-plane frame (or ``e1`` given, projected into the plane)."""
        n = np.asarray(normal, float)
        n = n / np.linalg.norm(n)
        if e1 is None:
            u, v = _orthonormal_basis(n)
        else:
            u = np.asarray(e1, float) - np.dot(e1, n) * n
            u /= np.linalg.norm(u)
            v = np.cross(n, u)
        return cls(tuple(map(float, center)), tuple(map(float, n)), float(radius), tuple(map(float, u)), tuple(map(float, v)))

    def point(self, theta):
        """Point(s) at angle(s) ``theta`` (radians)."""
        theta = np.asarray(theta, float)
        c, e1, e2 = (np.asarray(a) for a in (self.center, self.e1, self.e2))
        return c + self.radius * (np.cos(theta)[..., None] * e1 + np.sin(theta)[..., None] * e2)

    def scaled(self, factor: float) -> Circle:
        return replace(self, center=tuple(factor * c for c in self.center), radius=self.radius * factor)


@dataclass(frozen=True)
class Plane:
    """A plane ``{x : (x - point)·normal = 0}`` on which vertices may slide (a 90° contact)."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]

    def tangent_basis(self) -> np.ndarray:
        """(2, 3) orthonormal in-plane directions."""
        return np.stack(_orthonormal_basis(np.asarray(self.normal, float)))

    def project(self, x: np.ndarray) -> np.ndarray:
        n = np.asarray(self.normal, float)
        n = n / np.linalg.norm(n)
        return x - np.outer((x - np.asarray(self.point)) @ n, n)

    def scaled(self, factor: float) -> Plane:
        return replace(self, point=tuple(factor * c for c in self.point))


DEFAULT_TENSION = {OUTER: 1.0, INNER: 1.0, WETTED: 0.0, CLOSURE: 0.0}


@dataclass(frozen=True)
class Problem:
    """Minimise the tension-weighted area of ``faces`` at ``volume`` (None: no volume constraint).

    ``vertex_circle[i] >= 0`` pins vertex i exactly on that circle at ``vertex_angle[i]``;
    ``vertex_plane[i] >= 0`` lets it slide on that plane; ``fixed[i]`` holds it still (pinned vertices
    are fixed too). Faces are oriented outward from the body whose volume is constrained.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_labels: np.ndarray
    fixed: np.ndarray
    vertex_circle: np.ndarray
    vertex_angle: np.ndarray
    vertex_plane: np.ndarray
    circles: tuple[Circle, ...] = ()
    planes: tuple[Plane, ...] = ()
    volume: float | None = None
    name: str = "problem"
    gravity: Gravity | None = None
    """A body force on the liquid (:mod:`solver.gravity`): the energy is then area + ``k ∫ h dV``, over the body the
    faces enclose (a closed mesh, or one whose missing parts are fixed; meaningful with a ``volume``)."""

    @property
    def tension(self) -> np.ndarray:
        """Per-face surface tension (1 on free surfaces, 0 on wetted and closure facets)."""
        return np.vectorize(DEFAULT_TENSION.get)(self.face_labels).astype(float)

    def with_vertices(self, vertices: np.ndarray) -> Problem:
        return replace(self, vertices=np.asarray(vertices, float))

    def scaled(self, factor: float) -> Problem:
        """The same problem with every length multiplied by ``factor``."""
        return replace(self, vertices=self.vertices * factor, circles=tuple(c.scaled(factor) for c in self.circles),
                       planes=tuple(p.scaled(factor) for p in self.planes),
                       volume=None if self.volume is None else self.volume * factor ** 3,
                       gravity=None if self.gravity is None else self.gravity.scaled(factor))

    def check(self) -> None:
        """Raise :class:`MeshError` unless the problem is a valid mesh (see :func:`check_mesh`)."""
        check_mesh(self)


CIRCLE_TOLERANCE = 1e-9
"""How far (relative to the mesh's largest coordinate, at least 1) a pinned vertex may lie from its circle by
default. Builders place pinned vertices with ``Circle.point``, so they are off by round-off only; 1e-9 leaves
room for coordinates that went through a file or a transform and still catches a vertex moved by 1e-7."""
PLANE_TOLERANCE = 1e-9
"""How far (relative, as :data:`CIRCLE_TOLERANCE`) a sliding vertex may lie from its plane."""


class MeshError(ValueError):
    """A :class:`Problem` whose mesh or per-vertex arrays are inconsistent; the message says what is wrong."""


def _check_arrays(problem: Problem) -> None:
    n = len(problem.vertices)
    for name in ("fixed", "vertex_circle", "vertex_angle", "vertex_plane"):
        if len(getattr(problem, name)) != n:
            raise MeshError(f"{name}: expected {n} entries (one per vertex), got {len(getattr(problem, name))}")
    if len(problem.face_labels) != len(problem.faces):
        raise MeshError(f"face_labels: expected one per face ({len(problem.faces)}), got {len(problem.face_labels)}")
    F = problem.faces
    if len(F) and not np.all((F >= 0) & (F < n)):
        raise MeshError(f"faces: a vertex index outside 0..{n - 1}")
    if np.any(problem.vertex_circle >= len(problem.circles)):
        raise MeshError(f"vertex_circle: an index beyond the {len(problem.circles)} circles")
    if np.any(problem.vertex_plane >= len(problem.planes)):
        raise MeshError(f"vertex_plane: an index beyond the {len(problem.planes)} planes")


def _check_faces(F: np.ndarray) -> None:
    if not len(F):
        return
    degenerate = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    if degenerate.any():
        raise MeshError(f"face {int(np.flatnonzero(degenerate)[0])} is degenerate (a repeated vertex)")
    if len(np.unique(np.sort(F, axis=1), axis=0)) != len(F):
        raise MeshError("faces: a face is repeated")
    directed = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    # manifold first: three faces on one edge always traverse it twice in one direction as well
    _, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    if counts.max() > 2:
        raise MeshError("faces: a non-manifold edge (more than two faces)")
    if len(np.unique(directed, axis=0)) != len(directed):
        raise MeshError("faces: an edge is traversed twice in one direction (inconsistent orientation)")


def _check_constraints(problem: Problem, circle_tolerance: float) -> None:
    V = problem.vertices
    scale = max(1.0, float(np.abs(V).max())) if len(V) else 1.0
    for c, circle in enumerate(problem.circles):
        ids = np.flatnonzero(problem.vertex_circle == c)
        if not len(ids):
            continue
        off = np.linalg.norm(circle.point(problem.vertex_angle[ids]) - V[ids], axis=1)
        bad = ids[~(off <= circle_tolerance * scale)]
        if len(bad):
            raise MeshError(f"vertex {int(bad[0])} is not on circle {c} (off by {off[ids == bad[0]][0]:.3g})")
        loose = ids[~problem.fixed[ids]]
        if len(loose):
            raise MeshError(f"circle vertex {int(loose[0])} is not fixed (pinned vertices must be)")
    for k, plane in enumerate(problem.planes):
        ids = np.flatnonzero(problem.vertex_plane == k)
        off = np.abs((V[ids] - np.asarray(plane.point)) @ np.asarray(plane.normal, float))
        bad = ids[~(off <= PLANE_TOLERANCE * scale)]
        if len(bad):
            raise MeshError(f"sliding vertex {int(bad[0])} is off plane {k}")


def check_mesh(problem: Problem, circle_tolerance: float = CIRCLE_TOLERANCE) -> None:
    """Raise :class:`MeshError` (a ``ValueError``) naming the first thing wrong with ``problem``: per-vertex
    and per-face arrays of the wrong length, vertex indices out of range, a degenerate or repeated face, an
    edge traversed twice in one direction (inconsistent orientation) or shared by more than two faces, a
    pinned vertex off its circle (by more than ``circle_tolerance`` relative) or not fixed, a sliding vertex
    off its plane. The one validator of the solver (``Problem.check`` calls it; so do the remeshing tests)::

        >>> from solver import shapes
        >>> check_mesh(shapes.catenoid(radius=1.0, height=1.0, edge=0.5))      # valid: returns None
    """
    _check_arrays(problem)
    _check_faces(np.asarray(problem.faces))
    _check_constraints(problem, circle_tolerance)

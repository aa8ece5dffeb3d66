"""A surface problem: a triangle mesh with pinned circles, sliding planes, fixed facets and a volume.

Everything is plain arrays plus small frozen value objects, so a problem can be built by hand::

    >>> circle = Circle.make(center=(0, 0, 0), normal=(0, 0, 1), radius=1.0)
    >>> circle.point(0.0).round(6).tolist()
    [1.0, 0.0, 0.0]
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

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
                       volume=None if self.volume is None else self.volume * factor ** 3)

    def check(self) -> None:
        """Raise ValueError when the arrays disagree or a pinned vertex is off its circle."""
        n = len(self.vertices)
        for name in ("fixed", "vertex_circle", "vertex_angle", "vertex_plane"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name}: expected {n} entries")
        if len(self.face_labels) != len(self.faces):
            raise ValueError("face_labels: expected one per face")
        on = np.flatnonzero(self.vertex_circle >= 0)
        for i in on:
            target = self.circles[self.vertex_circle[i]].point(self.vertex_angle[i])
            if np.linalg.norm(target - self.vertices[i]) > 1e-9 * max(1.0, np.abs(self.vertices).max()):
                raise ValueError(f"vertex {i} is not on circle {self.vertex_circle[i]}")

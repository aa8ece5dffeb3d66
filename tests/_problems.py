"""Small Problems built by hand for the Surface Evolver bridge tests (no dependency on the lead's builders).

All meshes are tube meshes around the z axis between rings of radius R, oriented outward from the body.
"""

from __future__ import annotations

import numpy as np

from solver.problem import Circle, Plane, Problem
from solver.result import CLOSURE, OUTER


def _tube(z0: float, z1: float, radius: float, n_theta: int, n_z: int, profile=None):
    """Vertices ``(n_z + 1) * n_theta`` of a tube (ring i at height z_i), and its outward faces."""
    theta = 2 * np.pi * np.arange(n_theta) / n_theta
    z = np.linspace(z0, z1, n_z + 1)
    r = np.full_like(z, radius) if profile is None else profile(z)
    V = np.array([[ri * np.cos(t), ri * np.sin(t), zi] for zi, ri in zip(z, r, strict=True) for t in theta])
    F = []
    for i in range(n_z):
        for j in range(n_theta):
            a, b = i * n_theta + j, i * n_theta + (j + 1) % n_theta
            c, d = b + n_theta, a + n_theta
            F += [(a, b, c), (a, c, d)]
    return V, np.array(F, int), theta


def _ring(z: float, radius: float) -> Circle:
    # e1 = x axis so that vertex_angle is the polar angle of the tube vertices (e1 x e2 = +z)
    return Circle.make(center=(0, 0, z), normal=(0, 0, 1), radius=radius, e1=(1, 0, 0))


def _problem(V, F, labels, *, rings, circles, theta, n_theta, planes=(), vertex_plane=None, fixed_extra=(), volume=None,
             name="problem"):
    n = len(V)
    vertex_circle = np.full(n, -1)
    vertex_angle = np.zeros(n)
    for ci, first in enumerate(rings):
        idx = first + np.arange(n_theta)
        vertex_circle[idx] = ci
        vertex_angle[idx] = theta
        V[idx] = circles[ci].point(theta)
    fixed = vertex_circle >= 0
    fixed[list(fixed_extra)] = True
    vp = np.full(n, -1) if vertex_plane is None else vertex_plane
    p = Problem(vertices=V, faces=F, face_labels=np.asarray(labels, int), fixed=fixed, vertex_circle=vertex_circle,
                vertex_angle=vertex_angle, vertex_plane=vp, circles=tuple(circles), planes=tuple(planes),
                volume=volume, name=name)
    p.check()
    return p


def catenoid_film(h: float = 1.0, radius: float = 1.0, n_theta: int = 24, n_z: int = 6) -> Problem:
    """Soap film between two coaxial rings (z = ±h/2), started as a cylinder; no volume constraint."""
    V, F, theta = _tube(-h / 2, h / 2, radius, n_theta, n_z)
    circles = [_ring(-h / 2, radius), _ring(h / 2, radius)]
    return _problem(V, F, np.full(len(F), OUTER), rings=[0, n_z * n_theta], circles=circles, theta=theta,
                    n_theta=n_theta, name=f"catenoid h={h}")


def _fan(center_index: int, rim: np.ndarray, up: bool) -> np.ndarray:
    nxt = np.roll(rim, -1)
    return np.array([(center_index, a, b) if up else (center_index, b, a) for a, b in zip(rim, nxt, strict=True)], int)


def liquid_bridge(radius: float = 1.0, length: float = 2.0, rel_volume: float = 1.2, n_theta: int = 24,
                  n_z: int = 8) -> Problem:
    """Liquid bridge pinned on two rings L apart, closed by CLOSURE fans to fixed centre vertices."""
    V, F, theta = _tube(-length / 2, length / 2, radius, n_theta, n_z)
    n = len(V)
    V = np.vstack([V, [[0, 0, -length / 2], [0, 0, length / 2]]])
    bottom, top = np.arange(n_theta), n_z * n_theta + np.arange(n_theta)
    fans = np.vstack([_fan(n, bottom, up=False), _fan(n + 1, top, up=True)])
    labels = np.r_[np.full(len(F), OUTER), np.full(len(fans), CLOSURE)]
    circles = [_ring(-length / 2, radius), _ring(length / 2, radius)]
    return _problem(V, np.vstack([F, fans]), labels, rings=[0, n_z * n_theta], circles=circles, theta=theta,
                    n_theta=n_theta, vertex_plane=np.full(len(V), -1), fixed_extra=(n, n + 1),
                    volume=rel_volume * np.pi * radius**2 * length, name=f"bridge R={radius} L={length}")


def half_bridge(radius: float = 1.0, length: float = 2.0, rel_volume: float = 1.2, n_theta: int = 24,
                n_z: int = 4, fixed_cap_centre: bool = False) -> Problem:
    """The upper half of :func:`liquid_bridge`: pinned on the ring z = L/2, sliding on the mid-plane z = 0
    (a 90° contact, i.e. the symmetry plane), closed there by a CLOSURE cap whose rim moves with the liquid.
    ``fixed_cap_centre``: the cap centre is fixed with no plane of its own (as some builders make it)."""
    V, F, theta = _tube(0.0, length / 2, radius, n_theta, n_z)
    n = len(V)
    V = np.vstack([V, [[0, 0, 0], [0, 0, length / 2]]])
    bottom, top = np.arange(n_theta), n_z * n_theta + np.arange(n_theta)
    fans = np.vstack([_fan(n, bottom, up=False), _fan(n + 1, top, up=True)])
    labels = np.r_[np.full(len(F), OUTER), np.full(len(fans), CLOSURE)]
    vertex_plane = np.full(len(V), -1)
    vertex_plane[bottom] = 0
    if not fixed_cap_centre:
        vertex_plane[n] = 0
    plane = Plane(point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0))
    return _problem(V, np.vstack([F, fans]), labels, rings=[n_z * n_theta], circles=[_ring(length / 2, radius)],
                    theta=theta, n_theta=n_theta, planes=[plane], vertex_plane=vertex_plane,
                    fixed_extra=(n, n + 1) if fixed_cap_centre else (n + 1,),
                    volume=rel_volume * np.pi * radius**2 * length / 2, name=f"half bridge R={radius} L={length}")

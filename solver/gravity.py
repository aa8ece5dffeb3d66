"""A body force on the liquid: the hydrostatic energy of a density mismatch, with exact derivatives.

In units where the interfacial tension γ is 1, a liquid of density ρ in a bath of density ρ_bath under
gravity g has the energy ``A + k ∫ h dV`` with ``k = (ρ - ρ_bath) g / γ`` (1/mm² for mm lengths) and ``h``
the height against gravity. With ``d`` the unit direction of gravity, ``h = -x·d``; the Bond number of a
body of size L is ``Bo = k L²``.

For a closed, outward-oriented mesh the divergence theorem with the field ``½ (x·u)² u`` (``u = -d``, so
its divergence is ``x·u``) turns the volume integral into a sum over faces (a, b, c)::

    ∫ (x·u) dV = Σ_f  (u·N_f) / 24 · (z_a² + z_b² + z_c² + z_a z_b + z_b z_c + z_c z_a),   z = x·u,

with ``N_f = (b - a) × (c - a)`` (twice the area times the unit normal): ``∫_T z² dA`` of a linear ``z`` on
a triangle is ``A/6 (Σ z_i² + Σ z_i z_j)``. The formula is exact for any closed polyhedron. For a mesh
whose missing parts are fixed (pinned on circles) it differs from the true integral by a constant and
has the same derivatives. Pure functions on ``(V, F)`` arrays, as :mod:`solver.geometry`::

    >>> import numpy as np
    >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    >>> round(height_integral(V, F, (0, 0, 1)), 12)      # volume 1/6 times the centroid height 1/4
    0.041666666667
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from solver import geometry as geo

STANDARD_GRAVITY = 9.80665
"""m/s² (the conventional value; the local g differs by < 0.3 %)."""


@dataclass(frozen=True)
class Gravity:
    """A uniform body force on the liquid: ``direction`` is where gravity points (a unit vector, default
    -z), ``k = Δρ g / γ`` in 1/length² (positive: the liquid is denser than the bath and sinks).

        >>> g = Gravity.from_mismatch(density_mismatch_kg_m3=1.0, interfacial_tension_mN_m=10.0)
        >>> round(g.k, 6), round(g.bond_number(80.0), 3)        # 1/mm², at an 80 mm brick
        (0.000981, 6.276)
    """

    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    k: float = 0.0

    def __post_init__(self) -> None:
        d = np.asarray(self.direction, float)
        if d.shape != (3,) or not np.all(np.isfinite(d)) or np.linalg.norm(d) == 0:
            raise ValueError(f"direction: expected a non-zero 3-vector, got {self.direction!r}")
        if not np.isfinite(self.k):
            raise ValueError(f"k: expected a finite number, got {self.k!r}")
        object.__setattr__(self, "direction", tuple(map(float, d / np.linalg.norm(d))))
        object.__setattr__(self, "k", float(self.k))

    @classmethod
    def from_mismatch(cls, density_mismatch_kg_m3: float, interfacial_tension_mN_m: float,
                      direction=(0.0, 0.0, -1.0), g_m_s2: float = STANDARD_GRAVITY) -> Gravity:
        """``k`` in 1/mm² from Δρ (kg/m³) and γ (mN/m): Δρ g / γ = Δρ g / (γ·10⁻³) 1/m² = ... ·10⁻⁶ 1/mm²."""
        if not interfacial_tension_mN_m > 0:
            raise ValueError(f"interfacial_tension_mN_m: must be > 0, got {interfacial_tension_mN_m!r}")
        k_per_m2 = density_mismatch_kg_m3 * g_m_s2 / (interfacial_tension_mN_m * 1e-3)
        return cls(direction=tuple(direction), k=k_per_m2 * 1e-6)

    @property
    def up(self) -> np.ndarray:
        """The unit direction against gravity (``-direction``)."""
        return -np.asarray(self.direction, float)

    def bond_number(self, length: float) -> float:
        """``Bo = k L²`` (signed like ``k``)."""
        return self.k * length**2

    def scaled(self, factor: float) -> Gravity:
        """The same physics with every length multiplied by ``factor`` (``k`` has units 1/length²)."""
        return Gravity(direction=self.direction, k=self.k / factor**2)


def _heights(V: np.ndarray, F: np.ndarray, up) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corner heights z (m, 3), the factor ``S = Σ z_i² + Σ z_i z_j`` (m,) and ``P = u·N`` (m,)."""
    u = np.asarray(up, float)
    z = V[F] @ u
    S = (z * z).sum(axis=1) + z[:, 0] * z[:, 1] + z[:, 1] * z[:, 2] + z[:, 2] * z[:, 0]
    P = geo.face_vectors(V, F) @ u
    return z, S, P


def height_integral(V: np.ndarray, F: np.ndarray, up) -> float:
    """``∫ (x·up) dV`` over the body a closed outward mesh encloses (see the module docstring)."""
    _, S, P = _heights(V, F, up)
    return float(P @ S / 24.0)


def _corner_terms(V: np.ndarray, F: np.ndarray, up) -> tuple[np.ndarray, ...]:
    """``p_i = ∂P/∂x_i = u × (x_{i+2} - x_{i+1})`` and ``s_i = ∂S/∂x_i = (z_i + Σz) u``, each (m, 3, 3)."""
    u = np.asarray(up, float)
    x = V[F]
    z, S, P = _heights(V, F, u)
    opposite = np.stack([x[:, 2] - x[:, 1], x[:, 0] - x[:, 2], x[:, 1] - x[:, 0]], axis=1)
    p = geo.cross(np.broadcast_to(u, opposite.shape), opposite)
    s = (z + z.sum(axis=1, keepdims=True))[:, :, None] * u
    return z, S, P, p, s


def height_gradient(V: np.ndarray, F: np.ndarray, up) -> np.ndarray:
    """∂/∂V of :func:`height_integral`, (n, 3): corner i of a face gets ``(S p_i + P s_i) / 24``."""
    _, S, P, p, s = _corner_terms(V, F, up)
    per_face = (S[:, None, None] * p + P[:, None, None] * s) / 24.0
    return geo._scatter(F, per_face, len(V))


def _height_blocks(V: np.ndarray, F: np.ndarray, up) -> np.ndarray:
    """Per-face Hessian blocks (m, 3, 3, 3, 3) [i, j, row, col] of :func:`height_integral`:
    ``(p_i s_jᵀ + s_i p_jᵀ + S ∂p_i/∂x_j + P (1 + δ_ij) u uᵀ) / 24`` with ``∂p_i/∂x_{i+2} = [u]×``,
    ``∂p_i/∂x_{i+1} = -[u]×``."""
    u = np.asarray(up, float)
    _, S, P, p, s = _corner_terms(V, F, u)
    blocks = np.einsum("mia,mjb->mijab", p, s)
    blocks += np.einsum("mia,mjb->mijab", s, p)
    ux = geo._cross_matrices(u)
    for i in range(3):
        blocks[:, i, (i + 2) % 3] += S[:, None, None] * ux
        blocks[:, i, (i + 1) % 3] -= S[:, None, None] * ux
    uu = np.outer(u, u)
    for i in range(3):
        for j in range(3):
            blocks[:, i, j] += (2.0 if i == j else 1.0) * P[:, None, None] * uu
    return blocks / 24.0


def height_hessian(V: np.ndarray, F: np.ndarray, up) -> sp.csr_matrix:
    """Exact Hessian of :func:`height_integral`, sparse (3n, 3n) in the layout of :func:`solver.geometry.area_hessian`."""
    return geo._assemble(F, _height_blocks(V, F, up), len(V))


def energy(V: np.ndarray, F: np.ndarray, gravity: Gravity | None) -> float:
    """The hydrostatic energy ``k ∫ h dV`` (0 without gravity)::

        >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
        >>> F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
        >>> round(energy(V, F, Gravity(k=24.0)), 12)
        1.0
    """
    if gravity is None or gravity.k == 0:
        return 0.0
    return gravity.k * height_integral(V, F, gravity.up)


def energy_gradient(V: np.ndarray, F: np.ndarray, gravity: Gravity | None) -> np.ndarray:
    """∂E/∂V (n, 3) of :func:`energy` (zeros without gravity)."""
    if gravity is None or gravity.k == 0:
        return np.zeros_like(V, dtype=float)
    return gravity.k * height_gradient(V, F, gravity.up)


def energy_hessian(V: np.ndarray, F: np.ndarray, gravity: Gravity | None) -> sp.csr_matrix:
    """∂²E/∂V² sparse (3n, 3n) of :func:`energy` (an empty matrix without gravity)."""
    if gravity is None or gravity.k == 0:
        return sp.csr_matrix((3 * len(V), 3 * len(V)))
    return gravity.k * height_hessian(V, F, gravity.up)


def directional_hessian(V: np.ndarray, F: np.ndarray, directions: np.ndarray, gravity: Gravity | None) -> np.ndarray:
    """Per-face blocks ``d_iᵀ (∂²E)_ij d_j`` (m, 3, 3) for one motion direction per vertex, to add to
    :func:`solver.geometry.directional_hessian` (zeros without gravity)::

        >>> V = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
        >>> F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
        >>> directional_hessian(V, F, np.zeros((4, 3)), Gravity(k=1.0)).shape
        (4, 3, 3)
    """
    if gravity is None or gravity.k == 0:
        return np.zeros((len(F), 3, 3))
    u = gravity.up
    d = directions[F]  # (m, 3, 3)
    _, S, P, p, s = _corner_terms(V, F, u)
    dp = np.einsum("mik,mik->mi", d, p)
    ds = np.einsum("mik,mik->mi", d, s)
    du = d @ u
    # the contraction of the blocks of _height_blocks, without forming them (the Newton step's hot path)
    blocks = dp[:, :, None] * ds[:, None, :] + ds[:, :, None] * dp[:, None, :]
    blocks += P[:, None, None] * (du[:, :, None] * du[:, None, :] + np.einsum("mi,ij->mij", du * du, np.eye(3)))
    u_cross_d = geo.cross(np.broadcast_to(u, d.shape), d)  # u × d_j
    couple = np.einsum("mik,mjk->mij", d, u_cross_d)  # d_i · (u × d_j) = d_iᵀ [u]× d_j
    for i in range(3):
        blocks[:, i, (i + 2) % 3] += S * couple[:, i, (i + 2) % 3]
        blocks[:, i, (i + 1) % 3] -= S * couple[:, i, (i + 1) % 3]
    return gravity.k * blocks / 24.0


def vertex_pressure(V: np.ndarray, multiplier: float, gravity: Gravity | None) -> np.ndarray:
    """The pressure jump ``2H = λ + k (x·d)`` that an equilibrium has at each vertex (n,): ``λ`` (the volume
    multiplier) is its value at the origin; without gravity it is ``λ`` everywhere."""
    if gravity is None:
        return np.full(len(V), float(multiplier))
    return multiplier + gravity.k * (V @ np.asarray(gravity.direction, float))

"""Linear response of an equilibrium surface to its parameters: how far the surface moves, along its normal,
per unit density mismatch, volume error, or ring displacement / radius error.

At an equilibrium ``r(q, λ; p) = Bᵀ(∇E - λ∇V) = 0``, ``Vol = V₀`` (``E`` = area + gravity, ``q`` the normal
displacements of the movable vertices, as in :mod:`solver.newton`) a parameter change ``δp`` moves the
surface by ``δq`` and the multiplier by ``δλ`` with one sparse solve of the constrained Newton system::

    [K    -g] [δq]     [ ∂r/∂p ]                 K = Bᵀ(∇²E - λ∇²V)B,  g = Bᵀ∇V
    [-gᵀ   0] [δλ] = - [-∂Vol/∂p + ∂V₀/∂p]

* density mismatch (``k``): ``∂r/∂k = Bᵀ ∇(∫ h dV)``;
* volume: ``∂V₀/∂p = 1``;
* a motion ``ẋ`` of the fixed vertices (a ring moved or resized; wetted and closure facets follow it by
  harmonic interpolation): ``∂r/∂p = Bᵀ(∇²E - λ∇²V) ẋ``, ``∂Vol/∂p = ∇V·ẋ``.

``δq`` is the deviation field: the normal distance from the nominal surface (positive out of the liquid)
per unit parameter, exact to first order; tests/test_solver_sensitivity.py checks it against re-solves::

    >>> from solver import shapes, solve
    >>> res = solve(shapes.liquid_bridge(radius=1.0, length=2.0, volume=7.539822, edge=0.3), levels=1)
    >>> r = volume_response(res_problem(shapes.liquid_bridge(radius=1.0, length=2.0, volume=7.539822, edge=0.3), res))
    >>> r.converged, round(float(r.normal.max()), 2)       # mm per mm³ at the widest section
    (True, 0.11)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from solver import geometry as geo
from solver import gravity as body
from solver.newton import dof_basis, motion_directions
from solver.problem import Problem

RESIDUAL_RTOL = 1e-8
"""A response counts as solved when the KKT residual is below this relative to its right-hand side (a direct
sparse solve reaches ~1e-12; more means the constrained Hessian is singular: the equilibrium is at a fold)."""


@dataclass(frozen=True)
class Response:
    """The first-order change per unit ``parameter``: ``normal`` (n,) the normal displacement of every vertex
    (0 on fixed ones), ``boundary`` (n, 3) the prescribed motion of the fixed vertices, ``multiplier`` the
    change of λ (2H at the origin)."""

    parameter: str
    unit: str
    normal: np.ndarray
    boundary: np.ndarray
    multiplier: float
    converged: bool
    reason: str

    @property
    def max_abs(self) -> float:
        """The largest normal deviation per unit parameter (mm per ``unit``)."""
        return float(np.abs(self.normal).max()) if len(self.normal) else 0.0


ON_CIRCLE_RTOL = 1e-7
"""A vertex of a solved mesh lies on a circle when it is this close (relative to the circle's radius): pinned
vertices are on their circle to round-off (refinement puts midpoints on it); free ones are an edge's sag away."""


def res_problem(problem: Problem, result) -> Problem:
    """``problem`` at a solve result's final mesh: a solve refines and may remesh, so the per-vertex arrays are
    rebuilt from the geometry (a vertex on a circle is pinned there; the vertices of tension-0 facets are
    fixed, as in the starting problem). Problems with sliding planes are not supported::

        res_problem(p, solve(p))
    """
    if problem.planes:
        raise ValueError("problem: sliding planes are not supported by the sensitivity analysis")
    zero = problem.faces[problem.tension == 0]
    if len(zero) and not problem.fixed[zero].all():
        raise ValueError("problem: a tension-0 facet with a movable vertex is not supported")
    V, F, labels = np.array(result.vertices, float), np.asarray(result.faces), np.asarray(result.face_labels)
    circle = np.full(len(V), -1)
    angle = np.zeros(len(V))
    for index, c in enumerate(problem.circles):
        if not np.any(problem.vertex_circle == index):  # a construction circle: nothing is pinned on it
            continue
        rel = V - np.asarray(c.center)
        u, v = rel @ np.asarray(c.e1), rel @ np.asarray(c.e2)
        theta = np.arctan2(v, u)
        on = np.linalg.norm(c.point(theta) - V, axis=1) <= ON_CIRCLE_RTOL * c.radius
        circle[on], angle[on] = index, theta[on]
    fixed = circle >= 0
    tension = replace(problem, face_labels=labels).tension if len(labels) else np.zeros(0)
    fixed[np.unique(F[tension == 0])] = True
    for index in np.flatnonzero(circle >= 0):  # exactly on the circle (check_mesh's tolerance is 1e-9)
        V[index] = problem.circles[circle[index]].point(angle[index])
    out = replace(problem, vertices=V, faces=F, face_labels=labels, fixed=fixed, vertex_circle=circle,
                  vertex_angle=angle, vertex_plane=np.full(len(V), -1))
    out.check()
    return out


def _multiplier(problem: Problem, Bt: sp.csr_matrix) -> float:
    """The least-squares volume multiplier at the current vertices (as :mod:`solver.newton` computes it)."""
    V, F = problem.vertices, problem.faces
    gE = geo.area_gradient(V, F, problem.tension) + body.energy_gradient(V, F, problem.gravity)
    gV = Bt @ geo.volume_gradient(V, F).ravel()
    return float(gV @ (Bt @ gE.ravel()) / (gV @ gV)) if problem.volume is not None else 0.0


class Linearisation:
    """The constrained Newton system of an equilibrium, factorised once; :meth:`response` solves it for one
    parameter's right-hand side (many parameters cost one factorisation)::

        lin = Linearisation(problem)
        responses = [lin.response("volume", "mm³", volume_rate=1.0), ...]
    """

    def __init__(self, problem: Problem):
        V, F = problem.vertices, problem.faces
        self.problem = problem
        directions = motion_directions(problem, V)
        B, self.movable = dof_basis(problem, V, directions)
        self.Bt = B.T.tocsr()
        self.lam = _multiplier(problem, self.Bt)
        self.constrained = problem.volume is not None
        blocks = geo.directional_hessian(V, F, directions, problem.tension, self.lam if self.constrained else 0.0)
        blocks = blocks + body.directional_hessian(V, F, directions, problem.gravity)
        K = geo.PairPattern(F, self.movable, len(V)).matrix(blocks)
        self.g = self.Bt @ geo.volume_gradient(V, F).ravel()
        if self.constrained:
            self.system = sp.bmat([[K, -self.g[:, None]], [-self.g[None, :], None]], format="csc")
        else:
            self.system = K.tocsc()
        # K alone, symmetric ordering (as solver.newton): the constraint by its Schur complement in solve()
        self.lu = spla.splu(K.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        self.Kg = self.lu.solve(self.g) if self.constrained else None
        self.normals = _unit_normals(problem)
        self._hessian: sp.csr_matrix | None = None
        self._harmonic = None

    def full_hessian(self) -> sp.csr_matrix:
        """``∇²E - λ∇²V`` on all coordinates (3n, 3n), built on first use (boundary motions need it)."""
        if self._hessian is None:
            V, F, p = self.problem.vertices, self.problem.faces, self.problem
            H = geo.area_hessian(V, F, p.tension) + body.energy_hessian(V, F, p.gravity)
            self._hessian = (H - self.lam * geo.volume_hessian(V, F)) if self.constrained else H
        return self._hessian

    def _solve(self, rhs: np.ndarray) -> np.ndarray:
        """The bordered system by block elimination: ``x = K⁻¹(a + g μ)``, ``μ = -(b + gᵀK⁻¹a) / (gᵀK⁻¹g)``."""
        if not self.constrained:
            return self.lu.solve(rhs)
        a, b = rhs[:-1], rhs[-1]
        Ka = self.lu.solve(a)
        mu = -(b + self.g @ Ka) / (self.g @ self.Kg)
        return np.concatenate([Ka + self.Kg * mu, [mu]])

    def harmonic(self):
        """The interpolation of :func:`circle_motion`, factorised on first use."""
        if self._harmonic is None:
            self._harmonic = _harmonic(self.problem)
        return self._harmonic

    def response(self, parameter: str, unit: str, *, force: np.ndarray | None = None,
                 boundary: np.ndarray | None = None, volume_rate: float = 0.0) -> Response:
        """One parameter (see :func:`linear_response`)."""
        V, F = self.problem.vertices, self.problem.faces
        rhs_r = np.zeros(len(self.movable)) if force is None else -(self.Bt @ np.asarray(force, float).ravel())
        rhs_c = volume_rate
        motion = np.zeros_like(V) if boundary is None else np.asarray(boundary, float)
        if boundary is not None:
            rhs_r -= self.Bt @ (self.full_hessian() @ motion.ravel())
            rhs_c -= float(np.einsum("ij,ij->", geo.volume_gradient(V, F), motion))
        rhs = np.concatenate([rhs_r, [-rhs_c]]) if self.constrained else rhs_r
        solution = self._solve(rhs)
        residual = float(np.linalg.norm(self.system @ solution - rhs))
        scale = max(float(np.linalg.norm(rhs)), 1e-300)
        ok = bool(np.all(np.isfinite(solution)) and residual <= RESIDUAL_RTOL * scale)
        normal = np.zeros(len(V))
        normal[self.movable] = solution[: len(self.movable)]
        normal += np.einsum("ij,ij->i", motion, self.normals)  # fixed vertices move with the boundary
        return Response(parameter=parameter, unit=unit, normal=normal, boundary=motion,
                        multiplier=float(solution[-1]) if self.constrained else 0.0, converged=ok,
                        reason="solved" if ok else f"KKT residual {residual / scale:.2g} (relative): singular at a fold")


def linear_response(problem: Problem, *, parameter: str, unit: str, force: np.ndarray | None = None,
                    boundary: np.ndarray | None = None, volume_rate: float = 0.0) -> Response:
    """Solve the constrained Newton system at ``problem.vertices`` (an equilibrium) for one parameter:
    ``force`` (n, 3) is ∂(∇E)/∂p, ``boundary`` (n, 3) the motion of the fixed vertices per unit p (zero on the
    others), ``volume_rate`` ∂V₀/∂p. See the module docstring; :func:`density_response`,
    :func:`volume_response` and :func:`boundary_response` build the right-hand sides (use
    :class:`Linearisation` for several parameters of one equilibrium)."""
    return Linearisation(problem).response(parameter, unit, force=force, boundary=boundary, volume_rate=volume_rate)


def _unit_normals(problem: Problem) -> np.ndarray:
    """Area-weighted unit vertex normals of the free (tension > 0) faces (zero where no free face meets)."""
    V, F = problem.vertices, problem.faces[problem.tension > 0]
    N = geo._scatter(F, np.repeat(geo.face_vectors(V, F)[:, None, :], 3, axis=1), len(V))
    length = np.linalg.norm(N, axis=1)
    return N / np.where(length > 0, length, 1.0)[:, None]


def _linearised(problem: Problem | Linearisation) -> Linearisation:
    return problem if isinstance(problem, Linearisation) else Linearisation(problem)


def density_response(problem: Problem | Linearisation, direction=(0.0, 0.0, -1.0)) -> Response:
    """Per unit ``k = Δρ g / γ`` (1/mm²) of a gravity along ``direction``, about ``problem.gravity`` (usually none)."""
    lin = _linearised(problem)
    up = -np.asarray(body.Gravity(direction=tuple(direction)).direction)
    force = body.height_gradient(lin.problem.vertices, lin.problem.faces, up)
    return lin.response("density mismatch k", "1/mm²", force=force)


def volume_response(problem: Problem | Linearisation) -> Response:
    """Per mm³ of liquid volume."""
    return _linearised(problem).response("volume", "mm³", volume_rate=1.0)


def circle_motion(problem: Problem | Linearisation, circle: int, *, translation=(0.0, 0.0, 0.0),
                  dilation: float = 0.0) -> np.ndarray:
    """The motion (n, 3) of the fixed vertices when circle ``circle`` moves by ``translation`` and its radius
    grows by ``dilation`` (per unit parameter): its pinned vertices move exactly, the other fixed vertices
    (wetted annuli, closure discs) by harmonic interpolation over the edges between fixed vertices, so a ring
    and its annulus move together and an annulus stretches between its two circles."""
    lin = problem if isinstance(problem, Linearisation) else None
    problem = lin.problem if lin is not None else problem
    V = problem.vertices
    c = problem.circles[circle]
    on = problem.vertex_circle == circle
    motion = np.zeros_like(V)
    motion[on] = np.asarray(translation, float) + dilation * (V[on] - np.asarray(c.center)) / c.radius
    inner, known, lu, L_ik = (lin.harmonic() if lin is not None else _harmonic(problem))
    if len(inner):
        motion[inner] = lu.solve(-(L_ik @ motion[known]))
    return motion


def _harmonic(problem: Problem):
    """(interpolated fixed vertices, pinned vertices, LU of their Laplacian block, coupling block): the graph
    Laplacian of the edges between fixed vertices, pinned vertices as Dirichlet values."""
    pinned = problem.vertex_circle >= 0
    inner = np.flatnonzero(problem.fixed & ~pinned)
    known = np.flatnonzero(pinned)
    if not len(inner):
        return inner, known, None, None
    E = geo.edges_unique(problem.faces)
    E = E[problem.fixed[E[:, 0]] & problem.fixed[E[:, 1]]]
    n = len(problem.vertices)
    A = sp.csr_matrix((np.ones(2 * len(E)), (np.concatenate([E[:, 0], E[:, 1]]), np.concatenate([E[:, 1], E[:, 0]]))),
                      shape=(n, n))
    degree = np.asarray(A.sum(axis=1)).ravel()
    L = (sp.diags(degree) - A).tocsr()
    # a fixed vertex without a path to a pinned one stays put (the tiny diagonal keeps the block regular)
    L_ii = L[inner][:, inner] + sp.identity(len(inner)) * HARMONIC_REGULARISATION * max(float(degree.max()), 1.0)
    return inner, known, spla.splu(L_ii.tocsc()), L[inner][:, known]


HARMONIC_REGULARISATION = 1e-12
"""Relative diagonal added to the interpolation Laplacian: negligible against its O(1) entries (the motion is off
by 1e-12 relative), it makes the block regular when some fixed vertices are not connected to any circle."""


def boundary_response(problem: Problem | Linearisation, motion: np.ndarray, parameter: str) -> Response:
    """Per mm of a boundary motion from :func:`circle_motion` (or any (n, 3) motion of the fixed vertices)."""
    lin = _linearised(problem)
    moving = np.linalg.norm(motion, axis=1) > 0
    if np.any(moving & ~lin.problem.fixed):
        raise ValueError("motion: only fixed vertices may move (the solver decides where the free ones go)")
    return lin.response(parameter, "mm", boundary=motion)


@dataclass(frozen=True)
class Envelope:
    """The worst-case deviation per vertex, ``Σ_p |δq_p| · tolerance_p`` (mm), and its maximum."""

    deviation: np.ndarray
    max_abs: float
    contributions: tuple[tuple[str, float], ...]
    """(parameter, the largest deviation it alone causes at its tolerance), in the order given."""
    converged: bool


def envelope(responses: Sequence[Response], tolerances: Sequence[float]) -> Envelope:
    """Linear worst case of independent parameter errors within ± ``tolerances`` (same order as ``responses``)::

        envelope([volume_response(p), density_response(p)], [1000.0, k_tolerance])
    """
    if len(responses) != len(tolerances):
        raise ValueError("tolerances: one per response")
    deviation = np.zeros(0)
    for r, t in zip(responses, tolerances):
        deviation = np.abs(r.normal) * abs(t) + (deviation if len(deviation) else 0.0)
    contributions = tuple((r.parameter, r.max_abs * abs(t)) for r, t in zip(responses, tolerances))
    return Envelope(deviation=deviation, max_abs=float(deviation.max()) if len(deviation) else 0.0,
                    contributions=contributions, converged=all(r.converged for r in responses))

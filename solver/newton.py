"""Constrained Newton iteration for one mesh: minimise area at fixed volume.

The unknowns are the movable coordinates ``q`` (3 per free vertex, 2 per vertex sliding on a plane),
``x = x₀ + B q``. Each step solves the damped KKT system

    [K + μD   -G] [dq]   [-(∇A - λ∇V)]
    [-Gᵀ       0] [dλ] = [  V - V₀     ]

with ``K = Bᵀ(∇²A - λ∇²V)B`` (exact Hessians), ``G = Bᵀ∇V`` and ``D`` the vertex areas. ``μ`` follows a
Levenberg–Marquardt rule: large μ is an implicit gradient flow (robust far from the answer), ``μ → 0``
is Newton's method (quadratic convergence near it). After every step the volume is restored exactly
along ∇V, so accepted steps never increase the area at the target volume.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from solver import geometry as geo
from solver import gravity as body
from solver.problem import Problem
from solver.remesh import equiangulate

try:  # optional: an LDLᵀ factorisation that refactorises a fixed sparsity pattern (see _Factoriser)
    import qdldl
except ImportError:  # pragma: no cover - SuperLU does the same, slower
    qdldl = None


class Interrupted(Exception):
    """Raised through a solve when the caller's ``should_stop`` says so."""


@dataclass(frozen=True)
class LevelResult:
    """What one mesh level reached."""

    vertices: np.ndarray
    faces: np.ndarray
    multiplier: float
    iterations: int
    converged: bool
    reason: str
    history: tuple[dict, ...]
    seconds: float


def motion_directions(problem: Problem, V: np.ndarray) -> np.ndarray:
    """Unit direction in which each vertex may move (n, 3): the volume-gradient normal, projected into
    its plane for a sliding vertex; zero for fixed vertices."""
    gV = geo.volume_gradient(V, problem.faces)
    for index, plane in enumerate(problem.planes):
        on = problem.vertex_plane == index
        normal = np.asarray(plane.normal, float)
        gV[on] -= np.outer(gV[on] @ normal, normal)
    length = np.linalg.norm(gV, axis=1)
    directions = gV / np.where(length > 0, length, 1.0)[:, None]
    directions[problem.fixed | (length == 0)] = 0.0
    return directions


def dof_basis(problem: Problem, V: np.ndarray, directions: np.ndarray | None = None) -> tuple[sp.csr_matrix, np.ndarray]:
    """``B`` (3n × k): one column per movable vertex, its unit normal motion; and the movable vertex ids."""
    if directions is None:
        directions = motion_directions(problem, V)
    movable = np.flatnonzero(np.linalg.norm(directions, axis=1) > 0)
    rows = (3 * movable[:, None] + np.arange(3)[None]).ravel()
    cols = np.repeat(np.arange(len(movable)), 3)
    B = sp.csr_matrix((directions[movable].ravel(), (rows, cols)), shape=(3 * len(V), len(movable)))
    return B, movable


def vertex_adjacency(F: np.ndarray, n: int) -> sp.csr_matrix:
    """Symmetric 0/1 vertex adjacency (n, n) of a face list."""
    E = geo.edges_unique(F)
    return sp.csr_matrix((np.ones(2 * len(E)), (np.concatenate([E[:, 0], E[:, 1]]), np.concatenate([E[:, 1], E[:, 0]]))),
                         shape=(n, n))


def tangential_smoothing(problem: Problem, V: np.ndarray, strength: float = 0.5,
                         adjacency: sp.csr_matrix | None = None) -> np.ndarray:
    """Move free vertices toward the centroid of their neighbours within the tangent plane (Evolver's
    vertex averaging), and sliding boundary vertices along their boundary; keeps triangles well shaped
    without changing the surface to first order. ``adjacency`` (from :func:`vertex_adjacency`) may be
    passed in when the connectivity has not changed since the last call."""
    F = problem.faces
    if adjacency is None:
        adjacency = vertex_adjacency(F, len(V))
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    centroid = (adjacency @ V) / np.maximum(degree, 1)[:, None]
    directions = motion_directions(problem, V)
    shift = centroid - V
    free = ~problem.fixed & (problem.vertex_plane < 0)
    shift[free] -= np.einsum("ij,ij->i", shift[free], directions[free])[:, None] * directions[free]
    # a sliding vertex moves along its boundary curve only: toward the midpoint of its two sliding neighbours
    sliding = np.flatnonzero(~problem.fixed & (problem.vertex_plane >= 0))
    if len(sliding):
        same_plane = adjacency[sliding].tocoo()
        ok = problem.vertex_plane[same_plane.col] == problem.vertex_plane[sliding[same_plane.row]]
        rows, cols = same_plane.row[ok], same_plane.col[ok]
        sums = np.zeros((len(sliding), 3))
        counts = np.zeros(len(sliding))
        np.add.at(sums, rows, V[cols])
        np.add.at(counts, rows, 1)
        target = sums / np.maximum(counts, 1)[:, None]
        s_shift = target - V[sliding]
        normal_in_plane = directions[sliding]
        s_shift -= np.einsum("ij,ij->i", s_shift, normal_in_plane)[:, None] * normal_in_plane
        for index, plane in enumerate(problem.planes):
            on = problem.vertex_plane[sliding] == index
            pn = np.asarray(plane.normal, float)
            s_shift[on] -= np.outer(s_shift[on] @ pn, pn)
        s_shift[counts != 2] = 0.0
        shift[sliding] = s_shift
    shift[problem.fixed] = 0.0
    return V + strength * shift


def vertex_mean_curvature(problem: Problem, V: np.ndarray) -> np.ndarray:
    """Per-vertex ``H_i = ½ (∇ᵢA·∇ᵢV)/|∇ᵢV|²`` on movable vertices (NaN elsewhere).

    At a discrete equilibrium ``∇ᵢA = λ∇ᵢV`` for every movable vertex, so every ``H_i`` equals ``λ/2``;
    their spread measures how far the mesh is from equilibrium.
    """
    directions = motion_directions(problem, V)
    gA = np.einsum("ij,ij->i", geo.area_gradient(V, problem.faces, problem.tension), directions)
    gV = np.einsum("ij,ij->i", geo.volume_gradient(V, problem.faces), directions)
    H = np.full(len(V), np.nan)
    ok = np.abs(gV) > 0
    H[ok] = 0.5 * gA[ok] / gV[ok]
    return H


VOLUME_RESTORE_RTOL = 1e-15
"""Volume restoration stops when the volume error is below this (relative): a few ulps, i.e. exact."""
VOLUME_SECANT_STEPS = 8
"""Secant steps of volume restoration at most: the volume along a line is a cubic, so round-off is reached
in two or three; the bound only guards against a flat (degenerate) direction."""
STABILITY_MAX_VERTICES = 3000
""":func:`stability_dense` solves a dense eigenproblem: above this many movable vertices it returns None (unknown)
instead of spending O(n³) time and O(n²) memory (:func:`stability` itself has no such limit)."""
STABILITY_FACTOR_OPTIONS = dict(permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
"""SuperLU options of :func:`stability`: a symmetric ordering and diagonal pivots only, so that ``U``'s diagonal
is the ``D`` of ``PᵀTP = LDLᵀ`` and its signs are ``T``'s inertia (the same options as the Newton steps)."""
STABILITY_EIGEN_TOLERANCE = 1e-6
"""The smallest eigenvalue of the constrained Hessian counts as non-negative down to ``-this × n / area``
(round-off of n eigenvalues of a matrix of area scale)."""


def _restore_volume(V: np.ndarray, F: np.ndarray, target: float, direction: np.ndarray,
                    gradient: np.ndarray | None = None) -> np.ndarray:
    """Move along ``direction`` (n, 3) until the volume is ``target``: one Newton step on the slope from
    ``gradient`` (∂Vol/∂V at ``V``, computed when not given), then secant steps on volumes alone (the
    volume along a line is a cubic, so a few cheap evaluations reach round-off)."""
    if gradient is None:
        gradient = geo.volume_gradient(V, F)
    slope = float(np.einsum("ij,ij->", gradient, direction))
    s_prev, error_prev = 0.0, geo.volume(V, F) - target
    if slope == 0 or abs(error_prev) <= VOLUME_RESTORE_RTOL * abs(target):
        return V
    s = -error_prev / slope
    for _ in range(VOLUME_SECANT_STEPS):
        error = geo.volume(V + s * direction, F) - target
        if abs(error) <= VOLUME_RESTORE_RTOL * abs(target) or error == error_prev:
            break
        s, s_prev, error_prev = s - error * (s - s_prev) / (error - error_prev), s, error
    return V + s * direction


SMOOTHING_ITERATIONS = 30
"""Iterations per level that may average and flip the mesh; after them it is frozen tangentially so that
Newton's method converges quadratically (averaging converges only linearly)."""
REMESH_REASON = "remesh requested (mesh quality)"
"""The reason of a level that ``remesh_check`` stopped."""
VOLUME_STEP = 0.1
"""Largest relative volume change per iteration while a level walks to its target volume."""
INITIAL_DAMPING = 1.0
"""μ at the start of a level, in units of 1 / scale² (``scale`` = √area): the damping ``μD`` is then of the
order of the area Hessian, so the first steps are gradient-flow-like (robust far from equilibrium); the
Levenberg–Marquardt rule lowers it by :data:`DAMPING_DECREASE` per accepted step."""
DAMPING_FLOOR = 1e-12
"""μ never drops below this (in units of 1 / scale², i.e. 10⁻¹² of :data:`INITIAL_DAMPING`): keeps ``K + μD``
regular where ``K`` is (nearly) singular, while being negligible against ``K`` otherwise (a Newton step)."""
DAMPING_DECREASE = 0.2
"""μ is multiplied by this after an accepted step: five accepted steps take μ down a factor 3125, so a level
reaches the Newton regime (quadratic convergence) within a handful of steps once it is near equilibrium."""
DAMPING_INCREASE = 8.0
"""μ is multiplied by this after a refused step (area up, triangles crushed or folded): larger than
1 / :data:`DAMPING_DECREASE` so that accept/refuse cycles do not oscillate at one μ."""
SINGULAR_DAMPING_INCREASE = 10.0
"""μ is multiplied by this when ``K + μD`` cannot be factorised or the step is not finite."""
MAX_DAMPING_ATTEMPTS = 14
"""Factorisations per iteration before the level gives up on finding a step: 14 refusals raise μ by up to
8¹⁴ ≈ 4·10¹², from the Newton regime to a gradient step far shorter than any edge; no step found then means
the area is at round-off (or at a saddle) for this mesh."""
AREA_ROUNDOFF = 1e-13
"""A trial step is accepted when its area exceeds the current one by at most this relative amount: about
500 ulps of an area sum, so that steps at round-off (near convergence) are not refused as increases."""
TRUST_ANGLE_FRACTION = 0.5
"""A step must keep at least this fraction of the current smallest free-triangle angle (a trust region on
triangle shape: a Newton step that crushes triangles is refused, μ grows, the step shrinks)..."""
TRUST_ANGLE_CAP_DEG = 20.0
"""... where the current angle counts as at most this: a mesh whose worst angle is 50° may drop to 10° in one
step (not only to 25°); the rule guards thin triangles, not good ones."""
RESMOOTH_ANGLE_DEG = 10.0
"""When an accepted step leaves a free-triangle angle below this (degrees), vertex averaging resumes for
what remains of the level's :data:`SMOOTHING_ITERATIONS` (the mesh is rescued before it degenerates)."""
NO_FACES_ANGLE_DEG = 90.0
"""The "smallest angle" of a mesh without free faces: never triggers the angle rules."""
STALL_REASON = "converged (no step lowers the area further; residual within the force tolerance)"
"""The reason of a level whose Newton step stalled (:data:`MAX_DAMPING_ATTEMPTS` refusals) after it met the
force tolerance and reached its target volume: only the averaging had not yet stopped, and a mesh on which no
step lowers the area is where averaging would leave it. (The former rule accepted a residual up to 100× the
tolerance, and a volume walk not yet at its target, as converged: issue 19.)"""
STALLED_REASON = "no step reduces the area (stalled at a saddle or at round-off)"
"""The reason of a level whose Newton step stalled with forces above that rule's bound."""


def _no_fold(before: np.ndarray, after: np.ndarray, faces: np.ndarray, max_turn_cos: float = 0.5) -> bool:
    """True when no face normal turns by more than 60° in one step (a step that folds the mesh is refused)."""
    if len(faces) == 0:
        return True
    n0 = geo.face_vectors(before, faces)
    n1 = geo.face_vectors(after, faces)
    cos = np.einsum("ij,ij->i", n0, n1) / np.maximum(np.linalg.norm(n0, axis=1) * np.linalg.norm(n1, axis=1), 1e-300)
    return bool(np.all(cos > max_turn_cos))


SUPERLU_OPTIONS = dict(permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
"""SuperLU options of a Newton step without qdldl: a symmetric ordering and diagonal pivots (``K + μD`` is
symmetric; an off-diagonal pivot would only hide a (near-)singular system that more damping fixes)."""


class _Factoriser:
    """Factorises ``K + μD`` for the damped steps of one level: with :mod:`qdldl` (an LDLᵀ without pivoting, like
    the SuperLU options) the fill-reducing ordering and symbolic factorisation of the first system are kept and
    every later system of the same sparsity pattern (every damping attempt and iteration until the faces or the
    movable vertices change) is only refactorised numerically, ~3× faster than a SuperLU factorisation at 21k
    unknowns; without qdldl, :func:`scipy.sparse.linalg.splu` with :data:`SUPERLU_OPTIONS`. Either raises
    RuntimeError for a singular system.

        >>> f = _Factoriser(object())
        >>> float(f.factorise(sp.csc_matrix(np.array([[2.0, 0.0], [0.0, 4.0]]))).solve(np.array([2.0, 4.0]))[1])
        1.0
    """

    def __init__(self, key: object):
        self.key = key
        self.solver = None

    def factorise(self, system: sp.csc_matrix):
        """An object with ``solve(b)`` for ``system`` (which keeps this factoriser's sparsity pattern)."""
        if qdldl is None:
            return spla.splu(system, **SUPERLU_OPTIONS)
        try:
            if self.solver is None:
                self.solver = qdldl.Solver(system)
            else:
                self.solver.update(system)
        except (RuntimeError, ValueError) as error:  # a zero pivot: singular
            self.solver = None
            raise RuntimeError(str(error)) from None
        return self.solver


@dataclass
class _LevelState:
    """What one :func:`solve_level` carries from iteration to iteration (mutable, private to this module)."""

    problem: Problem
    V: np.ndarray
    F: np.ndarray
    free_faces: np.ndarray
    mu: float
    smoothing: bool
    smoothing_budget: int
    smoothing_left: int
    lam: float = 0.0
    adjacency: sp.csr_matrix | None = None
    angle_before: float | None = None
    pattern: geo.PairPattern | None = None
    pattern_faces: np.ndarray | None = None
    pattern_movable: np.ndarray | None = None
    factoriser: _Factoriser | None = None
    flip_cache: dict = field(default_factory=dict)  # solver.remesh.equiangulate's connectivity of the faces F


@dataclass(frozen=True)
class _Forces:
    """The current area, the residual ``∇A - λ∇V`` in the movable coordinates and its largest scaled value."""

    area: float
    gV_q: np.ndarray
    residual: np.ndarray
    vertex_area: np.ndarray
    force: float


def _start_state(problem: Problem, smoothing_iterations: int | None, scale: float) -> _LevelState:
    """The state before the first iteration: averaging runs first for ``smoothing_iterations`` (default
    :data:`SMOOTHING_ITERATIONS`); later only to rescue triangles that get too thin, within
    :data:`SMOOTHING_ITERATIONS` per level in all."""
    F = problem.faces
    smoothing_left = SMOOTHING_ITERATIONS if smoothing_iterations is None else smoothing_iterations
    return _LevelState(problem=problem, V=problem.vertices.copy(), F=F, free_faces=F[problem.tension > 0],
                       mu=INITIAL_DAMPING / scale**2, smoothing=smoothing_left > 0,
                       smoothing_budget=SMOOTHING_ITERATIONS, smoothing_left=smoothing_left)


def _smooth(state: _LevelState, w: np.ndarray, flips: bool, edge: float, smoothing_tolerance: float) -> float:
    """One averaging pass (after equiangulation when ``flips``); returns the largest move in mean edges and
    stops averaging once it is below ``smoothing_tolerance`` or the budget is spent."""
    flipped = 0
    if flips:
        flipped_faces, flipped = equiangulate(state.V, state.F, state.problem.face_labels, w, cache=state.flip_cache)
    if flipped:  # (no flip: the faces stay the same object, so the stiffness pattern and its factorisation are kept)
        state.F = flipped_faces
        state.problem = replace(state.problem, faces=state.F)
        state.free_faces = state.F[w > 0]
    if flipped or state.adjacency is None:
        state.adjacency = vertex_adjacency(state.F, len(state.V))
    smoothed = tangential_smoothing(state.problem, state.V, adjacency=state.adjacency)
    state.angle_before = None  # the mesh moved: measure it again
    smoothing_move = float(np.abs(smoothed - state.V).max() / edge) if len(state.V) else 0.0
    state.V = smoothed
    # once the mesh has relaxed, freeze it tangentially so Newton converges quadratically
    state.smoothing_budget -= 1
    state.smoothing_left -= 1
    state.smoothing = smoothing_move > smoothing_tolerance and min(state.smoothing_budget, state.smoothing_left) > 0
    return smoothing_move


def _walk_volume(state: _LevelState, B: sp.csr_matrix, Bt: sp.csr_matrix, final_target: float) -> float:
    """This iteration's target volume (at most :data:`VOLUME_STEP` from the current one, so the mesh is never
    thrown far at once) and the vertices restored onto it along the movable volume gradient."""
    current_volume = geo.volume(state.V, state.F)
    step_limit = VOLUME_STEP * abs(current_volume)
    target = current_volume + float(np.clip(final_target - current_volume, -step_limit, step_limit))
    if abs(current_volume - target) <= VOLUME_RESTORE_RTOL * abs(target):
        return target  # already there (every iteration after the walk): no gradient needed
    gradient = geo.volume_gradient(state.V, state.F)
    state.V = _restore_volume(state.V, state.F, target, (B @ (Bt @ gradient.ravel())).reshape(-1, 3), gradient)
    return target


def _forces(state: _LevelState, w: np.ndarray, Bt: sp.csr_matrix, movable: np.ndarray, scale: float,
            constrained: bool) -> _Forces:
    """Area, multiplier (least squares, stored in ``state.lam``) and residual at the current vertices."""
    V, F = state.V, state.F
    A = geo.area(V, F, w)
    gA_q = Bt @ geo.area_gradient(V, F, w).ravel()
    if state.problem.gravity is not None:  # body force (solver.gravity): the energy is area + k ∫ h dV
        A += body.energy(V, F, state.problem.gravity)
        gA_q = gA_q + Bt @ body.energy_gradient(V, F, state.problem.gravity).ravel()
    gV_q = Bt @ geo.volume_gradient(V, F).ravel()
    if constrained:
        state.lam = float(gV_q @ gA_q / (gV_q @ gV_q)) if gV_q @ gV_q > 0 else 0.0
    residual = gA_q - state.lam * gV_q
    vertex_area = np.maximum(geo.vertex_areas(V, F)[movable], 1e-300)
    force_rel = float((np.abs(residual) / vertex_area).max() * scale) if len(movable) else 0.0
    return _Forces(area=A, gV_q=gV_q, residual=residual, vertex_area=vertex_area, force=force_rel)


def _stiffness(state: _LevelState, w: np.ndarray, movable: np.ndarray, directions: np.ndarray,
               constrained: bool) -> sp.csc_matrix:
    """``K = Bᵀ(∇²A - λ∇²V)B``; the sparsity pattern is reused while faces and movable vertices stay."""
    F = state.F
    if state.pattern is None or state.pattern_faces is not F or not np.array_equal(state.pattern_movable, movable):
        state.pattern, state.pattern_faces, state.pattern_movable = geo.PairPattern(F, movable, len(state.V)), F, movable
    blocks = geo.directional_hessian(state.V, F, directions, w, state.lam if constrained else 0.0)
    if state.problem.gravity is not None:  # body force (solver.gravity)
        blocks = blocks + body.directional_hessian(state.V, F, directions, state.problem.gravity)
    return state.pattern.matrix(blocks).tocsc()


def _damped_system(K: sp.csc_matrix, damping: np.ndarray) -> sp.csc_matrix:
    """``K + diag(damping)`` with ``K``'s own sparsity pattern (its diagonal is always stored: every movable vertex
    couples to itself), so that the factoriser's symbolic analysis stays valid: ``(K + μD)`` through scipy's
    sum could drop an entry that happens to cancel."""
    system = K.copy()
    system.sort_indices()
    diagonal = np.flatnonzero(np.repeat(np.arange(K.shape[1]), np.diff(system.indptr)) == system.indices)
    if len(diagonal) != K.shape[0]:  # a structurally missing diagonal entry (not expected): the plain sum
        return (K + sp.diags(damping)).tocsc()
    system.data[diagonal] += damping
    return system


def _newton_step(lu, forces: _Forces, volume_error: float, constrained: bool) -> np.ndarray:
    """Solve the damped KKT system with the factorised ``K + μD``: ``dq`` (with ``dλ`` eliminated)."""
    step_a = lu.solve(-forces.residual)
    if not constrained:
        return step_a
    step_b = lu.solve(forces.gV_q)
    denominator = float(forces.gV_q @ step_b)
    dlam = (-volume_error - forces.gV_q @ step_a) / denominator if denominator != 0 else 0.0
    return step_a + step_b * dlam


def _damped_step(state: _LevelState, w: np.ndarray, K: sp.csc_matrix, forces: _Forces, B: sp.csr_matrix,
                 Bt: sp.csr_matrix, target: float | None, constrained: bool, mu_floor: float) -> float | None:
    """Levenberg–Marquardt: raise μ until a step lowers the area (within :data:`AREA_ROUNDOFF`), keeps the
    triangles (:data:`TRUST_ANGLE_FRACTION`) and folds no face; then move ``state.V`` there, lower μ and
    return the trial's smallest angle. None when :data:`MAX_DAMPING_ATTEMPTS` found no such step."""
    V, F = state.V, state.F
    if state.factoriser is None or state.factoriser.key is not state.pattern:
        state.factoriser = _Factoriser(state.pattern)  # a new sparsity pattern: a new ordering
    volume_error = geo.volume(V, F) - target if constrained else 0.0  # the same for every attempt
    for _attempt in range(MAX_DAMPING_ATTEMPTS):
        system = _damped_system(K, state.mu * forces.vertex_area)
        try:
            lu = state.factoriser.factorise(system)
        except RuntimeError:  # singular: damp more
            state.mu *= SINGULAR_DAMPING_INCREASE
            continue
        dq = _newton_step(lu, forces, volume_error, constrained)
        if not np.all(np.isfinite(dq)):
            state.mu *= SINGULAR_DAMPING_INCREASE
            continue
        trial = V + (B @ dq).reshape(-1, 3)
        if constrained:
            gradient = geo.volume_gradient(trial, F)
            trial = _restore_volume(trial, F, target, (B @ (Bt @ gradient.ravel())).reshape(-1, 3), gradient)
        trial_area = geo.area(trial, F, w) + body.energy(trial, F, state.problem.gravity)  # energy, with gravity
        trial_angle = geo.triangle_quality(trial, state.free_faces)[0] if len(state.free_faces) else NO_FACES_ANGLE_DEG
        # a step may not crush triangles: it keeps at least half of the smallest angle (a trust region)
        shape_ok = trial_angle >= TRUST_ANGLE_FRACTION * min(state.angle_before, TRUST_ANGLE_CAP_DEG)
        if (np.isfinite(trial_area) and trial_area <= forces.area * (1 + AREA_ROUNDOFF) and shape_ok
                and _no_fold(V, trial, state.free_faces)):
            state.V = trial
            state.mu = max(state.mu * DAMPING_DECREASE, mu_floor)
            return trial_angle
        state.mu *= DAMPING_INCREASE
    return None


def _stall_verdict(force: float, force_tolerance: float, at_target: bool) -> tuple[bool, str]:
    """(converged, reason) of a level whose Newton step stalled: converged only when it meets the level's own
    tolerance (``force < force_tolerance``) at its target volume (``at_target``); see :data:`STALL_REASON`.

        >>> _stall_verdict(1e-7, 1e-6, True)[0], _stall_verdict(1e-5, 1e-6, True)[0]
        (True, False)
    """
    if force < force_tolerance and at_target:
        return True, STALL_REASON
    return False, STALLED_REASON


def _record(iteration: int, state: _LevelState, forces: _Forces, smoothing_move: float, scale: float,
            final_target: float | None) -> dict:
    """The history entry of one iteration (what ``callback`` sees)."""
    volume_error = (geo.volume(state.V, state.F) - final_target) / final_target if final_target is not None else 0.0
    return {"iteration": iteration, "area": forces.area, "multiplier": state.lam, "force": forces.force,
            "smoothing": smoothing_move, "mu": state.mu * scale**2, "volume_error": volume_error}


def _degenerated(angle: float, min_angle_deg: float) -> str | None:
    """The reason of a level whose smallest free angle fell below ``min_angle_deg`` (None while it has not)."""
    if not np.isfinite(angle) or angle < min_angle_deg:
        return (f"mesh degenerated (smallest angle {angle:.2g} deg): the surface pinches off; no stable "
                "surface spans these boundaries at this volume")
    return None


def solve_level(problem: Problem, *, max_iterations: int = 200, force_tolerance: float = 1e-6,
                smoothing_tolerance: float = 1e-3, min_angle_deg: float = 0.5, flips: bool = True,
                smoothing_iterations: int | None = None, callback=None, should_stop=None,
                remesh_check=None) -> LevelResult:
    """Iterate to equilibrium of ``problem`` from its current vertices::

        >>> from solver import shapes
        >>> level = solve_level(shapes.catenoid(radius=1.0, height=1.0, edge=0.3))
        >>> level.converged, level.reason
        (True, 'converged')

    Each iteration: vertex averaging in the tangent planes (mesh quality), exact volume restoration, and
    one damped Newton step on the normal displacements. Converged when the largest normal force per
    unit vertex area, times the length scale, is below ``force_tolerance`` and the averaging moves no
    vertex by more than ``smoothing_tolerance`` of the length scale (or, see :data:`STALL_REASON`,
    when no step lowers the area and the force is within the tolerance at the target volume). ``callback(record)``
    sees every iteration; ``should_stop()`` returning True raises :class:`Interrupted`.
    ``smoothing_iterations`` (default :data:`SMOOTHING_ITERATIONS`) bounds the iterations that average the
    mesh first; averaging resumes when a triangle angle falls below :data:`RESMOOTH_ANGLE_DEG` (at most
    :data:`SMOOTHING_ITERATIONS` per level). ``remesh_check(V, F)`` returning True after an accepted step ends
    the level early with :data:`REMESH_REASON` (the caller remeshes and continues; see
    :func:`solver.adapt.solve_level_adaptive`).
    """
    start = time.perf_counter()
    w = problem.tension
    final_target = problem.volume
    constrained = final_target is not None
    target = final_target
    scale = float(np.sqrt(max(geo.area(problem.vertices, problem.faces, w), 1e-300)))  # length scale of the surface
    mu_floor = DAMPING_FLOOR / scale**2
    edge = float(np.linalg.norm(problem.vertices[problem.faces[:, 0]] - problem.vertices[problem.faces[:, 1]], axis=1).mean())
    state = _start_state(problem, smoothing_iterations, scale)
    history: list[dict] = []
    converged, reason = False, f"iteration budget ({max_iterations}) exhausted"
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        if should_stop is not None and should_stop():
            raise Interrupted
        smoothing_move = _smooth(state, w, flips, edge, smoothing_tolerance) if state.smoothing else 0.0
        directions = motion_directions(state.problem, state.V)
        B, movable = dof_basis(state.problem, state.V, directions)
        Bt = B.T.tocsr()
        if constrained:
            target = _walk_volume(state, B, Bt, final_target)
        forces = _forces(state, w, Bt, movable, scale, constrained)
        record = _record(iterations, state, forces, smoothing_move, scale, final_target)
        history.append(record)
        if callback is not None:
            callback(record)
        if forces.force < force_tolerance and not state.smoothing and (not constrained or target == final_target):
            converged, reason = True, "converged"
            break
        if len(movable) == 0:
            converged, reason = True, "converged (nothing can move)"
            break
        K = _stiffness(state, w, movable, directions, constrained)
        if state.angle_before is None:
            state.angle_before = geo.triangle_quality(state.V, state.free_faces)[0] if len(state.free_faces) \
                else NO_FACES_ANGLE_DEG
        angle = _damped_step(state, w, K, forces, B, Bt, target, constrained, mu_floor)
        if angle is None:
            converged, reason = _stall_verdict(forces.force, force_tolerance, not constrained or target == final_target)
            break
        state.angle_before = angle  # the accepted trial is the new V
        if angle < RESMOOTH_ANGLE_DEG and state.smoothing_budget > 0:
            state.smoothing, state.smoothing_left = True, state.smoothing_budget
        if remesh_check is not None and remesh_check(state.V, state.F):  # solver.adapt remeshes and continues
            reason = REMESH_REASON
            break
        degenerated = _degenerated(angle, min_angle_deg)
        if degenerated is not None:
            reason = degenerated
            break
    return LevelResult(vertices=state.V, faces=state.F, multiplier=state.lam, iterations=iterations, converged=converged,
                       reason=reason, history=tuple(history), seconds=time.perf_counter() - start)


def _stability_system(problem: Problem, V: np.ndarray, multiplier: float):
    """``(K, mass, c, tolerance)`` of :func:`stability`: ``K = Nᵀ(∇²A - λ∇²V)N`` on per-vertex normal
    displacements of the free (non-sliding) vertices, their vertex areas, the volume constraint ``c = N·∇V``
    (None without a volume) and the eigenvalue tolerance; None when fewer than three vertices are free."""
    F = problem.faces
    movable = np.flatnonzero(~problem.fixed & (problem.vertex_plane < 0))
    if len(movable) < 3:
        return None
    gV = geo.volume_gradient(V, F)
    normals = gV[movable] / np.maximum(np.linalg.norm(gV[movable], axis=1), 1e-300)[:, None]
    directions = np.zeros_like(V)
    directions[movable] = normals
    lam = multiplier if problem.volume is not None else 0.0
    blocks = geo.directional_hessian(V, F, directions, problem.tension, lam)
    blocks = blocks + body.directional_hessian(V, F, directions, problem.gravity)  # gravity (zeros without)
    K = geo.PairPattern(F, movable, len(V)).matrix(blocks)
    mass = np.maximum(geo.vertex_areas(V, F)[movable], 1e-300)
    c = np.einsum("ij,ij->i", normals, gV[movable]) if problem.volume is not None else None
    tolerance = STABILITY_EIGEN_TOLERANCE / geo.area(V, F, problem.tension) * len(movable)
    return K, mass, c, tolerance


def stability(problem: Problem, V: np.ndarray, multiplier: float) -> bool | None:
    """True when the constrained area Hessian has no descent direction along normal displacements::

        >>> from solver import shapes
        >>> level = solve_level(shapes.catenoid(radius=1.0, height=1.0, edge=0.3))
        >>> stability(shapes.catenoid(radius=1.0, height=1.0, edge=0.3), level.vertices, level.multiplier)
        True

    Examines ``K = Nᵀ(∇²A - λ∇²V)N`` on per-vertex normal displacements orthogonal to ``c = N·∇V`` (the
    volume constraint), against the vertex-area metric ``M``: stable when its smallest eigenvalue exceeds
    ``-tolerance`` (:data:`STABILITY_EIGEN_TOLERANCE`), i.e. when ``T = K + tolerance·M`` is positive definite on
    ``c⊥``. Decided by inertia (Sylvester's law; Haynsworth's for the bordered system ``[[T, c], [cᵀ, 0]]``)
    from one sparse symmetric factorisation of ``T`` (:data:`STABILITY_FACTOR_OPTIONS`): ``T`` has no negative
    pivot, or exactly one and ``cᵀT⁻¹c < 0``. This is the eigenvalue test of :func:`stability_dense` without
    its O(n³) cost (0.1 s instead of 4 s at 3000 vertices). None when the factorisation fails (``T`` singular:
    an eigenvalue at ``-tolerance`` exactly) and the problem is too large for the dense test.
    """
    system = _stability_system(problem, V, multiplier)
    if system is None:
        return None
    K, mass, c, tolerance = system
    T = (K + sp.diags(tolerance * mass)).tocsc()
    try:
        lu = spla.splu(T, **STABILITY_FACTOR_OPTIONS)
    except RuntimeError:  # singular: leave it to the dense test
        return stability_dense(problem, V, multiplier)
    pivots = lu.U.diagonal()
    negative = int(np.count_nonzero(pivots < 0))
    if not np.all(np.isfinite(pivots)) or np.any(pivots == 0) or not np.array_equal(lu.perm_r, lu.perm_c):
        return stability_dense(problem, V, multiplier)  # an off-diagonal pivot: U's signs are not the inertia
    if c is None or negative == 0:
        return negative == 0
    return negative == 1 and float(c @ lu.solve(c)) < 0


def stability_dense(problem: Problem, V: np.ndarray, multiplier: float) -> bool | None:
    """:func:`stability` by a dense eigenproblem (the projected, mass-scaled Hessian's smallest eigenvalue against
    ``-tolerance``): the reference the inertia test is checked against (``tests/test_solver_benchmarks.py``);
    None above :data:`STABILITY_MAX_VERTICES` free vertices or with fewer than three."""
    system = _stability_system(problem, V, multiplier)
    if system is None or len(system[1]) > STABILITY_MAX_VERTICES:
        return None
    K, mass, c, tolerance = system
    scaled = K.toarray() / np.sqrt(np.outer(mass, mass))
    if c is not None:
        g = c / np.sqrt(mass)
        g /= np.linalg.norm(g)
        projector = np.eye(len(g)) - np.outer(g, g)
        scaled = projector @ scaled @ projector
    eig = np.linalg.eigvalsh(0.5 * (scaled + scaled.T))
    return bool(eig[0] > -tolerance)

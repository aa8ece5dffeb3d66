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
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from solver import geometry as geo
from solver.problem import Problem
from solver.remesh import equiangulate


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


def _restore_volume(V: np.ndarray, F: np.ndarray, target: float, direction: np.ndarray,
                    gradient: np.ndarray | None = None) -> np.ndarray:
    """Move along ``direction`` (n, 3) until the volume is ``target``: one Newton step on the slope from
    ``gradient`` (∂Vol/∂V at ``V``, computed when not given), then secant steps on volumes alone (the
    volume along a line is a cubic, so a few cheap evaluations reach round-off)."""
    if gradient is None:
        gradient = geo.volume_gradient(V, F)
    slope = float(np.einsum("ij,ij->", gradient, direction))
    s_prev, error_prev = 0.0, geo.volume(V, F) - target
    if slope == 0 or abs(error_prev) <= 1e-15 * abs(target):
        return V
    s = -error_prev / slope
    for _ in range(8):
        error = geo.volume(V + s * direction, F) - target
        if abs(error) <= 1e-15 * abs(target) or error == error_prev:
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


def _no_fold(before: np.ndarray, after: np.ndarray, faces: np.ndarray, max_turn_cos: float = 0.5) -> bool:
    """True when no face normal turns by more than 60° in one step (a step that folds the mesh is refused)."""
    if len(faces) == 0:
        return True
    n0 = geo.face_vectors(before, faces)
    n1 = geo.face_vectors(after, faces)
    cos = np.einsum("ij,ij->i", n0, n1) / np.maximum(np.linalg.norm(n0, axis=1) * np.linalg.norm(n1, axis=1), 1e-300)
    return bool(np.all(cos > max_turn_cos))


def solve_level(problem: Problem, *, max_iterations: int = 200, force_tolerance: float = 1e-6,
                smoothing_tolerance: float = 1e-3, min_angle_deg: float = 0.5, flips: bool = True,
                smoothing_iterations: int | None = None, callback=None, should_stop=None,
                remesh_check=None) -> LevelResult:
    """Iterate to equilibrium of ``problem`` from its current vertices.

    Each iteration: vertex averaging in the tangent planes (mesh quality), exact volume restoration, and
    one damped Newton step on the normal displacements. Converged when the largest normal force per
    unit vertex area, times the length scale, is below ``force_tolerance`` and the averaging moves no
    vertex by more than ``smoothing_tolerance`` of the length scale. ``callback(record)`` sees every
    iteration; ``should_stop()`` returning True raises :class:`Interrupted`. ``smoothing_iterations``
    (default :data:`SMOOTHING_ITERATIONS`) bounds the iterations that average the mesh first; averaging
    resumes when a triangle angle falls below 10° (at most :data:`SMOOTHING_ITERATIONS` per level).
    ``remesh_check(V, F)`` returning True after an accepted step ends the level early with
    :data:`REMESH_REASON` (the caller remeshes and continues; see :func:`solver.adapt.solve_level_adaptive`).
    """
    start = time.perf_counter()
    F = problem.faces
    w = problem.tension
    free_faces = F[w > 0]
    V = problem.vertices.copy()
    final_target = problem.volume
    constrained = final_target is not None
    target = final_target
    scale = float(np.sqrt(max(geo.area(V, F, w), 1e-300)))  # length scale of the surface
    mu = 1.0 / scale**2
    mu_floor = 1e-12 / scale**2
    edge = float(np.linalg.norm(V[F[:, 0]] - V[F[:, 1]], axis=1).mean())
    # averaging runs first for ``smoothing_iterations``; later only to rescue triangles that get too thin,
    # within SMOOTHING_ITERATIONS per level in all
    smoothing_budget = SMOOTHING_ITERATIONS
    smoothing_left = SMOOTHING_ITERATIONS if smoothing_iterations is None else smoothing_iterations
    smoothing = smoothing_left > 0
    adjacency = None
    pattern, pattern_faces, pattern_movable = None, None, None
    angle_before = None
    history: list[dict] = []
    lam = 0.0
    converged, reason = False, f"iteration budget ({max_iterations}) exhausted"
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        if should_stop is not None and should_stop():
            raise Interrupted
        if smoothing:
            flipped = 0
            if flips:
                F, flipped = equiangulate(V, F, problem.face_labels, w)
            if flipped:
                problem = replace(problem, faces=F)
                free_faces = F[w > 0]
            if flipped or adjacency is None:
                adjacency = vertex_adjacency(F, len(V))
            smoothed = tangential_smoothing(problem, V, adjacency=adjacency)
            angle_before = None  # the mesh moved: measure it again
            smoothing_move = float(np.abs(smoothed - V).max() / edge) if len(V) else 0.0
            V = smoothed
            # once the mesh has relaxed, freeze it tangentially so Newton converges quadratically
            smoothing_budget -= 1
            smoothing_left -= 1
            smoothing = smoothing_move > smoothing_tolerance and min(smoothing_budget, smoothing_left) > 0
        else:
            smoothing_move = 0.0
        directions = motion_directions(problem, V)
        B, movable = dof_basis(problem, V, directions)
        Bt = B.T.tocsr()
        if constrained:
            # approach a distant target volume in steps of at most 10 %, so the mesh is never thrown far at once
            current_volume = geo.volume(V, F)
            step_limit = VOLUME_STEP * abs(current_volume)
            target = current_volume + float(np.clip(final_target - current_volume, -step_limit, step_limit))
            gradient = geo.volume_gradient(V, F)
            V = _restore_volume(V, F, target, (B @ (Bt @ gradient.ravel())).reshape(-1, 3), gradient)
        A = geo.area(V, F, w)
        gA_q = Bt @ geo.area_gradient(V, F, w).ravel()
        gV_q = Bt @ geo.volume_gradient(V, F).ravel()
        if constrained:
            lam = float(gV_q @ gA_q / (gV_q @ gV_q)) if gV_q @ gV_q > 0 else 0.0
        residual = gA_q - lam * gV_q
        vertex_area = np.maximum(geo.vertex_areas(V, F)[movable], 1e-300)
        force_rel = float((np.abs(residual) / vertex_area).max() * scale) if len(movable) else 0.0
        record = {"iteration": iterations, "area": A, "multiplier": lam, "force": force_rel, "smoothing": smoothing_move,
                  "mu": mu * scale**2, "volume_error": (geo.volume(V, F) - final_target) / final_target if constrained else 0.0}
        history.append(record)
        if callback is not None:
            callback(record)
        if force_rel < force_tolerance and not smoothing and (not constrained or target == final_target):
            converged, reason = True, "converged"
            break
        if len(movable) == 0:
            converged, reason = True, "converged (nothing can move)"
            break
        if pattern is None or pattern_faces is not F or not np.array_equal(pattern_movable, movable):
            pattern, pattern_faces, pattern_movable = geo.PairPattern(F, movable, len(V)), F, movable
        K = pattern.matrix(geo.directional_hessian(V, F, directions, w, lam if constrained else 0.0)).tocsc()
        D = sp.diags(vertex_area)
        if angle_before is None:
            angle_before = geo.triangle_quality(V, free_faces)[0] if len(free_faces) else 90.0
        accepted = False
        for _attempt in range(14):
            system = (K + mu * D).tocsc()
            try:
                lu = spla.splu(system, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                               options={"SymmetricMode": True})
            except RuntimeError:  # singular: damp more
                mu *= 10.0
                continue
            step_a = lu.solve(-residual)
            if constrained:
                step_b = lu.solve(gV_q)
                denominator = float(gV_q @ step_b)
                dlam = (-(geo.volume(V, F) - target) - gV_q @ step_a) / denominator if denominator != 0 else 0.0
                dq = step_a + step_b * dlam
            else:
                dq = step_a
            if not np.all(np.isfinite(dq)):
                mu *= 10.0
                continue
            trial = V + (B @ dq).reshape(-1, 3)
            if constrained:
                gradient = geo.volume_gradient(trial, F)
                trial = _restore_volume(trial, F, target, (B @ (Bt @ gradient.ravel())).reshape(-1, 3), gradient)
            trial_area = geo.area(trial, F, w)
            trial_angle = geo.triangle_quality(trial, free_faces)[0] if len(free_faces) else 90.0
            # a step may not crush triangles: it keeps at least half of the smallest angle (a trust region)
            shape_ok = trial_angle >= 0.5 * min(angle_before, 20.0)
            if (np.isfinite(trial_area) and trial_area <= A * (1 + 1e-13) and shape_ok
                    and _no_fold(V, trial, free_faces)):
                V = trial
                mu = max(mu * 0.2, mu_floor)
                accepted = True
                break
            mu *= 8.0
        if not accepted:
            if force_rel < 100 * force_tolerance:
                converged, reason = True, "converged (area at round-off; residual within 100x tolerance)"
            else:
                reason = "no step reduces the area (stalled at a saddle or at round-off)"
            break
        angle = angle_before = trial_angle  # the accepted trial is the new V
        if angle < 10.0 and smoothing_budget > 0:
            smoothing, smoothing_left = True, smoothing_budget
        if remesh_check is not None and remesh_check(V, F):  # solver.adapt remeshes and continues the level
            reason = REMESH_REASON
            break
        if not np.isfinite(angle) or angle < min_angle_deg:
            reason = (f"mesh degenerated (smallest angle {angle:.2g} deg): the surface pinches off; no stable "
                      "surface spans these boundaries at this volume")
            break
    return LevelResult(vertices=V, faces=F, multiplier=lam, iterations=iterations, converged=converged, reason=reason,
                       history=tuple(history), seconds=time.perf_counter() - start)


def stability(problem: Problem, V: np.ndarray, multiplier: float) -> bool | None:
    """True when the constrained area Hessian has no descent direction along normal displacements.

    Examines ``K = Nᵀ(∇²A - λ∇²V)N`` on per-vertex normal displacements orthogonal to ∇V (the volume
    constraint), against the vertex-area metric; None when the eigenproblem cannot be solved.
    """
    F = problem.faces
    movable = np.flatnonzero(~problem.fixed & (problem.vertex_plane < 0))
    if len(movable) < 3:
        return None
    if len(movable) > 3000:
        return None
    gV = geo.volume_gradient(V, F)
    normals = gV[movable] / np.maximum(np.linalg.norm(gV[movable], axis=1), 1e-300)[:, None]
    directions = np.zeros_like(V)
    directions[movable] = normals
    lam = multiplier if problem.volume is not None else 0.0
    K = geo.PairPattern(F, movable, len(V)).matrix(geo.directional_hessian(V, F, directions, problem.tension, lam)).toarray()
    mass = np.maximum(geo.vertex_areas(V, F)[movable], 1e-300)
    scaled = K / np.sqrt(np.outer(mass, mass))
    if problem.volume is not None:
        g = np.einsum("ij,ij->i", normals, gV[movable]) / np.sqrt(mass)
        g /= np.linalg.norm(g)
        projector = np.eye(len(g)) - np.outer(g, g)
        scaled = projector @ scaled @ projector
    eig = np.linalg.eigvalsh(0.5 * (scaled + scaled.T))
    area_scale = geo.area(V, F, problem.tension)
    return bool(eig[0] > -1e-6 / area_scale * len(movable))

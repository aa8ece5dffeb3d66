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
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from solver import geometry as geo
from solver.problem import Problem


class Interrupted(Exception):
    """Raised through a solve when the caller's ``should_stop`` says so."""


@dataclass(frozen=True)
class LevelResult:
    """What one mesh level reached."""

    vertices: np.ndarray
    multiplier: float
    iterations: int
    converged: bool
    reason: str
    history: tuple[dict, ...]
    seconds: float


def dof_basis(problem: Problem) -> sp.csr_matrix:
    """``B`` (3n × k): columns are the allowed motions of each movable vertex."""
    n = len(problem.vertices)
    rows, cols, vals = [], [], []
    k = 0
    free = np.flatnonzero(~problem.fixed & (problem.vertex_plane < 0))
    for c in range(3):
        rows.append(3 * free + c)
        cols.append(k + 3 * np.arange(len(free)) + c)
        vals.append(np.ones(len(free)))
    k += 3 * len(free)
    for index, plane in enumerate(problem.planes):
        sliding = np.flatnonzero(~problem.fixed & (problem.vertex_plane == index))
        basis = plane.tangent_basis()
        for t in range(2):
            for c in range(3):
                rows.append(3 * sliding + c)
                cols.append(k + 2 * np.arange(len(sliding)) + t)
                vals.append(np.full(len(sliding), basis[t, c]))
        k += 2 * len(sliding)
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * n, k))


def vertex_mean_curvature(problem: Problem, V: np.ndarray) -> np.ndarray:
    """Per-vertex ``H_i = ½ (∇ᵢA·∇ᵢV)/|∇ᵢV|²`` on movable vertices (NaN elsewhere).

    At a discrete equilibrium ``∇ᵢA = λ∇ᵢV`` for every movable vertex, so every ``H_i`` equals ``λ/2``;
    their spread measures how far the mesh is from equilibrium.
    """
    B = dof_basis(problem)
    P = B @ B.T  # projector onto the allowed motions (B has orthonormal columns per vertex)
    gA = (P @ geo.area_gradient(V, problem.faces, problem.tension).ravel()).reshape(-1, 3)
    gV = (P @ geo.volume_gradient(V, problem.faces).ravel()).reshape(-1, 3)
    denominator = np.einsum("ij,ij->i", gV, gV)
    movable = ~problem.fixed
    H = np.full(len(V), np.nan)
    ok = movable & (denominator > 0)
    H[ok] = 0.5 * np.einsum("ij,ij->i", gA[ok], gV[ok]) / denominator[ok]
    return H


def _restore_volume(V: np.ndarray, F: np.ndarray, target: float, direction: np.ndarray) -> np.ndarray:
    """Move along ``direction`` (n, 3) until the volume is ``target`` (scalar Newton, cubic in s)."""
    for _ in range(8):
        error = geo.volume(V, F) - target
        slope = float(np.einsum("ij,ij->", geo.volume_gradient(V, F), direction))
        if slope == 0 or abs(error) <= 1e-15 * abs(target):
            break
        V = V - (error / slope) * direction
    return V


def solve_level(problem: Problem, *, max_iterations: int = 200, force_tolerance: float = 1e-8,
                volume_tolerance: float = 1e-10, min_angle_deg: float = 0.5, callback=None,
                should_stop=None) -> LevelResult:
    """Iterate to the discrete equilibrium of ``problem`` from its current vertices.

    ``force_tolerance`` bounds the largest residual force per unit vertex area, relative to the
    inverse length scale of the problem. ``callback(info)`` receives each iteration's record.
    """
    start = time.perf_counter()
    F = problem.faces
    w = problem.tension
    B = dof_basis(problem)
    Bt = B.T.tocsr()
    V = problem.vertices.copy()
    target = problem.volume
    constrained = target is not None
    scale = float(np.sqrt(max(geo.area(V, F, w), 1e-300)))  # length scale of the surface
    vertex_area = np.maximum(geo.vertex_areas(V, F), 1e-300)
    D = sp.diags(np.abs(Bt) @ np.repeat(vertex_area, 3) / np.maximum(np.abs(Bt) @ np.ones(3 * len(V)), 1))
    mu = 1.0 / scale**2
    mu_floor = 1e-9 / scale**2
    history: list[dict] = []
    if constrained:
        V = _restore_volume(V, F, target, (B @ (Bt @ geo.volume_gradient(V, F).ravel())).reshape(-1, 3))
    gV_q = Bt @ geo.volume_gradient(V, F).ravel()
    gA_q = Bt @ geo.area_gradient(V, F, w).ravel()
    lam = float(gV_q @ gA_q / (gV_q @ gV_q)) if constrained and gV_q @ gV_q > 0 else 0.0
    A = geo.area(V, F, w)
    converged, reason = False, f"iteration budget ({max_iterations}) exhausted"
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        if should_stop is not None and should_stop():
            raise Interrupted
        gA_q = Bt @ geo.area_gradient(V, F, w).ravel()
        gV_full = geo.volume_gradient(V, F).ravel()
        gV_q = Bt @ gV_full
        residual = gA_q - lam * gV_q if constrained else gA_q
        force = np.abs(residual) / D.diagonal()
        force_rel = float(force.max() * scale) if len(force) else 0.0
        record = {"iteration": iterations, "area": A, "multiplier": lam, "force": force_rel, "mu": mu * scale**2,
                  "volume_error": (geo.volume(V, F) - target) / target if constrained else 0.0}
        history.append(record)
        if callback is not None:
            callback(record)
        if force_rel < force_tolerance:
            converged, reason = True, "converged"
            break
        H = geo.area_hessian(V, F, w)
        if constrained:
            H = H - lam * geo.volume_hessian(V, F)
        K = (Bt @ H @ B).tocsc()
        accepted = False
        for _attempt in range(12):
            system = (K + mu * D).tocsc()
            try:
                lu = spla.splu(system, permc_spec="MMD_AT_PLUS_A")
            except RuntimeError:  # singular: damp more
                mu *= 10.0
                continue
            step_a = lu.solve(-residual)
            if constrained:
                step_b = lu.solve(gV_q)
                denom = float(gV_q @ step_b)
                dlam = (-(geo.volume(V, F) - target) - gV_q @ step_a) / denom if denom != 0 else 0.0
                dq = step_a + step_b * dlam
            else:
                dlam, dq = 0.0, step_a
            if not np.all(np.isfinite(dq)):
                mu *= 10.0
                continue
            trial = V + (B @ dq).reshape(-1, 3)
            if constrained:
                direction = (B @ (Bt @ geo.volume_gradient(trial, F).ravel())).reshape(-1, 3)
                trial = _restore_volume(trial, F, target, direction)
            trial_area = geo.area(trial, F, w)
            if np.isfinite(trial_area) and trial_area <= A * (1 + 1e-13):
                V, A, lam = trial, trial_area, lam + dlam
                mu = max(mu * 0.2, mu_floor)
                accepted = True
                break
            mu *= 8.0
        if not accepted:
            if force_rel < 100 * force_tolerance:
                converged, reason = True, "converged (area at round-off; residual within 100× tolerance)"
            else:
                reason = "no step reduces the area (stalled at a saddle or at round-off)"
            break
        angle, _ = geo.triangle_quality(V, F[w > 0]) if np.any(w > 0) else (90.0, 1.0)
        if not np.isfinite(angle) or angle < min_angle_deg:
            reason = (f"mesh degenerated (smallest angle {angle:.2g}°): the surface pinches off — no stable "
                      "surface spans these boundaries at this volume")
            break
    if constrained and converged:
        gV_q = Bt @ geo.volume_gradient(V, F).ravel()
        gA_q = Bt @ geo.area_gradient(V, F, w).ravel()
        lam = float(gV_q @ gA_q / (gV_q @ gV_q))
    return LevelResult(vertices=V, multiplier=lam, iterations=iterations, converged=converged, reason=reason,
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
    gV = geo.volume_gradient(V, F)
    normals = gV[movable] / np.maximum(np.linalg.norm(gV[movable], axis=1), 1e-300)[:, None]
    n = len(V)
    N = sp.csr_matrix((normals.ravel(), (3 * np.repeat(movable, 3) + np.tile(np.arange(3), len(movable)),
                                        np.repeat(np.arange(len(movable)), 3))), shape=(3 * n, len(movable)))
    H = geo.area_hessian(V, F, problem.tension)
    if problem.volume is not None:
        H = H - multiplier * geo.volume_hessian(V, F)
    K = (N.T @ H @ N).toarray() if len(movable) <= 3000 else None
    if K is None:
        return None
    mass = np.maximum(geo.vertex_areas(V, F)[movable], 1e-300)
    scaled = K / np.sqrt(np.outer(mass, mass))
    if problem.volume is not None:
        g = N.T @ gV.ravel() / np.sqrt(mass)
        g /= np.linalg.norm(g)
        projector = np.eye(len(g)) - np.outer(g, g)
        scaled = projector @ scaled @ projector
    eig = np.linalg.eigvalsh(0.5 * (scaled + scaled.T))
    area_scale = geo.area(V, F, problem.tension)
    return bool(eig[0] > -1e-6 / area_scale * len(movable))

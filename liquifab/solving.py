"""Bricks to solver problems, and solutions to files: the glue between ``bricks`` and ``solver``.

    >>> from bricks import BrickSpec, Ring
    >>> spec = BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in
    ...                  ("+x", "-x", "+y", "-y", "+z", "-z")])
    >>> problem = brick_problem(spec)              # doctest: +SKIP
    >>> result = solve_brick(spec)                 # doctest: +SKIP
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from bricks import BrickSpec
from bricks.errors import LiquifabError
from bricks.rotations import IDENTITY, MIRRORS, ROTATIONS, CubeRotation
from solver import INNER, OUTER, SolveResult, SolverSettings
from solver.io import ply_bytes, stl_bytes

# solver.shapes, solver.geometry and solver.solve (SciPy, triangle: ~0.5 s) are imported by the functions that
# solve: a run served from the result cache only reads and writes solutions (solution_summary, write_solution).


class SolveError(LiquifabError):
    """A brick has no acceptable solution; the message carries the numbers."""


COARSE_EDGE_FRACTION = 0.1
"""A brick solve starts on a mesh with edges of size/10: coarse enough to evolve far from the box-shaped
start without tangling, then refines level by level."""
RING_EDGE_FACTOR = 1.6
"""... and no coarser than 1.6 × the thinnest shell ring (``r_out - r_in``): the free surfaces turn sharply
next to a thin ring, and a coarse mesh there settles on a wrong shape that falls apart when refined
(measured: a 3 mm ring on an 80 mm brick failed at 2 mm edges from 8 mm, converges from 4.8 mm). The
reference ring (5 mm) keeps size/10."""


def coarse_edge(spec: BrickSpec) -> float:
    """Edge length of a brick's first (coarsest) mesh, mm."""
    thickness = [ring.thickness for ring in spec.rings if spec.model == "shell" and ring.thickness > 0]
    return min([COARSE_EDGE_FRACTION * spec.size] + [RING_EDGE_FACTOR * t for t in thickness])


SEARCH_START_FRACTION = 0.12
"""Named-volume searches start at this fraction of the cube volume (the paper's 60 ml in 512 ml)."""


def brick_levels(spec: BrickSpec, settings: SolverSettings) -> int:
    """Levels from the coarse start (:func:`coarse_edge`) to the finest edge (``edge_length_mm``, default
    size/40)."""
    finest = settings.edge_length_mm or spec.size / 40.0
    coarse = coarse_edge(spec)
    return max(1, 1 + math.ceil(math.log2(coarse / finest) - 1e-9)) if finest < coarse else 1


def brick_problem(spec: BrickSpec, settings: SolverSettings | None = None, volume: float | None = None,
                  inset_fraction: float | None = None):
    """The coarse starting problem for a brick (shell or sheet model) at ``volume`` (None: free); the inset box
    at ``inset_fraction`` (``solver.shapes.box_rings``; None: ``shapes.INSET_FRACTION``; :func:`start_problems`
    uses thinner ones)."""
    from solver import shapes

    inset_fraction = shapes.INSET_FRACTION if inset_fraction is None else inset_fraction
    settings = settings or SolverSettings()
    rings = []
    for ring in spec.ring_geometries():
        if spec.model == "shell":
            rings.append(shapes.BoxRing(ring.center, ring.normal, ring.u_axis, ring.r_in, ring.r_out))
        else:
            rings.append(shapes.BoxRing(ring.center, ring.normal, ring.u_axis, ring.r))
    problem = shapes.box_rings(spec.size, rings, model=spec.model, volume=volume, edge=coarse_edge(spec),
                               inset_fraction=inset_fraction)
    return replace(problem, gravity=settings.gravity())  # [solver] density mismatch (solver.gravity); None: weightless


def start_problems(spec: BrickSpec, settings: SolverSettings, volume: float | None) -> tuple:
    """The further first-level starts of a brick (``solver.solve.solve(..., starts=...)``): its box start with
    the thinner insets of ``solver.shapes.THIN_INSET_FRACTIONS``, at ``volume``."""
    from solver import shapes

    return tuple(brick_problem(spec, settings, volume=volume, inset_fraction=f) for f in shapes.THIN_INSET_FRACTIONS)


def _ring_margin(spec: BrickSpec) -> float:
    """Distance from the pinning circles within which the wall is set by the rings, not the volume."""
    thickness = [r.thickness for r in spec.rings if r.thickness > 0]
    return max(thickness) if thickness else spec.size / 20.0


CLOSING_RTOL = 1e-3
"""Bracket of the closing volume for ``volume = "closing"`` / ``"uniform"`` (``solver.solve.closing_volume``)."""
CLOSING_HINT_RTOL = 1e-2
"""... and for the closing volume a refusal names ("about … mm³", ``solver.solve.closing_volume_estimate``): the
number is a hint about a coarse mesh, not a result."""


@dataclass(frozen=True)
class NamedVolumes:
    """The named volumes of a shell brick found on its coarse mesh, mm³, and the mesh at the last one
    found (a good start for the solve at that volume)."""

    closing: float
    uniform: float | None
    state: tuple[np.ndarray, np.ndarray]


def search_start_volume(spec: BrickSpec, problem) -> float:
    """Where the named-volume searches start: the shell comfortably closed but far from the box start."""
    from solver import geometry

    return min(geometry.volume(problem.vertices, problem.faces), SEARCH_START_FRACTION * spec.size**3)


def named_volumes(spec: BrickSpec, settings: SolverSettings | None = None, *, uniform: bool = True,
                  progress: Callable[[str, dict], None] | None = None,
                  closing_rtol: float = CLOSING_RTOL) -> NamedVolumes:
    """The closing volume (and, with ``uniform``, the uniform-thickness volume) of a shell brick, by
    continuation on the coarse mesh. Raises ValueError when no closing volume is found.

        >>> found = named_volumes(spec, uniform=False)      # doctest: +SKIP
        >>> round(found.closing)                            # doctest: +SKIP
    """
    from solver.solve import closing_volume, uniform_volume

    problem = brick_problem(spec, settings)
    closing, state = closing_volume(problem, start_volume=search_start_volume(spec, problem), progress=progress,
                                    relative_tolerance=closing_rtol)
    if not uniform:
        return NamedVolumes(closing, None, state)
    volume, uniform_state = uniform_volume(replace(problem, vertices=state[0], faces=state[1]), closing=closing,
                                           closing_state=state, margin=_ring_margin(spec), progress=progress)
    return NamedVolumes(closing, volume, uniform_state)


def canonical_frame(spec: BrickSpec) -> tuple[BrickSpec, CubeRotation]:
    """The representative of ``spec`` under all 48 cube maps (24 rotations and 24 mirrors) and the map reaching
    it: ``spec.rotated(m) == canonical``. Every rotated or mirrored copy of a brick has the same canonical
    form, so :func:`solve_brick` meshes and solves the same problem for all of them::

        >>> canonical, m = canonical_frame(spec)                                    # doctest: +SKIP
        >>> canonical_frame(spec.rotated(MIRRORS[3]))[0] == canonical              # doctest: +SKIP
        True
    """
    best: tuple | None = None
    for candidate_map in (IDENTITY, *ROTATIONS, *MIRRORS):  # identity first: a canonical brick keeps its frame
        candidate = spec.rotated(candidate_map)
        key = tuple(ring.sort_key() for ring in candidate.rings)
        if best is None or key < best[0]:
            best = (key, candidate, candidate_map)
    if best is None:  # unreachable: the loop always runs
        raise SolveError("rings: no cube map found")
    return best[1], best[2]


def solve_brick(spec: BrickSpec, settings: SolverSettings | None = None, *,
                progress: Callable[[str, dict], None] | None = None, should_stop=None) -> SolveResult:
    """Solve one brick, resolving a named volume first (on the coarse mesh, by continuation)::

        >>> result = solve_brick(spec, SolverSettings(edge_length_mm=8.0))          # doctest: +SKIP

    The brick is solved in its :func:`canonical_frame` and the result carried back into ``spec``'s frame, so
    every rotation and mirror of a brick gets the same area, H, volume and walls. A shell whose surfaces cross
    raises :class:`SolveError` saying where (the closing volume is named only when it was computed)."""
    from assembly.cache import rotate_solution

    canonical, cube_map = canonical_frame(spec)
    result = _solve_canonical(canonical, settings or SolverSettings(), progress, should_stop)
    return rotate_solution(result, cube_map.inverse())


def _named_target(spec: BrickSpec, settings: SolverSettings, problem, progress):
    """(target volume or None, the named volumes found, the problem to start from) for ``spec.volume``."""
    volume = spec.volume
    if volume == "zero-pressure" or (volume is None and spec.model == "sheet"):
        return None, {}, problem
    if volume not in ("closing", "uniform"):
        return float(volume), {}, problem
    try:
        found = named_volumes(spec, settings, uniform=volume == "uniform", progress=progress)
    except ValueError as error:  # the continuation found no closing volume: the brick, not a bug
        raise SolveError(f"volume: {volume!r}: {error}") from error
    named = {"closing_volume_mm3": found.closing}
    if found.uniform is not None:
        named["uniform_volume_mm3"] = found.uniform
    target = found.closing if found.uniform is None else found.uniform
    return target, named, replace(problem, vertices=found.state[0], faces=found.state[1])


WIDEN_MM = 5.0
"""Radius continuation (a brick whose first level fails at its own rings) starts from every ring widened by
this much, both radii (the ring keeps its thickness): the reference brick's 20/25 rings for six 15/20 ones.
Measured: from 20/25 the six-ring family is followed down to r_in = 15.25 mm (README, "Known limits")."""
WIDEN_MIN_MM = 1.0
"""Where the widened rings do not fit their faces, the widening is halved down to this; below it no
continuation is tried."""
RADIUS_STEP_MM = 1.0
"""Radius change per continuation step (on the coarse mesh, 8 mm edges: an eighth of an edge, so the rims
move less than the triangles next to them)."""


def _widened(spec: BrickSpec) -> tuple[BrickSpec, float] | None:
    """``spec`` with every ring's radii grown by :data:`WIDEN_MM` (halved until the rings fit), and by how much;
    None when even :data:`WIDEN_MIN_MM` does not fit."""
    from pydantic import ValidationError

    widen = WIDEN_MM
    while widen >= WIDEN_MIN_MM:
        rings = [ring.model_copy(update={k: getattr(ring, k) + widen for k in ("r_in", "r_out", "r")
                                         if getattr(ring, k) is not None}) for ring in spec.rings]
        try:
            return BrickSpec.model_validate({**spec.model_dump(), "rings": [r.model_dump() for r in rings]}), widen
        except (ValidationError, LiquifabError):
            widen /= 2
    return None


def _continued_start(spec: BrickSpec, settings: SolverSettings, problem, target, should_stop):
    """The first-level start found by continuation in the ring radii from widened rings: ``(problem, note)``,
    the problem None when the continuation failed (the note says where)."""
    from solver.solve import continue_radii

    widened = _widened(spec)
    if widened is None:
        return None, "no radius continuation (wider rings do not fit the faces)"
    wide, widen = widened
    steps = max(1, math.ceil(widen / RADIUS_STEP_MM - 1e-9))
    wide_problem = replace(brick_problem(wide, settings), volume=target)
    found, level = continue_radii(wide_problem, [c.radius for c in problem.circles], steps, settings,
                                  should_stop=should_stop)
    if not level.converged:
        return None, f"radius continuation from rings {widen:g} mm wider: {level.reason}"
    return replace(found, volume=target), f"first level by radius continuation from rings {widen:g} mm wider"


def _solve_canonical(spec: BrickSpec, settings: SolverSettings, progress, should_stop) -> SolveResult:
    """:func:`solve_brick` in the brick's own frame; a first level that fails at the brick's own rings (not
    by crossing walls) is tried once more from the equilibrium of :func:`_continued_start`."""
    from solver.solve import solve

    problem = brick_problem(spec, settings)
    target, named, problem = _named_target(spec, settings, problem, progress)
    levels = brick_levels(spec, settings)
    result = solve(replace(problem, volume=target), settings, levels=levels, progress=progress,
                   should_stop=should_stop, starts=lambda: start_problems(spec, settings, target))
    first_failed = not result.converged and len(result.levels) == 1 and not result.levels[0]["converged"]
    if first_failed and not (result.thickness_min is not None and result.thickness_min < 0):
        start, note = _continued_start(spec, settings, problem, target, should_stop)
        if start is not None:
            continued = solve(start, settings, levels=levels, progress=progress, should_stop=should_stop)
            result = replace(continued, reason=f"{continued.reason}; {note}") if continued.converged else \
                replace(result, reason=f"{result.reason}; {note}, then {continued.reason}")
        else:
            result = replace(result, reason=f"{result.reason}; {note}")
    if result.converged and target is not None and abs(result.volume - target) > settings.volume_tolerance * target:
        result = replace(result, converged=False,
                         reason=f"volume {result.volume:.9g} mm³ misses the target {target:.9g} mm³ by more than "
                                f"solver.volume_tolerance = {settings.volume_tolerance:g} (relative)")
    crossed = spec.model == "shell" and result.thickness_min is not None and result.thickness_min < 0
    if crossed and spec.volume != "closing":
        raise SolveError(f"volume: {target:.6g} mm³: no shell: {result.reason}{_closing_hint(spec, settings, target)}")
    return replace(result, named_volumes=named)


def _closing_hint(spec: BrickSpec, settings: SolverSettings, target: float) -> str:
    """What a refusal says about the closing volume: computed on the coarse mesh, and compared with
    ``target`` (below it, or not: then no start found the shell that exists)."""
    from solver.solve import closing_volume_estimate

    problem = brick_problem(spec, settings)
    try:  # the secant search (4 coarse solves for six 20/25 rings, not closing_volume's 9): the message says "about"
        closing = closing_volume_estimate(problem, start_volume=search_start_volume(spec, problem),
                                          relative_tolerance=CLOSING_HINT_RTOL)
    except ValueError:
        return "; no closing volume found on the coarse mesh either"
    if target < closing:
        return f"; {target:.6g} mm³ is below the closing volume: the closing volume is about {closing:.0f} mm³"
    return (f"; the coarse closing volume is about {closing:.0f} mm³, below {target:.6g} mm³: a shell exists "
            f"there, but no start reached it")


def solution_summary(result: SolveResult, spec: BrickSpec | None = None) -> dict:
    """The numbers of ``solution.json`` (mm, mm², mm³, 1/mm)."""
    def number(x):
        return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else float(x)

    named = dict(result.named_volumes)
    summary = {
        "converged": bool(result.converged),
        "reason": result.reason,
        "area_mm2": number(result.area),
        "area_outer_mm2": number(result.area_outer),
        "area_inner_mm2": number(result.area_inner),
        "area_mesh_mm2": number(result.levels[-1]["area"]) if result.levels else None,
        "volume_mm3": number(result.volume),
        "mean_curvature_per_mm": number(result.mean_curvature),
        "pressure_per_mm": number(2 * result.mean_curvature),
        "mean_curvature_spread_per_mm": number(result.mean_curvature_spread),
        "inflation_volume_mm3": number(result.inflation_volume),
        "thickness_min_mm": number(result.thickness_min),
        "thickness_max_mm": number(result.thickness_max),
        "thickness_mean_mm": number(result.thickness_mean),
        "stable": result.stable,
        "vertices": int(len(result.vertices)),
        "faces": int(len(result.faces)),
        "iterations": int(result.iterations),
        "seconds": round(float(result.seconds), 3),
        "levels": [{k: (number(v) if isinstance(v, float) else v) for k, v in level.items() if k != "seconds"}
                   for level in result.levels],
        **{k: number(v) for k, v in named.items()},
    }
    if spec is not None:
        summary["model"] = spec.model
        summary["volume_requested"] = spec.volume
    return summary


def cure_distance(result: SolveResult) -> float:
    """Distance from the brick centre (the UV source) to the farthest point of the inner surface, mm."""
    inner = np.unique(result.faces[result.face_labels == INNER])
    ids = inner if len(inner) else np.unique(result.faces[result.face_labels == OUTER])
    return float(np.linalg.norm(result.vertices[ids], axis=1).max())


def write_solution(directory: Path, result: SolveResult, spec: BrickSpec | None = None) -> list[Path]:
    """``solution.json``, ``solution.ply`` (per-vertex H and thickness, face labels) and ``solution.stl``."""
    directory.mkdir(parents=True, exist_ok=True)
    summary = solution_summary(result, spec)
    summary["cure_distance_mm"] = cure_distance(result)
    paths = [directory / "solution.json", directory / "solution.ply", directory / "solution.stl"]
    paths[0].write_text(json.dumps(summary, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    thickness = result.vertex_thickness if result.vertex_thickness is not None else np.full(len(result.vertices), np.nan)
    paths[1].write_bytes(ply_bytes(result.vertices, result.faces, face_labels=result.face_labels,
                                   vertex_scalars={"mean_curvature": result.vertex_mean_curvature, "thickness": thickness},
                                   comment="liquifab solution; labels 0 outer 1 inner 2 wetted 3 closure"))
    liquid = result.faces[result.face_labels != 3]
    paths[2].write_bytes(stl_bytes(result.vertices, liquid, name="liquifab liquid body"))
    return paths

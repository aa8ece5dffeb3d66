"""Multi-level solves: coarse to fine with midpoint refinement, Richardson extrapolation of the area and
``H``, derived measures (wall thickness, cavity volume) and named target volumes.

    >>> from solver import shapes, solve
    >>> result = solve(shapes.catenoid(radius=1.0, height=1.0, edge=0.25), levels=3)
    >>> result.converged, round(result.area, 4)
    (True, 5.9918)
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from solver import geometry as geo
from solver.adapt import free_edge_length, solve_level_adaptive
from solver.newton import SMOOTHING_ITERATIONS, LevelResult, solve_level, stability, vertex_mean_curvature
from solver.problem import Problem
from solver.refine import refine
from solver.result import INNER, OUTER, SolveResult
from solver.richardson import extrapolate
from solver.settings import SolverSettings

Progress = Callable[[str, dict], None]

EXTRA_LEVELS = 2
"""Levels a solve may add beyond ``levels`` when the area error estimate misses the tolerance."""
REFINED_SMOOTHING_ITERATIONS = 0
"""Averaging iterations on a refined level. 0: a refined level is its parent's midpoint subdivision
moved along the normals only, so the levels form a nested family (clean O(h²) behaviour for Richardson
extrapolation) and each costs a few Newton steps. Measured on the reference brick: 0 or 5 iterations give
the same extrapolated area to 4e-6 and H to 6e-5 (0 is 2× faster); the parent was averaged already. A
level that fails this way is solved again from its refined start with averaging (the Schwarz P cell's
sliding boundaries need it at level 1)."""
MAX_FACES = 800_000
"""No automatic refinement beyond this many faces (about 1.5 GB of solver memory)."""
FACES_PER_REFINEMENT = 4
"""Midpoint refinement splits every face in four: the next level's face count, for :data:`MAX_FACES`."""


def cavity_volume(problem: Problem, V: np.ndarray, label: int = INNER) -> float:
    """Volume enclosed by the faces carrying ``label`` (reversed: they face the liquid) and flat discs on
    their circles: the inflation cavity of a shell."""
    faces = problem.faces[problem.face_labels == label]
    if len(faces) == 0:
        return 0.0
    closed = -geo.volume(V, faces)
    # close each boundary loop with a fan from its circle's centre (the disc inside the ring)
    half = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(half, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = half[counts[inverse] == 1]
    for a, b in boundary:
        c = problem.vertex_circle[a]
        if c < 0:
            continue
        centre = np.asarray(problem.circles[c].center)
        # the cavity lies on the side the reversed faces point away from: fan (centre, b, a)
        closed -= float(centre @ np.cross(V[b], V[a])) / 6.0
    return abs(closed)


def wall_thickness(problem: Problem, V: np.ndarray) -> np.ndarray | None:
    """Signed distance from every vertex of one free surface to the other (NaN on fixed facets); negative
    where the surfaces have crossed. None for problems without inner and outer surfaces."""
    import igl

    outer = problem.faces[problem.face_labels == OUTER]
    inner = problem.faces[problem.face_labels == INNER]
    if len(outer) == 0 or len(inner) == 0:
        return None
    thickness = np.full(len(V), np.nan)
    for faces, others in ((inner, outer), (outer, inner)):
        ids = np.unique(faces)
        query = V[ids]
        squared, closest_face, closest = igl.point_mesh_squared_distance(query, V, others)
        normals = geo.face_vectors(V, others)[closest_face]
        # both surfaces' normals point out of the liquid: a vertex in front of the other surface crossed it
        crossed = np.einsum("ij,ij->i", query - closest, normals) > 0
        distance = np.sqrt(np.maximum(squared, 0.0))
        thickness[ids] = np.where(crossed, -distance, distance)
    return thickness


def _away_from_rings(problem: Problem, V: np.ndarray, margin: float) -> np.ndarray:
    """Vertices farther than ``margin`` from every pinning circle (where the wall is free to vary)."""
    pinned = V[problem.vertex_circle >= 0]
    if len(pinned) == 0:
        return np.ones(len(V), bool)
    from scipy.spatial import cKDTree

    distance, _ = cKDTree(pinned).query(V)
    return distance > margin


FIRST_LEVEL_STARTS = ("remeshed", "plain")
"""The ways the first level is tried, in order, until one reaches an equilibrium whose walls do not cross:
``remeshed`` (:func:`solver.adapt.solve_level_adaptive`: remeshed whenever its triangles degenerate or stretch)
and ``plain`` (:func:`solver.newton.solve_level` alone: vertex averaging and flips, no remeshing). Neither
decides every brick alone (measured, 80 mm bricks at the first level): six rings 16/21 at 60 ml end with the
walls crossed (−1.8 mm) plain and converge remeshed; the issue-13 brick (rings 23.3/27.2 … 21.6/29.7,
63.8 ml) ends remeshed on an unstable equilibrium 50 mm² above the stable one (or pinches off after 12 remeshes,
in another frame) and converges plain in 33 iterations to the stable one in every frame tried."""
FIRST_LEVEL_REMESHES = 3
"""Remeshes the ``remeshed`` first-level start may spend (``solver.adapt.MAX_REMESHES`` elsewhere). Measured on
80 mm bricks whose first level converges: 0-2 remeshes (reference 0, six 16/21 1, two rings on a face 1, a bare
face 2, four 30/35 rings 1). A surface that still degenerates after three is pinching off (a fold) or being
driven through the other surface; the next start is tried instead, so a refusal stays within seconds."""


def _walls_cross(problem: Problem, V: np.ndarray) -> float | None:
    """The signed minimum wall (mm) when the inner and outer surfaces cross, else None (also for problems
    without both surfaces)."""
    thickness = wall_thickness(problem, V)
    if thickness is None:
        return None
    inner = np.unique(problem.faces[problem.face_labels == INNER])
    minimum = float(np.nanmin(thickness[inner])) if len(inner) else math.inf
    return minimum if minimum < 0 else None


def _crossing_reason(volume: float | None, minimum: float) -> str:
    at = f" at V = {volume:.6g} mm³" if volume is not None else ""
    return f"walls cross{at} (minimum wall {minimum:.2f} mm): the inner and outer surfaces intersect"


def _solve_one_level(start: Problem, settings: SolverSettings, report: Callable[[dict], None],
                     should_stop: Callable[[], bool] | None, min_angle_deg: float) -> tuple[Problem, LevelResult, float, int]:
    """Solve one refined level from ``start``: ``(problem at the solution, level result, seconds, iterations)``.

    solver.adapt remeshes a level whose mesh degenerates or stretches, then continues it; a refined level
    keeps its parent's connectivity (no flips) unless it has to be remeshed, and is first tried without
    averaging (:data:`REFINED_SMOOTHING_ITERATIONS`); when that fails it is solved again from ``start`` with
    averaging. The seconds and iterations count both attempts; the level result's own only the last."""
    current, level_result = solve_level_adaptive(start, max_iterations=settings.max_iterations, callback=report,
                                                 should_stop=should_stop, min_angle_deg=min_angle_deg,
                                                 flips=False, smoothing_iterations=REFINED_SMOOTHING_ITERATIONS)
    seconds, iterations = level_result.seconds, 0
    if not level_result.converged and REFINED_SMOOTHING_ITERATIONS < SMOOTHING_ITERATIONS:
        # the fast path (no averaging) failed: the same level again from its refined start, averaged
        iterations += level_result.iterations
        current, level_result = solve_level_adaptive(start, max_iterations=settings.max_iterations,
                                                     callback=report, should_stop=should_stop,
                                                     min_angle_deg=min_angle_deg, flips=False)
        seconds += level_result.seconds
    return current, level_result, seconds, iterations + level_result.iterations


ALTERNATIVE_START = "remeshed"
"""How the further start meshes of :func:`solve` (``starts``) are tried at the first level: only the ``remeshed``
way, the one that found the equilibrium from every thinner brick start that converged (campaign bricks 03 and 14,
six 15.25/20.25 rings), so that a refusal stays within seconds."""
DEEP_CROSSING_EDGES = 0.25
"""Walls crossed deeper than this × the start's free edge length, from every way of the first start, are the
brick's answer, not the start's: the further starts are not tried (a fast refusal). Measured on the coarse level
of 80 mm bricks: where another start finds the shell the crossing was at most 0.14 mm on 8 mm edges (campaign brick
14, Evolver's thinnest wall 0.03 mm); six 20/25 rings at 5 ml (closing volume ~32 ml) cross by 2.9 mm from every
start."""


ALTERNATIVE_START_REMESHES = 1
"""Remeshes a further start mesh may spend at the first level (the first start's ``remeshed`` way has
:data:`FIRST_LEVEL_REMESHES`): where a thinner start finds the shell it needs at most this many (measured: campaign
brick 03, six 15.25/20.25 rings), and a pinch-off refused after every start stays within seconds."""


PINCH_ANGLE_DEG = 3.0
"""A first-level start (and a step of :func:`continue_radii`) that may not remesh any more is reported as pinching
off once its smallest free angle falls below this (degrees), not only below ``min_angle_deg`` (0.5): a pinch-off
takes 10-20 more iterations to get from here to 0.5° and then says the same (measured: six 15/20 rings, every
start and the last continuation step; 20/25 rings on four faces; campaign bricks 01, 12, 15). Measured on every
run without remeshes left that did not pinch off (the first levels of 39 bricks: tests/test_solver_campaign.py's 20
and those of test_brick_variety.py and test_solver_starts.py): the smallest angle such a run reached was 10.3° (the
issue-13 brick's plain start, which converges), so 3° leaves a margin of 3.4, and the 29 bricks that converge gave
the same first level to the last bit; with remeshes left, the remesh check (below ``solver.adapt.REMESH_ANGLE_DEG``)
acts first as before."""


def _try_start(start: Problem, name: str, settings: SolverSettings, report, should_stop, min_angle_deg,
               remeshes: int | None = None):
    """One way of solving the first level from one start mesh: ``(problem, level result, failure or None,
    stable, crossing)``; the failure names what went wrong, ``crossing`` is the signed minimum wall when the walls
    cross."""
    if remeshes is None:
        remeshes = FIRST_LEVEL_REMESHES if name == "remeshed" else 0
    current, level_result = solve_level_adaptive(start, max_iterations=settings.max_iterations, callback=report,
                                                 should_stop=should_stop, min_angle_deg=min_angle_deg,
                                                 flips=True, max_remeshes=remeshes, pinch_angle_deg=PINCH_ANGLE_DEG)
    if not level_result.converged:
        return current, level_result, level_result.reason, None, None
    crossing = _walls_cross(current, current.vertices)
    if crossing is not None:
        return current, level_result, _crossing_reason(start.volume, crossing), None, crossing
    stable = stability(current, current.vertices, level_result.multiplier)
    return current, level_result, None if stable is not False else "an unstable equilibrium", stable, None


SHALLOW_CROSSING_EDGES = 0.02
"""A first level whose walls cross by less than this × its free edge length (0.16 mm on 8 mm edges) is within the
coarse mesh's resolution of a touching shell: when no start gives walls apart, the shallowest such level is kept
and refined, and the finest level decides (:func:`solve` refuses crossing walls there). Measured: campaign brick
14 crosses by 0.05-0.19 mm on its 8 mm first level from four starts, where Evolver's finest level has a 0.03 mm
wall; the wall of a coarse level is off by O(edge²)."""


Starts = Sequence[Problem] | Callable[[], Sequence[Problem]]
"""Further first-level start meshes, or a function giving them (called only when the first start fails, so a
solve whose first start converges never builds them)."""


def _never_remeshed(level_result: LevelResult) -> bool:
    """Whether a :func:`solver.adapt.solve_level_adaptive` run ended without remeshing (every history record counts
    the remeshes so far). Such a run of the ``remeshed`` start is, iteration for iteration, the ``plain`` start: the
    two differ only in the remesh check, which never fired (it has no other effect), so the plain way's outcome is
    already known. Measured: six 20/25 rings at 5 ml cross their walls by 2.97 mm both ways in 37 iterations each
    (2 s of a refusal)."""
    return not level_result.history or not level_result.history[-1].get("remeshes", 0)


def _start_plan(start: Problem, alternatives: Starts, skip_alternatives: Callable[[], bool]):
    """The (start mesh, way, name) the first level tries in order: every way of :data:`FIRST_LEVEL_STARTS` on
    ``start``, then, unless ``skip_alternatives()`` says so once those are done, :data:`ALTERNATIVE_START` on each
    further mesh (named ``"start 2"``, ``"start 3"``, …)."""
    for name in FIRST_LEVEL_STARTS:
        yield start, name, name
    if skip_alternatives():
        return
    for k, mesh in enumerate(alternatives() if callable(alternatives) else alternatives, start=2):
        yield mesh, ALTERNATIVE_START, f"start {k}"


def _solve_first_level(start: Problem, settings: SolverSettings, report: Callable[[dict], None],
                       should_stop: Callable[[], bool] | None, min_angle_deg: float,
                       alternatives: Starts = ()):
    """The first level from ``start``, trying :data:`FIRST_LEVEL_STARTS` in order, then the further start meshes
    ``alternatives`` (same circles and volume, another shape), until one converges to a stable equilibrium
    (:func:`solver.newton.stability` not False) whose walls do not cross. The further meshes are skipped when
    every way of ``start`` crossed its walls deeply (:data:`DEEP_CROSSING_EDGES`); when no start keeps the walls
    apart but one crosses them only within the mesh's resolution (:data:`SHALLOW_CROSSING_EDGES`), that one is
    kept and the finer levels decide.

    Returns ``(problem, level result, seconds, iterations, start name, stable)``. When every start reaches an
    equilibrium but none a stable one, the first equilibrium is returned (``stable`` False). When none
    reaches a valid equilibrium, the level result is not converged and its reason lists what each start ran
    into ("remeshed start: mesh degenerated …; plain start: walls cross at V = …"); the problem is the last
    start's."""
    seconds, iterations, failures, unstable, crossings, shallow = 0.0, 0, [], None, [], None
    edge = free_edge_length(start)
    deep = -DEEP_CROSSING_EDGES * edge
    def crossed_deeply() -> bool:  # the first start crossed deeply every way: the volume, not the start, decides
        return len(crossings) == len(FIRST_LEVEL_STARTS) and max(crossings) < deep

    unremeshed = None  # the remeshed way's failed outcome when it never remeshed: the plain way's too
    for mesh, way, name in _start_plan(start, alternatives, crossed_deeply):
        if name == "plain" and unremeshed is not None:
            outcome = unremeshed  # the same computation (see _never_remeshed): not run twice
        else:
            outcome = _try_start(mesh, way, settings, report, should_stop, min_angle_deg,
                                 None if mesh is start else ALTERNATIVE_START_REMESHES)
            seconds += outcome[1].seconds
            iterations += outcome[1].iterations
        current, level_result, failure, stable, crossing = outcome
        if name == "remeshed" and failure is not None and _never_remeshed(level_result):
            unremeshed = outcome
        if crossing is not None:
            crossings.append(crossing)
            if crossing > -SHALLOW_CROSSING_EDGES * edge and (shallow is None or crossing > shallow[0]):
                shallow = (crossing, current, level_result, name)
        if failure is None:
            return current, level_result, seconds, iterations, name, stable
        if stable is False:
            unstable = unstable or (current, level_result, name)
        failures.append((name, failure))
    if unstable is not None:
        current, level_result, name = unstable
        return current, level_result, seconds, iterations, name, False
    if shallow is not None:  # walls touching within the coarse mesh's resolution: the finer levels decide
        _, current, level_result, name = shallow
        return current, level_result, seconds, iterations, name, stability(current, current.vertices,
                                                                           level_result.multiplier)
    return (current, replace(level_result, converged=False, reason=_failures_reason(failures)), seconds, iterations,
            name, None)


def _failures_reason(failures: list[tuple[str, str]]) -> str:
    """One reason for the starts that failed: ``"every start (remeshed, plain): <reason>"`` when they failed
    alike, else ``"remeshed start: <reason>; plain start: <reason>; start 2: <reason>"``."""
    reasons = [reason for _, reason in failures]
    if len(set(reasons)) == 1:
        return f"every start ({', '.join(name for name, _ in failures)}): {reasons[0]}"
    return "; ".join(f"{name if name.startswith('start') else name + ' start'}: {reason}" for name, reason in failures)


def _enough_levels(areas: list[float], level: int, levels: int, faces: int, tolerance: float) -> bool:
    """After ``level`` levels (at least ``levels``): True when the extrapolated area meets ``tolerance``, or no
    further level is allowed (:data:`EXTRA_LEVELS`, :data:`MAX_FACES` for the next, 4× finer mesh)."""
    estimate, error = extrapolate(areas)
    return (len(areas) < 2 or error / abs(estimate) <= tolerance or level >= levels + EXTRA_LEVELS
            or FACES_PER_REFINEMENT * faces > MAX_FACES)


def _verdict(level_result: LevelResult, areas: list[float], area_best: float, area_error: float,
             tolerance: float) -> tuple[bool, str]:
    """(converged, reason) of a solve: every level converged and the estimated area error within tolerance."""
    relative_error = area_error / abs(area_best) if area_best else math.inf
    if not level_result.converged:
        return False, f"level {len(areas) - 1}: {level_result.reason}"
    if len(areas) < 2:
        return level_result.converged, "converged (single level: no error estimate)"
    if relative_error > tolerance:
        return False, (f"estimated area error {relative_error:.2g} exceeds the tolerance "
                       f"{tolerance:g}; use more levels or a finer edge length")
    return True, f"converged (estimated relative area error {relative_error:.1e})"


def _surface_measures(current: Problem) -> dict:
    """The SolveResult fields measured on the finest mesh: per-vertex H and its spread, the wall thickness
    (shells) and inflation cavity, and the free areas per label (not yet scaled to the extrapolated area)."""
    V, F, labels = current.vertices, current.faces, current.face_labels
    vertex_H = vertex_mean_curvature(current, V)
    free_H = vertex_H[np.isfinite(vertex_H)]
    spread = float(free_H.max() - free_H.min()) if len(free_H) else 0.0
    thickness = wall_thickness(current, V)
    extras = {}
    if thickness is not None:
        inner_ids = np.unique(F[labels == INNER])
        values = thickness[inner_ids]
        extras = {"thickness_min": float(values.min()), "thickness_max": float(values.max()),
                  "thickness_mean": float(values.mean()), "vertex_thickness": thickness,
                  "inflation_volume": cavity_volume(current, V)}
    free_area = {label: geo.area(V, F[labels == label]) for label in (OUTER, INNER)}
    return {"vertex_H": vertex_H, "spread": spread, "extras": extras, "free_area": free_area}


def solve(problem: Problem, settings: SolverSettings | None = None, *, levels: int | None = None,
          progress: Progress | None = None, should_stop: Callable[[], bool] | None = None,
          min_angle_deg: float = 0.5, starts: Starts = ()) -> SolveResult:
    """Solve ``problem`` on ``levels`` meshes (each refining the last), extrapolating area and ``H``.

    When the estimated error of the extrapolated area still exceeds ``settings.tolerance`` after
    ``levels`` levels, up to :data:`EXTRA_LEVELS` more are added (within :data:`MAX_FACES`).
    ``converged`` holds only when every level reached equilibrium, the estimate is within the tolerance and
    the inner and outer surfaces (when the problem has both) do not cross. The first level tries each of
    :data:`FIRST_LEVEL_STARTS`, then each further start mesh of ``starts`` (the same circles and volume, another
    shape: e.g. a thinner body; or a function giving them, see :data:`Starts`); ``levels[0]["start"]`` names the
    one kept.
    """
    settings = settings or SolverSettings()
    levels = levels or settings.levels
    started = time.perf_counter()
    areas, multipliers, records, history = [], [], [], []
    iterations = 0
    stable = None
    current = problem
    level = 0
    while True:
        if level:
            current = refine(current)

        def report(record, level=level):
            history.append({"level": level, **record})
            if progress is not None:
                progress("iteration", {"level": level, "levels": levels, **record})

        if level:
            current, level_result, seconds, spent = _solve_one_level(current, settings, report, should_stop,
                                                                     min_angle_deg)
            start_name = "refined"
        else:
            current, level_result, seconds, spent, start_name, stable = _solve_first_level(
                current, settings, report, should_stop, min_angle_deg, starts)
        iterations += spent
        area_now = geo.area(current.vertices, current.faces, current.tension)
        areas.append(area_now)
        multipliers.append(level_result.multiplier)
        records.append({"level": level, "vertices": len(current.vertices), "faces": len(current.faces),
                        "area": area_now, "multiplier": level_result.multiplier, "iterations": level_result.iterations,
                        "converged": level_result.converged, "start": start_name, "seconds": seconds})
        if progress is not None:
            progress("level", records[-1])
        if not level_result.converged:
            break
        level += 1
        # the tolerance decides: refine further (within a mesh budget) while the estimate misses it
        if level >= levels and _enough_levels(areas, level, levels, len(current.faces), settings.tolerance):
            break
    area_best, area_error = extrapolate(areas)
    multiplier_best, _ = extrapolate(multipliers)
    converged, reason = _verdict(level_result, areas, area_best, area_error, settings.tolerance)
    measures = _surface_measures(current)
    thickness_min = measures["extras"].get("thickness_min")
    if converged and thickness_min is not None and thickness_min < 0:  # an equilibrium, but not a shell
        converged, reason = False, f"level {len(areas) - 1}: {_crossing_reason(problem.volume, thickness_min)}"
    free_area = measures["free_area"]
    scale = area_best / areas[-1] if areas[-1] else 1.0
    V, F = current.vertices, current.faces
    return SolveResult(
        converged=converged, reason=reason, vertices=V, faces=F, face_labels=current.face_labels,
        area=float(area_best if len(areas) > 1 else areas[-1]),
        area_outer=float(free_area[OUTER] * scale), area_inner=float(free_area[INNER] * scale),
        volume=geo.volume(V, F), mean_curvature=0.5 * float(multiplier_best), mean_curvature_spread=measures["spread"],
        vertex_mean_curvature=measures["vertex_H"], iterations=iterations, seconds=time.perf_counter() - started,
        stable=stable, area_extrapolated=float(area_best) if len(areas) > 1 else None,
        target_volume=problem.volume, levels=tuple(records), history=tuple(history), **measures["extras"])


START_ATTEMPTS = 4
"""Solves :func:`closing_volume` tries at its start volume, shrinking it by :data:`START_SHRINK` after each
failure, before giving up (a box-shaped start at a volume far from its own may not converge at once)."""
START_SHRINK = 0.7
"""Factor on the start volume after a failed first solve of :func:`closing_volume`."""
CLOSING_STEP = 0.8
"""Factor per continuation step of :func:`closing_volume` while the wall is still open (20 % less volume:
small enough for each solve to start from the previous surface, large enough to bracket in a few steps)."""
UNIFORM_LOWER_MARGIN = 1.001
""":func:`uniform_volume` searches from this × the closing volume: at the closing volume itself the wall
touches (thickness 0), so its spread is not the quantity to minimise."""


def continue_volume(problem: Problem, state: tuple[np.ndarray, np.ndarray], volume: float, **kwargs):
    """One coarse solve at ``volume`` from ``state = (vertices, faces)`` (the named-volume searches).
    Equiangulation may change the connectivity, so a state is always a pair."""
    vertices, faces = state
    return solve_level(replace(problem, vertices=vertices, faces=faces, volume=volume), **kwargs)


def _state(level) -> tuple[np.ndarray, np.ndarray]:
    return level.vertices, level.faces


def _coarse_measure(problem: Problem, state, measure: str, margin: float) -> float:
    V, F = state
    problem = replace(problem, vertices=V, faces=F)
    t = wall_thickness(problem, V)
    inner = np.unique(problem.faces[problem.face_labels == INNER])
    if measure == "min":
        return float(np.nanmin(t[inner]))
    away = inner[_away_from_rings(problem, V, margin)[inner]]
    values = t[away] if len(away) else t[inner]
    return float(np.nanmax(values) - np.nanmin(values))


def _closing_start(problem: Problem, start_volume: float, smoothing_iterations: int | None = None):
    """The first solve of a closing-volume search: ``(volume, level)`` at ``start_volume`` from the problem's own
    mesh, shrunk by :data:`START_SHRINK` after each failure (at most :data:`START_ATTEMPTS`); ValueError when none
    converges. ``smoothing_iterations`` as in :func:`solver.newton.solve_level`."""
    state = (problem.vertices, problem.faces)
    volume = start_volume
    for _ in range(START_ATTEMPTS):
        level = continue_volume(problem, state, volume, smoothing_iterations=smoothing_iterations)
        if level.converged:
            break
        volume *= START_SHRINK
    if not level.converged:
        raise ValueError(f"volume {volume:g}: no equilibrium to start the closing-volume search ({level.reason})")
    return volume, level


def closing_volume(problem: Problem, *, start_volume: float, progress: Progress | None = None,
                   max_solves: int = 30, relative_tolerance: float = 1e-3) -> tuple[float, tuple[np.ndarray, np.ndarray]]:
    """The smallest volume at which the shell still spans all rings: where the inner and outer surfaces
    first touch. Continuation on the given (coarse) mesh: step the volume down until the signed minimum
    wall thickness changes sign, then bisect. Returns (volume, (vertices, faces) at that volume)."""
    volume, level = _closing_start(problem, start_volume)
    state = _state(level)
    t = _coarse_measure(problem, state, "min", 0)
    high, high_state = (volume, state) if t > 0 else (None, None)
    low = None if t > 0 else volume
    solves = 1
    factor = CLOSING_STEP
    while low is None and solves < max_solves:
        volume *= factor
        level = continue_volume(problem, state, volume)
        solves += 1
        if not level.converged:
            low = volume
            break
        state = _state(level)
        t = _coarse_measure(problem, state, "min", 0)
        if progress:
            progress("closing", {"volume": volume, "thickness_min": t})
        if t > 0:
            high, high_state = volume, state
        else:
            low = volume
    if high is None or low is None:
        raise ValueError("closing volume: the shell is closed at every volume tried; no closing volume found")
    while (high - low) > relative_tolerance * high and solves < max_solves:
        middle = 0.5 * (high + low)
        level = continue_volume(problem, high_state, middle)
        solves += 1
        t = _coarse_measure(problem, _state(level), "min", 0) if level.converged else -1.0
        if progress:
            progress("closing", {"volume": middle, "thickness_min": t})
        if level.converged and t > 0:
            high, high_state = middle, _state(level)
        else:
            low = middle
    return high, high_state


ESTIMATE_SMOOTHING_ITERATIONS = 5
"""Averaging iterations of each solve of :func:`closing_volume_estimate`: averaging until the mesh stops moving (the
default, :data:`solver.newton.SMOOTHING_ITERATIONS`) is what makes a solve cost ~30 iterations instead of 7-13; the
estimate needs the sign of the minimum wall, not a relaxed mesh. Measured on six 20/25 rings (80 mm, coarse mesh): at
61.4 ml from the box start 13 iterations instead of 32, minimum wall 3.19 instead of 3.23 mm; each continued solve 7-8
iterations instead of 27-33."""
ESTIMATE_MAX_SHRINK = 0.5
"""A secant step of :func:`closing_volume_estimate` before the closing volume is bracketed lowers the volume by at
most this factor (the minimum wall is nearly linear in the volume, but a continued solve should start near its
answer)."""


ESTIMATE_NUDGE = 0.25
"""Once :func:`closing_volume_estimate` has a bracket, it solves at the secant's zero moved by this × the tolerance
toward the end it kept last (the side the zero was not approached from): the secant on the nearly linear minimum
wall is accurate to far less than that, so the next solve lands on the other side of the zero and closes the
bracket, where an unmoved secant would approach the zero from one side only."""


def _nudged(zero: float | None, low: float, high: float, nudge: float, kept: str | None) -> float:
    """The next volume of a bracketed :func:`closing_volume_estimate`: ``zero`` moved by ``nudge`` toward the end
    ``kept`` last (at most half way there); the bracket's middle when ``zero`` is None or outside it.

        >>> _nudged(50.0, 40.0, 60.0, 1.0, "high"), _nudged(50.0, 40.0, 60.0, 1.0, "low"), _nudged(None, 40.0, 60.0, 1.0, "low")
        (51.0, 49.0, 50.0)
    """
    if zero is None or not low < zero < high:
        return 0.5 * (low + high)
    return min(zero + nudge, 0.5 * (zero + high)) if kept == "high" else max(zero - nudge, 0.5 * (zero + low))


def _secant_zero(a: tuple[float, float], b: tuple[float, float]) -> float | None:
    """Where the line through the points ``(volume, wall)`` ``a`` and ``b`` has a zero wall (None when flat).

        >>> _secant_zero((60.0, 3.0), (50.0, 2.0))
        30.0
    """
    (va, ta), (vb, tb) = a, b
    return None if ta == tb else vb - tb * (va - vb) / (ta - tb)


def closing_volume_estimate(problem: Problem, *, start_volume: float, relative_tolerance: float = 1e-2,
                            max_solves: int = 12) -> float:
    """The closing volume of :func:`closing_volume` to ``relative_tolerance``, for a message ("about …"): the same
    continuation on the given (coarse) mesh and the same bracket, returning the smallest volume found whose walls
    are apart, but each next volume is where the secant through the last two minimum walls is zero (once bracketed,
    through the bracket's ends, :data:`ESTIMATE_NUDGE`) instead of a fixed step then bisection, and each solve
    averages the mesh :data:`ESTIMATE_SMOOTHING_ITERATIONS` times only. Measured on six 20/25 rings (80 mm, coarse
    mesh): 5 solves of 42 iterations in all instead of 9 of 170, 32238 against :func:`closing_volume`'s 32195 mm³
    (each bracketed to 1 %). ValueError as there::

        >>> closing_volume_estimate(brick_problem, start_volume=61440.0)        # doctest: +SKIP
    """
    volume, level = _closing_start(problem, start_volume, ESTIMATE_SMOOTHING_ITERATIONS)
    high = (volume, _coarse_measure(problem, _state(level), "min", 0), _state(level))
    if high[1] <= 0:
        raise ValueError("closing volume: the shell is closed at every volume tried; no closing volume found")
    previous, low, kept = None, None, None  # the point before high; the bracket's lower end; the end kept last
    for _ in range(max_solves - 1):
        if low is not None and high[0] - low[0] <= relative_tolerance * high[0]:
            break
        if low is None:
            guess = _secant_zero(previous[:2], high[:2]) if previous is not None else None
            guess = CLOSING_STEP * high[0] if guess is None else guess
            guess = min(max(guess, ESTIMATE_MAX_SHRINK * high[0]), CLOSING_STEP * high[0])
        else:
            guess = _secant_zero(low[:2], high[:2]) if low[1] is not None else None
            guess = _nudged(guess, low[0], high[0], ESTIMATE_NUDGE * relative_tolerance * high[0], kept)
        level = continue_volume(problem, high[2], guess, smoothing_iterations=ESTIMATE_SMOOTHING_ITERATIONS)
        wall = _coarse_measure(problem, _state(level), "min", 0) if level.converged else None
        if wall is not None and wall > 0:
            previous, high, kept = high, (guess, wall, _state(level)), "low"
        else:
            low, kept = (guess, wall), "high"
    if low is None:
        raise ValueError("closing volume: the shell is closed at every volume tried; no closing volume found")
    return high[0]


def uniform_volume(problem: Problem, *, closing: float, closing_state: tuple[np.ndarray, np.ndarray], margin: float,
                   progress: Progress | None = None, upper_factor: float = 3.0,
                   solves: int = 14) -> tuple[float, tuple[np.ndarray, np.ndarray]]:
    """The volume of the most even wall: golden-section search of the thickness spread away from the
    rings, between the closing volume and ``upper_factor`` times it (coarse mesh)."""
    cache: dict[float, tuple[float, tuple]] = {}
    current = {"state": closing_state}

    def spread(volume: float) -> float:
        if volume not in cache:
            level = continue_volume(problem, current["state"], volume)
            if not level.converged:
                cache[volume] = (math.inf, current["state"])
            else:
                current["state"] = _state(level)
                cache[volume] = (_coarse_measure(problem, current["state"], "spread", margin), current["state"])
            if progress:
                progress("uniform", {"volume": volume, "spread": cache[volume][0]})
        return cache[volume][0]

    golden = (math.sqrt(5) - 1) / 2
    a, b = closing * UNIFORM_LOWER_MARGIN, closing * upper_factor
    c, d = b - golden * (b - a), a + golden * (b - a)
    for _ in range(solves):
        if spread(c) < spread(d):
            b, d = d, c
            c = b - golden * (b - a)
        else:
            a, c = c, d
            d = a + golden * (b - a)
    best = min(cache, key=lambda v: cache[v][0])
    return best, cache[best][1]


CONTINUATION_SMOOTHING_ITERATIONS = 5
"""Averaging iterations at the start of each :func:`continue_radii` step: the mesh was relaxed at the last step
and only the triangles at the moved rims need it again; the default (:data:`SMOOTHING_ITERATIONS`, until the
averaging stops moving) costs a second per coarse step."""


def continue_radii(problem: Problem, radii: Sequence[float], steps: int, settings: SolverSettings | None = None, *,
                   should_stop: Callable[[], bool] | None = None,
                   min_angle_deg: float = 0.5) -> tuple[Problem, LevelResult]:
    """Continuation in the circle radii on one (coarse) mesh: the first level of ``problem`` (every start of
    :data:`FIRST_LEVEL_STARTS`), then its circles stepped linearly to ``radii`` in ``steps`` steps, each step a
    plain level from the last equilibrium (:func:`solver.shapes.with_circle_radii` moves the pinned and wetted
    vertices). Returns the problem at the last equilibrium reached (at ``radii`` when every step converged) and
    that level's result; a failed step is not converged, its reason naming the step and the radii::

        >>> wide = shapes.catenoid(radius=1.2, height=1.0, edge=0.3)                      # doctest: +SKIP
        >>> problem, level = continue_radii(wide, [1.0, 1.0], steps=4)                     # doctest: +SKIP
    """
    from solver.shapes import with_circle_radii

    settings = settings or SolverSettings()
    current, level, *_ = _solve_first_level(problem, settings, lambda record: None, should_stop, min_angle_deg)
    if not level.converged:
        return current, replace(level, reason=f"the widened start: {level.reason}")
    start = [circle.radius for circle in problem.circles]
    for k in range(1, steps + 1):
        step = [r0 + k / steps * (r1 - r0) for r0, r1 in zip(start, radii)]
        moved, trial = solve_level_adaptive(with_circle_radii(current, step), max_iterations=settings.max_iterations,
                                            should_stop=should_stop, min_angle_deg=min_angle_deg, flips=True,
                                            max_remeshes=0, smoothing_iterations=CONTINUATION_SMOOTHING_ITERATIONS,
                                            pinch_angle_deg=PINCH_ANGLE_DEG)
        crossing = _walls_cross(moved, moved.vertices) if trial.converged else None
        if not trial.converged or crossing is not None:
            why = trial.reason if crossing is None else _crossing_reason(problem.volume, crossing)
            return current, replace(trial, converged=False,
                                    reason=f"radius continuation step {k}/{steps} (radii {_radii_text(step)}): {why}")
        current, level = moved, trial
    return current, level


def _radii_text(radii: Sequence[float]) -> str:
    """The range of a step's radii, for a reason: ``"15.5-20.5"``."""
    return f"{min(radii):.4g}-{max(radii):.4g}"

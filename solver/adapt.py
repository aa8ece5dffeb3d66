"""Remeshing to a target edge length: edge splits, edge collapses, flips and tangential smoothing.

Pure functions on a :class:`~solver.problem.Problem` (Botsch–Kobbelt style incremental remeshing, kept
inside the solver's constraints)::

    >>> from solver import shapes
    >>> p = shapes.catenoid(radius=1.0, height=1.0, edge=0.3)
    >>> q = remesh(p, target=0.15)
    >>> from solver.problem import check_mesh
    >>> check_mesh(q, 1e-12)         # circle vertices on their circles, manifold, oriented
    >>> bool(len(q.faces) > len(p.faces))
    True

Rules that keep the problem's meaning:

* An edge is split (longer than ``4/3·target``) when it is interior to one free surface, runs along a
  pinning circle (the new vertex goes *exactly* onto the circle at the mid angle, as in
  :func:`solver.refine.refine`, and is pinned), or runs along a sliding boundary on a plane (the new
  vertex slides on that plane). Edges inside fixed (tension-0) facets are never split otherwise.
* An edge is collapsed (shorter than ``4/5·target``) only inside one free surface (every face around the
  removed vertex free and of one label). A pinned or fixed vertex never moves: a free neighbour collapses
  onto it; two constrained vertices are never merged, except two vertices sliding on one plane along
  their boundary (merged at the midpoint, which lies on the plane). A collapse is refused when it would
  break the link condition (a non-manifold edge or a duplicated face), flip or crush a face normal, or
  create an edge longer than ``4/3·target``.
* Flips (:func:`solver.remesh.equiangulate`) and tangential vertex averaging
  (:func:`solver.newton.tangential_smoothing`) follow.

Orientation is kept by construction (faces are rewritten with their vertex order), and the per-vertex
arrays (``fixed``, ``vertex_circle``, ``vertex_angle``, ``vertex_plane``) follow every vertex.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from solver import geometry as geo
from solver.problem import Problem
from solver.remesh import equiangulate

SPLIT_RATIO = 4.0 / 3.0
"""Edges longer than this many target lengths are split (Botsch–Kobbelt: 4/3 and 4/5 keep a split or a
collapse from creating an edge that the other rule would undo)."""
COLLAPSE_RATIO = 4.0 / 5.0
"""Edges shorter than this many target lengths are collapsed where the rules allow."""
EDIT_PASSES = 12
"""Passes of :func:`split_long_edges` / :func:`collapse_short_edges` at most; each pass edits every candidate
edge whose faces no earlier edit of that pass touched, so a few passes finish and the bound only stops a loop."""
COLLAPSE_MIN_AREA = 1e-12
"""A collapse is refused when a changed face would keep less than this × target² of doubled area (crushed)."""
COLLAPSE_MAX_TURN_COS = 0.5
"""... or when a changed face's normal would turn by more than 60° (cosine below this: a flip or a fold)..."""
COLLAPSE_MIN_ANGLE_DEG = 5.0
"""... or when a changed face would get an angle below this (degrees) and worse than it had."""
MIN_APEX_FACES = 4
"""... or when an apex of the collapsed edge has fewer faces than this: a collapse takes two of them, and a
vertex left with two faces carries a doubled (back-to-back) face."""


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class _Mesh:
    """Mutable lists for incremental edits; faces may be tombstoned (None) and compacted at the end."""

    def __init__(self, problem: Problem):
        # plain Python values through ``tolist`` (the same numbers as converting element by element, many times faster)
        self.V: list[tuple[float, float, float]] = list(map(tuple, np.asarray(problem.vertices, float).tolist()))
        self.F = np.asarray(problem.faces, np.int64).tolist()
        self.label = np.asarray(problem.face_labels, np.int64).tolist()
        self.fixed = np.asarray(problem.fixed, bool).tolist()
        self.circle = np.asarray(problem.vertex_circle, np.int64).tolist()
        self.angle = np.asarray(problem.vertex_angle, float).tolist()
        self.plane = np.asarray(problem.vertex_plane, np.int64).tolist()
        self.free_label = {k: v > 0 for k, v in zip(self.label, np.asarray(problem.tension, float).tolist())}
        self.circles = problem.circles
        self.vf: list[set[int]] = [set() for _ in self.V]
        self.clock = 0  # edits so far; version[v]: the clock at the last edit touching v (its place or faces)
        self.version = [0] * len(self.V)
        for i, f in enumerate(self.F):
            for v in f:
                self.vf[v].add(i)

    # --- queries ---------------------------------------------------------------------------------
    def edge_faces(self, a: int, b: int) -> list[int]:
        return [f for f in self.vf[a] if b in self.F[f]]

    def neighbours(self, a: int) -> set[int]:
        out = set()
        for f in self.vf[a]:
            out.update(self.F[f])
        out.discard(a)
        return out

    def is_free_face(self, f: int) -> bool:
        return self.free_label[self.label[f]]

    def edge_lengths(self) -> list[tuple[float, tuple[int, int]]]:
        """Every edge of the live faces once: (length, (low vertex, high vertex))."""
        live = np.array([corners for corners in self.F if corners is not None], np.int64).reshape(-1, 3)
        E = geo.edges_unique(live) if len(live) else np.zeros((0, 2), np.int64)
        V = np.asarray(self.V, float)
        lengths = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
        return list(zip(lengths.tolist(), map(tuple, E.tolist())))

    def length(self, a: int, b: int) -> float:
        return _distance(self.V[a], self.V[b])

    def touch(self, vertices) -> None:
        """Record an edit of ``vertices`` (moved, or a face of theirs changed)."""
        self.clock += 1
        for v in vertices:
            self.version[v] = self.clock

    def changed_since(self, a: int, b: int, clock: int) -> bool:
        """Whether anything an edit of edge (a, b) looks at — the two vertices, their neighbours, hence every
        face around them and those faces' corners — was edited after ``clock``."""
        return any(self.version[v] > clock for v in (self.neighbours(a) | self.neighbours(b) | {a, b}))

    def constrained(self, v: int) -> bool:
        return self.fixed[v] or self.circle[v] >= 0 or self.plane[v] >= 0

    # --- edits -----------------------------------------------------------------------------------
    def add_vertex(self, x, fixed=False, circle=-1, angle=0.0, plane=-1) -> int:
        self.V.append(tuple(float(c) for c in x))
        self.fixed.append(bool(fixed))
        self.version.append(self.clock)
        self.circle.append(int(circle))
        self.angle.append(float(angle))
        self.plane.append(int(plane))
        self.vf.append(set())
        return len(self.V) - 1

    def set_face(self, f: int, corners: list[int]) -> None:
        self.touch(self.F[f] + corners)
        for v in self.F[f]:
            self.vf[v].discard(f)
        self.F[f] = corners
        for v in corners:
            self.vf[v].add(f)

    def add_face(self, corners: list[int], label: int) -> int:
        self.touch(corners)
        self.F.append(corners)
        self.label.append(label)
        for v in corners:
            self.vf[v].add(len(self.F) - 1)
        return len(self.F) - 1

    def remove_face(self, f: int) -> None:
        self.touch(self.F[f])
        for v in self.F[f]:
            self.vf[v].discard(f)
        self.F[f] = None

    def problem(self, template: Problem) -> Problem:
        used = sorted({v for f in self.F if f is not None for v in f})
        index = -np.ones(len(self.V), np.int64)
        index[used] = np.arange(len(used))
        keep = [i for i, f in enumerate(self.F) if f is not None]
        F = index[np.array([self.F[i] for i in keep], np.int64)] if keep else np.zeros((0, 3), np.int64)
        return replace(template, vertices=np.array([self.V[i] for i in used], float).reshape(-1, 3), faces=F,
                       face_labels=np.array([self.label[i] for i in keep], template.face_labels.dtype),
                       fixed=np.array([self.fixed[i] for i in used], bool),
                       vertex_circle=np.array([self.circle[i] for i in used], template.vertex_circle.dtype),
                       vertex_angle=np.array([self.angle[i] for i in used], float),
                       vertex_plane=np.array([self.plane[i] for i in used], template.vertex_plane.dtype))


def _edge_kind(m: _Mesh, a: int, b: int, faces: list[int]) -> str | None:
    """'interior' (inside one free surface), 'circle' (along a pinning circle), 'plane' (along a sliding
    boundary), or None (inside fixed facets, or anything else: left alone)."""
    labels = {m.label[f] for f in faces}
    boundaryish = len(faces) == 1 or len(labels) > 1
    if boundaryish and m.circle[a] >= 0 and m.circle[a] == m.circle[b]:
        return "circle"
    if boundaryish and m.plane[a] >= 0 and m.plane[a] == m.plane[b] and any(m.is_free_face(f) for f in faces):
        return "plane"
    if len(faces) == 2 and len(labels) == 1 and all(m.is_free_face(f) for f in faces):
        return "interior"
    return None


def _split(m: _Mesh, a: int, b: int, kind: str, faces: list[int]) -> int:
    if kind == "circle":
        c = m.circle[a]
        start = m.angle[a]
        theta = start + 0.5 * _wrap(m.angle[b] - start)
        new = m.add_vertex(m.circles[c].point(theta), fixed=True, circle=c, angle=theta)
    elif kind == "plane":
        new = m.add_vertex(_midpoint(m.V[a], m.V[b]), plane=m.plane[a])
    else:
        new = m.add_vertex(_midpoint(m.V[a], m.V[b]))
    for f in faces:
        corners = m.F[f]
        k = corners.index(a)
        # rotate so that the edge is (p, q) with r opposite, in the face's own order
        p, q, r = corners[k], corners[(k + 1) % 3], corners[(k + 2) % 3]
        if q != b:  # the edge is (r, p) in this face's order: rotate once more
            p, q, r = r, p, q
        m.set_face(f, [p, new, r])
        m.add_face([new, q, r], m.label[f])
    return new


def split_long_edges(problem: Problem, target: float, ratio: float = SPLIT_RATIO) -> tuple[Problem, int]:
    """Split every splittable edge longer than ``ratio·target`` (longest first, repeatedly)."""
    m = _Mesh(problem)
    total = 0
    for _ in range(EDIT_PASSES):
        candidates = [(length, key) for length, key in m.edge_lengths() if length > ratio * target]
        if not candidates:
            break
        candidates.sort(reverse=True)
        touched: set[int] = set()
        done = 0
        for _length, (a, b) in candidates:
            faces = m.edge_faces(a, b)
            if touched.intersection(faces):
                continue
            kind = _edge_kind(m, a, b, faces)
            if kind is None:
                continue
            touched.update(faces)
            new = _split(m, a, b, kind, faces)
            touched.update(m.vf[new])
            done += 1
        total += done
        if done == 0:
            break
    return m.problem(problem), total


Point = tuple[float, float, float]


def _sub(p: Point, q: Point) -> Point:
    return (p[0] - q[0], p[1] - q[1], p[2] - q[2])


def _dot(p: Point, q: Point) -> float:
    return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]


def _distance(p: Point, q: Point) -> float:
    dx, dy, dz = p[0] - q[0], p[1] - q[1], p[2] - q[2]  # _dot(_sub(p, q), _sub(p, q)) spelled out (same rounding)
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def _midpoint(p: Point, q: Point) -> Point:
    return (0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1]), 0.5 * (p[2] + q[2]))


def _face_normal(x: Sequence[Point]) -> Point:
    """The (unnormalised) normal of a triangle of three points, in plain floats: the mesh edits test a few
    faces at a time, where numpy's per-call overhead is many times the arithmetic."""
    u, w = _sub(x[1], x[0]), _sub(x[2], x[0])
    return (u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0])


def _min_angle(x: Sequence[Point]) -> float:
    """The smallest angle (radians) of a triangle of three points; 0 when an edge has zero length. In plain floats
    with each edge vector formed once (``p - q`` is exactly ``-(q - p)``, so the angle at every corner rounds as
    when each corner forms its own two edges)."""
    (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = x
    ax, ay, az = x1 - x0, y1 - y0, z1 - z0
    bx, by, bz = x2 - x0, y2 - y0, z2 - z0
    cx, cy, cz = x2 - x1, y2 - y1, z2 - z1
    la, lb, lc = (math.sqrt(ax * ax + ay * ay + az * az), math.sqrt(bx * bx + by * by + bz * bz),
                  math.sqrt(cx * cx + cy * cy + cz * cz))
    if la == 0 or lb == 0 or lc == 0:
        return 0.0
    cosines = ((ax * bx + ay * by + az * bz) / (la * lb), -(cx * ax + cy * ay + cz * az) / (lc * la),
               (bx * cx + by * cy + bz * cz) / (lb * lc))
    return min(math.pi, *(math.acos(max(-1.0, min(1.0, c))) for c in cosines))


def _try_collapse(m: _Mesh, a: int, b: int, target: float, max_length: float) -> bool:
    """Collapse edge (a, b), removing one endpoint. Returns False (mesh unchanged) when refused."""
    faces = m.edge_faces(a, b)
    if len(faces) != 2:
        return False
    kind = _edge_kind(m, a, b, faces)
    ca, cb = m.constrained(a), m.constrained(b)
    if kind == "interior":
        if ca and cb:
            return False
        if ca:  # b goes onto a
            keep, gone, x = a, b, m.V[a]
        elif cb:
            keep, gone, x = b, a, m.V[b]
        else:
            keep, gone, x = a, b, _midpoint(m.V[a], m.V[b])
    else:
        return False
    # every face around the removed vertex (and around the kept one, if it moves) is one free surface
    movers = [gone] if x == m.V[keep] else [gone, keep]
    for v in movers:
        if m.constrained(v) and v == gone:
            return False
        if not all(m.is_free_face(f) and m.label[f] == m.label[faces[0]] for f in m.vf[v]):
            return False
    # link condition: the common neighbours are exactly the two apexes
    apexes = {next(v for v in m.F[f] if v != a and v != b) for f in faces}
    if len(apexes) != 2 or (m.neighbours(a) & m.neighbours(b)) != apexes:
        return False
    # a vertex of degree 3 would be left with a doubled face
    for c in apexes:
        if len(m.vf[c]) < MIN_APEX_FACES:
            return False
    # no edge longer than the split threshold, no flipped or crushed faces: every changed face must pass every test,
    # so the cheap length test runs over all of them first (it refuses most of the collapses that are refused)
    changed = [(f, [x if v in (a, b) else m.V[v] for v in m.F[f]]) for f in (m.vf[a] | m.vf[b]) - set(faces)]
    for _, new in changed:
        if any(_distance(new[k], new[(k + 1) % 3]) > max_length for k in range(3)):
            return False
    for f, new in changed:
        old = [m.V[v] for v in m.F[f]]
        n0, n1 = _face_normal(old), _face_normal(new)
        l0, l1 = math.sqrt(_dot(n0, n0)), math.sqrt(_dot(n1, n1))
        if l1 <= COLLAPSE_MIN_AREA * target * target or _dot(n0, n1) < COLLAPSE_MAX_TURN_COS * l0 * l1:
            return False
        new_angle = _min_angle(new)
        if new_angle < math.radians(COLLAPSE_MIN_ANGLE_DEG) and new_angle < _min_angle(old):
            return False
    for f in faces:
        m.remove_face(f)
    for f in list(m.vf[gone]):
        m.set_face(f, [keep if v == gone else v for v in m.F[f]])
    m.V[keep] = x
    m.touch([keep])
    return True


def collapse_short_edges(problem: Problem, target: float, ratio: float = COLLAPSE_RATIO,
                         max_ratio: float = SPLIT_RATIO) -> tuple[Problem, int]:
    """Collapse edges shorter than ``ratio·target`` where the rules allow (shortest first, repeatedly). An edge
    refused in one pass is tried again in the next only when its neighbourhood was edited since (the rules read
    nothing else, so the result is the same as trying every edge every pass, at a fraction of the cost)."""
    m = _Mesh(problem)
    total = 0
    refused: dict[tuple[int, int], int] = {}
    for _ in range(EDIT_PASSES):
        candidates = [(length, key) for length, key in m.edge_lengths() if length < ratio * target]
        if not candidates:
            break
        candidates.sort()
        done = 0
        for _length, (a, b) in candidates:
            if not m.vf[a] or not m.vf[b] or not m.edge_faces(a, b):
                continue  # an endpoint went away earlier in this pass
            if m.length(a, b) >= ratio * target:
                continue
            if (a, b) in refused and not m.changed_since(a, b, refused[(a, b)]):
                continue  # refused before, and nothing it depends on has changed
            if _try_collapse(m, a, b, target, max_ratio * target):
                done += 1
            else:
                refused[(a, b)] = m.clock
        total += done
        if done == 0:
            break
    return m.problem(problem), total


def mesh_quality(problem: Problem, V: np.ndarray | None = None) -> dict:
    """Smallest angle (deg) over free faces and the spread of free edge lengths (longest / shortest)."""
    V = problem.vertices if V is None else V
    F = problem.faces[problem.tension > 0]
    if len(F) == 0:
        return {"min_angle": 90.0, "edge_spread": 1.0, "edge_min": 0.0, "edge_max": 0.0}
    angle, _ = geo.triangle_quality(V, F)
    E = geo.edges_unique(F)
    lengths = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    return {"min_angle": angle, "edge_spread": float(lengths.max() / max(lengths.min(), 1e-300)),
            "edge_min": float(lengths.min()), "edge_max": float(lengths.max())}


def remesh(problem: Problem, target: float, *, iterations: int = 3, smoothing_passes: int = 5) -> Problem:
    """Split long edges, collapse short ones, equiangulate and smooth tangentially, ``iterations`` times.

    The returned problem has the same circles, planes, volume target and labels; the vertex positions
    of pinned and fixed vertices are unchanged, so the fixed facets and the pinning circles are exact."""
    from solver.newton import tangential_smoothing, vertex_adjacency

    for _ in range(iterations):
        problem, _ = split_long_edges(problem, target)
        problem, _ = collapse_short_edges(problem, target)
        F, _ = equiangulate(problem.vertices, problem.faces, problem.face_labels, problem.tension)
        problem = replace(problem, faces=F)
        V = problem.vertices
        adjacency = vertex_adjacency(problem.faces, len(V))
        for _ in range(smoothing_passes):
            V = tangential_smoothing(problem, V, adjacency=adjacency)
        problem = problem.with_vertices(V)
    return problem


# --- remeshing inside a solve --------------------------------------------------------------------------

REMESH_ANGLE_DEG = 15.0
"""A level is remeshed when the smallest angle of its free faces drops below this (or below 0.7 × what the
last remesh achieved, when the rings' fixed vertices keep it lower)."""
REMESH_SPREAD = 2.5
"""... or when a free edge grows beyond this many target lengths or shrinks below 1 / this."""
REMESH_FLOOR_FACTOR = 0.7
"""After a remesh the angle trigger drops to this × the smallest angle the remesh reached (when that is below
:data:`REMESH_ANGLE_DEG`): what remeshing cannot improve (triangles on the rings) must not trigger it again."""
REMESH_SPREAD_MARGIN = 1.2
"""... and the edge-length trigger widens to this × the spread the remesh left."""
MAX_REMESHES = 12
"""Remeshes per level; a level that still degenerates after them is reported as not converged."""


def free_edge_length(problem: Problem, V: np.ndarray | None = None) -> float:
    """Mean length of the edges of the free (tension > 0) faces."""
    V = problem.vertices if V is None else V
    F = problem.faces[problem.tension > 0]
    E = geo.edges_unique(F if len(F) else problem.faces)
    return float(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean())


def _quality_check(problem: Problem, target: float, angle_floor: float, spread: float):
    """``remesh_check`` for :func:`solver.newton.solve_level` (connectivity may change by flips: use F).

    Triggers when the smallest free angle drops below ``angle_floor``, or a free edge leaves
    ``[lo, hi]`` with ``lo = min(target / spread, ½ shortest starting edge)`` and ``hi = max(spread · target,
    1.5 × longest starting edge)``: what the start already had (short edges along fine rings) does not count."""
    free_labels = np.unique(problem.face_labels[problem.tension > 0])
    start = mesh_quality(problem)
    low = min(target / spread, 0.5 * start["edge_min"])
    high = max(spread * target, 1.5 * start["edge_max"])

    def check(V: np.ndarray, F: np.ndarray) -> bool:
        free = F[np.isin(problem.face_labels, free_labels)] if len(F) == len(problem.face_labels) else F
        angle, _ = geo.triangle_quality(V, free)
        if not np.isfinite(angle) or angle < angle_floor:
            return True
        x = V[free]  # every interior edge twice: harmless for its extremes, and no edge table to build
        lengths = np.linalg.norm(x - np.roll(x, 1, axis=1), axis=2)
        return bool(lengths.max() > high or lengths.min() < low)

    return check


def solve_level_adaptive(problem: Problem, *, target: float | None = None, max_remeshes: int = MAX_REMESHES,
                         angle_deg: float = REMESH_ANGLE_DEG, spread: float = REMESH_SPREAD,
                         pinch_angle_deg: float | None = None, **kwargs):
    """:func:`solver.newton.solve_level` with remeshing to ``target`` (default: the starting mean free edge)
    whenever the mesh degenerates or gets stretched, then the level continues on the new mesh.

    Returns ``(problem, level)``: the (possibly remeshed) problem at the level's final vertices, and a
    LevelResult whose iterations, history and seconds cover every attempt. A surface that really pinches
    off keeps degenerating; after ``max_remeshes`` remeshes the level is reported as not converged with
    the last reason. Once no remesh is left, a smallest free angle below ``pinch_angle_deg`` (when given, and
    above ``min_angle_deg``) already counts as degenerated (see ``solver.solve.PINCH_ANGLE_DEG``)."""
    from solver.newton import REMESH_REASON, LevelResult, solve_level

    target = target or free_edge_length(problem)
    history: list[dict] = []
    iterations, seconds, remeshes = 0, 0.0, 0
    angle_floor, edge_spread = angle_deg, spread
    min_angle_deg = kwargs.pop("min_angle_deg", 0.5)
    callback = kwargs.pop("callback", None)
    while True:
        check = None if remeshes >= max_remeshes else _quality_check(problem, target, angle_floor, edge_spread)

        def report(record, offset=iterations, remeshes=remeshes):
            record = {**record, "iteration": record["iteration"] + offset, "remeshes": remeshes}
            history.append(record)
            if callback is not None:
                callback(record)

        floor = min_angle_deg if check is not None or pinch_angle_deg is None else max(min_angle_deg, pinch_angle_deg)
        level = solve_level(problem, callback=report, remesh_check=check, min_angle_deg=floor, **kwargs)
        iterations += level.iterations
        seconds += level.seconds
        problem = replace(problem, vertices=level.vertices, faces=level.faces)
        degenerated = level.reason.startswith("mesh degenerated")
        if level.converged or not (level.reason == REMESH_REASON or degenerated) or remeshes >= max_remeshes:
            reason = level.reason
            if level.reason == REMESH_REASON:
                reason = "mesh still degenerating after remeshing"
            if remeshes and not level.converged:
                reason = f"{reason} (after {remeshes} remeshes)"
            return problem, LevelResult(vertices=level.vertices, faces=level.faces, multiplier=level.multiplier,
                                        iterations=iterations, converged=level.converged, reason=reason,
                                        history=tuple(history), seconds=seconds)
        started = time.perf_counter()
        problem = remesh(problem, target)
        remeshes += 1
        seconds += time.perf_counter() - started
        quality = mesh_quality(problem)
        # what the remesh could not improve (triangles on fixed rings) must not trigger it again at once
        angle_floor = min(angle_deg, REMESH_FLOOR_FACTOR * quality["min_angle"])
        edge_spread = max(spread, REMESH_SPREAD_MARGIN * quality["edge_max"] / target,
                          REMESH_SPREAD_MARGIN * target / max(quality["edge_min"], 1e-300))

"""Starting meshes for classic problems: catenoid, liquid bridge, free drop, Schwarz P cell, and bodies on
rings lying on the faces of a box (the shell and sheet bodies of a LiquiBrick).

Each builder returns a :class:`~solver.problem.Problem`; ``edge`` is the target edge length::

    >>> p = catenoid(radius=1.0, height=1.0, edge=0.3)
    >>> p.volume is None and bool(p.vertex_circle.max() == 1)
    True
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import triangle
from scipy.spatial import cKDTree

from solver.problem import Circle, Plane, Problem
from solver.result import CLOSURE, INNER, OUTER, WETTED

MERGE_TOLERANCE = 1e-9
"""Vertices of two pieces closer than this × the problem's scale are one vertex (pieces share exact copies of
their seam points; round-off only)."""
SEGMENT_SLACK = 1e-9
"""A length that is a whole number of edges up to round-off gets that many segments, not one more."""
MIN_CIRCLE_SEGMENTS = 8
"""A pinning circle gets at least this many segments, however coarse the edge: fewer would make the polygon's
area and perimeter too far from the circle's (8 segments: 10 % area) for the first level to be a shape."""
MIN_FACE_EDGE_SEGMENTS = 2
"""A box face's side is split in at least this many segments (one would leave no interior vertex)."""
TRIANGLE_MIN_ANGLE_DEG = 28
"""``triangle``'s quality bound for face meshes (its ``q``; below ~33° it always terminates): well-shaped
starting triangles keep the first level from remeshing at once."""
TRIANGLE_AREA_FACTOR = 0.45
"""Largest triangle area of a face mesh, × edge²: an equilateral triangle of side ``edge`` has 0.433 edge², so
the mesh's mean edge comes out near ``edge``."""
OUTSIDE_SEED_FRACTION = 0.999
"""The region seed of a face's free part sits this far (× half side) towards a corner: inside the square,
outside every ring (rings keep ``edge_margin`` from the edges)."""
DEFAULT_EDGE_FRACTION = 0.1
"""Edge of :func:`box_rings` when none is given, × the box side."""
INSET_FRACTION = 0.5
"""The inset box of :func:`box_rings` sits half-way between the box face and the widest tunnel's reach:
room for the tunnels on either side."""
THIN_INSET_FRACTIONS = (0.3,)
"""Insets (× the room between face and tunnel reach) of the further starts a brick solve tries when the default
start (:data:`INSET_FRACTION`) fails at the first level: a thinner body, whose own volume (about 2.5× of 60 ml on
an 80 mm brick, against 3.5× for the default) leaves the first level less volume to shed. Measured (80 mm bricks,
coarse level): campaign brick 03 pinches off from 0.5 and converges from every inset in 0.09-0.38; campaign brick
14 crosses its walls from 0.09-0.18 and by 0.12 mm from 0.5, by 0.05 mm from 0.3 (Evolver: a 0.03 mm wall); six
15.25/20.25 rings at 60 ml pinch off from 0.3 and 0.5 and converge from 0.15, but the radius continuation reaches
them too, and each further start adds ~1.5 s of CPU to a refusal, so 0.15 is not tried."""
CORNER_POWER = 4.0
"""Exponent of the superellipsoid ``Σ|x|^p = h^p`` the box starts are rounded onto (p = 2 a sphere, p → ∞ the
box): 4 rounds corners and edges while leaving the face centres, where the rings are, nearly flat."""
DROP_SQUASH = (1.3, 1.0, 0.8)
"""Axis factors of :func:`free_drop`'s start: a squashed sphere, so that the solver has work to do."""
DROP_SUBDIVISION_MARGIN = 1.1
"""Icosphere subdivisions of :func:`free_drop`: enough for edges of ``edge`` on a sphere 1.1 × the drop radius."""
P_TRACE_RADIUS = 0.245
"""Radius (× cell side) of the Schwarz P surface's trace on a cell face, the tunnel radius of its start."""
P_PROJECTION_STEPS = 30
"""Newton steps of :func:`_onto_p_level_set` onto the level set (quadratic: round-off in a handful)."""
P_REPROJECTION_STEPS = 3
"""Newton steps after each averaging pass (the vertices moved only a little off the level set)."""
P_SMOOTHING_PASSES = 200
"""Averaging passes of :func:`schwarz_p_cell`'s start (an even mesh on the level set)."""


@dataclass
class _Piece:
    """Vertices with per-vertex constraint data, and labelled faces, to be merged with others."""

    V: np.ndarray
    F: np.ndarray
    label: np.ndarray
    circle: np.ndarray
    angle: np.ndarray
    fixed: np.ndarray
    plane: np.ndarray


def _piece(V, F, label, circle=None, angle=None, fixed=None, plane=None) -> _Piece:
    n = len(V)
    return _Piece(np.asarray(V, float), np.asarray(F, np.int64), np.full(len(F), label) if np.isscalar(label) else label,
                  np.full(n, -1) if circle is None else circle, np.zeros(n) if angle is None else angle,
                  np.zeros(n, bool) if fixed is None else fixed, np.full(n, -1) if plane is None else plane)


def _merge(pieces: Sequence[_Piece], tolerance: float) -> tuple[np.ndarray, ...]:
    V = np.concatenate([p.V for p in pieces])
    offsets = np.cumsum([0] + [len(p.V) for p in pieces])
    F = np.concatenate([p.F + o for p, o in zip(pieces, offsets)])
    label = np.concatenate([p.label for p in pieces])
    circle = np.concatenate([p.circle for p in pieces])
    angle = np.concatenate([p.angle for p in pieces])
    fixed = np.concatenate([p.fixed for p in pieces])
    plane = np.concatenate([p.plane for p in pieces])
    pairs = cKDTree(V).query_pairs(tolerance, output_type="ndarray")
    representative = np.arange(len(V))
    for a, b in sorted(map(tuple, np.sort(pairs, axis=1))):
        ra, rb = representative[a], representative[b]
        while representative[ra] != ra:
            ra = representative[ra]
        while representative[rb] != rb:
            rb = representative[rb]
        if ra != rb:
            representative[max(ra, rb)] = min(ra, rb)
    for i in range(len(V)):
        r = i
        while representative[r] != r:
            r = representative[r]
        representative[i] = r
    keep = np.unique(representative)
    index = np.full(len(V), -1)
    index[keep] = np.arange(len(keep))
    new = index[representative]
    # a merged vertex keeps the strongest constraint of its copies: circle > fixed > plane > free
    out_circle = np.full(len(keep), -1)
    out_angle = np.zeros(len(keep))
    out_fixed = np.zeros(len(keep), bool)
    out_plane = np.full(len(keep), -1)
    for i in range(len(V)):
        j = new[i]
        if circle[i] >= 0:
            out_circle[j], out_angle[j] = circle[i], angle[i]
        out_fixed[j] |= fixed[i] or circle[i] >= 0
        if plane[i] >= 0:
            out_plane[j] = plane[i]
    out_plane[out_fixed] = -1
    V_out = V[keep].copy()
    F_out = new[F]
    return V_out, F_out, label, out_fixed, out_circle, out_angle, out_plane


def _problem(pieces, circles, planes=(), volume=None, name="problem", scale=1.0) -> Problem:
    V, F, label, fixed, circle, angle, plane = _merge(pieces, MERGE_TOLERANCE * scale)
    for i in np.flatnonzero(circle >= 0):
        V[i] = circles[circle[i]].point(angle[i])
    problem = Problem(vertices=V, faces=F, face_labels=label, fixed=fixed, vertex_circle=circle, vertex_angle=angle,
                      vertex_plane=plane, circles=tuple(circles), planes=tuple(planes), volume=volume, name=name)
    problem.check()
    return problem


def _segments(length: float, edge: float, minimum: int = 1) -> int:
    return max(minimum, int(math.ceil(length / edge - SEGMENT_SLACK)))


def _tube(c_start: Circle, c_end: Circle, index_start: int, index_end: int, n_around: int, n_along: int,
          label: int, outward: bool, phase: float = 0.0) -> _Piece:
    """A tube from one circle to another with matching angles; normals radially outward when ``outward``."""
    theta = phase + 2 * np.pi * np.arange(n_around) / n_around
    rows = []
    for k in range(n_along + 1):
        t = k / n_along
        rows.append((1 - t) * c_start.point(theta) + t * c_end.point(theta))
    V = np.concatenate(rows)
    F = []
    for k in range(n_along):
        for j in range(n_around):
            a, b = k * n_around + j, k * n_around + (j + 1) % n_around
            c, d = a + n_around, b + n_around
            F += [(a, b, d), (a, d, c)]
    F = np.array(F)
    # orientation check on the first face against the radial direction
    centre = np.asarray(c_start.center)
    normal = np.cross(V[F[0, 1]] - V[F[0, 0]], V[F[0, 2]] - V[F[0, 0]])
    radial = V[F[0]].mean(axis=0) - centre
    axis = np.asarray(c_end.center) - centre
    if np.linalg.norm(axis) > 0:
        axis = axis / np.linalg.norm(axis)
        radial = radial - (radial @ axis) * axis
    if (normal @ radial > 0) != outward:
        F = F[:, ::-1]
    circle = np.full(len(V), -1)
    angle = np.zeros(len(V))
    circle[:n_around], angle[:n_around] = index_start, theta
    circle[-n_around:], angle[-n_around:] = index_end, theta
    return _piece(V, F, label, circle=circle, angle=angle)


def _fan(circle: Circle, index: int, n_around: int, label: int, normal_sign: float, phase: float = 0.0) -> _Piece:
    """A disc closing a circle: a fan from the centre, fixed, normals along ``normal_sign × circle.normal``."""
    theta = phase + 2 * np.pi * np.arange(n_around) / n_around
    V = np.concatenate([circle.point(theta), np.asarray(circle.center)[None]])
    F = np.array([(n_around, j, (j + 1) % n_around) for j in range(n_around)])
    normal = np.cross(V[F[0, 1]] - V[F[0, 0]], V[F[0, 2]] - V[F[0, 0]])
    if (normal @ np.asarray(circle.normal)) * normal_sign < 0:
        F = F[:, ::-1]
    circle_of = np.full(n_around + 1, -1)
    circle_of[:n_around] = index
    angle = np.concatenate([theta, [0.0]])
    fixed = np.ones(n_around + 1, bool)
    return _piece(V, F, label, circle=circle_of, angle=angle, fixed=fixed)


def catenoid(radius: float = 1.0, height: float = 1.0, edge: float = 0.2) -> Problem:
    """Soap film between two coaxial circles ``height`` apart (no volume constraint), started as a cylinder."""
    circles = (Circle.make((0, 0, -height / 2), (0, 0, 1), radius), Circle.make((0, 0, height / 2), (0, 0, 1), radius))
    n_around = _segments(2 * np.pi * radius, edge, MIN_CIRCLE_SEGMENTS)
    tube = _tube(circles[0], circles[1], 0, 1, n_around, _segments(height, edge), OUTER, outward=True)
    return _problem([tube], circles, name=f"catenoid h={height:g}", scale=radius)


def liquid_bridge(radius: float, length: float, volume: float, edge: float) -> Problem:
    """Liquid bridge pinned on two coaxial circles, closed by virtual discs, at ``volume``."""
    circles = (Circle.make((0, 0, -length / 2), (0, 0, 1), radius), Circle.make((0, 0, length / 2), (0, 0, 1), radius))
    n_around = _segments(2 * np.pi * radius, edge, MIN_CIRCLE_SEGMENTS)
    pieces = [_tube(circles[0], circles[1], 0, 1, n_around, _segments(length, edge), OUTER, outward=True),
              _fan(circles[0], 0, n_around, CLOSURE, -1.0), _fan(circles[1], 1, n_around, CLOSURE, +1.0)]
    return _problem(pieces, circles, volume=volume, name=f"bridge L={length:g} V={volume:g}", scale=radius)


def free_drop(volume: float, edge: float) -> Problem:
    """A closed drop with no boundary, started as a slightly squashed icosphere."""
    import trimesh

    radius = (3 * volume / (4 * np.pi)) ** (1 / 3)
    subdivisions = max(1, int(round(math.log2(max(1.0, DROP_SUBDIVISION_MARGIN * radius / edge)))))
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    V = np.asarray(sphere.vertices) * np.array(DROP_SQUASH)
    return _problem([_piece(V, np.asarray(sphere.faces), OUTER)], (), volume=volume, name=f"drop V={volume:g}",
                    scale=radius)


# --- bodies on rings on the faces of a box -------------------------------------------------------------


@dataclass(frozen=True)
class BoxRing:
    """A ring on a face of the box ``[-size/2, size/2]³``: centre (3D, in the face plane), face normal
    (a signed unit axis), in-plane axes, radii. ``r_in`` alone describes a sheet circle."""

    center: tuple[float, float, float]
    normal: tuple[float, float, float]
    u_axis: tuple[float, float, float]
    r_in: float
    r_out: float | None = None


def _face_frame(axis: int, sign: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = np.zeros(3)
    n[axis] = sign
    u = np.zeros(3)
    u[(axis + 1) % 3] = 1.0
    v = np.cross(n, u)
    return n, u, v


def _square_face(half: float, axis: int, sign: int, rings: Sequence[tuple[BoxRing, int, int | None]],
                 edge: float, n_edge: int, inner_label: int, outer_label: int, phase: dict,
                 depth: float = 0.0) -> _Piece:
    """Triangulate a face square of half-side ``half`` at distance ``half + depth``... with ring holes.

    ``rings`` holds (ring, circle index of r_in, circle index of r_out or None). Inside r_in is a hole;
    between r_in and r_out (when given) is the wetted annulus; outside is ``outer_label`` surface.
    """
    n, u, v = _face_frame(axis, sign)
    plane_offset = half + depth
    corners2 = np.array([(-half, -half), (half, -half), (half, half), (-half, half)])
    points, segments, holes, regions = [], [], [], []
    square_ids = []
    for k in range(4):
        a, b = corners2[k], corners2[(k + 1) % 4]
        for j in range(n_edge):
            t = j / n_edge
            square_ids.append(len(points))
            points.append((1 - t) * a + t * b)
    m = len(square_ids)
    segments += [(square_ids[j], square_ids[(j + 1) % m]) for j in range(m)]
    meta = [(-1, 0.0)] * len(points)
    for ring, in_index, out_index in rings:
        c3 = np.asarray(ring.center, float)
        c2 = np.array([c3 @ u, c3 @ v])
        for radius, index in ((ring.r_in, in_index), (ring.r_out, out_index)):
            if index is None:
                continue
            count = phase[index][0]
            start = len(points)
            theta = phase[index][1] + 2 * np.pi * np.arange(count) / count
            circle_u = np.asarray(phase[index][2])
            circle_v = np.cross(n, circle_u)
            # circle points expressed in this face's (u, v) coordinates
            for t in theta:
                p = c2 + radius * (math.cos(t) * np.array([circle_u @ u, circle_u @ v])
                                   + math.sin(t) * np.array([circle_v @ u, circle_v @ v]))
                points.append(p)
                meta.append((index, float(t)))
            segments += [(start + j, start + (j + 1) % count) for j in range(count)]
        holes.append(c2)
        if out_index is not None:
            regions.append([c2[0] + 0.5 * (ring.r_in + ring.r_out), c2[1], WETTED, 0])
    regions.append([-half * OUTSIDE_SEED_FRACTION, -half * OUTSIDE_SEED_FRACTION, outer_label, 0])
    data = {"vertices": np.array(points), "segments": np.array(segments), "regions": np.array(regions)}
    if holes:
        data["holes"] = np.array(holes)
    max_area = TRIANGLE_AREA_FACTOR * edge * edge
    mesh = triangle.triangulate(data, f"pq{TRIANGLE_MIN_ANGLE_DEG}Aa{max_area:.10f}Y")
    P2 = mesh["vertices"]
    T = mesh["triangles"]
    attr = mesh["triangle_attributes"][:, 0].astype(int)
    V3 = n * plane_offset + P2[:, :1] * u + P2[:, 1:2] * v
    # triangle returns counter-clockwise triangles in (u, v): normal +n since u × v = n
    circle = np.full(len(P2), -1)
    angle = np.zeros(len(P2))
    for i, (index, t) in enumerate(meta):
        circle[i], angle[i] = index, t
    label = np.where(attr == WETTED, WETTED, outer_label)
    fixed = np.zeros(len(P2), bool)
    in_wetted = np.unique(T[label == WETTED])
    fixed[in_wetted] = True
    return _piece(V3, T, label, circle=circle, angle=angle, fixed=fixed)


def _group_by_face(rings: Sequence[BoxRing]) -> dict[tuple[int, int], list[int]]:
    groups: dict[tuple[int, int], list[int]] = {}
    for i, ring in enumerate(rings):
        axis = int(np.argmax(np.abs(ring.normal)))
        groups.setdefault((axis, int(np.sign(ring.normal[axis]))), []).append(i)
    return groups


def _box_ring_circles(rings: Sequence[BoxRing], model: str, edge: float, inset: float):
    """The circles of :func:`box_rings`: per ring the face circle (r_in), the deep circle at the tunnel's inner end
    and, for the shell, the r_out circle; their segment counts and phases; per ring (face, deep, out, count)."""
    circles: list[Circle] = []
    phase: dict[int, tuple[int, float, tuple]] = {}
    ring_circles = []
    for ring in rings:
        count = _segments(2 * np.pi * ring.r_in, edge, MIN_CIRCLE_SEGMENTS)
        face_circle = Circle.make(ring.center, ring.normal, ring.r_in, e1=ring.u_axis)
        depth_center = np.asarray(ring.center) - inset * np.asarray(ring.normal)
        deep_circle = Circle.make(depth_center, ring.normal, ring.r_in, e1=ring.u_axis)
        i_face, i_deep = len(circles), len(circles) + 1
        circles += [face_circle, deep_circle]
        phase[i_face] = (count, 0.0, face_circle.e1)
        phase[i_deep] = (count, 0.0, deep_circle.e1)
        i_out = None
        if model == "shell":
            if ring.r_out is None:
                raise ValueError("r_out: required for the shell model")
            out_circle = Circle.make(ring.center, ring.normal, ring.r_out, e1=ring.u_axis)
            i_out = len(circles)
            circles.append(out_circle)
            phase[i_out] = (_segments(2 * np.pi * ring.r_out, edge, MIN_CIRCLE_SEGMENTS), 0.0, out_circle.e1)
        ring_circles.append((i_face, i_deep, i_out, count))
    return circles, phase, ring_circles


def box_rings(size: float, rings: Sequence[BoxRing], *, model: str = "shell", volume: float | None = None,
              edge: float | None = None, inset: float | None = None, inset_fraction: float = INSET_FRACTION) -> Problem:
    """The starting body on rings on the faces of a box (cube of side ``size`` centred on the origin).

    ``model="shell"``: outer surface on the ``r_out`` circles (starting on the box faces), wetted annuli
    in the face planes, inner surface on the ``r_in`` circles (tunnels into an inset box); the liquid
    fills the space between. ``model="sheet"``: one surface on the ``r_in`` circles (the tunnels and the
    inset box), closed by virtual discs so that the volume on its inner side can be constrained.
    ``inset`` (mm) places the inset box; without it, ``inset_fraction`` of the room between the box face and the
    widest tunnel's reach (:data:`INSET_FRACTION` by default; :data:`THIN_INSET_FRACTIONS` give thinner starts,
    whose own volume is nearer a brick's)::

        >>> ring = BoxRing((0.0, 0.0, 40.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0), 20.0, 25.0)
        >>> thick, thin = (box_rings(80.0, [ring], edge=16.0, inset_fraction=f) for f in (0.5, 0.15))
        >>> from solver.geometry import volume
        >>> bool(volume(thin.vertices, thin.faces) < volume(thick.vertices, thick.faces))
        True
    """
    half = size / 2.0
    edge = edge or DEFAULT_EDGE_FRACTION * size
    reach = max(max(abs(np.asarray(r.center) @ _face_frame(*k)[1]), abs(np.asarray(r.center) @ _face_frame(*k)[2]))
                + r.r_in for k, idx in _group_by_face(rings).items() for r in (rings[i] for i in idx))
    if inset is None:
        inset = inset_fraction * (half - reach)
    if not 0 < inset < half - reach:
        raise ValueError(f"inset: must be in (0, {half - reach:g}) so the tunnels fit in the inset box")
    inner_half = half - inset
    circles, phase, ring_circles = _box_ring_circles(rings, model, edge, inset)
    groups = _group_by_face(rings)
    pieces: list[_Piece] = []
    n_edge_outer = _segments(size, edge, MIN_FACE_EDGE_SEGMENTS)
    n_edge_inner = _segments(2 * inner_half, edge, MIN_FACE_EDGE_SEGMENTS)
    inner_label = INNER if model == "shell" else OUTER
    for axis in range(3):
        for sign in (1, -1):
            members = groups.get((axis, sign), [])
            # inner (inset) box face, holes at r_in; its circles are the deep ones
            deep = [(rings[i], ring_circles[i][1], None) for i in members]
            shifted = [(BoxRing(tuple(np.asarray(r.center) - inset * np.asarray(r.normal)), r.normal, r.u_axis, r.r_in), c, None)
                       for r, c, _ in deep]
            inner = _square_face(inner_half, axis, sign, shifted, edge, n_edge_inner, inner_label, inner_label, phase)
            pieces.append(inner)
            if model == "shell":
                outer = _square_face(half, axis, sign, [(rings[i], ring_circles[i][0], ring_circles[i][2]) for i in members],
                                     edge, n_edge_outer, OUTER, OUTER, phase)
                pieces.append(outer)
    for i, ring in enumerate(rings):
        i_face, i_deep, _, count = ring_circles[i]
        tube = _tube(circles[i_face], circles[i_deep], i_face, i_deep, count, _segments(inset, edge), inner_label,
                     outward=True)
        pieces.append(tube)
        if model == "sheet":
            pieces.append(_fan(circles[i_face], i_face, count, CLOSURE, +1.0))
    # the labyrinth (inset box + tunnels) was built with normals out of the cavity; in the shell the
    # liquid lies outside the cavity, so those faces turn around
    if model == "shell":
        for piece in pieces:
            if piece.label.size and np.all(piece.label == INNER):
                piece.F = piece.F[:, ::-1]
    # deep circles are construction aids only: their vertices become free
    problem = _problem(pieces, circles, volume=volume, name=f"{model} on {len(rings)} rings", scale=size)
    deep_ids = {rc[1] for rc in ring_circles}
    deep_vertices = np.isin(problem.vertex_circle, list(deep_ids))
    circle = problem.vertex_circle.copy()
    circle[deep_vertices] = -1
    fixed = problem.fixed.copy()
    fixed[deep_vertices] = False
    vertices = _round_box_corners(problem.vertices, fixed, (half, inner_half))
    return replace(problem, vertices=vertices, vertex_circle=circle, fixed=fixed)


def _round_box_corners(V: np.ndarray, fixed: np.ndarray, half_sizes: tuple[float, ...],
                       power: float = CORNER_POWER) -> np.ndarray:
    """Pull free vertices on a box surface onto the inscribed superellipsoid ``Σ|x|^p = h^p``.

    A box's corners and edges would have to travel far along their normals, and the vertices there
    crowd together as they do; starting rounded keeps the first level's triangles well shaped."""
    V = V.copy()
    norm = np.sum(np.abs(V) ** power, axis=1) ** (1.0 / power)
    for half in half_sizes:
        on_box = ~fixed & np.isclose(np.abs(V).max(axis=1), half, rtol=0, atol=MERGE_TOLERANCE * half)
        V[on_box] *= (half / norm[on_box])[:, None]
    return V


def _onto_p_level_set(V: np.ndarray, movable: np.ndarray, size: float, steps: int = P_PROJECTION_STEPS) -> np.ndarray:
    """Project ``V[movable]`` onto ``cos 2πx/a + cos 2πy/a + cos 2πz/a = 0`` (Newton along the gradient).

    On a cell face the gradient has no normal component, so sliding vertices stay in their planes."""
    k = 2 * np.pi / size
    V = V.copy()
    for _ in range(steps):
        x = V[movable]
        f = np.cos(k * x).sum(axis=1)
        g = -k * np.sin(k * x)
        V[movable] = x - (f / np.maximum(np.einsum("ij,ij->i", g, g), 1e-300))[:, None] * g
    return V


def schwarz_p_cell(size: float = 1.0, edge: float = 0.1, radius: float | None = None,
                   smoothing_passes: int = P_SMOOTHING_PASSES) -> Problem:
    """One cubic cell of the Schwarz P surface: a tube junction whose six boundary loops slide on the
    cell faces (90° contact), closed by virtual caps, with the labyrinth volume ``size³/2``.

    The mesh is built as an inset box with six tunnels (radius ``radius``, default the level set's trace
    ≈ 0.245 a) and then moved onto the level set ``Σ cos 2πxᵢ/a = 0`` (within about 1 % of P in area),
    with ``smoothing_passes`` of tangential vertex averaging re-projected onto the level set so that the
    solver starts from an even mesh. From the box itself the Newton iteration does not find P: the
    tunnels pinch off on the way (measured: edge 0.1, radius 0.3 or 0.245)."""
    from solver.newton import tangential_smoothing

    half = size / 2
    radius = radius or P_TRACE_RADIUS * size
    rings = []
    for axis in range(3):
        for sign in (1, -1):
            n, u, _ = _face_frame(axis, sign)
            rings.append(BoxRing(tuple(n * half), tuple(n), tuple(u), radius))
    sheet = box_rings(size, rings, model="sheet", edge=edge, inset=INSET_FRACTION * (half - radius))
    planes = []
    plane_of = np.full(len(sheet.vertices), -1)
    for axis in range(3):
        for sign in (1, -1):
            n, _, _ = _face_frame(axis, sign)
            planes.append(Plane(tuple(n * half), tuple(n)))
    fixed = sheet.fixed.copy()
    circle = sheet.vertex_circle.copy()
    for index, plane in enumerate(planes):
        n = np.asarray(plane.normal)
        on_plane = np.abs(sheet.vertices @ n - half) < MERGE_TOLERANCE * size
        # loop vertices (on the circle) slide; the cap centres stay fixed in the plane
        loop = on_plane & (sheet.vertex_circle >= 0)
        plane_of[loop] = index
        fixed[loop] = False
        circle[loop] = -1
    problem = replace(sheet, fixed=fixed, vertex_circle=circle, vertex_plane=plane_of, planes=tuple(planes), circles=(),
                      volume=size**3 / 2, name="Schwarz P cell")
    movable = ~fixed
    V = _onto_p_level_set(problem.vertices, movable, size)
    for _ in range(smoothing_passes):
        V = _onto_p_level_set(tangential_smoothing(problem, V), movable, size, steps=P_REPROJECTION_STEPS)
    return problem.with_vertices(V)


# --- moving the pinning circles of a solved mesh (continuation in the ring radius) ------------------------

COPLANAR_TOLERANCE = 1e-9
"""Two circles are concentric and coplanar (the rims of one annulus) when their centres and planes agree to
this × the mesh's largest coordinate; a fixed vertex lies in their annulus when it is this close to the plane."""


def _annuli(circles: Sequence[Circle], scale: float) -> list[tuple[int, int]]:
    """Pairs (inner, outer) of concentric coplanar circles: the rims of a wetted annulus."""
    pairs = []
    for i, a in enumerate(circles):
        for j, b in enumerate(circles):
            same_centre = np.linalg.norm(np.subtract(a.center, b.center)) <= COPLANAR_TOLERANCE * scale
            parallel = abs(abs(float(np.dot(a.normal, b.normal))) - 1.0) <= COPLANAR_TOLERANCE
            if i != j and same_centre and parallel and a.radius < b.radius:
                pairs.append((i, j))
    return pairs


def with_circle_radii(problem: Problem, radii: Sequence[float]) -> Problem:
    """The same mesh with circle ``c`` of radius ``radii[c]``: pinned vertices go onto their new circle at their
    angle, fixed vertices of an annulus between two concentric circles move radially so that they keep their
    place between the two rims, every other vertex stays (the solver then relaxes the free ones)::

        >>> p = catenoid(radius=1.0, height=1.0, edge=0.3)
        >>> q = with_circle_radii(p, [1.1, 1.1])
        >>> round(float(np.linalg.norm(q.vertices[q.vertex_circle == 0][0, :2])), 6)
        1.1
    """
    if len(radii) != len(problem.circles) or any(not r > 0 for r in radii):
        raise ValueError(f"radii: one positive radius per circle ({len(problem.circles)}), got {list(radii)}")
    V = problem.vertices.copy()
    scale = max(1.0, float(np.abs(V).max())) if len(V) else 1.0
    new = tuple(replace(c, radius=float(r)) for c, r in zip(problem.circles, radii))
    loose = np.flatnonzero(problem.fixed & (problem.vertex_circle < 0))
    for i, j in _annuli(problem.circles, scale):
        a, b = problem.circles[i], problem.circles[j]
        centre, normal = np.asarray(a.center), np.asarray(a.normal)
        offset = problem.vertices[loose] - centre
        along = offset @ normal
        radial = offset - np.outer(along, normal)
        rho = np.linalg.norm(radial, axis=1)
        inside = (np.abs(along) <= COPLANAR_TOLERANCE * scale) & (rho > a.radius) & (rho < b.radius)
        t = (rho[inside] - a.radius) / (b.radius - a.radius)
        rho_new = new[i].radius + t * (new[j].radius - new[i].radius)
        V[loose[inside]] = centre + radial[inside] * (rho_new / rho[inside])[:, None]
    for c, circle in enumerate(new):
        ids = np.flatnonzero(problem.vertex_circle == c)
        V[ids] = circle.point(problem.vertex_angle[ids])
    return replace(problem, vertices=V, circles=new)

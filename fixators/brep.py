"""Closed triangle mesh → exact B-rep solid: the one place where meshes become OpenCascade solids.

A solved liquid body (or any closed, consistently oriented triangle mesh) becomes a solid bounded by one planar
face per triangle, with every mesh vertex and edge built once and shared by the faces that use it. Nothing is
decimated or sewn: the solid's faces are the mesh's triangles (minus degenerate ones, see :func:`clean_mesh`), so
its volume equals the mesh volume to rounding.

```python
import trimesh
from fixators.brep import mesh_solid, solid_is_valid

sphere = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
solid = mesh_solid(sphere.vertices, sphere.faces)     # build123d.Solid, outward, closed
assert solid_is_valid(solid) and abs(solid.volume - sphere.volume) < 1e-6 * sphere.volume
```

Cost: about 50 µs per triangle (a 47 040-triangle reference brick in about 2.5 s), all of it in a few OCP calls
per vertex, edge and face. Checking the result with :func:`solid_is_valid` costs several times more than building it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import build123d as bd

VERTEX_TOLERANCE_MM = 1e-7
"""Tolerance of the B-rep's vertices, edges and faces: OCCT's ``Precision::Confusion()``. The planar faces pass
exactly through their vertices and the edges are exact lines, so nothing larger is needed."""

MERGE_DISTANCE_MM = 1e-6
"""Mesh vertices closer than this are one vertex. Ten times the B-rep tolerance, so two vertices the solid keeps
apart never have overlapping tolerance spheres; far below any real edge of a solved body (0.3 mm and up)."""

DEGENERATE_HEIGHT_MM = 1e-6
"""A triangle whose height over its longest edge is below this has no well-defined plane (a "cap": three distinct,
almost collinear vertices). It is removed by flipping its longest edge; the volume changes by less than
``height × neighbour area / 3``, i.e. nothing measurable."""

MAX_FLIP_ROUNDS = 100
"""Rounds of cap flips before giving up (a flip can create a new cap next to it; chains are short in practice)."""


def _merge_close_vertices(vertices: np.ndarray) -> np.ndarray:
    """Representative of every vertex: the lowest index among the vertices within ``MERGE_DISTANCE_MM``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(vertices)
    pairs = cKDTree(vertices).query_pairs(MERGE_DISTANCE_MM, output_type="ndarray")
    if len(pairs) == 0:
        return np.arange(n)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    lowest = np.full(labels.max() + 1, n, dtype=np.int64)
    np.minimum.at(lowest, labels, np.arange(n))
    return lowest[labels]


def _drop_collapsed_and_fins(faces: np.ndarray) -> np.ndarray:
    """Drop triangles with a repeated vertex and pairs of opposite triangles on the same three vertices."""
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])]
    if len(faces) == 0:
        return faces
    key = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    doubled = counts[inverse] == 2
    if not doubled.any():
        return faces
    # a vertex set used twice: drop both if they are opposite (a zero-volume fin), keep both otherwise
    # (two equally oriented copies: the closedness check reports them)
    rolled = np.where((faces[:, 0] == key[:, 0])[:, None], faces,
                      np.where((faces[:, 1] == key[:, 0])[:, None], np.roll(faces, -1, axis=1), np.roll(faces, -2, axis=1)))
    parity = rolled[:, 1] == key[:, 1]  # True: (lo, mid, hi) order; False: (lo, hi, mid)
    first = np.full(len(counts), -1, dtype=np.int64)
    order = np.flatnonzero(doubled)
    drop = np.zeros(len(faces), dtype=bool)
    for f in order.tolist():
        group = inverse[f]
        if first[group] < 0:
            first[group] = f
        elif parity[first[group]] != parity[f]:
            drop[first[group]] = drop[f] = True
    return faces[~drop]


def _heights(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Height of each triangle over its longest edge (mm) and which side (0: v0v1, 1: v1v2, 2: v2v0) that edge is."""
    p = vertices[faces]
    sides = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 1], p[:, 0] - p[:, 2]], axis=1)
    lengths = np.linalg.norm(sides, axis=2)
    longest = np.argmax(lengths, axis=1)
    double_area = np.linalg.norm(np.cross(sides[:, 0], -sides[:, 2]), axis=1)
    return double_area / np.maximum(lengths[np.arange(len(faces)), longest], 1e-300), longest


def _flip_caps(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Remove caps (almost collinear triangles) by flipping their longest edge with the neighbour across it."""
    faces = faces.copy()
    for _ in range(MAX_FLIP_ROUNDS):
        height, longest = _heights(vertices, faces)
        caps = np.flatnonzero(height < DEGENERATE_HEIGHT_MM)
        if len(caps) == 0:
            return faces
        owner = {(a, b): f for f, tri in enumerate(faces.tolist()) for a, b in zip(tri, tri[1:] + tri[:1], strict=True)}
        touched: set[int] = set()
        for f in caps.tolist():
            if f in touched:
                continue
            s = int(longest[f])
            a, b, c = (int(faces[f, (s + k) % 3]) for k in range(3))
            g = owner.get((b, a))
            if g is None or g in touched:
                continue
            d = next(int(x) for x in faces[g] if x not in (a, b))
            if d == c or (c, d) in owner or (d, c) in owner:
                continue  # flipping would make a doubled edge: leave it, the closedness check reports what remains
            # (a, b, c) + (b, a, d) → (a, d, c) + (d, b, c): the same quad, split along c–d
            faces[f], faces[g] = (a, d, c), (d, b, c)
            for key in ((a, b), (b, c), (c, a)):
                owner.pop(key, None)
            for key in ((b, a), (a, d), (d, b)):
                owner.pop(key, None)
            owner.update({(a, d): f, (d, c): f, (c, a): f, (d, b): g, (b, c): g, (c, d): g})
            touched.update((f, g))
        if not touched:
            break
    height, _ = _heights(vertices, faces)
    bad = np.flatnonzero(height < DEGENERATE_HEIGHT_MM)
    raise ValueError(f"mesh: {len(bad)} degenerate triangles (height < {DEGENERATE_HEIGHT_MM:g} mm) could not be removed, "
                     f"e.g. triangle {faces[bad[0]].tolist()}")


def _check_closed(faces: np.ndarray, n_vertices: int) -> None:
    """Raise ValueError unless every edge is used exactly twice, once in each direction."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = directed[:, 0] * n_vertices + directed[:, 1]
    unique, counts = np.unique(key, return_counts=True)
    if (counts > 1).any():
        k = int(unique[np.argmax(counts > 1)])
        raise ValueError(f"mesh: edge ({k // n_vertices}, {k % n_vertices}) is used twice in the same direction "
                         "(inconsistent orientation or a non-manifold edge)")
    reverse = directed[:, 1] * n_vertices + directed[:, 0]
    missing = ~np.isin(reverse, unique)
    if missing.any():
        a, b = directed[np.argmax(missing)].tolist()
        raise ValueError(f"mesh: not closed: {int(missing.sum())} boundary edges, e.g. ({a}, {b})")


def clean_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward mesh without degenerate triangles and unused vertices, ready for :func:`mesh_solid`.

    Vertices within ``MERGE_DISTANCE_MM`` are merged (the lowest index keeps its position); triangles that
    collapse, and opposite pairs on the same three vertices, are dropped; caps are flipped away. Raises
    ValueError if the result is not closed and consistently oriented. The orientation is flipped if the
    signed volume is negative.

    ```python
    V, F = clean_mesh(mesh.vertices, mesh.faces)
    ```
    """
    V = np.asarray(vertices, dtype=float)
    F = np.asarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"mesh: vertices must be (n, 3) and faces (m, 3), got {V.shape} and {F.shape}")
    if not np.isfinite(V).all():
        raise ValueError("mesh: vertices contain NaN or infinity")
    if len(F) and (F.min() < 0 or F.max() >= len(V)):
        raise ValueError(f"mesh: face indices must lie in 0…{len(V) - 1}")
    F = _merge_close_vertices(V)[F] if len(F) else F
    F = _drop_collapsed_and_fins(F)
    F = _flip_caps(V, F)
    if len(F) < 4:
        raise ValueError(f"mesh: {len(F)} non-degenerate triangles cannot bound a solid")
    used = np.unique(F)
    remap = np.full(len(V), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    V, F = V[used], remap[F]
    _check_closed(F, len(V))
    p = V[F]
    signed = float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum()) / 6.0
    if signed < 0:
        F = F[:, ::-1].copy()
    return V, F


def _brep_vertices(builder, V: np.ndarray) -> tuple[list, list, list]:
    """One OCP vertex per mesh vertex, with its forward and reversed orientations (edge start and end)."""
    from OCP.gp import gp_Pnt
    from OCP.TopAbs import TopAbs_FORWARD, TopAbs_REVERSED
    from OCP.TopoDS import TopoDS_Vertex

    points, first, last = [], [], []
    for x, y, z in V.tolist():
        v = TopoDS_Vertex()
        builder.MakeVertex(v, gp_Pnt(x, y, z), VERTEX_TOLERANCE_MM)
        points.append(v)
        first.append(v.Oriented(TopAbs_FORWARD))
        last.append(v.Oriented(TopAbs_REVERSED))
    return points, first, last


def _brep_edges(builder, V: np.ndarray, F: np.ndarray, vertices: tuple[list, list, list]):
    """One OCP line edge per mesh edge (from the lower to the higher vertex index, parameter = arc length), and for
    each face side the edge it uses and whether it runs forwards."""
    from OCP.Geom import Geom_Line
    from OCP.gp import gp_Dir, gp_Pnt
    from OCP.TopoDS import TopoDS_Edge

    points, first, last = vertices
    n, tol = len(V), VERTEX_TOLERANCE_MM
    sides = np.stack([F, np.roll(F, -1, axis=1)], axis=2)          # (m, 3, 2): directed side k of each face
    lo, hi = sides.min(axis=2), sides.max(axis=2)
    keys, side_edge = np.unique((lo * n + hi).ravel(), return_inverse=True)
    side_edge = side_edge.reshape(F.shape)
    forward = (sides[:, :, 0] < sides[:, :, 1]).tolist()
    ea, eb = keys // n, keys % n
    direction = V[eb] - V[ea]
    length = np.linalg.norm(direction, axis=1)
    direction /= length[:, None]
    edges, reversed_edges = [], []
    for a, b, (px, py, pz), (dx, dy, dz), L in zip(ea.tolist(), eb.tolist(), V[ea].tolist(), direction.tolist(),
                                                  length.tolist(), strict=True):
        e = TopoDS_Edge()
        builder.MakeEdge(e, Geom_Line(gp_Pnt(px, py, pz), gp_Dir(dx, dy, dz)), tol)
        builder.Add(e, first[a])
        builder.Add(e, last[b])
        builder.Range(e, 0.0, L)
        builder.UpdateVertex(points[a], 0.0, e, tol)
        builder.UpdateVertex(points[b], L, e, tol)
        edges.append(e)
        reversed_edges.append(e.Reversed())
    return edges, reversed_edges, side_edge, forward, (ea, eb)


def _shell_parts(V: np.ndarray, F: np.ndarray, edge_ends) -> tuple[int, np.ndarray]:
    """The edge-connected parts of the mesh (one shell each) and the part of every face; ValueError for more than
    one outward part (separate bodies)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    ea, eb = edge_ends
    n = len(V)
    graph = coo_matrix((np.ones(len(ea)), (ea, eb)), shape=(n, n))
    count, component = connected_components(graph, directed=False)
    part_of_face = component[F[:, 0]]
    if count > 1:
        p = V[F]
        signed = np.bincount(part_of_face, np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])), minlength=count)
        if (signed > 0).sum() > 1:
            raise ValueError(f"mesh: {int((signed > 0).sum())} separate bodies: one solid has one outer shell "
                             "(split the mesh and convert each body)")
    return count, part_of_face


def mesh_solid(vertices: np.ndarray, faces: np.ndarray) -> bd.Solid:
    """The exact B-rep solid bounded by a closed triangle mesh: one planar face per triangle, shared edges.

    ``vertices (n, 3)`` mm, ``faces (m, 3)`` vertex indices, closed and consistently oriented (either way round:
    the solid comes out outward, with positive volume). Degenerate triangles are removed by :func:`clean_mesh`
    (ValueError if the mesh is not closed). Each edge-connected part of the mesh becomes one shell of the solid: one
    outward part and any number of inward ones (cavities); several outward parts (separate bodies) are a ValueError.
    Returns a ``build123d.Solid`` that passes ``BRepCheck_Analyzer`` (:func:`solid_is_valid`).

    ```python
    body = mesh_solid(solution.vertices, solution.liquid_faces)
    body.volume        # == trimesh.Trimesh(solution.vertices, solution.liquid_faces).volume to ~1e-12
    ```
    """
    import build123d as bd
    from OCP.BRep import BRep_Builder
    from OCP.Geom import Geom_Plane
    from OCP.gp import gp_Dir, gp_Pnt
    from OCP.TopoDS import TopoDS_Face, TopoDS_Shell, TopoDS_Solid, TopoDS_Wire

    V, F = clean_mesh(vertices, faces)
    builder = BRep_Builder()
    edges, reversed_edges, side_edge, forward, edge_ends = _brep_edges(builder, V, F, _brep_vertices(builder, V))
    # faces: a plane through the first vertex with the outward normal, bounded by a wire of three shared edges
    p = V[F]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    count, part_of_face = _shell_parts(V, F, edge_ends)
    shells = []
    for _ in range(count):
        shell = TopoDS_Shell()
        builder.MakeShell(shell)
        shells.append(shell)
    for (px, py, pz), (nx, ny, nz), (s0, s1, s2), (f0, f1, f2), part in zip(
            p[:, 0].tolist(), normal.tolist(), side_edge.tolist(), forward, part_of_face.tolist(), strict=True):
        wire = TopoDS_Wire()
        builder.MakeWire(wire)
        builder.Add(wire, edges[s0] if f0 else reversed_edges[s0])
        builder.Add(wire, edges[s1] if f1 else reversed_edges[s1])
        builder.Add(wire, edges[s2] if f2 else reversed_edges[s2])
        wire.Closed(True)
        face = TopoDS_Face()
        builder.MakeFace(face, Geom_Plane(gp_Pnt(px, py, pz), gp_Dir(nx, ny, nz)), VERTEX_TOLERANCE_MM)
        builder.Add(face, wire)
        builder.Add(shells[part], face)
    solid = TopoDS_Solid()
    builder.MakeSolid(solid)
    for shell in shells:
        shell.Closed(True)
        builder.Add(solid, shell)
    return bd.Solid(solid)


def solid_is_valid(solid: bd.Shape | object) -> bool:
    """OpenCascade's full validity check (``BRepCheck_Analyzer`` with geometry) of a build123d shape or a TopoDS shape.

    ```python
    assert solid_is_valid(mesh_solid(V, F))
    ```
    """
    from OCP.BRepCheck import BRepCheck_Analyzer

    shape = getattr(solid, "wrapped", solid)
    return shape is not None and bool(BRepCheck_Analyzer(shape).IsValid())


STEP_BODY_TRIANGLES = 8000
"""Triangles of a liquid body written to STEP (fixator.step's reference body, assembly.step's bricks). STEP costs
about 1 kB per triangle: the full 47 000-triangle reference body is a 50 MB file; at 8000 the body keeps its
volume to 4·10⁻⁴ (qslim, measured on the reference brick) and its walls."""

STEP_BODY_VOLUME_TOLERANCE = 5e-3
"""Largest relative volume change a reduced body may have (issue 11 asks 1 % for assembly.step, 0.5 % for
collision bodies); a reduction that misses it is retried with twice the triangles, up to the full mesh."""


def reduced_mesh(vertices, faces, max_triangles: int = STEP_BODY_TRIANGLES,
                 volume_tolerance: float = STEP_BODY_VOLUME_TOLERANCE) -> tuple[np.ndarray, np.ndarray]:
    """A closed mesh reduced to at most ``max_triangles`` by quadric edge collapse (libigl's qslim) when that keeps
    its volume within ``volume_tolerance`` (else with more triangles, at worst the mesh itself), unused vertices
    dropped. Deterministic.

        >>> V, F = reduced_mesh(solution.vertices, solution.liquid_faces)   # ≤ 8000 triangles, volume to 0.5 %
    """
    import igl

    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=np.int64)
    used = np.unique(faces)
    remap = -np.ones(len(vertices), dtype=np.int64)
    remap[used] = np.arange(len(used))
    vertices, faces = vertices[used], remap[faces]
    volume = _signed_volume(vertices, faces)
    target = max_triangles
    while target < len(faces):
        out = igl.qslim(vertices, faces, target)
        reduced_v = next(x for x in out if getattr(x, "ndim", 0) == 2 and x.dtype.kind == "f")
        reduced_f = next(x for x in out if getattr(x, "ndim", 0) == 2 and x.dtype.kind in "iu")
        reduced_v, reduced_f = np.asarray(reduced_v, float), np.asarray(reduced_f, np.int64)
        closed = _edges_paired(reduced_f)
        if closed and abs(_signed_volume(reduced_v, reduced_f) - volume) <= volume_tolerance * abs(volume):
            return reduced_v, reduced_f
        target *= 2
    return vertices, faces


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _edges_paired(faces: np.ndarray) -> bool:
    """Every directed edge appears once and its reverse once: closed and consistently oriented."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    n = int(faces.max()) + 1 if len(faces) else 0
    forward = np.unique(directed[:, 0] * n + directed[:, 1])
    backward = np.unique(directed[:, 1] * n + directed[:, 0])
    return len(forward) == len(directed) and np.array_equal(forward, backward)

"""Exploded-view and demolding pictures of a fixator for ``instructions.md``: PNGs drawn offscreen (matplotlib Agg)
from the parts' meshes with a painter's algorithm — every triangle of every part projected once, back faces culled,
sorted far to near and filled in that order with Lambert shading (:func:`_fill_triangles`) — and labelled with the
part numbers::

    >>> paths = write_pictures(Path("out"), fixator)            # doctest: +SKIP
    >>> [p.name for p in paths]                                 # doctest: +SKIP
    ['exploded.png', 'exploded-frame.png', 'exploded-rings.png', 'demolding.png']

Parts move apart along their **assembly direction**, the outward normal of the face they sit on (the direction they
leave in after curing, :attr:`fixators.model.FixatorPart.face`), by a distance that grows with how late they go on
(:data:`EXPLODE_BY_ROLE`: panels, then rings, then plugs), so a part of a new kind is handled by its role's prefix
and otherwise by :data:`EXPLODE_DEFAULT`. Each picture shows the fixator twice, from two opposite octants, and
labels a part in the view its assembly direction faces, so every part number is written once, in the view that
sees the part from outside. The files are byte-identical for identical input (PNG without the matplotlib version, a
stable depth sort) and written atomically. This module draws what the product's report draws elsewhere, but
``fixators`` may not import the front door, so it keeps its own small renderer.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

VIEWS_DEG = ((24.0, 35.0), (-24.0, 215.0))
"""(elevation, azimuth) of the two views of every picture, degrees: from the (+x, +y, +z) octant — the report's
view of the fixator — and from the opposite one, so every face's parts are seen from outside once."""
EXPLODE_BY_ROLE = (("panel", 0.35), ("ring", 0.8), ("plug", 1.2))
"""Distance a part moves along its assembly direction, × the fixator's size, by role prefix: a panel clears the
box, its ring clears the panel (the tube is as long as the panel is thick plus the flange), its plug the ring."""
EXPLODE_DEFAULT = 0.8
"""Explode distance (× the fixator's size) of a part whose role has no entry in :data:`EXPLODE_BY_ROLE`."""
LIGHT = np.array([0.35, -0.55, 0.76]) / np.linalg.norm([0.35, -0.55, 0.76])
"""Direction towards the light (the report's, so the pictures look alike)."""
SHADE_STRENGTH = 0.45
"""Share of a face's colour that follows the Lambert term (the rest is ambient), as in the report."""
CLUSTER_FRACTION = 1.0 / 120.0
"""Every part is reduced by vertex clustering (:func:`reduce_mesh`) before drawing, with cells of this fraction of
its largest extent (0.7 mm on an 80 mm panel): at the pictures' size (about 0.45 mm per pixel for an 80 mm
fixator exploded) that is under two pixels, and it cuts the triangles drawn by a third."""
FIGURE_IN = (11.0, 5.6)
"""Width and height of a picture, inches (two views side by side)."""
DPI = 100
"""Resolution of the PNGs: 1100 × 560 pixels."""
LABEL_FONT_PT = 6.5
"""Font size of the part-number labels."""
FADED_ALPHA = 0.18
"""Opacity of the parts drawn for context only (the panels left in place in the demolding picture)."""
PNG_COMPRESS_LEVEL = 2
"""zlib level of the PNGs: measured on the exploded view, level 2 encodes in half the time of the default 6
(0.16 against 0.31 s) for an 11 % larger file (168 against 151 kB)."""
PNG_META = {"Software": None}
"""No matplotlib version in the PNG: the same picture gives the same bytes."""
PICTURES = {"exploded.png": "exploded view of every printed part, labelled with its part number",
            "exploded-frame.png": "the panels moved apart along their joints (inserts and panel screws)",
            "exploded-rings.png": "the rings and plugs moved out of the assembled panel box",
            "demolding.png": "the cured brick and the order the parts come off"}
"""The pictures :func:`write_pictures` writes, and what each shows (the instructions link them by these names)."""


@dataclass(frozen=True)
class Piece:
    """One drawn mesh: vertices (fixator frame, already moved), triangles, colour, opacity, the label and its
    assembly direction (None: labelled in the first view)."""

    vertices: np.ndarray
    faces: np.ndarray
    rgb: tuple[float, float, float]
    alpha: float = 1.0
    label: str = ""
    direction: tuple[float, float, float] | None = None
    start: tuple[float, float, float] | None = None
    """Where the part sits assembled (its centre): a dashed line joins it to the moved part."""
    cull: bool = True
    """Whether back faces are left out (a closed, consistently wound mesh: the printed parts)."""


def reduce_mesh(vertices: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: vertices snapped to a grid of ``cell`` mm merge (their mean), triangles that collapse are
    dropped. Deterministic; keeps the outline to within a cell.

        >>> V, F = reduce_mesh(np.eye(3), np.array([[0, 1, 2]]), 0.1)
        >>> len(F)
        1
    """
    keys = np.floor(np.asarray(vertices, float) / cell).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    sums = np.zeros((len(first), 3))
    np.add.at(sums, inverse, vertices)
    counts = np.bincount(inverse, minlength=len(first))[:, None]
    merged = sums / counts
    F = inverse[np.asarray(faces)]
    keep = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])
    return merged, F[keep]


def _mesh(part) -> tuple[np.ndarray, np.ndarray]:
    # the vertices as the STL holds them (float32): last-bit differences of a float64 model (a solve on another
    # worker, another BLAS) must not move a vertex across a cluster cell and change the picture
    V = np.asarray(part.mesh.vertices, np.float32).astype(float)
    F = np.asarray(part.mesh.faces, np.int64)
    return reduce_mesh(V, F, CLUSTER_FRACTION * float(np.ptp(V, axis=0).max()))


def explode_distance(role: str, size: float) -> float:
    """How far a part of ``role`` moves out in the exploded view of a fixator of ``size`` mm.

        >>> explode_distance("ring (inlet)", 100.0), explode_distance("bracket", 100.0)
        (80.0, 80.0)
    """
    factor = next((f for prefix, f in EXPLODE_BY_ROLE if role.startswith(prefix)), EXPLODE_DEFAULT)
    return factor * size


def _size(fixator) -> float:
    boxes = np.array([np.asarray(p.mesh.bounds, float) for p in fixator.printed_parts])
    return float((boxes[:, 1].max(axis=0) - boxes[:, 0].min(axis=0)).max())


def _direction(part) -> np.ndarray | None:
    return None if part.face is None else np.asarray(part.face.normal, float)


def _piece(part, shift: float, alpha: float = 1.0, label: str | None = None, direction=None) -> Piece:
    V, F = _mesh(part)
    d = _direction(part) if direction is None else np.asarray(direction, float)
    centre = V.mean(axis=0)
    moved = V + (shift * d if d is not None else 0.0)
    text = part.part_number if label is None else label
    return Piece(moved, F, tuple(part.color), alpha, text, None if d is None else tuple(d),
                 tuple(centre) if shift and d is not None else None, cull=bool(part.printed) and alpha >= 1.0)


def exploded_pieces(fixator, explode=lambda part: True, only=lambda part: True) -> list[Piece]:
    """The printed parts for which ``only(part)``, moved out by :func:`explode_distance` when ``explode(part)``
    (else in place).

        >>> len(exploded_pieces(fixator)) == len(fixator.printed_parts)      # doctest: +SKIP
        True
    """
    size = _size(fixator)
    return [_piece(p, explode_distance(p.role, size) if explode(p) else 0.0) for p in fixator.printed_parts if only(p)]


def _camera(elev_deg: float, azim_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(towards the viewer, screen right, screen up) of a view, unit vectors in the fixator frame."""
    el, az = np.radians(elev_deg), np.radians(azim_deg)
    towards = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.array([-np.sin(az), np.cos(az), 0.0])
    return towards, right, np.cross(towards, right)


def _triangles(pieces: list[Piece], towards: np.ndarray, right: np.ndarray, up: np.ndarray):
    """(2D triangles, depth, RGBA) of every visible triangle of ``pieces``, far to near."""
    polys, depths, colours = [], [], []
    for piece in pieces:
        tri = piece.vertices[piece.faces]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normal, axis=1)
        normal = normal / np.where(length > 0, length, 1.0)[:, None]
        keep = (normal @ towards > 0) if piece.cull else np.ones(len(tri), bool)  # closed: cull back faces
        tri, normal = tri[keep], normal[keep]
        polys.append(np.stack([tri @ right, tri @ up], axis=-1))
        depths.append(tri.mean(axis=1) @ towards)
        factor = (1.0 - SHADE_STRENGTH) + SHADE_STRENGTH * np.abs(normal @ LIGHT)
        rgb = np.clip(np.asarray(piece.rgb, float)[None, :] * factor[:, None], 0.0, 1.0)
        colours.append(np.c_[rgb, np.full(len(tri), piece.alpha)])
    polys, depths, colours = np.concatenate(polys), np.concatenate(depths), np.concatenate(colours)
    order = np.argsort(depths, kind="stable")
    return polys[order], colours[order]


def _fill_triangles(ax, polys: np.ndarray, colours: np.ndarray) -> None:
    """Fill the 2D triangles ``polys`` (n, 3, 2) in order with flat RGBA ``colours``: one matplotlib ``TriMesh``
    (Agg's Gouraud-triangle call with equal colours at the three corners), drawn in array order, so the far-to-near
    sort is the painter's algorithm — without the per-triangle paths of a ``PolyCollection`` (half the time)."""
    from matplotlib.collections import TriMesh
    from matplotlib.tri import Triangulation

    n = len(polys)
    xy = polys.reshape(-1, 2)
    triangulation = Triangulation(xy[:, 0], xy[:, 1], np.arange(3 * n).reshape(n, 3))
    ax.add_collection(TriMesh(triangulation, facecolors=np.repeat(colours, 3, axis=0), zorder=2), autolim=False)


def _draw_view(ax, pieces: list[Piece], elev: float, azim: float, first: bool, title: str) -> None:
    towards, right, up = _camera(elev, azim)
    polys, colours = _triangles(pieces, towards, right, up)
    _fill_triangles(ax, polys, colours)
    for piece in pieces:
        centre = piece.vertices.mean(axis=0)
        if piece.start is not None:
            ends = np.array([piece.start, centre])
            ax.plot(ends @ right, ends @ up, color="0.55", lw=0.6, ls=(0, (4, 3)), zorder=1)
        facing = first if piece.direction is None else float(np.dot(piece.direction, towards)) > 0
        if piece.label and facing:
            ax.text(float(centre @ right), float(centre @ up), piece.label, fontsize=LABEL_FONT_PT, ha="center",
                    va="center", zorder=3, bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.4", "lw": 0.4,
                                                 "alpha": 0.85})
    points = polys.reshape(-1, 2)
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = 0.04 * float((hi - lo).max())
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_axis_off()
    ax.text(0.5, 0.98, title, transform=ax.transAxes, fontsize=9, ha="center", va="top")  # not set_title: its
    # layout pass costs a tenth of the picture


def render(pieces: list[Piece], title: str) -> bytes:
    """The PNG bytes of ``pieces`` seen from both :data:`VIEWS_DEG`, side by side, under ``title``.

        >>> render(exploded_pieces(fixator), "exploded view")[:4]      # doctest: +SKIP
        b'\\x89PNG'
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGURE_IN, dpi=DPI)
    axes = fig.subplots(1, 2)
    for k, (ax, (elev, azim)) in enumerate(zip(axes, VIEWS_DEG, strict=True)):
        side = "+x +y +z" if k == 0 else "-x -y -z"
        _draw_view(ax, pieces, elev, azim, k == 0, f"seen from {side}")
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.9, wspace=0.02)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata=PNG_META, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    return buffer.getvalue()


def demolding_pieces(fixator) -> list[Piece]:
    """The cured brick (the fixator's reference bodies) sliding out of its open face, the parts that come off before
    it moved out along their directions and numbered in :func:`fixators.instructions.demolding_order`, the panels
    that stay drawn faded in place.

        >>> [p.label for p in demolding_pieces(fixator)][:2]      # doctest: +SKIP
        ['1 LF-v1-IPX0', '2 LF-v1-SMX0']
    """
    from fixators.instructions import demolding_order

    size = _size(fixator)
    order = demolding_order(fixator)
    pieces = []
    for k, (name, face) in enumerate(order, start=1):
        part = fixator.part(name)
        shift = explode_distance(part.role, size) + (0.5 * size if part.role.startswith("panel") else 0.0)
        pieces.append(_piece(part, shift, label=f"{k} {part.part_number}", direction=face.normal))
    moved = {name for name, _ in order}
    pieces += [_piece(p, 0.0, alpha=FADED_ALPHA, label="") for p in fixator.printed_parts if p.name not in moved]
    open_face = order[-1][1] if order else None
    for body in (p for p in fixator.parts if not p.printed):
        pieces.append(_piece(body, 0.6 * size if open_face else 0.0, label=f"{len(order) + 1} cured brick",
                             direction=open_face.normal if open_face else None))
    return pieces


def write_pictures(directory: Path, fixator) -> list[Path]:
    """Write :data:`PICTURES` of ``fixator`` into ``directory`` (atomically); return their paths.

        >>> write_pictures(Path("out"), fixator)[0].name          # doctest: +SKIP
        'exploded.png'
    """
    from fixators.files import atomic_write

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    name = f"fixator {fixator.variant}"
    groups = {
        "exploded.png": (exploded_pieces(fixator), f"{name}: exploded view (parts move out along their assembly "
                                                   "directions)"),
        "exploded-frame.png": (exploded_pieces(fixator, only=lambda p: p.role.startswith("panel")),
                               f"{name}: the panel box, joints apart"),
        "exploded-rings.png": (exploded_pieces(fixator, lambda p: not p.role.startswith("panel")),
                               f"{name}: rings and plugs out of the assembled panels"),
        "demolding.png": (demolding_pieces(fixator), f"{name}: demolding — parts come off in the numbered order"),
    }
    written = []
    for file, (pieces, title) in groups.items():
        if not pieces:
            continue
        path = directory / file
        atomic_write(path, render(pieces, title))
        written.append(path)
    return written

"""Drawing sheets of the printed parts: one DXF and one SVG per part and one PDF with every sheet.

Each sheet (A3 landscape, first-angle projection) has two views of the part in its local frame — the **top view**
along the part's axis (hidden-line projection, build123d ``project_to_viewport``) and the **section A–A** through
the axis (exact B-rep section) — the critical dimensions as real DXF ``DIMENSION`` entities with their tolerance
and fit class, and a title block (part number, revision, material, quantity, scale, units, general tolerance)::

    >>> sheets = fixator_sheets(fixator, "v1")
    >>> [d.name for d in sheets[0].dimensions][:2]         # doctest: +SKIP
    ['width_u', 'width_v']
    >>> write_drawings(Path("out/drawings"), fixator)       # doctest: +SKIP

The DXF holds the geometry at true size in model space (1 drawing unit = 1 mm); the frame and the texts are drawn
at ``1 / scale`` so the sheet prints at the stated scale; SVG and PDF are one ezdxf rendering of the same DXF
(``ezdxf.addons.drawing``, :func:`render_sheet`) played to its SVG backend and to a small PDF page writer here
(:class:`_PdfPage`, :func:`pdf_bytes`: matplotlib's PDF backend took 5–8 s a sheet, this takes 0.3 s), so the
three never disagree. Each DIMENSION carries XDATA (application
:data:`XDATA_APP`: the dimension's name, nominal value, tolerance) so a reader can find it by name. Every file is
byte-identical for identical input (ezdxf's fixed metadata, a fixed PDF date, fixed SVG ids) and written atomically.
"""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

from fixators.files import atomic_write
from fixators.geometry import MARK_DEPTH_MM
from fixators.partnumbers import REVISION, part_number

SHEET_MM = (420.0, 297.0)
"""A3 landscape (ISO 5457), mm."""
BORDER_MM = 10.0
"""Margin between the trimmed sheet edge and the drawing frame (ISO 5457: ≥ 10 mm on A3)."""
TITLE_BLOCK_MM = (180.0, 56.0)
"""Width and height of the title block in the bottom-right corner (ISO 7200's 180 mm width)."""
TEXT_MM = 3.5
"""Height of title-block and dimension text on the printed sheet (ISO 3098: 3.5 mm on A3)."""
SMALL_TEXT_MM = 2.5
"""Height of notes and title-block labels on the sheet."""
VIEW_GAP_MM = 40.0
"""Room between and around the views on the sheet, for the stacked dimensions (paper mm)."""
STACK_GAP_MM = 15.0
"""Room between two views stacked in one column of the sheet (paper mm): the lower view's title and a margin (the
views' own extents already hold their dimensions)."""
DIM_STEP_MM = 9.0
"""Spacing of stacked dimension lines on the sheet (paper mm): two text heights and a gap."""
DIM_TEXT_GAP_MM = 5.0
"""Room beyond the text of the outermost stacked dimension of a side (paper mm): ``dimgap`` and a margin that
keeps it off the view's title."""
DIA_TEXT_ROOM_MM = 28.0
"""Room beside a view for the text of its diameter dimensions, which sits outside the circle (paper mm)."""
STANDARD_SCALES = (5.0, 2.0, 1.0, 0.5, 0.2, 0.1)
"""ISO 5455 scales tried, largest first: the first that fits both views and their dimensions is used."""
XDATA_APP = "LIQUIFAB"
"""Registered application name of the XDATA on every DIMENSION: (1000, name), (1040, nominal), (1040, tolerance),
(1000, fit: ``"<class>: what it mates with"``, :data:`FIT_CLASSES`)."""
GENERAL_TOLERANCE_FACTOR = 2.0
"""Dimensions without their own tolerance hold ± this many times the printer's ``tolerance_mm`` (non-critical
features: a looser general tolerance than the pinning radii and the gland, which hold the printer's own)."""
DIMSTYLE = {"dimlfac": 1.0, "dimzin": 0, "dimdec": 2, "dimtad": 1,
            "dimexo": 1.0, "dimexe": 1.5, "dimasz": 2.5, "dimtxt": TEXT_MM, "dimgap": 1.0,
            "dimtih": 0, "dimtoh": 0}
"""Dimension style on the sheet (paper mm; ``dimscale`` makes them true on the sheet at any scale): measured in
drawing units (mm; ezdxf's EZDXF style would multiply by 100), 2 decimals kept, text above the line, ISO 129 arrow
and gap sizes."""


@dataclass(frozen=True)
class Dimension:
    """One dimension of a sheet (mm, in the view's 2D coordinates).

    ``kind`` ``"hdia"`` / ``"vlin"``: a linear dimension between ``p1`` and ``p2`` (horizontal diameter across the
    axis, vertical height); ``"dia"``: a diameter dimension of the circle at ``p1`` with radius ``value / 2``
    drawn at ``angle_deg``. ``tolerance`` ± mm; ``fit`` is ``"<class>: what it mates with or why it is critical"``
    with a class of :data:`FIT_CLASSES`."""

    name: str
    kind: str
    view: str
    value: float
    tolerance: float
    fit: str
    p1: tuple[float, float]
    p2: tuple[float, float] = (0.0, 0.0)
    angle_deg: float = 45.0
    side: int = -1
    """Where a linear dimension is stacked: −1 below / left of the view, +1 above / right."""
    diameter: bool = True
    """Whether a linear dimension's text gets the Ø sign (a diameter across the axis)."""


@dataclass(frozen=True)
class View:
    """A view's edges in 2D (mm): lines ``(x1, y1, x2, y2)``, circles ``(cx, cy, r)``, polylines."""

    name: str
    title: str
    lines: tuple[tuple[float, float, float, float], ...]
    circles: tuple[tuple[float, float, float], ...]
    polylines: tuple[tuple[tuple[float, float], ...], ...]
    hidden_lines: tuple[tuple[float, float, float, float], ...] = ()
    hidden_circles: tuple[tuple[float, float, float], ...] = ()
    hidden_polylines: tuple[tuple[tuple[float, float], ...], ...] = ()

    def bounds(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the visible and hidden edges."""
        xs, ys = [], []
        for x1, y1, x2, y2 in self.lines + self.hidden_lines:
            xs += [x1, x2]
            ys += [y1, y2]
        for cx, cy, r in self.circles + self.hidden_circles:
            xs += [cx - r, cx + r]
            ys += [cy - r, cy + r]
        for poly in self.polylines + self.hidden_polylines:
            xs += [p[0] for p in poly]
            ys += [p[1] for p in poly]
        return (min(xs), min(ys), max(xs), max(ys)) if xs else (0.0, 0.0, 1.0, 1.0)


@dataclass(frozen=True)
class Sheet:
    """One drawing sheet: the part, its title block fields, its views and dimensions."""

    part: str
    part_number: str
    revision: str
    material: str
    quantity: int
    role: str
    views: tuple[View, ...]
    dimensions: tuple[Dimension, ...]
    notes: tuple[str, ...] = field(default_factory=tuple)
    general_tolerance_mm: float = 0.2


POLYLINE_STEP_MM = 1.0
"""Curves other than lines and full circles (arcs, the marking's letters, intersection curves) become polylines
with a vertex about every this many mm of arc length: 0.02 mm chordal error on a 6 mm radius, invisible at 2:1."""
POLYLINE_MIN_SEGMENTS = 4
"""Fewest segments of such a polyline (a short letter stroke)."""
POLYLINE_MAX_SEGMENTS = 180
"""Most segments of such a polyline (a 2° step on a full turn)."""


def _r(x: float) -> float:
    return round(float(x), 4) + 0.0


def _edges_2d(edges, axes: tuple[int, int]):
    """Lines, full circles and polylines (everything else, 1° or 0.5 mm steps) of build123d edges, in the 2D
    coordinates ``axes`` (indices of x, y, z)."""
    lines, circles, polys = [], [], []
    i, j = axes
    for e in edges:
        kind = e.geom_type.name
        a, b = tuple(e.start_point()), tuple(e.end_point())
        if kind == "LINE":
            if math.dist(a, b) > 1e-6:
                lines.append((_r(a[i]), _r(a[j]), _r(b[i]), _r(b[j])))
            continue
        if kind == "CIRCLE" and e.is_closed:
            c = tuple(e.arc_center)
            circles.append((_r(c[i]), _r(c[j]), _r(e.radius)))
            continue
        n = max(POLYLINE_MIN_SEGMENTS, min(POLYLINE_MAX_SEGMENTS, int(math.ceil(e.length / POLYLINE_STEP_MM))))
        pts = [tuple(e.position_at(k / n)) for k in range(n + 1)]
        polys.append(tuple((_r(p[i]), _r(p[j])) for p in pts))
    return tuple(sorted(lines)), tuple(sorted(circles)), tuple(sorted(polys))


def top_view(local_solid) -> View:
    """Hidden-line projection of ``local_solid`` (part frame) looking down its z axis: x right, y up."""
    visible, hidden = local_solid.project_to_viewport((0.0, 0.0, 1000.0), (0.0, 1.0, 0.0), (0.0, 0.0, 0.0))
    lines, circles, polys = _edges_2d(visible, (0, 1))
    hl, hc, hp = _edges_2d(hidden, (0, 1))
    return View("top", "TOP VIEW", lines, circles, polys, hl, hc, hp)


def section_view(local_solid, y0: float = 0.0) -> View:
    """Section of ``local_solid`` by the plane y = ``y0`` (through the part's axis), seen with x right, z up."""
    import build123d as bd

    plane = bd.Plane(origin=(0.0, y0, 0.0), x_dir=(1.0, 0.0, 0.0), z_dir=(0.0, 1.0, 0.0))
    cut = local_solid & (plane * bd.Rectangle(2000.0, 2000.0))
    lines, circles, polys = _edges_2d(cut.edges(), (0, 2))
    return View("section", "SECTION A-A", lines, circles, polys)


def _local(part, lay):
    """``part.solid`` in its local frame: a ring's or plug's (origin on the ring centre in the cube-face plane, z
    outward), or a panel's (origin on the face centre at the panel's inner face)."""
    from fixators.geometry import face_plane

    if part.ring is not None:
        ring = lay.ring(part.ring)
        plane = face_plane(ring.geo.face, 0.0, lay.half, ring.uv)
    else:
        plane = face_plane(part.face, lay.c, lay.half)
    # a located view of the same B-rep: Plane.to_local_coords deep-copies the shape (~2 s for a ring)
    from build123d import Shape
    from build123d.topology.shape_core import downcast

    return Shape.cast(downcast(part.solid.wrapped.Moved(plane.location.inverse().wrapped)))


def _ring_dimensions(lay, ring, tol: float, general: float) -> list[Dimension]:
    """The pinning radii and their plane, the spigot and its fit, the seal bore, heights, screw holes."""
    clr = lay.printer.clearance_mm
    datum = ring.c + ring.s
    hole = lay.fastener["clearance_hole_mm"]
    dims = [
        Dimension("r_in", "hdia", "section", 2 * ring.r_in, tol, "pinning: edge (knife) in the cube-face plane",
                  (-ring.r_in, 0.0), (ring.r_in, 0.0), side=-1),
        Dimension("r_out", "hdia", "section", 2 * ring.r_out, tol, "pinning: edge (knife) in the cube-face plane",
                  (-ring.r_out, 0.0), (ring.r_out, 0.0), side=-1),
        Dimension("spigot", "hdia", "section", 2 * ring.r_spigot, tol,
                  f"clearance: in panel seat Ø{2 * ring.r_hole:.2f} ({clr:g} mm per side)",
                  (-ring.r_spigot, ring.c), (ring.r_spigot, ring.c), side=1),
        Dimension("datum_height", "vlin", "section", datum, tol,
                  "pinning: plane to the tab underside (axial datum on the panel)",
                  (ring.r_spigot, 0.0), (ring.r_spigot, datum), side=1, diameter=False),
        Dimension("height", "vlin", "section", ring.height, general, "general: overall",
                  (-ring.r_spigot, 0.0), (-ring.r_spigot, ring.height), side=-1, diameter=False),
        Dimension("screw_hole", "dia", "top", hole, general, f"screw: clearance for {lay.config.fastener} (ISO 273 medium)",
                  _polar(ring.r_screw, ring.screw_angles[0]), angle_deg=ring.screw_angles[0] + 45.0),
        Dimension("screw_circle", "dia", "top", 2 * ring.r_screw, general, "general: screw circle; inserts in the panel",
                  (0.0, 0.0), angle_deg=ring.screw_angles[0]),
    ]
    if ring.plug:
        g = ring.gland
        dims.append(Dimension("seal_bore", "hdia", "section", 2 * ring.r_seal, tol,
                              f"sliding: O-ring bore for {g.dash}: {g.squeeze_min:.0%}–{g.squeeze_max:.0%} squeeze over ±{tol:g}",
                              (-ring.r_seal, datum), (ring.r_seal, datum), side=1))
        dims += _lead_in_dimensions(ring, general)
    if ring.inlet:
        dims.append(_sprue_dimension(lay, ring, general))
    return dims


def _lead_in_dimensions(ring, general: float) -> list[Dimension]:
    """The seal bore's lead-in chamfer at the ring top: its length along the axis and its mouth diameter."""
    from fixators.geometry import LEAD_IN_ANGLE_DEG, LEAD_IN_LENGTH_MM

    mouth = ring.r_seal + LEAD_IN_LENGTH_MM * math.tan(math.radians(LEAD_IN_ANGLE_DEG))
    top = ring.height
    what = f"{LEAD_IN_LENGTH_MM:g} long at {LEAD_IN_ANGLE_DEG:g}° to the axis: the O-ring enters without being cut"
    return [Dimension("lead_in", "vlin", "section", LEAD_IN_LENGTH_MM, general, f"sliding: seal-bore lead-in, {what}",
                      (_r(mouth), _r(top - LEAD_IN_LENGTH_MM)), (_r(mouth), _r(top)), side=1, diameter=False),
            Dimension("lead_in_mouth", "hdia", "section", 2 * mouth, general, f"sliding: lead-in mouth, {what}",
                      (_r(-mouth), _r(top)), (_r(mouth), _r(top)), side=1)]


def _sprue_dimension(lay, ring, general: float) -> Dimension:
    """The breakable neck of the inlet channel at its mouth in the wetted face (hidden in the top view)."""
    from fixators.geometry import SPRUE_NECK_LENGTH_MM, sprue_neck_diameter

    neck = sprue_neck_diameter(lay.config.inlet_channel_diameter_mm)
    return Dimension("sprue_neck", "dia", "top", neck, general,
                     f"general: breakable sprue, neck {SPRUE_NECK_LENGTH_MM:g} long at the channel's mouth in the "
                     f"wetted face (hidden; Ø{lay.config.inlet_channel_diameter_mm:g} channel above): the cured resin "
                     "snaps off here", _polar(ring.r_channel, ring.boss_angle), angle_deg=ring.boss_angle + 45.0)


def _polar(r: float, deg: float) -> tuple[float, float]:
    return (_r(r * math.cos(math.radians(deg))), _r(r * math.sin(math.radians(deg))))


def _plug_dimensions(lay, ring, with_inflation: bool, tol: float, general: float) -> list[Dimension]:
    """Body (sliding fit in the seal bore), O-ring groove bottom and width, cap, length."""
    from fixators.geometry import plug_dimensions

    d = plug_dimensions(lay, ring, with_inflation)
    g = ring.gland
    clr = lay.printer.clearance_mm
    return [
        Dimension("body", "hdia", "section", 2 * d.body_r, tol,
                  f"sliding: in seal bore Ø{2 * ring.r_seal:.2f} ({clr:g} mm per side)",
                  (-d.body_r, d.bottom), (d.body_r, d.bottom), side=-1),
        Dimension("groove", "hdia", "section", 2 * d.groove_r, tol,
                  f"sliding: gland of {g.dash} ({g.id_mm:g} x {g.cord_mm:g}): stretch {g.stretch:.0%}, fill ≤ {g.fill_max:.0%}",
                  (-d.groove_r, d.groove_z0), (d.groove_r, d.groove_z0), side=-1),
        Dimension("groove_width", "vlin", "section", d.groove_width, tol, f"sliding: gland width of {g.dash}",
                  (d.groove_r, d.groove_z0), (d.groove_r, d.groove_z0 + d.groove_width), side=1, diameter=False),
        Dimension("cap", "hdia", "section", 2 * d.cap_r, general, "general: rests on the ring top (axial stop)",
                  (-d.cap_r, d.top + d.cap_t), (d.cap_r, d.top + d.cap_t), side=1),
        Dimension("length", "vlin", "section", d.top + d.cap_t - d.bottom, general, "general: overall",
                  (-d.cap_r, d.bottom), (-d.cap_r, d.top + d.cap_t), side=-1, diameter=False),
    ]


def _panel_dimensions(lay, face, view: View, tol: float, general: float) -> list[Dimension]:
    """Outline, thickness, the ring seats and their fit, insert and joint holes."""
    x0, y0, x1, y1 = view.bounds()
    fast = lay.fastener
    from fixators.layout import INSERT_HOLE_EXTRA_MM

    depth = fast["insert_length_mm"] + INSERT_HOLE_EXTRA_MM
    dims = [
        Dimension("width_u", "hdia", "top", x1 - x0, general, "general: outline", (x0, y0), (x1, y0), side=-1, diameter=False),
        Dimension("width_v", "vlin", "top", y1 - y0, general, "general: outline", (x1, y0), (x1, y1), side=1, diameter=False),
        Dimension("thickness", "vlin", "section", lay.s, general,
                  "general: inner face on the bed; ring tabs seat on the outer face", (x1, 0.0), (x1, lay.s), side=1,
                  diameter=False),
    ]
    # the seats on this panel (a piece of a split panel holds only the seats inside its outline)
    rings = [r for r in lay.rings if r.geo.face == face and x0 < r.uv[0] < x1 and y0 < r.uv[1] < y1]
    for k, r in enumerate(rings):
        dims.append(Dimension(f"seat_{k}", "dia", "top", 2 * r.r_hole, tol,
                              f"clearance: ring seat on spigot Ø{2 * r.r_spigot:.2f} "
                              f"({lay.printer.clearance_mm:g} mm per side)", r.uv, angle_deg=135.0))
    if rings:
        r = rings[0]
        dims.append(Dimension("insert_hole", "dia", "top", fast["insert_hole_mm"], general,
                              f"insert: heat-set insert {fast['insert_outer_mm']:g} x {fast['insert_length_mm']:g}, hole "
                              f"{depth:g} deep", _polar_at(r.uv, r.r_screw, r.screw_angles[0]),
                              angle_deg=r.screw_angles[0] + 45.0))
    return dims


def _joint_dimensions(lay, part, general: float) -> list[Dimension]:
    """A piece of a split panel: the first split joint of each kind it holds — the heat-set insert's hole in its butt
    face (depth along the screw, hidden) or the screw head's pocket (length along the screw, open to the outer
    face) — with how many of each the piece has (``fixators.layout.SplitJoint``)."""
    from fixators.build import panel_name
    from fixators.layout import SPLIT_END_WALL_MM, split_joint_numbers

    split = lay.splits.get(part.face) if part.role == "panel" else None
    if split is None:
        return []
    k = int(part.name[len(panel_name(part.face)):])
    fast = lay.fastener
    numbers = split_joint_numbers(lay)
    hole, pocket = numbers["insert_hole_depth"], numbers["pocket_length"]
    inserts = [j for j in split.joints if j.pieces[0] == k]
    pockets = [j for j in split.joints if j.pieces[1] == k]
    dims = []
    if inserts:
        j = inserts[0]
        dims.append(_along_joint(j, "joint_insert", 0.0, hole, -j.pocket_side, general,
                                 f"insert: {len(inserts)}× heat-set insert {fast['insert_outer_mm']:g} x "
                                 f"{fast['insert_length_mm']:g} in the butt face, hole Ø{fast['insert_hole_mm']:g} "
                                 f"{hole:g} deep (hidden), axis {j.z:.2f} above the inner face"))
    if pockets:
        j = pockets[0]
        dims.append(_along_joint(j, "joint_pocket", SPLIT_END_WALL_MM, SPLIT_END_WALL_MM + pocket, j.pocket_side,
                                 general, f"screw: {len(pockets)}× pocket for the {lay.config.fastener} joint screw's "
                                 f"head, {numbers['pocket_width']:g} wide; clearance "
                                 f"hole Ø{fast['clearance_hole_mm']:g} through the {SPLIT_END_WALL_MM:g} mm end wall"))
    return dims


def _along_joint(joint, name: str, start: float, end: float, side: int, general: float, fit: str) -> Dimension:
    """A linear top-view dimension along a split joint's screw axis, ``start`` to ``end`` mm from the cut."""
    along = 0 if joint.axis == "u" else 1

    def point(depth: float) -> tuple[float, float]:
        p = [0.0, 0.0]
        p[along], p[1 - along] = joint.at + side * depth, joint.across
        return (_r(p[0]), _r(p[1]))

    return Dimension(name, "hdia" if along == 0 else "vlin", "top", end - start, general, fit, point(start),
                     point(end), side=1, diameter=False)


def _polar_at(centre, r: float, deg: float) -> tuple[float, float]:
    x, y = _polar(r, deg)
    return (_r(centre[0] + x), _r(centre[1] + y))


FITTING_VIEW_MARGIN_MM = 2.0
"""Room around the fitting's pocket (and below its base, for the channel's end) in the fitting's section view."""
FITTING_VIEW_BELOW_MM = 3.0
"""How far below the fitting's base the section B–B reaches (the channel arriving at it)."""
FIT_CLASSES = {"pinning": "critical: the liquid's contact line pins here",
               "clearance": "clearance fit between printed parts ({clr:g} mm per side)",
               "sliding": "sliding fit with an O-ring seal ({clr:g} mm per side)",
               "screw": "ISO 273 medium clearance for the screw",
               "insert": "heat-set insert: interference, the insert melts into the hole",
               "luer": "ISO 80369-7 female Luer lock, 6 % taper (mates a male Luer)",
               "barb": "hose barb: interference with the hose ID ({hose:g} mm)",
               "general": "general tolerance"}
"""The fit classes of the drawings (instead of one global clearance): each critical dimension names one, and the
sheet's notes list the classes it uses with the class's meaning for this printer."""


def fitting_axis(part, lay) -> tuple[float, float, float] | None:
    """(x, y, z of the base) of the recessed fitting a part carries, in the part's local frame (the ring's frame:
    origin on the ring centre in the cube-face plane, z outward), or None: the inlet ring carries the inlet fitting
    on its boss, a plug with the inflation port carries it on its axis on top of its cap.

        >>> fitting_axis(fixator.part("plug_inflation_px0"), fixator.layout)     # doctest: +SKIP
        (0.0, 0.0, 26.5)
    """
    from fixators.geometry import CAP_THICKNESS_MM

    if part.ring is None:
        return None
    ring = lay.ring(part.ring)
    if part.role.startswith("ring") and ring.inlet and ring.boss_angle is not None:
        x, y = _polar(ring.r_boss, ring.boss_angle)
        return (x, y, _r(ring.c + ring.s + ring.f))
    if part.role.startswith("plug") and "inflation" in part.role:
        return (0.0, 0.0, _r(ring.height + CAP_THICKNESS_MM))
    return None


def fitting_view(local_solid, axis: tuple[float, float, float], lay) -> View:
    """Section B–B: the part cut by the plane through the fitting's axis (parallel to x), cropped to the fitting
    and its pocket, in coordinates across the axis (x = 0 on it) and the part's z."""
    import build123d as bd

    from fixators.layout import fitting_pocket_radius, fitting_recess

    x0, y0, base = axis
    half = fitting_pocket_radius(lay.config, lay.printer) + lay.printer.min_wall_mm + FITTING_VIEW_MARGIN_MM
    z0, z1 = base - FITTING_VIEW_BELOW_MM, base + fitting_recess(lay.config) + FITTING_VIEW_MARGIN_MM
    moved = bd.Pos(-x0, -y0, 0.0) * local_solid
    crop = bd.Pos(0.0, 0.0, z0) * bd.Box(2 * half, 2 * half, z1 - z0, align=(bd.Align.CENTER, bd.Align.CENTER,
                                                                                bd.Align.MIN))
    view = section_view(moved & crop)
    return View("fitting", "SECTION B-B (FITTING)", view.lines, view.circles, view.polylines)


def _fitting_dimensions(lay, axis, tol: float, general: float) -> list[Dimension]:
    """The recessed fitting in section B–B: boss, bore (Luer mouth or barb channel), barb crest and stem, pocket,
    boss length (flush with the part's outer face) and the Luer bore's depth."""
    from fixators.geometry import BARB_LENGTH_MM, BARB_POSITIONS_MM, LUER_BORE_DEPTH_MM, LUER_MOUTH_D_MM
    from fixators.layout import LUER_BOSS_R_MM, barb_bore_radius, barb_radii, fitting_pocket_radius, fitting_recess

    base = axis[2]
    h = fitting_recess(lay.config)
    tip = base + h
    pocket = fitting_pocket_radius(lay.config, lay.printer)
    dims = [Dimension("fitting_pocket", "hdia", "fitting", 2 * pocket, general, "general: pocket around the fitting",
                      (-pocket, tip), (pocket, tip), side=1)]
    if lay.config.fitting == "luer-lock":
        mouth = LUER_MOUTH_D_MM / 2
        return dims + [
            Dimension("fitting_boss", "hdia", "fitting", 2 * LUER_BOSS_R_MM, tol, "luer: female Luer boss",
                      (-LUER_BOSS_R_MM, base + h / 2), (LUER_BOSS_R_MM, base + h / 2), side=-1),
            Dimension("fitting_bore", "hdia", "fitting", LUER_MOUTH_D_MM, tol, "luer: bore at the mouth",
                      (-mouth, tip), (mouth, tip), side=1),
            Dimension("fitting_length", "vlin", "fitting", h, general, "general: boss tip flush with the outer face",
                      (LUER_BOSS_R_MM, base), (LUER_BOSS_R_MM, tip), side=1, diameter=False),
            Dimension("fitting_bore_depth", "vlin", "fitting", LUER_BORE_DEPTH_MM, tol, "luer: taper length",
                      (-mouth, tip - LUER_BORE_DEPTH_MM), (-mouth, tip), side=-1, diameter=False),
        ]
    channel = lay.config.inflation_channel_diameter_mm / 2 if axis[:2] == (0.0, 0.0) else \
        lay.config.inlet_channel_diameter_mm / 2
    stem, crest = barb_radii(lay.config, lay.printer)
    bore = barb_bore_radius(lay.config, lay.printer, channel)
    crest_z = tip - BARB_POSITIONS_MM[0] - BARB_LENGTH_MM
    return dims + [
        Dimension("fitting_crest", "hdia", "fitting", 2 * crest, tol, "barb: crest", (-crest, crest_z), (crest, crest_z),
                  side=-1),
        Dimension("fitting_stem", "hdia", "fitting", 2 * stem, tol, "barb: stem (root) under the hose",
                  (-stem, tip), (stem, tip), side=1),
        Dimension("fitting_bore", "hdia", "fitting", 2 * bore, general, "general: channel through the barb",
                  (-bore, tip), (bore, tip), side=1),
        Dimension("fitting_length", "vlin", "fitting", h, general, "general: barb tip flush with the outer face",
                  (stem, base), (stem, tip), side=1, diameter=False),
    ]


def _fit_notes(dims, lay) -> tuple[str, ...]:
    """One note line per fit class the sheet's dimensions use (:data:`FIT_CLASSES`)."""
    used = []
    for d in dims:
        key = d.fit.split(":")[0] if ":" in d.fit else ""
        if key in FIT_CLASSES and key not in used and key != "general":
            used.append(key)
    clr, hose = lay.printer.clearance_mm, lay.config.hose_inner_diameter_mm
    return tuple(f"Fit {key}: {FIT_CLASSES[key].format(clr=clr, hose=hose)}." for key in used)


def part_sheet(part, lay, variant: str, quantity: int = 1) -> Sheet:
    """The drawing sheet of one printed part of the fixator laid out as ``lay``.

        >>> part_sheet(fixator.part("ring_px0"), fixator.layout, "v1").part_number
        'LF-v1-RPX0'
    """
    tol = lay.printer.tolerance_mm
    general = GENERAL_TOLERANCE_FACTOR * tol
    local = _local(part, lay)
    top = top_view(local)
    if part.role.startswith("panel"):
        # through a ring seat of this panel (or piece of a split panel), else across the piece's middle
        x0, y0, x1, y1 = top.bounds()
        rings = [r for r in lay.rings if r.geo.face == part.face and x0 < r.uv[0] < x1 and y0 < r.uv[1] < y1]
        section = section_view(local, rings[0].uv[1] if rings else _r((y0 + y1) / 2))
        dims = _panel_dimensions(lay, part.face, top, tol, general) + _joint_dimensions(lay, part, general)
    else:
        section = section_view(local)
        ring = lay.ring(part.ring)
        dims = (_plug_dimensions(lay, ring, "inflation" in part.role, tol, general) if part.role.startswith("plug")
                else _ring_dimensions(lay, ring, tol, general))
    views = (top, section)
    axis = fitting_axis(part, lay)
    if axis is not None:
        views += (fitting_view(local, axis, lay),)
        dims = dims + _fitting_dimensions(lay, axis, tol, general)
    notes = (f"Tolerances: pinning radii, seats and gland ±{tol:g} mm (printer tolerance); others ±{general:g} mm.",
             f"Print: {part.bed_face}; no support. Fits: clearance {lay.printer.clearance_mm:g} mm per side.",
             (f"Marking: '{part.marking.text}' debossed {MARK_DEPTH_MM:g} mm, {part.marking.size:g} mm bold, on the "
              f"{part.marking.face}." if part.marking is not None else "Marking: no room on a non-functional face."),
             f"Role: {part.role}.") + _fit_notes(dims, lay)
    return Sheet(part=part.name, part_number=part_number(variant, part.name), revision=REVISION,
                 material=part.material, quantity=quantity, role=part.role, views=views,
                 dimensions=tuple(dims), notes=notes, general_tolerance_mm=general)


def fixator_sheets(fixator, variant: str) -> tuple[Sheet, ...]:
    """Every printed part's sheet, in the fixator's part order (needs ``fixator.layout``)."""
    if fixator.layout is None:
        raise ValueError("fixator.layout is None: drawings need the layout build_fixator stores")
    return tuple(part_sheet(p, fixator.layout, variant) for p in fixator.printed_parts)


# ------------------------------------------------------------------------------------------------ sheet layout


def _extent(view: View, dims: list[Dimension], scale: float) -> tuple[float, float, float, float]:
    """Bounds of a view in model mm, grown by the room its stacked dimensions take on the sheet."""
    x0, y0, x1, y1 = view.bounds()

    even = (DIM_STEP_MM * (1 + sum(1 for d in dims if d.kind != "dia")) / 2 + TEXT_MM) / scale  # half each side

    def room(kind: str, side: int) -> float:  # the side's stacked dimension lines, the last one's text beyond them
        stacked = DIM_STEP_MM * sum(1 for d in dims if d.kind == kind and d.side == side) + TEXT_MM + DIM_TEXT_GAP_MM
        return max(even, stacked / scale)

    leader = DIA_TEXT_ROOM_MM / scale if any(d.kind == "dia" for d in dims) else 0.0
    return (x0 - room("vlin", -1) - leader, y0 - room("hdia", -1), x1 + room("vlin", 1) + leader,
            y1 + room("hdia", 1) + leader)


def choose_scale(sheet: Sheet) -> float:
    """The largest of :data:`STANDARD_SCALES` at which the views and their dimensions fit the drawing area beside
    the title block (:func:`_arrangement`).

        >>> choose_scale(part_sheet(fixator.part("ring_px0"), fixator.layout, "v1"))   # doctest: +SKIP
        1.0
    """
    for scale in STANDARD_SCALES:
        if _arrangement(sheet, scale) is not None:
            return scale
    return STANDARD_SCALES[-1]


def _arrangement(sheet: Sheet, scale: float, force: bool = False):
    """Where each view goes at ``scale``: ``[(view, box, dx, dy)]`` (model mm; ``box`` from :func:`_extent`, the
    view drawn shifted by ``(dx, dy)``), or None when the views do not fit the drawing area beside the title block
    (``force``: place them anyway). The views fill columns left to right, each stacked top-down while it fits the
    area's height; the columns are centred on the area."""
    k = 1.0 / scale
    gap, vgap = VIEW_GAP_MM * k, STACK_GAP_MM * k
    area_x0, area_w = BORDER_MM * k, (SHEET_MM[0] - 2 * BORDER_MM) * k
    area_y0 = (BORDER_MM + TITLE_BLOCK_MM[1]) * k
    area_h = (SHEET_MM[1] - 2 * BORDER_MM - TITLE_BLOCK_MM[1] - 2 * TEXT_MM) * k  # room for the top view's title
    columns: list[list] = []
    for view in sheet.views:
        box = _extent(view, [d for d in sheet.dimensions if d.view == view.name], scale)
        height = sum(b[3] - b[1] + vgap for _, b in columns[-1]) + box[3] - box[1] if columns else math.inf
        if height <= area_h:
            columns[-1].append((view, box))
        else:
            columns.append([(view, box)])
    widths = [max(b[2] - b[0] for _, b in col) for col in columns]
    heights = [sum(b[3] - b[1] for _, b in col) + vgap * (len(col) - 1) for col in columns]
    total = sum(widths) + gap * (len(columns) - 1)
    if not force and (total > area_w or max(heights) > area_h):
        return None
    placed = []
    x = area_x0 + (area_w - total) / 2
    for col, width, height in zip(columns, widths, heights, strict=True):
        top = area_y0 + (area_h + height) / 2
        for view, box in col:
            placed.append((view, box, x + (width - (box[2] - box[0])) / 2 - box[0], top - box[3]))
            top -= box[3] - box[1] + vgap
        x += width + gap
    return placed


def scale_label(scale: float) -> str:
    """``2:1``, ``1:1``, ``1:2`` …

        >>> scale_label(0.5), scale_label(2.0)
        ('1:2', '2:1')
    """
    return f"{scale:g}:1" if scale >= 1 else f"1:{1 / scale:g}"


# ------------------------------------------------------------------------------------------------ DXF, SVG, PDF

_LAYERS = {"OUTLINE": (7, 50, "Continuous"), "HIDDEN": (8, 25, "DASHED"), "DIM": (1, 18, "Continuous"),
           "TEXT": (7, 25, "Continuous"), "FRAME": (7, 50, "Continuous"), "AXIS": (3, 18, "CENTER")}
"""DXF layers: colour (ACI), lineweight (1/100 mm), linetype."""


def _draw_view(msp, view: View, dx: float, dy: float) -> None:
    for layer, lines, circles, polys in (("OUTLINE", view.lines, view.circles, view.polylines),
                                         ("HIDDEN", view.hidden_lines, view.hidden_circles, view.hidden_polylines)):
        for x1, y1, x2, y2 in lines:
            msp.add_line((x1 + dx, y1 + dy), (x2 + dx, y2 + dy), dxfattribs={"layer": layer})
        for cx, cy, r in circles:
            msp.add_circle((cx + dx, cy + dy), r, dxfattribs={"layer": layer})
        for poly in polys:
            msp.add_lwpolyline([(x + dx, y + dy) for x, y in poly], dxfattribs={"layer": layer})


def _dim_text(d: Dimension) -> str:
    sign = "%%c" if d.kind != "dia" and d.diameter else ""  # a DIAMETER dimension adds its Ø itself
    return f"{sign}<> %%p{d.tolerance:g}" if d.tolerance > 0 else f"{sign}<>"


def _draw_dimensions(msp, dims: list[Dimension], box, dx: float, dy: float, k: float) -> None:
    """The view's dimensions, linear ones stacked outside its box ``box`` (model mm, before the offset)."""
    x0, y0, x1, y1 = box
    stack = {(-1, "hdia"): 0, (1, "hdia"): 0, (-1, "vlin"): 0, (1, "vlin"): 0}
    override = {**DIMSTYLE, "dimscale": k}
    for d in dims:
        p1 = (d.p1[0] + dx, d.p1[1] + dy)
        p2 = (d.p2[0] + dx, d.p2[1] + dy)
        attribs = {"layer": "DIM"}
        if d.kind == "dia":
            dim = msp.add_diameter_dim(p1, radius=d.value / 2, angle=d.angle_deg, text=_dim_text(d), override=override,
                                       dxfattribs=attribs)
        else:
            stack[(d.side, d.kind)] += 1
            offset = stack[(d.side, d.kind)] * DIM_STEP_MM * k
            if d.kind == "hdia":
                base = ((p1[0] + p2[0]) / 2, (y0 - offset if d.side < 0 else y1 + offset) + dy)
                angle = 0.0
            else:
                base = ((x0 - offset if d.side < 0 else x1 + offset) + dx, (p1[1] + p2[1]) / 2)
                angle = 90.0
            dim = msp.add_linear_dim(base=base, p1=p1, p2=p2, angle=angle, text=_dim_text(d), override=override,
                                     dxfattribs=attribs)
        dim.render()
        dim.dimension.set_xdata(XDATA_APP, [(1000, d.name), (1040, round(d.value, 4)), (1040, d.tolerance),
                                            (1000, d.fit[:250])])


def _text(msp, text: str, x: float, y: float, height: float) -> None:
    msp.add_text(text, height=height, dxfattribs={"layer": "TEXT", "insert": (x, y)})


def _title_block(msp, sheet: Sheet, scale: float, k: float, index: int, count: int) -> None:
    """The title block in the bottom-right corner, rows of (label, value), then the notes above it."""
    W = SHEET_MM[0] * k
    bw, bh = TITLE_BLOCK_MM[0] * k, TITLE_BLOCK_MM[1] * k
    x0, y0 = W - BORDER_MM * k - bw, BORDER_MM * k
    msp.add_lwpolyline([(x0, y0), (x0 + bw, y0), (x0 + bw, y0 + bh), (x0, y0 + bh)], close=True,
                       dxfattribs={"layer": "FRAME"})
    rows = (("PART NUMBER", sheet.part_number), ("PART", sheet.part), ("REVISION", sheet.revision),
            ("MATERIAL", sheet.material), ("QUANTITY", str(sheet.quantity)), ("SCALE", scale_label(scale)),
            ("UNITS", f"mm; general tolerance ±{sheet.general_tolerance_mm:g}"),
            ("SHEET", f"{index} of {count}; first-angle projection; LiquiFab CAD"))
    step = bh / len(rows)
    for i, (label, value) in enumerate(rows):
        y = y0 + bh - (i + 1) * step
        if i:
            msp.add_line((x0, y + step), (x0 + bw, y + step), dxfattribs={"layer": "FRAME"})
        _text(msp, label, x0 + 2 * k, y + 2 * k, SMALL_TEXT_MM * k)
        _text(msp, value, x0 + 38 * k, y + 2 * k, TEXT_MM * k if i < 2 else SMALL_TEXT_MM * k)
    msp.add_line((x0 + 36 * k, y0), (x0 + 36 * k, y0 + bh), dxfattribs={"layer": "FRAME"})
    for i, note in enumerate(sheet.notes):
        _text(msp, note, BORDER_MM * k + 3 * k, y0 + (3 + i * 4.5) * k, SMALL_TEXT_MM * k)


def sheet_document(sheet: Sheet, index: int = 1, count: int = 1):
    """The ezdxf document of ``sheet``: frame, views at true size, dimensions, title block (see module docstring).

        >>> sheet_document(sheet).modelspace().query("DIMENSION")   # doctest: +SKIP
    """
    import ezdxf

    scale = choose_scale(sheet)
    k = 1.0 / scale
    with _fixed_metadata():
        doc = ezdxf.new("R2010", setup=True, units=ezdxf.units.MM)
    doc.appids.add(XDATA_APP)
    for name, (color, weight, linetype) in _LAYERS.items():
        doc.layers.add(name, color=color, lineweight=weight, linetype=linetype)
    msp = doc.modelspace()
    W, H = SHEET_MM[0] * k, SHEET_MM[1] * k
    msp.add_lwpolyline([(BORDER_MM * k, BORDER_MM * k), (W - BORDER_MM * k, BORDER_MM * k),
                        (W - BORDER_MM * k, H - BORDER_MM * k), (BORDER_MM * k, H - BORDER_MM * k)], close=True,
                       dxfattribs={"layer": "FRAME"})
    for view, box, dx, dy in _arrangement(sheet, scale, force=True):
        _draw_view(msp, view, dx, dy)
        _draw_dimensions(msp, [d for d in sheet.dimensions if d.view == view.name], view.bounds(), dx, dy, k)
        _text(msp, view.title, box[0] + dx, box[3] + dy, TEXT_MM * k)
    _title_block(msp, sheet, scale, k, index, count)
    doc.header["$LIMMIN"] = (0.0, 0.0)
    doc.header["$LIMMAX"] = (W, H)
    return doc


@contextlib.contextmanager
def _fixed_metadata():
    """ezdxf writes fixed dates, GUIDs and creator marker inside (its option for reproducible files)."""
    import ezdxf

    previous = ezdxf.options.write_fixed_meta_data_for_testing
    ezdxf.options.write_fixed_meta_data_for_testing = True
    try:
        yield
    finally:
        ezdxf.options.write_fixed_meta_data_for_testing = previous


def _register_classes(doc) -> None:
    """Register the CLASS entries in a fixed order before ``doc.write``: ezdxf adds those of the entity types in
    use by iterating a set of type names, whose order differs between processes and threads (a Dask worker wrote
    LAYOUT and ACDBPLACEHOLDER swapped); ``write`` then finds them all registered."""
    from ezdxf.sections.classes import REQ_R2004, REQUIRED_CLASSES

    for name in REQUIRED_CLASSES.get(doc.dxfversion, REQ_R2004):
        doc.classes.add_class(name)
    for name in sorted(doc.entitydb.dxf_types_in_use()):
        doc.classes.add_class(name)


def _dxf_bytes(doc) -> bytes:
    stream = io.StringIO()
    _register_classes(doc)
    with _fixed_metadata():
        doc.write(stream)
    return stream.getvalue().encode("utf-8")


def _frontend(doc, backend):
    from ezdxf.addons.drawing import Frontend, RenderContext, config

    cfg = config.Configuration(background_policy=config.BackgroundPolicy.WHITE, color_policy=config.ColorPolicy.BLACK)
    return Frontend(RenderContext(doc), backend, config=cfg)


def _sheet_box(doc):
    from ezdxf.math import BoundingBox2d

    return BoundingBox2d([doc.header["$LIMMIN"], doc.header["$LIMMAX"]])


def render_sheet(doc) -> tuple[bytes, bytes]:
    """(SVG, PDF page content) of a sheet's document: one ezdxf rendering pass recorded once and played to both
    backends, so the two agree and the PDF does not depend on what was rendered before."""
    from ezdxf.addons.drawing import layout, svg

    backend = svg.SVGBackend()
    _frontend(doc, backend).draw_layout(doc.modelspace())
    x1 = doc.header["$LIMMAX"][0]
    page = _PdfPage(SHEET_MM[0] * _PT_PER_MM / x1)
    backend.player().replay(page)  # before the SVG writer transforms the recordings in place
    content = ("1 J 1 j\n" + "\n".join(page.ops) + "\n").encode("ascii")
    sheet = layout.Page(SHEET_MM[0], SHEET_MM[1], layout.Units.mm)
    return backend.get_string(sheet, render_box=_sheet_box(doc)).encode("utf-8"), content


PDF_FLATTENING_MM = 0.05
"""Chordal tolerance (model mm) when the PDF writer flattens curves and glyph outlines into line segments."""
_PT_PER_MM = 72.0 / 25.4


class _PdfPage:
    """An ezdxf drawing backend (``BackendInterface``) that writes PDF path operators for one page: strokes and
    even-odd fills, model coordinates scaled by ``factor`` (PDF points per model mm)."""

    def __init__(self, factor: float) -> None:
        self.factor = factor
        self.ops: list[str] = []

    def _xy(self, v) -> str:
        return f"{v.x * self.factor:.2f} {v.y * self.factor:.2f}"

    def _style(self, properties, fill: bool) -> str:
        color = properties.color[1:7] or "000000"
        r, g, b = (int(color[i:i + 2], 16) / 255 for i in (0, 2, 4))
        if fill:
            return f"{r:.3f} {g:.3f} {b:.3f} rg"
        width = max(properties.lineweight, 0.13) * _PT_PER_MM
        return f"{r:.3f} {g:.3f} {b:.3f} RG {width:.2f} w"

    def _polyline(self, vertices, close: bool) -> str:
        if len(vertices) < 2:
            return ""
        ops = [f"{self._xy(vertices[0])} m"] + [f"{self._xy(v)} l" for v in vertices[1:]]
        return " ".join(ops + (["h"] if close else []))

    def configure(self, config) -> None:
        self.flatten = PDF_FLATTENING_MM

    def enter_entity(self, entity, properties) -> None:
        pass

    def exit_entity(self, entity) -> None:
        pass

    def set_background(self, color) -> None:
        pass

    def draw_point(self, pos, properties) -> None:
        self.draw_line(pos, pos, properties)

    def draw_line(self, start, end, properties) -> None:
        self.ops.append(f"{self._style(properties, False)} {self._xy(start)} m {self._xy(end)} l S")

    def draw_solid_lines(self, lines, properties) -> None:
        body = " ".join(f"{self._xy(a)} m {self._xy(b)} l" for a, b in lines)
        if body:
            self.ops.append(f"{self._style(properties, False)} {body} S")

    def draw_path(self, path, properties) -> None:
        body = self._polyline(list(path.flattening(PDF_FLATTENING_MM)), False)
        if body:
            self.ops.append(f"{self._style(properties, False)} {body} S")

    def draw_filled_paths(self, paths, properties) -> None:
        body = " ".join(self._polyline(list(p.flattening(PDF_FLATTENING_MM)), True) for p in paths if len(p))
        if body.strip():
            self.ops.append(f"{self._style(properties, True)} {body} f*")

    def draw_filled_polygon(self, points, properties) -> None:
        body = self._polyline(points.vertices(), True)
        if body:
            self.ops.append(f"{self._style(properties, True)} {body} f*")

    def draw_image(self, image_data, properties) -> None:
        pass

    def clear(self) -> None:
        self.ops.clear()

    def finalize(self) -> None:
        pass


def pdf_bytes(contents: list[bytes]) -> bytes:
    """A minimal PDF 1.4 (one A3 landscape page per content stream, Flate-compressed, no dates): byte-identical for
    identical input."""
    import zlib

    width, height = SHEET_MM[0] * _PT_PER_MM, SHEET_MM[1] * _PT_PER_MM
    n = len(contents)
    kids = " ".join(f"{3 + 2 * i} 0 R" for i in range(n))
    objects = [b"<< /Type /Catalog /Pages 2 0 R >>",
               f"<< /Type /Pages /Kids [{kids}] /Count {n} >>".encode()]
    for i, content in enumerate(contents):
        data = zlib.compress(content, 9)
        objects.append(f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {width:.2f} {height:.2f}] /Contents {4 + 2 * i} 0 R "
                       f"/Resources << >> >>".encode())
        objects.append(f"<< /Length {len(data)} /Filter /FlateDecode >>\nstream\n".encode() + data + b"\nendstream")
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for number, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += f"{number} 0 obj\n".encode() + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objects) + 1}\n0000000000 65535 f \n".encode()
    out += b"".join(f"{o:010d} 00000 n \n".encode() for o in offsets)
    out += (f"trailer\n<< /Size {len(objects) + 1} /Root 1 0 R /Info << /Creator (LiquiFab CAD) >> >>\n"
            f"startxref\n{xref}\n%%EOF\n").encode()
    return bytes(out)


def write_drawings(directory: Path, fixator, variant: str | None = None) -> list[Path]:
    """``<part>.dxf`` and ``<part>.svg`` per printed part and ``drawings.pdf`` (every sheet) in ``directory``;
    returns the paths written. ``variant`` names the part numbers (default: the one the fixator was built for).

        >>> write_drawings(Path("out/drawings"), fixator)   # doctest: +SKIP
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    sheets = fixator_sheets(fixator, variant or fixator.variant)
    written: list[Path] = []
    pages = []
    for index, sheet in enumerate(sheets, start=1):
        doc = sheet_document(sheet, index, len(sheets))
        svg_text, page = render_sheet(doc)
        for suffix, data in ((".dxf", _dxf_bytes(doc)), (".svg", svg_text)):
            path = directory / f"{sheet.part}{suffix}"
            atomic_write(path, data)
            written.append(path)
        pages.append(page)
    pdf_path = directory / "drawings.pdf"
    atomic_write(pdf_path, pdf_bytes(pages))
    written.append(pdf_path)
    return written

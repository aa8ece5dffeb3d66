"""build123d solids of the fixture: ring parts, frame panels, plugs, fittings (brick frame, mm)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import build123d as bd

from bricks import Face
from fixators.layout import Layout, RingLayout, axis_name

_MIN = (bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN)

OVERSHOOT_MM = 1.0
"""A cutting tool reaches this far past the face it opens through (and a channel this far into the bore it ends
in): a cut ending exactly on a face leaves coplanar faces, where OCCT's booleans may keep a zero-thickness skin or
fail. 1 mm is far above the 1e-7 mm modelling tolerance and below every wall it could reach into."""
DEEP_OVERSHOOT_MM = 2 * OVERSHOOT_MM
"""Reach of a tool that must swallow another tool's :data:`OVERSHOOT_MM` (a fitting's bore below the channel's end,
the Luer lugs' trim): twice the overshoot, so the two never end on one plane."""
HOLE_OVERSHOOT_MM = 0.5
"""Overshoot of screw holes through tabs and ears, and of the pry notches: half :data:`OVERSHOOT_MM` clears the
4 mm tabs, ears and cap rims these tools open, and the short reach keeps them off the features next to them."""
COPLANAR_EPS_MM = 0.01
"""Overlap of two solids meant to fuse (a plug body into its cap, the Luer mouth over its taper, a marking's cut
over its face): enough to make the boolean see one volume, far below the printer's 0.05–0.1 mm tolerance."""
TIGHT_EPS_MM = 0.001
"""The smaller overlap used on the O-ring seal bore and its lead-in and step cones: a dimensioned sealing surface,
where the drawings and the gland test read radii to 0.01 mm — the overlap must stay below that."""
BORE_TOOL_REACH_MM = 20.0
"""The ring's bore cut runs this far above the ring top: past any plug cap or recessed fitting above it."""
ARM_INSET_MM = 1.0
"""A panel arm ends this far inside the panel's outline: it merges with the rim (wider than this) and never ends on
the outline's edge (a coplanar end face)."""
LENGTH_EPS_MM = 1e-6
"""Lengths below this are zero (a seal bore not widened beyond the plain bore needs no step cone)."""
VOLUME_EPS_MM3 = 1e-6
"""A marking box sticking out of its part by less than this volume lies wholly in the material (boolean noise)."""


def face_plane(face, offset: float, half: float, center_uv=(0.0, 0.0)) -> bd.Plane:
    """Plane with x = u, y = v, z = outward normal, origin at the face point ``center_uv`` lifted by ``offset``."""
    n, u, v = face.normal, face.u_axis, face.v_axis
    origin = tuple(n[i] * (half + offset) + u[i] * center_uv[0] + v[i] * center_uv[1] for i in range(3))
    return bd.Plane(origin=origin, x_dir=u, z_dir=n)


def _polar(r: float, deg: float) -> tuple[float, float]:
    return (r * math.cos(math.radians(deg)), r * math.sin(math.radians(deg)))


def _cyl(r: float, z0: float, z1: float, x=0.0, y=0.0) -> bd.Part:
    return bd.Pos(x, y, z0) * bd.Cylinder(r, z1 - z0, align=_MIN)


def _tab(r_end: float, angle: float, half_width: float, z0: float, z1: float) -> bd.Part:
    """An obround tab from the ring axis out to ``r_end`` at ``angle`` (local frame)."""
    length = r_end
    sk = bd.Pos(length / 2, 0) * bd.Rectangle(length, 2 * half_width) + bd.Pos(length, 0) * bd.Circle(half_width)
    return bd.Pos(0, 0, z0) * bd.Rot(0, 0, angle) * bd.extrude(sk, z1 - z0)


def _segment(p0, p1, r: float) -> bd.Part:
    """A cylinder of radius ``r`` from ``p0`` to ``p1`` with ball ends (channel pieces)."""
    a, b = bd.Vector(*p0), bd.Vector(*p1)
    d = b - a
    plane = bd.Plane(origin=a, z_dir=d.normalized())
    return plane * bd.Cylinder(r, d.length, align=_MIN) + bd.Pos(*p0) * bd.Sphere(r) + bd.Pos(*p1) * bd.Sphere(r)


LEAD_IN_ANGLE_DEG = 20.0
"""Lead-in chamfer of the plug bore (from the axis): 15–20° lets the O-ring enter without being cut (Parker O-Ring
Handbook ORD 5700, lead-in chamfers)."""
LEAD_IN_LENGTH_MM = 1.5
"""Axial length of the bore's lead-in chamfer: more than the Parker minimum for cords up to 3.53 mm (1.1–1.8 mm at
15–20°), so the squeezed cord is guided before it meets the bore."""
PRY_NOTCH_MM = (6.0, 1.5, 2.0)
"""Width, height and radial depth of the two pry notches under a plug's cap rim: a flat screwdriver levers the plug
out against its O-ring. They open towards the ring top, i.e. upwards when the plug prints cap-down."""
LATCH_EAR_MM = 4.0
"""Thickness of a plug's latch ear, the plain cap's (:data:`fixators.layout.LATCH_CAP_MM`): the ear prints on the bed
with the cap and lies on the ring's tab; that tab's screw passes through both, so the plug cannot come out until
that one screw is taken out (the ring stays held by its other screws)."""
CAP_RIM_MM = 2.0
"""Radial width of a plug's cap beyond its seal bore: the cap's annulus resting on the ring top (axial stop)."""
CHANNEL_TURN_MM = 0.5
"""The inlet channel turns from axial to diagonal this far above the panel's outer face (inside the flange)."""
LUER_MOUTH_D_MM = 4.27
"""Female Luer bore diameter at the mouth (ISO 80369-7: 4.27 mm)."""
LUER_BORE_DEPTH_MM = 7.5
"""Depth of the female Luer taper (ISO 80369-7: ≥ 7.5 mm)."""
LUER_TAPER = 0.06
"""Luer taper, 6 % on the diameter (ISO 80369-7)."""
LUER_LUGS_MM = (10.5, 2.4, 1.6)
"""Span, width and height of the two lock lugs left standing at the female Luer tip (the values the first design
used; not yet checked against the ISO 80369-7 drawing of the lugs)."""
BARB_LENGTH_MM = 2.5
"""Axial length of each barb cone of a hose barb."""
BARB_POSITIONS_MM = (4.0, 8.0)
"""Where the two barbs end below the tip of a recessed hose barb (the hose's grip length covers both)."""
CAP_THICKNESS_MM = 4.0
"""Cap of a plug resting on the ring top (axial stop and the pry notches), without the fitting recess."""
def roof_angle(lay: Layout) -> float:
    """Angle from vertical of every designed overhang, degrees (:func:`fixators.layout.roof_angle_deg`).

        >>> roof_angle(lay)
        35.0
    """
    from fixators.layout import roof_angle_deg

    return roof_angle_deg(lay.printer.max_overhang_deg)


def _rise(lay: Layout, run: float) -> float:
    """Height over which a roof at :func:`roof_angle` covers a radial ``run``."""
    return run / math.tan(math.radians(roof_angle(lay)))


def recessed_fitting(kind: str, lay: Layout, channel_r: float) -> tuple[bd.Part, bd.Part]:
    """(pocket, bore) of a fitting recessed into a block whose outer face is z = ``fitting_recess`` (local frame,
    the block's material below that face, the channel arriving at z < 0). Cut the pocket, add nothing: the boss is
    what the pocket leaves standing. The pocket's roof is a cone at :func:`roof_angle` and the boss tip is flush with
    the outer face, so the part prints support-free with that face on the bed (the bore's flat end is a short bridge)."""
    from fixators.layout import LUER_BOSS_R_MM, barb_bore_radius, barb_radii, fitting_pocket_radius, fitting_recess

    h = fitting_recess(lay.config)
    pocket_r = fitting_pocket_radius(lay.config, lay.printer)
    if kind == "luer-lock":
        boss_r = LUER_BOSS_R_MM
        roof = _rise(lay, pocket_r - boss_r)
        pocket = (bd.Pos(0, 0, 0) * bd.Cone(boss_r, pocket_r, roof, align=_MIN) + _cyl(pocket_r, roof, h + OVERSHOOT_MM)
                  - _cyl(boss_r, -OVERSHOOT_MM, h + DEEP_OVERSHOOT_MM))
        # the two lock lugs at the tip (ISO 80369-7 female lock), left standing in the pocket
        span, width, height = LUER_LUGS_MM
        lugs = bd.Pos(0, 0, h - height) * bd.Box(span, width, height + OVERSHOOT_MM, align=_MIN) - _cyl(
            boss_r - COPLANAR_EPS_MM, h - DEEP_OVERSHOOT_MM, h + DEEP_OVERSHOOT_MM)
        pocket = pocket - lugs
        # female Luer bore: 6 % taper (4.27 mm at the mouth, 7.5 mm deep), then a cylinder down to the channel
        mouth, depth = LUER_MOUTH_D_MM / 2, LUER_BORE_DEPTH_MM
        r_deep = mouth - LUER_TAPER / 2 * depth
        bore = (bd.Pos(0, 0, h - depth) * bd.Cone(r_deep, mouth, depth, align=_MIN)
                + _cyl(mouth + COPLANAR_EPS_MM, h - TIGHT_EPS_MM, h + OVERSHOOT_MM))
        # swallows the channel's end (at z = -1); its flat end is a 3.8 mm bridge when printed upside down
        bore = bore + _cyl(r_deep, -DEEP_OVERSHOOT_MM, h - depth + COPLANAR_EPS_MM)
        return pocket, bore
    stem, crest = barb_radii(lay.config, lay.printer)
    barb_len = BARB_LENGTH_MM
    boss = _cyl(stem, -OVERSHOOT_MM, h + DEEP_OVERSHOOT_MM)
    for z in (h - BARB_POSITIONS_MM[0] - barb_len, h - BARB_POSITIONS_MM[1] - barb_len):
        # crest towards the part, tapering to the stem towards the tip: the hose goes on from the tip and is held
        boss = boss + bd.Pos(0, 0, z) * bd.Cone(crest, stem, barb_len, align=_MIN)
    roof = _rise(lay, pocket_r - stem)
    pocket = bd.Cone(stem, pocket_r, roof, align=_MIN) + _cyl(pocket_r, roof, h + OVERSHOOT_MM) - boss
    bore = _cyl(barb_bore_radius(lay.config, lay.printer, channel_r), -DEEP_OVERSHOOT_MM, h + OVERSHOOT_MM)
    return pocket, bore


SPRUE_NECK_FRACTION = 0.55
"""Diameter of the inlet channel's neck at the wetted face, as a fraction of the channel: the cured resin (a
1.5 mm rod, tensile strength ~40–60 MPa for acrylate photopolymers) breaks at the neck's cross-section, 30 % of the
channel's, when the inlet ring is pulled off — flush with the brick instead of tearing the brick's surface."""
SPRUE_NECK_LENGTH_MM = 0.8
"""Length of the neck from the wetted face: short (four 0.2 mm layers), so it adds little flow resistance."""


def sprue_neck_diameter(channel_mm: float) -> float:
    """The neck diameter of an inlet channel (never below the 0.8 mm the polymer still flows through, never above
    the channel).

        >>> sprue_neck_diameter(1.5)
        0.825
    """
    from fixators.layout import MIN_INLET_CHANNEL_MM

    return round(min(channel_mm, max(MIN_INLET_CHANNEL_MM, SPRUE_NECK_FRACTION * channel_mm)), 4)


def ring_part(lay: Layout, ring: RingLayout) -> bd.Part:
    """One ring part in the brick frame: knife-edged wetted annulus, tube, spigot, tabs, and on the inlet ring the
    inlet channel and the recessed fitting (its flange thickened by ``ring.recess``)."""
    c, s, f = ring.c, ring.s, ring.f
    top = ring.height
    pts = [(ring.r_in, 0.0), (ring.r_out, 0.0), (ring.r_tube, ring.knife_h), (ring.r_tube, c), (ring.r_spigot, c),
           (ring.r_spigot, top), (ring.r_bore, top), (ring.r_bore, ring.knife_h)]
    body = bd.revolve(bd.Plane.XZ * bd.Polygon(*pts, align=None), bd.Axis.Z)
    fastener = lay.fastener
    hole_r = fastener["clearance_hole_mm"] / 2
    tabs = None
    for angle in ring.screw_angles:
        tab = _tab(ring.r_screw, angle, ring.tab_half_width, c + s, top)
        tabs = tab if tabs is None else tabs + tab
    cuts = None
    for angle in ring.screw_angles:
        x, y = _polar(ring.r_screw, angle)
        hole = _cyl(hole_r, c + s - HOLE_OVERSHOOT_MM, top + HOLE_OVERSHOOT_MM, x, y)
        cuts = hole if cuts is None else cuts + hole
    if ring.inlet:
        from fixators.layout import fitting_pocket_radius

        channel_r = lay.config.inlet_channel_diameter_mm / 2
        bx, by = _polar(ring.r_boss, ring.boss_angle)
        mx, my = _polar(ring.r_channel, ring.boss_angle)
        boss_tab = _tab(ring.r_boss, ring.boss_angle, fitting_pocket_radius(lay.config, lay.printer) + lay.printer.min_wall_mm,
                        c + s, top)
        tabs = boss_tab if tabs is None else tabs + boss_tab
        base = c + s + f  # the fitting stands on the old flange top, recessed into the thickened flange
        pocket, bore = recessed_fitting(lay.config.fitting, lay, channel_r)
        z_turn = c + s + CHANNEL_TURN_MM
        neck_r = sprue_neck_diameter(lay.config.inlet_channel_diameter_mm) / 2
        # the breakable sprue: a short neck at the mouth, where the cured resin in the channel snaps off flush
        channel = (_cyl(neck_r, -OVERSHOOT_MM, SPRUE_NECK_LENGTH_MM + COPLANAR_EPS_MM, mx, my)
                   + _cyl(channel_r, SPRUE_NECK_LENGTH_MM, z_turn, mx, my)
                   + _segment((mx, my, z_turn), (bx, by, base - OVERSHOOT_MM), channel_r))
        channel = channel + bd.Pos(bx, by, base) * (bore + pocket)
        cuts = channel if cuts is None else cuts + channel
    if tabs is not None:
        body = body + tabs
    bore_clear = _cyl(ring.r_bore, ring.knife_h - COPLANAR_EPS_MM, top + BORE_TOOL_REACH_MM)
    if ring.plug:
        # the seal bore (widened to the O-ring's gland over a conical step: support-free upside down) and its lead-in
        widen = ring.r_seal - ring.r_bore
        step = _rise(lay, widen)
        lead = LEAD_IN_LENGTH_MM * math.tan(math.radians(LEAD_IN_ANGLE_DEG))
        seal = _cyl(ring.r_seal, c, top - LEAD_IN_LENGTH_MM + TIGHT_EPS_MM)
        if widen > LENGTH_EPS_MM:
            seal = seal + bd.Pos(0, 0, c - step) * bd.Cone(ring.r_bore, ring.r_seal, step + TIGHT_EPS_MM, align=_MIN)
        bore_clear = bore_clear + seal + bd.Pos(0, 0, top - LEAD_IN_LENGTH_MM) * bd.Cone(
            ring.r_seal, ring.r_seal + lead, LEAD_IN_LENGTH_MM + TIGHT_EPS_MM, align=_MIN) + _cyl(ring.r_seal + lead, top,
                                                                             top + OVERSHOOT_MM)
    body = body - bore_clear
    if cuts is not None:
        body = body - cuts
    return face_plane(ring.geo.face, 0.0, lay.half, ring.uv) * body


def gland_groove(body_r: float, groove_r: float, z0: float, width: float, flank_deg: float) -> bd.Part:
    """The void of a radial O-ring groove on a plug body of radius ``body_r``: groove bottom ``groove_r`` from
    ``z0`` to ``z0 + width``, its flank towards the plug tip (z < z0) at ``flank_deg`` from the axis, so the groove
    prints without support with the cap on the bed."""
    outer = body_r + OVERSHOOT_MM
    drop = (outer - groove_r) / math.tan(math.radians(flank_deg))
    pts = [(groove_r, z0), (groove_r, z0 + width), (outer, z0 + width), (outer, z0 - drop)]
    return bd.revolve(bd.Plane.XZ * bd.Polygon(*pts, align=None), bd.Axis.Z)


@dataclass(frozen=True)
class PlugDims:
    """Section of a plug in its ring's local frame (mm): body radius (seal bore less the printer's clearance), cap
    radius and thickness, bottom and top of the body, and the O-ring groove (bottom radius, lower end ``z0`` of its
    cylindrical bottom, width)."""

    body_r: float
    cap_r: float
    cap_t: float
    bottom: float
    top: float
    groove_r: float
    groove_z0: float
    groove_width: float


def plug_dimensions(lay: Layout, ring: RingLayout, with_inflation: bool) -> PlugDims:
    """The section of the plug of ``ring`` (what :func:`plug_part` builds and the drawings dimension).

        >>> plug_dimensions(lay, lay.ring("+x#0"), False).groove_r   # doctest: +SKIP
    """
    from fixators.layout import fitting_pocket_radius, fitting_recess

    top, bottom = ring.height, ring.c
    body_r = ring.r_seal - lay.printer.clearance_mm
    cap_r, cap_t = ring.r_seal + CAP_RIM_MM, CAP_THICKNESS_MM
    if with_inflation:
        cap_r = max(cap_r, fitting_pocket_radius(lay.config, lay.printer) + lay.printer.min_wall_mm)
        cap_t = CAP_THICKNESS_MM + fitting_recess(lay.config)
    gland = ring.gland
    flank = _rise(lay, body_r - gland.groove_diameter_mm / 2)
    z0 = bottom + 0.5 * (top - bottom) - gland.groove_width_mm / 2 + flank / 2
    return PlugDims(body_r=body_r, cap_r=cap_r, cap_t=cap_t, bottom=bottom, top=top,
                    groove_r=gland.groove_diameter_mm / 2, groove_z0=z0, groove_width=gland.groove_width_mm)


def latch_counterbore_radius(lay: Layout) -> float:
    """Radius of the counterbore in a thick (inflation) plug's latch ear: the screw head with the printer's
    clearance; its flat floor, where the head bears, is a short annular bridge in the cap-down print pose.

        >>> latch_counterbore_radius(lay)   # M3, fdm: 2.75 + 0.2
        2.95
    """
    return lay.fastener["head_diameter_mm"] / 2 + lay.printer.clearance_mm


def latch_ear_half_width(lay: Layout, ring: RingLayout, with_inflation: bool) -> float:
    """Half width of a plug's latch ear: the ring tab's under a plain cap; wide enough for a min wall around the
    counterbore under a thick (inflation) cap.

        >>> latch_ear_half_width(lay, ring, True)   # M3, fdm: 2.95 + 1.2
        4.15
    """
    if not with_inflation:
        return ring.tab_half_width
    return max(ring.tab_half_width, latch_counterbore_radius(lay) + lay.printer.min_wall_mm)


def plug_part(lay: Layout, ring: RingLayout, with_inflation: bool, with_seal: bool = True) -> bd.Part:
    """A plug closing the ring bore: O-ring gland on its body, a cap resting on the ring top with a grip slot, or
    the recessed inflation port fitting. Prints with the cap face on the bed."""
    d = plug_dimensions(lay, ring, with_inflation)
    top, bottom, body_r, cap_r, cap_t = d.top, d.bottom, d.body_r, d.cap_r, d.cap_t
    plug = _cyl(body_r, bottom, top + COPLANAR_EPS_MM) + _cyl(cap_r, top, top + cap_t)
    if ring.latch_angle is not None:
        # the latch ear over one of the ring's screws (it prints on the bed with the cap)
        x, y = _polar(ring.r_screw, ring.latch_angle)
        if with_inflation:
            # as tall as the thick cap (so it still prints on the bed), counterbored down to ring.latch_ear_mm, the
            # ear thickness the screw clamps on the tab (fixators.layout._latch_ear)
            plug = plug + _tab(ring.r_screw, ring.latch_angle, latch_ear_half_width(lay, ring, True), top, top + cap_t)
            plug = plug - _cyl(latch_counterbore_radius(lay), top + ring.latch_ear_mm, top + cap_t + OVERSHOOT_MM, x, y)
            plug = plug - _cyl(lay.fastener["clearance_hole_mm"] / 2, top - HOLE_OVERSHOOT_MM,
                               top + ring.latch_ear_mm + HOLE_OVERSHOOT_MM, x, y)
        else:
            plug = plug + _tab(ring.r_screw, ring.latch_angle, ring.tab_half_width, top, top + LATCH_EAR_MM)
            plug = plug - _cyl(lay.fastener["clearance_hole_mm"] / 2, top - HOLE_OVERSHOOT_MM,
                               top + LATCH_EAR_MM + HOLE_OVERSHOOT_MM, x, y)
    if with_seal:
        plug = plug - gland_groove(body_r, d.groove_r, d.groove_z0, d.groove_width, roof_angle(lay))
    if with_inflation:
        channel_r = lay.config.inflation_channel_diameter_mm / 2
        pocket, bore = recessed_fitting(lay.config.fitting, lay, channel_r)
        base = top + CAP_THICKNESS_MM
        plug = plug - (_cyl(channel_r, bottom - OVERSHOOT_MM, base) + bd.Pos(0, 0, base) * (bore + pocket))
    width, height, depth = PRY_NOTCH_MM
    for x in (cap_r - depth / 2 + HOLE_OVERSHOOT_MM, -(cap_r - depth / 2 + HOLE_OVERSHOOT_MM)):
        plug = plug - bd.Pos(x, 0, top - HOLE_OVERSHOOT_MM) * bd.Box(depth + OVERSHOOT_MM, width, height + HOLE_OVERSHOOT_MM,
                                                                    align=_MIN)
    return face_plane(ring.geo.face, 0.0, lay.half, ring.uv) * plug


def _teardrop(origin: bd.Vector, direction: bd.Vector, up: tuple[float, float, float], r: float, length: float,
              roof_deg: float, reach: float = math.inf) -> bd.Part:
    """A horizontal hole of radius ``r`` from ``origin`` along ``direction`` with a pointed roof pointing ``up``
    (the print's +z), its sides ``roof_deg`` from vertical: prints without support. The point is cut flat at
    ``reach`` from the axis (a truncated teardrop: the short flat is a bridge of about a millimetre) to keep a
    wall above it."""
    plane = bd.Plane(origin=origin, x_dir=up, z_dir=direction)
    phi = math.radians(90.0 - roof_deg)  # tangent points, from the up direction
    a, b = r * math.cos(phi), r * math.sin(phi)
    apex = r / math.sin(math.radians(roof_deg))
    if reach >= apex:
        tip = [(apex, 0.0)]
    else:
        w = b * (apex - max(reach, r)) / (apex - a)
        tip = [(max(reach, r), -w), (max(reach, r), w)]
    sketch = bd.Circle(r) + bd.Polygon((0.0, -b), (a, -b), *tip, (a, b), (0.0, b), align=None)
    return plane * bd.extrude(sketch, length)


def _panel_sketch(lay: Layout, face) -> bd.Sketch:
    half, c = lay.half, lay.c
    # how far the panel reaches along +u, −u, +v, −v (the side faces are the ones those directions point at)
    sides = {(du, dv): lay.side_extent(face, Face.from_normal(tuple(du * a + dv * b
                                                                    for a, b in zip(face.u_axis, face.v_axis))))
             for du, dv in ((1, 0), (-1, 0), (0, 1), (0, -1))}
    u_lo, u_hi, v_lo, v_hi = -sides[(-1, 0)], sides[(1, 0)], -sides[(0, -1)], sides[(0, 1)]
    inner = half + c - lay.config.rim_width_mm
    outline = bd.Pos((u_lo + u_hi) / 2, (v_lo + v_hi) / 2) * bd.Rectangle(u_hi - u_lo, v_hi - v_lo)
    sk = outline - bd.Rectangle(2 * inner, 2 * inner)
    rings = [r for r in lay.rings if r.geo.face == face]
    arm = lay.config.arm_width_mm
    for r in rings:
        sk = sk + bd.Pos(*r.uv) * bd.Circle(r.r_collar)
        others = [o for o in rings if o is not r]
        for du, dv in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            # An arm from the ring centre to the rim, unless it crosses another ring's seat.
            blocked = False
            for o in others:
                rel = (o.uv[0] - r.uv[0], o.uv[1] - r.uv[1])
                along = rel[0] * du + rel[1] * dv
                across = abs(rel[0] * dv - rel[1] * du)
                if along > 0 and across < o.r_collar + arm / 2:
                    blocked = True
            if blocked:
                continue
            length = sides[(du, dv)] - (r.uv[0] * du + r.uv[1] * dv) - ARM_INSET_MM
            cx = r.uv[0] + du * length / 2
            cy = r.uv[1] + dv * length / 2
            sk = sk + bd.Pos(cx, cy) * bd.Rectangle(length if du else arm, arm if du else length)
    # collars of rings near the cube edge stay inside the outline (beyond it the neighbour's panel is)
    sk = sk & outline
    for r in rings:
        sk = sk - bd.Pos(*r.uv) * bd.Circle(r.r_hole)
    return sk


def panel_part(lay: Layout, face) -> bd.Part:
    half, c, s = lay.half, lay.c, lay.s
    plane = face_plane(face, c, half)
    fastener = lay.fastener
    ins_r = fastener["insert_hole_mm"] / 2
    from fixators.layout import INSERT_HOLE_EXTRA_MM

    ins_len = fastener["insert_length_mm"] + INSERT_HOLE_EXTRA_MM
    clear_r = fastener["clearance_hole_mm"] / 2
    local_cuts: list[bd.Part] = []
    world_cuts: list[bd.Part] = []
    for r in (r for r in lay.rings if r.geo.face == face):
        for angle in r.screw_angles:
            x, y = _polar(r.r_screw, angle)
            local_cuts.append(_cyl(ins_r, s - ins_len, s + OVERSHOOT_MM, r.uv[0] + x, r.uv[1] + y))
    # Panel joints: clearance holes through the higher panel, inserts in the end face of the lower one.
    for hi, lo, t in lay.joints:
        if face not in (hi, lo):
            continue
        edge_axis = ({"x", "y", "z"} - {axis_name(hi), axis_name(lo)}).pop()
        lo_i, hi_i = "xyz".index(axis_name(lo)), "xyz".index(axis_name(hi))
        p = [0.0, 0.0, 0.0]
        p["xyz".index(edge_axis)] = t
        p[lo_i] = lo.normal[lo_i] * (half + c + s / 2)
        if face == hi:
            p[hi_i] = hi.normal[hi_i] * (half + c + s / 2)
            local = plane.to_local_coords(bd.Vector(*p))
            local_cuts.append(_cyl(clear_r, -OVERSHOOT_MM, s + OVERSHOOT_MM, local.X, local.Y))
        else:
            p[hi_i] = hi.normal[hi_i] * (half + c)
            direction = bd.Vector(*[-x for x in hi.normal])
            start = bd.Vector(*p) - direction * OVERSHOOT_MM
            world_cuts.append(_teardrop(start, direction, face.normal, ins_r, ins_len + OVERSHOOT_MM, roof_angle(lay),
                                        reach=s / 2 - lay.printer.min_wall_mm))
    part = bd.extrude(_panel_sketch(lay, face), s)
    if local_cuts:
        part = part - local_cuts
    part = plane * part
    if world_cuts:
        part = part - world_cuts
    return part


MARK_DEPTH_MM = 0.6
"""Depth of the debossed part number: three 0.2 mm FDM layers (twelve SLA layers), deep enough to stay legible
after the first layer's squish."""
MARK_FONT_SIZES_MM = (4.0, 3.5, 3.0, 2.5, 2.0)
"""Font sizes tried for the marking, largest first; bold strokes of a 2 mm font are about 0.4 mm, one FDM nozzle
width — below that a printer cannot open the letters."""
MARK_MARGIN_MM = 0.6
"""Least material around the marking's box on its face (to the face's edges, holes, bores): one and a half FDM
extrusion widths, so the letters never break into an edge."""


@dataclass(frozen=True)
class Marking:
    """Where a part's number is debossed (part's local frame, mm): text, font size, centre, baseline angle, the
    face's z, whether the face points along −z (the text is mirrored to read from outside), and which face."""

    text: str
    size: float
    x: float
    y: float
    angle: float
    z: float
    downward: bool
    face: str


def _mark_cut(m: Marking) -> bd.Part:
    sketch = bd.Text(m.text, font_size=m.size, font_style=bd.FontStyle.BOLD)
    if m.downward:
        sketch = bd.mirror(sketch, about=bd.Plane.XZ)
    z0 = m.z - MARK_DEPTH_MM if not m.downward else m.z - COPLANAR_EPS_MM
    return bd.Pos(m.x, m.y, z0) * bd.Rot(0, 0, m.angle) * bd.extrude(sketch, MARK_DEPTH_MM + COPLANAR_EPS_MM)


def _mark_box(m: Marking, width: float, height: float, wall: float) -> bd.Part:
    """The marking's box grown by :data:`MARK_MARGIN_MM` on the face and by a wall below the letters' floor: it must
    lie in the part's material for the marking to touch nothing else."""
    w, h, d = width + 2 * MARK_MARGIN_MM, height + 2 * MARK_MARGIN_MM, MARK_DEPTH_MM + wall
    z0 = m.z - d if not m.downward else m.z
    return bd.Pos(m.x, m.y, z0) * bd.Rot(0, 0, m.angle) * bd.Box(w, h, d, align=_MIN)


def _outside(m: Marking, width: float, height: float, discs, band=None) -> bool:
    """The marking's box (with margin) keeps out of every disc ``(cx, cy, r)`` (functional areas of the face) and, if
    ``band = (r_lo, r_hi)`` is given, inside that annulus around the origin (a ring's top)."""
    a = math.radians(m.angle)
    hw, hh = width / 2 + MARK_MARGIN_MM, height / 2 + MARK_MARGIN_MM
    if band is not None:
        corners = [(m.x + sx * hw * math.cos(a) - sy * hh * math.sin(a), m.y + sx * hw * math.sin(a) + sy * hh * math.cos(a))
                   for sx in (-1, 1) for sy in (-1, 1)]
        if max(math.hypot(*c) for c in corners) > band[1]:
            return False
        discs = [*discs, (0.0, 0.0, band[0])]
    for cx, cy, r in discs:
        # the disc centre in the box's frame, and its distance to the box
        dx, dy = cx - m.x, cy - m.y
        lx, ly = dx * math.cos(a) + dy * math.sin(a), -dx * math.sin(a) + dy * math.cos(a)
        if math.hypot(max(abs(lx) - hw, 0.0), max(abs(ly) - hh, 0.0)) < r:
            return False
    return True


def place_marking(solid: bd.Part, plane: bd.Plane, text: str, candidates, discs, wall: float, band=None):
    """The first candidate ``(x, y, angle, z, downward, face)`` (in ``plane``'s coordinates, the part's local frame)
    × font size (largest first) whose box lies in the material of ``solid`` and outside the ``discs``: the
    :class:`Marking` and its grown box in the fixator frame; (None, None) if none fits.

        >>> place_marking(ring, plane, "LF-v1-RPX0 A", [(0, 24.5, 0, 25.5, False, "ring top")], [], 1.2)  # doctest: +SKIP
    """
    for size in MARK_FONT_SIZES_MM:
        box = bd.Text(text, font_size=size, font_style=bd.FontStyle.BOLD).bounding_box()
        width, height = box.size.X, box.size.Y
        for x, y, angle, z, downward, face in candidates:
            m = Marking(text, size, x, y, angle, z, downward, face)
            if not _outside(m, width, height, discs, band):
                continue
            grown = plane * _mark_box(m, width, height, wall)
            if (grown - solid).volume < VOLUME_EPS_MM3:
                return m, grown
    return None, None


def mark_part(lay: Layout, solid: bd.Part, text: str, ring: RingLayout | None = None, face=None,
              plug_inflation: bool | None = None):
    """``solid`` (a ring, a plug if ``plug_inflation`` is not None, else the panel of ``face``) with ``text``
    debossed on its non-functional face (:func:`ring_mark_candidates`, :func:`plug_mark_candidates`,
    :func:`panel_mark_candidates`); returns (part, marking, bounds of the marking's grown box in the fixator frame),
    marking and bounds None when no spot fits.

        >>> part, marking, bounds = mark_part(lay, ring_part(lay, ring), "LF-v1-RPX0 A", ring=ring)   # doctest: +SKIP
    """
    if ring is not None:
        plane = face_plane(ring.geo.face, 0.0, lay.half, ring.uv)
        spots, discs, band = (ring_mark_candidates(lay, ring) if plug_inflation is None
                              else plug_mark_candidates(lay, ring, plug_inflation))
    else:
        plane = face_plane(face, lay.c, lay.half)
        spots, discs, band = panel_mark_candidates(lay, face)
    marking, grown = place_marking(solid, plane, text, spots, discs, lay.printer.min_wall_mm, band)
    if marking is None:
        return solid, None, None
    box = grown.bounding_box()
    bounds = (tuple(box.min), tuple(box.max))
    return solid - plane * _mark_cut(marking), marking, bounds


def ring_mark_candidates(lay: Layout, ring: RingLayout):
    """Marking spots on a ring's top (the face the ring prints on): straight text across the band between the bore
    (or a plug's cap seat) and the spigot, at three radii and angles every 30° starting opposite the inlet boss;
    the discs it keeps out of (the boss pocket) and the band ``(r_lo, r_hi)``."""
    from fixators.layout import fitting_pocket_radius

    lo = ring.r_bore
    if ring.plug:
        cap_r = plug_dimensions(lay, ring, "inflation" in ring.plug).cap_r
        lead = LEAD_IN_LENGTH_MM * math.tan(math.radians(LEAD_IN_ANGLE_DEG))
        lo = max(cap_r + lay.printer.clearance_mm, ring.r_seal + lead)
    discs = []
    if ring.latch_angle is not None:  # the plug's latch ear lies on the ring top there
        ear = latch_ear_half_width(lay, ring, "inflation" in ring.plug)
        for r in range(int(lo), int(ring.r_screw) + 1, 2):
            x, y = _polar(float(r), ring.latch_angle)
            discs.append((x, y, ear))
    start = 270.0
    if ring.inlet:
        bx, by = _polar(ring.r_boss, ring.boss_angle)
        discs.append((bx, by, fitting_pocket_radius(lay.config, lay.printer) + lay.printer.min_wall_mm))
        start = ring.boss_angle + 180.0
    spots = []
    for k in range(12):
        theta = (start + 30.0 * k) % 360.0
        for f in (0.5, 0.4, 0.3):
            x, y = _polar(lo + f * (ring.r_spigot - lo), theta)
            spots.append((x, y, theta - 90.0, ring.height, False, "ring top"))
    return spots, discs, (lo, ring.r_spigot)


def plug_mark_candidates(lay: Layout, ring: RingLayout, with_inflation: bool):
    """Marking spots on a plug's tip (the end towards the brick, the top layer when it prints cap-down), off the
    inflation channel."""
    d = plug_dimensions(lay, ring, with_inflation)
    r = d.body_r / 2
    spots = [(x, y, 0.0, d.bottom, True, "plug tip") for x, y in ((0.0, -r), (0.0, r), (0.0, 0.0))]
    discs = [(0.0, 0.0, lay.config.inflation_channel_diameter_mm / 2 + lay.printer.min_wall_mm)] if with_inflation else []
    return spots, discs, None


def panel_mark_candidates(lay: Layout, face):
    """Marking spots on a panel's outer face: along each side of the rim, at its middle and off it; the ring collars
    (where the ring tabs seat) are kept out of."""
    middle = lay.half + lay.c - lay.config.rim_width_mm / 2
    spots = []
    # a split panel's pieces: also the middle of each piece's stretch of rim (the spots above may miss a small piece)
    extra = tuple(sorted({round((p[0] + p[1]) / 2, 3) for p in lay.panel_pieces(face)}
                         | {round((p[2] + p[3]) / 2, 3) for p in lay.panel_pieces(face)})) if face in lay.splits else ()
    for along in (0.0, 0.15 * lay.spec.size, -0.15 * lay.spec.size, *extra):
        for x, y, angle in ((along, -middle, 0.0), (along, middle, 180.0), (middle, along, 90.0), (-middle, along, 270.0)):
            spots.append((x, y, angle, lay.s, False, "panel outer face (rim)"))
    # and the strips over the neighbouring panels' ends (a corner piece's rim is crowded by its joint inserts)
    strip = lay.half + lay.c + lay.s / 2
    for along in extra:
        for x, y, angle in ((along, -strip, 0.0), (along, strip, 180.0), (strip, along, 90.0), (-strip, along, 270.0)):
            spots.append((x, y, angle, lay.s, False, "panel outer face (rim)"))
    from fixators.layout import fitting_pocket_radius

    discs = []
    boss = fitting_pocket_radius(lay.config, lay.printer) + lay.printer.min_wall_mm
    for r in (r for r in lay.rings if r.geo.face == face):
        discs.append((r.uv[0], r.uv[1], r.r_collar))
        if r.inlet:
            bx, by = _polar(r.r_boss, r.boss_angle)
            discs.append((r.uv[0] + bx, r.uv[1] + by, boss))
    return spots, discs, None


def _split_joint_cuts(lay: Layout, face, joint, role: str) -> bd.Part:
    """The cutting tools of one split joint in one of its two pieces (fixator frame): ``role`` ``"insert"`` — the
    heat-set insert's truncated-teardrop hole in the butt face; ``"pocket"`` — the screw's clearance hole through
    the end wall and the pocket for its head, open to the outer face."""
    from fixators.layout import SPLIT_END_WALL_MM, split_joint_numbers

    plane = face_plane(face, lay.c, lay.half)
    fast = lay.fastener
    numbers = split_joint_numbers(lay)
    hole = numbers["insert_hole_depth"]
    along = 0 if joint.axis == "u" else 1
    sign = joint.pocket_side if role == "pocket" else -joint.pocket_side  # into this piece

    def point(depth: float, z: float) -> bd.Vector:
        local = [0.0, 0.0, z]
        local[along] = joint.at + sign * depth
        local[1 - along] = joint.across
        return plane.from_local_coords(tuple(local))

    direction = point(1.0, joint.z) - point(0.0, joint.z)
    reach = lay.s - joint.z - lay.printer.min_wall_mm
    if role == "insert":
        return _teardrop(point(-OVERSHOOT_MM, joint.z), direction, face.normal, fast["insert_hole_mm"] / 2,
                         hole + OVERSHOOT_MM, roof_angle(lay), reach=reach)
    pocket_len, width = numbers["pocket_length"], numbers["pocket_width"]
    floor = joint.z - width / 2
    centre = [0.0, 0.0]
    centre[along] = joint.at + sign * (SPLIT_END_WALL_MM + pocket_len / 2)
    centre[1 - along] = joint.across
    size = [0.0, 0.0]
    size[along], size[1 - along] = pocket_len, width
    pocket = plane * (bd.Pos(centre[0], centre[1], floor) * bd.Box(size[0], size[1], lay.s - floor + OVERSHOOT_MM,
                                                                    align=_MIN))
    through = _teardrop(point(-OVERSHOOT_MM, joint.z), direction, face.normal, fast["clearance_hole_mm"] / 2,
                        OVERSHOOT_MM + SPLIT_END_WALL_MM + OVERSHOOT_MM, roof_angle(lay), reach=reach)
    return pocket + through


def panel_pieces(lay: Layout, face) -> list[bd.Part]:
    """The panel of ``face`` as printed: the whole :func:`panel_part`, or, for a panel split to fit the bed
    (:func:`fixators.layout.split_panel`), its pieces in :attr:`fixators.layout.PanelSplit.pieces` order, each with
    its halves of the split joints (an insert in the butt face, or a screw pocket).

        >>> [p.volume > 0 for p in panel_pieces(lay, Face.PZ)]   # doctest: +SKIP
    """
    whole = panel_part(lay, face)
    split = lay.splits.get(face)
    if split is None:
        return [whole]
    plane = face_plane(face, lay.c, lay.half)
    outline = lay.panel_bounds(face)
    parts = []
    for k, (u0, u1, v0, v1) in enumerate(split.pieces):
        # the cell, grown past the outline on its outer sides (never a face on the outline)
        u0 -= OVERSHOOT_MM if u0 == outline[0] else 0.0
        u1 += OVERSHOOT_MM if u1 == outline[1] else 0.0
        v0 -= OVERSHOOT_MM if v0 == outline[2] else 0.0
        v1 += OVERSHOOT_MM if v1 == outline[3] else 0.0
        cell = plane * (bd.Pos((u0 + u1) / 2, (v0 + v1) / 2, -OVERSHOOT_MM)
                        * bd.Box(u1 - u0, v1 - v0, lay.s + 2 * OVERSHOOT_MM, align=_MIN))
        piece = whole & cell
        for joint in split.joints:
            if k in joint.pieces:
                piece = piece - _split_joint_cuts(lay, face, joint, "insert" if k == joint.pieces[0] else "pocket")
        parts.append(piece)
    return parts

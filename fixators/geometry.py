"""build123d solids of the fixture: ring parts, frame panels, plugs, fittings (brick frame, mm)."""

from __future__ import annotations

import math

import build123d as bd

from bricks import Face
from fixators.layout import Layout, RingLayout, axis_name

_MIN = (bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN)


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


def fitting_boss(kind: str, lay: Layout, channel_r: float) -> tuple[bd.Part, bd.Part]:
    """(solid, bore) of a fitting standing on z = 0 along +z in a local frame."""
    wall = lay.printer.min_wall_mm
    if kind == "luer-lock":
        # Female Luer lock: 6 % taper bore (ISO 80369-7), 4.27 mm at the mouth, 7.5 mm deep, two lock lugs.
        h = 8.0
        body = _cyl(4.0, 0.0, h)
        lugs = bd.Pos(0, 0, h - 1.6) * bd.Box(10.5, 2.4, 1.6, align=_MIN)
        mouth = 4.27 / 2
        depth = 7.5
        bore = bd.Pos(0, 0, h - depth) * bd.Cone(mouth - 0.03 * depth, mouth, depth, align=_MIN)
        bore = bore + _cyl(mouth - 0.03 * depth, -2.0, h - depth + 0.01) + _cyl(mouth + 0.01, h - 0.001, h + 1.0)
        return body + lugs, bore
    hose = lay.config.hose_inner_diameter_mm
    stem = max(hose, 2 * channel_r + 2 * wall) / 2
    barb = stem + 0.4
    h = 11.0
    body = _cyl(stem, 0.0, h)
    for z in (4.0, 8.0):
        body = body + bd.Pos(0, 0, z) * bd.Cone(barb, stem, 2.5, align=_MIN)
    bore = _cyl(channel_r, -2.0, h + 1.0)
    return body, bore


def ring_part(lay: Layout, ring: RingLayout) -> bd.Part:
    c, s, f = ring.c, ring.s, ring.f
    top = c + s + f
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
        hole = _cyl(hole_r, c + s - 0.5, top + 0.5, x, y)
        cuts = hole if cuts is None else cuts + hole
    if ring.inlet:
        channel_r = lay.config.inlet_channel_diameter_mm / 2
        bx, by = _polar(ring.r_boss, ring.boss_angle)
        mx, my = _polar(ring.r_mid, ring.boss_angle)
        boss_tab = _tab(ring.r_boss, ring.boss_angle, 4.0 + 1.0 if lay.config.fitting == "luer-lock" else 4.0, c + s, top)
        tabs = boss_tab if tabs is None else tabs + boss_tab
        boss, bore = fitting_boss(lay.config.fitting, lay, channel_r)
        body = body + bd.Pos(bx, by, top) * boss
        z_turn = c + s + 0.5
        channel = _cyl(channel_r, -1.0, z_turn, mx, my) + _segment((mx, my, z_turn), (bx, by, top - 1.0), channel_r)
        channel = channel + bd.Pos(bx, by, top) * bore
        cuts = channel if cuts is None else cuts + channel
    if tabs is not None:
        body = body + tabs
    bore_clear = _cyl(ring.r_bore, ring.knife_h - 0.01, top + 20.0)
    body = body - bore_clear
    if cuts is not None:
        body = body - cuts
    return face_plane(ring.geo.face, 0.0, lay.half, ring.uv) * body


def plug_part(lay: Layout, ring: RingLayout, with_inflation: bool, with_seal: bool = True) -> bd.Part:
    """A plug closing the ring bore: O-ring gland on its body, a cap resting on the ring top, optional inflation port."""
    clr = lay.printer.clearance_mm
    top = ring.height
    body_r = ring.r_bore - clr
    bottom = ring.c
    cap_r = ring.r_bore + 2.0
    plug = _cyl(body_r, bottom, top) + _cyl(cap_r, top, top + 3.0)
    cord = lay.config.oring_cord_mm
    depth, width = lay.oring["groove_depth_mm"], lay.oring["groove_width_mm"]
    groove_z = bottom + 0.5 * (top - bottom) - width / 2
    if with_seal:
        groove = _cyl(body_r + 1.0, groove_z, groove_z + width) - _cyl(ring.r_bore - depth, groove_z - 1, groove_z + width + 1)
        plug = plug - groove
    del cord
    if with_inflation:
        channel_r = lay.config.inflation_channel_diameter_mm / 2
        boss, bore = fitting_boss(lay.config.fitting, lay, channel_r)
        plug = plug + bd.Pos(0, 0, top + 3.0) * boss
        plug = plug - (_cyl(channel_r, bottom - 1.0, top + 3.5) + bd.Pos(0, 0, top + 3.0) * bore)
    else:
        knob = bd.Pos(0, 0, top + 3.0) * bd.Box(min(24.0, 1.2 * ring.r_bore), 5.0, 6.0, align=_MIN)
        plug = plug + knob
    return face_plane(ring.geo.face, 0.0, lay.half, ring.uv) * plug


def _panel_sketch(lay: Layout, face) -> bd.Sketch:
    half, c = lay.half, lay.c
    # how far the panel reaches along +u, −u, +v, −v (the side faces are the ones those directions point at)
    sides = {(du, dv): lay.side_extent(face, Face.from_normal(tuple(du * a + dv * b
                                                                    for a, b in zip(face.u_axis, face.v_axis))))
             for du, dv in ((1, 0), (-1, 0), (0, 1), (0, -1))}
    u_lo, u_hi, v_lo, v_hi = -sides[(-1, 0)], sides[(1, 0)], -sides[(0, -1)], sides[(0, 1)]
    inner = half + c - lay.config.rim_width_mm
    sk = (bd.Pos((u_lo + u_hi) / 2, (v_lo + v_hi) / 2) * bd.Rectangle(u_hi - u_lo, v_hi - v_lo)
          - bd.Rectangle(2 * inner, 2 * inner))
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
            length = sides[(du, dv)] - (r.uv[0] * du + r.uv[1] * dv) - 1.0
            cx = r.uv[0] + du * length / 2
            cy = r.uv[1] + dv * length / 2
            sk = sk + bd.Pos(cx, cy) * bd.Rectangle(length if du else arm, arm if du else length)
    for r in rings:
        sk = sk - bd.Pos(*r.uv) * bd.Circle(r.r_hole)
    return sk


def panel_part(lay: Layout, face) -> bd.Part:
    half, c, s = lay.half, lay.c, lay.s
    plane = face_plane(face, c, half)
    fastener = lay.fastener
    ins_r = fastener["insert_hole_mm"] / 2
    ins_len = fastener["insert_length_mm"] + 0.5
    clear_r = fastener["clearance_hole_mm"] / 2
    local_cuts: list[bd.Part] = []
    world_cuts: list[bd.Part] = []
    for r in (r for r in lay.rings if r.geo.face == face):
        for angle in r.screw_angles:
            x, y = _polar(r.r_screw, angle)
            local_cuts.append(_cyl(ins_r, s - ins_len, s + 1.0, r.uv[0] + x, r.uv[1] + y))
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
            local_cuts.append(_cyl(clear_r, -1.0, s + 1.0, local.X, local.Y))
        else:
            p[hi_i] = hi.normal[hi_i] * (half + c)
            direction = bd.Vector(*[-x for x in hi.normal])
            start = bd.Vector(*p) - direction * 1.0
            world_cuts.append(bd.Plane(origin=start, z_dir=direction) * bd.Cylinder(ins_r, ins_len + 1.0, align=_MIN))
    part = bd.extrude(_panel_sketch(lay, face), s)
    if local_cuts:
        part = part - local_cuts
    part = plane * part
    if world_cuts:
        part = part - world_cuts
    return part

"""Dimensions and placement decisions of the fixture, without CAD: ring sections, port assignment, screw angles,
arms. Everything that can be wrong with a spec is found here and raised as :class:`FixatorError`.

Geometry of a ring in its local frame (x = u, y = v, z = outward normal, the face plane at z = 0)::

    z
    ^        tab (screws, fitting)       top  z = c + s + f
    |   r_b |=========================|
    |       |  spigot (in panel hole) |   panel layer  c .. c + s
    |       |______________      R_s  |
    |   r_b |  tube       | r_out - a      flange/spigot bottom z = c >= margin
    |       \\__wetted___/   knife lip k (back-taper 30°: edge angle 60°)
    +--------r_in------r_out---------------> r         (liquid below z = 0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from bricks import BrickSpec, Face, RingGeometry
from fixators.errors import FixatorError
from fixators.gland import Gland, design_gland
from fixators.profiles import FixatorConfig, PrinterSettings, fastener_table

KNIFE_HEIGHT_MM = 0.6
KNIFE_ANGLE_DEG = 30.0  # back-taper from the normal; edge (wedge) angle 90° − 30° = 60°
SPIGOT_WALL_MM = 3.0
LUER_BOSS_R_MM = 4.0
"""Outer radius of the printed female Luer boss (ISO 80369-7 female lock: lugs span 7.8 mm, the boss core 8 mm)."""
LUER_POCKET_R_MM = 6.0
"""Radius of the pocket around a recessed female Luer boss: room for the male lock collar of common syringes and
connectors (Ø 10–11 mm) to turn over the lugs."""
LUER_RECESS_MM = 10.0
"""Depth of the pocket around the recessed Luer boss (the boss height): the 7.5 mm taper of ISO 80369-7 plus the
45° pocket roof that lets the part print with the boss tip on the bed, support-free."""
BARB_RECESS_MM = 11.0
"""Height of a recessed hose barb (two barbs and the hose's grip length)."""
HOSE_POCKET_GAP_MM = 2.0
"""Radial room between a hose barb's crest and its pocket wall: the hose wall (about 1 mm for silicone tube of
3–4 mm bore) and 1 mm to push it on."""
INSERT_HOLE_EXTRA_MM = 1.0
"""An insert hole is this much deeper than the insert: room for the plastic the insert displaces when it is
pressed in hot, so the insert seats flush."""
OVERHANG_MARGIN_DEG = 10.0
"""Roofs of recesses, groove flanks, seal-bore steps and teardrop holes are made this much steeper than the
printer's ``max_overhang_deg`` (from vertical): a roof exactly at the limit is where slicers start to support."""
ANGLE_STEP_DEG = 5.0
"""Step of the search over screw-circle and boss angles (72 positions): finer than a tab's angular width on the
smallest ring, coarse enough to stay fast."""
MIN_ROOF_ANGLE_DEG = 5.0
"""Steepest a designed roof is ever made (from vertical), whatever the printer's overhang limit."""
FLANGE_GAP_MM = 0.5
"""The flange bottom (and every panel's inner face) sits this much beyond the clearance margin above the face
plane: the margin is measured to the liquid, which may bulge up to the face plane next to an annulus; the gap also
keeps a cured brick off the panels when it slides out (the release clearance)."""
MIN_FLANGE_HEIGHT_MM = 2.0
"""Least flange height above the face plane, whatever the clearance margin: room for the knife lip and a tube wall."""
MIN_PRINTABLE_WALL_MM = 0.3
"""The thinnest ``printer.min_wall_mm`` the project file accepts: a fix suggesting less cannot be applied."""
SLA_MIN_WALL_MM = 0.6
"""The sla profile's min wall (data/printers.json): a fix needing at least this names the profile."""
TAB_RIM_MM = 1.0
"""Material around a screw head on a ring tab: the tab's half width is the head radius plus this."""
TAB_GAP_MM = 0.3
"""Gap between a tab and the seat of another ring on the same face (print clearance of two separate parts)."""
BOSS_INSET_MM = 4.0
"""Radial room between the bore and the inlet boss's pocket: the inlet channel rises through the tube there."""
BOSS_GAP_MM = 1.0
"""Least gap between the inlet boss's pocket and a screw tab or another ring's keep-out."""
BOSS_TAB_GAP_DEG_MM = 0.5
"""Extra chord between the inlet boss and the nearest screw of its ring, mm."""
PIN_ZONE_EXTRA_MM = 0.5
"""The default pinning zone is the knife's reach (flange height × √2) plus this: ring surface that close to its own
annulus is its knife edge, exempt from the clearance and wall checks."""
BARB_CREST_FACTOR = 1.2
"""Barb crest diameter / hose inner diameter: 1.1–1.3× holds a soft (Shore A 50–70) silicone hose without tearing it
(e.g. Nordson / Value Plastics and Cole-Parmer barb guidance); the middle, 1.2×."""
BARB_STEM_FACTOR = 1.0
"""Barb stem diameter / hose inner diameter: the hose sits on the stem unstretched between the barbs."""
PRIORITY = {"x": 0, "y": 1, "z": 2}  # panels of higher priority overlap the corner bars


def axis_name(face: Face) -> str:
    return face.value[1]


@dataclass(frozen=True)
class RingLayout:
    index: int  # index into spec.rings
    geo: RingGeometry
    uv: tuple[float, float]
    r_in: float
    r_out: float
    knife_h: float
    knife_a: float
    c: float  # spigot bottom height (flange above the face plane)
    s: float  # panel thickness
    f: float  # flange (tab) thickness
    r_bore: float
    r_tube: float
    r_spigot: float
    r_hole: float  # panel hole radius
    r_screw: float
    r_collar: float
    screw_angles: tuple[float, ...]
    tab_half_width: float
    inlet: bool = False
    boss_angle: float | None = None
    r_boss: float = 0.0
    plug: str | None = None  # "sealing", "inflation", "sealing+inflation"
    recess: float = 0.0
    """Extra height of the flange of the inlet ring: the recessed fitting's pocket (0 for other rings)."""
    gland: Gland | None = None
    """The plug's O-ring gland (rings with a plug)."""
    r_seal: float = 0.0
    """Radius of the seal bore above the flange bottom (z ≥ c) where the plug's O-ring seals: the gland's bore,
    ≥ ``r_bore`` (0 without a plug)."""
    latch_angle: float | None = None
    """The plug's positive latch: the screw angle of this ring whose screw also passes the ear of the plug's cap
    (None without a plug)."""
    latch_ear_mm: float = 0.0
    """Thickness of the plug's latch ear that its screw clamps on the tab (0 without a latch): the sealing plug's 4 mm
    cap; under the thick cap of an inflation plug the ear is counterbored down to the least thickness ≥ 4 mm for which
    a stock screw fits (:func:`_latch_ear`)."""
    r_channel: float = 0.0
    """Radius of the inlet channel's axis where it rises through the tube (the inlet ring; 0 for others): the
    annulus's middle, moved outward when the plug's seal bore would leave less than a min wall (:func:`_channel_radius`)."""

    @property
    def label(self) -> str:
        return self.geo.label

    @property
    def height(self) -> float:
        return self.c + self.s + self.f + self.recess

    @property
    def r_mid(self) -> float:
        return 0.5 * (self.r_in + self.r_out)


@dataclass(frozen=True)
class Layout:
    spec: BrickSpec
    printer: PrinterSettings
    config: FixatorConfig
    rings: tuple[RingLayout, ...]
    panel_faces: tuple[Face, ...]
    held_faces: tuple[Face, ...]
    c: float
    s: float
    pin_zone: float
    fastener: dict[str, float]
    ports: dict[str, str]
    joints: tuple[tuple[Face, Face, float], ...]  # (higher, lower, position along the shared edge)
    arms: dict[str, tuple[str, ...]] = field(default_factory=dict)
    splits: dict[Face, PanelSplit] = field(default_factory=dict)
    """Panels too large for the printer's bed and how they are cut into joined pieces (:func:`split_panel`)."""

    @property
    def half(self) -> float:
        return self.spec.size / 2.0

    def ring(self, label: str) -> RingLayout:
        for r in self.rings:
            if r.label == label:
                return r
        raise KeyError(label)

    def extent(self, face: Face, other_axis: str) -> float:
        """In-plane extent of ``face``'s panel along ``other_axis`` (from the cube centre)."""
        higher = PRIORITY[axis_name(face)] > PRIORITY[other_axis]
        return self.half + self.c + (self.s if higher else 0.0)

    def side_extent(self, face: Face, side: Face) -> float:
        """How far ``face``'s panel reaches towards the neighbouring face ``side`` (from the cube centre): over the
        cube edge to meet that side's panel, or only to the edge where there is none (a cured brick sits there,
        and a panel reaching past the edge would run into it when it is taken out)."""
        if side in self.panel_faces:
            return self.extent(face, axis_name(side))
        return self.half

    def panel_bounds(self, face: Face) -> tuple[float, float, float, float]:
        """``(u_lo, u_hi, v_lo, v_hi)`` of ``face``'s panel outline in its face frame, mm (:meth:`side_extent` on the
        four sides)."""
        sides = [self.side_extent(face, Face.from_normal(tuple(sign * x for x in axis)))
                 for axis in (face.u_axis, face.v_axis) for sign in (-1, 1)]
        return (-sides[0], sides[1], -sides[2], sides[3])

    def panel_pieces(self, face: Face) -> tuple[tuple[float, float, float, float], ...]:
        """The pieces ``(u0, u1, v0, v1)`` the panel of ``face`` is printed in: one, or its split's."""
        split = self.splits.get(face)
        return split.pieces if split is not None else (self.panel_bounds(face),)


def _angle_ok(points: list[tuple[float, float]], bound: tuple[float, float, float, float],
              others: list[tuple[tuple[float, float], float]]) -> float:
    """Least slack of ``points`` against the rectangle ``bound`` (how far it reaches along −u, +u, −v, +v) and the
    keep-out discs ``others`` (negative: violated)."""
    slack = math.inf
    for p in points:
        slack = min(slack, bound[1] - p[0], p[0] + bound[0], bound[3] - p[1], p[1] + bound[2])
        for centre, keep in others:
            slack = min(slack, math.dist(p, centre) - keep)
    return slack


def _choose_angles(center, radius, count, bound, others, avoid: tuple[float, ...] = (), avoid_gap: float = 0.0):
    best = None
    for step in range(int(round(360.0 / ANGLE_STEP_DEG))):
        theta0 = step * ANGLE_STEP_DEG
        angles = tuple((theta0 + k * 360.0 / count) % 360.0 for k in range(count))
        if any(min(abs(a - b) % 360.0, 360.0 - abs(a - b) % 360.0) < avoid_gap for a in angles for b in avoid):
            continue
        pts = [(center[0] + radius * math.cos(math.radians(a)), center[1] + radius * math.sin(math.radians(a))) for a in angles]
        slack = _angle_ok(pts, bound, others)
        if best is None or slack > best[0] + 1e-9:
            best = (slack, angles)
    return best


def _resolve_label(field_name: str, label: str | None, held: list[RingGeometry], all_labels: list[str]) -> str | None:
    if label is None:
        return None
    if label not in all_labels:
        faces = sorted({lab.split("#")[0] for lab in all_labels})
        raise FixatorError(f"fixator.{field_name}: no ring {label!r} on this brick (rings: {', '.join(all_labels)}; "
                           f"faces with rings: {', '.join(faces)})")
    if label not in [g.label for g in held]:
        raise FixatorError(f"fixator.{field_name}: ring {label!r} is on a face the fixator does not hold "
                           f"(held rings: {', '.join(g.label for g in held)})")
    return label


def port_ring_limits(printer: PrinterSettings, config: FixatorConfig) -> tuple[float, float]:
    """The least ``r_in`` of a ring the UV source passes through and the least width (``r_out − r_in``) of a ring
    that fits the inlet channel, mm — the rules :func:`plan_layout` enforces, for planners that choose ports.

        >>> port_ring_limits(PrinterConfig().settings(), FixatorConfig())   # doctest: +SKIP
        (..., ...)
    """
    knife_a = KNIFE_HEIGHT_MM * math.tan(math.radians(KNIFE_ANGLE_DEG))
    min_r_in = config.uv_source_diameter_mm / 2.0 + printer.clearance_mm
    min_width = config.inlet_channel_diameter_mm + 2 * printer.min_wall_mm + 2 * knife_a
    return min_r_in, min_width


def roof_angle_deg(max_overhang_deg: float) -> float:
    """Angle from vertical of every designed overhang (pocket roofs, groove flank, teardrops, seal-bore step),
    degrees: the printer's limit less :data:`OVERHANG_MARGIN_DEG`, at least 5°.

        >>> roof_angle_deg(45.0), roof_angle_deg(30.0)
        (35.0, 20.0)
    """
    return max(max_overhang_deg - OVERHANG_MARGIN_DEG, MIN_ROOF_ANGLE_DEG)


def fitting_recess(config: FixatorConfig) -> float:
    """Depth of the pocket of a recessed fitting (its height above the part it stands on), mm.

        >>> fitting_recess(FixatorConfig())
        10.0
    """
    return LUER_RECESS_MM if config.fitting == "luer-lock" else BARB_RECESS_MM


def barb_radii(config: FixatorConfig, printer: PrinterSettings) -> tuple[float, float]:
    """(stem, crest) radii of a hose barb, mm, sized to the hose: stem = hose ID × :data:`BARB_STEM_FACTOR`, crest =
    hose ID × :data:`BARB_CREST_FACTOR`. The channel narrows inside the barb to keep the printer's min wall
    (:func:`barb_bore_radius`); raises :class:`FixatorError` when even :data:`MIN_INLET_CHANNEL_MM` does not fit.

        >>> barb_radii(FixatorConfig(fitting="hose-barb"), PrinterConfig(profile="sla").settings())
        (1.5, 1.8)
    """
    hose = config.hose_inner_diameter_mm
    stem = BARB_STEM_FACTOR * hose / 2
    if config.fitting == "hose-barb" and 2 * (stem - printer.min_wall_mm) < MIN_INLET_CHANNEL_MM - 1e-9:
        need = MIN_INLET_CHANNEL_MM + 2 * printer.min_wall_mm
        raise FixatorError(
            f"fixator.hose_inner_diameter_mm: a {hose:g} mm hose needs a barb stem of Ø{2 * stem:g} mm (barbs are sized "
            f"to the hose); with printer.min_wall_mm = {printer.min_wall_mm:g} mm it leaves no {MIN_INLET_CHANNEL_MM:g} mm "
            f"channel: use a hose ≥ {need / BARB_STEM_FACTOR:g} mm ID, printer.min_wall_mm ≤ "
            f"{max(stem - MIN_INLET_CHANNEL_MM / 2, 0):g} mm (e.g. profile sla), or fitting = 'luer-lock'")
    return round(stem, 4), round(BARB_CREST_FACTOR * hose / 2, 4)


def barb_bore_radius(config: FixatorConfig, printer: PrinterSettings, channel_r: float) -> float:
    """Radius of the channel through a hose barb: the port's channel, narrowed to keep the printer's min wall in the
    stem.

        >>> barb_bore_radius(FixatorConfig(fitting="hose-barb"), PrinterConfig(profile="sla").settings(), 1.0)
        0.9
    """
    stem, _ = barb_radii(config, printer)
    return round(min(channel_r, stem - printer.min_wall_mm), 4)


def fitting_pocket_radius(config: FixatorConfig, printer: PrinterSettings) -> float:
    """Radius of the pocket around a recessed fitting, mm (the part is solid outside it).

        >>> fitting_pocket_radius(FixatorConfig(), PrinterConfig().settings())
        6.0
    """
    if config.fitting == "luer-lock":
        return LUER_POCKET_R_MM
    return barb_radii(config, printer)[1] + HOSE_POCKET_GAP_MM


@dataclass(frozen=True)
class _Dims:
    """The section dimensions every ring and panel of one fixator shares (mm)."""

    half: float      # half the cube side
    c: float         # flange height above the face plane
    s: float         # panel thickness
    f: float         # flange (tab) thickness
    a: float         # knife-lip inset, KNIFE_HEIGHT_MM × tan(KNIFE_ANGLE_DEG)
    wall: float      # printer minimum wall
    clr: float       # printer clearance
    insert_r: float  # heat-set insert hole radius
    head_r: float    # screw head radius
    boss_r: float    # fitting boss radius
    tolerance: float  # printer tolerance of a printed radius
    insert_outer: float  # heat-set insert outer diameter
    min_boss: float      # least boss diameter around an insert (fasteners.csv)
    max_overhang: float  # printer's largest overhang from vertical, degrees
    insert_length: float = 0.0  # heat-set insert length


def _held_and_against(spec: BrickSpec, held_faces, against_cured) -> tuple[tuple[Face, ...], tuple[Face, ...]]:
    if held_faces is None:
        held = tuple(spec.faces_with_rings)
    else:
        held = tuple(Face(f) for f in held_faces)
        for f in held:
            if not spec.rings_on(f):
                raise FixatorError(f"fixator.held_faces: face {f.value} carries no ring "
                                   f"(faces with rings: {', '.join(x.value for x in spec.faces_with_rings)})")
        held = tuple(f for f in Face if f in held)
    if not held:
        raise FixatorError("fixator.held_faces: at least one face with rings must be held")
    against = tuple(Face(f) for f in against_cured)
    if set(held) & set(against):
        raise FixatorError(f"fixator.held_faces: {' '.join(f.value for f in held if f in against)} is against a cured "
                           f"brick: the cured ring is the boundary there, the fixator cannot hold it")
    return held, against


def _dimensions(spec: BrickSpec, printer: PrinterSettings, config: FixatorConfig, fastener: dict) -> _Dims:
    wall = printer.min_wall_mm
    c = max(config.clearance_margin_mm + FLANGE_GAP_MM, KNIFE_HEIGHT_MM + wall, MIN_FLANGE_HEIGHT_MM)
    s = config.panel_thickness_mm
    need_s = max(fastener["insert_outer_mm"] + 2 * wall, fastener["min_boss_mm"],
                 fastener["insert_length_mm"] + INSERT_HOLE_EXTRA_MM + wall)
    if s < need_s - 1e-9:
        raise FixatorError(f"fixator.panel_thickness_mm: {s:g} mm cannot hold {config.fastener} inserts; must be ≥ "
                           f"{need_s:g} mm (insert Ø{fastener['insert_outer_mm']:g} + 2 × min wall, the "
                           f"{fastener['min_boss_mm']:g} mm boss, and the insert hole {fastener['insert_length_mm']:g} + "
                           f"{INSERT_HOLE_EXTRA_MM:g} mm deep above a min wall)")
    if config.rim_width_mm < fastener["insert_length_mm"] + wall:
        raise FixatorError(f"fixator.rim_width_mm: {config.rim_width_mm:g} mm is shorter than a {config.fastener} insert; "
                           f"must be ≥ {fastener['insert_length_mm'] + wall:g} mm")
    d_in = config.inlet_channel_diameter_mm
    boss_r = fitting_pocket_radius(config, printer) + wall
    del d_in
    return _Dims(half=spec.size / 2.0, c=c, s=s, f=config.flange_thickness_mm,
                 a=KNIFE_HEIGHT_MM * math.tan(math.radians(KNIFE_ANGLE_DEG)), wall=wall, clr=printer.clearance_mm,
                 insert_r=fastener["insert_hole_mm"] / 2.0, head_r=fastener["head_diameter_mm"] / 2.0, boss_r=boss_r,
                 tolerance=printer.tolerance_mm, insert_outer=fastener["insert_outer_mm"],
                 min_boss=fastener["min_boss_mm"], max_overhang=printer.max_overhang_deg,
                 insert_length=fastener["insert_length_mm"])


def _assign_ports(config: FixatorConfig, geos: list[RingGeometry], held_geos: list[RingGeometry],
                  dims: _Dims) -> dict[str, str]:
    """Inlet, illumination and inflation rings: the configured ones (checked), else chosen here; the UV source
    must pass the illumination ring and the inlet channel fit the inlet ring."""
    all_labels = [g.label for g in geos]
    clr = dims.clr
    inlet = _resolve_label("inlet_ring", config.inlet_ring, held_geos, all_labels) or held_geos[0].label
    illum = _resolve_label("illumination_ring", config.illumination_ring, held_geos, all_labels)
    if illum is None:
        fits_uv = [g for g in held_geos if 2.0 * (g.r_in - clr) >= config.uv_source_diameter_mm]
        candidates = sorted(fits_uv or held_geos, key=lambda g: (g.label == inlet, -g.r_in))
        illum = candidates[0].label
    by_label = {g.label: g for g in geos}
    g_ill = by_label[illum]
    uv_limit = 2.0 * (g_ill.r_in - clr)
    if config.uv_source_diameter_mm > uv_limit:
        raise FixatorError(f"fixator.uv_source_diameter_mm: {config.uv_source_diameter_mm:g} mm does not pass the opening of "
                           f"ring {illum} (r_in {g_ill.r_in:g} mm); must be ≤ {uv_limit:g} mm (2 × (r_in − clearance))")
    infl = _resolve_label("inflation_ring", config.inflation_ring, held_geos, all_labels)
    if infl is None:
        opposite = [g for g in held_geos if g.face == g_ill.face.opposite]
        others = [g for g in held_geos if g.label != illum]
        infl = (opposite or others or [g_ill])[0].label
    g_in = by_label[inlet]
    d_in = config.inlet_channel_diameter_mm
    tube = (g_in.r_out - g_in.r_in) - 2 * dims.a
    if tube < d_in + 2 * dims.wall:
        raise FixatorError(_inlet_message(inlet, g_in, d_in, dims, held_geos))
    return {"inlet": inlet, "illumination": illum, "inflation": infl}


MIN_INLET_CHANNEL_MM = 0.8
"""The narrowest inlet channel ``[fixator] inlet_channel_diameter_mm`` allows (polymer still flows, a printer still
opens it)."""


def _inlet_message(inlet: str, g_in: RingGeometry, d_in: float, dims: _Dims, held_geos: list[RingGeometry]) -> str:
    """The error for an inlet ring too narrow for its channel, with only fixes that work: a smaller channel if one
    fits, other held rings wide enough, a wider ring, a printer with thinner walls."""
    width = g_in.r_out - g_in.r_in
    need = d_in + 2 * dims.wall + 2 * dims.a
    fixes = []
    largest = width - 2 * dims.a - 2 * dims.wall
    if largest >= MIN_INLET_CHANNEL_MM:
        fixes.append(f"fixator.inlet_channel_diameter_mm ≤ {math.floor(largest * 100) / 100:g} mm")
    wide = [g.label for g in held_geos if g.r_out - g.r_in - 2 * dims.a >= d_in + 2 * dims.wall]
    if wide:
        fixes.append(f"fixator.inlet_ring one of {', '.join(wide)}")
    fixes.append(f"a ring ≥ {need:.2f} mm wide")
    thin_min = (width - 2 * dims.a - MIN_INLET_CHANNEL_MM) / 2
    if largest < MIN_INLET_CHANNEL_MM and thin_min >= MIN_PRINTABLE_WALL_MM:
        fixes.append(f"fixator.inlet_channel_diameter_mm = {MIN_INLET_CHANNEL_MM:g} with printer.min_wall_mm ≤ "
                     f"{math.floor(thin_min * 100) / 100:g} mm")
    thinnest = (width - 2 * dims.a - d_in) / 2
    if thinnest >= MIN_PRINTABLE_WALL_MM:
        fixes.append(f"printer.min_wall_mm ≤ {math.floor(thinnest * 100) / 100:g} mm (e.g. profile sla, {SLA_MIN_WALL_MM:g} mm)"
                     if thinnest >= SLA_MIN_WALL_MM else f"printer.min_wall_mm ≤ {math.floor(thinnest * 100) / 100:g} mm")
    return (f"fixator.inlet_ring: ring {inlet} is {width:g} mm wide; the inlet channel ({d_in:g} mm) with "
            f"{dims.wall:g} mm walls needs a ring ≥ {need:.2f} mm wide; fixes that work: " + "; or ".join(fixes))


def _seat_radii(spec: BrickSpec, g: RingGeometry, index: int, dims: _Dims, held_geos: list[RingGeometry],
                all_labels: list[str]) -> tuple[float, float, float, float, list]:
    """Spigot, panel-hole, screw-circle and collar radii of a ring's seat, checked against the cube edge and the
    other held rings of its face (returned too, with their centres)."""
    half, c, wall, clr = dims.half, dims.c, dims.wall, dims.clr
    r_spigot = g.r_out + SPIGOT_WALL_MM
    r_hole = r_spigot + clr
    boss = max(dims.insert_outer / 2 + wall, dims.min_boss / 2)  # wall around the pressed-in insert, and the table's boss
    r_screw = r_hole + boss
    r_collar = r_screw + boss
    uv = spec.rings[index].center
    reach = max(abs(uv[0]), abs(uv[1])) + g.r_out
    limit = half + c - wall - SPIGOT_WALL_MM - clr
    if reach > limit + 1e-9:
        raise FixatorError(
            f"rings[{index}].center: ring {g.label} reaches {reach:g} mm from its face centre; the fixator can hold a "
            f"ring reaching ≤ {limit:g} mm (size/2 + {c:g} − seat wall {SPIGOT_WALL_MM:g} − min wall {wall:g} − "
            f"clearance {clr:g}), i.e. ≥ {half - limit:g} mm from the cube edge")
    same_face = [(o, spec.rings[all_labels.index(o.label)].center) for o in held_geos if o.face == g.face and o is not g]
    for o, ouv in same_face:
        need = r_hole + o.r_out + SPIGOT_WALL_MM + clr + wall
        if math.dist(uv, ouv) < need - 1e-9:
            raise FixatorError(
                f"rings[{index}].center: ring {g.label} is {math.dist(uv, ouv):g} mm from ring {o.label}; the fixator "
                f"needs ≥ {need:g} mm between the centres (two seat holes and a {wall:g} mm web)")
    return r_spigot, r_hole, r_screw, r_collar, same_face


def _plug_gland(g: RingGeometry, index: int, dims: _Dims, config: FixatorConfig, r_spigot: float,
                recess: float) -> tuple[Gland, float]:
    """The O-ring gland of a plug in ring ``g`` and its seal-bore radius; raises :class:`FixatorError` if no AS568
    size seals it or the plug body is too short for the groove."""
    r_bore = g.r_in + dims.a
    gland = design_gland(2 * r_bore, dims.tolerance, config.oring_cord_mm, 2 * (r_spigot - 2 * dims.wall),
                         where=f"the bore of ring {g.label} (rings[{index}])")
    body = dims.s + dims.f + recess
    flank = gland.groove_depth_mm / math.tan(math.radians(roof_angle_deg(dims.max_overhang)))
    need = gland.groove_width_mm + flank + 2 * dims.wall
    if body < need - 1e-9:
        raise FixatorError(f"fixator.flange_thickness_mm: the plug of ring {g.label} is {body:g} mm long (panel + "
                           f"flange); its {gland.dash} gland needs ≥ {need:.2f} mm: flange_thickness_mm must be ≥ "
                           f"{need - dims.s - recess:.2f} mm (or panel_thickness_mm larger)")
    return gland, gland.bore_diameter_mm / 2


def _ring_layout(spec: BrickSpec, g: RingGeometry, dims: _Dims, config: FixatorConfig, ports: dict[str, str],
                 held_geos: list[RingGeometry], all_labels: list[str],
                 placed: dict[Face, list[tuple[float, float]]], panel_faces: tuple[Face, ...],
                 joint_keepouts: dict[Face, list] | None = None) -> RingLayout:
    """One held ring: its seat, its screw angles (and the inlet boss), clear of what ``placed`` holds on its face,
    which it extends with its own screws and boss, and of ``joint_keepouts`` (the panel-joint inserts in its panel's
    end faces, when :func:`plan_layout` had to move the screws for them)."""
    half, c, wall, clr, insert_r, a, boss_r = dims.half, dims.c, dims.wall, dims.clr, dims.insert_r, dims.a, dims.boss_r
    index = all_labels.index(g.label)
    uv = spec.rings[index].center
    r_spigot, r_hole, r_screw, r_collar, same_face = _seat_radii(spec, g, index, dims, held_geos, all_labels)
    # the panel reaches half + c towards a side with a panel, only to the cube edge where there is none (a cured brick)
    reach = [half + c if Face.from_normal(tuple(sign * x for x in axis)) in panel_faces else half
             for axis in (g.face.u_axis, g.face.v_axis) for sign in (-1, 1)]
    bound = tuple(r - dims.insert_outer / 2 - wall for r in reach)
    tab_half = dims.head_r + TAB_RIM_MM
    keepouts = [(ouv, max(o.r_out + SPIGOT_WALL_MM + clr + tab_half + TAB_GAP_MM,
                          o.r_out + SPIGOT_WALL_MM + clr + insert_r + wall)) for o, ouv in same_face]
    # screws and fitting bosses already placed on this face keep their distance too
    keepouts += [(p, 2 * tab_half + clr) for p in placed.get(g.face, [])]
    screw_keepouts = keepouts + list((joint_keepouts or {}).get(g.face, []))
    is_inlet = g.label == ports["inlet"]
    boss_angle = None
    r_boss = 0.0
    avoid: tuple[float, ...] = ()
    if is_inlet:
        r_boss = g.r_in + a + BOSS_INSET_MM + boss_r
        choice = _choose_angles(uv, r_boss, 1, tuple(r - boss_r - wall for r in reach),
                                [(p, k - tab_half + boss_r + BOSS_GAP_MM) for p, k in keepouts])
        boss_angle = choice[1][0]
        avoid = (boss_angle,)
    chord = boss_r + BOSS_GAP_MM + tab_half + BOSS_TAB_GAP_DEG_MM
    gap = math.degrees(2 * math.asin(min(1.0, chord / (2 * r_screw)))) if is_inlet else 0.0
    best = None
    for count in (3, 2):
        choice = _choose_angles(uv, r_screw, count, bound, screw_keepouts, avoid, gap)
        if choice is not None and choice[0] >= 0:
            best = choice
            break
    if best is None:
        raise FixatorError(
            f"rings[{index}].center: ring {g.label} is too close to the cube edge or to another ring for its "
            f"{config.fastener} screws (need {r_screw + insert_r + wall:g} mm around the centre inside the panel)")
    spots = [(uv[0] + r_screw * math.cos(math.radians(t)), uv[1] + r_screw * math.sin(math.radians(t))) for t in best[1]]
    if boss_angle is not None:
        theta = math.radians(boss_angle)
        spots.append((uv[0] + r_boss * math.cos(theta), uv[1] + r_boss * math.sin(theta)))
    placed.setdefault(g.face, []).extend(spots)
    illum, infl = ports["illumination"], ports["inflation"]
    plug = ("sealing+inflation" if g.label == illum == infl else "sealing" if g.label == illum
            else "inflation" if g.label == infl else None)
    recess = fitting_recess(config) if is_inlet else 0.0
    gland, r_seal = (_plug_gland(g, index, dims, config, r_spigot, recess) if plug else (None, 0.0))
    r_channel = _channel_radius(g, dims, config, plug, r_seal, ports, held_geos) if is_inlet else 0.0
    ear = _latch_ear(plug, dims, recess, config)
    return RingLayout(
        index=index, geo=g, uv=tuple(uv), r_in=g.r_in, r_out=g.r_out, knife_h=KNIFE_HEIGHT_MM, knife_a=a, c=c, s=dims.s,
        f=dims.f, r_bore=g.r_in + a, r_tube=g.r_out - a, r_spigot=r_spigot, r_hole=r_hole, r_screw=r_screw,
        r_collar=r_collar, screw_angles=best[1], tab_half_width=tab_half, inlet=is_inlet, boss_angle=boss_angle,
        r_boss=r_boss, recess=recess, plug=plug, gland=gland, r_seal=r_seal, r_channel=r_channel,
        latch_angle=_latch_angle(best[1], boss_angle) if ear else None, latch_ear_mm=ear or 0.0)


def _channel_radius(g: RingGeometry, dims: _Dims, config: FixatorConfig, plug: str | None, r_seal: float,
                    ports: dict[str, str], held_geos: list[RingGeometry]) -> float:
    """Radius of the inlet channel's axis in the inlet ring's tube: the annulus's middle, or, when the ring also
    carries a plug whose O-ring seal bore (wider than the plain bore) comes within a min wall of the channel, just
    far enough outward — still a min wall inside the tube. Raises :class:`FixatorError` with fixes that work when
    the tube is too narrow for both.

        >>> _channel_radius(g, dims, FixatorConfig(), None, 0.0, ports, held)   # (r_in + r_out) / 2
    """
    r_mid = 0.5 * (g.r_in + g.r_out)
    half = config.inlet_channel_diameter_mm / 2
    least = r_seal + dims.wall + half
    if plug is None or least <= r_mid:
        return r_mid
    most = g.r_out - dims.a - dims.wall - half
    if least <= most + 1e-9:
        return least
    field = "illumination_ring" if plug.startswith("sealing") else "inflation_ring"
    others = [h.label for h in held_geos if h.label != g.label]
    free = [h.label for h in held_geos if h.label not in (g.label, ports["illumination"], ports["inflation"])
            and h.r_out - h.r_in - 2 * dims.a >= config.inlet_channel_diameter_mm + 2 * dims.wall]
    fixes = ([f"fixator.inlet_ring one of {', '.join(free)}"] if free else []) + (
        [f"fixator.{field} one of {', '.join(others)}"] if others else []) + [
        f"a ring ≥ {least + half + dims.wall + dims.a - g.r_in:.2f} mm wide"]
    raise FixatorError(f"fixator.inlet_ring: ring {g.label} carries the inlet channel ({2 * half:g} mm) and the {plug} plug, "
                       f"whose O-ring seal bore (Ø{2 * r_seal:.2f} mm) leaves no {dims.wall:g} mm wall to it in the "
                       f"{g.r_out - g.r_in:g} mm wide ring; fixes that work: " + "; or ".join(fixes))


LATCH_CAP_MM = 4.0
"""A plug's latch ear is as thick as its plain cap (``fixators.geometry.CAP_THICKNESS_MM``): it prints on the bed
with the cap and lies on the ring's tab."""


LATCH_EAR_STEP_MM = 0.5
"""Step of the search for a counterbored latch ear's clamped thickness (two FDM layers, ten SLA layers)."""


def _latch_ear(plug: str | None, dims: _Dims, recess: float, config: FixatorConfig) -> float | None:
    """The clamped thickness of a ring's plug latch ear, or None when the plug gets no latch: the sealing plug's ear
    is its plain 4 mm cap; a plug with the inflation port has a cap as thick as its recessed fitting, and its ear,
    as tall as that cap (so it prints on the bed), is counterbored down to the least thickness ≥ 4 mm
    (:data:`LATCH_EAR_STEP_MM` steps) for which a stock screw goes through ear and tab
    (:func:`fixators.screws.screw_length`) — 4 mm on a plain ring, 6 mm on the inlet ring's 14 mm tab (M3×25).

        >>> _latch_ear("sealing", dims, 0.0, FixatorConfig())
        4.0
    """
    if plug is None:
        return None
    from fixators.screws import MIN_ENGAGEMENT, SCREW_FLOOR_MM, STANDARD_SCREW_LENGTHS

    cap = LATCH_CAP_MM + (fitting_recess(config) if "inflation" in plug else 0.0)
    hole = dims.insert_length + INSERT_HOLE_EXTRA_MM
    for k in range(int(round((cap - LATCH_CAP_MM) / LATCH_EAR_STEP_MM)) + 1):
        ear = LATCH_CAP_MM + k * LATCH_EAR_STEP_MM
        clamped = dims.f + recess + ear
        if any(clamped + MIN_ENGAGEMENT * dims.insert_length - 1e-9 <= n <= clamped + hole - SCREW_FLOOR_MM + 1e-9
               for n in STANDARD_SCREW_LENGTHS):
            return ear
    return None


def _latch_angle(screw_angles: tuple[float, ...], boss_angle: float | None) -> float:
    """The screw angle farthest (in angle) from the plug's pry notches (0° and 180°) and the inlet boss: the plug's
    latch ear lies over that screw.

        >>> _latch_angle((0.0, 120.0, 240.0), None)
        120.0
    """
    avoid = (0.0, 180.0) + ((boss_angle,) if boss_angle is not None else ())

    def gap(a: float) -> float:
        return min(min(abs(a - b) % 360.0, 360.0 - abs(a - b) % 360.0) for b in avoid)

    return max(screw_angles, key=lambda a: (round(gap(a), 6), -a))


JOINT_POSITIONS = (0.3, 0.25, 0.35, 0.2, 0.4, 0.15, 0.45)
"""Where the two joint screws of a cube edge may sit, as a fraction of the cube side from the edge's middle (both
signs), in order of preference: the first that keeps the joint's insert hole clear of the lower panel's ring
screws is used."""


def _joint_clear(lo: Face, hi: Face, t: float, keepouts: list[tuple[tuple[float, float], float]], dims: _Dims,
                 hole_depth: float) -> float:
    """Least in-plane clearance (mm) between the joint insert hole at ``t`` along the edge of ``lo`` and ``hi`` (with
    its pressed-in insert and a min wall) and the lower panel's keep-outs (centre, radius): ring screw inserts and
    seat holes. Negative: they collide."""
    edge_axis = ({"x", "y", "z"} - {axis_name(hi), axis_name(lo)}).pop()
    e = [0.0, 0.0, 0.0]
    e["xyz".index(edge_axis)] = 1.0
    n_hi = hi.normal

    def uv(point):
        return (sum(a * b for a, b in zip(point, lo.u_axis)), sum(a * b for a, b in zip(point, lo.v_axis)))

    start = uv([t * e[i] + (dims.half + dims.c) * n_hi[i] for i in range(3)])
    end = uv([t * e[i] + (dims.half + dims.c - hole_depth) * n_hi[i] for i in range(3)])
    least = math.inf
    for q, keep in keepouts:
        dx, dy = end[0] - start[0], end[1] - start[1]
        k = max(0.0, min(1.0, ((q[0] - start[0]) * dx + (q[1] - start[1]) * dy) / (dx * dx + dy * dy)))
        least = min(least, math.dist(q, (start[0] + k * dx, start[1] + k * dy)) - keep)
    return least - (dims.insert_outer / 2 + dims.wall)


def _panel_faces(spec: BrickSpec, held: tuple[Face, ...], against: tuple[Face, ...]) -> tuple[Face, ...]:
    """Panels on every free face (held, or bare); none where a cured neighbour sits or a ring is not held."""
    return tuple(face for face in Face if face not in against and (face in held or not spec.rings_on(face)))


def _panel_pairs(panel_faces: tuple[Face, ...]) -> list[tuple[Face, Face]]:
    """Every pair (higher, lower) of adjacent panels: they share a cube edge, the higher overlaps the lower."""
    pairs = []
    for i, fa in enumerate(panel_faces):
        for fb in panel_faces[i + 1:]:
            if axis_name(fa) != axis_name(fb):
                pairs.append((fa, fb) if PRIORITY[axis_name(fa)] > PRIORITY[axis_name(fb)] else (fb, fa))
    return pairs


JOINT_KEEPOUT_STEP_MM = 1.0
"""Spacing of the points along a panel-joint insert hole that the ring screws keep clear of (finer than an insert's
radius, so no screw slips between two points)."""


def _joint_keepouts(spec: BrickSpec, panel_faces: tuple[Face, ...], fraction: float, dims: _Dims,
                    hole_depth: float) -> dict[Face, list[tuple[tuple[float, float], float]]]:
    """Keep-outs (centre, radius) on each lower panel for its ring screws: points along the panel-joint insert holes
    at ``± fraction × size`` on its edges, each the radius of two pressed-in inserts and a min wall."""
    out: dict[Face, list[tuple[tuple[float, float], float]]] = {}
    keep = dims.insert_outer + dims.wall
    steps = int(math.ceil(hole_depth / JOINT_KEEPOUT_STEP_MM))
    for hi, lo in _panel_pairs(panel_faces):
        edge_axis = ({"x", "y", "z"} - {axis_name(hi), axis_name(lo)}).pop()
        for sign in (-1, 1):
            for k in range(steps + 1):
                depth = min(k * JOINT_KEEPOUT_STEP_MM, hole_depth)
                p = [0.0, 0.0, 0.0]
                p["xyz".index(edge_axis)] = sign * fraction * spec.size
                p = [p[i] + (dims.half + dims.c - depth) * hi.normal[i] for i in range(3)]
                uv = (sum(a * b for a, b in zip(p, lo.u_axis)), sum(a * b for a, b in zip(p, lo.v_axis)))
                out.setdefault(lo, []).append((uv, keep))
    return out


def _panels_and_joints(spec: BrickSpec, held: tuple[Face, ...], against: tuple[Face, ...],
                       rings: tuple[RingLayout, ...], dims: _Dims, hole_depth: float,
                       positions: tuple[float, ...] = JOINT_POSITIONS):
    """Panels on every free face (:func:`_panel_faces`). Two screws join each pair of adjacent panels along their
    shared edge, placed (``positions``, fractions of the side) clear of the lower panel's ring screws when one is;
    also returns the lower panels where none is."""
    panel_faces = _panel_faces(spec, held, against)
    joints = []
    blocked: list[Face] = []
    for hi, lo in _panel_pairs(panel_faces):
        keepouts = []
        for r in (r for r in rings if r.geo.face == lo):
            keepouts.append((r.uv, r.r_hole))
            keepouts += [((r.uv[0] + r.r_screw * math.cos(math.radians(a)), r.uv[1] + r.r_screw * math.sin(math.radians(a))),
                          dims.insert_outer / 2) for a in r.screw_angles]
        slack = {f: min(_joint_clear(lo, hi, s * f * spec.size, keepouts, dims, hole_depth) for s in (-1, 1))
                 for f in positions}
        best = max(positions, key=lambda f: (slack[f] >= 0, -positions.index(f)))
        if slack[best] < 0 and lo not in blocked:
            blocked.append(lo)
        for sign in (-1, 1):
            joints.append((hi, lo, sign * best * spec.size))
    return panel_faces, tuple(joints), tuple(blocked)


def _rings_and_joints(spec: BrickSpec, held: tuple[Face, ...], against: tuple[Face, ...], dims: _Dims,
                      config: FixatorConfig, ports: dict[str, str], held_geos: list[RingGeometry],
                      all_labels: list[str], hole_depth: float):
    """The ring layouts and the panel joints. When a joint's insert cannot clear the ring screws of its lower panel
    (small bricks), the screws are chosen again around the inserts of each joint position in turn
    (:data:`JOINT_POSITIONS`) until every joint is clear; the lower panels still blocked are returned (none: ok)."""
    faces = _panel_faces(spec, held, against)
    placed: dict[Face, list[tuple[float, float]]] = {}  # screws and bosses of the rings laid out so far, per face
    rings = tuple(_ring_layout(spec, g, dims, config, ports, held_geos, all_labels, placed, faces) for g in held_geos)
    panel_faces, joints, blocked = _panels_and_joints(spec, held, against, rings, dims, hole_depth)
    if not blocked:
        return rings, panel_faces, joints, blocked
    for fraction in JOINT_POSITIONS:
        keep = _joint_keepouts(spec, panel_faces, fraction, dims, hole_depth)
        placed = {}
        try:
            moved = tuple(_ring_layout(spec, g, dims, config, ports, held_geos, all_labels, placed, faces, keep)
                          for g in held_geos)
        except FixatorError:
            continue
        _, moved_joints, still = _panels_and_joints(spec, held, against, moved, dims, hole_depth, (fraction,))
        if not still:
            return moved, panel_faces, moved_joints, still
    return rings, panel_faces, joints, blocked


def _blocked_joints_error(spec: BrickSpec, printer: PrinterSettings, config: FixatorConfig, held_faces, against_cured,
                          blocked: tuple[Face, ...], rings: tuple[RingLayout, ...], suggest: bool) -> FixatorError:
    """The error for panel-joint inserts that collide with ring screws at every joint position, with the fastener
    sizes that do lay out (each tried, if ``suggest``)."""
    works = []
    for size in fastener_table() if suggest else ():
        if size == config.fastener:
            continue
        try:
            _plan_layout(spec, printer, config.model_copy(update={"fastener": size}), held_faces, against_cured, False)
        except FixatorError:
            continue
        works.append(size)
    labels = ", ".join(r.label for r in rings if r.geo.face in blocked)
    fixes = (f"fixes that work: fixator.fastener = {' or '.join(repr(w) for w in works)}" if works else
             "no other stock fastener size clears them (a larger brick or rings farther from the cube edges do)")
    return FixatorError(f"fixator.fastener: on this {spec.size:g} mm brick the {config.fastener} panel-joint inserts in "
                        f"the end faces of panel(s) {', '.join(f.value for f in blocked)} collide with the screws of "
                        f"ring(s) {labels} at every joint position along the edges; {fixes}")


def plan_layout(spec: BrickSpec, printer: PrinterSettings, config: FixatorConfig, held_faces=None,
                against_cured=()) -> Layout:
    """Dimensions and port assignment of one fixator, without CAD. ``held_faces``: faces whose rings it holds
    (default: every face with rings); ``against_cured``: faces touching a cured brick, where it has no part at all.
    Raises :class:`FixatorError` naming the field for anything that cannot be built.

        >>> plan_layout(spec, PrinterConfig().settings(), FixatorConfig()).ports["inlet"]   # doctest: +SKIP
    """
    return _plan_layout(spec, printer, config, held_faces, against_cured, suggest=True)


def _plan_layout(spec: BrickSpec, printer: PrinterSettings, config: FixatorConfig, held_faces, against_cured,
                 suggest: bool) -> Layout:
    """:func:`plan_layout`; ``suggest``: whether an error for colliding joint inserts tries other fasteners for its
    fixes (not when it is itself such a try)."""
    if spec.model != "shell":
        raise FixatorError("fixator: the fixator holds shell-model rings (r_in, r_out); this brick uses the sheet model")
    geos = list(spec.ring_geometries())
    all_labels = [g.label for g in geos]
    held, against = _held_and_against(spec, held_faces, against_cured)
    held_geos = [g for g in geos if g.face in held]
    fastener = fastener_table()[config.fastener]
    dims = _dimensions(spec, printer, config, fastener)
    pin_zone = config.pin_zone_mm if config.pin_zone_mm is not None else dims.c * math.sqrt(2.0) + PIN_ZONE_EXTRA_MM
    ports = _assign_ports(config, geos, held_geos, dims)
    rings, panel_faces, joints, blocked = _rings_and_joints(spec, held, against, dims, config, ports, held_geos,
                                                            all_labels, fastener["insert_length_mm"] + INSERT_HOLE_EXTRA_MM)
    if blocked:
        raise _blocked_joints_error(spec, printer, config, held_faces, against_cured, blocked, rings, suggest)
    lay = Layout(spec=spec, printer=printer, config=config, rings=rings, panel_faces=panel_faces, held_faces=held,
                 c=dims.c, s=dims.s, pin_zone=pin_zone, fastener=fastener,
                 ports=ports, joints=joints)
    splits = {face: split for face in panel_faces if (split := split_panel(lay, face)) is not None}
    return replace(lay, splits=splits) if splits else lay


SPLIT_END_WALL_MM = 4.0
"""Wall between a split joint's screw pocket and the butt face, which the joint screw clamps against the other
piece: as thick as a ring tab, so the same stock screw (M3×8 for M3) reaches half into the insert."""
POCKET_ROOM_MM = 1.0
"""A split joint's pocket is the screw's length plus its head plus this long: room to put the screw in along its
axis before it enters the clearance hole."""
SPLIT_STEP_MM = 0.5
"""Step of the search for a cut position along a panel (finer than any keep-out, coarse enough to stay fast)."""


@dataclass(frozen=True)
class SplitJoint:
    """A screwed butt joint across one cut of a split panel (face frame of the panel, mm): the cut is the line
    ``axis`` (``"u"`` or ``"v"``) = ``at``; the joint sits at ``across`` along the cut, in a stretch of rim
    ``width`` wide. The screw lies in the panel plane ``z`` above the panel's inner face: its head in a pocket open to
    the outer face of piece ``pieces[1]`` (on the ``pocket_side`` of the cut, ±1), its thread in a heat-set insert in
    the butt face of piece ``pieces[0]``."""

    axis: str
    at: float
    across: float
    width: float
    pocket_side: int
    z: float
    pieces: tuple[int, int]


@dataclass(frozen=True)
class PanelSplit:
    """A panel too large for the printer's bed, cut along straight lines (``u_cuts``, ``v_cuts``, face frame) into
    ``pieces`` (``(u0, u1, v0, v1)`` each, the panel's outline at the outer sides), joined by ``joints``."""

    face: Face
    u_cuts: tuple[float, ...]
    v_cuts: tuple[float, ...]
    pieces: tuple[tuple[float, float, float, float], ...]
    joints: tuple[SplitJoint, ...]


def _allowed(lo: float, hi: float, excluded: list[tuple[float, float]]) -> list[float]:
    """Cut positions on the :data:`SPLIT_STEP_MM` grid (from 0) in ``[lo, hi]`` outside every open interval of
    ``excluded``."""
    first, last = math.ceil(lo / SPLIT_STEP_MM - 1e-9), math.floor(hi / SPLIT_STEP_MM + 1e-9)
    return [k * SPLIT_STEP_MM for k in range(first, last + 1)
            if not any(a < k * SPLIT_STEP_MM < b for a, b in excluded)]


def _cuts(lo: float, hi: float, limit: float, allowed: list[float]) -> tuple[float, ...] | None:
    """Fewest cuts (from ``allowed``) that leave every piece of ``[lo, hi]`` at most ``limit`` long; one cut as near
    the middle as allowed, more greedily as far as each piece may reach. None if the allowed positions cannot."""
    if hi - lo <= limit + 1e-9:
        return ()
    if (hi - lo) <= 2 * limit + 1e-9:
        ok = [c for c in allowed if c - lo <= limit + 1e-9 and hi - c <= limit + 1e-9]
        return (min(ok, key=lambda c: (abs(c - (lo + hi) / 2), c)),) if ok else None
    cuts, start = [], lo
    while hi - start > limit + 1e-9:
        ok = [c for c in allowed if start < c <= start + limit + 1e-9]
        if not ok:
            return None
        start = max(ok)
        cuts.append(start)
    return tuple(cuts)


def _split_dims(fastener: dict, wall: float, clr: float, s: float, size: str) -> dict[str, float] | None:
    """A split joint's numbers for this fastener: the screw axis height, pocket width and length, the reach of the
    joint on either side of the cut, the least rim width it needs; None if the panel is too thin for it."""
    from fixators.screws import screw_length

    head_r = fastener["head_diameter_mm"] / 2
    z = wall + head_r + clr  # the pocket's floor keeps a min wall under the screw head
    if z + fastener["insert_outer_mm"] / 2 + wall > s + 1e-9:
        return None
    hole = fastener["insert_length_mm"] + INSERT_HOLE_EXTRA_MM
    length = screw_length(SPLIT_END_WALL_MM, hole, fastener["insert_length_mm"], size)[0]
    pocket = length + fastener["head_height_mm"] + POCKET_ROOM_MM
    width = 2 * (head_r + clr)
    reach = max(SPLIT_END_WALL_MM + pocket, hole) + wall
    return {"z": z, "insert_hole_depth": hole, "screw_length": length, "pocket_width": width, "pocket_length": pocket,
            "reach": reach,
            "need": max(width, fastener["insert_outer_mm"]) + 2 * wall,
            "keep": reach + max(head_r, fastener["insert_outer_mm"] / 2) + wall}


def split_joint_numbers(lay: Layout) -> dict[str, float]:
    """The numbers every split joint of ``lay`` is cut to (its fastener, printer and panel thickness): the screw axis
    height ``z``, the insert hole's ``insert_hole_depth``, the joint screw's ``screw_length``, the head pocket's
    ``pocket_width`` and ``pocket_length``, the joint's ``reach`` from the cut. One home for the joint cuts
    (:mod:`fixators.geometry`) and the drawings' dimensions.

        >>> split_joint_numbers(lay)["pocket_length"]      # doctest: +SKIP
        11.0
    """
    d = _split_dims(lay.fastener, lay.printer.min_wall_mm, lay.printer.clearance_mm, lay.s, lay.config.fastener)
    if d is None:
        raise ValueError(f"a {lay.s:g} mm panel is too thin for a {lay.config.fastener} split joint")
    return d


def _fits_bed(du: float, dv: float, s: float, bed: tuple[float, float, float]) -> bool:
    """Whether a flat ``du × dv × s`` piece fits the bed lying flat (x and y may swap)."""
    return s <= bed[2] + 1e-9 and ((du <= bed[0] + 1e-9 and dv <= bed[1] + 1e-9) or
                                   (du <= bed[1] + 1e-9 and dv <= bed[0] + 1e-9))


def _cut_keepouts(lay: Layout, face: Face, k: int, d: dict[str, float]) -> list[tuple[float, float]]:
    """Where a cut across face coordinate ``k`` (0: u, 1: v) may not run: near a ring's collar or inlet boss, and near
    a panel-to-panel joint on the edges the cut crosses (with the split joint's reach on either side)."""
    out = []
    for r in (r for r in lay.rings if r.geo.face == face):
        reach = r.r_collar + d["reach"]
        out.append((r.uv[k] - reach, r.uv[k] + reach))
        if r.inlet:
            boss = (r.uv[0] + r.r_boss * math.cos(math.radians(r.boss_angle)),
                    r.uv[1] + r.r_boss * math.sin(math.radians(r.boss_angle)))
            keep = fitting_pocket_radius(lay.config, lay.printer) + lay.printer.min_wall_mm + d["reach"]
            out.append((boss[k] - keep, boss[k] + keep))
    axis = face.u_axis if k == 0 else face.v_axis
    world = max(range(3), key=lambda i: abs(axis[i]))
    for hi, lo, t in lay.joints:
        if face in (hi, lo) and "xyz".index(({"x", "y", "z"} - {axis_name(hi), axis_name(lo)}).pop()) == world:
            out.append((axis[world] * t - d["keep"], axis[world] * t + d["keep"]))
    return out


def _split_joints(lay: Layout, us: tuple[float, ...], vs: tuple[float, ...], d: dict[str, float]):
    """The joints across the cuts ``us[1:-1]`` and ``vs[1:-1]``: one in every stretch of rim a cut crosses (between
    the cuts across it); None when a stretch is too narrow for one."""
    inner = lay.half + lay.c - lay.config.rim_width_mm
    nu = len(us) - 1
    joints = []
    for axis, cuts, others in (("u", us[1:-1], vs), ("v", vs[1:-1], us)):
        ends = (us[0], us[-1]) if axis == "u" else (vs[0], vs[-1])
        for ci, c in enumerate(cuts):
            # the pocket goes into the piece towards the panel's middle (the larger one): the small end piece keeps
            # only insert holes, which leaves it room for its part number
            side = -1 if c > (ends[0] + ends[1]) / 2 else 1
            for band in range(len(others) - 1):
                b0, b1 = others[band], others[band + 1]
                for a, b in ((others[0], -inner), (inner, others[-1])):
                    lo, hi = max(a, b0), min(b, b1)
                    if hi <= lo:
                        continue
                    if hi - lo < d["need"] - 1e-9:
                        return None
                    minus, plus = ((band * nu + ci, band * nu + ci + 1) if axis == "u"
                                   else (ci * nu + band, (ci + 1) * nu + band))
                    pieces = (minus, plus) if side > 0 else (plus, minus)
                    joints.append(SplitJoint(axis=axis, at=c, across=(lo + hi) / 2, width=hi - lo, pocket_side=side,
                                             z=d["z"], pieces=pieces))
    return tuple(joints)


def split_panel(lay: Layout, face: Face) -> PanelSplit | None:
    """How the panel of ``face`` is cut into pieces that fit the printer's bed lying flat: straight cuts clear of
    the ring collars, the inlet boss and the panel-to-panel joints, the fewest pieces (bed axes either way), each
    cut joined by a pocket screw into a heat-set insert in every stretch of rim it crosses. None if the panel fits
    whole, or if no such cut exists (the build-volume check then reports the panel).

        >>> split_panel(plan_layout(spec_200mm, PrinterConfig().settings(), FixatorConfig()), Face.PZ).u_cuts
        (-91.0,)
    """
    bed = lay.printer.build_volume_mm
    u_lo, u_hi, v_lo, v_hi = lay.panel_bounds(face)
    if _fits_bed(u_hi - u_lo, v_hi - v_lo, lay.s, bed):
        return None
    d = _split_dims(lay.fastener, lay.printer.min_wall_mm, lay.printer.clearance_mm, lay.s, lay.config.fastener)
    if d is None:
        return None
    inner = lay.half + lay.c - lay.config.rim_width_mm
    best = None
    for lim_u, lim_v in ((bed[0], bed[1]), (bed[1], bed[0])):
        cu = _cuts(u_lo, u_hi, lim_u, _allowed(max(u_lo + d["reach"], -inner), min(u_hi - d["reach"], inner),
                                               _cut_keepouts(lay, face, 0, d)))
        cv = _cuts(v_lo, v_hi, lim_v, _allowed(max(v_lo + d["reach"], -inner), min(v_hi - d["reach"], inner),
                                               _cut_keepouts(lay, face, 1, d)))
        if cu is not None and cv is not None and (best is None or (len(cu) + 1) * (len(cv) + 1) < best[0]):
            best = ((len(cu) + 1) * (len(cv) + 1), cu, cv)
    if best is None:
        return None
    us, vs = (u_lo, *best[1], u_hi), (v_lo, *best[2], v_hi)
    nu, nv = len(us) - 1, len(vs) - 1
    if any(0 < i < nu - 1 and 0 < j < nv - 1 for i in range(nu) for j in range(nv)):
        return None  # a piece off the outline holds no rim
    joints = _split_joints(lay, us, vs, d)
    if joints is None:
        return None
    pieces = tuple((us[i], us[i + 1], vs[j], vs[j + 1]) for j in range(nv) for i in range(nu))
    return PanelSplit(face=face, u_cuts=best[1], v_cuts=best[2], pieces=pieces, joints=joints)

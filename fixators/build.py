"""``build_fixator``: the fixture of one brick, built, checked and costed."""

from __future__ import annotations

import math
import time
from collections.abc import Collection

import numpy as np
import trimesh

from bricks import BrickSpec, Face
from fixators import checks as ck
from fixators.errors import FixatorError
from fixators.layout import Layout, plan_layout
from fixators.model import BomRow, Fixator, FixatorChecks, FixatorPart, PartCheck
from fixators.partnumbers import DEFAULT_VARIANT, REVISION, marking, part_number
from fixators.profiles import FixatorConfig, PrinterConfig, fits, fitting_profiles
from fixators.screws import screw_length
from solver.result import SolveResult

COLORS = {
    "panel": (0.35, 0.45, 0.60),
    "ring": (0.95, 0.55, 0.10),
    "plug": (0.20, 0.65, 0.30),
    "liquid": (0.40, 0.80, 0.95),
}


def face_tag(face: Face) -> str:
    return ("p" if face.value[0] == "+" else "m") + face.value[1]


def panel_name(face: Face, piece: int | None = None) -> str:
    """The part name of ``face``'s panel, or of piece ``piece`` of a panel split to fit the bed.

        >>> panel_name(Face.PZ), panel_name(Face.PZ, 1)
        ('panel_pz', 'panel_pz1')
    """
    return f"panel_{face_tag(face)}" + ("" if piece is None else str(piece))


def ring_tag(label: str) -> str:
    face, k = label.split("#")
    return f"{face_tag(Face(face))}{k}"


PRINT_POSE_DIGITS = 4
"""Decimals the print pose is rounded to (0.1 µm; the rotations are exact): what fixator.json writes, so the file and
the STL agree exactly."""


def print_pose(mesh: trimesh.Trimesh, face: Face, role: str) -> tuple[tuple[tuple[float, ...], ...], str]:
    """The print pose of a part as ``print_to_frame`` (4×4, print coordinates → fixator frame) and the face on the bed.

    Panels print flat with their inner face (towards the cube) on the bed; rings and plugs upside down, with their
    top (tabs, cap) on the bed, so the knife edges and the wetted annulus are the last layers, far from the bed,
    and every feature rises from what is below it (the fittings are recessed, the O-ring groove has a 45° flank).
    The part is centred on x = y = 0 with its lowest point at z = 0.

        >>> print_pose(part.mesh, Face.PX, "ring")[1]
        'top (tabs) on the bed'
    """
    n = np.array(face.normal, float)
    up = n if role == "panel" else -n
    x = np.array(face.u_axis, float)
    y = np.cross(up, x)
    rotation = np.vstack([x, y, up])  # frame -> print
    points = np.asarray(mesh.vertices) @ rotation.T
    lo, hi = points.min(axis=0), points.max(axis=0)
    shift = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    to_frame = np.eye(4)
    to_frame[:3, :3] = rotation.T
    to_frame[:3, 3] = -rotation.T @ shift
    matrix = tuple(tuple(round(float(v), PRINT_POSE_DIGITS) + 0.0 for v in row) for row in to_frame)
    bed = ("inner face (towards the cube) on the bed" if role == "panel" else
           "cap on the bed" if role.startswith("plug") else "top (tabs) on the bed")
    return matrix, bed


def to_mesh(part, tolerance: float) -> trimesh.Trimesh:
    """Watertight triangle mesh of a build123d solid."""
    vertices, triangles = part.tessellate(tolerance, 0.3)
    V = np.array([(v.X, v.Y, v.Z) for v in vertices], dtype=float)
    F = np.array(triangles, dtype=np.int64)
    mesh = trimesh.Trimesh(V, F, process=True, merge_tex=True, merge_norm=True)
    mesh.merge_vertices(digits_vertex=6)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def liquid_solid(liquid: SolveResult):
    """The liquid body (free surfaces and wetted annuli) as a build123d solid: a reference in the STEP, reduced to
    :data:`fixators.brep.STEP_BODY_TRIANGLES` with its volume kept to 0.5 % (:func:`fixators.brep.reduced_mesh`,
    :func:`fixators.brep.mesh_solid`).

        >>> liquid_solid(solution).volume   # within 0.5 % of the solution's liquid volume
    """
    from fixators.brep import mesh_solid, reduced_mesh

    V, _, F_body = ck.liquid_meshes(liquid)
    return mesh_solid(*reduced_mesh(V, F_body))


def _part_mesh_check(part: FixatorPart, lay: Layout, liquid: SolveResult, liquid_pts: np.ndarray, ring_layouts: dict):
    mesh = part.mesh
    pts, nrm = ck.samples(mesh)
    wpts, wnrm = ck.samples(mesh, density=ck.WALL_DENSITY_PER_MM2, lo=300, hi=800)
    ring = ring_layouts.get(part.ring) if part.role.startswith("ring") else None
    keep = np.ones(len(wpts), bool) if ring is None else ck.annulus_distance(wpts, ring) >= lay.pin_zone
    if part.marking_bounds is not None:
        # the debossed letters are a marking, not walls: the islands between them are exempt
        lo_m, hi_m = np.asarray(part.marking_bounds[0]), np.asarray(part.marking_bounds[1])
        keep &= ~np.all((wpts >= lo_m - 1e-6) & (wpts <= hi_m + 1e-6), axis=1)
    thick = ck.wall_thickness(mesh, wpts[keep], wnrm[keep])
    finite = np.isfinite(thick)
    if finite.any():
        i = int(np.argmin(np.where(finite, thick, np.inf)))
        wall_min, wall_where = float(thick[i]), tuple(float(x) for x in wpts[keep][i])
    else:
        wall_min, wall_where = math.inf, (math.nan,) * 3
    c_min, c_where = ck.clearance(mesh, pts, liquid, exempt_ring=ring, pin_zone=lay.pin_zone, liquid_points=liquid_pts)
    lo, hi = mesh.bounds
    size = tuple(float(x) for x in (hi - lo))
    printed = part.print_mesh().bounds if part.print_to_frame is not None else mesh.bounds
    print_size = tuple(float(x) for x in (printed[1] - printed[0]))
    fit, _ = fits(print_size, lay.printer.build_volume_mm, upright=part.print_to_frame is not None)
    solids = part.solid.solids()
    valid = bool(part.solid.is_valid) and len(solids) == 1 and part.solid.volume > 0
    return PartCheck(
        name=part.name, valid_solid=valid, watertight=bool(mesh.is_watertight and mesh.is_winding_consistent),
        wall_min_mm=round(wall_min, 3), wall_min_where=tuple(round(x, 2) for x in wall_where),
        wall_ok=wall_min >= lay.printer.min_wall_mm - ck.WALL_TOLERANCE_MM,
        bbox_mm=(tuple(round(float(x), 3) for x in lo), tuple(round(float(x), 3) for x in hi)),
        size_mm=tuple(round(x, 3) for x in size), fits_build_volume=fit,
        clearance_min_mm=round(c_min, 3), clearance_where=tuple(round(x, 2) for x in c_where),
        volume_mm3=round(float(part.solid.volume), 1))


def check_parts(parts: tuple[FixatorPart, ...], lay: Layout, liquid: SolveResult) -> FixatorChecks:
    margin = lay.config.clearance_margin_mm
    ring_layouts = {r.label: r for r in lay.rings}
    liquid_pts = ck.liquid_surface_points(liquid)
    results = []
    problems = []
    for part in parts:
        if not part.printed:
            continue
        pc = _part_mesh_check(part, lay, liquid, liquid_pts, ring_layouts)
        results.append(pc)
        if not pc.valid_solid:
            problems.append(f"{part.name}: not a single valid closed solid")
        if not pc.watertight:
            problems.append(f"{part.name}: exported mesh is not watertight")
        if not pc.wall_ok:
            problems.append(f"{part.name}: wall {pc.wall_min_mm:.2f} mm < minimum {lay.printer.min_wall_mm:g} mm "
                            f"at {_xyz(pc.wall_min_where)}")
        if not pc.fits_build_volume:
            upright = part.print_to_frame is not None
            size = tuple(float(x) for x in np.ptp(part.print_mesh().bounds if upright else part.mesh.bounds, axis=0))
            problems.append(f"{part.name}: does not fit the build volume in its print pose: "
                            f"{fits(size, lay.printer.build_volume_mm, upright)[1]}; {fitting_profiles(size, upright)}"
                            + (" (no cut into pieces clears its rings and joints)" if part.role == "panel" else ""))
        if pc.clearance_min_mm < margin:
            what = "cuts into the liquid" if pc.clearance_min_mm < 0 else "is too close to the liquid"
            problems.append(f"{part.name}: {what}: clearance {pc.clearance_min_mm:.2f} mm < margin {margin:g} mm "
                            f"at {_xyz(pc.clearance_where)}")
    worst = min(results, key=lambda r: r.clearance_min_mm)
    ill = lay.ring(lay.ports["illumination"])
    uv = ck.uv_line_of_sight(liquid, ill.geo.center, lay.config.uv_source_diameter_mm)
    uv_ok = uv >= lay.config.uv_source_diameter_mm / 2
    if not uv_ok:
        problems.append(f"illumination: no clear line of sight for a {lay.config.uv_source_diameter_mm:g} mm UV source from "
                        f"ring {ill.label} to the brick centre (clear radius {uv:.2f} mm)")
    overlaps = ck.interference({p.name: p.mesh for p in parts if p.printed})
    for a, b, vol in overlaps:
        problems.append(f"{a} and {b} overlap by {vol:.1f} mm³")
    return FixatorChecks(
        clearance_margin_mm=margin, clearance_min_mm=worst.clearance_min_mm, clearance_where=worst.clearance_where,
        clearance_part=worst.name, clearance_ok=worst.clearance_min_mm >= margin, min_wall_mm=lay.printer.min_wall_mm,
        wall_min_mm={r.name: r.wall_min_mm for r in results}, bbox={r.name: r.bbox_mm for r in results},
        fits_build_volume={r.name: r.fits_build_volume for r in results}, parts=tuple(results),
        uv_clear_radius_mm=round(uv, 3), uv_ok=uv_ok, interference_mm3=round(sum(v for _, _, v in overlaps), 1),
        problems=tuple(problems))


def _xyz(p) -> str:
    return "(" + ", ".join(f"{x:.1f}" for x in p) + ") mm"


def fasteners(lay: Layout) -> dict[str, dict]:
    """The screws of the fixture by use (``ring`` tabs per tab thickness, panel ``joint``): length, count,
    clamped thickness, engagement, tip-to-floor distance (mm) — what the BOM lists and the model has.

        >>> fasteners(lay)["joint"]["length_mm"]
        12
    """
    from fixators.layout import INSERT_HOLE_EXTRA_MM

    fast = lay.fastener
    hole = fast["insert_length_mm"] + INSERT_HOLE_EXTRA_MM
    uses: dict[str, dict] = {}
    for r in lay.rings:
        tab = r.f + r.recess
        latched = int(r.latch_angle is not None)
        for key, clamped, count in ((f"ring tab {tab:g} mm", tab, len(r.screw_angles) - latched),
                                    (f"plug latch {tab + r.latch_ear_mm:g} mm", tab + r.latch_ear_mm, latched)):
            if count == 0:
                continue
            length, engagement, floor = screw_length(clamped, hole, fast["insert_length_mm"], lay.config.fastener)
            entry = uses.setdefault(key, {"length_mm": length, "count": 0, "clamped_mm": clamped,
                                          "engagement_mm": engagement, "floor_mm": floor, "hole_depth_mm": hole,
                                          "rings": []})
            entry["count"] += count
            entry["rings"].append(r.label)
    if lay.joints:
        length, engagement, floor = screw_length(lay.s, hole, fast["insert_length_mm"], lay.config.fastener)
        uses["joint"] = {"length_mm": length, "count": len(lay.joints), "clamped_mm": lay.s, "engagement_mm": engagement,
                         "floor_mm": floor, "hole_depth_mm": hole, "rings": []}
    split = [j for sp in lay.splits.values() for j in sp.joints]
    if split:
        from fixators.layout import SPLIT_END_WALL_MM

        length, engagement, floor = screw_length(SPLIT_END_WALL_MM, hole, fast["insert_length_mm"], lay.config.fastener)
        uses["split joint"] = {"length_mm": length, "count": len(split), "clamped_mm": SPLIT_END_WALL_MM,
                               "engagement_mm": engagement, "floor_mm": floor, "hole_depth_mm": hole, "rings": []}
    return uses


def _piece_note(lay: Layout, part: FixatorPart) -> str:
    """``", piece 2 of 4 of the +z panel (…)"`` for a piece of a split panel, else empty."""
    split = lay.splits.get(part.face) if part.role == "panel" else None
    if split is None:
        return ""
    k = int(part.name[len(panel_name(part.face)):])
    joints = sum(1 for j in split.joints if k in j.pieces)
    return (f", piece {k + 1} of {len(split.pieces)} of the {part.face.value} panel (split to fit the bed; "
            f"{joints} pocket screws join it to the other pieces)")


def _splits_record(lay: Layout) -> dict[str, dict]:
    """``fixator.json``'s ``settings.panel_splits``: per split panel its cuts (face frame, mm), its pieces' part names
    and bounds, and its joints (cut, position along it, which piece has the insert and which the screw pocket)."""
    out = {}
    for face, split in lay.splits.items():
        names = [panel_name(face, k) for k in range(len(split.pieces))]
        out[face.value] = {"u_cuts_mm": list(split.u_cuts), "v_cuts_mm": list(split.v_cuts),
                           "pieces": {n: [round(x, 3) for x in p] for n, p in zip(names, split.pieces)},
                           "joints": [{"cut": f"{j.axis} = {j.at:g}", "along_mm": round(j.across, 3),
                                       "insert_in": names[j.pieces[0]], "pocket_in": names[j.pieces[1]],
                                       "axis_height_mm": round(j.z, 3)} for j in split.joints]}
    return out


def bill_of_materials(lay: Layout, parts: tuple[FixatorPart, ...]) -> tuple[BomRow, ...]:
    """The bill of materials: printed parts, screws, inserts, O-rings (AS568 dash numbers), fittings, UV source.

        >>> [r.kind for r in bill_of_materials(lay, parts)][-1]
        'equipment'
    """
    rows = [BomRow(part=p.name, kind="printed", material=p.material, quantity=1,
                   notes=f"{p.part_number} rev {REVISION}; {p.role}{_piece_note(lay, p)}; prints {p.bed_face}")
            for p in parts if p.printed]
    size = lay.config.fastener
    fast = lay.fastener
    uses = fasteners(lay)
    total = 0
    for key, use in sorted(uses.items(), key=lambda kv: kv[1]["length_mm"]):
        total += use["count"]
        where = ("panel to panel at the cube edges" if key == "joint"
                 else "across the cuts of the split panels (head in the pocket, into the insert in the butt face)"
                 if key == "split joint"
                 else f"{key} (plug ear + ring tab) to panel, the plug's positive latch (rings {', '.join(use['rings'])})"
                 if key.startswith("plug latch") else f"{key} to panel (rings {', '.join(use['rings'])})")
        rows.append(BomRow(part=f"{size}x{use['length_mm']} socket head screw", kind="fastener", material="stainless steel A2",
                           quantity=use["count"],
                           notes=f"ISO 4762; {where}; {use['engagement_mm']:g} mm in the insert, tip "
                                 f"{use['floor_mm']:g} mm above the hole floor"))
    rows.append(BomRow(part=f"{size} heat-set insert {fast['insert_outer_mm']:g}x{fast['insert_length_mm']:g}", kind="fastener",
                       material="brass", quantity=total,
                       notes=f"hole Ø{fast['insert_hole_mm']:g} mm, {uses[next(iter(uses))]['hole_depth_mm']:g} mm deep"))
    for p in parts:
        if p.role.startswith("plug"):
            g = lay.ring(p.ring).gland
            rows.append(BomRow(part=f"O-ring {g.dash} ({g.id_mm:g} x {g.cord_mm:g} mm)", kind="o-ring", material="NBR 70",
                               quantity=1, notes=f"{p.name}: groove Ø{g.groove_diameter_mm:.2f} × {g.groove_width_mm:g} mm in a "
                                                 f"Ø{g.bore_diameter_mm:.2f} mm bore; squeeze {g.squeeze:.0%} "
                                                 f"({g.squeeze_min:.1%}–{g.squeeze_max:.1%} over ±{g.tolerance_mm:g} mm), "
                                                 f"stretch {g.stretch:.0%}, fill ≤ {g.fill_max:.0%}"))
    fitting = lay.config.fitting
    n_fit = 1 + (1 if lay.ports["inflation"] else 0)
    if fitting == "luer-lock":
        rows.append(BomRow(part="male Luer lock connector / syringe", kind="fitting", material="PP", quantity=n_fit,
                           notes="mates the printed recessed female Luer lock ports (inlet, inflation)"))
    else:
        from fixators.layout import barb_radii

        hid = lay.config.hose_inner_diameter_mm
        stem, crest = barb_radii(lay.config, lay.printer)
        rows.append(BomRow(part=f"silicone hose ID {hid:g} mm", kind="fitting", material="silicone", quantity=n_fit,
                           notes=f"onto the printed hose barbs (inlet, inflation): stem Ø{2 * stem:g}, crest Ø{2 * crest:g} mm "
                                 f"({crest / stem:.1f}× the hose ID; 1.1–1.3× is the usual barb rule)"))
    rows.append(BomRow(part=f"UV source ≤ Ø{lay.config.uv_source_diameter_mm:g} mm", kind="equipment", material="-",
                       quantity=1, notes=f"enters through ring {lay.ports['illumination']} after the sealing plug is removed"))
    return tuple(rows)


def _settings_record(lay: Layout, settings, config: FixatorConfig, against_cured, parts, liquid) -> dict:
    """``Fixator.settings`` (``fixator.json``'s ``settings``): the profile and table used and the design's numbers."""
    from fixators import geometry as geo

    return {"printer": settings.__dict__, "fixator": config.model_dump(),
            "glands": {r.label: r.gland.to_dict() for r in lay.rings if r.gland},
            "screws": fasteners(lay),
            "knife_height_mm": lay.rings[0].knife_h, "flange_height_mm": lay.c,
            "pin_zone_mm": lay.pin_zone, "held_faces": [f.value for f in lay.held_faces],
            "against_cured": [f.value for f in Face if f in set(Face(x) for x in against_cured)],
            "panels": [f.value for f in lay.panel_faces],
            "sprue_neck_diameter_mm": geo.sprue_neck_diameter(config.inlet_channel_diameter_mm),
            "release_clearance_mm": lay.c,
            "liquid_volume_mm3": round(float(liquid.volume), 1),
            "markings": {p.name: (None if p.marking is None else
                                  {"text": p.marking.text, "font_mm": p.marking.size,
                                   "face": p.marking.face}) for p in parts if p.printed},
            **({"panel_splits": _splits_record(lay)} if lay.splits else {})}


def build_fixator(spec: BrickSpec, liquid: SolveResult, printer: PrinterConfig | None = None,
                  config: FixatorConfig | None = None, held_faces: Collection[Face] | None = None,
                  against_cured: Collection[Face] = (), variant: str = DEFAULT_VARIANT) -> Fixator:
    """The fixture of one brick for the solved ``liquid`` (brick frame, cube centred on the origin).

    ``held_faces`` (default: every face with rings) and ``against_cured`` (faces on a cured brick: no part
    there) come from the assembly plan; the port rings from ``config`` (``inlet_ring`` …), else chosen here.
    ``variant`` names the part numbers (``LF-<variant>-RPX0``, :mod:`fixators.partnumbers`).

        >>> fixator = build_fixator(spec, solution, held_faces=[Face.PX, Face.PZ], against_cured=[Face.NX])
    """
    from fixators import geometry as geo

    printer = printer or PrinterConfig()
    config = config or FixatorConfig()
    settings = printer.settings()
    t0 = time.perf_counter()
    lay = plan_layout(spec, settings, config, held_faces, against_cured)
    tol = config.tessellation_mm
    parts: list[FixatorPart] = []

    def add(name, role, color, solid, ring=None, printed=True, face=None, plug_inflation=None):
        if printed and len(solid.solids()) != 1:
            raise FixatorError(f"fixator: part {name} came out in {len(solid.solids())} pieces (geometry conflict)")
        face = face or (Face(ring.split("#")[0]) if ring else None)
        mark = bounds = None
        if printed:
            solid, mark, bounds = geo.mark_part(lay, solid, marking(variant, name), ring=lay.ring(ring) if ring else None,
                                                face=face, plug_inflation=plug_inflation)
        mesh = to_mesh(solid, tol)
        pose, bed = print_pose(mesh, face, role) if printed else (None, "")
        parts.append(FixatorPart(name=name, material=settings.material if printed else "liquid photopolymer (reference)",
                                 color=color, printed=printed, solid=solid, mesh=mesh, role=role, ring=ring,
                                 face=face, print_to_frame=pose, bed_face=bed,
                                 part_number=part_number(variant, name) if printed else "", marking=mark,
                                 marking_bounds=bounds))

    for face in lay.panel_faces:
        pieces = geo.panel_pieces(lay, face)
        for k, piece in enumerate(pieces):
            add(panel_name(face, k if len(pieces) > 1 else None), "panel", COLORS["panel"], piece, face=face)
    for ring in lay.rings:
        role = "ring (inlet)" if ring.inlet else "ring"
        add(f"ring_{ring_tag(ring.label)}", role, COLORS["ring"], geo.ring_part(lay, ring), ring=ring.label)
        if ring.plug:
            inflation = "inflation" in ring.plug
            kind = "plug (sealing, inflation port)" if ring.plug == "sealing+inflation" else f"plug ({ring.plug})"
            add(f"plug_{ring.plug.split('+')[0]}_{ring_tag(ring.label)}", kind, COLORS["plug"],
                geo.plug_part(lay, ring, with_inflation=inflation), ring=ring.label, plug_inflation=inflation)
    t1 = time.perf_counter()
    checks = check_parts(tuple(parts), lay, liquid)
    t2 = time.perf_counter()
    solid = liquid_solid(liquid)
    from fixators.model import FixatorPart as _P

    parts.append(_P(name="liquid_body", material="liquid photopolymer (reference)", color=COLORS["liquid"], printed=False,
                    solid=solid, mesh=trimesh.Trimesh(liquid.vertices, ck.liquid_meshes(liquid)[2], process=False),
                    role="reference"))
    t3 = time.perf_counter()
    bom = bill_of_materials(lay, tuple(parts))
    fixator = Fixator(parts=tuple(parts), checks=checks, bom=bom, ports=dict(lay.ports),
                   settings=_settings_record(lay, settings, config, against_cured, parts, liquid),
                   timings={"model_s": t1 - t0, "checks_s": t2 - t1, "reference_s": t3 - t2}, layout=lay,
                   variant=variant)
    if config.slice_parts:
        from fixators.slicer import slice_fixator

        fixator = slice_fixator(fixator, settings)
    return fixator

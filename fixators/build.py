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
from fixators.profiles import FixatorConfig, PrinterConfig
from solver.result import SolveResult

COLORS = {
    "panel": (0.35, 0.45, 0.60),
    "ring": (0.95, 0.55, 0.10),
    "plug": (0.20, 0.65, 0.30),
    "liquid": (0.40, 0.80, 0.95),
}
STANDARD_SCREW_LENGTHS = (4, 5, 6, 8, 10, 12, 14, 16, 20, 25, 30)


def face_tag(face: Face) -> str:
    return ("p" if face.value[0] == "+" else "m") + face.value[1]


def ring_tag(label: str) -> str:
    face, k = label.split("#")
    return f"{face_tag(Face(face))}{k}"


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
    fit, _ = ck.fits(size, lay.printer.build_volume_mm)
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
            problems.append(f"{part.name}: does not fit the build volume: {ck.fits(pc.size_mm, lay.printer.build_volume_mm)[1]}")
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


def _screw_length(need: float) -> int:
    for length in STANDARD_SCREW_LENGTHS:
        if length >= need - 0.5:
            return length
    return STANDARD_SCREW_LENGTHS[-1]


def bill_of_materials(lay: Layout, parts: tuple[FixatorPart, ...]) -> tuple[BomRow, ...]:
    rows = [BomRow(part=p.name, kind="printed", material=p.material, quantity=1, notes=p.role) for p in parts if p.printed]
    size = lay.config.fastener
    fast = lay.fastener
    ring_screws = sum(len(r.screw_angles) for r in lay.rings)
    joint_screws = len(lay.joints)
    ring_len = _screw_length(lay.config.flange_thickness_mm + fast["insert_length_mm"] * 0.8)
    joint_len = _screw_length(lay.s + fast["insert_length_mm"] * 0.8)
    if ring_screws:
        rows.append(BomRow(part=f"{size}x{ring_len} socket head screw", kind="fastener", material="stainless steel A2",
                           quantity=ring_screws, notes="ring tabs to panel (ISO 4762)"))
    if joint_screws:
        rows.append(BomRow(part=f"{size}x{joint_len} socket head screw", kind="fastener", material="stainless steel A2",
                           quantity=joint_screws, notes="panel to panel at the cube edges (ISO 4762)"))
    rows.append(BomRow(part=f"{size} heat-set insert {fast['insert_outer_mm']:g}x{fast['insert_length_mm']:g}", kind="fastener",
                       material="brass", quantity=ring_screws + joint_screws,
                       notes=f"hole Ø{fast['insert_hole_mm']:g} mm, {fast['insert_length_mm'] + 1:g} mm deep"))
    cord = lay.config.oring_cord_mm
    for p in parts:
        if p.role.startswith("plug"):
            ring = lay.ring(p.ring)
            groove_d = 2 * (ring.r_bore - lay.oring["groove_depth_mm"])
            rows.append(BomRow(part=f"O-ring {groove_d / 1.03:.1f} x {cord:g} mm", kind="o-ring", material="NBR 70 / FKM",
                               quantity=1, notes=f"{p.name}: groove Ø{groove_d:.2f} × {lay.oring['groove_width_mm']:g} mm, "
                                                 f"{lay.oring['standard']}, stretch ≈ 3 %"))
    fitting = lay.config.fitting
    n_fit = 1 + (1 if lay.ports["inflation"] else 0)
    if fitting == "luer-lock":
        rows.append(BomRow(part="male Luer lock connector / syringe", kind="fitting", material="PP", quantity=n_fit,
                           notes="mates the printed female Luer lock ports (inlet, inflation)"))
    else:
        hid = lay.config.hose_inner_diameter_mm
        rows.append(BomRow(part=f"silicone hose ID {hid:g} mm", kind="fitting", material="silicone", quantity=n_fit,
                           notes="onto the printed hose barbs (inlet, inflation)"))
    rows.append(BomRow(part=f"UV source ≤ Ø{lay.config.uv_source_diameter_mm:g} mm", kind="equipment", material="-",
                       quantity=1, notes=f"enters through ring {lay.ports['illumination']} after the sealing plug is removed"))
    return tuple(rows)


def build_fixator(spec: BrickSpec, liquid: SolveResult, printer: PrinterConfig | None = None,
                  config: FixatorConfig | None = None, held_faces: Collection[Face] | None = None,
                  against_cured: Collection[Face] = ()) -> Fixator:
    """The fixture of one brick for the solved ``liquid`` (brick frame, cube centred on the origin).

    ``held_faces`` (default: every face with rings) and ``against_cured`` (faces on a cured brick: no part
    there) come from the assembly plan; the port rings from ``config`` (``inlet_ring`` …), else chosen here.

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

    def add(name, role, color, solid, ring=None, printed=True, face=None):
        if printed and len(solid.solids()) != 1:
            raise FixatorError(f"fixator: part {name} came out in {len(solid.solids())} pieces (geometry conflict)")
        face = face or (Face(ring.split("#")[0]) if ring else None)
        parts.append(FixatorPart(name=name, material=settings.material if printed else "liquid photopolymer (reference)",
                                 color=color, printed=printed, solid=solid, mesh=to_mesh(solid, tol), role=role, ring=ring,
                                 face=face))

    for face in lay.panel_faces:
        add(f"panel_{face_tag(face)}", "panel", COLORS["panel"], geo.panel_part(lay, face), face=face)
    for ring in lay.rings:
        role = "ring (inlet)" if ring.inlet else "ring"
        add(f"ring_{ring_tag(ring.label)}", role, COLORS["ring"], geo.ring_part(lay, ring), ring=ring.label)
        if ring.plug:
            inflation = "inflation" in ring.plug
            kind = "plug (sealing, inflation port)" if ring.plug == "sealing+inflation" else f"plug ({ring.plug})"
            add(f"plug_{ring.plug.split('+')[0]}_{ring_tag(ring.label)}", kind, COLORS["plug"],
                geo.plug_part(lay, ring, with_inflation=inflation), ring=ring.label)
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
    return Fixator(parts=tuple(parts), checks=checks, bom=bom, ports=dict(lay.ports),
                   settings={"printer": settings.__dict__, "fixator": config.model_dump(),
                             "knife_height_mm": lay.rings[0].knife_h, "flange_height_mm": lay.c,
                             "pin_zone_mm": lay.pin_zone, "held_faces": [f.value for f in lay.held_faces],
                             "against_cured": [f.value for f in Face if f in set(Face(x) for x in against_cured)],
                             "panels": [f.value for f in lay.panel_faces]},
                   timings={"model_s": t1 - t0, "checks_s": t2 - t1, "reference_s": t3 - t2})

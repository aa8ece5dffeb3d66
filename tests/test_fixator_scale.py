"""Scale: the generator keeps its own wall rule at 40, 80 (the other fixator tests) and 200 mm; a panel over the bed
is split into joined pieces that fit; a 40 mm brick whose panel-joint inserts cannot clear its ring screws, and a
ring too narrow for the inlet channel beside a plug's seal bore, get errors whose suggested fixes work."""

from __future__ import annotations

import re

import numpy as np
import pytest

from bricks import BrickSpec, Face, Ring
from fixators import FixatorConfig, FixatorError, PrinterConfig
from fixators.testing import standin_liquid

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
BED = (220.0, 220.0, 250.0)
"""The default fdm profile's build volume (fixators/data/printers.json), mm."""


def _scaled(size: float, width: float, r_in: float | None = None) -> BrickSpec:
    r_in = size / 4 if r_in is None else r_in
    return BrickSpec(size=size, volume=60000.0 * (size / 80.0) ** 3,
                     rings=[Ring(face=f, r_in=r_in, r_out=r_in + width) for f in FACES])


def _layout(spec: BrickSpec, printer: PrinterConfig | None = None, config: FixatorConfig | None = None, **kw):
    from fixators.layout import plan_layout

    return plan_layout(spec, (printer or PrinterConfig()).settings(), config or FixatorConfig(), **kw)


def test_split_cuts_keep_clear_of_rings_and_joints_and_every_piece_fits():
    """200 mm: the y and z panels (223 mm with their overlaps) are cut, the x panels (207 mm) are not; every cut keeps
    the joint's reach from each ring collar and edge joint, the pieces tile the outline and fit the bed, and each
    cut has a joint in every stretch of rim it crosses. A bed no straight cut can serve leaves the panel whole."""
    from fixators.layout import _split_dims

    lay = _layout(_scaled(200.0, 12.5))
    assert {f.value: len(s.pieces) for f, s in lay.splits.items()} == {"+y": 2, "-y": 2, "+z": 4, "-z": 4}
    d = _split_dims(lay.fastener, lay.printer.min_wall_mm, lay.printer.clearance_mm, lay.s, "M3")
    for face, split in lay.splits.items():
        u0, u1, v0, v1 = lay.panel_bounds(face)
        assert sum((p[1] - p[0]) * (p[3] - p[2]) for p in split.pieces) == pytest.approx((u1 - u0) * (v1 - v0))
        for p in split.pieces:
            du, dv = p[1] - p[0], p[3] - p[2]
            assert (du <= BED[0] and dv <= BED[1]) or (du <= BED[1] and dv <= BED[0]), (face, p)
        for k, cuts in ((0, split.u_cuts), (1, split.v_cuts)):
            axis = face.u_axis if k == 0 else face.v_axis
            world = int(np.argmax(np.abs(axis)))
            for c in cuts:
                for r in (r for r in lay.rings if r.geo.face == face):
                    assert abs(c - r.uv[k]) >= r.r_collar + d["reach"] - 1e-9
                edge_joints = [axis[world] * t for hi, lo, t in lay.joints if face in (hi, lo)
                               and "xyz".index(({"x", "y", "z"} - {hi.value[1], lo.value[1]}).pop()) == world]
                assert edge_joints and min(abs(c - t) for t in edge_joints) >= d["keep"] - 1e-9
                # two stretches of rim cross every cut (the window in between), one joint in each
                assert sum(1 for j in split.joints if j.at == c and j.axis == "uv"[k]) == 2
    assert _layout(_scaled(200.0, 12.5), PrinterConfig(build_volume_mm=(300.0, 300.0, 300.0))).splits == {}
    # 120 mm bed: the cut would have to cross the ring collars (no straight cut clears them)
    assert _layout(_scaled(200.0, 12.5), PrinterConfig(build_volume_mm=(120.0, 120.0, 300.0))).splits == {}


def _inside(solid, point) -> bool:
    import build123d as bd

    return solid.is_inside(bd.Vector(*point))


@pytest.mark.slow
def test_200_mm_brick_panels_split_into_pieces_that_fit_with_walls_kept():
    """Issue 12 item 8: at 200 mm every part keeps the 1.2 mm wall (0.05 mm on ring_px0 before), the oversized panels
    come as pieces that each fit the 220 × 220 bed in their print pose, with part numbers and BOM rows; the split
    joints are measured on the B-rep (insert hole in one butt face, clearance hole and pocket in the other) and their
    screws are in the BOM with the inserts."""
    import fixators
    from fixators.geometry import face_plane

    spec = _scaled(200.0, 12.5)
    fixator = fixators.build_fixator(spec, standin_liquid(spec))
    assert fixator.checks.problems == ()  # walls, build volume, interference (the pieces butt), clearance
    lay = fixator.layout
    panels = [p for p in fixator.printed_parts if p.role == "panel"]
    assert sorted(p.name for p in panels) == sorted(
        ["panel_px", "panel_mx"] + [f"panel_{t}{k}" for t in ("py", "my") for k in range(2)]
        + [f"panel_{t}{k}" for t in ("pz", "mz") for k in range(4)])
    for part in panels:
        lo, hi = part.print_mesh().bounds
        size = sorted(hi[:2] - lo[:2])
        assert size[1] <= BED[0] + 1e-6 and hi[2] - lo[2] <= lay.s + 1e-6, part.name
        assert part.marking is not None and part.marking.text.startswith(part.part_number), part.name
        row = next(r for r in fixator.bom if r.part == part.name)
        assert row.notes.startswith(part.part_number) and (part.face in lay.splits) == ("piece" in row.notes)
    from fixators.instructions import assembly_instructions

    text = assembly_instructions(fixator)  # the parts table and the insert steps list every piece
    assert all(f"| {p.part_number} | `{p.name}` |" in text for p in panels)
    for face, split in lay.splits.items():  # a joining step per split panel, its screws as counted in the model
        step = next(line for line in text.splitlines() if f"pieces of the {face.value} panel" in line)
        assert "M3×8 screws" in step and sum(int(n) for n in re.findall(r"\((\d+)\)", step)) == len(split.joints)
    fast = lay.fastener
    joints = sum(len(s.joints) for s in lay.splits.values())
    split_row = next(r for r in fixator.bom if "split panels" in r.notes)
    assert split_row.quantity == joints == 12 and split_row.part == "M3x8 socket head screw"
    screws = sum(r.quantity for r in fixator.bom if "screw" in r.part)
    assert next(r for r in fixator.bom if "insert" in r.part).quantity == screws
    # one joint measured: the insert hole in the insert piece's butt face, the pocket and clearance hole in the other
    face = Face.PZ
    joint = lay.splits[face].joints[0]
    plane = face_plane(face, lay.c, lay.half)
    names = [p.name for p in panels if p.face == face]
    insert_piece, pocket_piece = (fixator.part(names[k]).solid for k in joint.pieces)
    k = 0 if joint.axis == "u" else 1

    def at(depth: float, across: float, z: float, side: int):
        local = [0.0, 0.0, z]
        local[k], local[1 - k] = joint.at + side * depth, joint.across + across
        return tuple(plane.from_local_coords(tuple(local)))

    side = joint.pocket_side
    hole_r, outer = fast["insert_hole_mm"] / 2, fast["insert_outer_mm"] / 2
    depth = fast["insert_length_mm"] + 1.0
    assert not _inside(insert_piece, at(depth - 0.5, 0.0, joint.z, -side))  # the insert hole, 6.7 mm deep
    assert _inside(insert_piece, at(depth + 0.5, 0.0, joint.z, -side))       # its floor
    assert _inside(insert_piece, at(depth / 2, outer + 0.5, joint.z, -side))  # the wall beside the pressed-in insert
    assert not _inside(insert_piece, at(-0.5, 0.0, joint.z, -side))          # nothing of it past the cut
    assert not _inside(pocket_piece, at(2.0, 0.0, joint.z, side))             # the clearance hole through the end wall
    assert _inside(pocket_piece, at(2.0, hole_r + 0.3, joint.z, side))       # the end wall the screw clamps
    assert not _inside(pocket_piece, at(8.0, 0.0, lay.s - 0.2, side))        # the pocket, open to the outer face
    assert _inside(pocket_piece, at(8.0, 0.0, lay.printer.min_wall_mm / 2, side))  # its floor
    # the drawings dimension the joints where the model has them: each end of the dimension, just inside and
    # just outside the feature, read off the pieces' B-rep (panel frame: the dimension's points are u, v)
    from fixators.drawings import part_sheet

    for name, solid, role in ((names[joint.pieces[0]], insert_piece, "joint_insert"),
                              (names[joint.pieces[1]], pocket_piece, "joint_pocket")):
        sheet = part_sheet(fixator.part(name), lay, "v1")
        section = next(v for v in sheet.views if v.name == "section")
        assert len(section.lines) + len(section.polylines) >= 4, name  # the section A–A cuts through the piece
        dim = next(d for d in sheet.dimensions if d.name == role)
        start, end = np.asarray(dim.p1, float), np.asarray(dim.p2, float)
        step = (end - start) / np.linalg.norm(end - start) * 0.5
        z = joint.z if role == "joint_insert" else lay.s - 0.2
        assert dim.value == pytest.approx(np.linalg.norm(end - start), abs=1e-3)
        assert not _inside(solid, tuple(plane.from_local_coords((*(end - step), z)))), role  # the feature's end
        assert _inside(solid, tuple(plane.from_local_coords((*(end + step), z)))), role      # and past it
        if role == "joint_insert":
            count = sum(j.pieces[0] == joint.pieces[0] for j in lay.splits[face].joints)
            assert dim.value == pytest.approx(depth) and f"{count}× heat-set insert" in dim.fit
        else:
            assert _inside(solid, tuple(plane.from_local_coords((*(start - step), z))))     # the end wall
            assert not _inside(solid, tuple(plane.from_local_coords((*(start + step), z))))  # the pocket


def test_40_mm_brick_joint_inserts_error_names_fastener_fixes_that_work():
    """40 mm, 5 mm rings: the M3 joint inserts in the panels' end faces cannot clear the ring screws (issue 12 found
    0.07 mm walls): the layout refuses up front, naming the fastener sizes that lay out — and each does."""
    spec = _scaled(40.0, 5.0, r_in=10.0)
    with pytest.raises(FixatorError) as error:
        _layout(spec)
    message = str(error.value)
    assert message.startswith("fixator.fastener: on this 40 mm brick the M3 panel-joint inserts"), message
    fixes = re.findall(r"'(M[\d.]+)'", message.split("fixes that work: ")[1])
    assert fixes == ["M2", "M2.5"]
    for size in fixes:
        lay = _layout(spec, config=FixatorConfig(fastener=size))
        assert len(lay.joints) == 24


@pytest.mark.slow
def test_40_mm_brick_walls_with_the_suggested_fastener():
    """The 40 mm brick with three faces held (+x, +y, +z: the +x panel takes joint inserts from two edges, and the
    panels stop at the cube edge on the other sides, which leaves its screws less room): M3 is refused, and built with
    the first fastener the error suggests every part keeps the printer's min wall; the inlet ring carries the
    inflation plug with its channel moved out of the seal bore's way."""
    import fixators

    spec = _scaled(40.0, 5.0, r_in=10.0)
    held = [Face.PX, Face.PY, Face.PZ]
    with pytest.raises(FixatorError) as error:
        _layout(spec, held_faces=held)
    size = re.findall(r"'(M[\d.]+)'", str(error.value).split("fixes that work: ")[1])[0]
    fixator = fixators.build_fixator(spec, standin_liquid(spec), config=FixatorConfig(fastener=size), held_faces=held)
    assert fixator.checks.problems == ()
    assert all(p.wall_ok for p in fixator.checks.parts) and len(fixator.checks.parts) == 8
    inlet = fixator.layout.ring(fixator.ports["inlet"])
    assert inlet.plug == "inflation" and inlet.r_channel > inlet.r_mid


@pytest.mark.parametrize("width", [4.6])
def test_inlet_channel_beside_a_seal_bore_error_suggests_fixes_that_work(width):
    """A 40 mm brick whose inlet ring also carries the inflation plug: the widened O-ring seal bore leaves no min wall
    to the channel (1.09 mm measured before, silently); the error's fixes, applied as worded, lay out."""
    spec = _scaled(40.0, width, r_in=10.0)
    config = FixatorConfig(fastener="M2.5")
    with pytest.raises(FixatorError) as error:
        _layout(spec, config=config)
    message = str(error.value)
    assert message.startswith("fixator.inlet_ring: ring +x#0 carries the inlet channel"), message
    fixes = message.split("fixes that work: ")[1].split("; or ")
    for fix in fixes:
        field = re.match(r"fixator\.(\w+) one of (.*)", fix)
        if field:
            for label in field.group(2).split(", "):
                lay = _layout(spec, config=config.model_copy(update={field.group(1): label}))
                inlet = lay.ring(lay.ports["inlet"])
                assert not inlet.plug or inlet.r_channel - inlet.r_seal >= lay.printer.min_wall_mm + 0.75 - 1e-9
        else:
            wider = float(re.search(r"a ring ≥ ([\d.]+) mm wide", fix).group(1))
            _layout(_scaled(40.0, wider + 0.01, r_in=10.0), config=config)
    assert len(fixes) == 3


def test_fitting_profiles_names_a_profile_that_fits():
    from fixators.build import fitting_profiles

    assert fitting_profiles((215.0, 215.0, 8.0)) == "it fits printer profile fdm"
    assert fitting_profiles((100.0, 150.0, 240.0)) == "it fits printer profile fdm or sla"  # x and y may swap
    assert fitting_profiles((215.0, 8.0, 215.0), upright=False) == "it fits printer profile fdm or sla"
    assert fitting_profiles((223.0, 223.0, 8.0)).startswith("no shipped printer profile fits it")


@pytest.mark.parametrize("width", [2.5, 3.5, 4.0])
def test_narrow_inlet_ring_error_suggests_fixes_that_work(width):
    """Apply each suggested fix (as the message words it) and the layout passes the rule that failed."""
    spec = _scaled(40.0, width)
    with pytest.raises(FixatorError) as error:
        _layout(spec)
    message = str(error.value)
    assert message.startswith("fixator.inlet_ring: ring +x#0 is ")
    fixes = message.split("fixes that work: ")[1].split("; or ")
    from fixators.layout import _assign_ports, _dimensions
    from fixators.profiles import fastener_table

    tried = 0
    for fix in fixes:
        printer, fixator = {}, {}
        channel = re.search(r"inlet_channel_diameter_mm (?:≤|=) ([\d.]+)", fix)
        wall = re.search(r"min_wall_mm ≤ ([\d.]+)", fix)
        if channel:
            fixator["inlet_channel_diameter_mm"] = float(channel.group(1))
        if wall:
            printer["min_wall_mm"] = float(wall.group(1))
        if not (channel or wall):
            assert fix.startswith("a ring ≥ ")
            wider = float(re.search(r"≥ ([\d.]+)", fix).group(1))
            spec_fix, cfg = _scaled(40.0, wider + 0.01), FixatorConfig()
        else:
            spec_fix, cfg = spec, FixatorConfig(**fixator)
        # the rule that failed: the ring width for the channel (the port assignment); on a 40 mm brick the later
        # rules (the seal bore beside the channel, the joint inserts) have their own errors, tested above
        settings = PrinterConfig(**printer).settings()
        geos = list(spec_fix.ring_geometries())
        ports = _assign_ports(cfg, geos, geos, _dimensions(spec_fix, settings, cfg, fastener_table()[cfg.fastener]))
        assert ports["inlet"] == "+x#0"
        tried += 1
    assert tried == len(fixes) >= 2

"""Drawing sheets of the printed parts (fixators.drawings): the DXF read back with ezdxf carries the critical
dimensions with the values the B-rep has (measured independently here on the solids' faces and edges) and their
tolerances — the port fittings too (Luer boss, mouth and the ISO 6 % taper; barb crest and stem against the BOM) —
the title block names the part as the BOM does; the SVG is XML, the PDF has one page per part; a second run writes
byte-identical files. The instructions' pictures (fixators.pictures): parts moved apart along their assembly
directions, PNGs that show every part colour, linked from the instructions, reproducible; the demolding order."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import ezdxf
import numpy as np
import pytest

from bricks import BrickSpec, Ring
from fixators.drawings import XDATA_APP, write_drawings
from fixators.testing import standin_liquid

MEASURE_TOL_MM = 1e-3
"""B-rep radii and DXF dimension measurements agree to rounding (the drawing writes 4 decimals)."""


def _spec() -> BrickSpec:
    """Two rings (r_in 20, r_out 25 mm, the paper's prototype) on ±x: rings, a sealing and an inflation plug, panels
    with and without seats — every kind of sheet, at a third of the reference fixator's build time."""
    return BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x")])


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    import fixators

    spec = _spec()
    fixator = fixators.build_fixator(spec, standin_liquid(spec))
    return spec, fixator, write_drawings(tmp_path_factory.mktemp("drawings"), fixator)


def _local_frame(fixator, part):
    """(origin, normal) of the face the part's local frame sits on: the ring centre in the cube face for rings and
    plugs, the face centre lifted to the panel's inner face for panels."""
    lay = fixator.layout
    if part.ring is not None:
        g = lay.ring(part.ring).geo
        return np.asarray(g.center, float), np.asarray(g.normal, float)
    n = np.asarray(part.face.normal, float)
    return n * (lay.half + lay.c), n


def _dimensions(path) -> dict[str, tuple[float, float, float, str]]:
    """name -> (measurement read back by ezdxf, nominal, tolerance, text) of every DIMENSION of a DXF."""
    doc = ezdxf.readfile(path)
    out = {}
    for dim in doc.modelspace().query("DIMENSION"):
        tags = dim.get_xdata(XDATA_APP)
        name, nominal, tol = tags[0].value, tags[1].value, tags[2].value
        out[name] = (float(dim.get_measurement()), float(nominal), float(tol), dim.dxf.text)
    return out


def _texts(path) -> list[str]:
    return [t.dxf.text for t in ezdxf.readfile(path).modelspace().query("TEXT")]


def _cylinder_radii(solid, point, direction) -> set[float]:
    """Radii of the cylindrical faces of ``solid`` coaxial with the axis through ``point`` along ``direction``."""
    from OCP.BRepAdaptor import BRepAdaptor_Surface

    p0, d0 = np.asarray(point, float), np.asarray(direction, float)
    radii = set()
    for face in solid.faces():
        if face.geom_type.name != "CYLINDER":
            continue
        cylinder = BRepAdaptor_Surface(face.wrapped).Cylinder()
        axis = cylinder.Axis()
        loc, d = axis.Location(), axis.Direction()
        rel = np.array([loc.X(), loc.Y(), loc.Z()]) - p0
        if abs(abs(np.dot([d.X(), d.Y(), d.Z()], d0)) - 1) < 1e-9 and np.linalg.norm(rel - (rel @ d0) * d0) < 1e-6:
            radii.add(round(cylinder.Radius(), 4))
    return radii


def _circles_in_plane(solid, centre, normal) -> list[float]:
    """Radii of the circular edges of ``solid`` centred on ``centre`` in the plane through it with ``normal``."""
    c0, n0 = np.asarray(centre, float), np.asarray(normal, float)
    radii = []
    for edge in solid.edges():
        if edge.geom_type.name != "CIRCLE":
            continue
        c = np.array(tuple(edge.arc_center))
        if np.linalg.norm(c - c0) < 1e-6 and all(abs((np.array(tuple(edge.position_at(t))) - c0) @ n0) < 1e-6
                                                 for t in (0.0, 0.5)):
            radii.append(edge.radius)
    return sorted(radii)


def test_every_printed_part_has_a_dxf_and_svg_sheet_and_the_pdf_one_page_each(drawn):
    _, fixator, first = drawn
    names = {p.name for p in first}
    for part in fixator.printed_parts:
        assert {f"{part.name}.dxf", f"{part.name}.svg"} <= names
        svg = next(p for p in first if p.name == f"{part.name}.svg")
        root = ET.parse(svg).getroot()
        assert root.tag.endswith("svg") and root.get("width") == "420mm" and root.get("height") == "297mm"
    pdf = next(p for p in first if p.name == "drawings.pdf").read_bytes()
    assert pdf.startswith(b"%PDF-1.4") and pdf.rstrip().endswith(b"%%EOF")
    assert pdf.count(b"/Type /Page ") == len(fixator.printed_parts)


def test_ring_sheet_dimensions_match_the_brep_and_carry_the_printer_tolerance(drawn):
    spec, fixator, first = drawn
    tol = fixator.settings["printer"]["tolerance_mm"]
    for ring in spec.ring_geometries():
        part = next(p for p in fixator.printed_parts if p.role.startswith("ring") and p.ring == ring.label)
        dims = _dimensions(next(p for p in first if p.name == f"{part.name}.dxf"))
        for measured, nominal, _, _ in dims.values():
            assert measured == pytest.approx(nominal, abs=MEASURE_TOL_MM)
        # the pinning edges: the circles of the wetted annulus in the cube-face plane, read off the solid
        wetted = _circles_in_plane(part.solid, ring.center, ring.normal)
        assert wetted[0] == pytest.approx(ring.r_in, abs=1e-9) and wetted[-1] == pytest.approx(ring.r_out, abs=1e-9)
        assert dims["r_in"][0] == pytest.approx(2 * wetted[0], abs=MEASURE_TOL_MM)
        assert dims["r_out"][0] == pytest.approx(2 * wetted[-1], abs=MEASURE_TOL_MM)
        for name in ("r_in", "r_out", "spigot"):
            assert dims[name][2] == tol and dims[name][3].endswith(f"%%p{tol:g}")
        cylinders = _cylinder_radii(part.solid, ring.center, ring.normal)
        assert round(dims["spigot"][0] / 2, 4) in cylinders
        assert round(dims["spigot"][0] / 2, 4) == max(cylinders)  # the seat spigot is the outermost cylinder
        if "seal_bore" in dims:
            assert round(dims["seal_bore"][0] / 2, 4) in cylinders
            # the lead-in: a cone from the seal bore (its circle lead_in below the top) to the mouth at the top
            lay_ring = fixator.layout.ring(ring.label)
            n = np.asarray(ring.normal, float)
            top = np.asarray(ring.center, float) + lay_ring.height * n
            mouth = _circles_in_plane(part.solid, top, n)
            assert any(abs(2 * r - dims["lead_in_mouth"][0]) < 1e-3 for r in mouth), (mouth, dims["lead_in_mouth"])
            start = _circles_in_plane(part.solid, top - dims["lead_in"][0] * n, n)
            assert any(abs(r - lay_ring.r_seal) < 1e-3 for r in start), (start, lay_ring.r_seal)
        if "sprue_neck" in dims:
            assert dims["sprue_neck"][0] == pytest.approx(fixator.settings["sprue_neck_diameter_mm"], abs=MEASURE_TOL_MM)


def test_plug_and_panel_sheets_dimension_faces_that_exist(drawn):
    spec, fixator, first = drawn
    by_label = {g.label: g for g in spec.ring_geometries()}
    plugs = [p for p in fixator.printed_parts if p.role.startswith("plug")]
    assert plugs
    for part in plugs:
        g = by_label[part.ring]
        dims = _dimensions(next(p for p in first if p.name == f"{part.name}.dxf"))
        cylinders = _cylinder_radii(part.solid, g.center, g.normal)
        for name in ("body", "groove", "cap"):
            assert round(dims[name][0] / 2, 4) in cylinders, (part.name, name, dims[name], cylinders)
        gland = fixator.settings["glands"][part.ring]
        assert dims["groove"][0] == pytest.approx(gland["groove_diameter_mm"], abs=MEASURE_TOL_MM)
        assert dims["groove_width"][0] == pytest.approx(gland["groove_width_mm"], abs=MEASURE_TOL_MM)
    for part in (p for p in fixator.printed_parts if p.role == "panel"):
        dims = _dimensions(next(p for p in first if p.name == f"{part.name}.dxf"))
        lo, hi = part.mesh.bounds
        n = np.abs(np.asarray(part.face.normal, float))
        extents = sorted(float(x) for x in (hi - lo)[n < 0.5])
        assert sorted([dims["width_u"][0], dims["width_v"][0]]) == pytest.approx(extents, abs=0.01)
        assert dims["thickness"][0] == pytest.approx(float((hi - lo)[n > 0.5][0]), abs=0.01)
        for name in (k for k in dims if k.startswith("seat_")):
            g = next(r for r in spec.ring_geometries() if r.face == part.face)
            assert round(dims[name][0] / 2, 4) in _cylinder_radii(part.solid, g.center, g.normal)


def test_title_block_names_the_part_as_the_bom_does(drawn):
    _, fixator, first = drawn
    bom = {row.part: row for row in fixator.bom}
    for part in fixator.printed_parts:
        texts = _texts(next(p for p in first if p.name == f"{part.name}.dxf"))
        assert part.part_number and part.part_number in texts
        assert part.part_number in bom[part.name].notes
        assert part.material in texts and "1" in texts
        assert any(t in texts for t in ("1:1", "2:1", "1:2", "5:1", "1:5"))


def _pdf_pages(data: bytes) -> list[bytes]:
    """The decompressed content streams of a PDF, in file order."""
    import re
    import zlib

    return [zlib.decompress(m.group(1)) for m in re.finditer(rb"stream\n(.*?)\nendstream", data, re.S)]


def test_a_second_run_writes_byte_identical_files(drawn):
    """A ring's and a plug's sheet made again give the same DXF and SVG bytes and the same PDF page (the PDF writer
    adds no dates or ids, so equal pages make an equal file)."""
    from fixators.drawings import _dxf_bytes, part_sheet, render_sheet, sheet_document

    _, fixator, first = drawn
    files = {p.name: p.read_bytes() for p in first}
    pages = _pdf_pages(files["drawings.pdf"])
    parts = fixator.printed_parts
    assert len(pages) == len(parts)
    for index, part in enumerate(parts, start=1):
        if part.name not in ("ring_px0", "plug_sealing_mx0"):
            continue
        sheet = part_sheet(part, fixator.layout, fixator.variant)
        doc = sheet_document(sheet, index, len(parts))
        svg, page = render_sheet(doc)
        assert _dxf_bytes(doc) == files[f"{sheet.part}.dxf"]
        assert svg == files[f"{sheet.part}.svg"]
        assert page == pages[index - 1]


def test_every_part_carries_its_part_number_debossed_off_its_functional_faces(drawn):
    """The letters' floors are planar B-rep faces MARK_DEPTH below the marked face inside the marking box; the box
    stays off the wetted face (≥ the flange height above it), off a plug's O-ring groove and cap seat."""
    from fixators.geometry import MARK_DEPTH_MM, plug_dimensions
    from fixators.partnumbers import marking

    _, fixator, _ = drawn
    lay = fixator.layout
    for part in fixator.printed_parts:
        m = part.marking
        assert m is not None and m.text == marking(fixator.variant, part.name), part.name
        assert m.text.startswith(part.part_number)
        origin, normal = _local_frame(fixator, part)
        lo, hi = (np.asarray(b) for b in part.marking_bounds)
        floor = m.z + (MARK_DEPTH_MM if m.downward else -MARK_DEPTH_MM)
        floors = 0
        for face in part.solid.faces():
            if face.geom_type.name != "PLANE":
                continue
            c = np.array(tuple(face.center()))
            if np.all((c >= lo - 1e-6) & (c <= hi + 1e-6)) and abs((c - origin) @ normal - floor) < 1e-6:
                floors += 1
        assert floors >= 5, (part.name, floors)  # the letters' floors (counters and letters joined by the font)
        span = sorted(((lo - origin) @ normal, (hi - origin) @ normal))
        if part.ring is not None:
            assert span[0] >= lay.c - 1e-6, part.name  # nowhere near the wetted face or the knife edges
        if part.role.startswith("plug"):
            ring = lay.ring(part.ring)
            d = plug_dimensions(lay, ring, "inflation" in part.role)
            assert span[1] <= d.groove_z0 - 1e-6, part.name  # below the O-ring groove
        elif part.role.startswith("ring") and lay.ring(part.ring).plug:
            ring = lay.ring(part.ring)
            cap = plug_dimensions(lay, ring, "inflation" in ring.plug).cap_r
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            rel = corners - origin
            radial = np.linalg.norm(rel - np.outer(rel @ normal, normal), axis=1)
            assert radial.max() > cap, part.name  # not under the plug's cap seat (the box lies beside it)


def test_inlet_channel_has_a_breakable_neck_at_the_wetted_face(drawn):
    _, fixator, _ = drawn
    lay = fixator.layout
    ring = lay.ring(lay.ports["inlet"])
    part = next(p for p in fixator.printed_parts if p.ring == ring.label and p.role.startswith("ring"))
    g = ring.geo
    n, u, v = (np.asarray(x, float) for x in (g.normal, g.u_axis, g.v_axis))
    theta = np.radians(ring.boss_angle)
    mouth = np.asarray(g.center, float) + ring.r_mid * (np.cos(theta) * u + np.sin(theta) * v)
    radii = _cylinder_radii(part.solid, mouth, n)
    neck = fixator.settings["sprue_neck_diameter_mm"] / 2
    assert round(neck, 4) in radii and round(lay.config.inlet_channel_diameter_mm / 2, 4) in radii
    assert neck < lay.config.inlet_channel_diameter_mm / 2


def test_instructions_name_the_hardware_and_the_release_clearance_the_geometry_has(drawn):
    from fixators.build import fasteners
    from fixators.instructions import assembly_instructions

    _, fixator, _ = drawn
    lay = fixator.layout
    text = assembly_instructions(fixator)
    steps = [line for line in text.splitlines() if line[:1].isdigit()]
    assert [int(line.split(".")[0]) for line in steps] == list(range(1, len(steps) + 1)) and len(steps) >= 10
    for use in fasteners(lay).values():
        assert f"{lay.config.fastener}×{use['length_mm']}" in text
    for ring in lay.rings:
        if ring.gland:
            assert ring.gland.dash in text
    for part in fixator.printed_parts:
        assert part.part_number in text
    assert f"Ø{fixator.settings['sprue_neck_diameter_mm']:g} mm neck" in text
    # the release clearance stated is the least gap between the cube (the brick's envelope) and any panel
    half = lay.half
    gap = min(float(np.linalg.norm(np.maximum(np.abs(p.mesh.vertices) - half, 0.0), axis=1).min())
              for p in fixator.printed_parts if p.role == "panel")
    stated = float(text.split("release clearance of ")[1].split(" mm")[0])
    assert stated == pytest.approx(gap, abs=1e-6)
    assert stated >= lay.config.clearance_margin_mm


def test_hose_barbs_are_sized_to_the_hose():
    """Crest 1.1–1.3 × the hose ID (the usual barb rule), stem = hose ID; a printer whose walls leave no channel in
    that stem is an error naming the hose field and fixes that work."""
    from fixators import FixatorConfig, FixatorError, PrinterConfig
    from fixators.layout import MIN_INLET_CHANNEL_MM, barb_bore_radius, barb_radii

    sla = PrinterConfig(profile="sla").settings()
    for hose in (3.0, 4.0, 6.0):
        config = FixatorConfig(fitting="hose-barb", hose_inner_diameter_mm=hose)
        stem, crest = barb_radii(config, sla)
        assert 1.1 <= 2 * crest / hose <= 1.3 and 2 * stem == pytest.approx(hose)
        bore = barb_bore_radius(config, sla, config.inflation_channel_diameter_mm / 2)
        assert stem - bore >= sla.min_wall_mm - 1e-9 and 2 * bore >= MIN_INLET_CHANNEL_MM
    with pytest.raises(FixatorError, match="fixator.hose_inner_diameter_mm") as error:
        barb_radii(FixatorConfig(fitting="hose-barb"), PrinterConfig().settings())
    fix = float(str(error.value).split("use a hose ≥ ")[1].split(" mm")[0])
    barb_radii(FixatorConfig(fitting="hose-barb", hose_inner_diameter_mm=fix), PrinterConfig().settings())  # works


# ------------------------------------------------------------------------------------------------ fittings


def _axis_circles(solid, point, direction) -> list[tuple[float, float]]:
    """(radius, axial position) of every circular edge (full or arc) of ``solid`` centred on the axis through
    ``point`` along ``direction`` and lying in a plane normal to it."""
    p0, d0 = np.asarray(point, float), np.asarray(direction, float)
    out = []
    for edge in solid.edges():
        if edge.geom_type.name != "CIRCLE":
            continue
        c = np.array(tuple(edge.arc_center))
        rel = c - p0
        if np.linalg.norm(rel - (rel @ d0) * d0) > 1e-6:
            continue
        if all(abs((np.array(tuple(edge.position_at(t))) - c) @ d0) < 1e-6 for t in (0.0, 0.5, 1.0)):
            out.append((round(edge.radius, 4), round(float(rel @ d0), 4)))
    return out


def _fitting_frame(lay, part) -> tuple[np.ndarray, np.ndarray]:
    """(point on the fitting axis at the part's local z = 0, axis direction) in the fixator frame, from the layout's
    own facts: the inlet boss at (r_boss, boss_angle) on the inlet ring, the plug's axis for the inflation port."""
    g = lay.ring(part.ring).geo
    n, u, v = (np.asarray(x, float) for x in (g.normal, g.u_axis, g.v_axis))
    ring = lay.ring(part.ring)
    if part.role.startswith("ring"):
        theta = np.radians(ring.boss_angle)
        return np.asarray(g.center, float) + ring.r_boss * (np.cos(theta) * u + np.sin(theta) * v), n
    return np.asarray(g.center, float), n


def _fitting_parts(parts):
    return [p for p in parts if (p.role.startswith("ring") and "inlet" in p.role) or
            (p.role.startswith("plug") and "inflation" in p.role)]


def test_luer_fitting_dimensions_match_the_brep_and_the_iso_taper(drawn):
    """Section B–B of the inlet ring and the inflation plug: boss, pocket and bore mouth are circles of the solid on
    the fitting's axis; the boss length runs from the pocket floor to the tip; at the stated bore depth the bore
    has narrowed by the ISO 80369-7 6 % taper (on the diameter)."""
    _, fixator, first = drawn
    lay = fixator.layout
    tol = fixator.settings["printer"]["tolerance_mm"]
    carriers = _fitting_parts(fixator.printed_parts)
    assert len(carriers) == 2
    for part in carriers:
        dims = _dimensions(next(p for p in first if p.name == f"{part.name}.dxf"))
        for measured, nominal, _, _ in dims.values():
            assert measured == pytest.approx(nominal, abs=MEASURE_TOL_MM)
        point, axis = _fitting_frame(lay, part)
        circles = _axis_circles(part.solid, point, axis)
        radii = {r for r, _ in circles}
        for name in ("fitting_boss", "fitting_pocket", "fitting_bore"):
            assert round(dims[name][0] / 2, 4) in radii, (part.name, name, dims[name], sorted(radii))
        boss = dims["fitting_boss"][0] / 2
        at_boss = sorted(z for r, z in circles if abs(r - boss) < 1e-3)
        assert at_boss[-1] - at_boss[0] == pytest.approx(dims["fitting_length"][0], abs=MEASURE_TOL_MM)
        tip = at_boss[-1]
        depth = dims["fitting_bore_depth"][0]
        deep = dims["fitting_bore"][0] / 2 - 0.06 / 2 * depth
        assert any(abs(r - deep) < 1e-3 and abs(z - (tip - depth)) < 1e-3 for r, z in circles), (part.name, circles)
        for name in ("fitting_boss", "fitting_bore", "fitting_bore_depth"):
            assert dims[name][2] == tol
        texts = _texts(next(p for p in first if p.name == f"{part.name}.dxf"))
        assert any(t.startswith("Fit luer: ISO 80369-7") for t in texts)


def test_hose_barb_dimensions_agree_with_the_model_and_the_bom(tmp_path):
    """A 4 mm hose on barbs (fdm): crest and stem in the drawing are the solid's circles on the barb axis and the
    BOM's stem and crest; the crest is 1.1–1.3 × the hose ID (the barb rule the BOM states)."""
    import re
    from types import SimpleNamespace

    import fixators.geometry as geo
    from fixators import FixatorConfig, PrinterConfig
    from fixators.build import bill_of_materials
    from fixators.drawings import _dxf_bytes, part_sheet, sheet_document
    from fixators.layout import plan_layout

    hose = 4.0
    lay = plan_layout(_spec(), PrinterConfig().settings(), FixatorConfig(fitting="hose-barb", hose_inner_diameter_mm=hose))
    ring = lay.ring(lay.ports["inlet"])
    part = SimpleNamespace(name="ring_px0", role="ring (inlet)", ring=ring.label, face=ring.geo.face, material="PETG",
                           solid=geo.ring_part(lay, ring), bed_face="top (tabs)", marking=None)
    dxf = tmp_path / "ring.dxf"
    dxf.write_bytes(_dxf_bytes(sheet_document(part_sheet(part, lay, "v1"))))
    dims = _dimensions(dxf)
    point, axis = _fitting_frame(lay, part)
    radii = {r for r, _ in _axis_circles(part.solid, point, axis)}
    for name in ("fitting_crest", "fitting_stem", "fitting_pocket"):
        assert round(dims[name][0] / 2, 4) in radii, (name, dims[name], sorted(radii))
    assert round(dims["fitting_bore"][0] / 2, 4) in _cylinder_radii(part.solid, point, axis)
    assert 1.1 <= dims["fitting_crest"][0] / hose <= 1.3
    row = next(r for r in bill_of_materials(lay, ()) if r.kind == "fitting")
    stem, crest = (float(x) for x in re.search(r"stem Ø([\d.]+), crest Ø([\d.]+)", row.notes).groups())
    assert dims["fitting_stem"][0] == pytest.approx(stem, abs=MEASURE_TOL_MM)
    assert dims["fitting_crest"][0] == pytest.approx(crest, abs=MEASURE_TOL_MM)
    assert f"ID {hose:g} mm" in row.part


# ------------------------------------------------------------------------------------------------ pictures


@pytest.fixture(scope="module")
def pictures(drawn, tmp_path_factory):
    import time

    from fixators.pictures import write_pictures

    _, fixator, _ = drawn
    start = time.perf_counter()
    paths = write_pictures(tmp_path_factory.mktemp("pictures"), fixator)
    return paths, time.perf_counter() - start


def test_exploded_view_moves_each_face_s_parts_apart_in_assembly_order(drawn):
    """Along every face's outward normal the moved panel lies wholly below its ring and the ring wholly below its
    plug (their extents along the normal do not overlap), while assembled they overlap: the explosion separates
    them along the direction they go on."""
    from fixators.pictures import exploded_pieces

    _, fixator, _ = drawn
    parts = fixator.printed_parts
    pieces = dict(zip((p.name for p in parts), exploded_pieces(fixator), strict=True))
    rank = {"panel": 0, "ring": 1, "plug": 2}
    checked = 0
    for face in {p.face for p in parts}:
        n = np.asarray(face.normal, float)
        on_face = sorted((p for p in parts if p.face == face), key=lambda p: rank[p.role.split()[0].split("_")[0]])
        spans = [(float((pieces[p.name].vertices @ n).min()), float((pieces[p.name].vertices @ n).max())) for p in on_face]
        for (lo0, hi0), (lo1, hi1) in zip(spans, spans[1:]):
            assert hi0 < lo1, (face, on_face, spans)
            checked += 1
        assembled = [(float((p.mesh.vertices @ n).min()), float((p.mesh.vertices @ n).max())) for p in on_face]
        for (lo0, hi0), (lo1, hi1) in zip(assembled, assembled[1:]):
            assert lo1 < hi0  # they interlock when assembled (spigot in seat, plug in bore)
    assert checked >= 4  # ±x: panel < ring < plug


def test_pictures_are_pngs_linked_from_the_instructions_and_reproducible(drawn, pictures):
    from fixators.instructions import assembly_instructions
    from fixators.pictures import DPI, FIGURE_IN, PICTURES, exploded_pieces, render

    _, fixator, _ = drawn
    paths, _ = pictures
    assert [p.name for p in paths] == list(PICTURES)
    for path in paths:
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        assert (width, height) == (round(FIGURE_IN[0] * DPI), round(FIGURE_IN[1] * DPI))
    text = assembly_instructions(fixator, pictures=tuple(p.name for p in paths))
    for path in paths:
        assert f"]({path.name})" in text
    title = f"fixator {fixator.variant}: exploded view (parts move out along their assembly directions)"
    assert render(exploded_pieces(fixator), title) == paths[0].read_bytes()


def test_exploded_picture_shows_every_part_colour_in_both_views(pictures, drawn):
    """Decoded pixels: each view (half of the picture) holds pixels of the panel, ring and plug colours (shaded
    between SHADE_STRENGTH's ambient floor and full)."""
    import matplotlib.image as mpimg

    from fixators.pictures import SHADE_STRENGTH

    _, fixator, _ = drawn
    paths, _ = pictures
    image = mpimg.imread(paths[0])[..., :3]
    half = image.shape[1] // 2
    for part in (fixator.part("panel_px"), fixator.part("ring_px0"), fixator.part("plug_sealing_mx0")):
        rgb = np.asarray(part.color, float)
        for view in (image[:, :half], image[:, half:]):
            ratio = view / np.where(rgb > 0.05, rgb, 1.0)
            pure = (ratio.max(axis=-1) - ratio.min(axis=-1) < 0.04) & (ratio.min(axis=-1) > 1 - SHADE_STRENGTH - 0.02)
            assert pure.sum() > 200, part.name


def test_demolding_picture_numbers_the_parts_in_the_order_the_instructions_give(drawn):
    from fixators.instructions import assembly_instructions, demolding_order
    from fixators.pictures import demolding_pieces

    _, fixator, _ = drawn
    order = demolding_order(fixator)
    kinds = [fixator.part(name).role.split()[0] for name, _ in order]
    assert kinds == sorted(kinds, key=["plug", "ring", "panel"].index)  # plugs, rings, then the open panel
    rings = [name for name, _ in order if name.startswith("ring")]
    assert fixator.part(rings[-1]).ring == fixator.layout.ports["inlet"]  # the inlet ring last (its sprue snaps)
    labels = [p.label for p in demolding_pieces(fixator) if p.label]
    assert labels == [f"{k} {fixator.part(n).part_number}" for k, (n, _) in enumerate(order, start=1)] + \
        [f"{len(order) + 1} cured brick"]
    text = assembly_instructions(fixator)
    positions = [text.index(f"`{name}` (along") for name in rings]
    assert positions == sorted(positions)



HASH_SEEDS = (0, 4, 7)
"""String-hash seeds of the processes that write the same sheets: ezdxf orders the DXF CLASS section by iterating a
set of type names; before the classes were registered in a fixed order, seeds 4 and 7 (of 0-7, ezdxf 1.4) put
LAYOUT and ACDBPLACEHOLDER the other way round from seed 0 (a Dask worker is another process, with its own seed)."""

_WRITE_SHEETS = """
import hashlib, pickle, sys
from fixators import drawings
sheets = pickle.loads(sys.stdin.buffer.read())
docs = [drawings.sheet_document(s, i + 1, len(sheets)) for i, s in enumerate(sheets)]
print(hashlib.sha256(b"".join(drawings._dxf_bytes(d) for d in docs)).hexdigest())
"""


def test_drawing_bytes_do_not_depend_on_the_process(drawn):
    """The same sheets written as DXF by processes with different string-hash seeds are the same bytes."""
    import hashlib
    import os
    import pickle
    import subprocess
    import sys
    from pathlib import Path

    from fixators.drawings import _dxf_bytes, fixator_sheets, sheet_document

    _, fixator, _ = drawn
    sheets = fixator_sheets(fixator, fixator.variant)
    here = hashlib.sha256(b"".join(_dxf_bytes(sheet_document(s, i + 1, len(sheets))) for i, s in enumerate(sheets)))
    root = str(Path(__file__).resolve().parent.parent)
    runs = [subprocess.Popen([sys.executable, "-c", _WRITE_SHEETS], cwd=root, stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, env={**os.environ, "PYTHONHASHSEED": str(seed)})
            for seed in HASH_SEEDS]
    payload = pickle.dumps(sheets)
    digests = [run.communicate(payload, timeout=300)[0].decode().strip() for run in runs]
    assert digests == [here.hexdigest()] * len(HASH_SEEDS)

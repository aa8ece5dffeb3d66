"""Orderable hardware: AS568 O-rings in glands measured on the model, screws and inserts measured on the model,
and the bill of materials agreeing with both."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from bricks import BrickSpec, Face, Ring
from fixators import FixatorConfig, FixatorError, PrinterConfig
from fixators.testing import standin_liquid

AS568_INCH = {"AS568-220": (1.359, 0.139), "AS568-029": (1.489, 0.070), "AS568-150": (2.862, 0.103),
              "AS568-208": (0.609, 0.139)}
"""Nominal ID × cross-section (inches) of a few sizes, copied from the SAE AS568 table (Parker ORD 5700, table
A3-1), independently of fixators/data/as568.csv."""
MM_PER_INCH = 25.4
SQUEEZE = (0.15, 0.25)
"""Issue 12: squeeze of the gland over the printer's tolerance."""


def _spec() -> BrickSpec:
    return BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=20.0, r_out=25.0)
                                                       for f in ("+x", "-x", "+y", "-y", "+z", "-z")])


@pytest.fixture(scope="module", params=["fdm", "sla"])
def built(request):
    import fixators

    spec = _spec()
    printer = PrinterConfig(profile=request.param)
    return printer.settings(), fixators.build_fixator(spec, standin_liquid(spec), printer)


def _cylinders(solid, axis_point, axis_dir):
    """(radius, axial extent) of every cylindrical face coaxial with the given axis, exact B-rep values."""
    from OCP.BRepAdaptor import BRepAdaptor_Surface

    out = []
    p0, d0 = np.asarray(axis_point, float), np.asarray(axis_dir, float)
    for face in solid.faces():
        if face.geom_type.name != "CYLINDER":
            continue
        axis = BRepAdaptor_Surface(face.wrapped).Cylinder().Axis()
        loc, direction = axis.Location(), axis.Direction()
        d = np.array([direction.X(), direction.Y(), direction.Z()])
        rel = np.array([loc.X(), loc.Y(), loc.Z()]) - p0
        if abs(abs(d @ d0) - 1) > 1e-9 or np.linalg.norm(rel - (rel @ d0) * d0) > 1e-6:
            continue
        box = face.bounding_box()
        extent = abs(np.array([box.size.X, box.size.Y, box.size.Z]) @ d0)
        out.append((BRepAdaptor_Surface(face.wrapped).Cylinder().Radius(), extent))
    return out


def _bom(fixator, kind):
    return [row for row in fixator.bom if row.kind == kind]


def test_as568_table_matches_the_standard():
    from fixators.gland import as568_sizes

    table = {s.dash: s for s in as568_sizes()}
    assert len(table) == 47 + 49 + 47  # -004…-050, -102…-150, -201…-247
    for dash, (id_in, cord_in) in AS568_INCH.items():
        assert table[dash].id_mm == pytest.approx(id_in * MM_PER_INCH, abs=0.005)
        assert table[dash].cord_mm == pytest.approx(cord_in * MM_PER_INCH, abs=0.005)


def test_gland_measured_on_the_model_holds_squeeze_stretch_fill(built):
    """Seal bore and groove radii read from the B-rep faces of ring and plug; O-ring from the BOM, checked against
    the standard's numbers; squeeze over the printer's tolerance, stretch and fill computed from those."""
    settings, fixator = built
    assert fixator.checks.problems == ()
    rows = _bom(fixator, "o-ring")
    plugs = [p for p in fixator.printed_parts if p.role.startswith("plug")]
    assert len(rows) == len(plugs) == 2
    for plug, row in zip(plugs, rows, strict=True):
        dash = re.match(r"O-ring (AS568-\d+) \(([\d.]+) x ([\d.]+) mm\)", row.part)
        assert dash and plug.name in row.notes
        id_in, cord_in = AS568_INCH[dash.group(1)]
        oring_id, cord = id_in * MM_PER_INCH, cord_in * MM_PER_INCH
        assert (float(dash.group(2)), float(dash.group(3))) == pytest.approx((oring_id, cord), abs=0.01)
        ring = next(p for p in fixator.printed_parts if p.ring == plug.ring and p.role.startswith("ring"))
        face = Face(plug.ring.split("#")[0])
        centre = np.asarray(face.normal, float) * 40.0
        ring_radii = sorted(r for r, _ in _cylinders(ring.solid, centre, face.normal))
        r_bore = min(r for r in ring_radii if r > 20.0 + 1e-6)      # above the knife lip
        r_seal = min(r for r in ring_radii if r > r_bore + 1e-6)    # the seal bore the O-ring presses on
        plug_faces = _cylinders(plug.solid, centre, face.normal)
        r_groove, width = min((r, w) for r, w in plug_faces if r > 10.0)
        stretch = 2 * r_groove / oring_id - 1
        assert 0.0 <= stretch < 0.05, stretch
        cord_eff = cord / math.sqrt(1 + stretch)  # section volume kept when stretched
        depth = r_seal - r_groove
        spread = math.sqrt(2) * settings.tolerance_mm  # bore and groove radius, each ± tolerance (RSS)
        lo, hi = 1 - (depth + spread) / cord_eff, 1 - (depth - spread) / cord_eff
        assert SQUEEZE[0] <= lo and hi <= SQUEEZE[1], (plug.name, lo, hi)
        shallow = depth - spread
        fill = math.pi / 4 * cord ** 2 / (width * shallow + shallow ** 2 / 2)  # flank counted at 45°: an upper bound
        assert fill < 0.85, fill
        # and the BOM says the same numbers
        assert f"{2 * r_groove:.2f}" in row.notes and f"{2 * r_seal:.2f}" in row.notes
        # the bore has a lead-in chamfer above the seal: its top edge is a circle wider than the seal bore
        top_circles = [e.radius for e in ring.solid.edges() if e.geom_type.name == "CIRCLE"
                       and r_seal + 0.3 < e.radius < r_seal + 1.0]
        assert top_circles, "no lead-in chamfer"


def test_fdm_tolerance_rules_out_the_small_cord():
    """±0.1 mm per printed radius moves a 1.78 mm cord's squeeze by ±8 %: more than the 15–25 % window allows."""
    from fixators.layout import plan_layout

    with pytest.raises(FixatorError, match=r"^fixator\.oring_cord_mm: no AS568 O-ring with a 1\.78 mm cord .* 3\.53 mm"):
        plan_layout(_spec(), PrinterConfig().settings(), FixatorConfig(oring_cord_mm=1.78))


def test_screws_and_inserts_measured_on_the_model(built):
    """Insert hole depth and boss walls measured on the panel, tab thickness on the ring; each BOM screw leaves
    ≥ 1 mm to the hole floor and engages ≥ half the insert."""
    from fixators.layout import plan_layout
    from fixators.profiles import fastener_table

    settings, fixator = built
    fast = fastener_table()["M3"]
    lay = plan_layout(_spec(), settings, FixatorConfig())
    screws = [(int(re.match(r"M3x(\d+) ", r.part).group(1)), r) for r in _bom(fixator, "fastener") if "screw" in r.part]
    insert = next(r for r in _bom(fixator, "fastener") if "insert" in r.part)
    assert insert.quantity == sum(r.quantity for _, r in screws)
    for ring_layout in lay.rings:
        face = ring_layout.geo.face
        ring_part = next(p for p in fixator.printed_parts if p.ring == ring_layout.label and p.role.startswith("ring"))
        panel = fixator.part(f"panel_{'p' if face.value[0] == '+' else 'm'}{face.value[1]}")
        centre = np.asarray(ring_layout.geo.center, float)
        n = np.asarray(face.normal, float)
        seat = min(r for r, _ in _cylinders(panel.solid, centre, n) if r > 25.0)  # the seat hole (the collar is wider)
        for angle in ring_layout.screw_angles:
            u, v = np.asarray(face.u_axis, float), np.asarray(face.v_axis, float)
            t = math.radians(angle)
            axis_point = centre + ring_layout.r_screw * (math.cos(t) * u + math.sin(t) * v)
            (hole_r, depth), = [(r, w) for r, w in _cylinders(panel.solid, axis_point, n)]
            assert hole_r == pytest.approx(fast["insert_hole_mm"] / 2)
            clearance_r = fast["clearance_hole_mm"] / 2
            tab = max(w for r, w in _cylinders(ring_part.solid, axis_point, n) if r == pytest.approx(clearance_r))
            latched = angle == ring_layout.latch_angle
            if latched:  # the plug's latch ear lies on this tab: its screw clamps ear and tab
                plug = next(p for p in fixator.printed_parts if p.ring == ring_layout.label and p.role.startswith("plug"))
                tab += max(w for r, w in _cylinders(plug.solid, axis_point, n) if r == pytest.approx(clearance_r))
            wall = ring_layout.r_screw - seat - fast["insert_outer_mm"] / 2
            assert wall >= settings.min_wall_mm - 1e-9 and 2 * (ring_layout.r_screw - seat) >= fast["min_boss_mm"] - 1e-9
            length, row = next((n_, r) for n_, r in screws if ring_layout.label in r.notes and ("latch" in r.notes) == latched)
            assert tab + depth - length >= 1.0 - 1e-9, (ring_layout.label, tab, depth, length)
            assert length - tab >= 0.5 * fast["insert_length_mm"] - 1e-9
            assert f"tip {tab + depth - length:g} mm above the hole floor" in row.notes


def test_screw_length_rule():
    from fixators.screws import screw_length

    assert screw_length(4.0, 6.7, 5.7, "M3") == (8, 4.0, 2.7)
    assert screw_length(14.0, 6.7, 5.7, "M3") == (18, 4.0, 2.7)
    with pytest.raises(FixatorError, match=r"^fixator\.fastener: no stock M3 screw length"):
        screw_length(4.0, 1.5, 5.7, "M3")


def test_both_plugs_are_latched_and_the_inflation_ear_is_counterbored(built):
    """Issue 12: a positive latch on the inflation plug too. Its cap is as thick as its recessed fitting, so its ear
    (printed on the bed with the cap) is counterbored down to ``latch_ear_mm`` — measured on the B-rep: the screw's
    clearance hole runs exactly that far, the counterbore (head + clearance) the rest of the cap — and the BOM's
    latch screw goes through ear and tab with ≥ half the insert engaged and ≥ 1 mm to the hole floor."""
    from fixators.geometry import latch_counterbore_radius, plug_dimensions

    settings, fixator = built
    lay = fixator.layout
    fast = lay.fastener
    plugs = [p for p in fixator.printed_parts if p.role.startswith("plug")]
    assert sorted(p.role for p in plugs) == ["plug (inflation)", "plug (sealing)"]
    for plug in plugs:
        ring = lay.ring(plug.ring)
        assert ring.latch_angle is not None, plug.name
        face = ring.geo.face
        t = math.radians(ring.latch_angle)
        axis_point = np.asarray(ring.geo.center, float) + ring.r_screw * (
            math.cos(t) * np.asarray(face.u_axis, float) + math.sin(t) * np.asarray(face.v_axis, float))
        cylinders = _cylinders(plug.solid, axis_point, np.asarray(face.normal, float))
        ear = [w for r, w in cylinders if r == pytest.approx(fast["clearance_hole_mm"] / 2)]
        assert ear == [pytest.approx(ring.latch_ear_mm)]
        counterbore = [w for r, w in cylinders if r == pytest.approx(latch_counterbore_radius(lay))]
        if "inflation" in plug.role:
            cap = plug_dimensions(lay, ring, True).cap_t
            assert counterbore == [pytest.approx(cap - ring.latch_ear_mm)] and cap > ring.latch_ear_mm
        else:
            assert counterbore == [] and ring.latch_ear_mm == 4.0
        row = next(r for r in _bom(fixator, "fastener") if "plug latch" in r.notes and ring.label in r.notes)
        length = int(re.match(r"M3x(\d+) ", row.part).group(1))
        clamped = ring.f + ring.recess + ring.latch_ear_mm
        hole = fast["insert_length_mm"] + 1.0
        assert length - clamped >= 0.5 * fast["insert_length_mm"] - 1e-9 and clamped + hole - length >= 1.0 - 1e-9

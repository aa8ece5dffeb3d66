"""Fixator hardware on the stand-in liquid body: parts, checks, outputs, bad input."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest
import trimesh
from pydantic import ValidationError

from bricks import BrickSpec, Face, Ring
from fixators import FixatorConfig, FixatorError, PrinterConfig
from fixators.testing import standin_liquid

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")


def reference_spec() -> BrickSpec:
    return BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in FACES])


@pytest.fixture(scope="module")
def reference():
    import fixators

    spec = reference_spec()
    liquid = standin_liquid(spec)
    return spec, liquid, fixators.build_fixator(spec, liquid)


@pytest.fixture(scope="module")
def outputs(reference, tmp_path_factory):
    import fixators

    fixator = reference[2]
    first = tmp_path_factory.mktemp("fx1")
    second = tmp_path_factory.mktemp("fx2")
    return fixators.write_outputs(first, fixator), fixators.write_outputs(second, fixator)


# --- configuration ---------------------------------------------------------------------------------------------

def test_profiles_defaults_and_overrides():
    assert PrinterConfig().settings().min_wall_mm == 1.2
    sla = PrinterConfig(profile="sla", clearance_mm=0.15).settings()
    assert (sla.clearance_mm, sla.min_wall_mm) == (0.15, 0.6)
    assert FixatorConfig().clearance_margin_mm == 3.0 and FixatorConfig().oring_cord_mm is None  # chosen per tolerance
    assert (PrinterConfig().settings().tolerance_mm, PrinterConfig(profile="sla").settings().tolerance_mm) == (0.1, 0.05)


def test_unknown_profile_names_field_and_choices():
    with pytest.raises(ValidationError) as error:
        PrinterConfig(profile="laser")
    assert error.value.errors()[0]["loc"] == ("profile",)
    assert "fdm, sla" in str(error.value)
    with pytest.raises(ValidationError, match="standard AS568 O-ring cord, one of 1.78, 2.62, 3.53"):
        FixatorConfig(oring_cord_mm=1.7)
    with pytest.raises(ValidationError, match="clearance_margin_mm"):
        FixatorConfig(clearance_margin_mm=-1)


def test_profiles_module_does_not_load_cad():
    import subprocess
    import sys

    code = "import sys, fixators.profiles, fixators; assert 'build123d' not in sys.modules and 'OCP' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


# --- the reference fixator -------------------------------------------------------------------------------------

def test_reference_passes_every_check(reference):
    _, _, fixator = reference
    checks = fixator.checks
    assert checks.problems == ()
    printed = fixator.printed_parts
    names = {p.name for p in printed}
    assert {f"panel_{t}" for t in ("px", "mx", "py", "my", "pz", "mz")} <= names
    assert sum(p.role.startswith("ring") for p in printed) == 6
    assert any(p.role.startswith("plug (sealing") for p in printed)
    for pc in checks.parts:
        assert pc.valid_solid and pc.watertight and pc.fits_build_volume, pc
        assert pc.wall_min_mm >= 1.2 - 0.05, pc
        assert pc.clearance_min_mm >= 3.0, pc
    assert checks.uv_ok and checks.uv_clear_radius_mm > 5.0
    assert checks.interference_mm3 == 0.0


def test_meshes_are_watertight_and_match_solids(reference):
    for part in reference[2].printed_parts:
        assert part.mesh.is_watertight
        assert part.mesh.volume == pytest.approx(part.solid.volume, rel=0.01)


def test_ring_pinning_edges_at_exact_radii_in_face_plane(reference):
    spec, _, fixator = reference
    part = fixator.part("ring_pz0")
    half = spec.size / 2
    radii = []
    for edge in part.solid.edges():
        if edge.geom_type.name != "CIRCLE":
            continue
        centre = edge.arc_center
        if abs(centre.Z - half) < 1e-9 and math.hypot(centre.X, centre.Y) < 1e-9:
            radii.append(round(edge.radius, 9))
    assert 20.0 in radii and 25.0 in radii
    # nothing of the ring lies below the face plane, and its wetted face is at the plane
    lo, hi = part.mesh.bounds
    assert lo[2] == pytest.approx(half, abs=1e-6)
    # knife edge: just above the plane the ring is narrower than the annulus on both sides
    angles = np.linspace(0, 2 * np.pi, 90, endpoint=False)

    def inside(radius, height):
        pts = np.c_[radius * np.cos(angles), radius * np.sin(angles), np.full(len(angles), half + height)]
        return _inside(part.mesh, pts)

    assert not inside(20.05, 0.3).any() and not inside(24.95, 0.3).any()
    assert inside(22.5, 0.3).all() and inside(21.0, 0.05).all() and inside(24.0, 0.05).all()


def _inside(mesh, points):
    import igl

    V = np.ascontiguousarray(mesh.vertices, float)
    F = np.ascontiguousarray(mesh.faces, np.int64)
    return igl.fast_winding_number(V, F, np.ascontiguousarray(points, float)) > 0.5


def test_inlet_opens_on_wetted_annulus(reference):
    spec, _, fixator = reference
    label = fixator.ports["inlet"]
    ring = next(p for p in fixator.printed_parts if p.ring == label and p.role.startswith("ring"))
    assert label == "+x#0"
    half = spec.size / 2
    # a dense grid just behind the wetted face: the points outside the material there are the channel opening
    u, v = np.meshgrid(np.linspace(-26, 26, 261), np.linspace(-26, 26, 261))
    r = np.hypot(u, v)
    band = (r > 20.5) & (r < 24.5)
    pts = np.c_[np.full(band.sum(), half + 0.2), u[band], v[band]]
    hole = ~_inside(ring.mesh, pts)
    assert 10 < hole.sum() < 200, hole.sum()  # a ~1.5 mm channel, not a slot
    centre = pts[hole][:, 1:].mean(axis=0)
    assert 20.0 < np.linalg.norm(centre) < 25.0
    other = next(p for p in fixator.printed_parts if p.ring == "-x#0" and p.role.startswith("ring"))
    pts_other = pts * np.array([-1, 1, 1])
    assert _inside(other.mesh, pts_other).all()  # rings without the inlet have a closed annulus


def test_bill_of_materials(reference):
    bom = reference[2].bom
    kinds = {row.kind for row in bom}
    assert {"printed", "fastener", "o-ring", "fitting"} <= kinds
    screws = [row for row in bom if "screw" in row.part]
    assert screws and all(row.part.startswith("M3x") for row in screws)
    inserts = [row for row in bom if "insert" in row.part]
    assert inserts[0].quantity == sum(row.quantity for row in screws)
    orings = [row for row in bom if row.kind == "o-ring"]
    assert orings and all(row.part.startswith("O-ring AS568-2") and "3.53" in row.part for row in orings)  # fdm: 3.53 cord


# --- outputs ---------------------------------------------------------------------------------------------------

def test_outputs_written_and_reproducible(outputs):
    first, second = outputs
    names = {p.name for p in first}
    assert {"fixator.step", "bom.csv", "bom.md", "fixator.json"} <= names
    assert any(n.endswith(".stl") for n in names) and any(n.endswith(".3mf") for n in names)
    for a, b in zip(first, second, strict=True):
        assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest(), a.name


def test_step_reimports_with_names(outputs, reference):
    import build123d as bd

    step = next(p for p in outputs[0] if p.name == "fixator.step")
    compound = bd.import_step(str(step))
    labels = {child.label: child for child in compound.children}
    for part in reference[2].parts:
        assert part.name in labels
        assert all(s.is_valid for s in labels[part.name].solids())
    liquid = labels["liquid_body"].solids()  # issue 12 item 7: a valid solid holding the solution's volume
    assert liquid and all(s.is_valid for s in liquid)
    assert sum(s.volume for s in liquid) == pytest.approx(reference[1].volume, rel=0.01)


def test_stl_and_3mf_reimport_watertight(outputs):
    import lib3mf

    wrapper = lib3mf.get_wrapper()
    for path in outputs[0]:
        if path.suffix == ".stl":
            mesh = trimesh.load(path)
            assert mesh.is_watertight and mesh.volume > 0, path.name
        elif path.suffix == ".3mf":
            model = wrapper.CreateModel()
            model.QueryReader("3mf").ReadFromFile(str(path))
            objects = model.GetMeshObjects()
            assert objects.MoveNext()
            assert objects.GetCurrentMeshObject().IsManifoldAndOriented(), path.name


# --- the checks catch faults -----------------------------------------------------------------------------------

def _extra_part(name, solid):
    from fixators.build import to_mesh
    from fixators.model import FixatorPart

    return FixatorPart(name=name, material="PETG", color=(1, 0, 0), printed=True, solid=solid, mesh=to_mesh(solid, 0.1),
                       role="strut")


def _layout(spec, **fixator):
    from fixators.layout import plan_layout

    return plan_layout(spec, PrinterConfig().settings(), FixatorConfig(**fixator))


def test_clearance_catches_strut_through_liquid(reference):
    import build123d as bd

    from fixators.build import check_parts

    spec, liquid, _ = reference
    # a strut from the +x+y cube edge diagonally through the shell wall towards the centre
    strut = bd.Pos(22, 22, 0) * bd.Rot(0, 0, 45) * bd.Box(40, 6, 6)
    checks = check_parts((_extra_part("strut", strut),), _layout(spec), liquid)
    assert not checks.clearance_ok
    assert checks.clearance_min_mm < 0
    message = next(p for p in checks.problems if p.startswith("strut"))
    assert "cuts into the liquid" in message
    where = np.array(checks.clearance_where)
    assert np.all(where >= np.array([0.0, 0.0, -3.1]) - 1e-6) and np.linalg.norm(where[:2]) < 45


def test_clearance_catches_frame_too_close_to_a_full_body(reference):
    import fixators

    spec = reference[0]
    filled = standin_liquid(spec, filled=True)  # liquid up to 0.8 mm below every face plane
    config = FixatorConfig(clearance_margin_mm=3.0, pin_zone_mm=0.5)
    fixator = fixators.build_fixator(spec, filled, config=config, held_faces=[Face.PZ])
    problems = [p for p in fixator.checks.problems if "liquid" in p]
    assert problems and "at (" in problems[0]
    assert fixator.checks.clearance_min_mm < 3.0


def test_wall_check_catches_thin_wall(reference):
    import build123d as bd

    from fixators.build import check_parts

    spec, liquid, _ = reference
    plate = bd.Pos(0, 0, 80) * bd.Box(30, 30, 0.6)
    checks = check_parts((_extra_part("thin_plate", plate),), _layout(spec), liquid)
    assert checks.wall_min_mm["thin_plate"] == pytest.approx(0.6, abs=0.02)
    assert any(p.startswith("thin_plate: wall 0.60 mm < minimum 1.2 mm") for p in checks.problems)
    thick = bd.Pos(0, 0, 80) * bd.Box(30, 30, 2.0)
    assert check_parts((_extra_part("plate", thick),), _layout(spec), liquid).wall_min_mm["plate"] == pytest.approx(2.0, abs=0.02)


def test_build_volume_reports_axis(reference):
    from fixators.profiles import fits

    ok, why = fits((130.0, 130.0, 8.0), (100.0, 120.0, 250.0))
    assert not ok and "exceeds" in why and "mm along" in why
    assert fits((103.0, 8.0, 87.0), (220.0, 220.0, 250.0))[0]


# --- bad input -------------------------------------------------------------------------------------------------

def test_ring_too_close_to_edge():
    # allowed by the spec (edge_margin 0) but the seat hole and its wall would leave the panel
    spec = BrickSpec(size=80.0, volume=60000.0, edge_margin=0.0,
                     rings=[Ring(face="+x", center=(14.8, 0.0), r_in=20.0, r_out=25.0)])
    with pytest.raises(FixatorError, match=r"^rings\[0\]\.center: ring \+x#0 reaches 39\.8 mm .* ≤ 39\.1 mm"):
        _layout(spec)
    ok = BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face="+x", center=(14.0, 0.0), r_in=20.0, r_out=25.0)])
    assert _layout(ok).rings[0].label == "+x#0"


def test_port_on_face_without_ring():
    spec = BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in FACES[:5]])
    with pytest.raises(FixatorError, match=r"^fixator\.illumination_ring: no ring '-z#0'.*faces with rings"):
        _layout(spec, illumination_ring="-z#0")


def test_uv_source_too_large():
    with pytest.raises(FixatorError, match=r"^fixator\.uv_source_diameter_mm: 45 mm .* must be ≤ 39\.6 mm"):
        _layout(reference_spec(), uv_source_diameter_mm=45.0)


def test_ring_too_thin_for_inlet():
    spec = BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face="+x", r_in=20.0, r_out=22.5)])
    with pytest.raises(FixatorError, match=r"^fixator\.inlet_ring: "):
        _layout(spec)


def test_held_faces_variant_and_default_ports():
    spec = reference_spec()
    lay = _layout(spec)
    assert lay.ports["inlet"] == "+x#0" and lay.ports["illumination"] != lay.ports["inlet"]
    from fixators.layout import plan_layout

    only = plan_layout(spec, PrinterConfig().settings(), FixatorConfig(), held_faces=[Face.PX, Face.PY])
    assert {r.label for r in only.rings} == {"+x#0", "+y#0"}
    assert set(only.panel_faces) == {Face.PX, Face.PY}  # the other faces carry cured neighbours
    with pytest.raises(FixatorError, match="fixator.inlet_ring"):
        plan_layout(spec, PrinterConfig().settings(), FixatorConfig(inlet_ring="-z#0"), held_faces=[Face.PX])

"""Assembly: per-step collision and removal checks, plan outputs (plan.json/md, STEP, picture) and the plan stage."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

import assembly
from assembly.collisions import PartShape, check_steps
from bricks import BrickSpec
from bricks.faces import Face
from tests.test_assembly_helpers import fake_solve, reference

L = 80.0


def _bodies(plan, placements):
    by_name = {p.name: p for p in placements}
    bodies = {}
    for step in plan.steps:
        canon = by_name[step.brick].spec.canonical()[0]
        solution = fake_solve(canon)
        bodies.setdefault(step.canonical_key, (solution.vertices, solution.liquid_faces))
    return bodies


def _plates(plan, gap: float = 3.0, thickness: float = 4.0, lateral: float = 0.9):
    """A stand-in fixator per variant: one plate just outside each held face (variant frame)."""
    parts = {}
    for variant in plan.variants:
        shapes = []
        for face in variant.held_faces:
            n = np.array(face.normal, float)
            box = trimesh.creation.box(extents=np.where(n != 0, thickness, L * lateral))
            box.apply_translation(n * (L / 2 + gap + thickness / 2))
            shapes.append(PartShape(f"plate_{face.value}", box.vertices, box.faces, face))
        parts[variant.index] = shapes
    return parts


def test_plates_clear_in_every_layout():
    ref = reference()
    for placements in (assembly.line(ref, 4), assembly.grid(ref, 3, 3, 3), assembly.grid(ref, 4, 4, 1)):
        plan = assembly.plan(placements)
        report = check_steps(plan, _plates(plan), _bodies(plan, placements))
        assert report.checked and report.ok, report.message
        assert all(s.overlap_volume == 0.0 for s in report.steps)


def test_overlap_is_the_real_intersection():
    """A plate reaching into the cured neighbour's cell: the reported volume equals trimesh/manifold's own."""
    placements = assembly.line(reference(), 2)
    plan = assembly.plan(placements)
    parts = {}
    for variant in plan.variants:
        box = trimesh.creation.box(extents=(L + 60, L + 60, L + 60))  # a careless cage, 30 mm into every neighbour
        parts[variant.index] = [PartShape("cage", box.vertices, box.faces, variant.held_faces[0])]
    bodies = _bodies(plan, placements)
    report = check_steps(plan, parts, bodies)
    assert not report.ok and report.steps[0].ok and not report.steps[1].ok
    second = plan.steps[1]
    overlap = next(o for o in report.steps[1].overlaps if o.kind == "overlap")
    cured = plan.steps[0]
    V, F = bodies[cured.canonical_key]
    body = trimesh.Trimesh(np.asarray(V) @ np.array(cured.rotation.matrix, float), F)  # canonical -> brick frame
    body.apply_translation(np.array(cured.position) * L)
    cage = trimesh.creation.box(extents=(L + 60,) * 3)
    cage.apply_translation(np.array(second.position) * L)
    expected = body.intersection(cage, engine="manifold").volume
    assert overlap.volume == pytest.approx(expected, rel=1e-4)
    assert any("step 2" in line and "cage" in line for line in report.errors())


def test_removal_blocked_by_a_cured_brick_two_cells_ahead():
    """A U: the last brick's +x face is free, its neighbour cell empty, but the cell after that is cured — a part on
    +x cannot leave along +x. The in-place check alone would pass it."""
    ref = reference()
    cells = [(2, 0, 0), (2, 1, 0), (1, 1, 0), (0, 1, 0), (0, 0, 0)]
    placements = [assembly.Placement(f"u{i}", c, ref) for i, c in enumerate(cells)]
    plan = assembly.plan(placements, first_brick="u0")
    assert plan.steps[-1].brick == "u4" and Face.PX in plan.steps[-1].held_faces
    report = check_steps(plan, _plates(plan), _bodies(plan, placements))
    last = report.steps[-1]
    assert last.overlap_volume == 0.0
    assert any(o.kind == "removal" and o.brick == "u0" for o in last.overlaps), last.message
    assert "cannot be taken out" in " ".join(report.errors())


def test_missing_variant_is_not_checked():
    placements = assembly.line(reference(), 3)
    plan = assembly.plan(placements)
    report = check_steps(plan, {}, _bodies(plan, placements))
    assert not report.checked and not report.ok and "could not be checked" in report.message


def test_outputs_written_and_deterministic(tmp_path):
    placements = assembly.grid(reference(), 2, 2, 2)
    plan = assembly.plan(placements)
    volume = fake_solve(reference()).volume
    volumes = {p.name: volume for p in placements}
    a = assembly.write_outputs(tmp_path / "a", plan, placements, volumes=volumes, picture=True)
    b = assembly.write_outputs(tmp_path / "b", plan, placements, volumes=volumes, picture=True)
    assert [p.name for p in a] == ["plan.json", "plan.md", "build-order.png"]
    for pa, pb in zip(a, b, strict=True):
        assert pa.read_bytes() == pb.read_bytes(), pa.name
    data = json.loads((tmp_path / "a" / "plan.json").read_text())
    assert data["steps"][-1]["cumulative_volume_mm3"] == pytest.approx(8 * volume, rel=1e-9)
    step = data["steps"][1]
    assert step["fixator"] == f"steps/02-{step['brick']}" and len(step["rings"]) == 6
    assert set(step["ports"]) == {"inlet", "inflation", "illumination"} and step["against_cured"]
    md = (tmp_path / "a" / "plan.md").read_text()
    assert "| 1 | b_0_0_0 | (0,0,0) |" in md and "fewest fixator variants" in md


def test_step_file_holds_every_brick_as_its_own_solid(tmp_path):
    from assembly.step_export import read_step_solids

    placements = assembly.line(reference(), 3)
    plan = assembly.plan(placements)
    solution = fake_solve(reference())
    meshes = {p.name: (solution.vertices + np.array(p.position) * L, solution.liquid_faces) for p in placements}
    assembly.write_outputs(tmp_path, plan, placements, meshes=meshes, picture=False)
    solids = read_step_solids(tmp_path / "assembly.step")
    assert sorted(name for name, _, _ in solids) == sorted(p.name for p in placements)
    for _, volume, valid in solids:
        assert valid and volume == pytest.approx(solution.volume, rel=1e-6)


def test_port_rings_respect_requirements():
    """A brick whose +z ring is too small for the UV source: the plan puts the UV port elsewhere."""
    from assembly.planner import PortRequirements, choose_ports
    from bricks import Ring

    spec = BrickSpec(size=80.0, volume=6e4, rings=[Ring(face="+z", r_in=6.0, r_out=12.0),
                                                   Ring(face="+x", r_in=20.0, r_out=21.0),
                                                   Ring(face="-z", r_in=20.0, r_out=25.0)])
    ports = choose_ports(spec, [Face.PZ, Face.PX, Face.NZ], PortRequirements(illumination_min_r_in=8.0, inlet_min_width=4.0))
    assert ports.illumination == "+x#0"          # the first preferred face whose ring passes the UV source
    assert ports.inlet == "+z#0"                 # widest enough ring on another face (+x is 1 mm wide)
    assert ports.inflation == "-z#0"             # nothing on -x (opposite the UV port): a ring carrying no other port
    assert choose_ports(spec, [Face.PZ], PortRequirements(illumination_min_r_in=8.0)) is None


def test_bare_faces_against_cured_bricks_get_no_part():
    """Two bricks may touch on faces without rings (no bond): the later one still has a cured brick there, so the
    plan lists that face as against a cured brick and its variant gets no panel on it."""
    ref = reference()
    bare_py = reference(faces=("+x", "-x", "-y", "+z", "-z"))   # no ring on +y
    bare_my = reference(faces=("+x", "-x", "+y", "+z", "-z"))   # no ring on -y
    placements = [assembly.Placement("a", (0, 0, 0), bare_py), assembly.Placement("b", (1, 0, 0), ref),
                  assembly.Placement("c", (1, 1, 0), ref), assembly.Placement("d", (0, 1, 0), bare_my)]
    plan = assembly.plan(placements)
    facts = {s.brick: s for s in plan.steps}
    later = max(("a", "d"), key=lambda name: facts[name].index)
    bare = Face.PY if later == "a" else Face.NY
    step = facts[later]
    assert bare in step.against_cured and bare not in step.held_faces
    variant = plan.variants[step.variant]
    assert step.to_variant.face(bare) in variant.against_cured
    from fixators import FixatorConfig, PrinterConfig
    from fixators.layout import plan_layout

    canon = placements[[p.name for p in placements].index(later)].spec.canonical()[0]
    ports = FixatorConfig(inlet_ring=variant.ports.inlet, illumination_ring=variant.ports.illumination,
                          inflation_ring=variant.ports.inflation)
    layout = plan_layout(canon, PrinterConfig().settings(), ports, variant.held_faces, variant.against_cured)
    assert step.to_variant.face(bare) not in layout.panel_faces


def test_habitat_models_read_back(tmp_path):
    """habitat.glb / .obj: one node per brick named by step and brick, placed in mm, identical bytes each time."""
    from assembly.habitat_export import write_habitat_models

    placements = assembly.line(reference(), 3, axis="z")
    plan = assembly.plan(placements)
    solution = fake_solve(reference())
    bodies = [(s.index, s.brick, solution.vertices + np.array(s.position) * L, solution.liquid_faces) for s in plan.steps]
    first = write_habitat_models(tmp_path / "a", bodies)
    second = write_habitat_models(tmp_path / "b", list(reversed(bodies)))
    assert [p.read_bytes() for p in first] == [p.read_bytes() for p in second]
    scene = trimesh.load(tmp_path / "a" / "habitat.glb")
    names = sorted(scene.graph.nodes_geometry)
    assert names == [f"step{s.index:02d}-{s.brick}" for s in plan.steps]
    for step in plan.steps:
        mesh = scene.geometry[f"step{step.index:02d}-{step.brick}"]
        assert mesh.volume == pytest.approx(solution.volume, rel=1e-6)
        assert np.allclose(mesh.bounds.mean(axis=0), np.array(step.position) * L, atol=1.0)
    text = (tmp_path / "a" / "habitat.obj").read_text()
    assert [line[2:] for line in text.splitlines() if line.startswith("o ")] == names


def test_habitat_3dm_is_byte_identical_and_reads_back(tmp_path, monkeypatch):
    """habitat.3dm: the same bytes when written at another time (openNURBS stamps the clock: normalised), layers
    per type and step, parts on hidden layers, rhino3dm reads it back (mm, the shells' volumes)."""
    import time as clock

    import rhino3dm

    from assembly.rhino_export import HabitatBody, HabitatPart, habitat_3dm, normalise_3dm, write_habitat_3dm

    solution = fake_solve(reference())
    V, F = solution.vertices, solution.liquid_faces
    bodies = [HabitatBody(i + 1, name, "type 1 (k)", (i, 0, 0), V + np.array([i * L, 0, 0]), F)
              for i, name in enumerate("AB")]
    parts = [HabitatPart(1, "A", "panel_pz", V[:3] * 0.5, np.array([[0, 1, 2]]))]
    first = write_habitat_3dm(tmp_path, bodies, parts).read_bytes()
    clock.sleep(1.1)
    assert habitat_3dm(list(reversed(bodies)), parts) == first
    model = rhino3dm.File3dm.Read(str(tmp_path / "habitat.3dm"))
    assert str(model.Created) == "2000-01-01 00:00:00"
    assert model.Settings.ModelUnitSystem == rhino3dm.UnitSystem.Millimeters
    paths = [model.Layers[i].FullPath for i in range(len(model.Layers))]
    assert paths == ["bricks", "bricks::type 1 (k)", "bricks::type 1 (k)::step01-A", "bricks::type 1 (k)::step02-B",
                     "fixators", "fixators::step01-A fixator"]
    assert [model.Layers[i].Visible for i in range(len(paths))] == [True] * 4 + [False] * 2
    shells = [o for o in model.Objects if o.Attributes.GetUserString("brick") and not o.Attributes.GetUserString("part")]
    for obj, body in zip(shells, bodies):
        mesh = trimesh.Trimesh([[v.X, v.Y, v.Z] for v in obj.Geometry.Vertices],
                               [[f[0], f[1], f[2]] for f in obj.Geometry.Faces], process=False)
        assert mesh.volume == pytest.approx(solution.volume, rel=1e-6)
        assert obj.Attributes.GetUserString("position") == " ".join(map(str, body.position))
    with pytest.raises(ValueError, match="not a 3dm"):
        normalise_3dm(b"solid x")

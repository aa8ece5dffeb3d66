"""Assembly: collision check mechanism, outputs (plan.json/md, STEP, picture) and the plan stage."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

import assembly
from assembly import AssemblyConfig
from tests.test_assembly_helpers import fake_solve, reference

L = 80.0


def _solutions(placements):
    cache = assembly.SolutionCache(fake_solve)
    return {p.name: cache.get(p.spec) for p in placements}, cache


def plate_builder(placement, solution, held_faces):
    """A stand-in fixator cage: one plate just outside each held face (where no cured brick can be)."""
    meshes = []
    for face in held_faces:
        n = np.array(face.normal, float)
        extents = np.where(n != 0, 4.0, L * 0.9)
        box = trimesh.creation.box(extents=extents)
        box.apply_translation(n * (L / 2 + 3.0))
        meshes.append(box)
    return meshes


def cage_builder(placement, solution, held_faces):
    """A careless fixator: a box reaching 30 mm into every neighbouring cell (hits cured bodies)."""
    return plate_builder(placement, solution, held_faces) + [trimesh.creation.box(extents=(L + 60, L + 60, L + 60))]


def test_collision_check_clear_and_colliding():
    placements = assembly.grid(reference(), 3, 2, 1)
    plan = assembly.plan(placements)
    solutions, _ = _solutions(placements)
    clear = assembly.check_step_collisions(plan, placements, solutions, plate_builder)
    assert clear.checked and clear.ok and not clear.colliding
    assert all(s.overlap_volume == 0.0 for s in clear.steps)
    assert sum(s.cured_checked for s in clear.steps) == 0  # plates stay out of cured cells
    bad = assembly.check_step_collisions(plan, placements, solutions, cage_builder)
    assert bad.checked and not bad.ok
    assert [s.step for s in bad.steps if not s.overlaps] == [1]  # nothing cured at step 1
    for s in bad.steps[1:]:
        earlier = {x.brick for x in plan.steps[: s.step - 1]}
        assert s.overlap_volume > 0 and {o.brick for o in s.overlaps} <= earlier
    # the overlap volume is the real intersection: compare one with trimesh/manifold directly
    s2 = bad.steps[1]
    cured = plan.steps[0]
    body = trimesh.Trimesh(solutions[cured.brick].vertices, solutions[cured.brick].liquid_faces)
    body.apply_translation(np.array(cured.position) * L)
    cage = trimesh.creation.box(extents=(L + 60,) * 3)
    cage.apply_translation(np.array(plan.steps[1].position) * L)
    expected = body.intersection(cage, engine="manifold").volume
    assert s2.overlaps[-1].volume == pytest.approx(expected, rel=1e-4)


def test_no_builder_says_not_checked():
    placements = assembly.line(reference(), 3)
    plan = assembly.plan(placements)
    report = assembly.check_step_collisions(plan, placements, _solutions(placements)[0], None)
    assert not report.checked and not report.ok and "not checked" in report.message


@pytest.mark.parametrize("layout", ["line", "grid", "shell"])
def test_every_example_step_passes_collision_check(layout):
    ref = reference()
    placements = {"line": assembly.line(ref, 4), "grid": assembly.grid(ref, 3, 3, 3),
                  "shell": assembly.hollow_shell(ref, 3, 3, 3)}[layout]
    plan = assembly.plan(placements)
    report = assembly.check_step_collisions(plan, placements, _solutions(placements)[0], plate_builder)
    assert report.ok, report.message


def test_outputs_written_and_deterministic(tmp_path):
    placements = assembly.grid(reference(), 2, 2, 2)
    plan = assembly.plan(placements)
    solutions, cache = _solutions(placements)
    collisions = assembly.check_step_collisions(plan, placements, solutions, plate_builder)
    fixators = {p.name: plate_builder(p, None, plan.step_of(p.name).held_faces) for p in placements[:1]}
    a = assembly.write_outputs(tmp_path / "a", plan, placements, solutions, fixators, collisions=collisions)
    b = assembly.write_outputs(tmp_path / "b", plan, placements, solutions, fixators, collisions=collisions)
    assert [p.name for p in a] == ["plan.json", "plan.md", "assembly.step", "build-order.png"]
    for pa, pb in zip(a, b, strict=True):
        assert pa.read_bytes() == pb.read_bytes(), pa.name
    data = json.loads((tmp_path / "a" / "plan.json").read_text())
    volume = solutions[placements[0].name].volume
    assert data["steps"][-1]["cumulative_volume_mm3"] == pytest.approx(8 * volume, rel=1e-9)
    assert data["collisions"]["ok"] is True and len(data["steps"]) == 8
    md = (tmp_path / "a" / "plan.md").read_text()
    assert "| 1 | b_0_0_0 | (0,0,0) |" in md and "fewest fixator variants" in md
    step = (tmp_path / "a" / "assembly.step").read_text()
    assert "2000-01-01T00:00:00" in step
    for p in placements:
        assert f"'{p.name}'" in step
    assert "step1-b_0_0_0-fixator0" in step
    assert cache.solves == 1


def test_step_file_round_trip(tmp_path):
    build123d = pytest.importorskip("build123d")
    placements = assembly.line(reference(), 2)
    plan = assembly.plan(placements)
    solutions, _ = _solutions(placements)
    assembly.write_outputs(tmp_path, plan, placements, solutions, picture=False)
    shape = build123d.import_step(str(tmp_path / "assembly.step"))
    solids = shape.solids()
    assert len(solids) == 2
    assert sorted(round(s.center().X) for s in solids) == [0, 80]
    assert solids[0].volume == pytest.approx(solutions["b_0_0_0"].volume, rel=1e-6)


# --------------------------------------------------------------------------------------------- stage


def _context(tmp_path, bricks, assembly_config=None, solutions=None, raw=None):
    from liquifab.stages import Context

    project = SimpleNamespace(bricks=tuple(bricks), assembly=assembly_config, raw=raw if raw is not None else {"bricks": []},
                              printer=None, fixator=None)
    cache = {"solutions": solutions or {}}
    return Context(project=project, out_dir=tmp_path, console=None, cache=cache)


def test_stage_explicit_and_generated(tmp_path, monkeypatch):
    from liquifab.stages.plan import STAGE

    monkeypatch.setattr("liquifab.stages.plan._fixator_builder", lambda project, console: (None, "fixators not available"))
    assert STAGE.name == "plan" and STAGE.requires == ("solve",)
    placements = assembly.line(reference(), 3)
    solutions, _ = _solutions(placements)
    report = STAGE.run(_context(tmp_path / "x", placements, None, solutions))
    assert report.ok and set(report.files) == {"plan.json", "plan.md", "assembly.step", "build-order.png"}
    assert report.summary["bricks"] == 3 and "not checked" in report.summary["collision check"]
    # generated grid from one solved brick: the solution is reused through the canonical form
    brick = assembly.Placement("ref", (0, 0, 0), reference())
    cfg = AssemblyConfig(layout="grid", shape=(2, 2, 1), brick_types=[{"brick": "ref", "rotation": (1, 0, 0)}])
    report = STAGE.run(_context(tmp_path / "g", [brick], cfg, {"ref": fake_solve(reference())}))
    data = json.loads((tmp_path / "g" / "plan.json").read_text())
    assert report.ok and data["bricks"] == 4 and data["total_polymer_volume_mm3"] is not None
    # a single brick without [[bricks]]: skipped
    report = STAGE.run(_context(tmp_path / "s", [brick], None, {}, raw={"brick": {}}))
    assert report.files == () and "skipped" in report.message


def test_stage_rejects_incompatible(tmp_path, monkeypatch):
    from liquifab.stages import StageError
    from liquifab.stages.plan import STAGE

    bad = [assembly.Placement("a", (0, 0, 0), reference()),
           assembly.Placement("b", (1, 0, 0), reference(faces=("+x", "+y", "-y", "+z", "-z")))]
    with pytest.raises(StageError, match=r"'a' \(0,0,0\) \+x and 'b' \(1,0,0\) -x"):
        STAGE.run(_context(tmp_path, bad))
    assert not any(Path(tmp_path).glob("*"))

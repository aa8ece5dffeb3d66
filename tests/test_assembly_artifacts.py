"""Issue 11 end to end: build real assemblies (coarse solves) and let an independent checker read only the
written files — plan.json, placement.json, the part STLs, the solution meshes, rig.gcode, assembly.step — and
hold them against each other and against geometry (``tests/output_checker.py`` imports none of our packages).

Runs in the default ``make test``: the small-assembly example, a 1×1×3 tower and a 2×2×2 block. A deliberately
wrong plan (a port moved onto the face against a cured brick, a part moved into a cured body) must fail it.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.output_checker import check_output

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
COARSE = "\n[solver]\nedge_length_mm = 8.0\n"
"""One 8 mm level per brick: the real solver at its coarsest mesh (seconds), enough for the geometry checks."""

REFERENCE_GRID = """
[[bricks]]
name = "ref"
position = [0, 0, 0]
size = 80.0
volume = 60000.0
[[bricks.rings]]
face = "all"
r_in = 20.0
r_out = 25.0

[assembly]
layout = "grid"
shape = {shape}
brick_types = [{{ brick = "ref" }}]
"""


def _build(folder: Path, name: str, text: str) -> Path:
    project = folder / f"{name}.toml"
    project.write_text(text, encoding="utf-8")
    out = folder / name
    run = subprocess.run([sys.executable, "-m", "liquifab", "build", str(project), "-o", str(out)],
                         capture_output=True, text=True, timeout=1500)
    assert run.returncode == 0, run.stderr[-3000:]
    return out


@pytest.fixture(scope="module")
def small_assembly(tmp_path_factory) -> Path:
    text = (EXAMPLES / "small-assembly.toml").read_text(encoding="utf-8") + COARSE
    return _build(tmp_path_factory.mktemp("small"), "small-assembly", text)


@pytest.mark.slow
def test_small_assembly_files_agree(small_assembly):
    assert check_output(small_assembly) == []
    plan = json.loads((small_assembly / "plan.json").read_text())
    b = next(s for s in plan["steps"] if s["brick"] == "B")
    assert b["against_cured"] == ["-x"] and "-x" not in b["held_faces"]
    assert all(not label.startswith("-x") for label in b["ports"].values())
    placement = json.loads((small_assembly / b["fixator"] / "placement.json").read_text())
    assert all(part["face"] != "-x" for part in placement["parts"])
    assert placement["checks"]["ok"] and placement["checks"]["cured_checked"] >= 1
    summary = (small_assembly / "habitat.md").read_text()
    assert f"2 shared faces, {2 * math.pi * (25.0 ** 2 - 20.0 ** 2):.0f} mm² in all" in summary  # two 20/25 annuli
    assert "| 2 | B |" in summary and "printed parts in all" in summary


@pytest.mark.slow
def test_tower_files_agree(tmp_path):
    out = _build(tmp_path, "tower", REFERENCE_GRID.format(shape="[1, 1, 3]") + COARSE)
    assert check_output(out) == []
    plan = json.loads((out / "plan.json").read_text())
    assert [s["against_cured"] for s in plan["steps"]][1:] == [["-z"], ["-z"]]  # each floor sits on the one below
    summary = (out / "summary.md").read_text()
    assert all(f"| {s['brick']} |" in summary for s in plan["steps"])       # every generated brick listed


@pytest.mark.slow
def test_block_files_agree(tmp_path):
    out = _build(tmp_path, "block", REFERENCE_GRID.format(shape="[2, 2, 2]") + COARSE)
    assert check_output(out) == []
    plan = json.loads((out / "plan.json").read_text())
    assert len(plan["steps"]) == 8 and len(list((out / "steps").iterdir())) == 8
    variants = {s["fixator_variant"] for s in plan["steps"]}
    assert {p.name for p in (out / "fixators").iterdir() if p.is_dir()} == {f"v{v}" for v in variants}


@pytest.mark.slow
def test_checker_fails_on_a_wrong_plan(small_assembly, tmp_path):
    """The checker is not a rubber stamp: the same files with one fact broken are refused."""
    wrong = tmp_path / "wrong-port"
    shutil.copytree(small_assembly, wrong)
    plan = json.loads((wrong / "plan.json").read_text())
    step = next(s for s in plan["steps"] if s["brick"] == "B")
    step["ports"]["inlet"] = "-x#0"  # the ring shared with the cured brick A
    (wrong / "plan.json").write_text(json.dumps(plan, indent=1, sort_keys=True))
    problems = check_output(wrong)
    assert any("-x#0" in p for p in problems), problems

    moved = tmp_path / "moved-part"
    shutil.copytree(small_assembly, moved)
    placement_file = moved / step["fixator"] / "placement.json"
    placement = json.loads(placement_file.read_text())
    part = next(p for p in placement["parts"] if p["face"] == "+z" and p["ring"])
    part["world_transform"][0][3] -= 80.0  # onto A's +z ring, one cell over ...
    part["world_transform"][2][3] -= 5.0   # ... and 5 mm down into A's cured body
    placement_file.write_text(json.dumps(placement, indent=1, sort_keys=True))
    problems = check_output(moved)
    assert any(part["name"] in p for p in problems), problems


@pytest.mark.slow
def test_rig_program_command_writes_the_build_s_program(small_assembly, tmp_path):
    """Issue 19: the rig stage reads its ports from the plan whichever command runs it, so `liquifab rig program`
    and `liquifab build` write the same rig.gcode."""
    project = tmp_path / "small-assembly.toml"
    project.write_text((EXAMPLES / "small-assembly.toml").read_text(encoding="utf-8") + COARSE, encoding="utf-8")
    out = tmp_path / "rig-only"
    run = subprocess.run([sys.executable, "-m", "liquifab", "rig", "program", str(project), "-o", str(out)],
                         capture_output=True, text=True, timeout=1500)
    assert run.returncode == 0, run.stderr[-3000:]
    assert (out / "rig.gcode").read_bytes() == (small_assembly / "rig.gcode").read_bytes()
    assert "; liquifab:ports" in (out / "rig.gcode").read_text()


@pytest.mark.slow
def test_habitat_3d_view_has_a_step_slider_and_draws(small_assembly, tmp_path):
    from tests.test_report import _chromium, _viewer_status

    page = (small_assembly / "report.html").read_text(encoding="utf-8")
    assert 'id="viewer-step" min="1" max="3"' in page and '"step":3' in page
    browser = _chromium()
    if browser is None:
        pytest.skip("chromium is not installed (CI installs it: .ci/run)")
    status, log = _viewer_status(browser, small_assembly / "report.html", tmp_path / "profile")
    assert status.startswith("drew ") and int(status.split()[1]) > 3000 and "Uncaught" not in log, status


@pytest.mark.slow
def test_habitat_3dm_reads_back_in_rhino3dm_and_agrees_with_the_solutions(small_assembly):
    """habitat.3dm read by McNeel's rhino3dm: mm, one shell per step on ``bricks::<type>::step<NN>-<brick>`` with the
    step's solution volume (the 3dm mesh is reduced: kept to 0.5 %) inside its cube, and every part listed in the
    step's placement.json on the step's hidden fixator layer, where the part file put by its world_transform is."""
    import rhino3dm

    from tests.output_checker import apply, load_body, parse_transform, read_output, volume_and_centroid

    model = rhino3dm.File3dm.Read(str(small_assembly / "habitat.3dm"))
    assert model.Settings.ModelUnitSystem == rhino3dm.UnitSystem.Millimeters
    layers = {i: model.Layers[i] for i in range(len(model.Layers))}
    out, problems = read_output(small_assembly)
    assert problems == []
    objects: dict[str, list] = {}
    for obj in model.Objects:
        objects.setdefault(layers[obj.Attributes.LayerIndex].FullPath, []).append(obj)
    for step in out.steps:
        name = f"step{step.number:02d}-{step.brick}"
        (shell_layer,) = [p for p in objects if p.startswith("bricks::type ") and p.endswith("::" + name)]
        (shell,) = objects[shell_layer]
        vertices = np.array([[v.X, v.Y, v.Z] for v in shell.Geometry.Vertices])
        faces = np.array([[f[0], f[1], f[2]] for f in shell.Geometry.Faces])
        volume, centroid = volume_and_centroid(vertices, faces)
        body, why = load_body(small_assembly, step)
        assert body is not None, why
        assert volume == pytest.approx(body.volume, rel=5e-3)
        assert np.abs(centroid - np.array(step.position) * out.size).max() < out.size / 2
        assert shell.Attributes.GetUserString("step") == str(step.number)
        placement = json.loads((small_assembly / step.fixator / "placement.json").read_text())
        fixator_layer = f"fixators::{name} fixator"
        parts = {o.Attributes.GetUserString("part"): o for o in objects[fixator_layer]}
        assert not next(layers[i] for i in layers if layers[i].FullPath == fixator_layer).Visible
        assert sorted(parts) == sorted(p["name"] for p in placement["parts"])
        for part in placement["parts"]:
            matrix, why = parse_transform(part["world_transform"], part["name"])
            assert matrix is not None, why
            mesh_or_why = out.part_mesh(small_assembly / part["file"])
            assert not isinstance(mesh_or_why, str), mesh_or_why
            file_vertices, _ = mesh_or_why
            placed = apply(matrix, file_vertices)
            mesh = parts[part["name"]].Geometry
            rhino = np.array([[v.X, v.Y, v.Z] for v in mesh.Vertices])
            # the STL holds float32 (7 digits: ~1e-5 mm at 100 mm); measured 1.5e-6 mm
            assert np.allclose(rhino.min(axis=0), placed.min(axis=0), atol=1e-4)
            assert np.allclose(rhino.max(axis=0), placed.max(axis=0), atol=1e-4)

"""The solve stage end to end: bricks to solutions, named volumes, files, bad input (coarse meshes)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from bricks import BrickSpec, Ring
from liquifab.solving import SolveError, solve_brick, write_solution
from solver import INNER, OUTER, WETTED, SolverSettings
from solver.io import read_ply_vertices

COARSE = SolverSettings(edge_length_mm=8.0)  # one level (edge 8 mm): fast, for behaviour, not accuracy
SIX = ("+x", "-x", "+y", "-y", "+z", "-z")
REFERENCE_RINGS = [Ring(face=f, r_in=20.0, r_out=25.0) for f in SIX]
LIQUIFAB = [sys.executable, "-m", "liquifab"]

PROJECT = """
[brick]
size = 80.0
model = "shell"
volume = {volume}
[[brick.rings]]
face = "all"
r_in = 20.0
r_out = 25.0
[solver]
edge_length_mm = 8.0
"""


@pytest.fixture(scope="module")
def reference():
    return solve_brick(BrickSpec(size=80.0, volume=60000.0, rings=REFERENCE_RINGS), COARSE)


def test_reference_shell_is_a_closed_genus_five_body(reference):
    assert reference.converged, reference.reason
    body = trimesh.Trimesh(reference.vertices, reference.faces, process=False)
    assert body.is_watertight and body.is_winding_consistent
    assert body.euler_number == 2 - 2 * 5  # six rings: a thickened Schwarz P unit, genus 5
    assert set(np.unique(reference.face_labels)) == {OUTER, INNER, WETTED}


def test_reference_shell_numbers_are_consistent(reference):
    assert reference.volume == pytest.approx(60000.0, rel=1e-9)
    assert reference.area_outer + reference.area_inner == pytest.approx(reference.area, rel=1e-9)
    # the wall is thinner than the ring (5 mm) away from it and never crossed
    assert 0 < reference.thickness_min < reference.thickness_mean < reference.thickness_max <= 5.0 + 1e-6
    # 60 ml is below the zero-pressure volume: the surfaces curve into the liquid on average
    assert reference.mean_curvature < 0
    assert 0 < reference.inflation_volume < 80.0**3
    # equilibrium: every free vertex carries the same H (the volume multiplier)
    assert reference.mean_curvature_spread < 1e-6 * abs(reference.mean_curvature) + 1e-9


def test_every_pinned_circle_vertex_is_on_its_circle(reference):
    # outer-surface vertices touching the wetted annuli lie at r_out = 25 mm from their face centre
    outer = np.unique(reference.faces[reference.face_labels == OUTER])
    wetted = np.unique(reference.faces[reference.face_labels == WETTED])
    rim = np.intersect1d(outer, wetted)
    points = reference.vertices[rim]
    axis = np.argmax(np.abs(points), axis=1)
    in_plane = points.copy()
    in_plane[np.arange(len(points)), axis] = 0.0
    radius = np.linalg.norm(in_plane, axis=1)
    assert np.all(np.isclose(np.abs(points[np.arange(len(points)), axis]), 40.0, atol=1e-9))
    assert np.allclose(radius, 25.0, atol=1e-9)


def test_zero_pressure_volume_gives_minimal_surfaces():
    result = solve_brick(BrickSpec(size=80.0, volume="zero-pressure", rings=REFERENCE_RINGS), COARSE)
    assert result.converged, result.reason
    assert result.mean_curvature == 0.0
    finite = np.isfinite(result.vertex_mean_curvature)
    # per-vertex H of a discrete minimal surface: zero to the convergence tolerance (relative to 1/size)
    assert np.abs(result.vertex_mean_curvature[finite]).max() < 1e-6 / 80.0
    assert result.volume > 60000.0  # more liquid than the 60 ml prototype, whose H is negative


def test_volume_below_closing_is_refused_with_the_closing_volume():
    with pytest.raises(SolveError, match=r"below the closing volume.*closing volume is about \d+ mm³"):
        solve_brick(BrickSpec(size=80.0, volume=5000.0, rings=REFERENCE_RINGS), COARSE)


@pytest.fixture(scope="module")
def cli_output(tmp_path_factory):
    """One run of ``liquifab rig program`` (it runs the solve stage first) on the coarse reference brick."""
    base = tmp_path_factory.mktemp("cli")
    project = base / "brick.toml"
    project.write_text(PROJECT.format(volume=60000.0))
    out = base / "out"
    run = subprocess.run([*LIQUIFAB, "rig", "program", str(project), "-o", str(out)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return out


def test_cli_solve_writes_solution_files(cli_output, reference, tmp_path):
    out = cli_output
    summary = json.loads((out / "solution.json").read_text())
    for key in ("converged", "reason", "area_mm2", "area_outer_mm2", "area_inner_mm2", "volume_mm3",
                "mean_curvature_per_mm", "inflation_volume_mm3", "thickness_min_mm", "thickness_max_mm",
                "thickness_mean_mm", "vertices", "faces", "seconds"):
        assert key in summary, key
    assert summary["converged"] is True
    V, F, scalars = read_ply_vertices(out / "solution.ply")
    assert len(V) == summary["vertices"] and len(F) == summary["faces"]
    assert set(scalars) == {"mean_curvature", "thickness"}
    stl = trimesh.load(out / "solution.stl")
    assert stl.is_watertight
    assert stl.volume == pytest.approx(summary["volume_mm3"], rel=1e-6)
    # reproducible: the solve in this process (same input) gives the same mesh bytes as the CLI's
    spec = BrickSpec(size=80.0, volume=60000.0, rings=REFERENCE_RINGS)
    write_solution(tmp_path, reference, spec)
    for name in ("solution.ply", "solution.stl"):
        assert (out / name).read_bytes() == (tmp_path / name).read_bytes()


def test_cli_solve_below_closing_exits_1_and_writes_nothing(tmp_path):
    project = tmp_path / "brick.toml"
    project.write_text(PROJECT.format(volume=5000.0))
    out = tmp_path / "out"
    run = subprocess.run([*LIQUIFAB, "solve", str(project), "-o", str(out)], capture_output=True, text=True)
    assert run.returncode == 1
    assert "closing volume" in run.stderr and "Traceback" not in run.stderr
    assert not out.exists()


def test_rig_stage_takes_its_numbers_from_the_solution(cli_output):
    out = cli_output
    summary = json.loads((out / "solution.json").read_text())
    sheet = (out / "rig.md").read_text()
    assert f"| polymer volume | {summary['volume_mm3'] / 1000:.4f} | ml |" in sheet
    assert f"| inflation volume | {summary['inflation_volume_mm3'] / 1000:.4f} | ml |" in sheet
    assert Path(out / "rig.gcode").read_text().count("M760") == 6  # one puncture per ring membrane


@pytest.mark.slow
def test_a_solve_that_does_not_converge_is_written_with_pictures_and_marked_failed(tmp_path):
    """Issue 15: three rings on +x +y +z at 60 ml pinch off. The run still writes solution.json (converged: false
    and why), the last mesh and the report's pictures, marks solve FAILED, skips what needs a converged body, and
    exits with 1."""
    import json
    import subprocess
    import sys

    project = tmp_path / "three.toml"
    project.write_text('[brick]\nsize = 80.0\nvolume = 60000.0\n[[brick.rings]]\nface = ["+x", "+y", "+z"]\n'
                       'r_in = 20.0\nr_out = 25.0\n[solver]\nedge_length_mm = 8.0\n')
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "liquifab", "build", str(project), "-o", str(out)],
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 1 and "stage solve failed" in run.stderr
    solution = json.loads((out / "solution.json").read_text())
    assert solution["converged"] is False and "pinches off" in solution["reason"]
    assert (out / "solution.ply").is_file() and (out / "thickness.png").is_file() and (out / "report.html").is_file()
    summary = json.loads((out / "summary.json").read_text())
    status = {s["name"]: (s["ok"], s["skipped"]) for s in summary["stages"]}
    assert status["solve"] == (False, False) and status["fixator"] == (False, True) and status["report"][0]

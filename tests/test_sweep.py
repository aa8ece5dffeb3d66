"""``liquifab sweep``: ranges, swept specs, the CSV/JSON/plot outputs (fake solves), and one real solve."""

from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from bricks import BrickSpec, Ring
from liquifab import cli
from liquifab.report import sweep as S

runner = CliRunner()
SPEC = BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=20.0, r_out=25.0)
                                                   for f in ("+x", "-x", "+y", "-y", "+z", "-z")])


def test_parse_range():
    assert S.parse_range("10:20:3", "--volume") == [10.0, 15.0, 20.0]
    assert S.parse_range("5:5:1", "--radius") == [5.0]
    for bad in ("10:20", "a:b:3", "10:20:0", "-1:5:2", "1:2:1000", "1:inf:2"):
        with pytest.raises(ValueError, match="--volume"):
            S.parse_range(bad, "--volume")


def test_spec_at_keeps_ring_thickness():
    spec = S.spec_at(SPEC, "radius", 28.0)
    assert all(r.r_out == 28.0 and r.r_in == 23.0 for r in spec.rings)
    assert S.spec_at(SPEC, "volume", 50000.0).volume == 50000.0
    with pytest.raises(ValueError, match="--radius 50"):
        S.spec_at(SPEC, "radius", 50.0)
    with pytest.raises(ValueError, match="no inner radius"):
        S.spec_at(SPEC, "radius", 4.0)


def _fake_solution(spec):
    V = float(spec.volume)
    return SimpleNamespace(converged=True, reason="converged (fake)", volume=V, thickness_min=V / 20000.0,
                           thickness_max=V / 10000.0, thickness_mean=V / 15000.0, mean_curvature=(V - 60000.0) * 1e-7,
                           area=30000.0, area_outer=15000.0, area_inner=15000.0, mean_curvature_spread=0.0,
                           inflation_volume=1.0, stable=True, vertices=np.zeros((4, 3)), faces=np.zeros((2, 3), int),
                           iterations=7, seconds=0.1, levels=(), target_volume=V, named_volumes={})


def test_sweep_outputs_with_fake_solves(monkeypatch, tmp_path):
    import liquifab.solving as solving

    def fake_solve(spec, settings=None, **_):
        if spec.volume < 45000:
            raise solving.SolveError("volume: below the closing volume (fake)")
        return _fake_solution(spec)

    monkeypatch.setattr(solving, "solve_brick", fake_solve)
    monkeypatch.setattr(S, "named_volumes", lambda spec, settings: {"closing volume": 47000.0, "uniform volume": 66000.0})
    seen = []
    result = S.run_sweep(SPEC, None, "volume", [40000.0, 60000.0, 80000.0], progress=lambda k, v, row: seen.append(k))
    assert seen == [0, 0, 1, 1, 2, 2]
    assert [r["converged"] for r in result.rows] == [False, True, True]
    assert "closing" in result.rows[0]["reason"]
    assert result.marks == {"closing volume": 47000.0, "uniform volume": 66000.0}
    paths = S.write_sweep(tmp_path, result, source="test")
    rows = list(csv.DictReader((tmp_path / "sweep.csv").open()))
    assert [float(r["value"]) for r in rows] == [40000.0, 60000.0, 80000.0]
    assert rows[1]["thickness_min_mm"] == "3" and rows[0]["thickness_min_mm"] == ""
    assert rows[2]["mean_curvature_per_mm"] == "0.002"
    data = json.loads((tmp_path / "sweep.json").read_text())
    assert data["marks"]["uniform volume"] == 66000.0
    image = np.asarray(Image.open(paths[2]).convert("RGB"), float)
    assert image.std() > 10.0
    # marks are only looked for in a volume sweep of a shell
    assert S.run_sweep(SPEC, None, "radius", [25.0]).marks == {}


def test_the_plot_is_served_from_the_cache_only_for_the_same_rows_and_marks(tmp_path, monkeypatch):
    """A second write of the same sweep takes ``sweep.png``'s bytes from the cache without drawing; other marks (or
    rows) are drawn again."""
    from liquifab.report import render
    from liquifab.result_cache import ResultCache

    rows = tuple({"parameter": "volume", "value": v, "converged": True, "reason": "", "volume_mm3": v,
                  "mean_curvature_per_mm": (v - 60000.0) * 1e-7, "thickness_min_mm": v / 20000.0,
                  "thickness_max_mm": v / 10000.0, "thickness_mean_mm": v / 15000.0} for v in (50000.0, 70000.0))
    result = S.SweepResult(parameter="volume", rows=rows, marks={"closing volume": 47000.0})
    cache = ResultCache(tmp_path / "cache")
    drawn = []
    real = render.sweep_plots
    monkeypatch.setattr(render, "sweep_plots", lambda *a, **k: drawn.append(1) or real(*a, **k))
    first = S.write_sweep(tmp_path / "a", result, cache=cache)[2].read_bytes()
    second = S.write_sweep(tmp_path / "b", result, cache=cache)[2].read_bytes()
    assert drawn == [1] and second == first and first.startswith(b"\x89PNG")
    other = S.SweepResult(parameter="volume", rows=rows, marks={"closing volume": 48000.0})
    third = S.write_sweep(tmp_path / "c", other, cache=cache)[2].read_bytes()
    assert drawn == [1, 1] and third != first
    assert S.write_sweep(tmp_path / "d", result)[2].read_bytes() == first and drawn == [1, 1, 1]  # no cache: drawn


def test_cli_sweep_errors(tmp_path):
    project = tmp_path / "p.toml"
    project.write_text('[brick]\nsize = 80.0\nvolume = 60000.0\n[[brick.rings]]\nface = "all"\nr_in = 20.0\nr_out = 25.0\n')
    for args in ((), ("--volume", "1:2:2", "--radius", "20:22:2"), ("--volume", "1:2"), ("--radius", "20:60:2")):
        result = runner.invoke(cli.app, ["sweep", str(project), "-o", str(tmp_path / "out"), *args])
        assert result.exit_code == 1, (args, result.output)
        assert result.output.count("\n") <= 1 and result.output.startswith("error:")
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_cli_sweep_solves(tmp_path):
    project = tmp_path / "p.toml"
    project.write_text('[brick]\nsize = 80.0\nvolume = 60000.0\n[[brick.rings]]\nface = "all"\nr_in = 20.0\n'
                       'r_out = 25.0\n[solver]\nedge_length_mm = 8.0\ntolerance = 0.01\n')
    result = runner.invoke(cli.app, ["sweep", str(project), "-o", str(tmp_path / "out"), "--volume", "70000:70000:1",
                                     "--no-marks"])
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader((tmp_path / "out" / "sweep.csv").open()))
    assert len(rows) == 1 and rows[0]["converged"] == "true"
    assert float(rows[0]["volume_mm3"]) == pytest.approx(70000.0, rel=1e-6)
    assert 0 < float(rows[0]["thickness_min_mm"]) < float(rows[0]["thickness_max_mm"])
    assert (tmp_path / "out" / "sweep.png").is_file()


@pytest.mark.slow
def test_named_volumes_of_the_reference_brick_bracket_its_60_ml():
    from solver import SolverSettings

    marks = S.named_volumes(SPEC, SolverSettings(edge_length_mm=8.0, tolerance=0.01))
    # the reference brick holds a closed shell at 60 ml, so its closing volume is below that; the most even
    # wall needs more liquid than the closing volume
    assert 0 < marks["closing volume"] < 60000.0 < 0.5 * 80.0**3
    assert marks["uniform volume"] > marks["closing volume"]

"""Issue 18 at the front door: the tolerance stage writes tolerance.md, the map and the response field; rig.md
carries the same answers; ``liquifab compare`` fits a scan's sag with the field.

The "scan" is an independent, full non-linear solve of the same brick with gravity (``[solver]
density_mismatch_kg_m3``), not the linear response the stage computed: the mismatch ``compare`` recovers from it
is held against the one that solve was given.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

BRICK = """
[brick]
size = 80.0
volume = 60000.0
[[brick.rings]]
face = "all"
r_in = 20.0
r_out = 25.0

[solver]
edge_length_mm = 8.0
interfacial_tension_mN_m = 20.0
"""
"""The reference brick at its coarsest mesh (one 8 mm level: seconds), the tension given so both solves use it."""

MISMATCH_KG_M3 = 0.3
"""The scan's density mismatch: a 0.7 mm sag at this size (2.35 mm per kg/m³), well inside the linear range."""
MISMATCH_RECOVERY_REL = 0.05
"""The fitted mismatch against the given one: the linear response misses the quadratic term (~2 % at 0.1 kg/m³,
measured; ∝ mismatch) and the coarse mesh's fit adds noise; 5 % holds both with room."""
EXPLAINED_MIN = 0.95
"""Fraction of the scan's deviation the fit must explain (measured 0.999 at 0.1 kg/m³)."""


def _liquifab(*args: str) -> subprocess.CompletedProcess:
    run = subprocess.run([sys.executable, "-m", "liquifab", *args], capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    return run


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("tolerance")
    (folder / "brick.toml").write_text(BRICK, encoding="utf-8")
    _liquifab("rig", "program", str(folder / "brick.toml"), "-o", str(folder / "out"))
    return folder


def test_tolerance_files_agree_with_rig_md_and_the_summary(built):
    out = built / "out"
    tolerance = (out / "tolerance.md").read_text(encoding="utf-8")
    rig = (out / "rig.md").read_text(encoding="utf-8")
    assert (out / "mismatch-brick.png").stat().st_size > 10_000
    assert "## Density matching and tolerances" in rig
    for line in tolerance.splitlines():
        if line.startswith(("- ", "| ")):
            assert line in rig, line
    per_kg = float(re.search(r"density mismatch: ([\d.]+) mm per kg/m³", tolerance).group(1))
    summary = json.loads((out / "summary.json").read_text())
    stage = next(s for s in summary["stages"] if s["name"] == "tolerance")
    assert stage["ok"] and not stage["skipped"]
    assert stage["summary"]["deviation per kg/m³ mismatch (mm)"] == pytest.approx(per_kg, rel=1e-3)
    assert "interfacial tension: 20 mN/m ([solver])" in tolerance


def test_compare_recovers_the_mismatch_of_a_full_gravity_solve(built):
    scan_project = built / "sagging.toml"
    scan_project.write_text(BRICK + f"density_mismatch_kg_m3 = {MISMATCH_KG_M3}\n", encoding="utf-8")
    _liquifab("solve", str(scan_project), "-o", str(built / "sagging"))
    scan = built / "sagging" / "solution.stl"
    _liquifab("compare", str(scan), "--model", str(built / "out"), "-o", str(built / "compared"))
    report = json.loads((built / "compared" / "compare.json").read_text())
    fit = report["density_mismatch"]
    assert fit["mismatch_kg_m3"] == pytest.approx(MISMATCH_KG_M3, rel=MISMATCH_RECOVERY_REL)
    assert fit["gravity_direction"][2] < -0.99  # [solver] gravity_direction defaults to −z
    assert fit["explained_fraction"] > EXPLAINED_MIN
    assert fit["rms_after_mm"] < 0.3 * fit["rms_before_mm"]

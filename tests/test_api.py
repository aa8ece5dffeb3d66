"""The Python API (issue 17 item 5): the same stages and typed results as the command, and the notebook example."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import liquifab
from bricks import LiquifabError

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.slow
def test_api_gives_the_command_s_results(tmp_path):
    job = liquifab.load(EXAMPLES / "reference-brick.toml").with_solver(edge_length_mm=8.0)
    assert job.check() == []
    plan = job.plan()                                   # needs the solve (volumes) and runs it once
    assert len(plan.steps) == 1 and plan.steps[0].ports.illumination == "+z#0"
    solutions = job.solve()
    assert solutions["brick"].converged and job.reports["solve"].ok
    fixators = job.fixators()
    assert list(fixators) == ["v0"] and fixators["v0"].checks.problems == ()
    out = job.write(tmp_path / "out")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] and {"solution.json", "fixator.step", "rig.gcode", "report.html"} <= set(summary["files"])
    solved = json.loads((out / "solution.json").read_text())
    assert solved["area_mm2"] == pytest.approx(solutions["brick"].area, rel=1e-12)


def test_api_errors_are_the_command_s(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[brick]\nsize = -1\n")
    with pytest.raises(LiquifabError, match="size"):
        liquifab.load(bad)
    with pytest.raises(LiquifabError, match="edge_length_mm"):
        liquifab.load(EXAMPLES / "reference-brick.toml").with_solver(edge_length_mm=-3.0)


@pytest.mark.slow
def test_notebook_example_runs(tmp_path):
    run = subprocess.run([sys.executable, str(EXAMPLES / "notebook.py"), str(tmp_path / "nb"), "8"],
                         capture_output=True, text=True, timeout=1500)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "step 2: B" in run.stdout and "problems: none" in run.stdout
    assert (tmp_path / "nb" / "plan.json").is_file() and (tmp_path / "nb" / "steps").is_dir()

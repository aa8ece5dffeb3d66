"""The plan of the small-assembly example on its real solutions: every step's fixator clears the cured
bricks (manifold3d booleans). Slow (three solves, one a named volume): runs when LIQUIFAB_E2E=1, as in CI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.slow
def test_small_assembly_every_step_clears_the_cured_bricks(tmp_path):
    if os.environ.get("LIQUIFAB_E2E") != "1":
        pytest.skip("end-to-end on the real solutions: set LIQUIFAB_E2E=1")
    out = tmp_path / "plan"
    run = subprocess.run([sys.executable, "-m", "liquifab", "plan", str(EXAMPLES / "small-assembly.toml"), "-o", str(out)],
                         capture_output=True, text=True, timeout=1800)
    assert run.returncode == 0, run.stderr
    plan = json.loads((out / "plan.json").read_text())
    collisions = plan["collisions"]
    assert collisions["checked"] and collisions["ok"], collisions
    assert [s["brick"] for s in collisions["steps"]] == ["A", "B", "C"]
    for step in collisions["steps"]:
        assert step["checked"] and step["overlap_volume_mm3"] == 0, step
    # each brick after the first attaches to a cured one
    assert all(step["cured_neighbours"] for step in plan["steps"][1:])

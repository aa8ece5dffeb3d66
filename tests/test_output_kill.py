"""Fault injection on the output folder (issue 15 item 7): a build killed with SIGKILL at any moment leaves the
output folder exactly as it was or exactly as a complete run makes it — never a mix — and the user's own files
in it survive either way."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

PROJECT = """[brick]
size = 80.0
volume = {volume}
[[brick.rings]]
face = "all"
r_in = 20.0
r_out = 25.0
[solver]
edge_length_mm = 8.0
"""

KILL_FRACTIONS = (0.05, 0.2, 0.4, 0.6, 0.75, 0.85, 0.92, 0.97, 1.0, 1.03)
"""When to kill, as fractions of a measured uninterrupted run: spread over the solve and dense near the end,
where the folder is committed."""


def snapshot(folder: Path) -> dict[str, str]:
    """Every file's hash; solution.json without its timing (the only byte that differs between equal runs)."""
    found = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        data = path.read_bytes()
        if path.name == "solution.json":
            content = json.loads(data)
            content.pop("seconds", None)
            data = json.dumps(content, sort_keys=True).encode()
        found[str(path.relative_to(folder))] = hashlib.sha256(data).hexdigest()
    return found


def build(project: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "liquifab", "build", str(project), "-o", str(out), "--only",
                             "solve,plan,rig"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


@pytest.mark.slow
def test_sigkill_leaves_the_old_or_the_complete_new_folder(tmp_path):
    old_project, new_project = tmp_path / "old.toml", tmp_path / "new.toml"
    old_project.write_text(PROJECT.format(volume=60000.0))
    new_project.write_text(PROJECT.format(volume=62000.0))
    old = tmp_path / "old"
    assert build(old_project, old).wait(timeout=600) == 0
    (old / "notes.txt").write_text("the user's own file")
    reference = tmp_path / "reference"
    shutil.copytree(old, reference)
    start = time.perf_counter()
    assert build(new_project, reference).wait(timeout=600) == 0
    duration = time.perf_counter() - start
    before, after = snapshot(old), snapshot(reference)
    assert before != after and "notes.txt" in after
    outcomes = []
    for k, fraction in enumerate(KILL_FRACTIONS):
        out = tmp_path / f"run{k}"
        shutil.copytree(old, out)
        process = build(new_project, out)
        time.sleep(fraction * duration)
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=60)
        state = snapshot(out)
        assert state in (before, after), f"killed at {fraction:.2f} × {duration:.1f} s: a mix of old and new files"
        outcomes.append("old" if state == before else "new")
    assert "old" in outcomes, outcomes  # the early kills did interrupt something
    # a later run cleans up the staging folders the killed runs left beside their output folders
    assert build(new_project, tmp_path / "run0").wait(timeout=600) == 0
    assert not [p.name for p in tmp_path.iterdir() if ".partial-" in p.name or ".old-" in p.name
                if p.name.startswith("run0")]

"""Atomic outputs: single files and staged output folders; deterministic summaries."""

from __future__ import annotations

import json
import os

import pytest

from liquifab.output import (
    render_summary_json,
    render_summary_md,
    staged_output,
    staging_dir_for,
    write_bytes_atomic,
    write_text_atomic,
)
from liquifab.project import loads_project
from liquifab.stages import StageReport
from tests.conftest import REFERENCE_TOML


def snapshot(directory):
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


def test_write_text_atomic_replaces_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "sub" / "a.txt"
    write_text_atomic(target, "one")
    write_text_atomic(target, "two ✓")
    assert target.read_text(encoding="utf-8") == "two ✓"
    assert [p.name for p in target.parent.iterdir()] == ["a.txt"]
    assert oct(target.stat().st_mode & 0o777) == oct(0o666 & ~_umask())
    write_bytes_atomic(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_write_atomic_failure_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "a.txt"
    target.write_text("old")

    def broken(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken)
    with pytest.raises(OSError):
        write_text_atomic(target, "new")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_staged_output_success_merges_into_existing_folder(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    (out / "replace.txt").write_text("old")
    with staged_output(out) as staging:
        assert staging == staging_dir_for(out) and staging.name == f"out.partial-{os.getpid()}"
        assert not (out / "new.txt").exists()  # nothing reaches DIR before the end
        (staging / "replace.txt").write_text("new")
        (staging / "new.txt").write_text("n")
        (staging / "parts").mkdir()
        (staging / "parts" / "ring.stl").write_text("solid")
        assert not (out / "new.txt").exists()
    assert snapshot(out) == {"keep.txt": b"mine", "replace.txt": b"new", "new.txt": b"n", "parts/ring.stl": b"solid"}
    assert not staging_dir_for(out).exists()


@pytest.mark.parametrize("exception", [RuntimeError("boom"), KeyboardInterrupt()])
def test_staged_output_failure_leaves_folder_untouched(tmp_path, exception):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    (out / "replace.txt").write_text("old")
    before = snapshot(out)
    with pytest.raises(type(exception)):
        with staged_output(out) as staging:
            (staging / "replace.txt").write_text("half")
            (staging / "new.txt").write_text("half")
            raise exception
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_staged_output_failure_creates_nothing(tmp_path):
    out = tmp_path / "deep" / "er" / "out"
    with pytest.raises(RuntimeError):
        with staged_output(out) as staging:
            (staging / "x").write_text("x")
            raise RuntimeError
    assert list(tmp_path.iterdir()) == []


def test_staged_output_creates_parents_on_success(tmp_path):
    out = tmp_path / "a" / "b"
    with staged_output(out) as staging:
        (staging / "x").write_text("x")
    assert snapshot(out) == {"x": b"x"}


def test_staged_output_removes_a_stale_staging_folder(tmp_path):
    out = tmp_path / "out"
    stale = staging_dir_for(out)
    stale.mkdir()
    (stale / "junk").write_text("old run")
    with staged_output(out) as staging:
        assert list(staging.iterdir()) == []
        (staging / "x").write_text("x")
    assert snapshot(out) == {"x": b"x"}


def test_output_path_that_is_a_file(tmp_path):
    path = tmp_path / "file"
    path.write_text("x")
    with pytest.raises(NotADirectoryError):
        with staged_output(path):
            pass


def test_a_folder_in_the_way_of_a_file_fails_before_any_move(tmp_path):
    out = tmp_path / "out"
    (out / "b.txt").mkdir(parents=True)
    (out / "a.txt").write_text("old")
    before = snapshot(out)
    with pytest.raises(IsADirectoryError):
        with staged_output(out) as staging:
            (staging / "a.txt").write_text("new")
            (staging / "b.txt").write_text("new")
    assert snapshot(out) == before


def test_summary_is_deterministic_and_complete():
    project = loads_project(REFERENCE_TOML, source="examples/ref.toml")
    reports = [("solve", StageReport(files=("solve/a.json",), summary={"area_mm2": 1234.5678, "nan": float("nan")})),
               ("fixator", StageReport(ok=False, message="margin too small"))]
    first = render_summary_json(project, reports, ["summary.md", "solve/a.json"])
    assert first == render_summary_json(project, reports, ["summary.md", "solve/a.json"])
    data = json.loads(first)
    assert data["project"] == "ref.toml" and data["ok"] is False and data["distinct_bricks"] == 1
    assert data["bricks"][0]["rings_per_face"] == {f: 1 for f in ("+x", "-x", "+y", "-y", "+z", "-z")}
    assert data["stages"][0]["summary"] == {"area_mm2": 1234.5678, "nan": None}
    assert data["files"] == ["solve/a.json", "summary.md"]
    markdown = render_summary_md(project, reports, ["summary.md"])
    assert "### solve — ok" in markdown and "### fixator — FAILED" in markdown and "margin too small" in markdown
    assert "| area_mm2 | 1234.57 |" in markdown
    assert markdown == render_summary_md(project, reports, ["summary.md"])

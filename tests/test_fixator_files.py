"""``fixators.files``: a file is replaced whole or left as it was, and no temporary file stays behind."""

from __future__ import annotations

import stat

import pytest

from fixators.files import OUTPUT_FILE_MODE, atomic_path, atomic_write


def test_atomic_write_replaces_the_file_whole_and_readable(tmp_path):
    path = tmp_path / "bom.csv"
    path.write_bytes(b"old")
    atomic_write(path, b"new contents")
    assert path.read_bytes() == b"new contents"
    assert stat.S_IMODE(path.stat().st_mode) == OUTPUT_FILE_MODE
    assert [p.name for p in tmp_path.iterdir()] == ["bom.csv"]


def test_a_writer_that_fails_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "fixator.step"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_bytes(b"half a STEP fi")
        raise RuntimeError("exporter died")
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["fixator.step"]

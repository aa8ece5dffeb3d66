"""Files written whole or not at all: a reader (or a killed run) sees the old file or the complete new one.

    >>> atomic_write(Path("out/bom.csv"), b"part,kind\\n")                 # doctest: +SKIP
    >>> with atomic_path(Path("out/fixator.step")) as tmp:                # doctest: +SKIP
    ...     export_step(shape, str(tmp))
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

OUTPUT_FILE_MODE = 0o644
"""Permissions of the files written atomically: readable by everyone, as the stage's other outputs."""


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` for a writer that wants a file name (an exporter); renamed onto ``path`` in
    one step when the block ends without an error, removed otherwise."""
    path = Path(path)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, OUTPUT_FILE_MODE)  # mkstemp makes it 0600
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and one rename.

        >>> atomic_write(Path("out/drawings/drawings.pdf"), pdf)   # doctest: +SKIP
    """
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)

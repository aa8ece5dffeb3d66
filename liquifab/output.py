"""Writing outputs atomically: single files (tmp + fsync + rename) and whole output folders (staging).

    >>> import tempfile
    >>> root = Path(tempfile.mkdtemp())
    >>> with staged_output(root / "out") as staging:
    ...     _ = (staging / "a.txt").write_text("hello")
    >>> sorted(p.name for p in (root / "out").iterdir())
    ['a.txt']

A failed run (any exception, Ctrl-C included) removes the staging folder and leaves the output folder
exactly as it was. On success the whole folder changes at once: the files already in the output folder that
the run did not produce are linked into the staging folder, which then trades places with the output folder in
one ``renameat2(RENAME_EXCHANGE)`` (Linux; elsewhere two renames, each atomic). A process killed at any moment
leaves the old folder or the complete new one, never a mix (``tests/test_output_kill.py``).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = ["render_summary_json", "render_summary_md", "staged_output", "write_bytes_atomic", "write_text_atomic"]


def _file_mode() -> int:
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


_FILE_MODE = _file_mode()  # what open() would give a new file (mkstemp makes 0600)


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            os.fchmod(handle.fileno(), _FILE_MODE)
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """:func:`write_bytes_atomic` for text (UTF-8, newlines as given)."""
    return write_bytes_atomic(path, text.encode(encoding))


def staging_dir_for(directory: Path) -> Path:
    """The temporary sibling a run into ``directory`` works in: ``DIR.partial-<pid>``."""
    return directory.parent / f"{directory.name}.partial-{os.getpid()}"


@contextmanager
def staged_output(directory: str | Path) -> Iterator[Path]:
    """Yield an empty staging folder; on success move its files into ``directory``, on failure delete it."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise NotADirectoryError(20, "output path exists and is not a folder", str(directory))
    if not directory.name or directory.name in (".", ".."):
        directory = directory.resolve()
    created = _missing_parents(directory.parent)
    _remove_abandoned(directory)
    staging = staging_dir_for(directory)
    try:
        if staging.exists():
            shutil.rmtree(staging)
        staging.mkdir(parents=True)
    except OSError as error:  # name the folder the user gave, not the internal staging folder beside it
        _remove_created(created)
        raise OSError(error.errno, f"cannot create the output folder ({error.strerror or error})",
                      str(directory)) from error
    except BaseException:
        _remove_created(created)
        raise
    try:
        yield staging
        _commit(staging, directory)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        _remove_created(created)
        raise
    shutil.rmtree(staging, ignore_errors=True)


def _remove_abandoned(directory: Path) -> None:
    """Staging folders beside ``directory`` left by runs that were killed (their process is gone)."""
    for sibling in directory.parent.glob(f"{directory.name}.partial-*") if directory.parent.is_dir() else ():
        pid = sibling.name.rpartition("-")[2]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(sibling, ignore_errors=True)
        except OSError:
            pass


def _missing_parents(path: Path) -> list[Path]:
    missing = []
    while not path.exists():
        missing.append(path)
        if path.parent == path:
            break
        path = path.parent
    return missing


def _remove_created(created: list[Path]) -> None:
    for path in created:  # deepest first
        try:
            path.rmdir()
        except OSError:
            break


RENAME_EXCHANGE = 2
"""``renameat2`` flag (linux/fs.h): swap two paths atomically."""
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths in one step; False where the system cannot (then the caller renames twice)."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
        return True
    error = ctypes.get_errno()
    if error in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: this file system cannot exchange
        return False
    raise OSError(error, os.strerror(error), str(b))


def _sync_tree(root: Path) -> None:
    for path in sorted(root.rglob("*")):
        if path.is_file() and not path.is_symlink():
            with open(path, "rb") as handle:
                os.fsync(handle.fileno())


def _commit(staging: Path, directory: Path) -> None:
    """Make ``directory`` the staging folder's content plus the files it already had that the run did not
    produce, in one atomic step."""
    produced = {p.relative_to(staging) for p in staging.rglob("*") if p.is_file() or p.is_symlink()}
    for rel in produced:
        target = directory / rel
        if target.is_dir() and not target.is_symlink():
            raise IsADirectoryError(21, "a folder is in the way of an output file", str(target))
    _sync_tree(staging)
    if not directory.exists():
        directory.parent.mkdir(parents=True, exist_ok=True)
        os.rename(staging, directory)
        return
    for path in sorted(directory.rglob("*")):  # keep the user's other files (hard links: no copy, no risk)
        rel = path.relative_to(directory)
        if rel in produced or any(parent in produced for parent in rel.parents):
            continue
        keep = staging / rel
        if path.is_dir() and not path.is_symlink():
            keep.mkdir(parents=True, exist_ok=True)
            shutil.copystat(path, keep)
        elif not keep.exists():
            keep.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(path, keep, follow_symlinks=False)
            except OSError:
                shutil.copy2(path, keep, follow_symlinks=False)
    if not _exchange(staging, directory):
        retired = directory.with_name(f"{directory.name}.old-{os.getpid()}")
        os.rename(directory, retired)
        os.rename(staging, directory)
        staging = retired
    shutil.rmtree(staging, ignore_errors=True)  # the old folder, now under the staging name


# ---------------------------------------------------------------------------------------------- summary


def _plain(value: Any) -> Any:
    """JSON-safe copy: numpy scalars to numbers, tuples to lists, non-finite floats to None."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value) if math.isfinite(value) else None
    if hasattr(value, "item"):  # numpy scalar
        return _plain(value.item())
    if hasattr(value, "tolist"):
        return _plain(value.tolist())
    return str(value)


def summary_data(project: Any, reports: Sequence[tuple[str, Any]], files: Sequence[str] = (), habitat: Any = None) -> dict:
    """The content of ``summary.json``: project, bricks, the placed bricks of an assembly (every brick of a
    generated layout, with its build step), and each stage with its files and numbers."""
    from liquifab import __version__

    bricks = []
    classes: dict[Any, int] = {}
    for placed in project.bricks:
        spec = placed.spec
        canonical = spec.canonical()[0]
        klass = classes.setdefault(canonical, len(classes))
        bricks.append({
            "name": placed.name, "position": list(placed.position), "model": spec.model, "size_mm": spec.size,
            "volume": spec.volume, "rings": len(spec.rings),
            "rings_per_face": {f.value: len(spec.rings_on(f)) for f in spec.faces_with_rings},
            "shape_class": klass,
        })
    stages = []
    for name, report in reports:
        stages.append({
            "name": name, "ok": bool(report.ok), "skipped": bool(getattr(report, "skipped", False)),
            "message": report.message, "files": list(report.files),
            "summary": _plain(dict(report.summary)),
        })
    placed = []
    if habitat is not None and habitat.is_assembly:
        by_brick = {s.brick: s for s in habitat.plan.steps}
        for p in habitat.placements:
            step = by_brick[p.name]
            placed.append({"name": p.name, "position": list(p.position), "step": step.index,
                           "fixator_variant": f"v{step.variant}", "held_faces": [f.value for f in step.held_faces],
                           "against_cured": [f.value for f in step.against_cured]})
        placed.sort(key=lambda row: row["step"])
    return {
        "liquifab_version": __version__,
        "project": Path(project.source).name,
        "bricks": _plain(bricks),
        "placed_bricks": placed,
        "distinct_bricks": len(classes),
        "stages": stages,
        "files": sorted(files),
        "ok": all(s["ok"] for s in stages),
    }


def render_summary_json(project: Any, reports: Sequence[tuple[str, Any]], files: Sequence[str] = (),
                        habitat: Any = None) -> str:
    """``summary.json``: deterministic (no timestamps, fixed order)."""
    return json.dumps(summary_data(project, reports, files, habitat), indent=2, ensure_ascii=False) + "\n"


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if value is None:
        return "—"
    return str(value).replace("|", "\\|").replace("\n", " ")


def render_summary_md(project: Any, reports: Sequence[tuple[str, Any]], files: Sequence[str] = (),
                      habitat: Any = None) -> str:
    """``summary.md``: the same content as ``summary.json`` for people."""
    data = summary_data(project, reports, files, habitat)
    out = [f"# LiquiFab build of `{data['project']}`", "",
           f"liquifab {data['liquifab_version']} — {len(data['bricks'])} brick(s), "
           f"{data['distinct_bricks']} distinct up to rotation — {'all stages ok' if data['ok'] else 'FAILED'}", "",
           "## Bricks", "", "| brick | position | model | size (mm) | volume | rings | rings per face | class |",
           "|---|---|---|---|---|---|---|---|"]
    for b in data["bricks"]:
        volume = f"{b['volume']:g} mm³" if isinstance(b["volume"], float) else _cell(b["volume"])
        per_face = " ".join(f"{face}:{n}" for face, n in b["rings_per_face"].items())
        out.append(f"| {b['name']} | {tuple(b['position'])} | {b['model']} | {b['size_mm']:g} | {volume} | "
                   f"{b['rings']} | {per_face} | {b['shape_class']} |")
    if data["placed_bricks"]:
        out += ["", f"## Habitat: {len(data['placed_bricks'])} placed bricks in build order", "",
                "| step | brick | position | fixator variant | held faces | against cured |", "|---:|---|---|---|---|---|"]
        out += [f"| {b['step']} | {b['name']} | {tuple(b['position'])} | {b['fixator_variant']} | "
                f"{' '.join(b['held_faces'])} | {' '.join(b['against_cured']) or '–'} |" for b in data["placed_bricks"]]
    out += ["", "## Stages", ""]
    if not data["stages"]:
        out += ["No computing stage is available in this version: the project was validated and normalized.", ""]
    for stage in data["stages"]:
        status = ("skipped" if stage["ok"] else "not run") if stage["skipped"] else "ok" if stage["ok"] else "FAILED"
        out += [f"### {stage['name']} — {status}", ""]
        if stage["message"]:
            out += [stage["message"], ""]
        if stage["summary"]:
            out += ["| quantity | value |", "|---|---|"]
            out += [f"| {_cell(k)} | {_cell(v)} |" for k, v in stage["summary"].items()]
            out.append("")
        if stage["files"]:
            out += ["Files: " + ", ".join(f"`{f}`" for f in stage["files"]), ""]
    out += ["## Files", ""] + [f"- `{f}`" for f in data["files"]] + [""]
    return "\n".join(out)

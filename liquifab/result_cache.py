"""A content-addressed cache of brick solutions, shared between runs, processes and the machines of a cluster.

The key of a solve is the SHA-256 of the canonical spec (the brick's canonical form up to a cube rotation, as
``assembly.SolutionCache`` solves it), the solver settings, the liquifab version and a fingerprint of the code
that computes a solution (the ``bricks``, ``solver`` sources and ``liquifab/solving.py``, so an edited solver never
serves an old answer), with the numpy and scipy versions. An entry is a folder holding the files
:func:`liquifab.solving.write_solution` writes (``solution.json``, ``.ply``, ``.stl``) and ``result.json`` (every
field of the :class:`solver.SolveResult` that those files round or leave out, exactly). It is written into a
temporary folder and renamed into place in one step: a reader sees a whole entry or none, whatever dies when.

    >>> cache = ResultCache(Path("/tmp/liquifab-cache"))         # doctest: +SKIP
    >>> key = solve_key(spec, SolverSettings())                  # doctest: +SKIP
    >>> cache.get(key) is None                                   # doctest: +SKIP
    >>> cache.put(key, result, spec); cache.get(key).area == result.area   # doctest: +SKIP

Where it lives: ``LIQUIFAB_CACHE`` (environment) if set, else ``[compute] cache`` of the project, else
``~/.cache/liquifab``; ``off`` (either place) disables it. On a cluster give every machine the same shared path.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from bricks.errors import LiquifabError

__all__ = [
    "CACHE_ENV", "CacheInfo", "DEFAULT_CACHE", "ResultCache", "cache_root", "code_fingerprint", "json_key",
    "open_cache", "solve_cached", "solve_key",
]

CACHE_ENV = "LIQUIFAB_CACHE"
"""Environment variable naming the cache folder (or ``off``); it overrides ``[compute] cache``."""
DEFAULT_CACHE = Path("~/.cache/liquifab")
"""Where entries go when neither the environment nor the project names a folder (XDG's per-user cache)."""
OFF = ("off", "none", "")
"""Values that disable the cache."""
LAYOUT = "v1"
"""Sub-folder of the entry layout: a change of the entry format gets a new one (old entries are then ignored)."""
FINGERPRINT_SOURCES = ("bricks", "solver", "liquifab/solving.py")
"""The code a solution depends on (relative to the source root): a change to any of it changes every key."""
ARRAY_FIELDS = ("vertices", "faces", "face_labels", "vertex_mean_curvature", "vertex_thickness")
"""SolveResult fields held by ``solution.ply`` (doubles, int32 indices, uint8 labels: exact for these meshes)."""


BYTES_FILE = "data.bin"
"""The file of an entry holding bytes (:meth:`ResultCache.put_bytes`)."""


class CacheError(LiquifabError):
    """The cache folder cannot be used (not a folder, not writable)."""


def cache_root(configured: str | None = None) -> Path | None:
    """The cache folder: ``$LIQUIFAB_CACHE``, else ``configured`` (``[compute] cache``), else ``~/.cache/liquifab``;
    None when disabled (``off``).

        >>> cache_root("/shared/liquifab-cache")     # doctest: +SKIP
        PosixPath('/shared/liquifab-cache')
    """
    value = os.environ.get(CACHE_ENV)
    if value is None:
        value = configured
    if value is None:
        return DEFAULT_CACHE.expanduser()
    if value.strip().lower() in OFF:
        return None
    return Path(value).expanduser()


def open_cache(configured: str | None = None) -> ResultCache | None:
    """:class:`ResultCache` at :func:`cache_root` (None when disabled)."""
    root = cache_root(configured)
    return None if root is None else ResultCache(root)


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 over the sources in :data:`FINGERPRINT_SOURCES` (paths and bytes, in sorted order)."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for name in FINGERPRINT_SOURCES:
        base = root / name
        files = sorted(base.rglob("*.py")) if base.is_dir() else [base]
        for path in files:
            if path.is_file():
                digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


@functools.cache
def library_versions() -> tuple[str, str]:
    """The installed numpy and scipy versions, from their metadata: a key is computed before anything is solved,
    and importing SciPy only to read its version cost a run served from the cache ~0.3 s.

        >>> library_versions()                       # doctest: +SKIP
        ('2.2.1', '1.15.1')
    """
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("numpy"), version("scipy")
    except PackageNotFoundError:  # installed without metadata (a vendored copy): ask the modules themselves
        import scipy

        return np.__version__, scipy.__version__


def json_key(kind: str, **parts: Any) -> str:
    """The content address of ``parts`` (JSON-able) for ``kind``, with the version, code and library versions."""
    from liquifab import __version__

    numpy_version, scipy_version = library_versions()
    payload = {"kind": kind, "layout": LAYOUT, "liquifab": __version__, "code": code_fingerprint(),
               "numpy": numpy_version, "scipy": scipy_version, **parts}
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def solve_key(spec, settings) -> str:
    """The key of solving ``spec``'s canonical form with ``settings`` (``SolverSettings``; None: the defaults).

        >>> solve_key(spec, SolverSettings()) == solve_key(spec.rotated(rotation), SolverSettings())   # doctest: +SKIP
        True
    """
    from solver.settings import SolverSettings

    canonical = spec.canonical()[0]
    settings = settings or SolverSettings()
    return json_key("solve", spec=canonical.model_dump(mode="json"), settings=settings.model_dump(mode="json"))


@dataclass(frozen=True)
class CacheInfo:
    """What ``liquifab cache info`` prints."""

    path: Path
    entries: int
    bytes: int


def _plain(value: Any) -> Any:
    """JSON-able copy: numpy scalars to Python, tuples to lists (lists come back as tuples where SolveResult has them)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


class ResultCache:
    """Entries under ``root/v1/<first two hex digits>/<key>/``; see the module docstring."""

    def __init__(self, root: Path):
        self.root = Path(root)

    def _entry(self, key: str) -> Path:
        return self.root / LAYOUT / key[:2] / key

    def has(self, key: str) -> bool:
        """Whether a complete entry exists (entries appear only whole)."""
        return (self._entry(key) / "result.json").is_file()

    def get(self, key: str):
        """The :class:`solver.SolveResult` stored under ``key``, or None (missing or unreadable: a miss)."""
        entry = self._entry(key)
        try:
            meta = json.loads((entry / "result.json").read_text(encoding="utf-8"))
            if meta.get("type") != "solve":
                return None
            arrays = read_solution_ply(entry / "solution.ply")
            return _result_from(meta, arrays)
        except (OSError, ValueError, KeyError, TypeError):  # damaged by hand, or an entry of another result type
            return None

    def get_json(self, key: str) -> Any:
        """A JSON value stored with :meth:`put_json`, or None."""
        try:
            meta = json.loads((self._entry(key) / "result.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return meta.get("value") if meta.get("type") == "json" else None

    def get_bytes(self, key: str) -> bytes | None:
        """The bytes stored with :meth:`put_bytes` (a rendered file), or None."""
        entry = self._entry(key)
        try:
            meta = json.loads((entry / "result.json").read_text(encoding="utf-8"))
            return (entry / BYTES_FILE).read_bytes() if meta.get("type") == "bytes" else None
        except (OSError, ValueError):
            return None

    def put_bytes(self, key: str, data: bytes) -> bool:
        """Store the bytes of a rendered file (atomically), e.g. a plot whose inputs ``key`` addresses.

            >>> cache.put_bytes(key, png); cache.get_bytes(key) == png        # doctest: +SKIP
            True
        """
        def fill(folder: Path) -> None:
            (folder / BYTES_FILE).write_bytes(data)
            (folder / "result.json").write_text(json.dumps({"type": "bytes", "bytes": len(data)}) + "\n",
                                                encoding="utf-8")

        return self._commit(key, fill)

    def put(self, key: str, result, spec=None) -> bool:
        """Store a SolveResult (atomically). Anything else (a stand-in result of a test) is not stored: False."""
        from liquifab.solving import write_solution
        from solver.result import SolveResult

        if not isinstance(result, SolveResult):
            return False
        scalars = {f.name: _plain(getattr(result, f.name)) for f in fields(result) if f.name not in ARRAY_FIELDS}
        meta = {"type": "solve", "result": scalars, "has_thickness": result.vertex_thickness is not None}

        def fill(folder: Path) -> None:
            write_solution(folder, result, spec)
            (folder / "result.json").write_text(json.dumps(meta, allow_nan=True) + "\n", encoding="utf-8")

        return self._commit(key, fill)

    def put_json(self, key: str, value: Any) -> bool:
        """Store a JSON value (atomically)."""
        def fill(folder: Path) -> None:
            text = json.dumps({"type": "json", "value": _plain(value)}, allow_nan=True)
            (folder / "result.json").write_text(text + "\n", encoding="utf-8")

        return self._commit(key, fill)

    def _commit(self, key: str, fill: Callable[[Path], None]) -> bool:
        """Write an entry into a temporary folder beside it, fsync, rename into place; the first writer wins."""
        final = self._entry(key)
        if self.has(key):
            return True
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            temporary = Path(tempfile.mkdtemp(prefix=f".{key[:16]}.", suffix=".partial", dir=final.parent))
        except OSError as error:
            raise CacheError(f"cache: cannot write to {self.root}: {error.strerror or error} (set {CACHE_ENV} or "
                             f"[compute] cache to a writable folder, or 'off')") from None
        try:
            fill(temporary)
            for path in temporary.iterdir():
                with open(path, "rb") as handle:
                    os.fsync(handle.fileno())
            os.rename(temporary, final)  # atomic; fails if another writer got there first (same content)
        except OSError:
            shutil.rmtree(temporary, ignore_errors=True)
            if not self.has(key):
                raise
        return True

    def info(self) -> CacheInfo:
        """Entries and bytes on disk (temporary folders of writers that died included in the bytes)."""
        entries, size = 0, 0
        base = self.root / LAYOUT
        if base.is_dir():
            for path in base.rglob("*"):
                if path.is_file():
                    size += path.stat().st_size
                    entries += path.name == "result.json" and not path.parent.name.endswith(".partial")
        return CacheInfo(self.root, entries, size)

    def clear(self) -> int:
        """Remove every entry (and left-over temporary folders); the number of entries removed."""
        count = self.info().entries
        base = self.root / LAYOUT
        if base.is_dir():
            shutil.rmtree(base)
        return count


def read_solution_ply(path: Path) -> dict[str, np.ndarray]:
    """The arrays of a ``solution.ply`` written by :func:`liquifab.solving.write_solution`: vertices, faces (int64),
    face labels (int64), ``mean_curvature`` and ``thickness`` per vertex (float64)."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii").splitlines()
    n_vertices = int(next(line for line in lines if line.startswith("element vertex")).split()[2])
    n_faces = int(next(line for line in lines if line.startswith("element face")).split()[2])
    names = [line.split()[2] for line in lines if line.startswith("property double")]
    if "property uchar label" not in lines:
        raise ValueError(f"{path}: no face labels")
    block = np.frombuffer(data, "<f8", count=n_vertices * len(names), offset=end).reshape(n_vertices, len(names))
    face_dtype = [("n", "u1"), ("i", "<i4", (3,)), ("label", "u1")]
    records = np.frombuffer(data, dtype=face_dtype, count=n_faces, offset=end + block.nbytes)
    column = {name: k for k, name in enumerate(names)}
    return {"vertices": np.array(block[:, :3], dtype=np.float64), "faces": records["i"].astype(np.int64),
            "face_labels": records["label"].astype(np.int64),
            "mean_curvature": np.array(block[:, column["mean_curvature"]], dtype=np.float64),
            "thickness": np.array(block[:, column["thickness"]], dtype=np.float64)}


def _result_from(meta: dict, arrays: dict[str, np.ndarray]):
    from solver.result import SolveResult

    values = dict(meta["result"])
    for name in ("levels", "history"):
        values[name] = tuple(values.get(name) or ())
    return SolveResult(vertices=arrays["vertices"], faces=arrays["faces"], face_labels=arrays["face_labels"],
                       vertex_mean_curvature=arrays["mean_curvature"],
                       vertex_thickness=arrays["thickness"] if meta["has_thickness"] else None, **values)


def solve_cached(spec, settings, root: str | None, key: str, progress=None):
    """Solve ``spec`` (already canonical) through the cache at ``root`` (None: no cache): the task every brick
    solve and sweep point runs, on a worker or in this process. ``solving.solve_brick`` is looked up when called.

        >>> result = solve_cached(canonical, SolverSettings(), "/tmp/cache", solve_key(canonical, None))  # doctest: +SKIP
    """
    from liquifab import solving

    cache = ResultCache(Path(root)) if root else None
    if cache is not None:
        found = cache.get(key)
        if found is not None:
            return found
    result = solving.solve_brick(spec, settings, progress=progress)
    if cache is not None:
        try:
            cache.put(key, result, spec)
        except (OSError, CacheError):  # a worker that cannot write the client's cache path: the client stores it
            pass
    return result

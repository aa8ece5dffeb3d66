"""A solved liquid body as the report and the scan comparison see it: a mesh with face labels and scalars.

Built either from a :class:`solver.SolveResult` (in memory, with its iteration history) or read back from a
solve stage's output folder (``solution.ply`` with per-face labels, ``solution.json`` with the numbers).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bricks.errors import LiquifabError
from solver.result import CLOSURE, INNER, OUTER, WETTED

__all__ = ["LiquidModel", "find_solution_dir", "from_result", "read_model", "read_ply"]


@dataclass(frozen=True)
class LiquidModel:
    """Vertices (n, 3) mm, faces (m, 3) oriented out of the liquid, labels (m,) 0 outer 1 inner 2 wetted 3 closure."""

    vertices: np.ndarray
    faces: np.ndarray
    labels: np.ndarray
    thickness: np.ndarray | None = None
    mean_curvature: np.ndarray | None = None
    numbers: dict = field(default_factory=dict)
    history: tuple[dict, ...] = ()
    name: str = "brick"

    def faces_labelled(self, *labels: int) -> np.ndarray:
        return self.faces[np.isin(self.labels, labels)]

    @property
    def liquid_faces(self) -> np.ndarray:
        """The closed boundary of the liquid body: free surfaces and wetted annuli (no virtual closures)."""
        return self.faces[self.labels != CLOSURE]

    @property
    def has_inner(self) -> bool:
        return bool(np.any(self.labels == INNER))

    def face_scalar(self, values: np.ndarray) -> np.ndarray:
        """Per-face mean of a per-vertex scalar (NaN where every corner is NaN)."""
        corner = np.asarray(values, float)[self.faces]
        with np.errstate(invalid="ignore"):
            count = np.isfinite(corner).sum(axis=1)
            total = np.where(np.isfinite(corner), corner, 0.0).sum(axis=1)
            return np.where(count > 0, total / np.maximum(count, 1), np.nan)

    def pinning_circles(self) -> list[np.ndarray]:
        """Vertex ids of every outer pinning circle (edges shared by an OUTER and a WETTED face), one array per
        circle, in loop order where the loop is simple. Sheet models (no annuli) pin OUTER on CLOSURE discs."""
        other = WETTED if np.any(self.labels == WETTED) else CLOSURE
        edges: dict[tuple[int, int], set[int]] = {}
        for label in (OUTER, other):
            for face in self.faces[self.labels == label]:
                for a, b in ((face[0], face[1]), (face[1], face[2]), (face[2], face[0])):
                    edges.setdefault((min(a, b), max(a, b)), set()).add(label)
        circle_edges = [e for e, kinds in edges.items() if len(kinds) == 2]
        neighbours: dict[int, list[int]] = {}
        for a, b in circle_edges:
            neighbours.setdefault(int(a), []).append(int(b))
            neighbours.setdefault(int(b), []).append(int(a))
        seen: set[int] = set()
        circles = []
        for start in sorted(neighbours):
            if start in seen:
                continue
            loop, stack = [], [start]
            while stack:  # depth-first walk: loop order for a simple cycle
                vertex = stack.pop()
                if vertex in seen:
                    continue
                seen.add(vertex)
                loop.append(vertex)
                stack.extend(n for n in neighbours[vertex] if n not in seen)
            circles.append(np.array(loop, dtype=np.int64))
        return circles


def from_result(result, name: str = "brick", numbers: dict | None = None) -> LiquidModel:
    """A :class:`LiquidModel` from an in-memory :class:`solver.SolveResult`."""
    return LiquidModel(vertices=np.asarray(result.vertices, float), faces=np.asarray(result.faces, np.int64),
                       labels=np.asarray(result.face_labels, np.int64),
                       thickness=None if result.vertex_thickness is None else np.asarray(result.vertex_thickness, float),
                       mean_curvature=np.asarray(result.vertex_mean_curvature, float), numbers=dict(numbers or {}),
                       history=tuple(result.history), name=name)


def read_ply(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, dict[str, np.ndarray]]:
    """Read a binary PLY written by :func:`solver.io.ply_bytes`: (vertices, faces, face labels or None, scalars)."""
    data = Path(path).read_bytes()
    marker = b"end_header\n"
    if not data.startswith(b"ply") or marker not in data:
        raise LiquifabError(f"{path}: not a PLY file written by liquifab")
    end = data.index(marker) + len(marker)
    lines = data[:end].decode("ascii", "replace").splitlines()
    if "format binary_little_endian 1.0" not in lines:
        raise LiquifabError(f"{path}: expected a binary little-endian PLY")
    n_vertices = int(next(line for line in lines if line.startswith("element vertex")).split()[2])
    n_faces = int(next(line for line in lines if line.startswith("element face")).split()[2])
    props = [line.split()[2] for line in lines if line.startswith("property double")]
    has_label = "property uchar label" in lines
    vertex_bytes = 8 * n_vertices * len(props)
    face_dtype = [("n", "u1"), ("i", "<i4", (3,))] + ([("label", "u1")] if has_label else [])
    needed = end + vertex_bytes + n_faces * np.dtype(face_dtype).itemsize
    if len(data) < needed:
        raise LiquifabError(f"{path}: truncated ({len(data)} bytes, expected {needed})")
    block = np.frombuffer(data, "<f8", count=n_vertices * len(props), offset=end).reshape(n_vertices, -1)
    records = np.frombuffer(data, dtype=face_dtype, count=n_faces, offset=end + vertex_bytes)
    scalars = {name: block[:, k].copy() for k, name in enumerate(props) if name not in ("x", "y", "z")}
    labels = records["label"].astype(np.int64) if has_label else None
    return block[:, :3].copy(), records["i"].astype(np.int64), labels, scalars


def find_solution_dir(path: Path, brick: str | None = None) -> Path:
    """The folder holding ``solution.ply``: ``path`` itself, ``path/solutions/<brick>``, or the only brick there."""
    path = Path(path)
    if path.is_file() and path.name == "solution.ply":
        return path.parent
    if not path.is_dir():
        raise LiquifabError(f"--model {path}: no such folder")
    if brick is not None:
        candidate = path / "solutions" / brick
        if (candidate / "solution.ply").is_file():
            return candidate
        if (path / "solution.ply").is_file() and brick in (None, "brick"):
            return path
        raise LiquifabError(f"--model {path}: no solution of brick {brick!r} (expected {candidate / 'solution.ply'})")
    if (path / "solution.ply").is_file():
        return path
    several = sorted(p.parent.name for p in (path / "solutions").glob("*/solution.ply"))
    if len(several) == 1:
        return path / "solutions" / several[0]
    if several:
        raise LiquifabError(f"--model {path}: several bricks ({', '.join(several)}); choose one with --brick")
    raise LiquifabError(f"--model {path}: no solution.ply (run `liquifab solve FILE -o {path}` first)")


def read_model(path: Path, brick: str | None = None) -> LiquidModel:
    """The solved model in a solve stage's output folder (see :func:`find_solution_dir`)."""
    directory = find_solution_dir(path, brick)
    vertices, faces, labels, scalars = read_ply(directory / "solution.ply")
    if labels is None:
        raise LiquifabError(f"{directory / 'solution.ply'}: no face labels (not a liquifab solution)")
    numbers = {}
    if (directory / "solution.json").is_file():
        numbers = json.loads((directory / "solution.json").read_text(encoding="utf-8"))
    thickness = scalars.get("thickness")
    if thickness is not None and not np.isfinite(thickness).any():
        thickness = None
    name = directory.name if directory.parent.name == "solutions" else "brick"
    return LiquidModel(vertices=vertices, faces=faces, labels=labels, thickness=thickness,
                       mean_curvature=scalars.get("mean_curvature"), numbers=numbers, name=name)

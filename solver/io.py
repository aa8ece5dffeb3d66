"""Mesh file formats, written deterministically (same mesh → same bytes): binary PLY with per-vertex
scalars and per-face labels, binary STL."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np


def ply_bytes(vertices: np.ndarray, faces: np.ndarray, *, vertex_scalars: dict[str, np.ndarray] | None = None,
              face_labels: np.ndarray | None = None, comment: str = "") -> bytes:
    """Binary little-endian PLY; ``vertex_scalars`` become float properties (NaN kept as NaN)."""
    vertex_scalars = vertex_scalars or {}
    header = ["ply", "format binary_little_endian 1.0"]
    if comment:
        header.append(f"comment {comment}")
    header += [f"element vertex {len(vertices)}", "property double x", "property double y", "property double z"]
    header += [f"property double {name}" for name in vertex_scalars]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    if face_labels is not None:
        header.append("property uchar label")
    header.append("end_header")
    columns = [np.asarray(vertices, "<f8")] + [np.asarray(v, "<f8")[:, None] for v in vertex_scalars.values()]
    vertex_block = np.ascontiguousarray(np.hstack(columns)).astype("<f8").tobytes()
    face_dtype = [("n", "u1"), ("i", "<i4", (3,))] + ([("label", "u1")] if face_labels is not None else [])
    face_records = np.zeros(len(faces), dtype=face_dtype)
    face_records["n"] = 3
    face_records["i"] = faces
    if face_labels is not None:
        face_records["label"] = face_labels
    return ("\n".join(header) + "\n").encode("ascii") + vertex_block + face_records.tobytes()


def stl_bytes(vertices: np.ndarray, faces: np.ndarray, name: str = "liquifab") -> bytes:
    """Binary STL with facet normals (80-byte header holds ``name``)."""
    triangles = np.asarray(vertices, float)[faces]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    length = np.linalg.norm(normals, axis=1)
    normals = normals / np.where(length > 0, length, 1.0)[:, None]
    records = np.zeros(len(faces), dtype=[("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    records["n"] = normals
    records["v"] = triangles
    header = name.encode("ascii", "replace")[:80].ljust(80, b" ")
    return header + struct.pack("<I", len(faces)) + records.tobytes()


def read_ply_vertices(path: Path) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Read back a PLY written by :func:`ply_bytes`: (vertices, faces, vertex scalars)."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii").splitlines()
    n_vertices = int(next(line for line in lines if line.startswith("element vertex")).split()[2])
    n_faces = int(next(line for line in lines if line.startswith("element face")).split()[2])
    vertex_props = [line.split()[2] for line in lines if line.startswith("property double")]
    has_label = any(line == "property uchar label" for line in lines)
    block = np.frombuffer(data, "<f8", count=n_vertices * len(vertex_props), offset=end).reshape(n_vertices, -1)
    face_dtype = [("n", "u1"), ("i", "<i4", (3,))] + ([("label", "u1")] if has_label else [])
    records = np.frombuffer(data, dtype=face_dtype, count=n_faces, offset=end + block.nbytes)
    scalars = {name: block[:, k] for k, name in enumerate(vertex_props) if name not in "xyz"}
    return block[:, :3].copy(), records["i"].astype(np.int64), scalars

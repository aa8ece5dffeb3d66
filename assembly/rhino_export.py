"""``habitat.3dm``: the whole habitat for Rhino (and Grasshopper), written with McNeel's ``rhino3dm``.

Layers, in millimetres: ``bricks`` with one child layer per brick type (``type <k> <canonical key>``) and under it
one layer per step (``step<NN>-<brick>``) holding that brick's cured shell; ``fixators`` (hidden) with one
hidden layer per step holding the fixator parts placed for that step. Every object carries user strings
(``step``, ``brick``, ``position``, ``type``; ``part`` for fixator parts) so a script can select by them.

openNURBS stamps each file with the time it was written (the revision history) and the path it was written to;
:func:`normalise_3dm` rewrites those fields to fixed values (recomputing the chunks' CRCs), and every object and
layer id is derived from its name, so the same habitat gives the same bytes.

    >>> data = habitat_3dm([HabitatBody(1, "A", "T1", (0, 0, 0), V, F)])
    >>> rhino3dm.File3dm.FromByteArray(data).Layers[0].Name
    'bricks'
"""

from __future__ import annotations

import base64
import struct
import uuid
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from assembly.files import write_bytes_atomic

RHINO_VERSION = 7
"""The 3dm archive version written: Rhino 7 and 8 read it (8 writes 8; 7 cannot read 8)."""

ID_NAMESPACE = uuid.UUID("5b1d6a62-2f5e-4e0a-9a43-6c69717569fa")
"""Namespace of the name-derived (uuid5) object and layer ids: stable across runs, unique within a file."""

FIXED_TIME = (0, 0, 0, 1, 0, 100, 6, 0)
"""The revision-history time written into every file (struct tm: sec, min, hour, mday, mon, year − 1900,
wday, yday = 2000-01-01 00:00:00): openNURBS would write the wall clock, which breaks byte-identical outputs."""

_SHORT_CHUNK = 0x80000000
"""openNURBS tcode bit: the chunk's 8-byte value is its content (no body follows)."""
_CRC_CHUNK = 0x00008000
"""openNURBS tcode bit: the chunk's body ends with a CRC-32 of the rest of the body."""
_TABLE_CHUNK = 0x10000000
"""openNURBS tcode bit of table chunks, whose bodies are chunk sequences."""
_REVISION_HISTORY = 0x20008021
"""TCODE_PROPERTIES_REVISIONHISTORY: created/last edited by and when."""
_AS_FILE_NAME = 0x20008027
"""TCODE_PROPERTIES_AS_FILE_NAME: the path the file was written to."""
_PROPERTIES_TABLE = 0x10000014
"""TCODE_PROPERTIES_TABLE: the table holding the two chunks above."""
_START_SECTION = 1
"""TCODE_COMMENTBLOCK: the file's start section (after the 32-byte signature)."""


@dataclass(frozen=True)
class HabitatBody:
    """One placed brick: its step, name, type label, lattice position and mesh in the habitat frame (mm)."""

    step: int
    brick: str
    brick_type: str
    position: tuple[int, int, int]
    vertices: np.ndarray
    faces: np.ndarray


@dataclass(frozen=True)
class HabitatPart:
    """One fixator part placed for a step, in the habitat frame (mm)."""

    step: int
    brick: str
    part: str
    vertices: np.ndarray
    faces: np.ndarray


def _id(*names: object) -> uuid.UUID:
    return uuid.uuid5(ID_NAMESPACE, "/".join(map(str, names)))


def _mesh(vertices: np.ndarray, faces: np.ndarray):
    import rhino3dm

    mesh = rhino3dm.Mesh()
    for x, y, z in np.asarray(vertices, float):
        mesh.Vertices.Add(float(x), float(y), float(z))
    for a, b, c in np.asarray(faces, np.int64):
        mesh.Faces.AddFace(int(a), int(b), int(c))
    mesh.Normals.ComputeNormals()
    mesh.Compact()
    return mesh


def _layer(model, name: str, parent: uuid.UUID | None, colour: tuple[int, int, int, int], visible: bool = True) -> int:
    import rhino3dm

    layer = rhino3dm.Layer()
    layer.Name = name
    layer.Id = _id("layer", parent or "", name)
    if parent is not None:
        layer.ParentLayerId = parent
    layer.Color = colour
    layer.Visible = visible
    return model.Layers.Add(layer)


def _step_colour(step: int, steps: int) -> tuple[int, int, int, int]:
    import matplotlib

    from assembly.habitat_export import COLORMAP

    rgba = np.array(matplotlib.colormaps[COLORMAP]((step - 1) / max(steps - 1, 1))) * 255
    r, g, b, _ = (int(v) for v in rgba.round())
    return (r, g, b, 255)


def habitat_3dm(bodies: Sequence[HabitatBody], parts: Sequence[HabitatPart] = ()) -> bytes:
    """The bytes of ``habitat.3dm`` (see the module docstring), deterministic for the same input."""
    import rhino3dm

    from assembly.habitat_export import node_name

    if not bodies:
        raise ValueError("habitat.3dm: no bodies")
    model = rhino3dm.File3dm()
    model.Settings.ModelUnitSystem = rhino3dm.UnitSystem.Millimeters
    model.ApplicationName = "LiquiFab CAD"
    steps = len(bodies)
    grey = (160, 160, 160, 255)
    bricks_root = _layer(model, "bricks", None, grey)
    bricks_id = model.Layers[bricks_root].Id
    type_layers: dict[str, uuid.UUID] = {}
    for body in sorted(bodies, key=lambda b: b.step):
        if body.brick_type not in type_layers:
            index = _layer(model, body.brick_type, bricks_id, grey)
            type_layers[body.brick_type] = model.Layers[index].Id
        name = node_name(body.step, body.brick, steps)
        layer = _layer(model, name, type_layers[body.brick_type], _step_colour(body.step, steps))
        _add(model, _mesh(body.vertices, body.faces), layer, name, {
            "step": str(body.step), "brick": body.brick, "type": body.brick_type,
            "position": " ".join(map(str, body.position))})
    if parts:
        fixators_root = _layer(model, "fixators", None, grey, visible=False)
        fixators_id = model.Layers[fixators_root].Id
        step_layers: dict[int, int] = {}
        for part in sorted(parts, key=lambda p: (p.step, p.part)):
            name = node_name(part.step, part.brick, steps)
            if part.step not in step_layers:
                step_layers[part.step] = _layer(model, f"{name} fixator", fixators_id,
                                                _step_colour(part.step, steps), visible=False)
            _add(model, _mesh(part.vertices, part.faces), step_layers[part.step], f"{name}-{part.part}", {
                "step": str(part.step), "brick": part.brick, "part": part.part}, visible=False)
    return normalise_3dm(base64.b64decode(model.Encode()))


def _add(model, mesh, layer: int, name: str, strings: dict[str, str], visible: bool = True) -> None:
    import rhino3dm

    attributes = rhino3dm.ObjectAttributes()
    attributes.LayerIndex = layer
    attributes.Name = name
    attributes.Id = _id("object", name)
    attributes.Visible = visible
    for key, value in strings.items():
        attributes.SetUserString(key, value)
    model.Objects.AddMesh(mesh, attributes)


def _chunks(data: bytes, start: int, end: int):
    """``(offset, tcode, body_start, body_end)`` of the chunks in ``data[start:end]`` (8-byte lengths)."""
    offset = start
    while offset + 12 <= end:
        tcode, length = struct.unpack_from("<IQ", data, offset)
        if tcode & _SHORT_CHUNK:
            yield offset, tcode, offset + 12, offset + 12
            offset += 12
            continue
        body = offset + 12
        yield offset, tcode, body, body + length
        offset = body + length


def _fixed_revision_history(body: bytes) -> bytes:
    """The revision-history body (chunk version, created by, time, last edited by, time, count, CRC) with both
    times set to :data:`FIXED_TIME` and the CRC recomputed."""
    out = bytearray(body)
    at = 1  # chunk version byte
    for _ in range(2):
        (characters,) = struct.unpack_from("<I", out, at)
        at += 4 + 2 * characters
        out[at:at + 32] = struct.pack("<8i", *FIXED_TIME)
        at += 32
    out[-4:] = struct.pack("<I", zlib.crc32(bytes(out[:-4])))
    return bytes(out)


def normalise_3dm(data: bytes) -> bytes:
    """``data`` (a version ≥ 5 3dm file) with the write time and the written-to path replaced by fixed values.

    Only the two property chunks change (same lengths, CRCs recomputed), so Rhino and ``rhino3dm`` read it as
    before. ``ValueError`` if the layout is not the one openNURBS writes."""
    if not data.startswith(b"3D Geometry File Format "):
        raise ValueError("not a 3dm file")
    out = bytearray(data)
    found = set()
    for _, tcode, body, end in _chunks(data, 32, len(data)):
        if tcode != _PROPERTIES_TABLE:
            continue
        for _, inner, inner_body, inner_end in _chunks(data, body, end):
            if inner == _REVISION_HISTORY:
                out[inner_body:inner_end] = _fixed_revision_history(data[inner_body:inner_end])
                found.add(inner)
            elif inner == _AS_FILE_NAME:
                blank = bytearray(inner_end - inner_body)
                blank[-4:] = struct.pack("<I", zlib.crc32(bytes(blank[:-4])))
                out[inner_body:inner_end] = blank
                found.add(inner)
        break
    if _REVISION_HISTORY not in found:
        raise ValueError("3dm: no revision history chunk in the properties table")
    return bytes(out)


def write_habitat_3dm(directory: Path, bodies: Sequence[HabitatBody], parts: Sequence[HabitatPart] = ()) -> Path:
    """``habitat.3dm`` in ``directory``, atomically."""
    return write_bytes_atomic(Path(directory) / "habitat.3dm", habitat_3dm(bodies, parts))

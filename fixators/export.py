"""``write_outputs``: fixator.step, one STL and 3MF per printed part, bom.csv, bom.md, fixator.json, and (with the
layout) instructions.md with its pictures (``exploded.png`` …, :mod:`fixators.pictures`) and ``drawings/``.

Every file is byte-identical for identical input: the STEP header carries a fixed timestamp, STL headers are
fixed, 3MF archives have fixed member dates and order, JSON is sorted and rounded.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import struct
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from fixators.files import atomic_write
from fixators.model import Fixator

FIXED_TIMESTAMP = "2000-01-01T00:00:00"
_ZIP_DATE = (2000, 1, 1, 0, 0, 0)


def _step(fixator: Fixator, path: Path) -> None:
    import build123d as bd

    children = []
    for part in fixator.parts:
        shape = part.solid
        if not isinstance(shape, bd.Compound):
            shape = bd.Compound(list(shape.solids()))
        shape.label = part.name
        alpha = 0.5 if not part.printed else 1.0
        shape.color = bd.Color(*part.color, alpha)
        children.append(shape)
    assembly = bd.Compound(children=children, label="fixator")
    with tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{path.name}.") as scratch:  # the exporter's own bytes
        raw = Path(scratch) / "raw.step"
        bd.export_step(assembly, str(raw), timestamp=FIXED_TIMESTAMP, write_pcurves=False)  # readers rebuild them; half the size
        text = raw.read_bytes()
    # Make the FILE_NAME line deterministic whatever the OCCT version writes there.
    text = re.sub(rb"FILE_NAME\('([^']*)','[^']*'", rb"FILE_NAME('\1','" + FIXED_TIMESTAMP.encode() + b"'", text, count=1)
    # Assembly-usage ids come from a process-wide counter: number them in file order.
    counter = iter(range(1, 1 << 30))
    text = re.sub(rb"NEXT_ASSEMBLY_USAGE_OCCURRENCE\('[^']*'",
                  lambda m: b"NEXT_ASSEMBLY_USAGE_OCCURRENCE('%d'" % next(counter), text)
    atomic_write(path, canonical_styling(text))


_ENTITY = re.compile(rb"#(\d+)\s*=\s*(.*?);\s*\n(?=#\d+\s*=|ENDSEC;)", re.S)
_REF = re.compile(rb"#(\d+)")


def canonical_styling(text: bytes) -> bytes:
    """Renumber the presentation (colour) section of a STEP file deterministically.

    OCCT writes the styled items in an order that depends on memory addresses, and shares colour entities
    between them in that order. The section starts at the first MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_
    REPRESENTATION and runs to the end of DATA; nothing before it refers into it. Its entities are hash-consed
    (identical structure → one entity) and numbered by a depth-first walk from the presentation
    representations sorted by their structural hash.
    """
    start = text.find(b"DATA;")
    end = text.rfind(b"ENDSEC;")
    if start < 0 or end < 0:
        return text
    data = text[start + 5:end]
    entities = [(int(m.group(1)), m.group(2)) for m in _ENTITY.finditer(data + b"ENDSEC;")]
    first = next((i for i, (_, body) in enumerate(entities)
                  if body.startswith(b"MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION")), None)
    if first is None:
        return text
    tail = dict(entities[first:])
    base = entities[first][0]
    if any(k < base for k in tail) or any(int(r) >= base for _, body in entities[:first] for r in _REF.findall(body)):
        return text
    import hashlib

    digest: dict[int, bytes] = {}

    def h(k: int, stack=()) -> bytes:
        if k in digest:
            return digest[k]
        if k in stack:
            return b"cycle"
        body = tail[k]
        parts = _REF.split(body)
        out = [parts[0]]
        for i in range(1, len(parts), 2):
            ref = int(parts[i])
            out.append(b"@" + h(ref, (*stack, k)) if ref in tail else b"#" + parts[i])
            out.append(parts[i + 1])
        digest[k] = hashlib.sha1(b"".join(out)).hexdigest().encode()
        return digest[k]

    canonical: dict[bytes, int] = {}
    for k in sorted(tail):
        canonical.setdefault(h(k), k)
    new_id: dict[bytes, int] = {}
    order: list[bytes] = []

    def visit(k: int) -> None:
        key = h(k)
        if key in new_id:
            return
        new_id[key] = base + len(order)
        order.append(key)
        for r in _REF.findall(tail[canonical[key]]):
            if int(r) in tail:
                visit(int(r))

    roots = sorted((k for k in tail if tail[k].startswith(b"MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION")), key=h)
    for k in roots:
        visit(k)
    for k in sorted(tail, key=h):
        visit(k)

    def rewrite(body: bytes) -> bytes:
        return _REF.sub(lambda m: b"#%d" % new_id[h(int(m.group(1)))] if int(m.group(1)) in tail else m.group(0), body)

    head = b"".join(b"#%d = %s;\n" % (k, body) for k, body in entities[:first])
    rest = b"".join(b"#%d = %s;\n" % (new_id[key], rewrite(tail[canonical[key]])) for key in order)
    return text[:start + 5] + b"\n" + head + rest + text[end:]


def _stl(mesh, path: Path, name: str) -> None:
    tri = np.asarray(mesh.triangles, dtype=np.float32)
    normals = np.asarray(mesh.face_normals, dtype=np.float32)
    header = f"LiquiFab fixator part {name}".encode()[:80].ljust(80, b" ")
    data = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    data["n"], data["v"] = normals, tri
    atomic_write(path, header + struct.pack("<I", len(tri)) + data.tobytes())


def _3mf(part, path: Path, material: str, bed_centre: tuple[float, float]) -> None:
    """The part in its print pose as a 3MF (core spec): its name, material and colour, one build item placed at
    the bed centre ``bed_centre`` (x, y mm)."""
    mesh = part.print_mesh()
    r, g, b = (int(round(c * 255)) for c in part.color)
    vertices = "\n".join(f'<vertex x="{x:.5f}" y="{y:.5f}" z="{z:.5f}"/>' for x, y, z in np.asarray(mesh.vertices))
    triangles = "\n".join(f'<triangle v1="{a}" v2="{b_}" v3="{c}"/>' for a, b_, c in np.asarray(mesh.faces))
    model = f"""<?xml version="1.0" encoding="UTF-8"?>
<model unit="millimeter" xml:lang="en-US" xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">
<metadata name="Title">{part.name}</metadata>
<metadata name="Application">LiquiFab CAD</metadata>
<metadata name="Description">{part.part_number}; {part.role}; {material}; prints {part.bed_face}</metadata>
<resources>
<basematerials id="1"><base name="{material}" displaycolor="#{r:02X}{g:02X}{b:02X}"/></basematerials>
<object id="2" name="{part.name}" type="model" pid="1" pindex="0">
<mesh>
<vertices>
{vertices}
</vertices>
<triangles>
{triangles}
</triangles>
</mesh>
</object>
</resources>
<build><item objectid="2" transform="1 0 0 0 1 0 0 0 1 {bed_centre[0]:g} {bed_centre[1]:g} 0"/></build>
</model>
"""
    content_types = """<?xml version="1.0" encoding="UTF-8"?>
<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">
<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>
<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>
</Types>
"""
    rels = """<?xml version="1.0" encoding="UTF-8"?>
<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">
<Relationship Target="/3D/3dmodel.model" Id="rel0" Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>
</Relationships>
"""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, text in (("[Content_Types].xml", content_types), ("_rels/.rels", rels), ("3D/3dmodel.model", model)):
            info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            info.create_system = 3
            archive.writestr(info, text.encode())
    atomic_write(path, buffer.getvalue())


def write_3mf(part, path: Path, printer) -> None:
    """Write ``part`` as a 3MF in its print pose, placed at the centre of ``printer``'s bed.

        >>> write_3mf(fixator.part("panel_px"), Path("panel_px.3mf"), PrinterConfig().settings())   # doctest: +SKIP
    """
    x, y, _ = printer.build_volume_mm
    _3mf(part, Path(path), part.material, (float(x) / 2, float(y) / 2))


def _round(value):
    if isinstance(value, float):
        return None if not math.isfinite(value) else round(value, 4)
    if isinstance(value, dict):
        return {str(k): _round(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_round(v) for v in value]
    return value


def check_report(fixator: Fixator) -> dict:
    """fixator.json: ports, every check, each part's print pose (``print_to_frame``: STL/3MF coordinates → the
    fixator's frame) and the settings used."""
    c = fixator.checks
    poses = {p.name: (p.print_to_frame, p.bed_face) for p in fixator.printed_parts}
    return _round({
        "ok": c.ok,
        "problems": list(c.problems),
        "ports": fixator.ports,
        "clearance": {"margin_mm": c.clearance_margin_mm, "min_mm": c.clearance_min_mm, "where_mm": c.clearance_where,
                      "part": c.clearance_part, "ok": c.clearance_ok},
        "uv_line_of_sight": {"clear_radius_mm": c.uv_clear_radius_mm, "ok": c.uv_ok},
        "interference_mm3": c.interference_mm3,
        "min_wall_mm": c.min_wall_mm,
        "parts": {p.name: {"valid_solid": p.valid_solid, "watertight": p.watertight, "wall_min_mm": p.wall_min_mm,
                           "wall_min_where_mm": p.wall_min_where, "wall_ok": p.wall_ok, "bbox_mm": p.bbox_mm,
                           "size_mm": p.size_mm, "fits_build_volume": p.fits_build_volume,
                           "clearance_min_mm": p.clearance_min_mm, "clearance_where_mm": p.clearance_where,
                           "volume_mm3": p.volume_mm3, "print_to_frame": poses[p.name][0],
                           "print_bed_face": poses[p.name][1]} for p in c.parts},
        "settings": fixator.settings,
    })


def write_outputs(directory: Path, fixator: Fixator) -> list[Path]:
    """Write every output file of ``fixator`` into ``directory`` (created if needed); return the paths written."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    volume = fixator.settings.get("printer", {}).get("build_volume_mm", (220.0, 220.0, 250.0))
    bed = (float(volume[0]) / 2, float(volume[1]) / 2)
    step = directory / "fixator.step"
    _step(fixator, step)
    written.append(step)
    for part in fixator.printed_parts:
        stl = directory / f"{part.name}.stl"
        _stl(part.print_mesh(), stl, part.name)
        tmf = directory / f"{part.name}.3mf"
        _3mf(part, tmf, part.material, bed)
        written += [stl, tmf]
    rows = fixator.bom
    bom_csv = directory / "bom.csv"
    table = io.StringIO(newline="")
    writer = csv.writer(table, lineterminator="\n")
    writer.writerow(["part", "kind", "material", "quantity", "notes", "print_time_h", "filament_g"])
    for r in rows:
        writer.writerow([r.part, r.kind, r.material, r.quantity, r.notes,
                         "" if r.print_time_h is None else f"{r.print_time_h:g}",
                         "" if r.filament_g is None else f"{r.filament_g:g}"])
    atomic_write(bom_csv, table.getvalue().encode("utf-8"))
    written.append(bom_csv)
    bom_md = directory / "bom.md"
    lines = ["# Fixator bill of materials", "", "| part | kind | material | qty | print time (h) | filament (g) | notes |",
             "|---|---|---|---:|---:|---:|---|"]
    for r in rows:
        hours = "" if r.print_time_h is None else f"{r.print_time_h:.2f}"
        grams = "" if r.filament_g is None else f"{r.filament_g:.1f}"
        lines.append(f"| {r.part} | {r.kind} | {r.material} | {r.quantity} | {hours} | {grams} | {r.notes} |")
    lines += ["", f"Ports: inlet on ring {fixator.ports['inlet']}, inflation on ring {fixator.ports['inflation']}, "
                  f"illumination (sealing plug) on ring {fixator.ports['illumination']}.", ""]
    atomic_write(bom_md, "\n".join(lines).encode("utf-8"))
    written.append(bom_md)
    report = directory / "fixator.json"
    atomic_write(report, (json.dumps(check_report(fixator), indent=2, sort_keys=True, ensure_ascii=False) + "\n").encode("utf-8"))
    written.append(report)
    if fixator.layout is not None:
        from fixators.drawings import write_drawings
        from fixators.instructions import assembly_instructions
        from fixators.pictures import write_pictures

        pictures = write_pictures(directory, fixator)
        instructions = directory / "instructions.md"
        text = assembly_instructions(fixator, pictures=tuple(p.name for p in pictures))
        atomic_write(instructions, text.encode("utf-8"))
        written += pictures + [instructions]
        written += write_drawings(directory / "drawings", fixator)
    return written

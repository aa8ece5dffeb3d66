"""``assembly.step``: every brick's liquid body as its own exact solid and product, named after the brick.

Each body is a closed triangle mesh in the habitat frame (mm) and becomes an exact B-rep solid
(:func:`fixators.brep.mesh_solid`: one planar face per triangle, nothing decimated). Every brick gets its own
shape, so equal bodies never collapse into one shared STEP product; optional extra solids (fixator parts, already
placed) follow with their own names. The file is byte-identical for identical input: fixed header time stamp,
assembly occurrences numbered in file order, colours renumbered canonically (the helpers of
:mod:`fixators.export`). It is written atomically.

```python
from assembly.step_export import read_step_solids, write_assembly_step

write_assembly_step("out/assembly.step", [("b_0_0_0", V0, F0), ("b_1_0_0", V1, F1)])
read_step_solids("out/assembly.step")   # [("b_0_0_0", 59999.99…, True), ("b_1_0_0", 59999.99…, True)]
```

Size and time: about 1 kB of STEP and 0.25 ms of writing per triangle (plus 0.05 ms to build the solid), i.e. a
47 000-triangle brick is about 50 MB and 15 s; reading it back with :func:`read_step_solids` (and checking it)
takes several times longer.
"""

from __future__ import annotations

import io
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from assembly.files import write_bytes_atomic
from fixators.export import FIXED_TIMESTAMP, canonical_styling

if TYPE_CHECKING:
    import build123d as bd
    from OCP.TopoDS import TopoDS_Shape

ASSEMBLY_LABEL = "assembly"
"""Name of the root product (and of the FILE_NAME header entry)."""

WRITE_PCURVES = False
"""Whether the STEP carries each edge's 2D curve on its faces as well. Off: on planar faces they are redundant
(every reader recomputes them) and they more than double the file of a triangle solid."""

_FILE_NAME = re.compile(rb"FILE_NAME\('([^']*)','[^']*'")
_OCCURRENCE = re.compile(rb"NEXT_ASSEMBLY_USAGE_OCCURRENCE\('[^']*'")


def _deterministic(text: bytes, timestamp: str) -> bytes:
    """The header time stamp fixed, assembly-usage ids (a process-wide counter in OCCT) numbered in file order,
    colours renumbered canonically: the same steps as :func:`fixators.export._step`."""
    text = _FILE_NAME.sub(lambda m: b"FILE_NAME('" + m.group(1) + b"','" + timestamp.encode() + b"'", text, count=1)
    counter = iter(range(1, 1 << 30))
    text = _OCCURRENCE.sub(lambda m: b"NEXT_ASSEMBLY_USAGE_OCCURRENCE('%d'" % next(counter), text)
    return canonical_styling(text)


def _check_names(names: Sequence[str]) -> None:
    seen: set[str] = set()
    for name in names:
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"assembly.step: every solid needs a non-empty name, got {name!r}")
        if name in seen:
            raise ValueError(f"assembly.step: the name {name!r} is used twice (every solid needs its own product name)")
        seen.add(name)


def write_assembly_step(path, bodies: Sequence[tuple[str, np.ndarray, np.ndarray]], *,
                        extra: Sequence[tuple[str, bd.Shape]] = (), timestamp: str = FIXED_TIMESTAMP) -> Path:
    """Write ``bodies`` (``(name, vertices (n, 3) mm in the habitat frame, faces (m, 3))``, each a closed mesh) and
    ``extra`` (``(name, build123d shape)``, already placed) into one STEP assembly at ``path``; return the path.

    Every entry becomes its own product named exactly ``name`` (ValueError on a repeated or empty name, or on a
    mesh that is not closed; an existing file is then left as it was). An extra shape is one product (a compound
    with its solids); one that shares its geometry with an earlier one (``shape.moved(...)``) is copied first, so
    they cannot merge into one product either. ``timestamp`` goes into the header.

    ```python
    bodies = [(p.name, solution.vertices + np.array(p.position) * L, solution.liquid_faces) for p in placements]
    write_assembly_step(Path("out/assembly.step"), bodies, extra=[("step1-b_0_0_0-ring_pz0", ring_solid)])
    ```
    """
    import build123d as bd
    from OCP.BRepBuilderAPI import BRepBuilderAPI_Copy

    from fixators.brep import mesh_solid

    path = Path(path)
    bodies, extra = list(bodies), list(extra)
    _check_names([b[0] for b in bodies] + [e[0] for e in extra])
    if not bodies and not extra:
        raise ValueError("assembly.step: nothing to write")
    children = []
    for name, vertices, faces in bodies:
        try:
            solid = mesh_solid(vertices, faces)
        except ValueError as error:
            raise ValueError(f"assembly.step: body {name!r}: {error}") from None
        solid.label = name
        children.append(solid)
    used: list = []
    for name, shape in extra:
        wrapped = getattr(shape, "wrapped", None)
        if wrapped is None or wrapped.IsNull():
            raise ValueError(f"assembly.step: extra solid {name!r} is empty")
        if any(wrapped.IsPartner(other) for other in used):
            wrapped = BRepBuilderAPI_Copy(wrapped).Shape()  # its own geometry, hence its own product
        used.append(wrapped)
        part = bd.Shape.cast(wrapped)  # a new wrapper: the caller's shape keeps its label and parent
        part.label = name
        part.color = getattr(shape, "color", None)
        children.append(part)
    assembly = bd.Compound(children=children)
    assembly.label = ASSEMBLY_LABEL
    buffer = io.BytesIO()
    bd.export_step(assembly, buffer, write_pcurves=WRITE_PCURVES, timestamp=timestamp)
    write_bytes_atomic(path, _deterministic(buffer.getvalue(), timestamp))
    return path


def read_step_shapes(path) -> list[tuple[str, TopoDS_Shape]]:
    """Every solid of a STEP file as a fab shop's CAD sees it: ``(product name, TopoDS_Solid placed in the file
    frame)``, in file order, read with OCCT's XCAF reader (names from the product labels).

    ```python
    for name, solid in read_step_shapes("out/assembly.step"): ...
    ```
    """
    from OCP.collections import Sequence_TDF_Label
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.STEPCAFControl import STEPCAFControl_Reader
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name
    from OCP.TDF import TDF_Label
    from OCP.TDocStd import TDocStd_Document
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopLoc import TopLoc_Location
    from OCP.XCAFApp import XCAFApp_Application
    from OCP.XCAFDoc import XCAFDoc_DocumentTool, XCAFDoc_ShapeTool

    document = TDocStd_Document(TCollection_ExtendedString("MDTV-XCAF"))
    XCAFApp_Application.GetApplication_s().InitDocument(document)
    reader = STEPCAFControl_Reader()
    reader.SetNameMode(True)
    if reader.ReadFile(str(path)) != IFSelect_ReturnStatus.IFSelect_RetDone or not reader.Transfer(document):
        raise ValueError(f"{path}: not a readable STEP file")
    tool = XCAFDoc_DocumentTool.ShapeTool_s(document.Main())

    def name_of(label) -> str:
        attribute = TDataStd_Name()
        if label.FindAttribute(TDataStd_Name.GetID_s(), attribute):
            return attribute.Get().ToExtString()
        return ""

    found: list[tuple[str, TopoDS_Shape]] = []

    def walk(label, location) -> None:
        if XCAFDoc_ShapeTool.IsAssembly_s(label):
            components = Sequence_TDF_Label()
            XCAFDoc_ShapeTool.GetComponents_s(label, components, False)
            for i in range(1, components.Length() + 1):
                component = components.Value(i)
                referred = TDF_Label()
                XCAFDoc_ShapeTool.GetReferredShape_s(component, referred)
                walk(referred, location.Multiplied(XCAFDoc_ShapeTool.GetLocation_s(component)))
            return
        shape = XCAFDoc_ShapeTool.GetShape_s(label)
        explorer = TopExp_Explorer(shape.Moved(location), TopAbs_SOLID)
        while explorer.More():
            found.append((name_of(label), explorer.Current()))
            explorer.Next()

    roots = Sequence_TDF_Label()
    tool.GetFreeShapes(roots)
    for i in range(1, roots.Length() + 1):
        walk(roots.Value(i), TopLoc_Location())
    return found


def read_step_solids(path) -> list[tuple[str, float, bool]]:
    """``(product name, volume mm³, BRepCheck valid)`` of every solid in a STEP file, in file order.

    ```python
    assert [n for n, _, ok in read_step_solids("out/assembly.step") if ok] == ["b_0_0_0", "b_1_0_0"]
    ```
    """
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    from fixators.brep import solid_is_valid

    result = []
    for name, solid in read_step_shapes(path):
        properties = GProp_GProps()
        BRepGProp.VolumeProperties_s(solid, properties)
        result.append((name, float(properties.Mass()), solid_is_valid(solid)))
    return result

"""Plan outputs: plan.json, plan.md, assembly.step (named solids), build-order.png. Deterministic content."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from assembly.collisions import CollisionReport, solution_for
from assembly.compat import fmt_pos
from assembly.planner import Plan
from bricks.units import mm3_to_ml

STEP_TIMESTAMP = "2000-01-01T00:00:00"
"""Fixed STEP header time stamp, so identical input gives a byte-identical file."""


def step_volumes(plan: Plan, placements: Sequence, solutions) -> list[tuple[float | None, str]]:
    """Polymer volume of each step (mm³) and where it comes from (solution, spec, or unknown)."""
    by_name = {p.name: p for p in placements}
    result = []
    for step in plan.steps:
        placement = by_name[step.brick]
        solution = solution_for(solutions, placement)
        if solution is not None:
            result.append((float(solution.volume), "solution" if solution.converged else "solution (not converged)"))
        elif isinstance(placement.spec.volume, float):
            result.append((placement.spec.volume, "spec"))
        else:
            result.append((None, "unknown"))
    return result


def plan_data(plan: Plan, placements: Sequence, solutions=None, collisions: CollisionReport | None = None) -> dict:
    data = plan.to_dict()
    cumulative = 0.0
    known = True
    for step, (volume, source) in zip(data["steps"], step_volumes(plan, placements, solutions), strict=True):
        step["polymer_volume_mm3"] = None if volume is None else round(volume, 6)
        step["volume_source"] = source
        if volume is None:
            known = False
        else:
            cumulative += volume
        step["cumulative_volume_mm3"] = round(cumulative, 6) if known else None
    data["total_polymer_volume_mm3"] = round(cumulative, 6) if known else None
    data["collisions"] = collisions.to_dict() if collisions is not None else {
        "checked": False, "message": "not checked: no collision check was run"}
    return data


def _ml(value: float | None) -> str:
    return "–" if value is None else f"{mm3_to_ml(value):.3f}"


def render_markdown(data: dict) -> str:
    lines = [f"# Assembly plan: {data['bricks']} bricks of {data['size_mm']:g} mm", ""]
    total = data["total_polymer_volume_mm3"]
    lines += [f"- polymer in total: {_ml(total)} ml", f"- fixator variants: {data['fixator_variants']}",
              f"- distinct brick configurations (one solve each): {len(data['canonical_keys'])}",
              f"- collision check: {data['collisions']['message']}", "", "## Why this order", ""]
    lines += [f"{i}. {rule}" for i, rule in enumerate(data["rules"], 1)]
    if data["notes"]:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in data["notes"]]
    collisions = {s["step"]: s for s in data["collisions"].get("steps", [])}
    lines += ["", "## Steps", "",
              "| step | brick | position | cured neighbours | held faces (fixator) | inlet | illumination | variant "
              "| polymer (ml) | cumulative (ml) | fixator overlap (mm³) |",
              "|---:|---|---|---|---|---|---|---:|---:|---:|---:|"]
    for s in data["steps"]:
        cured = ", ".join(f"{c['brick']} ({c['face']})" for c in s["cured_neighbours"]) or "–"
        c = collisions.get(s["step"])
        overlap = (f"{c['overlap_volume_mm3']:.3g}" if c and c["checked"] else "not checked")
        lines.append(f"| {s['step']} | {s['brick']} | {fmt_pos(tuple(s['position']))} | {cured} | "
                     f"{' '.join(s['held_faces']) or '–'} | {s['ports']['inlet']} | {s['ports']['illumination']} | "
                     f"{s['fixator_variant']} | {_ml(s['polymer_volume_mm3'])} | {_ml(s['cumulative_volume_mm3'])} | "
                     f"{overlap} |")
    lines += ["", "## Fixator variants", "", "| variant | canonical brick | held faces (canonical frame) | steps |",
              "|---:|---|---|---|"]
    for v in data["variants"]:
        steps = v["steps"]
        shown = ", ".join(str(x) for x in steps[:12]) + (f" … ({len(steps)} steps)" if len(steps) > 12 else "")
        lines.append(f"| {v['variant']} | {v['canonical_key']} | {' '.join(v['held_faces'])} | {shown} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------- STEP


def coarse(vertices: np.ndarray, faces: np.ndarray, max_triangles: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering down to at most ``max_triangles`` (for the assembly STEP only; deterministic)."""
    vertices, faces = np.asarray(vertices, float), np.asarray(faces, np.int64)
    if len(faces) <= max_triangles:
        return vertices, faces
    extent = float(np.ptp(vertices, axis=0).max()) or 1.0
    h = extent / 64.0
    while True:
        keys = np.floor(vertices / h).astype(np.int64)
        _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.ravel()
        tri = inverse[faces]
        good = (tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])
        tri = tri[good]
        tri = np.unique(tri, axis=0) if len(tri) else tri
        if len(tri) <= max_triangles:
            # representative vertex: the mean of its cluster
            sums = np.zeros((len(first), 3))
            np.add.at(sums, inverse, vertices)
            counts = np.bincount(inverse, minlength=len(first))[:, None]
            return sums / counts, tri
        h *= 1.5


def mesh_shape(vertices: np.ndarray, faces: np.ndarray):
    """An OCP solid of planar triangles with shared vertices and edges (built directly: no sewing, fast)."""
    from OCP.BRep import BRep_Builder
    from OCP.BRepBuilderAPI import (
        BRepBuilderAPI_MakeEdge,
        BRepBuilderAPI_MakeFace,
        BRepBuilderAPI_MakeVertex,
        BRepBuilderAPI_MakeWire,
    )
    from OCP.gp import gp_Pnt
    from OCP.TopoDS import TopoDS_Shell, TopoDS_Solid

    builder = BRep_Builder()
    shell = TopoDS_Shell()
    builder.MakeShell(shell)
    points = [BRepBuilderAPI_MakeVertex(gp_Pnt(*map(float, v))).Vertex() for v in vertices]
    edges: dict[tuple[int, int], object] = {}

    def edge(a: int, b: int):
        key = (a, b) if a < b else (b, a)
        if key not in edges:
            edges[key] = BRepBuilderAPI_MakeEdge(points[key[0]], points[key[1]]).Edge()
        return edges[key]

    count = 0
    for a, b, c in np.asarray(faces, dtype=np.int64).tolist():
        wire = BRepBuilderAPI_MakeWire(edge(a, b), edge(b, c), edge(c, a))
        if not wire.IsDone():
            continue
        face = BRepBuilderAPI_MakeFace(wire.Wire(), True)
        if face.IsDone():
            builder.Add(shell, face.Face())
            count += 1
    shell.Closed(True)
    solid = TopoDS_Solid()
    builder.MakeSolid(solid)
    builder.Add(solid, shell)
    return solid


def write_step(path: Path, plan: Plan, placements: Sequence, solutions, fixators: Mapping | None = None,
               max_triangles: int = 1500) -> Path:
    """assembly.step: every brick's liquid body as a solid named after the brick (optionally each step's fixator
    parts, named ``step<k>-<brick>-fixator<i>``), placed at its lattice position."""
    from build123d import Compound, Location, Solid, export_step

    by_name = {p.name: p for p in placements}
    size = plan.size
    shapes: dict[int, object] = {}
    keep: list = []
    children = []
    for step in plan.steps:
        placement = by_name[step.brick]
        offset = tuple(float(c) * size for c in placement.position)
        solution = solution_for(solutions, placement)
        if solution is not None:
            key = id(solution)
            if key not in shapes:
                v, f = coarse(solution.vertices, solution.liquid_faces, max_triangles)
                shapes[key] = mesh_shape(v, f)
                keep.append(solution)
            raw = shapes[key]
            body = Solid(raw).moved(Location(offset))
            body.label = placement.name
            children.append(body)
        for i, mesh in enumerate((fixators or {}).get(step.brick, ()) or ()):
            mesh = getattr(mesh, "mesh", mesh)
            v, f = coarse(mesh.vertices, mesh.faces, max_triangles)
            raw = mesh_shape(v, f)
            part = Solid(raw).moved(Location(offset))
            part.label = f"step{step.index}-{placement.name}-fixator{i}"
            children.append(part)
    if not children:
        raise ValueError("no solved bodies to write into assembly.step")
    assembly = Compound(children=children)
    assembly.label = "assembly"
    export_step(assembly, str(path), timestamp=STEP_TIMESTAMP)
    # OCCT numbers assembly occurrences with a process-wide counter: renumber them so the file only depends
    # on the input
    text = path.read_text(encoding="utf-8")
    counter = iter(range(1, 1 << 30))
    text = re.sub(r"NEXT_ASSEMBLY_USAGE_OCCURRENCE\('\d+'", lambda m: f"NEXT_ASSEMBLY_USAGE_OCCURRENCE('{next(counter)}'", text)
    path.write_text(text, encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------- picture


def write_picture(path: Path, plan: Plan) -> Path:
    """build-order.png: every brick a cube coloured by its step (viridis: early dark, late bright)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    positions = np.array([s.position for s in plan.steps], dtype=int)
    lo = positions.min(axis=0)
    dims = positions.max(axis=0) - lo + 1
    filled = np.zeros(dims, dtype=bool)
    colours = np.zeros((*dims, 4))
    cmap = matplotlib.colormaps["viridis"]
    n = len(plan.steps)
    for step in plan.steps:
        i, j, k = np.array(step.position) - lo
        filled[i, j, k] = True
        colours[i, j, k] = cmap((step.index - 1) / max(n - 1, 1))
    figure = plt.figure(figsize=(6, 5), dpi=100)
    axes = figure.add_subplot(projection="3d")
    axes.voxels(filled, facecolors=colours, edgecolor=(0, 0, 0, 0.3), linewidth=0.3)
    if n <= 40:
        for step in plan.steps:
            c = np.array(step.position) - lo + 0.5
            axes.text(*c, str(step.index), ha="center", va="center", fontsize=7, color="white")
    axes.set_box_aspect(tuple(int(d) for d in dims))
    axes.set_xlabel("i (x)")
    axes.set_ylabel("j (y)")
    axes.set_zlabel("k (z)")
    axes.set_title(f"Build order: {n} bricks (colour = step)")
    mappable = matplotlib.cm.ScalarMappable(cmap=cmap, norm=matplotlib.colors.Normalize(1, max(n, 2)))
    figure.colorbar(mappable, ax=axes, shrink=0.6, label="step")
    figure.savefig(path, metadata={"Software": None})
    plt.close(figure)
    return path


def write_outputs(directory, plan: Plan, placements: Sequence, solutions, fixators: Mapping | None = None, *,
                  collisions: CollisionReport | None = None, picture: bool = True, step_file: bool = True,
                  max_triangles: int = 1500) -> list[Path]:
    """Write plan.json, plan.md, assembly.step and build-order.png into ``directory``; return the paths.

    ``solutions``: ``{brick name: SolveResult}`` in each brick's own frame (or a :class:`SolutionCache`);
    ``fixators``: optional ``{brick name: [trimesh meshes]}`` in the brick frame, added to assembly.step.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    data = plan_data(plan, placements, solutions, collisions)
    written = []
    path = directory / "plan.json"
    path.write_text(json.dumps(data, indent=1, sort_keys=True, ensure_ascii=False) + "\n", encoding="utf-8")
    written.append(path)
    path = directory / "plan.md"
    path.write_text(render_markdown(data), encoding="utf-8")
    written.append(path)
    if step_file and solutions is not None:
        written.append(write_step(directory / "assembly.step", plan, placements, solutions, fixators, max_triangles))
    if picture:
        written.append(write_picture(directory / "build-order.png", plan))
    return written

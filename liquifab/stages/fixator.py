"""Stage ``fixator``: the fixture hardware, one fixator per variant of the plan, placed and checked per step.

Everything per step comes from the plan (``context.habitat``): the faces a fixator holds, the faces against cured
bricks (no part there), the port rings. A lone brick's fixator is written at the top of the output folder, in
the brick's frame. An assembly writes

* ``fixators/v<k>/`` — one fixator per variant, in the variant's frame (the canonical brick's): fixator.step, STL
  and 3MF per printed part, bom.csv, bom.md, fixator.json, instructions.md, drawings/ (DXF and SVG per part,
  drawings.pdf);
* ``steps/<NN>-<brick>/placement.json`` — which variant the step uses, every part with its file and its
  ``world_transform`` (4×4, mm: part file → habitat frame), the direction it leaves in, and the step's collision
  and removal checks against the bricks cured before it;
* ``fixators/habitat-bom.csv`` and ``.md`` — what to print for the whole habitat.

Every variant is a task on the compute engine (:mod:`liquifab.compute`, like the solves): :func:`build_variant`
builds it and writes its files on a worker (or in this process) and sends back a :class:`VariantOutcome` — the
files' bytes and the fixator pickled by :func:`dumps_fixator` — so the folder is the same whatever the scheduler;
the collision checks, placements and habitat files are made here from the returned fixators, in plan order.
"""

from __future__ import annotations

import copyreg
import csv
import io
import json
import pickle
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from liquifab.stages import STAGE_HELP, Context, Stage, StageError, StageReport

FIXATOR_IMPORTS = ("fixators.build", "fixators.export")
"""What a fixator task imports (build123d, OpenCascade, the drawings' ezdxf)."""


@dataclass(frozen=True)
class VariantOutcome:
    """What a fixator task sends back (picklable, whatever machine built it): the files ``write_outputs`` wrote,
    as ``(path relative to the variant's folder, bytes)`` in the order written, and the :class:`fixators.Fixator`
    itself pickled by :func:`dumps_fixator` (its build123d solids as OpenCascade's binary B-rep)."""

    variant: str
    files: tuple[tuple[str, bytes], ...]
    fixator: bytes


def build_variant(spec, solution, printer, config, held_faces, against_cured, variant: str) -> VariantOutcome:
    """Build one fixator variant and write its files: the task of one variant, on a worker or in this process.

        >>> outcome = build_variant(spec, solution, PrinterConfig(), FixatorConfig(), [Face.PX], [], "v0")  # doctest: +SKIP
        >>> [name for name, _ in outcome.files][:2]                                                       # doctest: +SKIP
        ['fixator.step', 'ring_px0.stl']

    A :class:`fixators.FixatorError` propagates (the compute engine turns it into a ``TaskFailure``)."""
    import fixators

    fixator = fixators.build_fixator(spec, solution, printer, config, held_faces=held_faces,
                                     against_cured=against_cured, variant=variant)
    with tempfile.TemporaryDirectory(prefix="liquifab-fixator-") as tmp:
        folder = Path(tmp) / variant
        written = fixators.write_outputs(folder, fixator)
        files = tuple((path.relative_to(folder).as_posix(), path.read_bytes()) for path in written)
    return VariantOutcome(variant, files, dumps_fixator(fixator))


def _shape_from(data: bytes):
    """A TopoDS_Shape from OpenCascade's binary B-rep (:func:`dumps_fixator`)."""
    from build123d.topology import downcast
    from OCP.BinTools import BinTools
    from OCP.TopoDS import TopoDS_Shape

    shape = TopoDS_Shape()
    BinTools.Read_s(shape, io.BytesIO(data))
    return downcast(shape)


def _location_from(values: tuple[float, ...]):
    """A TopLoc_Location from the 12 entries of its gp_Trsf (exact doubles)."""
    from OCP.gp import gp_Trsf
    from OCP.TopLoc import TopLoc_Location

    transform = gp_Trsf()
    transform.SetValues(*values)
    return TopLoc_Location(transform)


def _colour_from(rgba: tuple[float, float, float, float]):
    from OCP.Quantity import Quantity_ColorRGBA

    return Quantity_ColorRGBA(*rgba)


def _dropped() -> None:
    """What a build123d shape's ``_history`` (the provenance of the boolean operations that made it, an OpenCascade
    ``BRepTools_History``) becomes in a pickled Fixator: nothing reads it once the part is built."""
    return None


def _reducers() -> dict:
    """``copyreg``-style reducers for the OpenCascade objects inside a Fixator (they have no pickle support)."""
    from OCP.BinTools import BinTools
    from OCP.BRepTools import BRepTools_History
    from OCP.Quantity import Quantity_ColorRGBA
    from OCP.TopLoc import TopLoc_Location
    from OCP.TopoDS import (
        TopoDS_Compound,
        TopoDS_CompSolid,
        TopoDS_Edge,
        TopoDS_Face,
        TopoDS_Shape,
        TopoDS_Shell,
        TopoDS_Solid,
        TopoDS_Vertex,
        TopoDS_Wire,
    )

    def shape(value):
        buffer = io.BytesIO()
        BinTools.Write_s(value, buffer)
        return _shape_from, (buffer.getvalue(),)

    def location(value):
        transform = value.Transformation()
        return _location_from, (tuple(transform.Value(r, c) for r in (1, 2, 3) for c in (1, 2, 3, 4)),)

    def colour(value):
        rgb = value.GetRGB()
        return _colour_from, ((rgb.Red(), rgb.Green(), rgb.Blue(), value.Alpha()),)

    table = {kind: shape for kind in (TopoDS_Shape, TopoDS_Compound, TopoDS_CompSolid, TopoDS_Solid, TopoDS_Shell,
                                      TopoDS_Face, TopoDS_Wire, TopoDS_Edge, TopoDS_Vertex)}
    return {**table, TopLoc_Location: location, Quantity_ColorRGBA: colour,
            BRepTools_History: lambda value: (_dropped, ())}


def dumps_fixator(fixator) -> bytes:
    """``fixator`` pickled, its OpenCascade objects included (binary B-rep, transforms and colours as doubles);
    :func:`pickle.loads` gives it back wherever liquifab is installed. Meshes, checks and BOM come back exactly; the
    solids are the same geometry but not the same B-rep bytes (a STEP written again from them was 0.2 % longer:
    each shape is serialized on its own, and the boolean history is dropped), so the stage always writes the files
    the task wrote and every engine hands the later stages the round-tripped fixator.

        >>> pickle.loads(dumps_fixator(fixator)).checks == fixator.checks       # doctest: +SKIP
        True
    """
    buffer = io.BytesIO()
    pickler = pickle.Pickler(buffer, protocol=pickle.HIGHEST_PROTOCOL)
    pickler.dispatch_table = {**copyreg.dispatch_table, **_reducers()}
    pickler.dump(fixator)
    return buffer.getvalue()


class _Failed(Exception):
    """A fixator that cannot be built for a solved body: the stage reports FAILED (the solutions stay written)."""


def _variant_task(context: Context, build, solution):
    """The compute task of one variant (its key from the inputs' content: equal work on a shared cluster is one)."""
    import hashlib

    from fixators import PrinterConfig
    from liquifab.compute import Task

    printer = context.project.printer or PrinterConfig()
    variant = build.variant
    args = (build.spec, solution, printer, build.config, tuple(variant.held_faces), tuple(variant.against_cured),
            variant.name)
    digest = hashlib.sha256(pickle.dumps((build.spec.model_dump(mode="json"), printer.model_dump(mode="json"),
                                          build.config.model_dump(mode="json"), [str(f) for f in args[4]],
                                          [str(f) for f in args[5]], variant.name, solution.area,
                                          np.asarray(solution.vertices).tobytes()))).hexdigest()[:32]
    held_rings = sum(1 for ring in build.spec.rings if ring.face in variant.held_faces)
    return Task(key=f"liquifab-fixator-{variant.name}-{digest}", label=build.label or f"fixator {variant.name}",
                function=build_variant, args=args, priority=float(held_rings), imports=FIXATOR_IMPORTS)


def _build_all(context: Context, builds, solutions: list) -> list:
    """Every variant built as a task on the compute engine; ``[(fixator, files)]`` in plan order. The first variant
    (in plan order) that cannot be built raises :class:`_Failed` after the variants before it were kept."""
    from liquifab.compute import SPAWN, TaskFailure, resolve_settings, run_tasks

    compute = context.compute or resolve_settings(context.project.compute)
    tasks = [_variant_task(context, build, solution) for build, solution in zip(builds, solutions, strict=True)]
    # spawned workers: OpenCascade's thread pool (parallel meshing) does not survive a fork of this process
    outcomes = run_tasks(tasks, compute, console=context.console, title="fixator", start_method=SPAWN)
    built = []
    for build, outcome in zip(builds, outcomes, strict=True):
        if isinstance(outcome, TaskFailure):  # the solve stays written; this stage is marked FAILED
            return built + [_Failed(f"{build.label}{outcome.message}")]
        built.append((pickle.loads(outcome.fixator), outcome.files))
    return built


def _write_files(folder: Path, files: tuple[tuple[str, bytes], ...], root: Path) -> list[str]:
    """A task's files written under ``folder``; their paths relative to ``root`` (the output folder)."""
    names = []
    for name, data in files:
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        names.append(str(path.relative_to(root)))
    return names


def _summarise(fixator, key: str, summary: dict, problems: list[str]) -> None:
    checks = fixator.checks
    summary[f"{key}printed parts"] = len(fixator.printed_parts)
    summary[f"{key}clearance min (mm)"] = round(checks.clearance_min_mm, 2)
    summary[f"{key}wall min (mm)"] = round(min(checks.wall_min_mm.values()), 2)
    summary[f"{key}ports"] = ", ".join(f"{k} {v}" for k, v in fixator.ports.items())
    problems += [f"{key.strip()}: {p}" if key else p for p in checks.problems]


def _report(files: list[str], summary: dict, problems: list[str]) -> StageReport:
    summary["problems"] = len(problems)
    if problems:
        return StageReport(files=tuple(files), summary=summary, ok=False,
                           message="fixator checks failed: " + "; ".join(problems[:5]) + (" …" if len(problems) > 5 else ""))
    return StageReport(files=tuple(files), summary=summary)


def _canonical_solution(context: Context, spec):
    if context.solution_cache is not None:
        return context.solution_cache.get(spec)
    raise StageError("fixator: no solved liquid bodies (run the solve stage first)")


def run(context: Context) -> StageReport:
    habitat = context.habitat
    if habitat is None:
        raise StageError("fixator: no plan (run the plan stage first)")
    files: list[str] = []
    try:
        return _run(context, files)
    except _Failed as error:
        return StageReport(files=tuple(files), ok=False, message=f"fixator cannot be built: {error}")


def _run(context: Context, files: list[str]) -> StageReport:
    from liquifab.planning import variant_builds

    habitat = context.habitat
    summary: dict[str, object] = {}
    problems: list[str] = []
    builds = variant_builds(context.project, habitat)
    if not habitat.is_assembly:
        (brick,) = context.project.bricks
        (build,) = builds
        liquid = context.solutions.get(brick.name)
        if liquid is None:
            raise StageError(f"fixator: no solved liquid body for brick {brick.name!r} (run the solve stage first)")
        (built,) = _build_all(context, builds, [liquid])
        if isinstance(built, _Failed):
            raise built
        fixator, written = built
        context.fixators[build.variant.name] = fixator
        files += _write_files(context.out_dir, written, context.out_dir)
        _summarise(fixator, "", summary, problems)
        return _report(files, summary, problems)

    canonical_specs = {}
    for build in builds:
        canonical_specs.setdefault(build.variant.canonical_key, build.spec)
    solutions = [_canonical_solution(context, build.spec) for build in builds]
    for build, built in zip(builds, _build_all(context, builds, solutions)):  # stops at a failed variant
        if isinstance(built, _Failed):
            raise built
        fixator, written = built
        variant = build.variant
        context.fixators[variant.name] = fixator
        files += _write_files(context.out_dir / "fixators" / variant.name, written, context.out_dir)
        _summarise(fixator, f"{variant.name} ", summary, problems)
    report = _collisions(context, canonical_specs)
    files += _write_placements(context, report)
    files += _write_habitat_bom(context)
    if context.project.assembly is not None and context.project.assembly.include_fixators_in_step:
        files += _write_assembly_step_with_fixators(context)
    files += _write_habitat_3dm_with_fixators(context)
    summary["collision and removal check"] = report.message
    problems += report.errors()
    return _report(files, summary, problems)


def _collisions(context: Context, canonical_specs: dict):
    """Every step's parts against the bricks cured before it: in place and on the way out."""
    from rich.progress import Progress

    from assembly.collisions import PartShape, check_steps

    habitat = context.habitat
    plan = habitat.plan
    parts = {}
    for variant in plan.variants:
        fixator = context.fixators[variant.name]
        parts[variant.index] = [PartShape(p.name, np.asarray(p.mesh.vertices), np.asarray(p.mesh.faces), p.face)
                                for p in fixator.printed_parts]
    bodies = {}
    for key, spec in canonical_specs.items():
        solution = _canonical_solution(context, spec)
        bodies[key] = (np.asarray(solution.vertices), solution.liquid_faces)
    config = context.project.assembly
    tolerance = config.collision_tolerance_mm3 if config is not None else 1e-3
    with Progress(console=context.console, transient=True) as progress:
        task = progress.add_task("check steps against cured bricks", total=len(plan.steps))
        return check_steps(plan, parts, bodies, tolerance_mm3=tolerance,
                           progress=lambda done, total: progress.update(task, completed=done))


def part_world_transform(variant_to_world: list[list[float]], part) -> list[list[float]]:
    """``world_transform`` of a part's files: its print pose (STL/3MF coordinates → variant frame,
    ``part.print_to_frame``) followed by the step's variant → habitat motion.

        >>> part_world_transform(world_transform((1, 0, 0), 80.0), fixator.part("ring_px0"))   # doctest: +SKIP
    """
    matrix = np.asarray(variant_to_world, float)
    if part.print_to_frame is not None:
        matrix = matrix @ np.asarray(part.print_to_frame, float)
    return [[round(float(x), 6) + 0.0 for x in row] for row in matrix]


def _placement(context: Context, step, collision) -> dict:
    from assembly.outputs import step_folder, world_transform

    plan = context.habitat.plan
    variant = plan.variants[step.variant]
    fixator = context.fixators[variant.name]
    to_brick = step.to_variant.inverse()
    to_variant_labels = context.habitat.placement(step.brick).spec.ring_labels_rotated(step.to_variant)
    labels = {v: b for b, v in to_variant_labels.items()}  # variant-frame ring label -> the brick's own label
    transform = world_transform(step.position, plan.size, np.array(to_brick.matrix, float))
    parts = []
    for part in fixator.printed_parts:
        parts.append({"name": part.name, "file": f"fixators/{variant.name}/{part.name}.stl",
                      "file_3mf": f"fixators/{variant.name}/{part.name}.3mf", "role": part.role,
                      "face": to_brick.face(part.face).value, "ring": labels[part.ring] if part.ring else None,
                      "world_transform": part_world_transform(transform, part), "print_bed_face": part.bed_face,
                      "removal_direction": [int(c) for c in to_brick.apply(part.face.normal)]})
    return {"step": step.index, "brick": step.brick, "position": list(step.position), "size_mm": plan.size,
            "folder": step_folder(step, len(plan.steps)), "variant": variant.name,
            "variant_folder": f"fixators/{variant.name}",
            "variant_to_brick": [list(r) for r in to_brick.matrix], "world_transform": transform,
            "held_faces": [f.value for f in step.held_faces], "against_cured": [f.value for f in step.against_cured],
            "ports": step.ports.to_dict(), "parts": parts, "checks": collision.to_dict()}


def _write_placements(context: Context, report) -> list[str]:
    from assembly.outputs import step_folder

    plan = context.habitat.plan
    files = []
    for step, collision in zip(plan.steps, report.steps, strict=True):
        folder = context.out_dir / step_folder(step, len(plan.steps))
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "placement.json"
        path.write_text(json.dumps(_placement(context, step, collision), indent=1, sort_keys=True) + "\n", encoding="utf-8")
        files.append(str(path.relative_to(context.out_dir)))
    return files


def _write_assembly_step_with_fixators(context: Context) -> list[str]:
    """assembly.step again, with every step's fixator parts placed (``[assembly] include_fixators_in_step``),
    named ``step<k>-<brick>-<part>``."""
    import build123d as bd

    from assembly.step_export import write_assembly_step
    from liquifab.stages.plan import habitat_meshes

    plan = context.habitat.plan
    extra = []
    for step in plan.steps:
        variant = plan.variants[step.variant]
        rotation = np.array(step.to_variant.inverse().matrix, float)
        origin = np.asarray(step.position, float) * plan.size
        location = bd.Location(bd.Plane(origin=tuple(origin), x_dir=tuple(rotation[:, 0]), z_dir=tuple(rotation[:, 2])))
        for part in context.fixators[variant.name].printed_parts:
            extra.append((f"step{step.index}-{step.brick}-{part.name}", part.solid.moved(location)))
    meshes = habitat_meshes(context)
    bodies = [(s.brick, *meshes[s.brick]) for s in plan.steps if s.brick in meshes]
    write_assembly_step(context.out_dir / "assembly.step", bodies, extra=extra)
    return ["assembly.step"]


def _write_habitat_3dm_with_fixators(context: Context) -> list[str]:
    """habitat.3dm again (the plan stage wrote the shells), with every step's fixator parts placed on hidden
    per-step layers."""
    from assembly.rhino_export import HabitatPart, write_habitat_3dm
    from liquifab.stages.plan import habitat_bodies, habitat_meshes

    plan = context.habitat.plan
    meshes = habitat_meshes(context)
    if not meshes:
        return []
    parts = []
    for step in plan.steps:
        rotation = np.array(step.to_variant.inverse().matrix, float)  # variant frame -> the brick's axes
        origin = np.asarray(step.position, float) * plan.size
        for part in context.fixators[plan.variants[step.variant].name].printed_parts:
            vertices = np.asarray(part.mesh.vertices, float) @ rotation.T + origin
            parts.append(HabitatPart(step.index, step.brick, part.name, vertices, np.asarray(part.mesh.faces)))
    write_habitat_3dm(context.out_dir, habitat_bodies(context, meshes), parts)
    return ["habitat.3dm"]


def _write_habitat_bom(context: Context) -> list[str]:
    """What the fab shop prints for the whole habitat: each variant once (reused by its steps), part by part."""
    plan = context.habitat.plan
    rows = []
    for variant in plan.variants:
        fixator = context.fixators[variant.name]
        for part in fixator.printed_parts:
            rows.append({"variant": variant.name, "part": part.name, "kind": "printed",
                         "file": f"fixators/{variant.name}/{part.name}.stl", "quantity": 1,
                         "used_in_steps": len(variant.steps), "step_numbers": " ".join(map(str, variant.steps)),
                         "notes": part.role})
        for row in fixator.bom:
            if row.kind != "printed":
                rows.append({"variant": variant.name, "part": row.part, "kind": row.kind, "file": "",
                             "quantity": row.quantity, "used_in_steps": len(variant.steps),
                             "step_numbers": " ".join(map(str, variant.steps)), "notes": row.notes})
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    folder = context.out_dir / "fixators"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "habitat-bom.csv").write_text(buffer.getvalue(), encoding="utf-8")
    printed = [r for r in rows if r["kind"] == "printed"]
    lines = ["# Habitat bill of materials", "",
             f"{len(plan.steps)} steps use {len(plan.variants)} fixator variants. Print each variant once and reuse it "
             f"for its steps (demold, clean, reassemble): {len(printed)} printed parts in all.", "",
             "| variant | steps using it | printed parts | other items per fixator |", "|---|---:|---|---|"]
    for variant in plan.variants:
        fixator = context.fixators[variant.name]
        others = "; ".join(f"{r.quantity} × {r.part}" for r in fixator.bom if r.kind != "printed")
        lines.append(f"| {variant.name} | {len(variant.steps)} | {', '.join(p.name for p in fixator.printed_parts)} | "
                     f"{others} |")
    (folder / "habitat-bom.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return ["fixators/habitat-bom.csv", "fixators/habitat-bom.md"]


STAGE = Stage(name="fixator", help=STAGE_HELP.get("fixator", "Design the fixator hardware for every brick."),
              requires=("solve", "plan"), run=run,
              shell_only="the sheet model is a design view (zero thickness), there is nothing to hold")

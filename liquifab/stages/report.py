"""Stage ``report``: pictures of every distinct solved brick and the self-contained ``report.html``.

Writes, for a single brick, ``thickness.png``, ``section.png``, ``convergence.png``, ``liquid.glb`` (and
``fixator.png`` when the fixator stage wrote part STLs) next to the solution; for several bricks the same
under ``report/<brick>/`` (one set per distinct shape). ``report.html`` embeds the pictures (data URIs), lists
the checks and verdicts of every stage that ran before it, the key numbers, and links every file of the
output folder. Runs last in ``build``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from liquifab.stages import STAGE_HELP, Context, Stage, StageError, StageReport, distinct_solved_bricks


def _solution_checks(name: str, model, result, project) -> list:
    from liquifab.report.html import Check

    checks = [Check(name, "solve converged", "pass" if result.converged else "fail", result.reason)]
    if result.target_volume:
        error = abs(result.volume - result.target_volume) / result.target_volume
        allowed = project.solver.volume_tolerance
        checks.append(Check(name, "volume error", "pass" if error <= max(allowed, 1e-9) else "fail",
                            f"|V − V₀| / V₀ = {error:.1e} (allowed {allowed:g}); V = {result.volume:.6g} mm³"))
    if result.thickness_min is not None:
        checks.append(Check(name, "wall closed (inner and outer surfaces apart)",
                            "pass" if result.thickness_min > 0 else "fail",
                            f"wall {result.thickness_min:.3g}–{result.thickness_max:.3g} mm, "
                            f"mean {result.thickness_mean:.3g} mm"))
    checks.append(Check(name, "mean curvature constant", "info",
                        f"H = {result.mean_curvature:.6g} /mm, spread over free vertices {result.mean_curvature_spread:.2g} /mm"))
    if result.stable is not None:
        checks.append(Check(name, "stable equilibrium", "pass" if result.stable else "fail",
                            "no descent direction of the constrained Hessian" if result.stable else "a descent direction exists"))
    return checks


def _fixator_checks(out_dir: Path, files: tuple[str, ...]) -> list:
    from liquifab.report.html import Check

    checks = []
    for rel in files:
        if not rel.endswith("fixator.json"):
            continue
        data = json.loads((out_dir / rel).read_text(encoding="utf-8"))
        subject = Path(rel).parent.name if "/" in rel else "fixator"
        clearance = data.get("clearance", {})
        if clearance:
            checks.append(Check(subject, "clearance to the liquid body", "pass" if clearance.get("ok") else "fail",
                                f"min {clearance.get('min_mm')} mm (margin {clearance.get('margin_mm')} mm) at "
                                f"{clearance.get('part')}"))
        uv = data.get("uv_line_of_sight", {})
        if uv:
            checks.append(Check(subject, "UV line of sight", "pass" if uv.get("ok") else "fail",
                                f"clear radius {uv.get('clear_radius_mm')} mm"))
        parts = data.get("parts", {})
        if parts:
            bad = [n for n, p in parts.items() if not (p.get("watertight") and p.get("wall_ok") and p.get("fits_build_volume"))]
            checks.append(Check(subject, "printed parts watertight, above min wall, fit the printer",
                                "fail" if bad else "pass", ", ".join(bad) if bad else f"{len(parts)} parts"))
        for problem in data.get("problems", []):
            checks.append(Check(subject, "problem", "fail", problem))
    return checks


SOLUTION_NUMBERS = ("area_mm2", "area_outer_mm2", "area_inner_mm2", "volume_mm3", "mean_curvature_per_mm",
                    "pressure_per_mm", "inflation_volume_mm3", "thickness_min_mm", "thickness_max_mm",
                    "thickness_mean_mm", "closing_volume_mm3", "uniform_volume_mm3", "vertices", "faces", "iterations",
                    "seconds")
"""The solution numbers the report's table shows, in this order."""


@dataclass
class _Page:
    """What the report page collects while the stage runs."""

    files: list[str] = field(default_factory=list)
    pictures: list = field(default_factory=list)
    checks: list = field(default_factory=list)
    models: dict = field(default_factory=dict)
    glb: tuple[str, Path] | None = None


def _brick_pictures(context: Context, distinct: list, page: _Page) -> None:
    from liquifab.report.html import Picture
    from liquifab.report.model import from_result
    from liquifab.report.pictures import brick_pictures
    from liquifab.solving import solution_summary

    out = context.out_dir
    several = len(context.project.bricks) > 1
    for brick in distinct:
        result = context.solutions[brick.name]
        model = from_result(result, brick.name, numbers=solution_summary(result, brick.spec))
        page.models[brick.name] = model
        for caption, path in brick_pictures(model, out / "report" / brick.name if several else out):
            rel = str(path.relative_to(out))
            page.files.append(rel)
            if path.suffix == ".png":
                page.pictures.append(Picture(caption, path, rel))
            elif page.glb is None:
                page.glb = (rel, path)


def _fixator_picture(context: Context, first, page: _Page) -> None:
    """fixator.png: the first distinct brick's fixator, assembled, with its liquid body."""
    import numpy as np

    from liquifab.report.html import Picture
    from liquifab.report.render import fixator_picture

    fixator, model = _fixator_and_body(context, first, page.models)
    if fixator is None:
        return
    out = context.out_dir
    parts = [(p.name, np.asarray(p.mesh.vertices), np.asarray(p.mesh.faces), tuple(p.color))
             for p in fixator.printed_parts]  # the assembled pose (the STL files are in print pose)
    directory = out / "report" / first.name if len(context.project.bricks) > 1 else out
    path = fixator_picture(parts, model, directory / "fixator.png",
                           title=f"{first.name}: fixator with the liquid body (near panels left out)")
    page.files.append(str(path.relative_to(out)))
    page.pictures.append(Picture(f"{first.name}: fixator with the liquid body", path, page.files[-1]))


def _stage_rows(context: Context, page: _Page) -> list[tuple]:
    """Each stage's status for the page, and a check per stage after the solve."""
    from liquifab.report.html import Check

    stages = []
    for name, report in context.reports.items():
        status = "skipped" if report.skipped else "ok" if report.ok else "failed"
        stages.append((name, status, report.message, report.summary))
        if name != "solve":
            verdict = "not checked" if report.skipped else "pass" if report.ok else "fail"
            page.checks.append(Check(f"stage {name}", "stage result", verdict, report.message or status))
    return stages


def _tolerance_items(context: Context, page: _Page) -> None:
    """The tolerance stage's deviation maps and its answers, one info check per distinct brick."""
    from liquifab.report.html import Check, Picture

    out = context.out_dir
    for path in context.tolerance.paths:
        if path.suffix == ".png":
            name = path.stem.removeprefix("mismatch-")
            page.pictures.append(Picture(f"{name}: deviation from the weightless model at 1 kg/m³ density mismatch",
                                         path, str(path.relative_to(out))))
    for name, answers in context.tolerance.entries:
        page.checks.append(Check(name, "tank match for 1 mm deviation (tolerance.md)", "info",
                                 f"±{answers.mismatch_for(1.0):.3g} kg/m³ ({answers.deviation_per_kg_m3:.3g} mm per "
                                 f"kg/m³); ±1 ml volume → {answers.deviation_for_volume():.3g} mm"))


def _habitat_summary(context: Context, page: _Page) -> None:
    from liquifab.habitat_summary import habitat_markdown
    from liquifab.report.html import Check

    (context.out_dir / "habitat.md").write_text(habitat_markdown(context), encoding="utf-8")
    page.files.append("habitat.md")
    page.checks.append(Check("habitat", "make-it summary written", "pass",
                             "habitat.md: what the habitat takes to make (bricks, polymer, prints, rig hours, bonds)"))


def run(context: Context) -> StageReport:
    from liquifab.report.html import Picture, report_html
    from liquifab.report.model import from_result

    project = context.project
    out = context.out_dir
    if not context.solutions:
        raise StageError("report: no solved liquid body (run the solve stage first)")
    started = time.perf_counter()
    distinct = distinct_solved_bricks(context)
    page = _Page()
    _brick_pictures(context, distinct, page)
    for brick in (b for b in project.bricks if b.name in context.solutions):
        result = context.solutions[brick.name]
        page.checks += _solution_checks(brick.name, page.models.get(brick.name) or from_result(result), result, project)
    fixator_report = context.reports.get("fixator")
    if fixator_report is not None and fixator_report.files:
        page.checks += _fixator_checks(out, fixator_report.files)
        _fixator_picture(context, distinct[0], page)
    if context.tolerance is not None:
        _tolerance_items(context, page)
    if (out / "build-order.png").is_file():
        page.pictures.append(Picture("assembly plan: bricks coloured by build step", out / "build-order.png",
                                     "build-order.png"))
    stages = _stage_rows(context, page)
    numbers = [(f"solution of {name}", {k: model.numbers[k] for k in SOLUTION_NUMBERS if k in model.numbers})
               for name, model in page.models.items()]
    if context.habitat is not None and context.habitat.is_assembly:
        _habitat_summary(context, page)
    page.files.append("report.html")
    produced = sorted({str(p.relative_to(out)) for p in out.rglob("*") if p.is_file()} | set(page.files)
                      | {"project.toml", "summary.json", "summary.md"})
    html = report_html(title=f"LiquiFab report: {Path(str(project.source)).name}",
                       subtitle=f"{len(project.bricks)} brick(s); stages: {', '.join(context.reports) or 'none'}",
                       stages=stages, checks=page.checks, pictures=page.pictures, files=produced, glb=page.glb,
                       numbers=numbers, viewer=_viewer(context, distinct[0]))
    (out / "report.html").write_text(html, encoding="utf-8")
    failed = [c for c in page.checks if c.verdict == "fail"]
    seconds = time.perf_counter() - started
    summary = {"pictures": len(page.pictures), "checks passed": sum(1 for c in page.checks if c.verdict == "pass"),
               "checks failed": len(failed), "render time (s)": round(seconds, 2) if math.isfinite(seconds) else None}
    return StageReport(files=tuple(page.files), summary=summary)


def _fixator_and_body(context: Context, first, models: dict):
    """The fixator to draw and the liquid body in its frame: a lone brick's own, or the first variant of an assembly
    with its canonical brick's body."""
    from liquifab.report.model import from_result

    if not context.fixators:
        return None, None
    name, fixator = next(iter(context.fixators.items()))
    habitat = context.habitat
    if habitat is None or not habitat.is_assembly:
        return fixator, models[first.name]
    variant = next(v for v in habitat.plan.variants if v.name == name)
    spec = habitat.placement(habitat.plan.steps[variant.steps[0] - 1].brick).spec.canonical()[0]
    return fixator, from_result(context.solution_cache.get(spec), name)


def _body_layer(name: str, group: str, solution, rotation=None, offset=None, step: int = 0, span=None) -> dict:
    """A liquid body for the 3D view: reduced (its volume kept), coloured by wall thickness (nearest solved vertex)."""
    import numpy as np
    from scipy.spatial import cKDTree

    from fixators.brep import reduced_mesh
    from liquifab.report.viewer import VIEWER_TRIANGLES_PER_BODY, mesh_layer, thickness_colours

    V, F = reduced_mesh(solution.vertices, solution.liquid_faces, max_triangles=VIEWER_TRIANGLES_PER_BODY)
    thickness = solution.vertex_thickness
    colours = None
    if thickness is not None:
        _, nearest = cKDTree(np.asarray(solution.vertices)).query(V)
        colours = thickness_colours(np.asarray(thickness)[nearest], *(span or (None, None)))
    if rotation is not None:
        V = V @ np.asarray(rotation, float).T
    if offset is not None:
        V = V + np.asarray(offset, float)
    return mesh_layer(name, group, V, F, colours, step=step)


def _viewer(context: Context, first) -> str | None:
    """The interactive view: the liquid body and its fixator parts (a lone brick), or the habitat growing step by
    step (an assembly, with a step slider)."""
    import numpy as np

    from liquifab.report.viewer import mesh_layer, viewer_section

    habitat = context.habitat
    if habitat is not None and habitat.is_assembly and context.solution_cache is not None:
        cache, plan = context.solution_cache, habitat.plan
        solutions = {p.name: cache.get(p.spec) for p in habitat.placements}
        known = [np.nanmin(s.vertex_thickness) for s in solutions.values() if s.vertex_thickness is not None]
        tops = [np.nanmax(s.vertex_thickness) for s in solutions.values() if s.vertex_thickness is not None]
        span = (min(known), max(tops)) if known else None
        layers = [_body_layer(f"step {s.index}: {s.brick}", "habitat", solutions[s.brick],
                              offset=np.asarray(s.position, float) * plan.size, step=s.index, span=span)
                  for s in plan.steps]
        return viewer_section(layers, steps=len(plan.steps), caption=f"The habitat's {len(layers)} cured shells, coloured "
                              "by wall thickness; the slider shows it as it grows, step by step.")
    solution = context.solutions.get(first.name)
    if solution is None:
        return None
    layers = [_body_layer("liquid body", "liquid body", solution)]
    for fixator in context.fixators.values():
        for part in fixator.printed_parts:
            group = "fixator " + part.role.split(" ")[0] + "s"
            rgb = np.tile((np.asarray(part.color) * 255).round().astype(np.uint8), (len(part.mesh.vertices), 1))
            layers.append(mesh_layer(part.name, group, part.mesh.vertices, part.mesh.faces, rgb))
    return viewer_section(layers, steps=1, caption="The liquid body coloured by wall thickness"
                          + (", with its fixator; tick a group off to see inside." if len(layers) > 1 else "."))


STAGE = Stage(name="report", help=STAGE_HELP.get("report", "Render pictures and write the self-contained report.html."),
              requires=("solve",), run=run, runs_after_failure=True)

"""The ``tolerance`` stage: how precisely the tank and the rings must be prepared for each distinct brick.

From the linear response of each converged solve (:mod:`liquifab.tolerance`, :mod:`solver.sensitivity`): the
deviation per kg/m³ of density mismatch, per ml of volume error, per mm of ring position or radius error, the
density match (and bath temperature window, with a tank rig) that keeps the deviation under a budget, and the
largest brick for a given match. Writes ``tolerance.md`` and ``mismatch-<brick>.png`` (the deviation map at
1 kg/m³) and leaves ``context.tolerance`` for the rig stage (``rig.md``) and the report.

A result the analysis cannot linearise (not converged, a folded equilibrium) is said in the stage's message; it
does not fail the build: the analysis is advice, the solve is the product.
"""

from __future__ import annotations

from liquifab.stages import STAGE_HELP, Context, Stage, StageReport, distinct_solved_bricks


def run(context: Context) -> StageReport:
    from liquifab.tolerance import ToleranceError, write_tolerance_report

    project = context.project
    bricks = [(b.name, b.spec, context.solutions[b.name]) for b in distinct_solved_bricks(context)]
    unconverged = [name for name, _, result in bricks if not result.converged]
    if unconverged or not bricks:
        return StageReport(summary={"tolerance": "not available"}, skipped=True,
                           message=f"not available: no converged solve of {', '.join(unconverged) or 'any brick'}")
    try:
        report = write_tolerance_report(context.out_dir, bricks, project.solver, project.rig)
    except ToleranceError as error:
        return StageReport(summary={"tolerance": "not available"}, skipped=True, message=f"not available: {error}")
    context.tolerance = report
    summary: dict[str, object] = {}
    prefix = len(bricks) > 1
    for name, answers in report.entries:
        key = f"{name}." if prefix else ""
        summary[f"{key}deviation per kg/m³ mismatch (mm)"] = round(answers.deviation_per_kg_m3, 4)
        summary[f"{key}match for 1 mm (±kg/m³)"] = round(answers.mismatch_for(1.0), 4)
        summary[f"{key}deviation from ±1 ml (mm)"] = round(answers.deviation_for_volume(), 4)
    return StageReport(files=tuple(str(p.relative_to(context.out_dir)) for p in report.paths), summary=summary)


STAGE = Stage(name="tolerance", help=STAGE_HELP["tolerance"], requires=("solve",), run=run)

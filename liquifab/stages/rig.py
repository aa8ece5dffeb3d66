"""The ``rig`` stage: firmware settings and the process program from the solved bricks.

Writes ``rig.gcode``, ``firmware.gcode``, ``klipper.cfg`` and ``rig.md`` (see ``firmware_cfg/README.md``).
For an assembly plan, ``rig.gcode`` holds one section per build step, in build order.
"""

from __future__ import annotations

from liquifab.stages import Context, Stage, StageError, StageReport


def process_input(label: str, spec, solution):
    """What the rig needs from one solved brick: volumes, the thickest wall, the cure distance, membranes."""
    from firmware_cfg import BrickProcessInput
    from liquifab.solving import cure_distance

    if solution.inflation_volume is None or solution.thickness_max is None:
        raise StageError(f"{label}: the rig program needs a shell-model solution (inflation cavity and wall thickness)")
    return BrickProcessInput(label=label, polymer_volume_mm3=float(solution.volume),
                             inflation_volume_mm3=float(solution.inflation_volume),
                             thickness_max_mm=float(solution.thickness_max),
                             cure_distance_mm=cure_distance(solution),
                             membranes=tuple(g.label for g in spec.ring_geometries()))


def run(context: Context) -> StageReport:
    from firmware_cfg import RigConfig, RigError, write_outputs

    project = context.project
    rig = project.rig or RigConfig()
    solutions = context.cache.get("solutions") or {}
    planned = context.cache.get("plan")
    steps = []
    if planned is not None:
        plan, placements, plan_solutions = planned
        by_name = {p.name: p for p in placements}
        for step in plan.steps:
            placement = by_name[step.brick]
            steps.append(process_input(f"step {step.index}: {step.brick} {tuple(step.position)}", placement.spec,
                                       plan_solutions[step.brick]))
    else:
        for brick in project.bricks:
            if brick.spec.model != "shell":
                return StageReport(summary={"skipped": "sheet model: no process program"}, skipped=True,
                                   message="skipped: the sheet model is a design view, not a process")
            steps.append(process_input(brick.name, brick.spec, solutions[brick.name]))
    try:
        paths = write_outputs(context.out_dir, rig, steps)
    except RigError as error:
        raise StageError(str(error)) from error
    summary = {"steps": len(steps), "polymer_volume_ml": round(sum(s.polymer_volume_mm3 for s in steps) / 1000.0, 3),
               "inflation_volume_ml": round(sum(s.inflation_volume_mm3 for s in steps) / 1000.0, 3)}
    return StageReport(files=tuple(str(p.relative_to(context.out_dir)) for p in paths), summary=summary)


STAGE = Stage(name="rig", help="Write the rig's firmware settings and process program (rig.gcode, rig.md).",
              requires=("solve",), run=run)

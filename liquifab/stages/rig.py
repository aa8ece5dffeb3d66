"""The ``rig`` stage: firmware settings and the process program from the solved bricks.

Writes ``rig.gcode``, ``firmware.gcode``, ``klipper.cfg`` and ``rig.md`` (see ``firmware_cfg/README.md``).
For an assembly plan, ``rig.gcode`` holds one section per build step, in build order.
"""

from __future__ import annotations

from liquifab.stages import Context, Stage, StageError, StageReport


def process_input(label: str, spec, solution, step=None):
    """What the rig needs from one solved brick at its plan step: volumes, the thickest wall, the cure distance,
    the port rings and the membranes to puncture (rings on held faces only: a ring against a cured brick is
    never injected, inflated or punctured)."""
    from firmware_cfg import BrickProcessInput
    from liquifab.solving import cure_distance

    if solution.inflation_volume is None or solution.thickness_max is None:
        raise StageError(f"{label}: the rig program needs a shell-model solution (inflation cavity and wall thickness)")
    held = set(step.held_faces) if step is not None else None
    membranes = tuple(g.label for g in spec.ring_geometries() if held is None or g.face in held)
    ports = step.ports if step is not None else None
    return BrickProcessInput(label=label, polymer_volume_mm3=float(solution.volume),
                             inflation_volume_mm3=float(solution.inflation_volume),
                             thickness_max_mm=float(solution.thickness_max),
                             cure_distance_mm=cure_distance(solution), membranes=membranes,
                             inlet_ring=ports.inlet if ports else "", inflation_ring=ports.inflation if ports else "",
                             illumination_ring=ports.illumination if ports else "")


def run(context: Context) -> StageReport:
    from firmware_cfg import RigConfig, RigError, plan_program, write_outputs

    project = context.project
    rig = project.rig or RigConfig()
    habitat = context.habitat
    if habitat is None:
        raise StageError("rig: no plan (run the plan stage first)")
    steps = []
    for step in habitat.plan.steps:
        placement = habitat.placement(step.brick)
        if habitat.is_assembly:
            label = f"step {step.index}: {step.brick} {tuple(step.position)}"
            solution = context.solution_cache.get(placement.spec) if context.solution_cache else None
        else:
            label = step.brick
            solution = context.solutions.get(step.brick)
        if solution is None:
            raise StageError(f"rig: no solved liquid body for brick {step.brick!r} (run the solve stage first)")
        steps.append(process_input(label, placement.spec, solution, step))
    try:
        context.program = plan_program(rig, steps)
        appendix = _tolerance_section(context.tolerance) if context.tolerance is not None else ""
        paths = write_outputs(context.out_dir, rig, steps, context.program, rig_md_appendix=appendix)
    except RigError as error:
        raise StageError(str(error)) from error
    summary = {"steps": len(steps), "polymer_volume_ml": round(sum(s.polymer_volume_mm3 for s in steps) / 1000.0, 3),
               "inflation_volume_ml": round(sum(s.inflation_volume_mm3 for s in steps) / 1000.0, 3)}
    return StageReport(files=tuple(str(p.relative_to(context.out_dir)) for p in paths), summary=summary)


def _tolerance_section(tolerance) -> str:
    """The tolerance stage's answers (what to match the tank to) as a section of rig.md."""
    from liquifab.tolerance import render_tolerance_md

    text = render_tolerance_md(tolerance.entries).replace("# Tolerances", "## Density matching and tolerances", 1)
    lines = [line.replace("## ", "### ", 1) if line.startswith("## ") and not line.startswith("## Density") else line
             for line in text.splitlines()]
    return "\n".join(lines).rstrip("\n") + "\n\nMaps and the same table: tolerance.md.\n"


STAGE = Stage(name="rig", help="Write the rig's firmware settings and process program (rig.gcode, rig.md).",
              requires=("solve", "plan", "tolerance"), run=run,
              shell_only="the sheet model is a design view, not a process")

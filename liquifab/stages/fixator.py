"""Stage ``fixator``: the fixture hardware of every brick (STEP, STL/3MF per printed part, BOM, checks)."""

from __future__ import annotations

from liquifab.stages import STAGE_HELP, Context, Stage, StageError, StageReport


def run(context: Context) -> StageReport:
    import fixators
    from fixators import FixatorConfig, FixatorError, PrinterConfig

    project = context.project
    printer = getattr(project, "printer", None) or PrinterConfig()
    config = getattr(project, "fixator", None) or FixatorConfig()
    solutions = context.cache.get("solutions") or {}
    bricks = tuple(project.bricks)
    files: list[str] = []
    summary: dict[str, object] = {}
    problems: list[str] = []
    for placed in bricks:
        liquid = solutions.get(placed.name)
        if liquid is None:
            raise StageError(f"fixator: no solved liquid body for brick {placed.name!r} (run the solve stage first)")
        try:
            fixator = fixators.build_fixator(placed.spec, liquid, printer, config)
        except FixatorError as error:
            prefix = f"bricks[{placed.name}]." if len(bricks) > 1 else ""
            message = str(error)
            raise StageError(message if message.startswith("fixator") else f"{prefix}{message}") from error
        directory = context.out_dir if len(bricks) == 1 else context.out_dir / "fixators" / placed.name
        for path in fixators.write_outputs(directory, fixator):
            files.append(str(path.relative_to(context.out_dir)))
        checks = fixator.checks
        key = "" if len(bricks) == 1 else f"{placed.name} "
        summary[f"{key}printed parts"] = len(fixator.printed_parts)
        summary[f"{key}clearance min (mm)"] = round(checks.clearance_min_mm, 2)
        summary[f"{key}wall min (mm)"] = round(min(checks.wall_min_mm.values()), 2)
        summary[f"{key}ports"] = ", ".join(f"{k} {v}" for k, v in fixator.ports.items())
        problems += [f"{placed.name}: {p}" if key else p for p in checks.problems]
    summary["problems"] = len(problems)
    if problems:
        return StageReport(files=tuple(files), summary=summary, ok=False,
                           message="fixator checks failed: " + "; ".join(problems[:5]) + (" …" if len(problems) > 5 else ""))
    return StageReport(files=tuple(files), summary=summary)


STAGE = Stage(name="fixator", help=STAGE_HELP.get("fixator", "Design the fixator hardware for every brick."),
              requires=("solve",), run=run)

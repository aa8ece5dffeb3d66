"""The ``plan`` stage: check shared faces, order the build, check each step's fixator, write the plan.

Writes ``plan.json``, ``plan.md``, ``assembly.step`` and ``build-order.png`` (see ``assembly/README.md``).
Solutions come from the solve stage (``context.cache["solutions"]``: ``{brick name: SolveResult}`` in each
brick's own frame); a generated layout's bricks reuse them through their canonical form.
"""

from __future__ import annotations

import time

from liquifab.stages import Context, Stage, StageError, StageReport


def _solutions_for(placements, project_bricks, known: dict) -> dict:
    """Each placement's solution in its own frame: by name, else rotated from any solved brick of the same
    canonical form (generated layouts)."""
    from assembly.cache import rotate_solution

    by_canonical = {}
    for brick in project_bricks:
        solution = known.get(brick.name)
        if solution is not None:
            canon, rotation = brick.spec.canonical()
            by_canonical.setdefault(canon, rotate_solution(solution, rotation))  # into the canonical frame
    result, rotated, canon_of = {}, {}, {}
    for p in placements:
        if p.name in known:
            result[p.name] = known[p.name]
            continue
        if p.spec not in canon_of:
            canon_of[p.spec] = p.spec.canonical()
        canon, rotation = canon_of[p.spec]
        if canon in by_canonical:
            key = (canon, rotation)
            if key not in rotated:
                rotated[key] = rotate_solution(by_canonical[canon], rotation.inverse())
            result[p.name] = rotated[key]
    return result


def _fixator_builder(project, console):
    """``fixators.build_fixator`` adapted to the collision check, or None (with why) if it is not available."""
    try:
        import fixators

        build = fixators.build_fixator
    except (ImportError, AttributeError) as error:
        return None, f"fixators not available ({error})"
    printer = getattr(project, "printer", None)   # PrinterConfig or None (the fixator's defaults)
    config = getattr(project, "fixator", None)    # FixatorConfig or None
    built: dict[str, list] = {}

    def builder(placement, solution, held_faces):
        fixator = build(placement.spec, solution, printer, config, held_faces=held_faces)
        meshes = [part.mesh for part in fixator.parts]
        built[placement.name] = meshes
        return meshes

    builder.built = built  # type: ignore[attr-defined]
    return builder, ""


def run(context: Context) -> StageReport:
    import assembly
    from assembly import AssemblyConfig, AssemblyError

    project = context.project
    config = project.assembly or AssemblyConfig()
    raw_bricks = (getattr(project, "raw", None) or {}).get("bricks")
    if config.layout == "explicit" and raw_bricks is None and len(project.bricks) <= 1:
        return StageReport(summary={"skipped": "single brick, no [[bricks]]: nothing to assemble"},
                           message="skipped: a single-brick project has no assembly")
    try:
        placements = (assembly.generate(config, {b.name: b.spec for b in project.bricks})
                      if config.layout != "explicit" else tuple(project.bricks))
        start = time.perf_counter()
        plan = assembly.plan(placements, ports=config.ports, tolerance_mm=config.tolerance_mm,
                             first_brick=config.first_brick)
        plan_seconds = time.perf_counter() - start
    except (AssemblyError, ValueError) as error:
        raise StageError(f"assembly: {error}") from error

    known = dict(context.cache.get("solutions") or {})
    solutions = _solutions_for(placements, project.bricks, known)
    context.cache["plan"] = (plan, placements, solutions)  # the rig stage writes one program per step
    builder, why = _fixator_builder(project, context.console)
    collisions = None
    try:
        collisions = assembly.check_step_collisions(plan, placements, solutions, builder,
                                                    tolerance_mm3=config.collision_tolerance_mm3)
    except Exception as error:  # a fixator that cannot be built for a step: say so, do not pretend
        if builder is None:
            raise
        unchecked = assembly.check_step_collisions(plan, placements, solutions, None)
        collisions = type(unchecked)(False, unchecked.steps, unchecked.tolerance_mm3,
                                     f"not checked: the fixator builder failed ({type(error).__name__}: {error})")
        builder = None
    if builder is None and why:
        collisions = type(collisions)(False, collisions.steps, collisions.tolerance_mm3, f"{collisions.message}; {why}")
    fixator_meshes = getattr(builder, "built", None) if config.include_fixators_in_step else None
    files = assembly.write_outputs(context.out_dir, plan, placements, solutions or None, fixator_meshes,
                                   collisions=collisions, picture=config.picture, step_file=bool(solutions))
    from assembly.outputs import step_volumes

    volumes = [v for v, _ in step_volumes(plan, placements, solutions)]
    total = sum(volumes) if all(v is not None for v in volumes) else None
    summary = {
        "bricks": len(plan.steps), "fixator variants": plan.fixator_variants,
        "distinct configurations": len(plan.canonical_keys), "plan time (s)": round(plan_seconds, 3),
        "polymer total (ml)": None if total is None else round(total / 1000.0, 3),
        "collision check": collisions.message,
    }
    if not solutions:
        summary["assembly.step"] = "not written: no solved bodies"
    ok = not collisions.colliding
    message = "" if ok else f"fixator collides with cured bricks: {collisions.message}"
    return StageReport(files=tuple(str(p.relative_to(context.out_dir)) for p in files), summary=summary, ok=ok,
                       message=message)


STAGE = Stage(name="plan", help="Plan the assembly order of the bricks and check shared faces.",
              requires=("solve",), run=run)

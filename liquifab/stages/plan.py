"""The ``plan`` stage: place and order the bricks; the plan is the one source of every per-step fact.

Leaves ``context.habitat`` (placements and :class:`assembly.Plan`) for the fixator and rig stages. For an
assembly it writes ``plan.json``, ``plan.md``, ``assembly.step`` (every brick's solved body as a named solid),
``habitat.glb`` / ``habitat.obj`` (every cured shell placed, named by step and brick) and ``build-order.png``
(see ``assembly/README.md``); a lone brick's one-step plan writes nothing.
"""

from __future__ import annotations

import time

import numpy as np

from liquifab.stages import Context, Stage, StageError, StageReport


def body_sources(context: Context) -> dict[str, tuple[str, np.ndarray]]:
    """Each placed brick's liquid body: the solution file it comes from (a project brick of the same canonical
    form) and the rotation from that file's frame into the brick's axes."""
    assert context.habitat is not None
    by_canonical: dict = {}
    for brick in context.project.bricks:
        canon, rotation = brick.spec.canonical()
        by_canonical.setdefault(canon, (brick.name, rotation))
    several = len(context.project.bricks) > 1
    sources = {}
    for placement in context.habitat.placements:
        canon, rotation = placement.spec.canonical()
        name, source_rotation = by_canonical[canon]
        turn = np.array(rotation.inverse().matrix, float) @ np.array(source_rotation.matrix, float)
        file = f"solutions/{name}/solution.ply" if several else "solution.ply"
        sources[placement.name] = (file, turn)
    return sources


def habitat_meshes(context: Context) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each placed brick's closed liquid body ``(V, F)`` in the habitat frame (mm), for assembly.step: reduced once
    per canonical brick with its volume kept to 0.5 % (:func:`fixators.brep.reduced_mesh`), then turned and placed."""
    from fixators.brep import reduced_mesh

    assert context.habitat is not None
    cache = context.solution_cache
    reduced: dict = {}
    meshes = {}
    for placement in context.habitat.placements:
        canon, rotation = placement.spec.canonical()
        if canon not in reduced:
            solution = cache.get(canon) if cache is not None else None
            if solution is None:
                continue
            reduced[canon] = reduced_mesh(solution.vertices, solution.liquid_faces)
        vertices, faces = reduced[canon]
        turn = np.array(rotation.inverse().matrix, float)  # canonical frame -> this brick's axes
        offset = np.asarray(placement.position, float) * context.habitat.plan.size
        meshes[placement.name] = (vertices @ turn.T + offset, faces)
    return meshes


def brick_type_label(plan, canonical_key: str) -> str:
    """``type <k> (<canonical key>)``: the k-th distinct brick shape in build order (habitat.3dm's type layers)."""
    return f"type {plan.canonical_keys.index(canonical_key) + 1} ({canonical_key})"


def habitat_bodies(context: Context, meshes: dict[str, tuple[np.ndarray, np.ndarray]]) -> list:
    """The placed shells as :class:`assembly.rhino_export.HabitatBody` (step, brick, type, position, mesh)."""
    from assembly.rhino_export import HabitatBody

    plan = context.habitat.plan
    return [HabitatBody(s.index, s.brick, brick_type_label(plan, s.canonical_key), tuple(s.position), *meshes[s.brick])
            for s in plan.steps if s.brick in meshes]


def run(context: Context) -> StageReport:
    from assembly import AssemblyError
    from assembly.outputs import world_transform
    from liquifab.planning import plan_project

    start = time.perf_counter()
    try:
        habitat = plan_project(context.project)
    except AssemblyError as error:
        raise StageError("assembly: " + "\n".join(error.problems)) from error
    plan_seconds = time.perf_counter() - start
    context.habitat = habitat
    plan = habitat.plan
    if not habitat.is_assembly:
        step = plan.steps[0]
        return StageReport(summary={"steps": 1, "ports": ", ".join(f"{k} {v}" for k, v in step.ports.to_dict().items())},
                           message="one brick: a one-step plan (no plan files)")
    import assembly

    config = context.project.assembly or assembly.AssemblyConfig()
    cache = context.solution_cache
    sources = body_sources(context)
    bodies, volumes = {}, {}
    for placement in habitat.placements:
        file, turn = sources[placement.name]
        bodies[placement.name] = (file, world_transform(placement.position, plan.size, turn))
        solution = cache.get(placement.spec) if cache is not None else context.solutions.get(placement.name)
        if solution is not None:
            volumes[placement.name] = float(solution.volume)
    meshes = habitat_meshes(context)
    files = assembly.write_outputs(context.out_dir, plan, habitat.placements, volumes=volumes, bodies=bodies,
                                   meshes=meshes, picture=config.picture)
    if meshes:
        from assembly.habitat_export import write_habitat_models

        by_brick = {s.brick: s.index for s in plan.steps}
        files += write_habitat_models(context.out_dir, [(by_brick[name], name, *mesh) for name, mesh in meshes.items()])
        from assembly.rhino_export import write_habitat_3dm

        files.append(write_habitat_3dm(context.out_dir, habitat_bodies(context, meshes)))
    total = sum(volumes.values()) if len(volumes) == len(habitat.placements) else None
    summary = {
        "bricks": len(plan.steps), "fixator variants": plan.fixator_variants,
        "distinct configurations": len(plan.canonical_keys), "plan time (s)": round(plan_seconds, 3),
        "polymer total (ml)": None if total is None else round(total / 1000.0, 3),
    }
    if not meshes:
        summary["assembly.step"] = "not written: no solved bodies"
    return StageReport(files=tuple(str(p.relative_to(context.out_dir)) for p in files), summary=summary)


STAGE = Stage(name="plan", help="Plan the assembly order of the bricks and check shared faces.",
              requires=("solve",), run=run)

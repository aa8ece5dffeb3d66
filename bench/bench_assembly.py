"""Assembly planning: time to plan lattices (solves excluded: cached) and solves triggered per configuration."""

from __future__ import annotations

import time

from rich.table import Table

TARGET_SECONDS = 10.0
CHECK_TARGET_SECONDS = 30.0
"""Issue 11: a 10×10×10 block planned with every step's fixator checked (in place and on its way out)."""


def _reference():
    from bricks import BrickSpec, Ring

    return BrickSpec(size=80.0, volume="uniform",
                     rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])


def _stand_in_solve(spec):
    """A coarse closed body (box) standing in for the solver: the bench measures planning, not solving."""
    import numpy as np
    import trimesh

    from solver.result import OUTER, SolveResult

    box = trimesh.creation.box(extents=(spec.size * 0.6,) * 3)
    return SolveResult(converged=True, reason="stand-in", vertices=np.asarray(box.vertices), faces=np.asarray(box.faces),
                       face_labels=np.full(len(box.faces), OUTER), area=float(box.area), area_outer=float(box.area),
                       area_inner=0.0, volume=float(box.volume), mean_curvature=0.0, mean_curvature_spread=0.0,
                       vertex_mean_curvature=np.zeros(len(box.vertices)), iterations=0, seconds=0.0)


def main(console) -> None:
    import assembly
    from assembly.cache import SolutionCache
    from bricks import ROTATIONS, BrickSpec, Ring

    ref = _reference()
    table = Table(title="Assembly planning (grid of the six-ring reference brick; solves excluded)")
    for column in ("case", "bricks", "value", "target", "ratio", "note"):
        table.add_column(column, justify="right" if column in ("bricks", "value", "ratio") else "left")
    assembly.plan(assembly.grid(ref, 2, 2, 2))  # warm imports (scipy) outside the timings
    for n in (3, 5, 10):
        placements = assembly.grid(ref, n, n, n)
        start = time.perf_counter()
        plan = assembly.plan(placements)
        seconds = time.perf_counter() - start
        validated = all(s.port_faces.reachable for s in plan.steps)
        target = f"< {TARGET_SECONDS:g} s" if n == 10 else "growth"
        ratio = f"{seconds / TARGET_SECONDS:.3f}" if n == 10 else "–"
        table.add_row(f"plan {n}×{n}×{n}", str(len(placements)), f"{seconds:.3f} s", target, ratio,
                      f"{plan.fixator_variants} fixator variants; ports ok: {validated}")
    # a closed room is refused (its last brick would hold a ring towards the cavity); with a hatch in the roof it plans
    shell = [p for p in assembly.hollow_shell(ref, 10, 10, 10) if p.position != (5, 5, 9)]
    start = time.perf_counter()
    assembly.plan(shell)
    table.add_row("plan hollow shell 10³ with a roof hatch", str(len(shell)), f"{time.perf_counter() - start:.3f} s",
                  "growth", "–", "")

    # solves for a 10×10×10 grid of one brick type (and of one asymmetric type in three rotations)
    for label, types in (("one type", [ref]),
                         ("asymmetric type, 3 rotations", None)):
        if types is None:
            tube = BrickSpec(size=80.0, volume=1e5, rings=[Ring(face=f, r_in=10.0, r_out=14.0) for f in
                                                            ("+x", "-x", "+y", "-y", "+z", "-z")]
                             + [Ring(face="+z", center=(26.0, 26.0), r_in=3.0, r_out=5.0)])
            types = [(tube, r) for r in ROTATIONS[:3]]
        placements = assembly.grid(types, 10, 10, 10)
        expected = len({s.canonical()[0] for s in {p.spec for p in placements}})  # independent of the cache
        cache = SolutionCache(_stand_in_solve)
        start = time.perf_counter()
        for p in placements:
            cache.get(p.spec)
        seconds = time.perf_counter() - start
        table.add_row(f"solves, 10×10×10 grid ({label})", str(len(placements)), str(cache.solves),
                      f"= {expected} distinct", f"{cache.solves / expected:.2f}",
                      f"{cache.hits} cache hits, {seconds:.2f} s")
    console.print(table)
    console.print(checked_block_table(ref))


def checked_block_table(ref) -> Table:
    """Plan a 10×10×10 block and check every step's real fixator parts against the real cured bodies.

    The reference solution is solved at the default settings and each fixator variant built once (both reported
    apart: a build pays them once per variant, whatever the number of steps); the timed part is the ordering and
    the per-step checks, printed against the ordering alone."""
    import numpy as np

    import assembly
    import fixators
    from assembly.collisions import PartShape, check_steps
    from liquifab.solving import solve_brick

    spec = ref.model_copy(update={"volume": 60000.0})
    start = time.perf_counter()
    solution = solve_brick(spec)
    solve_seconds = time.perf_counter() - start
    placements = assembly.grid(spec, 10, 10, 10)
    start = time.perf_counter()
    plan = assembly.plan(placements)
    order_seconds = time.perf_counter() - start
    start = time.perf_counter()
    parts = {}
    for variant in plan.variants:
        config = variant.ports.apply_to(fixators.FixatorConfig())
        fixator = fixators.build_fixator(spec, solution, None, config, held_faces=variant.held_faces,
                                         against_cured=variant.against_cured)
        parts[variant.index] = [PartShape(p.name, np.asarray(p.mesh.vertices), np.asarray(p.mesh.faces), p.face)
                                for p in fixator.printed_parts]
    build_seconds = time.perf_counter() - start
    start = time.perf_counter()
    report = check_steps(plan, parts, {plan.steps[0].canonical_key: (solution.vertices, solution.liquid_faces)})
    check_seconds = time.perf_counter() - start
    table = Table(title="10×10×10 block of the reference brick, every step checked (real solution and fixators)")
    for column in ("case", "value", "target", "ratio", "note"):
        table.add_column(column, justify="right" if column in ("value", "ratio") else "left")
    total = order_seconds + check_seconds
    table.add_row("ordering only", f"{order_seconds:.2f} s", "reference", "1.00", f"{len(plan.steps)} steps")
    table.add_row("ordering + every step checked", f"{total:.2f} s", f"< {CHECK_TARGET_SECONDS:g} s",
                  f"{total / order_seconds:.1f} × ordering", f"{report.message}; {total / CHECK_TARGET_SECONDS:.2f} of target")
    table.add_row("solve (once, default settings)", f"{solve_seconds:.1f} s", "–", "–", f"{len(solution.faces)} triangles")
    table.add_row("fixator variants built (once each)", f"{build_seconds:.1f} s", "–", "–",
                  f"{len(plan.variants)} variants, {sum(len(p) for p in parts.values())} parts")
    return table


if __name__ == "__main__":
    from rich.console import Console

    main(Console())

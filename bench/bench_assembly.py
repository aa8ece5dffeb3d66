"""Assembly planning: time to plan lattices (solves excluded: cached) and solves triggered per configuration."""

from __future__ import annotations

import time

from rich.table import Table

TARGET_SECONDS = 10.0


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
    shell = assembly.hollow_shell(ref, 10, 10, 10)
    start = time.perf_counter()
    assembly.plan(shell)
    table.add_row("plan hollow shell 10³", str(len(shell)), f"{time.perf_counter() - start:.3f} s", "growth", "–", "")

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
        cache = assembly.SolutionCache(_stand_in_solve)
        start = time.perf_counter()
        for p in placements:
            cache.get(p.spec)
        seconds = time.perf_counter() - start
        table.add_row(f"solves, 10×10×10 grid ({label})", str(len(placements)), str(cache.solves),
                      f"= {expected} distinct", f"{cache.solves / expected:.2f}",
                      f"{cache.hits} cache hits, {seconds:.2f} s")
    console.print(table)


if __name__ == "__main__":
    from rich.console import Console

    main(Console())

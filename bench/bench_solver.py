"""Our solver against Surface Evolver on the same problems, and our time and memory against mesh size.

(a) reference brick, asymmetric brick (V = 50000 mm³), catenoid h = 1, liquid bridge R = 1, L = 2,
    V = 1.2·2π: area, H, error against the best estimate, vertices, wall time for both solvers on the same
    Problem with the same number of levels (so both extrapolate from the same refinements), and the time
    ratio ours / Evolver's. Best estimate: closed form where there is one, else our extrapolation from
    the finer pair of levels (brick: levels 2-3 of the 4-level run of table (b)).
(b) our per-level time against the number of triangles on the reference brick, levels 0..3 (188k
    triangles), the growth exponent p of time ∝ n^p from the last two levels, peak memory (ru_maxrss of
    the child process that ran the solve).

Every solve runs in a child process (``python -m bench.bench_solver <case>``) so its peak memory is its
own; ours and Evolver's runs of one problem run concurrently (Evolver is a subprocess of its own).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parent.parent
TOLERANCE = 1e-4
TARGET_EXPONENT = 1.5
TARGET_MEMORY_GB = 2.0
BRICK_LEVELS = 4  # levels 0..3: 2940, 11760, 47040, 188160 triangles
EVOLVER_TIMEOUT_S = 1200
"""One Evolver run of the bench (the reference brick at three levels: ~35 s of CPU, more on a loaded machine)."""
BRICK_CASES = ("brick", "asymmetric")
"""Cases that Evolver solves with ``solver.testing.EVOLVER_BRICK_SCHEDULE`` (the others with its defaults)."""


def _problem(case: str):
    from dataclasses import replace

    from bricks import BrickSpec, Ring
    from liquifab.project import load_project
    from liquifab.solving import brick_problem
    from solver import shapes
    from solver.settings import SolverSettings

    if case == "brick":
        spec = BrickSpec(size=80.0, volume=60000.0, model="shell",
                         rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
        return replace(brick_problem(spec, SolverSettings()), volume=60000.0), 3
    if case == "asymmetric":
        spec = load_project(ROOT / "examples" / "asymmetric-brick.toml").bricks[0].spec
        spec = spec.model_copy(update={"volume": 50000.0})
        return replace(brick_problem(spec, SolverSettings()), volume=50000.0), 3
    if case == "catenoid":
        return shapes.catenoid(radius=1.0, height=1.0, edge=0.25), 3
    if case == "bridge":
        return shapes.liquid_bridge(radius=1.0, length=2.0, volume=1.2 * 2 * math.pi, edge=0.25), 3
    raise ValueError(case)


def _child(case: str, engine: str, levels: int | None) -> dict:
    """Run one solve in this (child) process; return its numbers."""
    import resource

    problem, default_levels = _problem(case)
    levels = levels or default_levels
    if engine == "ours":
        from solver.settings import SolverSettings
        from solver.solve import solve

        start = time.perf_counter()
        result = solve(problem, SolverSettings(tolerance=TOLERANCE), levels=levels)
        out = dict(seconds=time.perf_counter() - start, area=result.area, H=result.mean_curvature,
                   converged=result.converged, reason=result.reason,
                   levels=[{k: v for k, v in lv.items()} for lv in result.levels])
    else:
        from solver.testing import EVOLVER_BRICK_SCHEDULE, evolver_levels

        schedule = EVOLVER_BRICK_SCHEDULE if case in BRICK_CASES else None
        result = evolver_levels(problem, levels, schedule=schedule, timeout_s=EVOLVER_TIMEOUT_S)
        out = dict(seconds=result.seconds, area=result.area, H=result.mean_curvature, converged=result.converged,
                   reason=result.reason, levels=[dict(lv) for lv in result.levels])
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    out["peak_rss_children_mb"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return out


def _run(case: str, engine: str, levels: int | None = None) -> dict:
    argv = [sys.executable, "-m", "bench.bench_solver", case, engine] + ([str(levels)] if levels else [])
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=1500)
    if proc.returncode != 0:
        return {"error": (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["failed"]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _fmt(x, spec=".6g"):
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _best(case: str, ours: dict) -> tuple[float | None, float | None, str]:
    """The best estimate of (area, H) for table (a): closed form where there is one, else our 4-level run."""
    from solver.testing import BRIDGE_AREA, BRIDGE_DP, CATENOID_H1_AREA

    if case == "catenoid":
        return CATENOID_H1_AREA, 0.0, "closed form"
    if case == "bridge":
        return BRIDGE_AREA, BRIDGE_DP / 2, "closed form"
    if len(ours["levels"]) > 3:
        return ours["area"], ours["H"], "ours, levels 2-3"
    return None, None, "finer of the two"


def _rows(case: str, ours: dict, ev: dict | None, table: Table) -> list[tuple]:
    """(solver, area, H, est. error, vertices, seconds) of ours and Evolver's three levels, extrapolated."""
    from solver.testing import extrapolate_levels

    lv = ours["levels"][:3]
    area3, err3 = extrapolate_levels(lv, "area")
    H3 = 0.5 * extrapolate_levels(lv, "multiplier")[0]
    rows = [("ours", area3, H3, err3 / abs(area3), lv[-1]["vertices"], sum(r["seconds"] for r in lv))]
    if ev and "error" not in ev:
        evl = ev["levels"]
        ev_area, ev_err = extrapolate_levels(evl, "area")
        ev_H = 0.5 * extrapolate_levels(evl, "pressure")[0] if evl[0]["pressure"] else 0.0
        rows.append(("Evolver", ev_area, ev_H, ev_err / abs(ev_area), evl[-1]["vertices"], ev["seconds"]))
    elif ev:
        table.add_row(case, "Evolver", f"[red]failed: {ev['error']}")
    return rows


def _table_a(console: Console, jobs: list, results: dict) -> None:
    table = Table(title=f"(a) ours vs Surface Evolver, same Problem, 3 levels each (tolerance {TOLERANCE:g})")
    for col in ("problem", "solver", "area", "H", "area err vs best", "H err vs best", "est. area err", "vertices",
                "wall s", "ours/Evolver time"):
        table.add_column(col, justify="left" if col in ("problem", "solver") else "right")
    for case, _ in jobs:
        ours, ev = results[case]
        if "error" in ours:
            table.add_row(case, "ours", f"[red]failed: {ours['error']}")
            continue
        best_area, best_H, best_note = _best(case, ours)
        rows = _rows(case, ours, ev, table)
        if best_area is None:  # no closed form, no finer run: the one with the smaller error estimate
            best = min(rows, key=lambda r: r[3])
            best_area, best_H, best_note = best[1], best[2], f"{best[0]} extrapolated"
        t3 = rows[0][5]
        for name, area, H, est, nv, secs in rows:
            ratio = f"{t3 / rows[1][5]:.2f}" if name == "ours" and len(rows) > 1 else ""
            h_err = abs(H - best_H) / abs(best_H) if best_H else abs(H - best_H)
            table.add_row(case if name == "ours" else "", name, f"{area:.6f}", f"{H:.6g}",
                          f"{abs(area - best_area) / abs(best_area):.1e}", f"{h_err:.1e}" + (" abs" if not best_H else ""),
                          f"{est:.1e}", str(nv), f"{secs:.1f}", ratio)
        table.add_row("", f"[dim]best: {best_note}", f"[dim]{best_area:.6f}", f"[dim]{best_H:.6g}", "", "", "", "", "", "")
    console.print(table)
    console.print("[dim]est. area err: |A3 - A3'| (difference of the last two extrapolations, solver.richardson.extrapolate) "
                  "/ A; the ratio is ours' wall time over Evolver's process wall time (run concurrently on the same machine).")


def _table_b(console: Console, ours: dict, started: float) -> None:
    if "error" in ours:
        console.print(f"[red](b) failed: {ours['error']}")
        return
    table = Table(title="(b) our time against mesh size, reference brick")
    for col in ("level", "vertices", "triangles", "iterations", "seconds", "s / iteration", "p (vs previous)"):
        table.add_column(col, justify="right")
    prev = None
    for r in ours["levels"]:
        p = (math.log(r["seconds"] / prev["seconds"]) / math.log(r["faces"] / prev["faces"])) if prev else None
        table.add_row(str(r["level"]), str(r["vertices"]), str(r["faces"]), str(r["iterations"]), f"{r['seconds']:.1f}",
                      f"{r['seconds'] / max(r['iterations'], 1):.3f}", _fmt(p, ".2f"))
        prev = r
    console.print(table)
    a, b = ours["levels"][-2], ours["levels"][-1]
    p = math.log(b["seconds"] / a["seconds"]) / math.log(b["faces"] / a["faces"])
    p_it = math.log((b["seconds"] / b["iterations"]) / (a["seconds"] / a["iterations"])) / math.log(b["faces"] / a["faces"])
    mem_gb = ours["peak_rss_mb"] / 1024.0
    console.print(f"growth exponent p (time ∝ n^p, last two levels): {p:.2f} (per iteration {p_it:.2f}); "
                  f"target ≤ {TARGET_EXPONENT}: ratio {p / TARGET_EXPONENT:.2f}")
    console.print(f"peak memory (child process, {b['faces']} triangles): {mem_gb:.2f} GB; target < {TARGET_MEMORY_GB} GB: "
                  f"ratio {mem_gb / TARGET_MEMORY_GB:.2f}")
    console.print(f"total solve time {ours['seconds']:.1f} s; bench wall time {time.perf_counter() - started:.0f} s "
                  f"(target 600 s: ratio {(time.perf_counter() - started) / 600:.2f})")


def main(console: Console) -> None:
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from solver.evolver import available

    have_evolver = available()
    jobs = [("brick", BRICK_LEVELS), ("asymmetric", None), ("catenoid", None), ("bridge", None)]
    results: dict = {}
    started = time.perf_counter()
    with ThreadPoolExecutor(max_workers=2) as pool:
        for case, levels in jobs:  # ours and Evolver's runs of one problem side by side
            f_ours = pool.submit(_run, case, "ours", levels)
            f_ev = pool.submit(_run, case, "evolver", 3) if have_evolver else None
            results[case] = (f_ours.result(), f_ev.result() if f_ev else None)
    _table_a(console, jobs, results)
    _table_b(console, results["brick"][0], started)


if __name__ == "__main__":
    args = sys.argv[1:]
    print(json.dumps(_child(args[0], args[1], int(args[2]) if len(args) > 2 else None), default=float))

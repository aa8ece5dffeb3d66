"""Our solver against Surface Evolver (SE) on the same problems, timed as whole processes, one after the other.

(a) For each case, ours first, then SE: SE's whole-process wall time (the ``evolver`` subprocess: start-up,
    datafile, every level, read-back) and ours (the ``liquifab solve FILE -o DIR`` process for a brick: imports,
    solve, files; a ``python -m bench.bench_solver ours CASE`` process for a generic problem), run
    **sequentially** (never two at once), with the **same levels** (as many as our solve used: a brick's default
    levels, ``liquifab.solving.brick_levels``, plus any it added to meet the tolerance; three for the generic
    problems), so both extrapolate from the same refinements: matched accuracy. Errors are against a
    reference that is **not ours**: the closed form where there is one, else SE's finest levels + Richardson —
    an SE run with one level more than the timed one (:data:`REFERENCE_EXTRA_LEVEL`), or, where that run would
    cost minutes (:data:`NO_EXTRA_LEVEL`), SE's own finest pair of the timed run (marked; SE's error is then 0
    by construction). The ratio is ours / SE's wall time; the issue's targets (:data:`TARGETS`) are printed next
    to it. ``start-up`` is our process's wall time minus the solve's own seconds (imports, problem set-up,
    stability check outside the levels, file writing).
(b) Our per-level time against the number of triangles on the reference brick, levels 0..3 (188k triangles),
    the growth exponent p of time ∝ n^p from the last two levels, peak memory of that child process.

(c) Refusals (issue 13: "a refusal in ≤ 10 s"): ``liquifab solve`` as a whole process, default settings, on the two
    bricks the solver must refuse (:data:`REFUSALS`), wall and CPU seconds against :data:`REFUSAL_TARGET_S`, and the
    reason it printed. The reference, timed right after on the same first-level problem, is SE's single level
    (its own verdict on it: not converged, or walls crossed).

``LIQUIFAB_BENCH_CASES=reference,ring2mm python -m bench solver`` runs some of the cases (names: :data:`CASES`);
``LIQUIFAB_BENCH_SKIP_B=1`` skips table (b), ``LIQUIFAB_BENCH_SKIP_C=1`` table (c).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parent.parent
TARGET_EXPONENT = 1.5
TARGET_MEMORY_GB = 2.0
SCALING_LEVELS = 4  # table (b), levels 0..3: 2940, 11760, 47040, 188160 triangles
EVOLVER_TIMEOUT_S = 1800
"""One SE run of the bench (the reference brick at four levels: ~150 s of CPU, more on a loaded machine)."""
PROCESS_TIMEOUT_S = 2400
"""One child process of the bench (ours or SE's, including the SE timeout)."""
FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
TABLE_WIDTH = 170
"""Characters of table (a) (a pipe is 80 wide, which would truncate the numbers)."""

CASES = ("reference", "random", "ring2mm", "asymmetric", "catenoid", "bridge")
"""reference: ``examples/reference-brick.toml``; random: a random one-ring-per-face brick (brick 00 of
``tests/test_solver_campaign.py``, spelled out in :data:`RANDOM_BRICK`); ring2mm: the reference brick with a
2 mm ring (23/25) on +x (coarse edge 3.2 mm); asymmetric: ``examples/asymmetric-brick.toml``; catenoid h = 1,
R = 1; liquid bridge R = 1, L = 2, V = 1.2·2π."""
TARGETS = {"reference": 0.2, "random": 0.3, "ring2mm": 1.0, "asymmetric": 0.3}
"""Issue 13's targets for ours / SE's whole-process wall time (the asymmetric example counts as a random brick)."""
REFERENCE_EXTRA_LEVEL = ("reference",)
"""Cases whose reference is an SE run with one level more than the timed runs (its finest pair extrapolated:
~150 s of CPU for the reference brick)."""
NO_EXTRA_LEVEL = ("random", "ring2mm", "asymmetric")
"""Cases whose extra SE level would cost many minutes (a 1 / 0.8 / 0.6 mm mesh): the reference is the timed SE
run's own finest pair + Richardson."""
REFUSALS = {"closing": ((20.0, 25.0), 5000.0), "pinch": ((15.0, 20.0), 60000.0)}
"""Table (c): six equal rings (r_in, r_out) and the volume (mm³). closing: 5 ml, far below the ~32 ml these rings
need (the walls cross; the refusal computes the closing volume for its message); pinch: six 15/20 rings at 60 ml,
a fold (every start pinches off, then the radius continuation from wider rings is tried)."""
REFUSAL_TARGET_S = 10.0
"""Issue 13: a refusal within 10 s (wall time of the ``liquifab solve`` process)."""
RANDOM_BRICK = (((17.5, 21.95), (23.13, 29.26), (19.02, 24.66), (23.41, 29.27), (20.12, 25.75), (13.3, 20.87)), 73700.0)
"""Brick 00 of the campaign: (r_in, r_out) on +x, -x, +y, -y, +z, -z, and the volume (mm³)."""


def _spec(case: str):
    from bricks import BrickSpec, Ring
    from liquifab.project import load_project

    if case == "reference":
        return load_project(ROOT / "examples" / "reference-brick.toml").bricks[0].spec
    if case == "asymmetric":
        return load_project(ROOT / "examples" / "asymmetric-brick.toml").bricks[0].spec
    if case == "random":
        rings, volume = RANDOM_BRICK
        return BrickSpec(size=80.0, volume=volume, model="shell",
                         rings=[Ring(face=f, r_in=a, r_out=b) for f, (a, b) in zip(FACES, rings)])
    if case in REFUSALS:
        (r_in, r_out), volume = REFUSALS[case]
        return BrickSpec(size=80.0, volume=volume, model="shell",
                         rings=[Ring(face=f, r_in=r_in, r_out=r_out) for f in FACES])
    if case == "ring2mm":
        rings = [Ring(face="+x", r_in=23.0, r_out=25.0)] + [Ring(face=f, r_in=20.0, r_out=25.0) for f in FACES[1:]]
        return BrickSpec(size=80.0, volume=60000.0, model="shell", rings=rings)
    return None


def _toml(spec) -> str:
    """A project file for ``spec`` (default solver settings)."""
    lines = ["[brick]", f"size = {spec.size!r}", f'model = "{spec.model}"', f"volume = {float(spec.volume)!r}", ""]
    for ring in spec.rings:
        face = getattr(ring.face, "value", ring.face)
        lines += ["[[brick.rings]]", f'face = "{face}"', f"center = [{ring.center[0]!r}, {ring.center[1]!r}]",
                  f"r_in = {ring.r_in!r}", f"r_out = {ring.r_out!r}", ""]
    return "\n".join(lines)


def _problem(case: str):
    """(Problem, levels) of a case: a brick's coarse ``brick_problem`` at its volume and default levels."""
    from solver import shapes
    from solver.settings import SolverSettings

    spec = _spec(case)
    if spec is not None:
        from liquifab.solving import brick_levels, brick_problem

        settings = SolverSettings()
        return brick_problem(spec, settings, volume=float(spec.volume)), brick_levels(spec, settings)
    if case == "catenoid":
        return shapes.catenoid(radius=1.0, height=1.0, edge=0.25), 3
    if case == "bridge":
        return shapes.liquid_bridge(radius=1.0, length=2.0, volume=1.2 * 2 * math.pi, edge=0.25), 3
    raise ValueError(case)


def _child(engine: str, case: str, levels: int) -> dict:
    """Run one solve in this (child) process; return its numbers. ``levels``: 0 for the case's own."""
    import resource

    problem, default_levels = _problem(case)
    levels = levels or default_levels
    if engine == "ours":  # a generic problem (bricks run through ``liquifab solve``), or table (b)
        from solver.settings import SolverSettings
        from solver.solve import solve

        start = time.perf_counter()
        result = solve(problem, SolverSettings(), levels=levels)
        out = dict(seconds=time.perf_counter() - start, area=result.area, H=result.mean_curvature,
                   converged=result.converged, reason=result.reason, levels=[dict(lv) for lv in result.levels])
    else:
        from solver.testing import EVOLVER_BRICK_SCHEDULE, evolver_levels, extrapolate_levels

        schedule = EVOLVER_BRICK_SCHEDULE if _spec(case) is not None else None
        result = evolver_levels(problem, levels, schedule=schedule, timeout_s=EVOLVER_TIMEOUT_S)
        evl = result.levels
        H = 0.5 * extrapolate_levels(evl, "pressure")[0] if evl[0]["pressure"] is not None else 0.0
        out = dict(seconds=result.seconds, area=extrapolate_levels(evl, "area")[0], H=H, converged=result.converged,
                   reason=result.reason, levels=[dict(lv) for lv in evl], wall_min=_evolver_wall_min(result))
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def _run_child(engine: str, case: str, levels: int = 0) -> dict:
    argv = [sys.executable, "-m", "bench.bench_solver", engine, case, str(levels)]
    started = time.perf_counter()
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=PROCESS_TIMEOUT_S)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        return {"error": ((proc.stderr or proc.stdout).strip().splitlines() or ["failed"])[-1]}
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    out["process_s"] = wall
    if engine == "ours":  # ours is timed as the whole process; SE's ``seconds`` is its evolver subprocess already
        out["solve_s"], out["seconds"] = out["seconds"], wall
    return out


def _run_cli(case: str) -> dict:
    """``liquifab solve`` on the case's project file, timed as a whole process; its solution.json numbers."""
    spec = _spec(case)
    with tempfile.TemporaryDirectory(prefix="liquifab-bench-") as tmp:
        toml = Path(tmp) / f"{case}.toml"
        toml.write_text(_toml(spec))
        out_dir = Path(tmp) / "out"
        argv = [sys.executable, "-m", "liquifab", "solve", str(toml), "-o", str(out_dir)]
        env = {**os.environ, "LIQUIFAB_CACHE": "off"}  # a solve, not an answer from an earlier run's cache
        started = time.perf_counter()
        proc = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True, timeout=PROCESS_TIMEOUT_S)
        wall = time.perf_counter() - started
        solution = out_dir / "solution.json"
        if not solution.exists():
            return {"error": ((proc.stderr or proc.stdout).strip().splitlines() or ["failed"])[-1], "process_s": wall}
        data = json.loads(solution.read_text())
    levels = [lv for lv in data.get("levels", []) if "area" in lv]
    return dict(seconds=wall, solve_s=float(data.get("seconds", math.nan)), area=data["area_mm2"],
                H=data["mean_curvature_per_mm"], converged=data["converged"], reason=data.get("reason", ""),
                levels=levels, process_s=wall, returncode=proc.returncode)


def _run_refusal(case: str) -> dict:
    """``liquifab solve`` on a brick it must refuse: wall and CPU seconds of the process, exit code, last line."""
    import resource

    with tempfile.TemporaryDirectory(prefix="liquifab-bench-") as tmp:
        toml = Path(tmp) / f"{case}.toml"
        toml.write_text(_toml(_spec(case)))
        argv = [sys.executable, "-m", "liquifab", "solve", str(toml), "-o", str(Path(tmp) / "out")]
        env = {**os.environ, "LIQUIFAB_CACHE": "off"}
        cpu_before = resource.getrusage(resource.RUSAGE_CHILDREN)
        started = time.perf_counter()
        proc = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True, timeout=PROCESS_TIMEOUT_S)
        wall = time.perf_counter() - started
        cpu_after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (cpu_after.ru_utime - cpu_before.ru_utime) + (cpu_after.ru_stime - cpu_before.ru_stime)
    said = " ".join((proc.stderr or proc.stdout).split())
    return dict(seconds=wall, cpu_s=cpu, returncode=proc.returncode, said=said)


def _table_c(console: Console, have_evolver: bool) -> None:
    table = Table(title="(c) refusals: liquifab solve as a whole process (defaults), then SE on the same first level")
    for col in ("brick", "exit", "wall s", "CPU s", "target", "wall / target", "SE s", "SE verdict", "ours / SE",
                "what ours said"):
        table.add_column(col, justify="left" if col in ("brick", "SE verdict", "what ours said") else "right")
    for case in REFUSALS:
        ours = _run_refusal(case)
        ev = _run_child("evolver", case, 1) if have_evolver else None
        ev_ok = ev is not None and "error" not in ev
        ev_verdict = ("failed: " + ev["error"]) if ev and not ev_ok else ("not run" if ev is None else
                                                                          ("converged" if ev["converged"] else
                                                                           ev["reason"][:40]))
        if ev_ok and ev.get("wall_min") is not None:
            ev_verdict += f"; min wall {ev['wall_min']:.2f} mm"
        table.add_row(case, str(ours["returncode"]), f"{ours['seconds']:.1f}", f"{ours['cpu_s']:.1f}",
                      f"≤ {REFUSAL_TARGET_S:g}", f"{ours['seconds'] / REFUSAL_TARGET_S:.2f}",
                      f"{ev['seconds']:.1f}" if ev_ok else "—", ev_verdict,
                      f"{ours['seconds'] / ev['seconds']:.2f}" if ev_ok and ev["seconds"] > 0 else "—",
                      ours["said"][-90:])
        console.print(f"[dim]{case}: ours {ours['seconds']:.1f} s wall, {ours['cpu_s']:.1f} s CPU, exit "
                      f"{ours['returncode']}: {ours['said'][-300:]}")
    Console(width=TABLE_WIDTH, file=console.file).print(table)


def _evolver_wall_min(result) -> float | None:
    """Thinnest wall of SE's final mesh (signed: negative where its surfaces crossed), measured as ours is."""
    from types import SimpleNamespace

    import numpy as np

    from solver.result import INNER
    from solver.solve import wall_thickness

    thickness = wall_thickness(SimpleNamespace(faces=result.faces, face_labels=result.face_labels), result.vertices)
    if thickness is None:
        return None
    values = thickness[np.unique(result.faces[result.face_labels == INNER])]
    return float(np.nanmin(values)) if np.isfinite(values).any() else None


def _reference(case: str, timed_ev: dict, extra_ev: dict | None) -> tuple[float | None, float | None, str]:
    """(area, H, note) of the reference: closed form, or SE's finest pair (extrapolated)."""
    from solver.testing import BRIDGE_AREA, BRIDGE_DP, CATENOID_H1_AREA

    if case == "catenoid":
        return CATENOID_H1_AREA, 0.0, "closed form"
    if case == "bridge":
        return BRIDGE_AREA, BRIDGE_DP / 2, "closed form"
    source = extra_ev if extra_ev and "error" not in extra_ev else timed_ev
    if not source or "error" in source:
        return None, None, "no SE reference"
    n = len(source["levels"])
    note = f"SE levels {n - 2}-{n - 1} + Richardson" + ("" if source is extra_ev else " (the timed run)")
    return source["area"], source["H"], note


def _error(value: float, reference: float | None, floor: float = 0.0) -> str:
    if reference is None or value is None or not math.isfinite(value):
        return "—"
    scale = max(abs(reference), floor)
    return f"{abs(value - reference) / scale:.1e}" if scale else f"{abs(value - reference):.1e} abs"


def _table_a(console: Console, results: dict) -> None:
    table = Table(title="(a) ours vs Surface Evolver: whole processes, one after the other, same levels")
    for col in ("case", "solver", "levels", "area", "H", "area err", "H err", "wall s", "start-up s", "ours/SE",
                "target"):
        table.add_column(col, justify="left" if col in ("case", "solver") else "right")
    for case, (ours, ev, extra) in results.items():
        ref_area, ref_H, note = _reference(case, ev, extra)
        rows = (("SE", ev), ("ours", ours))
        for name, r in rows:
            if r is None or "error" in r:
                table.add_row(case if name == "SE" else "", name, f"[red]failed: {(r or {}).get('error', 'not run')}")
                continue
            ratio, target = "", ""
            if name == "ours" and ev and "error" not in ev:
                ratio = f"{r['seconds'] / ev['seconds']:.2f}"
                target = f"≤ {TARGETS[case]:g}" if case in TARGETS else ""
            startup = f"{r['seconds'] - r['solve_s']:.2f}" if "solve_s" in r else ""
            flag = "" if r.get("converged") else " [red](not converged)"
            table.add_row(case if name == "SE" else "", name + flag, str(len(r["levels"])), f"{r['area']:.6f}",
                          f"{r['H']:.7g}", _error(r["area"], ref_area), _error(r["H"], ref_H, 1e-3),
                          f"{r['seconds']:.1f}", startup, ratio, target)
        if ref_area is not None:
            table.add_row("", f"[dim]ref: {note}", "", f"[dim]{ref_area:.6f}", f"[dim]{ref_H:.7g}", *[""] * 6)
    Console(width=TABLE_WIDTH, file=console.file).print(table)
    console.print("[dim]H err relative to max(|H_ref|, 1e-3 /mm) (issue 13); wall s: SE = the evolver subprocess, "
                  "ours = the liquifab solve process (bricks) or the bench child process (generic problems).")


def _table_b(console: Console, ours: dict) -> None:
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
                      f"{r['seconds'] / max(r['iterations'], 1):.3f}", "—" if p is None else f"{p:.2f}")
        prev = r
    console.print(table)
    a, b = ours["levels"][-2], ours["levels"][-1]
    p = math.log(b["seconds"] / a["seconds"]) / math.log(b["faces"] / a["faces"])
    mem_gb = ours["peak_rss_mb"] / 1024.0
    console.print(f"growth exponent p (time ∝ n^p, last two levels): {p:.2f}; target ≤ {TARGET_EXPONENT}: "
                  f"ratio {p / TARGET_EXPONENT:.2f}")
    console.print(f"peak memory (child process, {b['faces']} triangles): {mem_gb:.2f} GB; target < {TARGET_MEMORY_GB} GB")


def _run_case(console: Console, case: str, have_evolver: bool) -> tuple:
    """Ours, then SE on as many levels as ours used (a solve adds levels while its error estimate misses the
    tolerance), then SE's reference run with one level more (if any): one process at a time."""
    ours = _run_cli(case) if _spec(case) is not None else _run_child("ours", case)
    levels = len(ours["levels"]) if "error" not in ours and ours["levels"] else 0
    ev = _run_child("evolver", case, levels) if have_evolver else None
    extra = None
    if have_evolver and case in REFERENCE_EXTRA_LEVEL and ev and "error" not in ev:
        extra = _run_child("evolver", case, len(ev["levels"]) + 1)
    console.print(f"[dim]{case}: ours {_fmt_s(ours)}; SE {_fmt_s(ev)}; SE reference run {_fmt_s(extra)}")
    return ours, ev, extra


def _fmt_s(r: dict | None) -> str:
    """One result in one line (the numbers survive a narrow terminal that truncates the table)."""
    if r is None:
        return "not run"
    if "error" in r:
        return f"failed ({r['error']})"
    return (f"{r['seconds']:.1f} s, {len(r['levels'])} levels, area {r['area']:.6f}, H {r['H']:.8g}, "
            f"converged {r['converged']}")


def main(console: Console) -> None:
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from solver.evolver import available

    wanted = [c for c in os.environ.get("LIQUIFAB_BENCH_CASES", ",".join(CASES)).split(",") if c]
    unknown = sorted(set(wanted) - set(CASES))
    if unknown:
        raise ValueError(f"LIQUIFAB_BENCH_CASES: unknown case(s) {unknown} (allowed: {', '.join(CASES)})")
    have_evolver = available()
    started = time.perf_counter()
    results = {case: _run_case(console, case, have_evolver) for case in wanted}
    _table_a(console, results)
    if not os.environ.get("LIQUIFAB_BENCH_SKIP_B"):
        _table_b(console, _run_child("ours", "reference", SCALING_LEVELS))
    if not os.environ.get("LIQUIFAB_BENCH_SKIP_C"):
        _table_c(console, have_evolver)
    console.print(f"bench wall time {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    engine, case_name, level_count = sys.argv[1], sys.argv[2], int(sys.argv[3])
    print(json.dumps(_child(engine, case_name, level_count), default=float))

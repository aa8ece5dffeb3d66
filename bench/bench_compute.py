"""The compute engine: serial against the local Dask cluster against the result cache, as whole processes.

(a) an 8-point volume sweep of the reference brick (45–80 ml, no marks: ``liquifab sweep``) and (b) a 3-type habitat
(three bricks of the reference rings at 50, 60 and 70 ml: three distinct solves, ``liquifab solve``), each run as a
whole ``liquifab`` process (imports, cluster start-up and file writing included), one after the other:

* serially (``--scheduler serial``, no cache),
* on the embedded local cluster (``--scheduler local``: one process per core, no cache),
* from the result cache (a second run after a run that filled it),

with the wall times, the ratios serial / local and serial / cache, and the best ratio the tasks allow on this
machine's cores (the sum of the serial run's per-task seconds over the longest-first schedule's makespan: three
equal solves on two cores cannot beat 1.5×). The issue's targets on 2 cores: local ≥ 1.7× serial, cache ≥ 20×.
The machine's own ceiling is printed below the table: one serial solve alone against as many copies as cores
started at once (:func:`machine_ratio`; no Dask involved).
(c) ``liquifab solve`` of the examples a second time (from the cache), in seconds (target < 2 s). Solver settings:
``BENCH_EDGE_MM`` (two levels, 8 and 4 mm edges). The load average is printed with every measurement: other work
on the machine takes cores from the cluster.
"""

from __future__ import annotations

import heapq
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parent.parent
BENCH_EDGE_MM = 4.0
"""Finest edge of the bench's solves: two levels (8, 4 mm; ~12k triangles), a few seconds per brick — long
enough that the cluster's start-up is not the whole story, short enough for ``make bench``."""
TARGET_LOCAL = 1.7
TARGET_CACHE = 20.0
TARGET_SECOND_BUILD_S = 2.0
VOLUMES = (45000.0, 80000.0, 8)
"""``--volume START:STOP:N`` of the sweep: 45, 50, …, 80 ml."""
HABITAT_VOLUMES = (50000.0, 60000.0, 70000.0)
RINGS = '[[{table}.rings]]\nface = "all"\nr_in = 20.0\nr_out = 25.0\n'
SOLVER = f"\n[solver]\nedge_length_mm = {BENCH_EDGE_MM}\n"


def _habitat_text() -> str:
    bricks = "".join(f'\n[[bricks]]\nname = "T{i}"\nposition = [{i}, 0, 0]\nsize = 80.0\nvolume = {v}\n'
                     + RINGS.format(table="bricks") for i, v in enumerate(HABITAT_VOLUMES))
    return bricks + SOLVER


def _brick_text() -> str:
    return "[brick]\nsize = 80.0\nvolume = 60000.0\n" + RINGS.format(table="brick") + SOLVER


def _liquifab(args: list[str], scheduler: str, cache: str) -> float:
    """Wall time of one whole ``liquifab`` process; it must succeed."""
    env = {**os.environ, "LIQUIFAB_CACHE": cache, "PYTHONPATH": str(ROOT)}
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "liquifab", *args, "--scheduler", scheduler], env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"liquifab {' '.join(args)} exited with {done.returncode}: {done.stderr[-2000:]}")
    return elapsed


def machine_ratio(tmp: Path, copies: int) -> tuple[float, float, float]:
    """What the machine itself gives independent processes, without Dask: (one serial ``liquifab solve`` of the
    brick alone, s; ``copies`` of it started at once, s until the last ends; throughput ratio ``copies × alone /
    together``). The local cluster cannot beat this ratio; on a machine whose cores share caches, memory bandwidth or
    a host's time slices it is below ``copies``."""
    from concurrent.futures import ThreadPoolExecutor

    def solve(name: str) -> float:
        return _liquifab(["solve", str(tmp / "brick.toml"), "-o", str(tmp / name)], "serial", "off")

    alone = solve("alone")
    start = time.perf_counter()
    with ThreadPoolExecutor(copies) as pool:  # each thread only waits for its process
        list(pool.map(solve, [f"copy-{k}" for k in range(copies)]))
    together = time.perf_counter() - start
    return alone, together, copies * alone / together


def best_ratio(seconds: list[float], workers: int) -> float:
    """Serial time over the makespan of the longest-first schedule on ``workers`` (what perfect overlap gives).

        >>> best_ratio([1.0, 1.0, 1.0], 2)
        1.5
    """
    loads = [0.0] * max(1, min(workers, len(seconds)))
    for value in sorted(seconds, reverse=True):
        heapq.heapreplace(loads, loads[0] + value)
    return sum(seconds) / max(loads)


def _task_seconds(out: Path, sweep: bool) -> list[float]:
    if sweep:
        return [float(row["seconds"]) for row in json.loads((out / "sweep.json").read_text())["rows"]]
    return [float(json.loads(p.read_text())["seconds"]) for p in sorted(out.glob("solutions/*/solution.json"))]


def _row(table: Table, name: str, args, tmp: Path, sweep: bool) -> None:
    """Serial, local, cache for one piece of work (each a whole process), one row of the table."""
    loads = [os.getloadavg()[0]]
    serial = _liquifab([*args, "-o", str(tmp / f"{name}-serial")], "serial", "off")
    loads.append(os.getloadavg()[0])
    local = _liquifab([*args, "-o", str(tmp / f"{name}-local")], "local", "off")
    loads.append(os.getloadavg()[0])
    cache = str(tmp / f"{name}-cache")
    _liquifab([*args, "-o", str(tmp / f"{name}-fill")], "local", cache)
    cached = _liquifab([*args, "-o", str(tmp / f"{name}-cached")], "local", cache)
    ideal = best_ratio(_task_seconds(tmp / f"{name}-serial", sweep), os.cpu_count() or 1)
    table.add_row(name, f"{serial:.1f}", f"{local:.1f}", f"{cached:.2f}",
                  f"{serial / local:.2f}× (≥ {TARGET_LOCAL:g})", f"{ideal:.2f}×",
                  f"{serial / cached:.0f}× (≥ {TARGET_CACHE:g})", " / ".join(f"{x:.1f}" for x in loads))


def main(console: Console) -> None:
    table = Table(title=f"compute engine, whole processes one after the other ({os.cpu_count()} cores; solver edge "
                        f"{BENCH_EDGE_MM:g} mm; best: the tasks' serial seconds over a longest-first schedule)",
                  title_justify="left")
    for column in ("work", "serial s", "local s", "cache s", "serial/local", "best", "serial/cache",
                   "load (serial/local/cache)"):
        table.add_column(column, justify="right" if column != "work" else "left")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "habitat.toml").write_text(_habitat_text())
        (tmp / "brick.toml").write_text(_brick_text())
        start, stop, n = VOLUMES
        _row(table, "8-point volume sweep", ["sweep", str(tmp / "brick.toml"), "--volume", f"{start:g}:{stop:g}:{n}",
                                             "--no-marks"], tmp, sweep=True)
        _row(table, "3-type habitat (solve)", ["solve", str(tmp / "habitat.toml")], tmp, sweep=False)
        console.print(table)
        cores = os.cpu_count() or 1
        alone, together, ratio = machine_ratio(tmp, cores)
        console.print(f"the machine without Dask: one serial solve of the brick {alone:.1f} s alone, {cores} copies at "
                      f"once {together:.1f} s: {ratio:.2f}× the throughput (the ceiling for serial/local above; "
                      f"load {os.getloadavg()[0]:.1f})")
        examples = Table(title="liquifab solve of the examples: first run (local cluster) and second run (cache)",
                         title_justify="left")
        for column in ("example", "first s", "second s", f"target < {TARGET_SECOND_BUILD_S:g} s"):
            examples.add_column(column)
        for name in ("reference-brick", "asymmetric-brick"):
            source = str(ROOT / "examples" / f"{name}.toml")
            cache = str(tmp / "examples-cache")
            first = _liquifab(["solve", source, "-o", str(tmp / f"{name}-1")], "local", cache)
            second = _liquifab(["solve", source, "-o", str(tmp / f"{name}-2")], "local", cache)
            examples.add_row(name, f"{first:.1f}", f"{second:.2f}", "yes" if second < TARGET_SECOND_BUILD_S else "NO")
        console.print(examples)


if __name__ == "__main__":
    main(Console())

"""The compute engine: serial against the local Dask cluster against the result cache, as whole processes.

(a) an 8-point volume sweep of the reference brick (45–80 ml, no marks: ``liquifab sweep``) and (b) a 3-type habitat
(three bricks of the reference rings at 50, 60 and 70 ml: three distinct solves, ``liquifab solve``), each run as a
whole ``liquifab`` process (imports, cluster start-up and file writing included), one after the other:

* serially (``--scheduler serial``, no cache),
* on the embedded local cluster (``--scheduler local``: one process per core, no cache),
* from the result cache (a second run after a run that filled it; a run that had to solve — an edit of the solver's
  sources meanwhile changes every key — is marked ``MISS``, not counted as a cache time),

each :data:`REPEATS` times; the table shows the best time of each and the spread (slowest − best), the ratios of the
best times, and three ceilings: "best", what the tasks allow on this machine's cores (the sum of the serial run's
per-task seconds over the longest-first schedule's makespan: three equal solves on two cores cannot beat 1.5×);
"bound", what the whole run allows on this machine (:func:`bound_ratio`: Amdahl's law with the serial run's
non-task seconds kept serial and the tasks slowed as the machine slows that many processes at once — measured first,
:func:`machine_ratio`: one serial solve alone against as many copies as cores started at once, no Dask involved);
and "floor", the best serial / cache any cache allows (serial over the start-up of ``liquifab --version``, the
interpreter and the command tree, which every run pays). The issue's targets on 2 cores: local ≥ 1.7× serial, cache
≥ 20×.
(c) ``liquifab solve`` of the examples a second time (from the cache), in seconds (target < 2 s).

Solver settings: the project defaults (``[solver]`` left out: what users run; three levels, 8 / 4 / 2 mm, ~47k
triangles a brick, a few seconds each). The earlier ``BENCH_EDGE_MM = 4`` was coarser in name only: it ended on the
same 47 040-triangle mesh (the area tolerance added the 2 mm level). The habitat stays three solves, as the issue
describes it: a habitat build with its fixator variants (three more tasks) took 2.5–8 min a build on 2 cores (two
builds 5–16 min, ``tests/test_compute.py``), and the table needs four builds per repeat: its ceiling is printed
instead. ``uptime``'s load average is printed with every measurement: other work on the machine takes cores from the
cluster.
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
TARGET_LOCAL = 1.7
TARGET_CACHE = 20.0
TARGET_SECOND_BUILD_S = 2.0
REPEATS = 2
"""Every measurement is taken this often (the best counts, the spread is shown): the 2 cores are shared with other
work, which only ever makes a run slower."""
VOLUMES = (45000.0, 80000.0, 8)
"""``--volume START:STOP:N`` of the sweep: 45, 50, …, 80 ml."""
HABITAT_VOLUMES = (50000.0, 60000.0, 70000.0)
RINGS = '[[{table}.rings]]\nface = "all"\nr_in = 20.0\nr_out = 25.0\n'


def _habitat_text() -> str:
    bricks = "".join(f'\n[[bricks]]\nname = "T{i}"\nposition = [{i}, 0, 0]\nsize = 80.0\nvolume = {v}\n'
                     + RINGS.format(table="bricks") for i, v in enumerate(HABITAT_VOLUMES))
    return bricks


def _brick_text() -> str:
    return "[brick]\nsize = 80.0\nvolume = 60000.0\n" + RINGS.format(table="brick")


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
    return sum(seconds) / _makespan(seconds, workers)


def _makespan(seconds: list[float], workers: int) -> float:
    """When the last of ``seconds`` ends on ``workers``, longest first, each to the first free worker."""
    loads = [0.0] * max(1, min(workers, len(seconds)))
    for value in sorted(seconds, reverse=True):
        heapq.heapreplace(loads, loads[0] + value)
    return max(loads)


def bound_ratio(serial_s: float, seconds: list[float], workers: int, machine: float) -> float:
    """The best serial / local this machine allows a whole run (Amdahl): what is not a task (``serial_s`` less the
    tasks' ``seconds``: start-up, imports, the plot, file writing) stays serial, and the tasks run longest first on
    ``workers`` at the throughput the machine gives that many processes at once (``machine``, from
    :func:`machine_ratio`: each runs ``workers / machine`` times as long as alone). Dask's own cost is not in it.

        >>> round(bound_ratio(22.0, [2.5] * 8, 2, 2.0), 2)     # 2 s serial, 10 s of tasks on each core
        1.83
    """
    fixed = max(0.0, serial_s - sum(seconds))
    slowdown = min(workers, len(seconds)) / machine if machine > 0 else 1.0
    return serial_s / (fixed + _makespan(seconds, workers) * max(1.0, slowdown))


def _task_seconds(out: Path, sweep: bool) -> list[float]:
    if sweep:
        return [float(row["seconds"]) for row in json.loads((out / "sweep.json").read_text())["rows"]]
    return [float(json.loads(p.read_text())["seconds"]) for p in sorted(out.glob("solutions/*/solution.json"))]


def _entries(cache: str) -> int:
    """Complete entries in a cache folder (a run served from the cache adds none)."""
    return sum(1 for _ in Path(cache).rglob("result.json"))


def _spread(times: list[float], digits: int = 1) -> str:
    """``best (+spread)`` of repeated wall times, s."""
    return f"{min(times):.{digits}f} (+{max(times) - min(times):.{digits}f})"


def startup_floor() -> list[float]:
    """Wall times of ``liquifab --version`` (the interpreter and the command tree: what every run pays), s."""
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "liquifab", "--version"], env={**os.environ, "PYTHONPATH": str(ROOT)},
                       stdout=subprocess.DEVNULL, check=True)
        times.append(time.perf_counter() - start)
    return times


def _row(table: Table, name: str, args, tmp: Path, sweep: bool, floor: float, machine: float) -> None:
    """Serial, local, cache for one piece of work (each a whole process, :data:`REPEATS` times), one row."""
    serial, local, cached, loads, misses = [], [], [], [], 0
    cache = str(tmp / f"{name}-cache")
    for k in range(REPEATS):
        loads.append(os.getloadavg()[0])
        serial.append(_liquifab([*args, "-o", str(tmp / f"{name}-serial-{k}")], "serial", "off"))
        loads.append(os.getloadavg()[0])
        local.append(_liquifab([*args, "-o", str(tmp / f"{name}-local-{k}")], "local", "off"))
        loads.append(os.getloadavg()[0])
        if k == 0 or misses:
            _liquifab([*args, "-o", str(tmp / f"{name}-fill-{k}")], "local", cache)
        before = _entries(cache)
        elapsed = _liquifab([*args, "-o", str(tmp / f"{name}-cached-{k}")], "local", cache)
        if _entries(cache) == before:
            cached.append(elapsed)
        else:  # the code fingerprint changed between the fill and this run: it solved, not a cache time
            misses += 1
    task_seconds = _task_seconds(tmp / f"{name}-serial-0", sweep)
    ideal = best_ratio(task_seconds, os.cpu_count() or 1)
    bound = bound_ratio(serial[0], task_seconds, os.cpu_count() or 1, machine)
    cache_cell = _spread(cached, 2) if cached else "MISS"
    cache_ratio = f"{min(serial) / min(cached):.1f}× (≥ {TARGET_CACHE:g})" if cached else "—"
    table.add_row(name, _spread(serial), _spread(local), cache_cell + (f" {misses} MISS" if cached and misses else ""),
                  f"{min(serial) / min(local):.2f}× (≥ {TARGET_LOCAL:g})", f"{bound:.2f}×", f"{ideal:.2f}×",
                  cache_ratio,
                  f"{min(serial) / floor:.0f}×", " / ".join(f"{x:.1f}" for x in loads))


def main(console: Console) -> None:
    cores = os.cpu_count() or 1
    table = Table(title=f"compute engine, whole processes one after the other ({cores} cores; default solver "
                        f"settings; best of {REPEATS} (+spread); bound: Amdahl on this machine's throughput; best: the "
                        f"tasks' serial seconds over a longest-first schedule; floor: serial over the start-up of "
                        f"`liquifab --version`)", title_justify="left")
    for column in ("work", "serial s", "local s", "cache s", "serial/local", "bound", "best", "serial/cache", "floor",
                   "load (serial/local/cache)…"):
        table.add_column(column, justify="right" if column != "work" else "left")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "habitat.toml").write_text(_habitat_text())
        (tmp / "brick.toml").write_text(_brick_text())
        floor = startup_floor()
        console.print(f"start-up floor (`liquifab --version`): {_spread(floor, 2)} s; {_uptime()}", highlight=False)
        alone, together, ratio = machine_ratio(tmp, cores)
        console.print(f"the machine without Dask: one serial solve of the brick {alone:.1f} s alone, {cores} copies at "
                      f"once {together:.1f} s: {ratio:.2f}× the throughput (load {os.getloadavg()[0]:.1f})")
        start, stop, n = VOLUMES
        _row(table, "8-point volume sweep", ["sweep", str(tmp / "brick.toml"), "--volume", f"{start:g}:{stop:g}:{n}",
                                             "--no-marks"], tmp, sweep=True, floor=min(floor), machine=ratio)
        _row(table, "3-type habitat (solve)", ["solve", str(tmp / "habitat.toml")], tmp, sweep=False, floor=min(floor),
             machine=ratio)
        console.print(table)
        console.print(_uptime(), highlight=False)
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
        console.print(_uptime(), highlight=False)


def _uptime() -> str:
    """``uptime``'s line (load averages over 1, 5, 15 min): what else ran while this was measured."""
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


if __name__ == "__main__":
    main(Console())

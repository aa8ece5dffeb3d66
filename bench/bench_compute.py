"""The compute engine: serial against the local Dask cluster against the result cache.

(a) an 8-point volume sweep of the reference brick (45–80 ml, no marks) and (b) a 3-type habitat (three bricks of
the reference rings at 50, 60 and 70 ml: three distinct solves), each solved

* serially in this process (``scheduler = "serial"``, no cache),
* on the embedded local cluster (``scheduler = "local"``: one process per core, no cache; start-up included),
* from the result cache (a second run after a run that filled it),

with the wall time and the ratios serial / local and serial / cache. The issue's targets on 2 cores: local ≥ 1.7×
serial, cache ≥ 20×. (c) ``liquifab solve`` of the examples a second time (from the cache), in seconds (target < 2 s).
Solver settings: ``BENCH_SETTINGS`` (two levels, 8 and 4 mm edges).
"""

from __future__ import annotations

import io
import os
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parent.parent
BENCH_EDGE_MM = 4.0
"""Finest edge of the bench's solves: two levels (8, 4 mm; ~12k triangles), a few seconds per brick — long
enough that the cluster's start-up (~2–4 s) is not the whole story, short enough for ``make bench``."""
TARGET_LOCAL = 1.7
TARGET_CACHE = 20.0
TARGET_SECOND_BUILD_S = 2.0
VOLUMES = [45000.0 + 5000.0 * k for k in range(8)]
HABITAT_VOLUMES = (50000.0, 60000.0, 70000.0)


@contextmanager
def _cache(value: str):
    old = os.environ.get("LIQUIFAB_CACHE")
    os.environ["LIQUIFAB_CACHE"] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("LIQUIFAB_CACHE", None)
        else:
            os.environ["LIQUIFAB_CACHE"] = old


def _habitat_text() -> str:
    bricks = "".join(f'\n[[bricks]]\nname = "T{i}"\nposition = [{i}, 0, 0]\nsize = 80.0\nvolume = {v}\n'
                     f'[[bricks.rings]]\nface = "all"\nr_in = 20.0\nr_out = 25.0\n' for i, v in enumerate(HABITAT_VOLUMES))
    return bricks + f"\n[solver]\nedge_length_mm = {BENCH_EDGE_MM}\n"


def _timed(action) -> float:
    start = time.perf_counter()
    action()
    return time.perf_counter() - start


def _sweep(scheduler: str) -> None:
    from bricks import BrickSpec, Ring
    from liquifab.compute import ComputeSettings
    from liquifab.report.sweep import run_sweep
    from solver.settings import SolverSettings

    spec = BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=20.0, r_out=25.0)
                                                       for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    result = run_sweep(spec, SolverSettings(edge_length_mm=BENCH_EDGE_MM), "volume", VOLUMES, marks=False,
                       compute=ComputeSettings(scheduler=scheduler))
    assert all(row["converged"] for row in result.rows), [row["reason"] for row in result.rows]


def _build(project: Path, out: Path, scheduler: str) -> None:
    from liquifab.cli import run_build

    code = run_build(project, out, ["solve"], False, scheduler)
    assert code == 0, f"liquifab solve {project} exited with {code}"


def main(console: Console) -> None:
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    quiet = Console(file=io.StringIO())  # the stages' own output is not the bench's
    import liquifab.cli as cli

    plain_console = cli.Console
    cli.Console = lambda *a, **k: quiet  # run_build prints its tables; keep the bench's table readable
    try:
        _measure(console)
    finally:
        cli.Console = plain_console


def _measure(console: Console) -> None:
    load = os.getloadavg()[0]  # other jobs on the machine take cores from the cluster: say how many were busy
    table = Table(title=f"compute engine ({os.cpu_count()} cores, load average {load:.1f} at the start; solver edge "
                        f"{BENCH_EDGE_MM:g} mm)", title_justify="left")
    for column in ("work", "serial s", "local cluster s", "cache s", "serial / local", "serial / cache"):
        table.add_column(column, justify="right" if column != "work" else "left")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        project = tmp / "habitat.toml"
        project.write_text(_habitat_text())
        rows = []
        with _cache("off"):
            sweep_serial = _timed(lambda: _sweep("serial"))
            sweep_local = _timed(lambda: _sweep("local"))
            habitat_serial = _timed(lambda: _build(project, tmp / "serial", "serial"))
            habitat_local = _timed(lambda: _build(project, tmp / "local", "local"))
        with _cache(str(tmp / "cache")):
            _sweep("local")
            sweep_cache = _timed(lambda: _sweep("local"))
            _build(project, tmp / "fill", "local")
            habitat_cache = _timed(lambda: _build(project, tmp / "cached", "local"))
        rows.append(("8-point volume sweep", sweep_serial, sweep_local, sweep_cache))
        rows.append(("3-type habitat (solve)", habitat_serial, habitat_local, habitat_cache))
        for name, serial, local, cached in rows:
            table.add_row(name, f"{serial:.1f}", f"{local:.1f}", f"{cached:.2f}", f"{serial / local:.2f}× "
                          f"(target ≥ {TARGET_LOCAL:g})", f"{serial / cached:.0f}× (target ≥ {TARGET_CACHE:g})")
        console.print(table)
        examples = Table(title="liquifab solve of the examples: first run (local cluster) and second run (cache)",
                         title_justify="left")
        for column in ("example", "first s", "second s", f"target < {TARGET_SECOND_BUILD_S:g} s"):
            examples.add_column(column)
        with _cache(str(tmp / "cache")):
            for name in ("reference-brick", "asymmetric-brick"):
                source = ROOT / "examples" / f"{name}.toml"
                first = _timed(lambda source=source, name=name: _build(source, tmp / f"{name}-1", "local"))
                second = _timed(lambda source=source, name=name: _build(source, tmp / f"{name}-2", "local"))
                examples.add_row(name, f"{first:.1f}", f"{second:.2f}", "yes" if second < TARGET_SECOND_BUILD_S else "NO")
        console.print(examples)


if __name__ == "__main__":
    main(Console())

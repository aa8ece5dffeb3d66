"""The compute engine (liquifab/compute.py) and the result cache (liquifab/result_cache.py).

A real Dask cluster — ``dask scheduler`` and two ``dask worker`` processes on localhost, free ports — solves a
3-type habitat (three distinct bricks, coarse settings) and an 8-point volume sweep; the files must equal the
serial run's byte for byte, except the wall-clock ``seconds`` of each solve (the one number the README says
changes between two runs), and stay so when one worker is killed (SIGKILL, with its nanny) in the middle of a
task. The cache must give back exactly what was solved, entries must appear only whole, and a second build must be
served from it, without starting an engine or importing the solver.
"""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from bricks import BrickSpec, Ring
from bricks.rotations import ROTATIONS
from liquifab.compute import ComputeSettings, Task, TaskFailure, resolve_settings, run_tasks
from liquifab.result_cache import ResultCache, solve_key
from solver.settings import SolverSettings

ROOT = Path(__file__).resolve().parent.parent
DASK = Path(sys.executable).parent / "dask"
COARSE = SolverSettings(edge_length_mm=8.0, tolerance=0.01)
"""One level of 8 mm edges (2940 triangles): ~3 s a brick, converged; what the byte comparison needs is real
solves, not accurate ones."""
FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
CLUSTER_START_TIMEOUT_S = 90
"""Scheduler and two workers up (imports of dask on a loaded 2-core machine take several seconds each)."""


def _brick(volume: float) -> BrickSpec:
    return BrickSpec(size=80.0, volume=volume, rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in FACES])


HABITAT = "\n".join(f"""
[[bricks]]
name = "{name}"
position = [{i}, 0, 0]
size = 80.0
volume = {volume}
[[bricks.rings]]
face = "all"
r_in = 20.0
r_out = 25.0
""" for i, (name, volume) in enumerate((("A", 50000.0), ("B", 60000.0), ("C", 70000.0)))) + """
[solver]
edge_length_mm = 8.0
tolerance = 0.01
"""
INTERRUPTED_EDGE_MM = 2.0
"""Finest edge of the habitat whose solves Ctrl-C interrupts: three levels (8, 4, 2 mm), tens of seconds per solve,
so the interrupt at 0.3 s or 1.5 s after the cluster starts finds every solve running."""
HARDWARE = HABITAT + """
[fixator]
tessellation_mm = 1.0
"""
"""The habitat with its fixators (three variants), meshed at the coarsest tessellation the ``[fixator]`` table allows:
what the comparison needs is every part built, written, placed and checked, not fine meshes."""


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


WALL_CLOCK_KEYS = ("seconds", "plan time (s)")
"""Keys (JSON) and table rows (Markdown) that hold wall-clock times: the only values two runs may differ in."""


def _without_seconds(value):
    if isinstance(value, dict):
        return {k: _without_seconds(v) for k, v in value.items() if k not in WALL_CLOCK_KEYS}
    if isinstance(value, list):
        return [_without_seconds(v) for v in value]
    return value


def _content(path: Path) -> bytes:
    """The file's bytes; in JSON and CSV files the wall-clock ``seconds`` are left out (they differ every run)."""
    data = path.read_bytes()
    if path.suffix == ".json":
        return json.dumps(_without_seconds(json.loads(data)), indent=1).encode()
    if path.suffix == ".csv":
        rows = list(csv.reader(io.StringIO(data.decode())))
        drop = rows[0].index("seconds") if "seconds" in rows[0] else None
        return "\n".join(",".join(c for i, c in enumerate(r) if i != drop) for r in rows).encode()
    if path.suffix == ".md":
        return b"\n".join(line for line in data.split(b"\n")
                          if not any(line.startswith(f"| {key} |".encode()) for key in WALL_CLOCK_KEYS))
    return data


def _assert_same_folders(a: Path, b: Path) -> None:
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files_a == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for name in files_a:
        assert _content(a / name) == _content(b / name), name
    raw = [n for n in files_a if n.suffix not in (".json", ".csv")]
    assert raw, "the meshes must be compared raw"


@pytest.fixture(scope="module")
def solved():
    """One coarse solve of the reference brick (in this process)."""
    from liquifab.solving import solve_brick

    spec = _brick(60000.0).canonical()[0]
    return spec, solve_brick(spec, COARSE)


def test_cache_gives_back_exactly_what_was_solved(solved, tmp_path):
    from liquifab.solving import write_solution

    spec, result = solved
    cache = ResultCache(tmp_path / "cache")
    key = solve_key(spec, COARSE)
    assert cache.get(key) is None and cache.put(key, result, spec)
    back = cache.get(key)
    for f in fields(result):
        mine, theirs = getattr(result, f.name), getattr(back, f.name)
        if isinstance(mine, np.ndarray):
            assert mine.dtype == theirs.dtype and np.array_equal(mine, theirs, equal_nan=True), f.name
        else:
            assert type(mine) is type(theirs) and (mine == theirs or mine != mine), f.name
    for name, data in zip(("a", "b"), (result, back)):
        write_solution(tmp_path / name, data, spec)
    for file in ("solution.json", "solution.ply", "solution.stl"):
        assert (tmp_path / "a" / file).read_bytes() == (tmp_path / "b" / file).read_bytes()
    assert cache.info().entries == 1 and cache.info().bytes > 100_000
    # the key: the canonical spec (any rotation of the brick), the settings
    turned = _brick(60000.0).model_copy(update={"rings": [Ring(face="+x", r_in=20.0, r_out=25.0)]})
    assert solve_key(turned.rotated(ROTATIONS[5]), COARSE) == solve_key(turned, COARSE)
    assert solve_key(spec, COARSE) != solve_key(spec, COARSE.model_copy(update={"tolerance": 0.005}))
    assert solve_key(spec, COARSE) != solve_key(_brick(60001.0), COARSE)


def test_cache_entries_appear_whole(solved, tmp_path, monkeypatch):
    import liquifab.solving

    spec, result = solved
    cache = ResultCache(tmp_path)
    key = solve_key(spec, COARSE)

    def dies_halfway(directory, *args):
        directory.mkdir(parents=True, exist_ok=True)
        (directory / "solution.json").write_text("{")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(liquifab.solving, "write_solution", dies_halfway)
    with pytest.raises(OSError):
        cache.put(key, result, spec)
    assert cache.get(key) is None and not cache.has(key) and cache.info().entries == 0
    assert not list(tmp_path.rglob("*.partial"))  # cleaned up
    # a writer killed (SIGKILL: no clean-up) leaves only a temporary folder, which is never read as an entry
    (tmp_path / "v1" / key[:2] / f".{key[:16]}.x.partial").mkdir(parents=True)
    (tmp_path / "v1" / key[:2] / f".{key[:16]}.x.partial" / "result.json").write_text("{")
    assert cache.get(key) is None and cache.info().entries == 0
    monkeypatch.undo()
    assert cache.put(key, result, spec) and cache.get(key).area == result.area
    assert cache.clear() == 1 and cache.get(key) is None



NOT_FOR_A_CACHED_RUN = ("distributed", "dask", "scipy", "triangle", "solver.solve", "solver.shapes", "matplotlib",
                        "trimesh", "build123d", "OCP")
"""What a run served entirely from the cache must not import: the engine, SciPy and the solver, the CAD stack
(it reads the entries and writes the files; how fast: ``python -m bench compute``)."""
_CACHED_RUN = """
import sys
import liquifab.result_cache as rc
rc.code_fingerprint = lambda: "test"  # the key the test stored under (other work may be editing the solver)
from liquifab.cli import run_build
code = run_build(__import__("pathlib").Path(sys.argv[1]), __import__("pathlib").Path(sys.argv[2]), ["solve"], False)
print("loaded:", ",".join(sorted(m for m in sys.argv[3].split(",") if m in sys.modules)), "exit:", code)
"""


def test_a_cached_run_starts_no_engine_and_imports_no_solver(solved, tmp_path, monkeypatch):
    import liquifab.result_cache as rc

    spec, result = solved
    monkeypatch.setattr(rc, "code_fingerprint", lambda: "test")
    ResultCache(tmp_path / "cache").put(solve_key(spec, COARSE), result, spec)
    project = tmp_path / "brick.toml"
    project.write_text('[brick]\nsize = 80.0\nvolume = 60000.0\n[[brick.rings]]\nface = "all"\nr_in = 20.0\n'
                       'r_out = 25.0\n[solver]\nedge_length_mm = 8.0\ntolerance = 0.01\n')
    env = {**os.environ, "LIQUIFAB_CACHE": str(tmp_path / "cache"), "LIQUIFAB_SCHEDULER": "local",
           "PYTHONPATH": str(ROOT), "COLUMNS": "400"}
    done = subprocess.run([sys.executable, "-c", _CACHED_RUN, str(project), str(tmp_path / "out"),
                           ",".join(NOT_FOR_A_CACHED_RUN)], env=env, capture_output=True, text=True, timeout=120)
    assert "1 from the cache" in done.stdout and "0 to compute" in done.stdout, done.stdout + done.stderr
    assert done.stdout.rstrip().splitlines()[-1] == "loaded:  exit: 0", done.stdout + done.stderr
    written = json.loads((tmp_path / "out" / "solution.json").read_text())
    assert written["area_mm2"] == result.area and written["seconds"] == round(result.seconds, 3)


def test_settings_and_errors(monkeypatch):
    from liquifab.compute import ComputeError
    from liquifab.project import ProjectError, loads_project

    base = '[brick]\nsize = 80.0\nvolume = 60000.0\n[[brick.rings]]\nface = "all"\nr_in = 20.0\nr_out = 25.0\n'
    project = loads_project(base + '[compute]\nscheduler = "tcp://10.0.0.1:8786"\nworkers = 3\ncache = "/shared/c"\n')
    assert project.compute == ComputeSettings(scheduler="tcp://10.0.0.1:8786", workers=3, cache="/shared/c")
    assert project == loads_project(base)  # where it runs is not what it is
    for bad, field in (('scheduler = "cluster"', "compute.scheduler"), ("workers = 0", "compute.workers"),
                       ("threads = 2", "compute.threads")):
        with pytest.raises(ProjectError, match=field.replace(".", r"\.")):
            loads_project(base + f"[compute]\n{bad}\n")
    monkeypatch.setenv("LIQUIFAB_SCHEDULER", "serial")
    assert resolve_settings(project.compute).scheduler == "serial"
    assert resolve_settings(project.compute, "tcp://h:1").scheduler == "tcp://h:1"
    with pytest.raises(ComputeError, match="--scheduler: must be"):
        resolve_settings(None, "h:1")
    monkeypatch.setattr("liquifab.compute.CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(ComputeError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:"):
        run_tasks([Task("k0", "x", str, ()), Task("k1", "y", str, ())],
                  ComputeSettings(scheduler=f"tcp://127.0.0.1:{_free_port()}"), console=None)


class Cluster:
    """``dask scheduler`` and two ``dask worker`` subprocesses (each in its own process group, to kill whole)."""

    def __init__(self, tmp: Path):
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
        common = dict(cwd=tmp, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        self.scheduler = subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(self.port),
                                           "--no-dashboard"], **common)
        self.workers = {name: subprocess.Popen([str(DASK), "worker", self.address, "--nthreads", "1", "--name", name,
                                                "--no-dashboard", "--death-timeout", "60"], **common)
                        for name in ("w0", "w1")}
        from distributed import Client

        deadline = time.monotonic() + CLUSTER_START_TIMEOUT_S
        while True:
            try:
                self.client = Client(self.address, timeout=5, set_as_default=False)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        self.client.wait_for_workers(2, timeout=CLUSTER_START_TIMEOUT_S)

    def kill_when_busy(self, prefix: str) -> threading.Thread:
        """A thread that waits until a worker runs a task whose key starts with ``prefix``, then kills it."""
        self.killed: list[str] = []

        def watch() -> None:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                names = {a: w["name"] for a, w in self.client.scheduler_info()["workers"].items()}
                busy = [a for a, keys in self.client.processing().items() if any(str(k).startswith(prefix) for k in keys)]
                if busy:
                    time.sleep(0.5)  # well inside the task (each takes seconds)
                    name = names[busy[0]]
                    os.killpg(self.workers[name].pid, signal.SIGKILL)
                    self.killed.append(name)
                    return
                time.sleep(0.05)

        thread = threading.Thread(target=watch, daemon=True)
        thread.start()
        return thread

    def close(self) -> None:
        self.client.close()
        for process in (*self.workers.values(), self.scheduler):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=30)


@pytest.fixture
def cluster(tmp_path):
    started = Cluster(tmp_path)
    yield started
    started.close()


def test_cluster_gives_the_local_files_and_survives_a_killed_worker(cluster, tmp_path, monkeypatch):
    from liquifab.cli import run_build
    from liquifab.report.sweep import run_sweep, write_sweep

    project = tmp_path / "habitat.toml"
    project.write_text(HABITAT)
    monkeypatch.setenv("LIQUIFAB_CACHE", str(tmp_path / "cache-serial"))
    assert run_build(project, tmp_path / "serial", ["solve"], False, "serial") == 0
    monkeypatch.setenv("LIQUIFAB_CACHE", str(tmp_path / "cache-cluster"))  # the cluster computes everything anew
    assert run_build(project, tmp_path / "cluster", ["solve"], False, cluster.address) == 0
    _assert_same_folders(tmp_path / "serial", tmp_path / "cluster")
    assert len(list((tmp_path / "cache-cluster").rglob("result.json"))) == 3  # one entry per distinct brick
    summary = json.loads((tmp_path / "cluster" / "summary.json").read_text())
    assert summary["stages"][0]["summary"]["distinct_solves"] == 3

    # an 8-point volume sweep; one worker is killed (with its nanny) while it solves a point
    spec, volumes = _brick(60000.0), [45000.0 + 5000.0 * k for k in range(8)]
    monkeypatch.setenv("LIQUIFAB_CACHE", str(tmp_path / "cache-serial"))
    serial = run_sweep(spec, COARSE, "volume", volumes, marks=False, compute=ComputeSettings(scheduler="serial"))
    monkeypatch.setenv("LIQUIFAB_CACHE", str(tmp_path / "cache-cluster"))
    watcher = cluster.kill_when_busy("liquifab-solve-")
    remote = run_sweep(spec, COARSE, "volume", volumes, marks=False, compute=ComputeSettings(scheduler=cluster.address))
    watcher.join(timeout=5)
    assert cluster.killed, "no worker was seen busy with a sweep point"
    assert cluster.workers[cluster.killed[0]].poll() is not None
    assert all(row["converged"] for row in serial.rows) and len(remote.rows) == 8
    write_sweep(tmp_path / "sweep-serial", serial)
    write_sweep(tmp_path / "sweep-cluster", remote)
    _assert_same_folders(tmp_path / "sweep-serial", tmp_path / "sweep-cluster")

    # a task raising a user error comes back as that error, not a Dask traceback
    from liquifab.report.sweep import parse_range

    (failure,) = run_tasks([Task("liquifab-test-bad-range", "a range", parse_range, ("1:2", "--volume"))],
                           ComputeSettings(scheduler=cluster.address))
    assert failure == TaskFailure("a range", "LiquifabError", "--volume: expected START:STOP:N, got '1:2'")


HARDWARE_TEST_ENV = "LIQUIFAB_TEST_CLUSTER_HARDWARE"
"""Set to 1 to run the hardware comparison below. It is not in the default run yet: two builds of three fixator
variants take 5–16 min on 2 cores (the suite's budget has 4 min left), and it fails today on the fixator package's
own output, not on the compute layer — both fixed since: the DXF drawings' CLASS order depended on the process's
string-hash seed (``fixators.drawings._register_classes``), and the pictures clustered float64 vertices whose last
bits differ between a solve in a worker and in the command (``fixators.pictures._mesh`` rounds to float32, as the STL
holds them). Measured after the fixes: 318 s, every file the same except wall-clock times. It stays opt-in: two builds
of three fixator variants are five minutes of the suite's 30."""


@pytest.mark.slow
@pytest.mark.skipif(os.environ.get(HARDWARE_TEST_ENV) != "1", reason=f"opt-in ({HARDWARE_TEST_ENV}=1): five minutes of "
                    "CPU (see HARDWARE_TEST_ENV)")
def test_cluster_builds_the_fixator_variants_as_the_serial_run_does(cluster, tmp_path, monkeypatch):
    """The 3-type habitat with its hardware: three solves, then three fixator variants as tasks (built and written on
    the workers, their files and the pickled fixators sent back), byte for byte the serial run's files — fixators,
    drawings, placements and collision checks, habitat BOM and 3dm."""
    from liquifab.cli import run_build

    project = tmp_path / "habitat.toml"
    project.write_text(HARDWARE)
    stages = ["solve", "plan", "fixator"]
    monkeypatch.setenv("LIQUIFAB_CACHE", str(tmp_path / "cache-serial"))
    assert run_build(project, tmp_path / "serial", stages, False, "serial") == 0
    monkeypatch.setenv("LIQUIFAB_CACHE", str(tmp_path / "cache-cluster"))
    assert run_build(project, tmp_path / "cluster", stages, False, cluster.address) == 0
    _assert_same_folders(tmp_path / "serial", tmp_path / "cluster")
    variants = sorted(p.name for p in (tmp_path / "cluster" / "fixators").iterdir() if p.is_dir())
    assert len(variants) == 3 and all((tmp_path / "cluster" / "fixators" / v / "fixator.step").is_file() for v in variants)
    assert len(list((tmp_path / "cluster" / "steps").rglob("placement.json"))) == 3
    fixator = next(s for s in json.loads((tmp_path / "cluster" / "summary.json").read_text())["stages"]
                   if s["name"] == "fixator")
    assert fixator["ok"], fixator["message"]


def test_second_build_is_served_from_the_cache_and_ctrl_c_leaves_the_folder(tmp_path, monkeypatch, capsys):
    from liquifab.cli import run_build

    project = tmp_path / "habitat.toml"
    project.write_text(HABITAT)
    env = {**os.environ, "LIQUIFAB_CACHE": str(tmp_path / "cache"), "LIQUIFAB_SCHEDULER": "local"}
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("kept")
    # the interrupted runs solve on a finer mesh: the coarse habitat's three solves can all end within the 1.5 s
    # below (they did on CI once the refusals and the client's wake-up got faster), and then nothing is interrupted
    slow = tmp_path / "habitat-fine.toml"
    slow.write_text(HABITAT.replace("edge_length_mm = 8.0", f"edge_length_mm = {INTERRUPTED_EDGE_MM}"))
    command = [sys.executable, "-m", "liquifab", "solve", str(slow), "-o", str(out)]
    # Ctrl-C as a terminal sends it (to the whole process group: the workers too), once while the local cluster
    # starts and once while it solves: exit 130, one line, no traceback from a worker, the folder exactly as it was
    for wait in (0.3, 1.5):
        process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                   start_new_session=True)
        lines = []
        for line in process.stdout:
            lines.append(line)
            if "to compute (local)" in line:
                break
        time.sleep(wait)
        os.killpg(process.pid, signal.SIGINT)
        output = "".join(lines) + process.communicate(timeout=60)[0]
        # 130, or the process ended by SIGINT itself (Python does that for a KeyboardInterrupt raised while it
        # exits; a shell reports both as 130)
        assert process.returncode in (130, -signal.SIGINT), output
        assert "Traceback" not in output and "KeyboardInterrupt" not in output, output
        assert output.rstrip().splitlines()[-1] == "interrupted; nothing written", output
        assert sorted(p.name for p in out.iterdir()) == ["old.txt"]
        assert not [p for p in tmp_path.iterdir() if ".partial" in p.name]
    # a full run on the local cluster, then the same again from the cache (in this process: the tree's code
    # fingerprint, part of the key, cannot change between the two runs while other work edits the solver). A fresh
    # cache: solves that finished before the Ctrl-C are (rightly) cached, how many depends on the machine's speed
    monkeypatch.setenv("LIQUIFAB_CACHE", str(tmp_path / "cache-full"))
    monkeypatch.setenv("LIQUIFAB_SCHEDULER", "local")
    capsys.readouterr()
    assert run_build(project, out, ["solve"], False) == 0
    assert "3 to compute (local)" in capsys.readouterr().out
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert run_build(project, out, ["solve"], False) == 0  # how fast: ``python -m bench compute``, table (c)
    assert "3 from the cache" in capsys.readouterr().out
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before  # byte-identical, seconds too


SLEEPING_TASKS = """
import sys
from liquifab.compute import SPAWN, ComputeSettings, Task, run_tasks
from tests._sleeper import announce_and_sleep
print("started", flush=True)
try:
    run_tasks([Task(f"sleep-{k}", f"sleep {k}", announce_and_sleep, (60.0,)) for k in range(2)],
              ComputeSettings(scheduler="local", workers=2), start_method=SPAWN)
except KeyboardInterrupt:
    print("interrupted", flush=True)
    sys.exit(130)
print("finished", flush=True)
"""


@pytest.mark.parametrize("wait_s", [0.0, 1.0])
def test_ctrl_c_stops_a_spawned_cluster_while_its_tasks_run(wait_s):
    """Spawned workers (the fixator stage's) ignore SIGINT; a Ctrl-C to the whole process group while their tasks run
    is the client's alone: it cancels the tasks (60 s of sleep each) and exits 130 with one line, and no worker prints
    a traceback. (A Ctrl-C while a spawned cluster starts is ignored, see ``liquifab.compute._quiet_start``.)"""
    from tests._sleeper import RUNNING

    process = subprocess.Popen([sys.executable, "-c", SLEEPING_TASKS], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines = [process.stdout.readline()]
    while lines[-1] and RUNNING not in lines[-1]:
        lines.append(process.stdout.readline())
    time.sleep(wait_s)
    os.killpg(process.pid, signal.SIGINT)
    output = "".join(lines) + process.communicate(timeout=50)[0]  # well before the tasks' 60 s: they were cancelled
    assert RUNNING in output, output
    assert process.returncode == 130, output
    assert output.strip().splitlines()[-1] == "interrupted", output
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output


def test_a_fixator_that_cannot_be_built_fails_the_stage_with_its_error(tmp_path, monkeypatch):
    """The fixator task's FixatorError comes back as the stage's failure message (exit 1), not a traceback."""
    import fixators.build
    from fixators import FixatorError
    from liquifab.cli import run_build

    def refuses(*args, **kwargs):
        raise FixatorError("ring_px0: the wall around the insert is 0.4 mm (at least 1.2 mm)")

    monkeypatch.setattr(fixators.build, "build_fixator", refuses)
    project = tmp_path / "brick.toml"
    project.write_text('[brick]\nsize = 80.0\nvolume = 60000.0\n[[brick.rings]]\nface = "all"\nr_in = 20.0\n'
                       'r_out = 25.0\n[solver]\nedge_length_mm = 8.0\ntolerance = 0.01\n')
    assert run_build(project, tmp_path / "out", ["solve", "plan", "fixator"], False, "serial") == 1
    stage = next(s for s in json.loads((tmp_path / "out" / "summary.json").read_text())["stages"] if s["name"] == "fixator")
    assert stage["ok"] is False
    assert stage["message"] == "fixator cannot be built: ring_px0: the wall around the insert is 0.4 mm (at least 1.2 mm)"
    assert (tmp_path / "out" / "solution.json").is_file()  # the solve stays written

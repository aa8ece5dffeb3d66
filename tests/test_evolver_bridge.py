"""Surface Evolver bridge: the same Problems solved by Surface Evolver, checked against closed forms.

References (``/work/shared/reference/benchmarks.md``, γ = 1; the values live in ``solver.testing``): catenoid
h = 1 between unit rings, area 5.991797; liquid bridge R = 1, L = 2, V = 1.2 πR²L, free area 13.931751, Δp
1.168541. Measured with the
default schedule (24 segments per ring at level 0, each refinement halves the edges), evolver 2.70:

=================  =====  ==================  ==================  =======================
problem            level  area rel. error     Δp rel. error       extrapolated area error
=================  =====  ==================  ==================  =======================
catenoid h = 1     3      3.7e-5                                  1.8e-8
bridge             3      5.0e-5              2.1e-4              1.3e-7
half bridge        2      2.0e-4 (×2)         8.6e-4              2.6e-6
=================  =====  ==================  ==================  =======================
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest

from solver import evolver
from solver.evolver import EvolverFailed, EvolverNotFound, available, run_evolver, write_datafile
from solver.geometry import area as np_area
from solver.geometry import volume as np_volume
from solver.result import CLOSURE, OUTER
from solver.testing import BRIDGE_AREA, BRIDGE_DP, CATENOID_H1_AREA, rel
from tests._problems import catenoid_film, half_bridge, liquid_bridge

needs_evolver = pytest.mark.skipif(not available(), reason="Surface Evolver ('evolver') not on PATH")


def ring_vertices(V: np.ndarray, z: float) -> np.ndarray:
    return np.flatnonzero(np.abs(V[:, 2] - z) < 1e-12)


# --------------------------------------------------------------------------- datafile (no evolver needed)

def test_datafile_maps_circles_planes_closures_and_body():
    p = liquid_bridge(n_theta=12, n_z=3)
    buf = io.StringIO()
    write_datafile(p, buf)
    text = buf.getvalue()
    sections = text.split("\nvertices\n")[1]
    vertices, rest = sections.split("\nedges\n")
    edges, rest = rest.split("\nfaces\n")
    faces, bodies = rest.split("\nbodies\n")
    # both rings as exact parametric boundaries
    assert text.count("parameters 1") == 2
    # pinned vertices given by their angle on the boundary, fixed; fan centres fixed
    assert sum("boundary" in line and line.rstrip().endswith("fixed") for line in vertices.splitlines()) == 24
    assert sum(line.rstrip().endswith("fixed") for line in vertices.splitlines()) == 26
    # every rim edge of both rings runs along its circle (12 per ring), fixed
    circle_edges = [line for line in edges.splitlines() if " boundary " in line]
    assert len(circle_edges) == 24 and all(line.endswith("fixed") for line in circle_edges)
    assert sum(" boundary 1" in line for line in circle_edges) == 12
    # closure fans: tension 0, fixed; free facets default tension
    face_lines = faces.strip().splitlines()
    closure = [line for line in face_lines if line.endswith(f"flabel {CLOSURE}")]
    assert len(closure) == 24 and all("tension 0" in line and " fixed" in line for line in closure)
    assert not any("tension" in line for line in face_lines if line.endswith(f"flabel {OUTER}"))
    # one body of all facets, with the target volume
    body = bodies.replace("\\\n", " ").split()
    assert body[0] == "1" and body[-2] == "volume" and math.isclose(float(body[-1]), p.volume, rel_tol=1e-15)
    assert sorted(map(int, body[1:-2])) == list(range(1, len(p.faces) + 1))


def test_datafile_sliding_cap_is_constraint_bound_and_not_fixed(tmp_path):
    p = half_bridge(n_theta=12, n_z=2)
    write_datafile(p, tmp_path / "half.fe")
    text = (tmp_path / "half.fe").read_text()
    assert "constraint 1" in text and "formula: 0.0 * x + 0.0 * y + 1.0 * z = 0.0" in text
    faces = text.split("\nfaces\n")[1].split("\nbodies\n")[0].strip().splitlines()
    cap = [line for line in faces if " constraint 1" in line]
    assert len(cap) == 12
    assert all("tension 0" in line and " fixed" not in line and line.endswith(f"flabel {CLOSURE}") for line in cap)
    top_fan = [line for line in faces if line.endswith(f"flabel {CLOSURE}") and " constraint" not in line]
    assert len(top_fan) == 12 and all(" fixed" in line for line in top_fan)
    vertices = text.split("\nvertices\n")[1].split("\nedges\n")[0].splitlines()
    sliding = [line for line in vertices if "constraint 1" in line]
    assert len(sliding) == 13 and not any("fixed" in line for line in sliding)


def test_datafile_cap_with_fixed_planeless_centre_still_slides():
    p = half_bridge(n_theta=12, n_z=2, fixed_cap_centre=True)
    assert p.vertex_plane[-2] == -1 and p.fixed[-2]
    text = io.StringIO()
    write_datafile(p, text)
    faces = text.getvalue().split("\nfaces\n")[1].split("\nbodies\n")[0].strip().splitlines()
    cap = [line for line in faces if " constraint 1" in line]
    assert len(cap) == 12 and not any(" fixed" in line for line in cap)
    vertices = text.getvalue().split("\nvertices\n")[1].split("\nedges\n")[0].splitlines()
    centre = vertices[len(p.vertices) - 2]
    assert centre.endswith("constraint 1 fixed")
    assert sum("constraint 1" in line and "fixed" not in line for line in vertices) == 12


def test_missing_binary_raises(monkeypatch):
    monkeypatch.setenv("LIQUIFAB_EVOLVER", "/nonexistent/evolver")
    assert not available()
    with pytest.raises(EvolverNotFound):
        run_evolver(catenoid_film(n_theta=6, n_z=1))
    assert issubclass(EvolverNotFound, RuntimeError)


# ------------------------------------------------------------------------------------------ with evolver

@pytest.mark.evolver
@needs_evolver
def test_round_trip_zero_iterations_reproduces_mesh_and_area():
    p = liquid_bridge(n_theta=16, n_z=4)
    rng = np.random.default_rng(7)
    V = p.vertices.copy()
    free = ~p.fixed
    V[free] += rng.normal(scale=0.05, size=(free.sum(), 3))
    p = p.with_vertices(V)
    res = run_evolver(p, refine_levels=0, iterations_per_level=0, use_hessian=False)
    assert res.vertices.shape == p.vertices.shape and res.faces.shape == p.faces.shape
    np.testing.assert_allclose(res.vertices, p.vertices, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res.faces, p.faces)  # same facets, same orientation
    np.testing.assert_array_equal(res.face_labels, p.face_labels)
    expected = np_area(p.vertices, p.faces, p.tension)
    assert rel(res.area, expected) < 1e-12
    assert rel(res.energy, expected) < 1e-12  # Evolver's own energy: tension-0 facets carry none
    assert rel(res.volume, np_volume(p.vertices, p.faces)) < 1e-12
    assert res.levels[0]["steps"] == 0


@pytest.mark.evolver
@needs_evolver
def test_catenoid_h1_area_and_rings_stay_circles():
    p = catenoid_film(h=1.0, n_theta=24, n_z=6)
    res = run_evolver(p, refine_levels=4, area_tolerance=5e-5)
    assert res.converged, res.reason
    # refinement stopped by the area estimate, not by the level budget
    assert len(res.levels) == 4
    err = rel(res.area, CATENOID_H1_AREA)
    print(f"catenoid level {len(res.levels) - 1}: area {res.area:.7f}, rel err {err:.2e}, "
          f"extrapolated {res.area_extrapolated:.7f}, {res.seconds:.2f} s")
    assert err < 2e-4
    assert err < 2 * 5e-5  # the stopping estimate is honest to within a factor of 2
    assert rel(res.area_extrapolated, CATENOID_H1_AREA) < 1e-5
    areas = [lv["area"] for lv in res.levels]
    assert all(b > a for a, b in zip(areas, areas[1:], strict=False))  # inscribed meshes converge from below
    assert res.pressure is None and res.volume is None
    for z in (-0.5, 0.5):  # every vertex refinement put on a ring is on the circle, not on a chord
        ring = ring_vertices(res.vertices, z)
        assert len(ring) == 24 * 2 ** (len(res.levels) - 1)
        np.testing.assert_allclose(np.hypot(*res.vertices[ring, :2].T), 1.0, atol=1e-12)
    assert res.seconds > 0 and res.levels[-1]["clock"] <= res.seconds


@pytest.mark.evolver
@needs_evolver
def test_liquid_bridge_area_pressure_volume():
    p = liquid_bridge(radius=1.0, length=2.0, rel_volume=1.2, n_theta=24, n_z=8)
    res = run_evolver(p, refine_levels=3)
    assert res.converged, res.reason
    a_err, p_err = rel(res.area, BRIDGE_AREA), rel(res.pressure, BRIDGE_DP)
    print(f"bridge level 3: area {res.area:.7f} ({a_err:.2e}), dp {res.pressure:.7f} ({p_err:.2e}), "
          f"extrapolated {res.area_extrapolated:.7f}, {res.seconds:.2f} s")
    assert a_err < 2e-4
    assert p_err < 1e-3
    assert rel(res.area_extrapolated, BRIDGE_AREA) < 1e-5
    assert rel(res.volume, p.volume) < 1e-9
    assert math.isclose(res.mean_curvature, res.pressure / 2)
    # the fans are still closures, every rim vertex is on its ring, free area = energy
    assert (res.face_labels == CLOSURE).sum() == 48 * 4 ** 3
    for z in (-1.0, 1.0):
        rim = np.intersect1d(ring_vertices(res.vertices, z), np.unique(res.faces[res.face_labels == OUTER]))
        assert len(rim) == 24 * 8
        np.testing.assert_allclose(np.hypot(*res.vertices[rim, :2].T), 1.0, atol=1e-12)
    assert rel(res.area, res.energy) < 1e-10


@pytest.mark.evolver
@needs_evolver
def test_half_bridge_sliding_on_symmetry_plane():
    """Half of the bridge: the contact line slides on z = 0 (90°) and the moving cap still closes the body."""
    p = half_bridge(radius=1.0, length=2.0, rel_volume=1.2, n_theta=24, n_z=4)
    res = run_evolver(p, refine_levels=2)
    assert res.converged, res.reason
    a_err, p_err = rel(2 * res.area, BRIDGE_AREA), rel(res.pressure, BRIDGE_DP)
    print(f"half bridge level 2: 2*area {2 * res.area:.7f} ({a_err:.2e}), dp {res.pressure:.7f} ({p_err:.2e}), "
          f"{res.seconds:.2f} s")
    assert a_err < 3e-4
    assert p_err < 1.5e-3
    assert rel(2 * res.area_extrapolated, BRIDGE_AREA) < 2e-5
    assert rel(res.volume, p.volume) < 1e-9
    cap = np.unique(res.faces[res.face_labels == CLOSURE])
    base = cap[np.abs(res.vertices[cap, 2]) < 0.5]
    np.testing.assert_allclose(res.vertices[base, 2], 0.0, atol=1e-12)  # cap stays on the plane
    rim = np.intersect1d(base, np.unique(res.faces[res.face_labels == OUTER]))
    r = np.hypot(*res.vertices[rim, :2].T)
    # the contact line moved out from the start radius 1 to the bridge's neck-free mid radius 1.142786
    assert abs(r.mean() - 1.142786) < 2e-3 and r.max() - r.min() < 1e-3


@pytest.mark.evolver
@needs_evolver
def test_catenoid_beyond_limit_is_not_converged():
    """No catenoid exists for h/R > 1.3254868: the film keeps shrinking and the run must say so."""
    res = run_evolver(catenoid_film(h=1.4, n_theta=24, n_z=6), refine_levels=1)
    assert not res.converged
    assert "energy change" in res.reason


@pytest.mark.evolver
@needs_evolver
def test_timeout_raises():
    with pytest.raises(EvolverFailed):
        run_evolver(liquid_bridge(), refine_levels=4, timeout_s=0.05)


def test_module_imports_only_numpy_stdlib_and_solver():
    import ast
    import inspect
    tree = ast.parse(inspect.getsource(evolver))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            roots.add(node.module.split(".")[0])
    assert roots <= {"__future__", "io", "math", "os", "shutil", "signal", "subprocess", "sys", "tempfile", "time",
                     "ctypes", "dataclasses", "pathlib", "numpy", "solver"}


LONG_SCHEDULE = dict(refine_levels=4, iterations_per_level=200)
"""An Evolver run of minutes (a 0.05 mm catenoid, four refinements): still running when its parent is killed."""
EVOLVER_STARTED_S = 60.0
"""How long to wait for the parent to have started Evolver (imports and the datafile take ~1 s; a loaded machine)."""

ORPHAN_PARENT = """
import sys
sys.path.insert(0, {root!r})
from solver import shapes
from solver.evolver import run_evolver
run_evolver(shapes.catenoid(radius=1.0, height=1.0, edge=0.05), refine_levels={refine_levels},
            iterations_per_level={iterations_per_level})
"""


def _children_named(parent: int, name: str) -> list[int]:
    """Process ids whose parent is ``parent`` and whose command name is ``name``, read from /proc (no procps)."""
    from pathlib import Path

    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:  # the process ended while we looked
            continue
        comm, rest = text[text.index("(") + 1:text.rindex(")")], text[text.rindex(")") + 2:].split()
        if comm == name and int(rest[1]) == parent:
            found.append(int(stat.parent.name))
    return found


@needs_evolver
@pytest.mark.evolver
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux (/proc, PR_SET_PDEATHSIG)")
def test_evolver_dies_with_the_process_that_started_it():
    """A SIGKILLed caller (a killed test run, no ``finally`` runs) takes its Evolver with it (``PR_SET_PDEATHSIG``):
    before, the orphan kept a core busy for its whole schedule."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    root = str(Path(__file__).resolve().parent.parent)
    parent = subprocess.Popen([sys.executable, "-c", ORPHAN_PARENT.format(root=root, **LONG_SCHEDULE)])
    deadline, children = time.monotonic() + EVOLVER_STARTED_S, []
    try:
        while not children and time.monotonic() < deadline:
            time.sleep(0.2)
            children = _children_named(parent.pid, "evolver")
        assert children, "the parent never started evolver"
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()

    def running(pid: int) -> bool:
        try:
            state = Path(f"/proc/{pid}/status").read_text().split("State:")[1].split()[0]
        except (FileNotFoundError, IndexError):
            return False
        return state != "Z"

    deadline = time.monotonic() + 10.0
    while any(running(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = [pid for pid in children if running(pid)]
    for pid in alive:
        os.kill(pid, signal.SIGKILL)
    assert not alive, f"evolver {alive} outlived its killed parent"

"""Surface Evolver bridge: the same :class:`~solver.problem.Problem`, solved by an independent program.

`Surface Evolver <https://kenbrakke.com/evolver/evolver.html>`_ (K. Brakke) is an optional dependency
(Debian/Ubuntu: ``apt install evolver-nox``). This module writes a ``.fe`` datafile for a Problem, runs
``evolver`` in batch mode with a refine/relax schedule and reads the final surface back::

    >>> from solver.evolver import available, run_evolver        # doctest: +SKIP
    >>> from tests._problems import liquid_bridge                 # doctest: +SKIP
    >>> res = run_evolver(liquid_bridge(), refine_levels=3)       # doctest: +SKIP
    >>> res.area, res.pressure, res.converged, res.seconds        # doctest: +SKIP
    (13.93244..., 1.16878..., True, 8.1)

(reference 13.931751 and 1.168541: errors 5e-5 and 2e-4 at 27648 facets; ``res.area_extrapolated``
13.9317499).

Datafile mapping (``write_datafile``)
-------------------------------------
* circle ``c`` → ``boundary c+1 parameters 1`` with ``x1/x2/x3`` = ``center + r (cos p1 e1 + sin p1 e2)``,
  the exact parametric circle in the circle's own frame;
* vertex pinned on a circle → ``<vertex_angle> boundary c+1 fixed`` (Evolver computes its coordinates);
* edge along a circle (as defined by :func:`solver.topology.edge_circles`) → ``boundary c+1 fixed``: refinement puts the
  new vertex *on* the circle (Evolver extrapolates the parameter from the chord midpoint, which handles
  the 2π wrap-around), and fixed, so pinned contact lines never become polygons;
* plane ``k`` → ``constraint k+1`` with ``formula: n·x = n·p``; sliding vertices, and edges/facets whose
  vertices all lie on that plane, carry it (a straight edge or flat facet between points of a plane lies
  in it, so refined vertices stay exact);
* OUTER/INNER facets: tension 1; WETTED/CLOSURE facets: ``tension 0`` and ``fixed`` with their vertices and
  edges fixed — except a tension-0 facet that lies on one sliding plane k with a vertex of plane k free to
  move (a closure cap on a plane whose rim moves; a fixed centre without a plane of its own counts if it
  lies on k): that facet is ``tension 0`` on constraint k, *not* fixed, its plane-less vertices get the
  constraint too, so its vertices follow the contact line while the cap still closes the volume (a flat
  cap contributes ``(n·p)·(signed area)/3`` to the volume whatever its interior triangulation);
* every facet keeps the Problem's orientation and gets an extra attribute ``flabel`` (the face label),
  which Evolver copies to the facets it creates on refinement;
* ``problem.volume`` not None → ``bodies: 1 <all facets, positive> volume V``; the body's ``pressure`` is the
  volume Lagrange multiplier Δp (Evolver's sign convention equals ours: positive for a bulging drop).

Limitation: a vertex that is fixed by a fixed (non-sliding) tension-0 facet is fixed even if the Problem
lets it slide on a plane; a Problem that relies on that combination is not reproduced.

Schedule (``run_evolver``): at each level ``iterations_per_level`` gradient steps ``g`` around vertex
averaging ``V`` and equiangulation ``u``, then ``hessian_seek`` steps until the relative energy change is
below ``energy_tolerance`` (and, optionally, the pressure change below ``pressure_tolerance``; ``g 10`` blocks
if ``use_hessian=False``), then two ``g`` steps whose change must be below it too (a stalled Newton step
changes nothing), all of it ``cycles`` times, then ``r``. By default ``hessian_normal off``: the Newton steps
look for the unrestricted discrete minimum, which is ill-posed on tangential modes (indefinite Hessian: the
pressure of a brick shell never settles, ~0.3 % noise per step). For pressures use ``hessian_normal=True``:
Evolver's normal-only Newton solves the normal-restricted discrete problem (a different discretisation with
the same continuum limit, converging quadratically; no trailing ``g`` steps then), with ``cycles=2`` so the
tangential mesh state is relaxed too (see ``run_evolver``). The run stops early when the
estimated discretisation error of the area, ``|A_k - A_(k-1)| / 3 / A_k`` (O(h²) convergence, h halved
per level), is below ``area_tolerance``. Units are the Problem's (mm for bricks).
"""

from __future__ import annotations

import io
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from solver.gravity import energy as body_energy
from solver.problem import MeshError, Problem
from solver.result import CLOSURE, INNER, OUTER, WETTED
from solver.richardson import DIVISOR, extrapolate_pair, pair_error
from solver.topology import edge_circles, edge_faces

__all__ = ["EvolverNotFound", "EvolverFailed", "EvolverResult", "available", "write_datafile", "run_evolver",
           "evolver_executable"]

FREE_LABELS = (OUTER, INNER)
"""Labels of the tension-1 facets (the free area Evolver minimises)."""
ZERO_TENSION_LABELS = (WETTED, CLOSURE)
"""Labels of the tension-0 facets (fixed, or caps sliding on a plane)."""
ON_PLANE_RTOL = 1e-9
"""A tension-0 facet lies on a plane when its corners are within this × the mesh size of it (the builders
put them there exactly; this allows for round-off)."""
BODY_FACETS_PER_LINE = 20
"""Facet numbers per line of the datafile's ``bodies`` section (continued with ``\\``)."""


class EvolverNotFound(RuntimeError):
    """The ``evolver`` executable is not on PATH (nor given by ``$LIQUIFAB_EVOLVER``)."""


class EvolverFailed(RuntimeError):
    """Evolver crashed, timed out, or printed no parseable result. ``log`` holds the output tail."""

    def __init__(self, message: str, log: str = ""):
        super().__init__(message + ("\n--- evolver output (tail) ---\n" + log if log else ""))
        self.log = log


@dataclass(frozen=True)
class EvolverResult:
    """The final surface from Surface Evolver and how it got there.

    ``area`` is the total free-surface area (sum over tension-1 facets = Evolver's total energy),
    ``pressure`` the volume Lagrange multiplier Δp (None without a volume constraint; H = Δp / 2 with γ = 1),
    ``levels`` one dict per refinement level (``level, facets, vertices, area, volume, pressure,
    energy_change`` and ``pressure_change`` (last Newton/g step), ``gradient_step_change`` (over two trailing
    ``g`` steps; 0 with ``hessian_normal``), ``cycle_pressure_change`` (over the last relaxation cycle, None
    with one cycle), ``steps, clock, newton, indefinite_hessians``), ``seconds`` the wall time of the evolver
    process (start-up, datafile parsing and output included), ``clock`` Evolver's own elapsed-time counter at
    the end.
    """

    area: float
    volume: float | None
    pressure: float | None
    vertices: np.ndarray
    faces: np.ndarray
    face_labels: np.ndarray
    seconds: float
    levels: tuple[dict, ...]
    converged: bool
    reason: str
    log: str
    energy: float = math.nan
    clock: float = math.nan
    area_extrapolated: float | None = None
    datafile: str | None = field(default=None, repr=False)

    @property
    def mean_curvature(self) -> float | None:
        """H = Δp / 2 (γ = 1)."""
        return None if self.pressure is None else self.pressure / 2.0


def evolver_executable() -> str | None:
    """Path of the evolver binary: ``$LIQUIFAB_EVOLVER`` if set, else ``evolver`` on PATH (None if absent)."""
    env = os.environ.get("LIQUIFAB_EVOLVER")
    if env:
        return shutil.which(env) or (env if os.access(env, os.X_OK) else None)
    return shutil.which("evolver")


def available() -> bool:
    """True when Surface Evolver can be run."""
    return evolver_executable() is not None


# ----------------------------------------------------------------------------------------------- datafile

def _num(x: float) -> str:
    return repr(float(x))


def _sliding_facets(problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """Tension-0 facets that are caps on a sliding plane, and the plane of each (-1 for the others).

    A tension-0 facet slides on plane k when its vertices carry no plane but k, all three lie on plane k
    (a fixed cap centre with no plane of its own counts), and one of them with plane k is free to move.
    """
    F = np.asarray(problem.faces, int)
    V = np.asarray(problem.vertices, float)
    vp = np.asarray(problem.vertex_plane, int)[F]
    k = vp.max(axis=1)
    one = (k >= 0) & ((vp == k[:, None]) | (vp < 0)).all(axis=1)
    zero = np.isin(problem.face_labels, ZERO_TENSION_LABELS)
    moving = ((vp == k[:, None]) & ~np.asarray(problem.fixed, bool)[F]).any(axis=1)
    cand = zero & one & moving
    on = np.zeros(len(F), bool)
    scale = max(1.0, float(np.abs(V).max())) if len(V) else 1.0
    for f in np.flatnonzero(cand):
        plane = problem.planes[k[f]]
        n = np.asarray(plane.normal, float)
        n = n / np.linalg.norm(n)
        on[f] = bool(np.all(np.abs((V[F[f]] - np.asarray(plane.point, float)) @ n) <= ON_PLANE_RTOL * scale))
    sliding = cand & on
    return sliding, np.where(sliding, k, -1)


def _datafile_layout(problem: Problem):
    """Per-vertex, per-edge and per-facet attributes of the datafile (kept apart so tests can inspect it)."""
    F = np.asarray(problem.faces, int)
    labels = np.asarray(problem.face_labels, int)
    zero = np.isin(labels, ZERO_TENSION_LABELS)
    sliding, sliding_plane = _sliding_facets(problem)
    fixed_facet = zero & ~sliding

    vfixed = np.asarray(problem.fixed, bool).copy()
    vfixed[F[fixed_facet].ravel()] = True
    vcircle = np.asarray(problem.vertex_circle, int)
    vfixed[vcircle >= 0] = True

    E, FE, count = edge_faces(F)
    ecircle = edge_circles(E, FE, count, labels, vcircle)
    efixed = np.zeros(len(E), bool)
    for k in range(3):
        efixed[FE[fixed_facet, k]] = True
    efixed |= ecircle >= 0
    efixed |= (count == 1) & vfixed[E].all(axis=1)
    vplane = np.asarray(problem.vertex_plane, int).copy()
    for f in np.flatnonzero(sliding):  # a cap's plane-less (fixed) vertices lie on its plane: constrain them too
        vplane[F[f][vplane[F[f]] < 0]] = sliding_plane[f]
    eplane = np.where((vplane[E[:, 0]] >= 0) & (vplane[E[:, 0]] == vplane[E[:, 1]]) & (ecircle < 0), vplane[E[:, 0]], -1)
    fplane = np.where((vplane[F[:, 0]] >= 0) & (vplane[F[:, 0]] == vplane[F[:, 1]]) & (vplane[F[:, 0]] == vplane[F[:, 2]]),
                      vplane[F[:, 0]], -1)
    return dict(E=E, FE=FE, vfixed=vfixed, vcircle=vcircle, vplane=vplane, ecircle=ecircle, efixed=efixed,
                eplane=eplane, fplane=fplane, fixed_facet=fixed_facet, sliding=sliding)


def _datafile_text(problem: Problem) -> str:
    problem.check()
    L = _datafile_layout(problem)
    F = np.asarray(problem.faces, int)
    labels = np.asarray(problem.face_labels, int)
    V = np.asarray(problem.vertices, float)
    out = io.StringIO()
    w = out.write
    w(f"// LiquiFab CAD: Surface Evolver datafile for problem {problem.name!r}\n")
    w(f"// {len(V)} vertices, {len(F)} facets, {len(problem.circles)} circles, {len(problem.planes)} planes, "
      f"volume {problem.volume!r}\n")
    w("define facet attribute flabel integer\n")
    density = _gravity_density(problem)  # body force (solver.gravity): Evolver's gravity acts along -z
    if density is not None:
        w("gravity_constant 1\n")
    for ci, c in enumerate(problem.circles):
        w(f"boundary {ci + 1} parameters 1  // circle {ci}: centre + r (cos p1 e1 + sin p1 e2)\n")
        for axis in range(3):
            w(f"x{axis + 1}: {_num(c.center[axis])} + {_num(c.radius)} * ({_num(c.e1[axis])} * cos(p1) + "
              f"{_num(c.e2[axis])} * sin(p1))\n")
        w("\n")
    for pi_, p in enumerate(problem.planes):
        nrm = np.asarray(p.normal, float)
        nrm = nrm / np.linalg.norm(nrm)
        rhs = float(nrm @ np.asarray(p.point, float))
        w(f"constraint {pi_ + 1}  // plane {pi_}\n")
        w(f"formula: {_num(nrm[0])} * x + {_num(nrm[1])} * y + {_num(nrm[2])} * z = {_num(rhs)}\n\n")

    w("vertices\n")
    for i in range(len(V)):
        c = L["vcircle"][i]
        if c >= 0:
            w(f"{i + 1} {_num(problem.vertex_angle[i])} boundary {c + 1} fixed\n")
            continue
        line = f"{i + 1} {_num(V[i, 0])} {_num(V[i, 1])} {_num(V[i, 2])}"
        if L["vplane"][i] >= 0:
            line += f" constraint {L['vplane'][i] + 1}"
        if L["vfixed"][i]:
            line += " fixed"
        w(line + "\n")

    w("\nedges\n")
    for j, (a, b) in enumerate(L["E"].tolist()):
        line = f"{j + 1} {a + 1} {b + 1}"
        if L["ecircle"][j] >= 0:
            line += f" boundary {L['ecircle'][j] + 1}"
        elif L["eplane"][j] >= 0:
            line += f" constraint {L['eplane'][j] + 1}"
        if L["efixed"][j]:
            line += " fixed"
        w(line + "\n")

    w("\nfaces\n")
    E = L["E"]
    for f in range(len(F)):
        parts = []
        for k in range(3):  # corner k -> edge (F[f,k], F[f,k+1]) is opposite corner k+2
            a, b = F[f, k], F[f, (k + 1) % 3]
            j = L["FE"][f, (k + 2) % 3]
            if {a, b} != set(E[j].tolist()):
                raise MeshError(f"face {f}: corner {k} does not match its edge {j} in the edge table")
            parts.append(str(j + 1) if E[j, 0] == a else str(-(j + 1)))
        line = f"{f + 1} {' '.join(parts)}"
        if labels[f] in ZERO_TENSION_LABELS:
            line += " tension 0"
        if L["fplane"][f] >= 0:
            line += f" constraint {L['fplane'][f] + 1}"
        if L["fixed_facet"][f]:
            line += " fixed"
        w(line + f" flabel {int(labels[f])}\n")

    if problem.volume is not None:
        w("\nbodies\n1")
        for f in range(len(F)):
            w(f" {f + 1}")
            if (f + 1) % BODY_FACETS_PER_LINE == 0 and f + 1 < len(F):
                w(" \\\n ")
        w(f" volume {_num(problem.volume)}" + (f" density {_num(density)}" if density is not None else "") + "\n")
    return out.getvalue()


def _gravity_density(problem: Problem) -> float | None:
    """The body ``density`` that, with ``gravity_constant 1``, gives Evolver the energy ``k ∫ h dV`` of
    ``problem.gravity`` (None without gravity). Evolver's gravity acts along -z only: ``direction`` must be ±z."""
    g = problem.gravity
    if g is None or g.k == 0:
        return None
    if problem.volume is None:
        raise MeshError("gravity: Surface Evolver needs a body (a volume) to carry the density")
    if abs(abs(g.direction[2]) - 1.0) > 1e-12:
        raise MeshError(f"gravity.direction: Surface Evolver's gravity acts along ±z only, got {g.direction}")
    return g.k if g.direction[2] < 0 else -g.k


def write_datafile(problem: Problem, path_or_stream) -> None:
    """Write the Surface Evolver ``.fe`` datafile of ``problem`` (see the module docstring for the mapping)."""
    text = _datafile_text(problem)
    if hasattr(path_or_stream, "write"):
        path_or_stream.write(text)
    else:
        Path(path_or_stream).write_text(text)


# ------------------------------------------------------------------------------------------------ script

_MARK = "@@LQF"
"""Prefix of every line the schedule prints for :func:`_parse` (Evolver's own output is passed over)."""
COARSE_BLOCK_STEPS = 50
"""Conjugate-gradient ``g`` steps between two tidy passes (``t`` / ``V`` / ``u``) of ``coarse_iterations``:
often enough to keep the box-shaped coarse start from growing needles, rarely enough to stay cheap."""
GRADIENT_BLOCK_STEPS = 10
"""``g`` steps that stand in for one Newton step when ``use_hessian`` is False."""
TRAILING_GRADIENT_STEPS = 2
"""``g`` steps after the Newton loop whose energy change must also be below the tolerance: a stalled Newton
step changes nothing, two gradient steps still move a mesh that is not at its minimum."""
NOT_MEASURED = "1e30"
"""The change a level starts from (Evolver's script language has no infinity): larger than any tolerance."""
SCRIPT_VARIABLES = ("lqf_done", "lqf_prev", "lqf_ok", "lqf_cycle_ok", "lqf_level", "lqf_steps", "lqf_change",
                    "lqf_old", "lqf_gold", "lqf_gchange", "lqf_pold", "lqf_pchange", "lqf_pcycle", "lqf_cpchange",
                    "lqf_cycle", "lqf_newton")
"""The schedule's state variables, declared before the procedures that use them (in this order)."""
_SCRIPT_INITIAL = {"lqf_ok": "1", "lqf_cycle_ok": "1", "lqf_cpchange": "-1"}


@dataclass(frozen=True)
class _Schedule:
    """What :func:`_script` writes, and the Evolver expressions for the body's pressure and volume."""

    refine_levels: int
    iterations_per_level: int
    use_hessian: bool
    energy_tolerance: float
    max_hessian_steps: int
    area_tolerance: float | None
    has_body: bool
    average: bool
    equiangulate: bool
    coarse_iterations: int
    tiny_edge: float | None
    hessian_normal: bool
    cycles: int
    pressure_tolerance: float | None

    @property
    def press(self) -> str:
        return "body[1].pressure" if self.has_body else "0"

    @property
    def vol(self) -> str:
        return "body[1].volume" if self.has_body else "0"

    @property
    def tidy(self) -> str:
        """Commands between gradient blocks. Tiny-edge deletion comes before averaging: equiangulation plus
        averaging can collapse triangles into needles (edges ~1e-3 of the mean on a brick shell) that block
        the Newton steps."""
        return ("t lqf_tiny; " if self.tiny_edge else "") + ("V; " if self.average else "") + \
            ("u; " if self.equiangulate else "")


def _script_header(s: _Schedule) -> list[str]:
    """Settings and variable declarations."""
    ptol = float(s.pressure_tolerance) if (s.pressure_tolerance is not None and s.has_body) else -1.0
    return [
        "quiet on",
        # off: full 3D Newton towards the unrestricted discrete minimum (indefinite on tangential modes);
        # on: the normal-restricted discrete problem (positive definite). See run_evolver's hessian_normal.
        f"hessian_normal {'on' if s.hessian_normal else 'off'}",
        f"lqf_tol := {s.energy_tolerance!r}",
        f"lqf_ptol := {ptol!r}",
        f"lqf_atol := {(s.area_tolerance if s.area_tolerance is not None else -1.0)!r}",
        *(f"{name} := {_SCRIPT_INITIAL.get(name, '0')}" for name in SCRIPT_VARIABLES),
        f"lqf_tiny := {(s.tiny_edge or 0.0)!r}",
    ]


def _relax_cycle(s: _Schedule) -> list[str]:
    """One relaxation cycle of a level: gradient steps around the tidy pass, then the Newton loop and its checks."""
    press = s.press
    g_half = max(s.iterations_per_level // 2, 0)
    g_rest = max(s.iterations_per_level - g_half, 0)
    # a step is converged when its energy change is below lqf_tol and (with a pressure tolerance) its
    # pressure change below lqf_ptol, both relative
    pending = ("(lqf_change > lqf_tol * abs(total_energy) or "
               f"(lqf_ptol > 0 and lqf_pchange > lqf_ptol * abs({press})))")
    cycle = [
        "  lqf_steps := 0;",
        f"  if {s.iterations_per_level} > 0 then {{ g {g_half}; {s.tidy} g {g_rest}; }};",
        f"  lqf_old := total_energy + {NOT_MEASURED};",
        f"  lqf_change := {NOT_MEASURED};",
        f"  lqf_pchange := {NOT_MEASURED};",
        f"  lqf_newton := {1 if s.use_hessian else 0};",
    ]
    if not (s.use_hessian or s.iterations_per_level > 0):
        return cycle + ["  lqf_change := 0;", "  lqf_gchange := 0;", "  lqf_pchange := 0;", "  lqf_cycle_ok := 1;"]
    cycle += [
        f"  while lqf_steps < {s.max_hessian_steps} and {pending} do {{",
        "    lqf_old := total_energy;",
        f"    lqf_pold := {press};",
        f"    if lqf_newton then hessian_seek else g {GRADIENT_BLOCK_STEPS};",
        "    lqf_change := abs(lqf_old - total_energy);",
        f"    lqf_pchange := abs(lqf_pold - {press});",
        "    lqf_steps += 1;",
        "  };",
        "  lqf_cycle_ok := 1;",
    ]
    if s.hessian_normal:
        # no trailing g steps: they move vertices tangentially, which the normal-restricted problem
        # leaves alone by design (on the brick at level 2 they lower the area by ~1e-8 relative and
        # shift the pressure by ~3e-5 relative)
        return cycle + ["  lqf_gchange := 0;", f"  if {pending} then lqf_cycle_ok := 0;"]
    # two g steps must change the energy by less than lqf_tol too: a stalled Newton step changes nothing
    return cycle + [
        "  lqf_gold := total_energy;",
        f"  g {TRAILING_GRADIENT_STEPS};",
        "  lqf_gchange := abs(lqf_gold - total_energy);",
        f"  if {pending} or lqf_gchange > lqf_tol * abs(total_energy) then lqf_cycle_ok := 0;",
    ]


def _script_procedures(s: _Schedule) -> list[str]:
    """``lqf_relax`` (``cycles`` relaxation cycles; the last decides ``lqf_ok``) and ``lqf_report`` (one LEVEL line)."""
    press = s.press
    cycle = _relax_cycle(s) + [
        f"  if lqf_cycle > 1 then lqf_cpchange := abs({press} - lqf_pcycle);",
        f"  lqf_pcycle := {press};",
    ]
    return [
        "lqf_relax := {",
        "  lqf_cpchange := -1;",
        f"  for ( lqf_cycle := 1 ; lqf_cycle <= {max(int(s.cycles), 1)} ; lqf_cycle += 1 ) {{",
        *cycle,
        "  };",
        "  if lqf_cycle_ok == 0 then lqf_ok := 0;",  # the last cycle of each level counts
        "}",
        "lqf_report := {",
        f'  printf "{_MARK} LEVEL %d %d %d %.17g %.17g %.17g %.17g %d %.6g %.17g %d %.17g %.17g\\n", lqf_level, '
        f"facet_count, vertex_count, total_energy, {s.vol}, {press}, lqf_change, lqf_steps, clock, lqf_gchange, "
        "lqf_newton, lqf_pchange, lqf_cpchange;",
        "}",
    ]


def _script_levels(s: _Schedule) -> list[str]:
    """The coarse conjugate-gradient start (``coarse_iterations``), then relax / report / refine per level."""
    lines = []
    if s.coarse_iterations > 0:
        # a start far from equilibrium (a box-shaped brick shell): conjugate-gradient steps in blocks
        # with averaging / equiangulation between them, before any Newton step sees the coarse mesh
        blocks = -(-s.coarse_iterations // COARSE_BLOCK_STEPS)
        lines += ["conj_grad on",
                  f"for ( lqf_ii := 1 ; lqf_ii <= {blocks} ; lqf_ii += 1 ) {{ g {COARSE_BLOCK_STEPS}; {s.tidy}}}"]
    for level in range(s.refine_levels + 1):
        body = [f"lqf_level := {level};", "lqf_relax;", "lqf_report;"]
        if level > 0:
            # the same estimate as solver.richardson.pair_error, in Evolver's command language
            body += [f"if lqf_atol > 0 then {{ if abs(total_energy - lqf_prev) / {DIVISOR:g} < lqf_atol * "
                     "abs(total_energy) then lqf_done := 1; };"]
        body += ["lqf_prev := total_energy;"]
        if level < s.refine_levels:
            body += ["if lqf_done == 0 then { r; lqf_tiny := lqf_tiny / 2; };"]
        lines.append("if lqf_done == 0 then { " + " ".join(body) + " }")
    return lines


def _script_readback(s: _Schedule) -> list[str]:
    """Print the FINAL line, every vertex and facet (with its label), END, and quit."""
    return [
        f'printf "{_MARK} FINAL %.17g %.17g %.17g %d %d %.6g\\n", total_energy, {s.vol}, {s.press}, lqf_ok, lqf_done, '
        "clock",
        f'foreach vertex vv do printf "{_MARK} V %d %.17g %.17g %.17g\\n", vv.id, vv.x, vv.y, vv.z',
        f'foreach facet ff do printf "{_MARK} F %d %d %d %d\\n", ff.vertex[1].id, ff.vertex[2].id, ff.vertex[3].id, '
        "ff.flabel",
        f'printf "{_MARK} END\\n"',
        "quit",
    ]


def _script(*, refine_levels: int, iterations_per_level: int, use_hessian: bool, energy_tolerance: float,
            max_hessian_steps: int, area_tolerance: float | None, has_body: bool, average: bool,
            equiangulate: bool, coarse_iterations: int = 0, tiny_edge: float | None = None,
            hessian_normal: bool = False, cycles: int = 1, pressure_tolerance: float | None = None) -> str:
    """The Evolver command file of the schedule that :func:`run_evolver` documents::

        >>> text = _script(refine_levels=1, iterations_per_level=20, use_hessian=True, energy_tolerance=1e-10,
        ...                max_hessian_steps=30, area_tolerance=None, has_body=True, average=True, equiangulate=True)
        >>> text.splitlines()[:2], "hessian_seek" in text, text.rstrip().endswith("quit")
        (['quiet on', 'hessian_normal off'], True, True)
    """
    s = _Schedule(refine_levels=refine_levels, iterations_per_level=iterations_per_level, use_hessian=use_hessian,
                  energy_tolerance=energy_tolerance, max_hessian_steps=max_hessian_steps, area_tolerance=area_tolerance,
                  has_body=has_body, average=average, equiangulate=equiangulate, coarse_iterations=coarse_iterations,
                  tiny_edge=tiny_edge, hessian_normal=hessian_normal, cycles=cycles, pressure_tolerance=pressure_tolerance)
    lines = _script_header(s) + _script_procedures(s) + _script_levels(s) + _script_readback(s)
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------ runner

LOG_TAIL_LINES = 60
"""Lines of Evolver's output kept in ``EvolverResult.log`` and in :class:`EvolverFailed` messages."""
READBACK_RTOL = 1e-8
"""The free area summed over the read-back facets must equal Evolver's total energy to this (relative): the
mesh was printed with 17 digits, so a larger difference means the output was misread (or tensions differ)."""
VOLUME_RTOL = 1e-6
"""A relaxed run must meet the body's target volume to this (relative; Evolver's own volume constraint
converges much further, so a miss means the run failed)."""


def _tail(text: str, n: int = LOG_TAIL_LINES) -> str:
    """The last ``n`` lines of Evolver's output, without the schedule's own ``@@LQF`` lines."""
    return "\n".join(line for line in text.splitlines()[-n:] if not line.startswith(_MARK))


def _parse(stdout: str):
    levels, verts, faces, final = [], {}, [], None
    indefinite = 0  # "Hessian not positive definite" warnings since the previous level report
    for line in stdout.splitlines():
        if not line.startswith(_MARK):
            if "Hessian not positive definite" in line:
                indefinite += 1
            continue
        tok = [t.replace("(NaN)", "nan") for t in line.split()]  # Evolver prints a NaN as (NaN)
        kind = tok[1]
        if kind == "LEVEL":
            levels.append(dict(level=int(tok[2]), facets=int(tok[3]), vertices=int(tok[4]), area=float(tok[5]),
                               volume=float(tok[6]), pressure=float(tok[7]), energy_change=float(tok[8]),
                               steps=int(tok[9]), clock=float(tok[10]), gradient_step_change=float(tok[11]),
                               newton=bool(int(tok[12])), pressure_change=float(tok[13]),
                               cycle_pressure_change=float(tok[14]) if float(tok[14]) >= 0 else None,
                               indefinite_hessians=indefinite))
            indefinite = 0
        elif kind == "FINAL":
            final = dict(energy=float(tok[2]), volume=float(tok[3]), pressure=float(tok[4]), ok=int(tok[5]),
                         done=int(tok[6]), clock=float(tok[7]))
        elif kind == "V":
            verts[int(tok[2])] = (float(tok[3]), float(tok[4]), float(tok[5]))
        elif kind == "F":
            faces.append((int(tok[2]), int(tok[3]), int(tok[4]), int(tok[5])))
    complete = stdout.rstrip().endswith(f"{_MARK} END") or f"{_MARK} END" in stdout
    return levels, verts, faces, final, complete


def run_evolver(problem: Problem, *, refine_levels: int = 2, iterations_per_level: int = 20, use_hessian: bool = True,
                timeout_s: float = 600, workdir: str | os.PathLike | None = None, energy_tolerance: float = 1e-10,
                max_hessian_steps: int = 30, area_tolerance: float | None = None, average: bool = True,
                equiangulate: bool = True, processes: int = 1, coarse_iterations: int = 0,
                tiny_edge: float | None = None, hessian_normal: bool = False, cycles: int = 1,
                pressure_tolerance: float | None = None) -> EvolverResult:
    """Solve ``problem`` with Surface Evolver and read the final surface back.

    ``refine_levels`` is the maximal number of ``r`` refinements (each splits every facet in four);
    ``area_tolerance`` (relative, optional) stops refining as soon as the estimated discretisation error
    ``|A_k - A_(k-1)| / 3 / A_k`` falls below it. Per level: ``iterations_per_level`` ``g`` steps (with ``V``
    / ``u`` in the middle when ``average`` / ``equiangulate``), then up to ``max_hessian_steps`` ``hessian_seek``
    steps (``g 10`` blocks if ``use_hessian`` is False) until the energy changes by less than
    ``energy_tolerance`` relative. ``converged`` is True only when every level met that tolerance and, if
    ``area_tolerance`` was given, the area estimate met it too. ``workdir`` keeps the datafile, script and
    log (a temporary directory otherwise). ``coarse_iterations`` conjugate-gradient ``g`` steps (blocks of 50
    with ``V`` / ``u``) run once on the level-0 mesh first: needed when the start is far from equilibrium
    (brick shells start box-shaped; without them ``hessian_seek`` on the coarse mesh stalls ~8 % above the
    minimum area). ``tiny_edge`` (a length at level 0, halved per level) deletes shorter edges (``t``)
    before each averaging.

    ``hessian_normal`` (Evolver's toggle of that name) restricts the Newton steps to moves along the vertex
    normals. Off (the default, kept for compatibility) the Newton steps look for the unrestricted discrete
    minimum, whose Hessian is indefinite on tangential modes (a triangle mesh lowers its area by sliding
    vertices into slivers; on the reference brick Evolver warns "Hessian not positive definite", index ~90,
    at every step): ``hessian_seek`` then creeps downhill, never meets ``energy_tolerance`` and the body
    pressure jumps by ~0.3 % from step to step, so a level's Δp is a random sample. On, each level solves the
    normal-restricted discrete problem (tangential positions set by the ``g`` / ``V`` / ``u`` before it): its
    Hessian is positive definite, ``hessian_seek`` converges in 2-3 steps to energy changes ~1e-16 and
    pressure changes ~1e-10 relative, and the level values converge as O(h²) (Δp differences 1.56e-4,
    4.07e-5, 1.04e-5 on the brick, ratio 3.8-3.9). The trailing ``g`` check is skipped then (``g`` moves
    vertices tangentially and would shift the pressure by ~3e-5). Use it for pressures.

    ``cycles`` repeats the per-level relaxation (``g`` / tidy / ``g``, then Newton) that many times on the
    same mesh; the level values are those of the last cycle and ``levels[k]["cycle_pressure_change"]`` the
    (absolute) pressure change over it, a measure of how much the tangential mesh state moves Δp (2e-4,
    4e-5, 2e-5, 2e-6 relative at levels 0..3 of the brick). ``pressure_tolerance`` (relative, optional, needs a body) makes
    each Newton loop also run until the pressure changes by less than it, and counts towards ``converged``.
    ``levels[k]["pressure_change"]`` is the last step's pressure change, ``levels[k]["indefinite_hessians"]``
    the number of "Hessian not positive definite" warnings since the previous level.

    Raises :class:`EvolverNotFound` without the binary and :class:`EvolverFailed` on a crash, a timeout or
    unparseable output.
    """
    exe = evolver_executable()
    if exe is None:
        raise EvolverNotFound("Surface Evolver ('evolver') is not on PATH; install evolver-nox or set $LIQUIFAB_EVOLVER")
    text = _datafile_text(problem)
    script = _script(refine_levels=refine_levels, iterations_per_level=iterations_per_level, use_hessian=use_hessian,
                     energy_tolerance=energy_tolerance, max_hessian_steps=max_hessian_steps,
                     area_tolerance=area_tolerance, has_body=problem.volume is not None, average=average,
                     equiangulate=equiangulate, coarse_iterations=coarse_iterations, tiny_edge=tiny_edge,
                     hessian_normal=hessian_normal, cycles=cycles, pressure_tolerance=pressure_tolerance)
    stdout, returncode, seconds = _run_process(exe, text, script, workdir=workdir, processes=processes, timeout_s=timeout_s)
    levels, verts, faces, final, complete = _parse(stdout)
    if final is None or not complete:
        raise EvolverFailed(f"evolver exited with code {returncode} without a complete result", _tail(stdout))
    vertices, F, face_labels = _read_mesh(verts, faces)
    area, volume = _measures(vertices, F, face_labels, problem.volume is not None)
    reasons = _failures(levels, final, area=area, volume=volume, target_volume=problem.volume,
                        energy_tolerance=energy_tolerance, pressure_tolerance=pressure_tolerance,
                        area_tolerance=area_tolerance, relaxed=iterations_per_level > 0 or use_hessian,
                        body_energy=body_energy(vertices, F, problem.gravity))  # Evolver's energy includes gravity
    extrap = extrapolate_pair(levels[-2]["area"], levels[-1]["area"]) if len(levels) >= 2 else None
    converged = not reasons
    return EvolverResult(area=area, volume=volume, pressure=final["pressure"] if problem.volume is not None else None,
                         vertices=vertices, faces=F, face_labels=face_labels, seconds=seconds, levels=tuple(levels),
                         converged=converged, reason="converged" if converged else "; ".join(reasons),
                         log=_tail(stdout), energy=final["energy"], clock=final["clock"], area_extrapolated=extrap,
                         datafile=text)


PR_SET_PDEATHSIG = 1
"""Linux ``prctl`` option: the signal a process gets when its parent dies (``<linux/prctl.h>``)."""


def _die_with_parent() -> None:  # pragma: no cover - runs in the forked child before exec
    """Tie the evolver process to ours: a killed test run or bench (SIGKILL, which no ``finally`` sees) otherwise
    leaves Evolver holding a core for its whole schedule (seen: 20 minutes of a CI run)."""
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def _run_process(exe: str, text: str, script: str, *, workdir: str | os.PathLike | None, processes: int,
                 timeout_s: float) -> tuple[str, int, float]:
    """Run ``exe`` on the datafile ``text`` with the command file ``script`` in ``workdir`` (a temporary directory
    when None; otherwise it keeps ``problem.fe``, ``schedule.cmd`` and ``evolver.log``): ``(stdout and stderr,
    return code, wall seconds)``. Raises :class:`EvolverFailed` on a timeout."""
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="liquifab-evolver-")
        wd = Path(tmp.name)
    else:
        wd = Path(workdir)
        wd.mkdir(parents=True, exist_ok=True)
    try:
        fe, cmd = wd / "problem.fe", wd / "schedule.cmd"
        fe.write_text(text)
        cmd.write_text(script)
        argv = [exe, "-x"] + ([f"-p{int(processes)}"] if processes != 1 else []) + ["-f", str(cmd), str(fe)]
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(argv, cwd=wd, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                  timeout=timeout_s,
                                  preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
        except subprocess.TimeoutExpired as exc:
            out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
            raise EvolverFailed(f"evolver timed out after {timeout_s} s", _tail(out)) from None
        seconds = time.perf_counter() - t0
        stdout = proc.stdout + ("\n" + proc.stderr if proc.stderr else "")
        (wd / "evolver.log").write_text(stdout)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return stdout, proc.returncode, seconds


def _read_mesh(verts: dict, faces: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(V, F, face_labels)`` from the parsed V / F lines (Evolver's vertex ids renumbered from 0)."""
    ids = np.array(sorted(verts), int)
    index = {vid: i for i, vid in enumerate(ids.tolist())}
    vertices = np.array([verts[v] for v in ids.tolist()], float).reshape(-1, 3)
    fa = np.array(faces, int).reshape(-1, 4)
    F = np.vectorize(index.__getitem__, otypes=[int])(fa[:, :3]) if len(fa) else np.zeros((0, 3), int)
    return vertices, F, fa[:, 3].copy()


def _measures(V: np.ndarray, F: np.ndarray, face_labels: np.ndarray, has_volume: bool) -> tuple[float, float | None]:
    """The free (tension-1) area of the read-back mesh, and its enclosed volume (None without a volume target)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    free = np.isin(face_labels, FREE_LABELS)
    area = float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)[free].sum())
    volume = float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0) if has_volume else None
    return area, volume


def _failures(levels: list[dict], final: dict, *, area: float, volume: float | None, target_volume: float | None,
              energy_tolerance: float, pressure_tolerance: float | None, area_tolerance: float | None,
              relaxed: bool, body_energy: float = 0.0) -> list[str]:
    """Why a run is not converged (empty when it is): a level above the energy (or pressure) tolerance, the
    area estimate above ``area_tolerance``, a read-back mesh whose area or volume disagrees with Evolver's."""
    reasons = []
    if not all(math.isfinite(x) for x in (area, final["energy"], final["pressure"])):
        reasons.append(f"not finite: area {area!r}, energy {final['energy']!r}, pressure {final['pressure']!r} (diverged)")
    if not final["ok"]:
        bad = [lv["level"] for lv in levels
               if max(lv["energy_change"], lv["gradient_step_change"]) > energy_tolerance * abs(lv["area"])]
        reasons.append(f"energy change above {energy_tolerance:g} (relative) at level(s) {bad}")
        if pressure_tolerance is not None and target_volume is not None:
            pbad = [lv["level"] for lv in levels
                    if lv["pressure_change"] > pressure_tolerance * abs(lv["pressure"])]
            if pbad:
                reasons.append(f"pressure change above {pressure_tolerance:g} (relative) at level(s) {pbad}")
    if len(levels) >= 2:
        a1, a0 = levels[-1]["area"], levels[-2]["area"]
        if area_tolerance is not None and pair_error(a0, a1) >= area_tolerance * abs(a1):
            reasons.append(f"estimated area error {pair_error(a0, a1) / abs(a1):.2e} >= area_tolerance "
                           f"{area_tolerance:g} after {len(levels) - 1} refinements")
    elif area_tolerance is not None:
        reasons.append("area_tolerance needs at least one refinement to estimate the error")
    if abs(area + body_energy - final["energy"]) > READBACK_RTOL * max(1.0, abs(area)):
        reasons.append(f"read-back free area {area!r} differs from Evolver energy {final['energy']!r}")
    if target_volume is not None and abs(volume - target_volume) > VOLUME_RTOL * abs(target_volume) and relaxed:
        reasons.append(f"volume {volume!r} misses target {target_volume!r}")
    return reasons

"""How precisely the tank must be prepared: a brick's deviation per unit density mismatch, volume error and ring
error, from the linear response of its solved surface (:mod:`solver.sensitivity`), and the answers in
``tolerance.md``.

The report stage calls it with a brick's converged (weightless) solve::

    >>> answers = tolerance_answers(spec, result, settings)              # doctest: +SKIP
    >>> round(answers.mismatch_for(1.0), 3)      # ±kg/m³ for at most 1 mm deviation     # doctest: +SKIP
    >>> write_tolerance_md(out / "tolerance.md", [("brick", answers)])   # doctest: +SKIP

Scaling (geometrically similar bricks, volume ∝ L³, linear response): the deviation from a mismatch grows as
``k L³`` (the Bond number k L² times the size L), the deviation from a volume error ΔV as ``ΔV / L²``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bricks import BrickSpec
from bricks.errors import LiquifabError
from solver import SolveResult, SolverSettings
from solver import sensitivity as sn
from solver.gravity import STANDARD_GRAVITY

DEFAULT_INTERFACIAL_TENSION_MN_M = 20.0
"""mN/m, used when neither ``[solver] interfacial_tension_mN_m`` nor a ``[rig]`` is given: an order of magnitude for
a polyurethane against a water–glycerol bath (the paper does not state it). ``tolerance.md`` says when it was used."""
VOLUME_ERROR_ML = 1.0
"""The paper's volume accuracy (±1 ml, Figure 6)."""
PAPER_DEVIATION_MM = 2.75
"""The paper's largest scan-to-model deviation at 80 mm (Figure 6)."""
DEVIATION_TARGETS_MM = (0.1, 0.5, 1.0, PAPER_DEVIATION_MM)
"""Deviation budgets ``tolerance.md`` answers for."""
RING_ERROR_MM = 0.2
"""A ring placed or sized this far off (the issue's example) for the table of ring errors."""


class ToleranceError(LiquifabError):
    """The sensitivity analysis cannot run on this result (not converged, a fold, an unsupported model)."""


@dataclass(frozen=True)
class ToleranceAnswers:
    """Largest normal deviation (mm) of a brick per unit error, at its size, and what follows from it."""

    size_mm: float
    interfacial_tension_mN_m: float
    tension_assumed: bool
    deviation_per_kg_m3: float
    """mm per kg/m³ of density mismatch (gravity along -z)."""
    deviation_per_ml: float
    """mm per ml of volume error."""
    ring_shift_per_mm: float
    """mm per mm of the worst ring translation (any ring, any axis)."""
    ring_radius_per_mm: float
    """mm per mm of the worst pinning-radius error."""
    converged: bool
    reason: str
    bath_slope_kg_m3_per_c: float | None = None
    """|dρ/dT| of the rig's water–glycerol bath at its mix and temperature (Volk & Kähler), None without a tank rig."""
    tension_source: str = "[solver]"

    def temperature_for(self, deviation_mm: float) -> float | None:
        """±°C of bath temperature that keeps the deviation below ``deviation_mm`` (the bath's expansion only)."""
        return None if not self.bath_slope_kg_m3_per_c else self.mismatch_for(deviation_mm) / self.bath_slope_kg_m3_per_c

    def mismatch_for(self, deviation_mm: float) -> float:
        """±kg/m³ that keeps the deviation below ``deviation_mm`` at this size."""
        return deviation_mm / self.deviation_per_kg_m3

    def largest_size_mm(self, deviation_mm: float, mismatch_kg_m3: float) -> float:
        """The largest similar brick whose deviation stays below ``deviation_mm`` at ``±mismatch_kg_m3`` (L³ law)."""
        return self.size_mm * (deviation_mm / (self.deviation_per_kg_m3 * abs(mismatch_kg_m3))) ** (1 / 3)

    def deviation_for_volume(self, volume_error_ml: float = VOLUME_ERROR_ML) -> float:
        """mm of deviation from a ±``volume_error_ml`` volume error."""
        return self.deviation_per_ml * abs(volume_error_ml)


def _ring_responses(spec: BrickSpec, lin: sn.Linearisation) -> tuple[float, float]:
    """(worst mm/mm of a ring translation, worst mm/mm of a radius error) over the brick's rings."""
    problem = lin.problem
    shift = radius = 0.0
    for ring in spec.ring_geometries():
        circles = [i for i, c in enumerate(problem.circles)
                   if np.allclose(c.center, ring.center, atol=1e-9 * spec.size) and np.any(problem.vertex_circle == i)]
        for axis in np.eye(3):
            motion = sum(sn.circle_motion(lin, i, translation=axis) for i in circles)
            r = sn.boundary_response(lin, motion, f"ring {ring.label} shift")
            _check(r)
            shift = max(shift, r.max_abs)
        for i in circles:
            r = sn.boundary_response(lin, sn.circle_motion(lin, i, dilation=1.0), f"ring {ring.label} radius")
            _check(r)
            radius = max(radius, r.max_abs)
    return shift, radius


def _check(response: sn.Response) -> None:
    if not response.converged:
        raise ToleranceError(f"{response.parameter}: {response.reason}")


def _bath_slope(rig) -> float | None:
    """|dρ/dT| (kg/m³ per °C) of the rig's tank mix at its temperature, None without a tank."""
    if rig is None or not rig.tank.enabled:
        return None
    from firmware_cfg import tank

    t = rig.tank.temperature_c
    w = tank.matching_mass_fraction(rig.polymer.density_kg_m3, t)
    low, high = max(tank.T_MIN_C, t - 0.5), min(tank.T_MAX_C, t + 0.5)
    return abs(tank.solution_density(w, high) - tank.solution_density(w, low)) / (high - low)


def linearise(spec: BrickSpec, result: SolveResult, settings: SolverSettings | None = None) -> sn.Linearisation:
    """The factorised linear response of ``spec``'s converged solve ``result`` (shared by the functions below)."""
    from liquifab.solving import brick_problem

    settings = settings or SolverSettings()
    if not result.converged:
        raise ToleranceError(f"result: the solve did not converge ({result.reason}); no tolerance analysis")
    problem = brick_problem(spec, settings, volume=result.target_volume if result.target_volume else result.volume)
    try:
        return sn.Linearisation(sn.res_problem(problem, result))
    except (ValueError, RuntimeError) as error:  # an unsupported mesh, or a singular (folded) equilibrium
        raise ToleranceError(f"result: {error}") from None


def tolerance_answers(spec: BrickSpec, result: SolveResult, settings: SolverSettings | None = None,
                      rig=None, lin: sn.Linearisation | None = None) -> ToleranceAnswers:
    """The deviations of ``spec``'s solved surface ``result`` (a converged :func:`liquifab.solving.solve_brick`
    result) per unit density mismatch, volume and ring error. The interfacial tension comes from ``[solver]``,
    else from ``rig`` (a :class:`firmware_cfg.config.RigConfig`: its polymer), else
    :data:`DEFAULT_INTERFACIAL_TENSION_MN_M`; a tank ``rig`` also gives the bath's dρ/dT for the answers in °C.
    ``lin`` (from :func:`linearise`) saves the factorisation when the caller has it. Raises :class:`ToleranceError`
    when the result did not converge or the linear response is singular."""
    settings = settings or SolverSettings()
    lin = lin or linearise(spec, result, settings)
    tension, source = settings.interfacial_tension_mN_m, "[solver]"
    if tension is None and rig is not None:
        tension, source = rig.polymer.interfacial_tension_n_m * 1000.0, "[rig] polymer"
    assumed = tension is None
    tension, source = (DEFAULT_INTERFACIAL_TENSION_MN_M, "assumed") if assumed else (tension, source)
    density = sn.density_response(lin, settings.gravity_direction or (0.0, 0.0, -1.0))
    volume = sn.volume_response(lin)
    for r in (density, volume):
        _check(r)
    k_per_kg_m3 = STANDARD_GRAVITY / (tension * 1e-3) * 1e-6  # 1/mm² per kg/m³
    shift, radius = _ring_responses(spec, lin)
    return ToleranceAnswers(size_mm=spec.size, interfacial_tension_mN_m=tension, tension_assumed=assumed,
                            deviation_per_kg_m3=density.max_abs * k_per_kg_m3, deviation_per_ml=volume.max_abs * 1000.0,
                            ring_shift_per_mm=shift, ring_radius_per_mm=radius, converged=True, reason="solved",
                            bath_slope_kg_m3_per_c=_bath_slope(rig), tension_source=source)


def mismatch_field(spec: BrickSpec, result: SolveResult, settings: SolverSettings | None = None,
                   interfacial_tension_mN_m: float | None = None, lin: sn.Linearisation | None = None) -> np.ndarray:
    """(n, 3): column a is the normal deviation (mm, + out of the liquid) of every vertex of ``result`` per kg/m³
    of density mismatch with gravity along ``-e_a`` (the response is linear in the direction: gravity along g gives
    ``-field @ g``), for :func:`liquifab.report.compare.mismatch_explanation`; the tension as in
    :func:`tolerance_answers`."""
    settings = settings or SolverSettings()
    tension = interfacial_tension_mN_m or settings.interfacial_tension_mN_m or DEFAULT_INTERFACIAL_TENSION_MN_M
    lin = lin or linearise(spec, result, settings)
    columns = []
    for axis in np.eye(3):
        response = sn.density_response(lin, tuple(-axis))
        _check(response)
        columns.append(response.normal)
    return np.stack(columns, axis=1) * STANDARD_GRAVITY / (tension * 1e-3) * 1e-6


def write_mismatch_map(path: str | Path, result: SolveResult, field: np.ndarray, mismatch_kg_m3: float = 1.0,
                       direction=(0.0, 0.0, -1.0)) -> Path:
    """The deviation map (PNG) of the outer surface for ``±mismatch_kg_m3`` with gravity along ``direction``, from
    :func:`mismatch_field` (the response is linear in the direction: ``-field @ g``); written atomically::

        write_mismatch_map(out / "mismatch-map.png", result, mismatch_field(spec, result), 0.5)
    """
    import os

    from liquifab.report import render
    from solver.result import OUTER

    g = np.asarray(direction, float)
    if g.shape != (3,) or not np.linalg.norm(g) > 0:
        raise ToleranceError(f"direction: expected a non-zero 3-vector, got {direction!r}")
    deviation = -(np.asarray(field, float) @ (g / np.linalg.norm(g))) * mismatch_kg_m3
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp.png")
    render.deviation_map(result.vertices, result.faces[result.face_labels == OUTER], deviation, tmp,
                         title=f"deviation from the weightless model at {mismatch_kg_m3:g} kg/m³ mismatch (mm, linear)")
    os.replace(tmp, path)
    return path


def render_tolerance_md(entries: Sequence[tuple[str, ToleranceAnswers]]) -> str:
    """The text of ``tolerance.md`` for (brick name, answers) pairs (deterministic: same input, same bytes)."""
    lines = ["# Tolerances", "",
             "First-order deviations of each brick's surface (largest normal distance from the weightless model) "
             "from the linear response of the solved surface (one sensitivity solve per error source, "
             "solver.sensitivity). Valid while the deviation is small against the brick.", ""]
    for name, a in entries:
        note = " (assumed: set `[solver] interfacial_tension_mN_m`)" if a.tension_assumed else f" ({a.tension_source})"
        lines += [f"## {name} ({a.size_mm:g} mm)", "",
                  f"- interfacial tension: {a.interfacial_tension_mN_m:g} mN/m{note}",
                  f"- density mismatch: {a.deviation_per_kg_m3:.4g} mm per kg/m³",
                  f"- volume: {a.deviation_per_ml:.4g} mm per ml; ±{VOLUME_ERROR_ML:g} ml gives "
                  f"{a.deviation_for_volume():.3g} mm",
                  f"- ring position: {a.ring_shift_per_mm:.3g} mm per mm ({RING_ERROR_MM:g} mm off: "
                  f"{a.ring_shift_per_mm * RING_ERROR_MM:.3g} mm)",
                  f"- ring radius: {a.ring_radius_per_mm:.3g} mm per mm ({RING_ERROR_MM:g} mm off: "
                  f"{a.ring_radius_per_mm * RING_ERROR_MM:.3g} mm)", "",
                  "| deviation below | match densities to | bath temperature within | largest brick at ±0.1 kg/m³ |",
                  "|---|---|---|---|"]
        for target in DEVIATION_TARGETS_MM:
            t = a.temperature_for(target)
            lines.append(f"| {target:g} mm | ±{a.mismatch_for(target):.3g} kg/m³ | "
                         f"{'—' if t is None else f'±{t:.2g} °C'} | {a.largest_size_mm(target, 0.1):.0f} mm |")
        if a.bath_slope_kg_m3_per_c:
            lines += ["", f"Bath: {a.bath_slope_kg_m3_per_c:.3g} kg/m³ per °C at the rig's water–glycerol mix (Volk & "
                          "Kähler 2018); the polymer's own thermal expansion is not included."]
        paper = a.mismatch_for(PAPER_DEVIATION_MM)
        lines += ["", f"The paper's {PAPER_DEVIATION_MM:g} mm at 80 mm would take a mismatch of "
                      f"±{paper * (a.size_mm / 80.0) ** 3:.3g} kg/m³ in an 80 mm brick of this shape, if gravity "
                      "alone caused it.", ""]
    return "\n".join(lines)


def write_tolerance_md(path: str | Path, entries: Sequence[tuple[str, ToleranceAnswers]]) -> Path:
    """Write :func:`render_tolerance_md` to ``path`` atomically."""
    from liquifab.output import write_text_atomic

    if not entries or any(not math.isfinite(a.deviation_per_kg_m3) for _, a in entries):
        raise ToleranceError("entries: at least one brick with finite answers")
    return write_text_atomic(path, render_tolerance_md(entries))


def write_tolerance_report(directory: str | Path, bricks: Sequence[tuple[str, BrickSpec, SolveResult]],
                           settings: SolverSettings | None = None, rig=None,
                           map_mismatch_kg_m3: float = 1.0) -> ToleranceReport:
    """The tolerance stage's one call: ``tolerance.md`` for every (name, spec, converged result), and per brick a
    ``mismatch-<name>.png`` deviation map at ``map_mismatch_kg_m3`` and the ``mismatch-<name>.npy`` field (one
    factorisation per brick)::

        report = write_tolerance_report(out, [("brick", spec, result)], project.solver, project.rig)
        report.paths, report.entries[0][1].mismatch_for(1.0)
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    entries, paths = [], []
    for name, spec, result in bricks:
        lin = linearise(spec, result, settings)
        answers = tolerance_answers(spec, result, settings, rig, lin=lin)
        entries.append((name, answers))
        field = mismatch_field(spec, result, settings, answers.interfacial_tension_mN_m, lin=lin)
        paths.append(write_mismatch_map(directory / f"mismatch-{name}.png", result, field, map_mismatch_kg_m3,
                                        (settings.gravity_direction if settings else None) or (0.0, 0.0, -1.0)))
        paths.append(write_mismatch_field(directory / f"mismatch-{name}.npy", field))
    md = write_tolerance_md(directory / "tolerance.md", entries)
    return ToleranceReport(paths=(md, *paths), entries=tuple(entries))


def write_mismatch_field(path: str | Path, field: np.ndarray) -> Path:
    """:func:`mismatch_field` as ``.npy`` (n, 3 float64, mm per kg/m³ with gravity along −x, −y, −z, one row per
    vertex of the brick's ``solution.ply``), atomically: what ``liquifab compare`` fits a scan's sag with."""
    import io

    from liquifab.output import write_bytes_atomic

    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(field, dtype="<f8"), allow_pickle=False)
    return write_bytes_atomic(path, buffer.getvalue())


@dataclass(frozen=True)
class ToleranceReport:
    """What :func:`write_tolerance_report` wrote: ``tolerance.md`` first, then per brick the map (``.png``) and the
    field (``.npy``); and the answers."""

    paths: tuple[Path, ...]
    entries: tuple[tuple[str, ToleranceAnswers], ...]

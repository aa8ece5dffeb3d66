"""``rig.md`` run sheet and :func:`write_outputs` (rig.gcode, firmware.gcode, klipper.cfg, rig.md)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from .config import RigConfig
from .program import BrickProcessInput, DispensePlan, ProcessProgram, StepPlan, plan_program, program_gcode
from .settings import fmt, klipper_fragment, marlin_preamble

OUTPUT_NAMES = ("rig.gcode", "firmware.gcode", "klipper.cfg", "rig.md")


def _row(name: str, value: str, unit: str, source: str) -> str:
    return f"| {name} | {value} | {unit} | {source} |"


_HEAD = ["| quantity | value | unit | where it comes from |", "| --- | ---: | --- | --- |"]


def _dispense_rows(d: DispensePlan, what: str, field: str, source: str) -> list[str]:
    return [
        _row(f"{what} volume", fmt(d.volume_mm3 / 1000.0, 4), "ml", source),
        _row(f"{what} motor steps", str(d.steps), "steps", f"volume / area * steps/mm, rounded ({field})"),
        _row(f"{what} dispensed", fmt(d.dispensed_mm3 / 1000.0, 4), "ml", "steps / steps/mm * area"),
        _row(f"{what} plunger travel", fmt(d.travel_mm, 4), "mm", "steps / steps/mm"),
        _row(f"{what} feed", fmt(d.feed_mm_min, 2), "mm/min", f"{field}.flow_ml_min * 1000 / area"),
        _row(f"{what} time", fmt(d.duration_s, 1), "s", "travel / feed"),
        _row(f"{what} refills", str(d.refills), "count", f"travel beyond the stroke ({field}.stroke_mm)"),
        _row(f"{what} syringe swaps", str(d.syringe_swaps), "count", f"refills disabled ({field}.allow_refill)"),
    ]


def _intro_lines(program: ProcessProgram) -> list[str]:
    """The title, the run summary, the dialect note and the head of the firmware settings table."""
    rig = program.rig
    return [
        f"# Rig run sheet: {rig.name}",
        "",
        f"Preset `{rig.preset}`, environment `{rig.environment}`, inflation medium `{rig.inflation.medium}`, "
        f"polymer {rig.polymer.name}. {len(program.steps)} step(s); estimated machine time "
        f"{fmt(program.duration_s / 60.0, 1)} min (operator steps not counted).",
        "",
        "Start with both syringes full and primed (plunger at position 0). Stream `rig.gcode` with "
        "`liquifab rig send PORT rig.gcode --journal run.journal`; load `firmware.gcode` once per controller.",
        "",
        f"Firmware dialect `{rig.firmware.dialect}` (`rig.firmware.dialect`): " + {
            "liquifab": "the LiquiFab rig firmware (M760 jet, M771 soft limits, M790/M791 recovery).",
            "marlin": "stock Marlin 2.x (EXTRUDERS 2, DISTINCT_E_FACTORS, SPINDLE_FEATURE or LASER_FEATURE for M3/M5); "
                      "operator steps are `@pause` lines the sender handles.",
            "klipper": "Klipper with `klipper.cfg` included in printer.cfg; operator steps are `@pause` lines the "
                       "sender handles.",
        }[rig.firmware.dialect],
        "",
        "## Firmware settings",
        "",
        *_HEAD,
    ]


def _settings_lines(program: ProcessProgram) -> list[str]:
    """The firmware settings rows of both pumps (T0 polymer, T1 inflation) and a blank line."""
    rig = program.rig
    out: list[str] = []
    for p, cfg in ((program.settings.polymer, rig.syringe), (program.settings.inflation, rig.inflation.syringe)):
        f = p.field
        out += [
            _row(f"T{p.tool} {p.label} bore", fmt(p.bore_mm, 3), "mm", f"{f}.bore_mm"),
            _row(f"T{p.tool} {p.label} plunger area", fmt(p.area_mm2, 4), "mm²", "pi / 4 * bore²"),
            _row(
                f"T{p.tool} {p.label} steps/mm",
                fmt(p.steps_per_mm, 4),
                "steps/mm",
                f"{cfg.steps_per_rev} steps/rev * {cfg.microsteps} microsteps / {fmt(cfg.lead_mm, 3)} mm lead",
            ),
            _row(f"T{p.tool} {p.label} steps/ml", fmt(p.steps_per_ml, 4), "steps/ml", "steps/mm * 1000 / area"),
            _row(f"T{p.tool} {p.label} capacity", fmt(p.capacity_mm3 / 1000.0, 4), "ml", f"area * {f}.stroke_mm"),
            _row(f"T{p.tool} {p.label} soft limits", f"0 .. {fmt(p.stroke_mm, 3)}", "mm", f"{f}.stroke_mm (M771)"),
            _row(
                f"T{p.tool} {p.label} feed limit",
                fmt(p.max_feed_mm_min, 2),
                "mm/min",
                f"min({f}.max_feed_mm_min, 60 * {f}.max_step_rate_hz / steps/mm = "
                f"{fmt(p.step_rate_feed_mm_min, 2)}) (M203, in mm/s)",
            ),
        ]
    out.append("")
    return out


def _tank_lines(program: ProcessProgram) -> list[str]:
    """The tank preparation section (Earth only: none when the program has no tank mix)."""
    if program.tank is None:
        return []
    m = program.tank
    return [
        "## Tank preparation (Earth)",
        "",
        "Water-glycerol mixture matching the polymer density (Plateau's method), from the density model of "
        "Volk & Kähler, \"Density model for aqueous glycerol solutions\", Exp. Fluids 59:75 (2018).",
        "",
        *_HEAD,
        _row("polymer density", fmt(m.target_density_kg_m3, 2), "kg/m³", "rig.polymer.density_kg_m3"),
        _row("tank temperature", fmt(m.temperature_c, 2), "°C", "rig.tank.temperature_c"),
        _row("glycerol mass fraction", fmt(m.mass_fraction, 5), "-", "solve rho_s(w, T) = polymer density"),
        _row("mixture density", fmt(m.mixture_density_kg_m3, 2), "kg/m³", "Volk & Kähler rho_s(w, T)"),
        _row("tank volume", fmt(m.volume_l, 3), "l", "rig.tank.volume_l"),
        _row("glycerol", fmt(m.glycerol_kg, 3), "kg", "w * rho_s * volume"),
        _row("water", fmt(m.water_kg, 3), "kg", "(1 - w) * rho_s * volume"),
        "",
        "Check the density with a hydrometer at the tank temperature before placing the Fixator.",
        "",
    ]


def _step_lines(program: ProcessProgram, s: StepPlan) -> list[str]:
    """The section of one process step: ports, dispensing, puncture, relaxation and cure."""
    b, c = s.source, s.cure
    out = [f"## Step {s.index}: {b.label}", "", *_HEAD]
    if b.inlet_ring:
        out += [_row("inlet ring", b.inlet_ring, "-", "plan: ports.inlet"),
                _row("inflation ring", b.inflation_ring, "-", "plan: ports.inflation"),
                _row("illumination ring", b.illumination_ring, "-", "plan: ports.illumination")]
    out += _dispense_rows(s.polymer, "polymer", "rig.syringe", "solution: polymer volume")
    if s.inflation is not None:
        out += _dispense_rows(
            s.inflation, "inflation", "rig.inflation.syringe", "solution: cavity (inflation) volume"
        )
    else:
        out.append(_row("inflation", "none", "-", "step input: inflate = false"))
    order = ", ".join(label for _, label in s.puncture_order) or "none"
    out += [
        _row("puncture order", order, "-", "opposite faces in turn (+x -x +y -y +z -z), ring index"),
        _row("puncture pulse", str(program.rig.puncture.pulse_ms), "ms", "rig.puncture.pulse_ms"),
        _row("relaxation length scale", fmt(s.relax_length_mm, 2), "mm", "2 * cure distance"),
        _row(
            "visco-capillary time",
            fmt(s.relax_tau_s, 3),
            "s",
            "viscosity * length / interfacial tension (rig.polymer)",
        ),
        _row(
            "relaxation wait",
            fmt(s.relax_s, 2),
            "s",
            "max(rig.process.relax_min_s, rig.process.relax_factor * visco-capillary time)",
        ),
        _row("thickest wall", fmt(c.thickness_max_mm, 3), "mm", "solution: wall thickness max"),
        _row("cure depth", fmt(c.cure_depth_mm, 3), "mm", "rig.uv.cure_margin * thickest wall"),
        _row(
            "UV dose",
            fmt(c.dose_mj_cm2, 3),
            "mJ/cm²",
            "working curve Ec * exp(cure depth / Dp) (rig.polymer.ec_mj_cm2, dp_mm)",
        ),
        _row("cure distance", fmt(c.cure_distance_mm, 3), "mm", "solution: centre to farthest inner surface"),
        _row(
            "irradiance at cure distance",
            fmt(c.irradiance_far_mw_cm2, 4),
            "mW/cm²",
            "rig.uv.irradiance_mw_cm2 * (reference distance / cure distance)² * power_s / 255",
        ),
        _row("UV exposure time", fmt(c.exposure_s, 2), "s", "dose / irradiance"),
        _row("UV stages", str(c.stages), "count", "ceil(exposure / rig.uv.max_stage_s)"),
        _row("UV stage length", fmt(c.stage_s, 2), "s", "exposure / stages"),
        _row("dark pause between stages", fmt(c.cool_pause_s, 2), "s", "rig.uv.cool_pause_s"),
        _row(
            "active cooling",
            "on" if c.cooling else "off",
            "-",
            f"rig.cooling.mode = {program.rig.cooling.mode}, medium {program.rig.inflation.medium}",
        ),
        _row("step machine time", fmt(s.duration_s, 1), "s", "sum of moves and waits"),
        "",
    ]
    return out


def _totals_lines(program: ProcessProgram) -> list[str]:
    """The totals section: dispensed volume per pump and the number of G-code lines sent."""
    totals = program.dispensed_steps()
    return [
        "## Totals",
        "",
        *_HEAD,
        _row(
            "polymer total",
            fmt(program.settings.polymer.volume_for_steps(totals[0]) / 1000.0, 4),
            "ml",
            f"{totals[0]} steps on T0",
        ),
        _row(
            "inflation total",
            fmt(program.settings.inflation.volume_for_steps(totals[1]) / 1000.0, 4),
            "ml",
            f"{totals[1]} steps on T1",
        ),
        _row("G-code lines sent", str(sum(1 for c in program.commands if c.code)), "count", "rig.gcode"),
        "",
    ]


def run_sheet(program: ProcessProgram) -> str:
    """The human-readable run sheet: every number of the program and where it came from."""
    out = _intro_lines(program) + _settings_lines(program) + _tank_lines(program)
    for s in program.steps:
        out += _step_lines(program, s)
    out += _totals_lines(program)
    return "\n".join(out)


def write_outputs(directory: Path, rig: RigConfig, steps: Sequence[BrickProcessInput],
                  program: ProcessProgram | None = None, rig_md_appendix: str = "") -> list[Path]:
    """Write rig.gcode, firmware.gcode, klipper.cfg and rig.md into ``directory``; RigError on bad input.
    ``program`` is ``plan_program(rig, steps)`` when the caller has planned it already (planned here if not);
    ``rig_md_appendix`` (Markdown) ends rig.md (the front door's tolerance answers)."""
    program = program if program is not None else plan_program(rig, steps)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    texts = {
        "rig.gcode": program_gcode(program),
        "firmware.gcode": marlin_preamble(rig, program.settings),
        "klipper.cfg": klipper_fragment(rig, program.settings),
        "rig.md": run_sheet(program) + (f"\n{rig_md_appendix.rstrip()}\n" if rig_md_appendix else ""),
    }
    paths = []
    for name in OUTPUT_NAMES:
        path = directory / name
        write_atomic(path, texts[name].encode("utf-8"))
        paths.append(path)
    return paths


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to a sibling temporary file, fsync it and rename it over ``path`` (all or nothing)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()

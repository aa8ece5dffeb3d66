"""Firmware settings derived from the rig: steps per mm and per ml, feed-rate limits, soft limits.

Each syringe pump is one Marlin extruder (T0 polymer, T1 inflation) whose E axis is plunger travel in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import PumpConfig, RigConfig
from .errors import RigError

# Klipper section names of the two pumps and their valves (tool index -> name).
KLIPPER_STEPPERS = {0: "polymer_syringe", 1: "inflation_syringe"}
KLIPPER_VALVES = {0: "polymer_valve", 1: "inflation_valve"}

# The G-code prints plunger travel with 5 decimals; steps per mm above this would not round-trip to a step.
MAX_STEPS_PER_MM = 50_000.0


def fmt(value: float, decimals: int = 4) -> str:
    """Fixed float formatting for every emitted number (no '-0', byte-identical output)."""
    text = f"{value:.{decimals}f}"
    if text.startswith("-") and float(text) == 0.0:
        text = text[1:]
    return text


@dataclass(frozen=True)
class PumpSettings:
    """Firmware view of one syringe pump."""

    tool: int  # Marlin tool index
    field: str  # config path, e.g. "rig.syringe"
    label: str
    bore_mm: float
    area_mm2: float  # pi/4 bore²
    steps_per_mm: float  # steps_per_rev * microsteps / lead_mm
    steps_per_ml: float  # steps_per_mm * 1000 / area_mm2
    capacity_mm3: float  # area_mm2 * stroke_mm
    stroke_mm: float  # soft limits are [0, stroke_mm]
    max_feed_mm_min: float  # min(mechanical limit, step-rate limit)
    max_feed_mm_s: float
    step_rate_feed_mm_min: float  # 60 * max_step_rate_hz / steps_per_mm
    max_accel_mm_s2: float
    feed_mm_min: float  # program feed = flow / area
    flow_ml_min: float
    allow_refill: bool
    refill_valve_pin: int

    def steps_for_volume(self, volume_mm3: float) -> int:
        """Whole motor steps that dispense ``volume_mm3`` (rounded to the nearest step)."""
        return int(round(volume_mm3 / self.area_mm2 * self.steps_per_mm))

    def volume_for_steps(self, steps: int) -> float:
        """Volume in mm³ dispensed by ``steps`` motor steps."""
        return steps / self.steps_per_mm * self.area_mm2

    def mm_for_steps(self, steps: int) -> float:
        return steps / self.steps_per_mm


def pump_settings(pump: PumpConfig, tool: int, field: str) -> PumpSettings:
    area = math.pi / 4.0 * pump.bore_mm**2
    spmm = pump.steps_per_rev * pump.microsteps / pump.lead_mm
    if spmm > MAX_STEPS_PER_MM:
        raise RigError(
            f"{field}: {spmm:.1f} steps/mm exceeds the supported {MAX_STEPS_PER_MM:.0f} steps/mm "
            f"(steps_per_rev * microsteps / lead_mm)"
        )
    step_feed = 60.0 * pump.max_step_rate_hz / spmm
    max_feed = min(pump.max_feed_mm_min, step_feed)
    feed = pump.flow_ml_min * 1000.0 / area
    if feed > max_feed + 1e-9:
        which = (
            f"{field}.max_feed_mm_min = {pump.max_feed_mm_min:.1f} mm/min"
            if max_feed == pump.max_feed_mm_min
            else f"the step-rate limit {step_feed:.1f} mm/min ({field}.max_step_rate_hz = {pump.max_step_rate_hz:.0f})"
        )
        raise RigError(
            f"{field}.flow_ml_min: {pump.flow_ml_min:.2f} ml/min needs a plunger feed of {feed:.2f} mm/min, "
            f"beyond the firmware limit {which}; the largest flow is {max_feed * area / 1000.0:.2f} ml/min"
        )
    return PumpSettings(
        tool=tool,
        field=field,
        label=pump.label,
        bore_mm=pump.bore_mm,
        area_mm2=area,
        steps_per_mm=spmm,
        steps_per_ml=spmm * 1000.0 / area,
        capacity_mm3=area * pump.stroke_mm,
        stroke_mm=pump.stroke_mm,
        max_feed_mm_min=max_feed,
        max_feed_mm_s=max_feed / 60.0,
        step_rate_feed_mm_min=step_feed,
        max_accel_mm_s2=pump.max_accel_mm_s2,
        feed_mm_min=feed,
        flow_ml_min=pump.flow_ml_min,
        allow_refill=pump.allow_refill,
        refill_valve_pin=pump.refill_valve_pin,
    )


@dataclass(frozen=True)
class FirmwareSettings:
    """Both pumps of a rig as the firmware sees them."""

    polymer: PumpSettings
    inflation: PumpSettings

    @property
    def pumps(self) -> tuple[PumpSettings, PumpSettings]:
        return (self.polymer, self.inflation)


def firmware_settings(rig: RigConfig) -> FirmwareSettings:
    """Derive the firmware settings; RigError names the field when a limit is exceeded."""
    return FirmwareSettings(
        polymer=pump_settings(rig.syringe, 0, "rig.syringe"),
        inflation=pump_settings(rig.inflation.syringe, 1, "rig.inflation.syringe"),
    )


def settings_commands(fw: FirmwareSettings, dialect: str = "liquifab") -> list[tuple[str, str]]:
    """(command, comment) pairs that configure the controller (shared by firmware.gcode and rig.gcode).

    A pair with an empty command is a comment line. ``liquifab``: per-tool M92 / M203 / M201 and the M771 soft
    limits; ``marlin`` (stock, EXTRUDERS 2 + DISTINCT_E_FACTORS): M92 / M203 / M201 per tool, ``M204 R`` (Marlin
    applies the retract acceleration, not M201, to E-only moves), ``M302 P1`` (no hotend: allow cold E moves);
    ``klipper``: the settings live in klipper.cfg, the program only enables the steppers at position 0.
    """
    out: list[tuple[str, str]] = []
    if dialect == "klipper":
        for p in fw.pumps:
            name = KLIPPER_STEPPERS[p.tool]
            out.append((f"MANUAL_STEPPER STEPPER={name} ENABLE=1", f"{p.label}: motor on (settings in klipper.cfg)"))
            out.append((f"MANUAL_STEPPER STEPPER={name} SET_POSITION=0", f"{p.label}: full syringe, plunger at 0"))
        return out
    for p in fw.pumps:
        out.append((f"M92 T{p.tool} E{fmt(p.steps_per_mm)}", f"{p.label}: steps/mm = steps/rev * microsteps / lead"))
        out.append((f"M203 T{p.tool} E{fmt(p.max_feed_mm_s)}", f"{p.label}: max plunger feed mm/s"))
        out.append((f"M201 T{p.tool} E{fmt(p.max_accel_mm_s2, 1)}", f"{p.label}: max plunger accel mm/s^2"))
        if dialect == "liquifab":
            out.append((f"M771 T{p.tool} S0 L{fmt(p.stroke_mm)}", f"{p.label}: soft limits 0..stroke mm"))
        else:
            out.append(("", f"{p.label}: plunger stays within 0..{fmt(p.stroke_mm)} mm (planned; Marlin has no E "
                            "soft limits)"))
    if dialect == "marlin":
        accel = min(p.max_accel_mm_s2 for p in fw.pumps)
        out.append((f"M204 R{fmt(accel, 1)}", "E-only moves use the retract acceleration (the slower pump's limit)"))
        out.append(("M302 P1", "allow cold extrusion: the rig has no hotend"))
    out.append(("M83", "relative E: each G1 E is plunger travel in mm"))
    return out


def marlin_preamble(rig: RigConfig, fw: FirmwareSettings) -> str:
    """``firmware.gcode``: the controller settings once per controller, in the rig's dialect.

    liquifab / marlin need EXTRUDERS 2 and DISTINCT_E_FACTORS; for klipper the file only points to klipper.cfg.
    """
    dialect = rig.firmware.dialect
    lines = [f"; LiquiFab firmware settings for '{rig.name}' (preset {rig.preset}), dialect {dialect}"]
    if dialect == "klipper":
        lines.append("; Klipper keeps every setting in its configuration: include klipper.cfg in printer.cfg.")
    elif dialect == "marlin":
        lines += [
            "; stock Marlin 2.x: EXTRUDERS 2, DISTINCT_E_FACTORS, SPINDLE_FEATURE or LASER_FEATURE (M3/M5 = UV source),",
            "; a free PWM fan output (M106/M107 = cooler). T0 = polymer syringe, T1 = inflation syringe.",
        ]
    else:
        lines += [
            "; Marlin: EXTRUDERS 2, DISTINCT_E_FACTORS; T0 = polymer syringe, T1 = inflation syringe.",
            "; M771 T<n> S<min> L<max> is the LiquiFab rig's plunger soft limit (mm); stock Marlin ignores it.",
        ]
    for p in fw.pumps:
        lines.append(
            f"; T{p.tool} {p.label}: bore {fmt(p.bore_mm, 2)} mm, area {fmt(p.area_mm2)} mm^2, "
            f"{fmt(p.steps_per_mm)} steps/mm, {fmt(p.steps_per_ml)} steps/ml, capacity {fmt(p.capacity_mm3 / 1000.0)} ml, "
            f"feed limit {fmt(p.max_feed_mm_min, 2)} mm/min"
        )
    if dialect != "klipper":
        for command, comment in settings_commands(fw, dialect):
            lines.append(f"{command} ; {comment}" if command else f"; {comment}")
        lines.append("M500 ; store settings in EEPROM")
    return "\n".join(lines) + "\n"


# The G-code macros of klipper.cfg the klipper dialect calls: one jet pulse, one UV exposure (one command each, so
# Klipper schedules the whole pulse / exposure, exact to the MCU clock whatever the host does), and the manual
# UV switches (the sender's UV watchdog sends LIQUIFAB_UV_OFF).
KLIPPER_MACROS = (
    "# LIQUIFAB_JET MEMBRANE=<k> PULSE_MS=<ms>: one jet pulse at membrane k",
    "[gcode_macro LIQUIFAB_JET]",
    "gcode:",
    "  SET_PIN PIN=jet_{params.MEMBRANE|int} VALUE=1",
    "  G4 P{params.PULSE_MS|int}",
    "  SET_PIN PIN=jet_{params.MEMBRANE|int} VALUE=0",
    "",
    "# LIQUIFAB_UV_EXPOSE POWER=<1-255> MS=<ms>: one UV exposure (the program's; Klipper queues the UV-off",
    "# with the dwell, so the exposure lasts MS whatever the host does)",
    "[gcode_macro LIQUIFAB_UV_EXPOSE]",
    "gcode:",
    "  SET_PIN PIN=uv VALUE={params.POWER|default(255)|int}",
    "  G4 P{params.MS|int}",
    "  SET_PIN PIN=uv VALUE=0",
    "",
    "# LIQUIFAB_UV_ON POWER=<1-255> / LIQUIFAB_UV_OFF (by hand; the sender's UV watchdog sends LIQUIFAB_UV_OFF)",
    "[gcode_macro LIQUIFAB_UV_ON]",
    "gcode:",
    "  SET_PIN PIN=uv VALUE={params.POWER|default(255)|int}",
    "",
    "[gcode_macro LIQUIFAB_UV_OFF]",
    "gcode:",
    "  SET_PIN PIN=uv VALUE=0",
    "",
)


def klipper_fragment(rig: RigConfig, fw: FirmwareSettings) -> str:
    """``klipper.cfg``: the pumps (``[manual_stepper]`` with the soft limits), valves, jets, UV source, cooler and
    the ``LIQUIFAB_JET`` / ``LIQUIFAB_UV_EXPOSE`` macros the klipper dialect calls (and ``LIQUIFAB_UV_ON`` /
    ``LIQUIFAB_UV_OFF``: the sender's UV watchdog sends ``LIQUIFAB_UV_OFF``).

    Include it from printer.cfg next to ``[mcu]`` and ``[printer] kinematics: none``. Every output is off at
    shutdown (``shutdown_value: 0``), so an emergency stop (M112) also switches the UV source off.
    """
    lines = [f"# LiquiFab Klipper fragment for '{rig.name}' (preset {rig.preset})", ""]
    for p, cfg in ((fw.polymer, rig.syringe), (fw.inflation, rig.inflation.syringe)):
        name = KLIPPER_STEPPERS[p.tool]
        lines += [
            f"# {p.label}: bore {fmt(p.bore_mm, 2)} mm -> {fmt(p.area_mm2)} mm^2; {fmt(p.steps_per_ml)} steps/ml; "
            f"capacity {fmt(p.capacity_mm3 / 1000.0)} ml",
            f"# soft limits: plunger position 0 .. {fmt(p.stroke_mm)} mm (position_min / position_max: MANUAL_STEPPER "
            "refuses moves outside)",
            f"[manual_stepper {name}]",
            f"step_pin: {cfg.step_pin}",
            f"dir_pin: {cfg.dir_pin}",
            f"enable_pin: {cfg.enable_pin}",
            f"microsteps: {cfg.microsteps}",
            f"full_steps_per_rotation: {cfg.steps_per_rev}",
            f"rotation_distance: {fmt(cfg.lead_mm)}",
            f"velocity: {fmt(p.max_feed_mm_s)}",
            f"accel: {fmt(p.max_accel_mm_s2, 1)}",
            "position_min: 0",
            f"position_max: {fmt(p.stroke_mm)}",
            "",
            f"# {p.label} 3-way valve: 1 = reservoir, 0 = outlet",
            f"[output_pin {KLIPPER_VALVES[p.tool]}]",
            f"pin: {cfg.valve_klipper_pin}",
            "value: 0",
            "shutdown_value: 0",
            "",
        ]
    for k, pin in enumerate(rig.puncture.jet_klipper_pins):
        lines += [f"# jet valve of membrane {k}", f"[output_pin jet_{k}]", f"pin: {pin}", "value: 0",
                  "shutdown_value: 0", ""]
    lines += [
        "# UV source: PWM, SET_PIN VALUE in the 0-255 scale of rig.uv.power_s; off at shutdown (M112, MCU loss)",
        "[output_pin uv]",
        f"pin: {rig.uv.klipper_pin}",
        "pwm: True",
        "cycle_time: 0.010",
        "scale: 255",
        "value: 0",
        "shutdown_value: 0",
        "",
        "# cooler: SET_PIN VALUE in the 0-255 scale of rig.cooling.power_s",
        "[output_pin cooler]",
        f"pin: {rig.cooling.klipper_pin}",
        "pwm: True",
        "cycle_time: 0.010",
        "scale: 255",
        "value: 0",
        "shutdown_value: 0",
        "",
    ]
    return "\n".join(lines + list(KLIPPER_MACROS))

"""Firmware settings derived from the rig: steps per mm and per ml, feed-rate limits, soft limits.

Each syringe pump is one Marlin extruder (T0 polymer, T1 inflation) whose E axis is plunger travel in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import PumpConfig, RigConfig
from .errors import RigError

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


def settings_commands(fw: FirmwareSettings) -> list[tuple[str, str]]:
    """(command, comment) pairs that configure the controller (shared by firmware.gcode and rig.gcode)."""
    out: list[tuple[str, str]] = []
    for p in fw.pumps:
        out.append((f"M92 T{p.tool} E{fmt(p.steps_per_mm)}", f"{p.label}: steps/mm = steps/rev * microsteps / lead"))
        out.append((f"M203 T{p.tool} E{fmt(p.max_feed_mm_s)}", f"{p.label}: max plunger feed mm/s"))
        out.append((f"M201 T{p.tool} E{fmt(p.max_accel_mm_s2, 1)}", f"{p.label}: max plunger accel mm/s^2"))
        out.append((f"M771 T{p.tool} S0 L{fmt(p.stroke_mm)}", f"{p.label}: soft limits 0..stroke mm"))
    out.append(("M83", "relative E: each G1 E is plunger travel in mm"))
    return out


def marlin_preamble(rig: RigConfig, fw: FirmwareSettings) -> str:
    """``firmware.gcode``: Marlin configuration preamble (needs DISTINCT_E_FACTORS, EXTRUDERS 2)."""
    lines = [
        f"; LiquiFab firmware settings for '{rig.name}' (preset {rig.preset})",
        "; Marlin: EXTRUDERS 2, DISTINCT_E_FACTORS; T0 = polymer syringe, T1 = inflation syringe.",
        "; M771 T<n> S<min> L<max> is the LiquiFab rig's plunger soft limit (mm); stock Marlin ignores it.",
    ]
    for p in fw.pumps:
        lines.append(
            f"; T{p.tool} {p.label}: bore {fmt(p.bore_mm, 2)} mm, area {fmt(p.area_mm2)} mm^2, "
            f"{fmt(p.steps_per_mm)} steps/mm, {fmt(p.steps_per_ml)} steps/ml, capacity {fmt(p.capacity_mm3 / 1000.0)} ml, "
            f"feed limit {fmt(p.max_feed_mm_min, 2)} mm/min"
        )
    for command, comment in settings_commands(fw):
        lines.append(f"{command} ; {comment}")
    lines.append("M500 ; store settings in EEPROM")
    return "\n".join(lines) + "\n"


def klipper_fragment(rig: RigConfig, fw: FirmwareSettings) -> str:
    """``klipper.cfg``: one ``[manual_stepper]`` section per syringe pump."""
    lines = [f"# LiquiFab Klipper fragment for '{rig.name}' (preset {rig.preset})", ""]
    for p, cfg, name in (
        (fw.polymer, rig.syringe, "polymer_syringe"),
        (fw.inflation, rig.inflation.syringe, "inflation_syringe"),
    ):
        lines += [
            f"# {p.label}: bore {fmt(p.bore_mm, 2)} mm -> {fmt(p.area_mm2)} mm^2; {fmt(p.steps_per_ml)} steps/ml; "
            f"capacity {fmt(p.capacity_mm3 / 1000.0)} ml",
            f"# soft limits: plunger position 0 .. {fmt(p.stroke_mm)} mm (enforce in macros: "
            f"MANUAL_STEPPER STEPPER={name} MOVE=<0..{fmt(p.stroke_mm)}>)",
            f"[manual_stepper {name}]",
            f"step_pin: {cfg.step_pin}",
            f"dir_pin: {cfg.dir_pin}",
            f"enable_pin: {cfg.enable_pin}",
            f"microsteps: {cfg.microsteps}",
            f"full_steps_per_rotation: {cfg.steps_per_rev}",
            f"rotation_distance: {fmt(cfg.lead_mm)}",
            f"velocity: {fmt(p.max_feed_mm_s)}",
            f"accel: {fmt(p.max_accel_mm_s2, 1)}",
            "",
        ]
    return "\n".join(lines)

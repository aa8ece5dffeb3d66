"""The ``[rig]`` table of a LiquiFab project file: a typed description of the rig of the seed paper (Fig. 5).

Every field carries its unit in its name (``bore_mm``, ``irradiance_mw_cm2``...) or, for dimensionless values,
in its description. Two example rigs ship as TOML files under ``firmware_cfg/rigs/``: ``lab-tank`` (Earth,
density-matched water-glycerol tank, inflation with immersion liquid) and ``orbit`` (ISS, gas inflation,
active cooling). ``preset`` selects one as the base; every other key of the table overrides it.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

PRESETS = ("lab-tank", "orbit")

# Unit suffixes a numeric field may carry; used to recognise a key written without its unit.
_UNIT_SUFFIXES = (
    "_mm", "_mm2", "_mm3", "_ml", "_l", "_s", "_ms", "_hz", "_mm_s", "_mm_min", "_mm_s2", "_ml_min",
    "_mw_cm2", "_mj_cm2", "_nm", "_kg_m3", "_pa_s", "_n_m", "_c", "_kpa",
)


class _Section(BaseModel):
    """Base of every table: unknown keys are errors, values are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @model_validator(mode="before")
    @classmethod
    def _unit_missing(cls, data: Any) -> Any:
        """Turn ``bore = 29`` (no unit) into a clear error naming the field with its unit."""
        if isinstance(data, dict):
            fields = set(cls.model_fields)
            for key in data:
                if key in fields:
                    continue
                with_unit = sorted(f for f in fields if any(f == f"{key}{suffix}" for suffix in _UNIT_SUFFIXES))
                if with_unit:
                    raise ValueError(
                        f"'{key}' has no unit; write '{with_unit[0]}' "
                        f"({cls.model_fields[with_unit[0]].description})"
                    )
        return data


class SerialConfig(_Section):
    """How the host reaches the rig controller (cf. OctoPrint's serial settings)."""

    port: str = Field(
        "/dev/ttyACM0",
        description="Serial device or pyserial URL (e.g. /dev/ttyACM0, socket://127.0.0.1:8250, loop://).",
        min_length=1,
    )
    baud: int = Field(115200, ge=1200, le=4_000_000, description="Baud rate in bit/s (ignored by sockets).")
    timeout_s: float = Field(
        2.0, gt=0.0, le=600.0, description="Seconds to wait for the acknowledgement of a short command."
    )
    long_timeout_s: float = Field(
        30.0,
        gt=0.0,
        le=3600.0,
        description="Seconds added to the expected duration of a long-running command (G4, dispense, UV).",
    )
    resend_window_lines: int = Field(
        64, ge=1, le=100_000, description="How many sent lines (count) are kept for resend requests."
    )
    max_retries: int = Field(
        12, ge=1, le=1000, description="Retries (count) of one line before the sender gives up and sends M112."
    )
    reconnect_attempts: int = Field(
        20, ge=0, le=10_000, description="Reopen attempts (count) after a disconnect before giving up."
    )
    reconnect_delay_s: float = Field(0.5, ge=0.0, le=60.0, description="Seconds between reopen attempts.")


class PumpConfig(_Section):
    """A syringe pump: lead-screw drive pushing a plunger (one Marlin extruder / Klipper manual_stepper)."""

    label: str = Field("polymer", description="Name of the pump (used in comments and the Klipper section).")
    bore_mm: float = Field(29.0, gt=0.0, le=200.0, description="Inner diameter of the syringe barrel in mm.")
    stroke_mm: float = Field(
        100.0, gt=0.0, le=1000.0, description="Usable plunger travel in mm (from full to empty); soft limit."
    )
    steps_per_rev: int = Field(200, ge=1, le=10_000, description="Full steps per motor revolution (count).")
    microsteps: int = Field(16, ge=1, le=256, description="Driver microstepping (count per full step).")
    lead_mm: float = Field(2.0, gt=0.0, le=100.0, description="Lead-screw lead in mm of plunger travel per rev.")
    max_feed_mm_min: float = Field(
        120.0, gt=0.0, le=100_000.0, description="Mechanical limit of the plunger speed in mm/min."
    )
    max_accel_mm_s2: float = Field(10.0, gt=0.0, le=100_000.0, description="Plunger acceleration limit in mm/s².")
    max_step_rate_hz: float = Field(
        40_000.0, gt=0.0, le=5_000_000.0, description="Highest step rate the controller produces, in steps/s."
    )
    flow_ml_min: float = Field(
        20.0, gt=0.0, le=100_000.0, description="Dispensing flow rate used by the program, in ml/min."
    )
    allow_refill: bool = Field(
        True,
        description="Plan refills from the reservoir (valve switch + withdraw) when a volume exceeds the syringe "
        "content; if false, such a volume is refused.",
    )
    refill_valve_pin: int = Field(
        40,
        ge=0,
        le=255,
        description="Controller pin (M42 P, Arduino number) of the 3-way valve, written S255 = reservoir, S0 = outlet; "
        "for the marlin dialect not a pin RAMPS 1.4 uses for heaters, fan, steppers, endstops or thermistors.",
    )
    valve_klipper_pin: str = Field(
        "PG1", min_length=1, description="Klipper pin name of the 3-way valve ([output_pin] of the klipper dialect)."
    )
    step_pin: str = Field("PF0", min_length=1, description="Klipper step pin name.")
    dir_pin: str = Field("PF1", min_length=1, description="Klipper direction pin name.")
    enable_pin: str = Field("!PD7", min_length=1, description="Klipper enable pin name.")


def _default_inflation_pump() -> PumpConfig:
    return PumpConfig(
        label="inflation",
        bore_mm=38.0,
        stroke_mm=120.0,
        lead_mm=2.0,
        flow_ml_min=30.0,
        refill_valve_pin=42,
        valve_klipper_pin="PL7",
        step_pin="PF6",
        dir_pin="PF7",
        enable_pin="!PF2",
    )


class InflationConfig(_Section):
    """The inflation device that fills the cavity of the blob before the membranes are punctured."""

    medium: Literal["immersion-liquid", "gas"] = Field(
        "immersion-liquid",
        description="What inflates the blob: the tank's immersion liquid (Earth) or a gas (orbit).",
    )
    syringe: PumpConfig = Field(
        default_factory=_default_inflation_pump, description="The inflation syringe pump (tool T1)."
    )


class PunctureConfig(_Section):
    """The jetting nozzle that punctures the membranes inside the rings (Fig. 5e-f)."""

    pulse_ms: int = Field(150, ge=1, le=60_000, description="Duration of one jet pulse in ms (M760 S).")
    pressure_kpa: float = Field(
        50.0, gt=0.0, le=1000.0, description="Jet supply pressure in kPa (informational; set on the regulator)."
    )
    settle_s: float = Field(
        5.0, ge=0.0, le=3600.0, description="Wait in s after each puncture before the next one."
    )
    jet_pins: tuple[int, ...] = Field(
        (23, 25, 27, 29, 31, 33),
        min_length=1,
        max_length=64,
        description="Marlin dialect: M42 pin (Arduino number) of the jet valve of membrane k (index k of the "
        "brick's membranes, in order); stock firmware has no M760.",
    )
    jet_klipper_pins: tuple[str, ...] = Field(
        ("PA1", "PA3", "PA5", "PA7", "PC6", "PC4"),
        min_length=1,
        max_length=64,
        description="Klipper dialect: pin name of the jet valve of membrane k ([output_pin jet_<k>]).",
    )


class UVConfig(_Section):
    """The UV illumination device inserted at the centre of the brick (Fig. 5g)."""

    irradiance_mw_cm2: float = Field(
        50.0, gt=0.0, le=100_000.0, description="Irradiance in mW/cm² at the reference distance."
    )
    reference_distance_mm: float = Field(
        10.0, gt=0.0, le=1000.0, description="Distance in mm from the source at which irradiance_mw_cm2 holds."
    )
    wavelength_nm: float = Field(405.0, ge=200.0, le=500.0, description="Peak wavelength in nm.")
    power_s: int = Field(255, ge=1, le=255, description="Source power command (M3 S, 0-255); 255 = full power.")
    klipper_pin: str = Field(
        "PH3", min_length=1, description="Klipper dialect: PWM pin of the UV source ([output_pin uv], off at shutdown)."
    )
    watchdog_margin_s: float = Field(
        2.0,
        gt=0.0,
        le=600.0,
        description="Sender watchdog: seconds beyond a UV exposure's planned dwell without the rig's reply after "
        "which the sender switches the UV off and stops the pumps (M112).",
    )
    cure_margin: float = Field(
        1.25, ge=1.0, le=10.0, description="Cure depth over the thickest wall (dimensionless factor >= 1)."
    )
    max_stage_s: float = Field(
        20.0, gt=0.0, le=36_000.0, description="Longest continuous exposure in s (limits the exotherm)."
    )
    cool_pause_s: float = Field(
        30.0, ge=0.0, le=36_000.0, description="Dark pause in s between exposure stages to shed heat."
    )


class CoolingConfig(_Section):
    """Active cooling during the cure (fan or Peltier on the M106 output)."""

    mode: Literal["auto", "on", "off"] = Field(
        "auto",
        description="auto: cool only where the inflation medium cannot convect (gas / orbit); on; off.",
    )
    power_s: int = Field(255, ge=0, le=255, description="Cooler power command (M106 S, 0-255).")
    precool_s: float = Field(10.0, ge=0.0, le=3600.0, description="Seconds of cooling before the first stage.")
    klipper_pin: str = Field(
        "PH6", min_length=1, description="Klipper dialect: pin of the cooler ([output_pin cooler]; RAMPS fan D9)."
    )


class PolymerConfig(_Section):
    """The photopolymer: density for the tank match, Jacobs working curve, viscosity for the relaxation."""

    name: str = Field("clear polyurethane acrylate", description="Product name (for the run sheet).")
    density_kg_m3: float = Field(1100.0, gt=500.0, le=3000.0, description="Density of the liquid in kg/m³.")
    ec_mj_cm2: float = Field(
        8.0, gt=0.0, le=10_000.0, description="Critical energy Ec of the working curve in mJ/cm²."
    )
    dp_mm: float = Field(4.0, gt=0.0, le=1000.0, description="Penetration depth Dp of the working curve in mm.")
    viscosity_pa_s: float = Field(1.0, gt=0.0, le=10_000.0, description="Dynamic viscosity in Pa·s.")
    interfacial_tension_n_m: float = Field(
        0.03, gt=0.0, le=1.0, description="Interfacial tension against the surrounding medium in N/m."
    )


class ProcessConfig(_Section):
    """Timings of the process that do not come from the solution."""

    relax_min_s: float = Field(
        60.0, ge=0.0, le=86_400.0, description="Shortest relaxation wait in s after the last puncture."
    )
    relax_factor: float = Field(
        30.0,
        ge=0.0,
        le=10_000.0,
        description="Relaxation wait in visco-capillary times mu*L/gamma (dimensionless count).",
    )
    inject_settle_s: float = Field(
        10.0, ge=0.0, le=3600.0, description="Wait in s after the polymer injection, before inflating."
    )
    inflate_settle_s: float = Field(
        10.0, ge=0.0, le=3600.0, description="Wait in s after inflating, before the first puncture."
    )


DIALECTS = ("liquifab", "marlin", "klipper")

# Arduino pins a RAMPS 1.4 board (Marlin's BOARD_RAMPS_14_EFB) drives itself: stepper step/dir/enable of X, Y, Z,
# E0, E1; heaters D10 / D8 and the fan D9; endstops; thermistors A13-A15 (D67-D69); the serial port D0/D1; the
# LED D13. Marlin's M42 refuses them ("Protected pin") unless forced with I1, so the marlin dialect does not use them.
RAMPS_PROTECTED_PINS = frozenset(
    {0, 1, 2, 3, 8, 9, 10, 13, 14, 15, 18, 19, 24, 26, 28, 30, 34, 36, 38, 46, 48, 54, 55, 56, 60, 61, 62, 67, 68, 69}
)


class FirmwareConfig(_Section):
    """Which firmware runs on the rig controller; selects the G-code dialect of ``rig.gcode``."""

    dialect: Literal["liquifab", "marlin", "klipper"] = Field(
        "liquifab",
        description="liquifab: the LiquiFab rig firmware (M760 jet, M771 soft limits, M790/M791 recovery); "
        "marlin: stock Marlin 2.x, documented codes only; klipper: Klipper with the emitted klipper.cfg.",
    )
    confirm_execution: bool = Field(
        True,
        description="marlin / klipper: the sender sends M400 after each plunger move, dwell, valve, jet and UV line and "
        "journals the line only after M400's ok (the command has run, not only been queued).",
    )


class TankConfig(_Section):
    """The density-matched immersion tank (Earth only)."""

    enabled: bool = Field(True, description="Whether the rig works in a tank (false in orbit).")
    volume_l: float = Field(40.0, gt=0.0, le=10_000.0, description="Volume of immersion liquid in litres.")
    temperature_c: float = Field(
        20.0, ge=15.0, le=30.0, description="Tank temperature in °C (range of the Volk & Kähler correlation)."
    )


class RigConfig(_Section):
    """The ``[rig]`` table. Defaults are the ``lab-tank`` rig; ``preset`` picks a shipped rig as the base."""

    preset: Literal["lab-tank", "orbit"] = Field(
        "lab-tank", description="Shipped example rig used as the base of this table (firmware_cfg/rigs/*.toml)."
    )
    name: str = Field("LiquiFab lab tank rig", description="Name of the rig (for the run sheet).")
    environment: Literal["earth-tank", "orbit"] = Field(
        "earth-tank", description="Where the rig works: a density-matched tank on Earth, or weightlessness."
    )
    serial: SerialConfig = Field(default_factory=SerialConfig, description="Host connection.")
    firmware: FirmwareConfig = Field(default_factory=FirmwareConfig, description="Controller firmware (dialect).")
    syringe: PumpConfig = Field(default_factory=PumpConfig, description="The polymer syringe pump (tool T0).")
    inflation: InflationConfig = Field(default_factory=InflationConfig, description="The inflation device.")
    puncture: PunctureConfig = Field(default_factory=PunctureConfig, description="The puncture nozzle.")
    uv: UVConfig = Field(default_factory=UVConfig, description="The UV source.")
    cooling: CoolingConfig = Field(default_factory=CoolingConfig, description="Active cooling.")
    polymer: PolymerConfig = Field(default_factory=PolymerConfig, description="The photopolymer.")
    process: ProcessConfig = Field(default_factory=ProcessConfig, description="Process timings.")
    tank: TankConfig = Field(default_factory=TankConfig, description="The immersion tank (Earth).")

    @model_validator(mode="before")
    @classmethod
    def _apply_preset(cls, data: Any) -> Any:
        if data is None:
            data = {}
        if not isinstance(data, dict):
            return data
        preset = data.get("preset", "lab-tank")
        if preset not in PRESETS:
            return data  # the Literal check reports the allowed values
        merged = _deep_merge(preset_table(preset), data)
        merged["preset"] = preset
        return merged

    @model_validator(mode="after")
    def _dialect_pins(self) -> RigConfig:
        if self.firmware.dialect != "marlin":
            return self
        pins = [("syringe.refill_valve_pin", self.syringe.refill_valve_pin),
                ("inflation.syringe.refill_valve_pin", self.inflation.syringe.refill_valve_pin)]
        pins += [(f"puncture.jet_pins[{i}]", p) for i, p in enumerate(self.puncture.jet_pins)]
        for name, pin in pins:
            if pin in RAMPS_PROTECTED_PINS:
                raise ValueError(
                    f"{name} = {pin}: Marlin's M42 refuses pins RAMPS 1.4 uses itself "
                    f"({', '.join(str(p) for p in sorted(RAMPS_PROTECTED_PINS))}); choose a free pin 0-255, e.g. "
                    "AUX-2 D40/D42/D44 or AUX-4 D23-D33 (firmware.dialect = marlin)"
                )
        seen: dict[int, str] = {}
        for name, pin in pins:
            if pin in seen:
                raise ValueError(f"{name} = {pin}: the same pin as {seen[pin]}; every valve needs its own pin")
            seen[pin] = name
        return self

    @property
    def cooling_active(self) -> bool:
        """True when the program switches the cooler on during the cure."""
        if self.cooling.mode == "on":
            return True
        if self.cooling.mode == "off":
            return False
        return self.inflation.medium == "gas" or self.environment == "orbit"


def _deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def preset_table(name: str) -> dict[str, Any]:
    """The raw ``[rig]`` table of a shipped example rig (``lab-tank`` or ``orbit``)."""
    if name not in PRESETS:
        raise KeyError(f"unknown rig preset {name!r}; known: {', '.join(PRESETS)}")
    text = resources.files("firmware_cfg").joinpath("rigs", f"{name}.toml").read_text(encoding="utf-8")
    table = tomllib.loads(text)
    return dict(table.get("rig", table))


def load_preset(name: str) -> RigConfig:
    """The shipped example rig ``name`` as a validated :class:`RigConfig`."""
    return RigConfig.model_validate({"preset": name})


def load_rig(path: str | Path) -> RigConfig:
    """Read a rig from a TOML file: either a project file with a ``[rig]`` table, or the table's keys alone.

    Raises ``pydantic.ValidationError`` (field paths relative to ``rig``) or ``tomllib.TOMLDecodeError``.
    """
    table = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    return RigConfig.model_validate(table.get("rig", table))


def validation_messages(error: Any, prefix: str = "rig") -> list[str]:
    """One line per problem, e.g. ``rig.syringe.bore_mm: Input should be greater than 0``."""
    lines = []
    for item in error.errors():
        loc = ".".join(str(part) for part in (prefix, *item["loc"]) if part != "")
        message = item["msg"]
        if message.startswith("Value error, "):
            message = message[len("Value error, "):]
        lines.append(f"{loc}: {message}")
    return lines

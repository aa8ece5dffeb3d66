"""Process program for solved bricks: inject, inflate, puncture, relax, cure (seed paper, Fig. 5b-g).

Three G-code dialects (``rig.firmware.dialect``; firmware_cfg/README.md, "Firmware dialects"):

- ``liquifab`` (the LiquiFab rig firmware): ``T0``/``T1`` select the polymer / inflation syringe, ``M83`` relative
  E, ``G1 E<mm> F<mm/min>`` plunger moves, ``M42 P<pin> S255/S0`` valves, ``M760 P<k> S<ms>`` jet at membrane k,
  ``M3 S``/``M5`` UV, ``M106``/``M107`` cooler, ``G4 S<s>`` dwell, ``M0`` operator step, ``M771`` soft limits;
- ``marlin`` (stock Marlin 2.x, documented codes only): the same moves, ``M400`` before every valve, jet and UV
  switch, ``M42`` jet valves, ``G4 P<ms>``, ``M302 P1``, ``M204 R``, operator steps as host ``@pause`` lines;
- ``klipper``: ``MANUAL_STEPPER`` moves (absolute plunger positions), ``SET_PIN`` valves and cooler, the
  ``LIQUIFAB_JET`` (one jet pulse) / ``LIQUIFAB_UV_EXPOSE`` (one UV exposure) macros of the emitted
  ``klipper.cfg``, ``G4 P<ms>``, operator steps as host ``@pause`` lines.

Every dialect keeps the comments ``; liquifab:step N label``, ``; liquifab:ports ...`` and ``puncture membrane
<ring>`` that tools read.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from .config import RigConfig
from .errors import RigError
from .settings import (
    KLIPPER_STEPPERS,
    KLIPPER_VALVES,
    FirmwareSettings,
    PumpSettings,
    firmware_settings,
    fmt,
    settings_commands,
)
from .tank import TankMix, tank_mix

FACE_ORDER = ("+x", "-x", "+y", "-y", "+z", "-z")
RELAX_LENGTH_FACTOR = 2.0
"""Relaxation length scale over the cure distance: the blob relaxes over its diameter, about twice the distance
from the centre to the farthest inner surface (rig.md: "2 * cure distance")."""


@dataclass(frozen=True)
class BrickProcessInput:
    """What a solved brick gives the rig (mm, mm³)."""

    label: str
    polymer_volume_mm3: float
    inflation_volume_mm3: float
    thickness_max_mm: float
    cure_distance_mm: float  # UV source at the brick centre -> farthest inner-surface point
    membranes: tuple[str, ...]  # ring membranes to puncture, e.g. ("+x#0", "-x#0", ...): rings the fixator holds
    inflate: bool = True
    inlet_ring: str = ""         # ring carrying the polymer inlet, e.g. "+x#0" (from the plan)
    inflation_ring: str = ""     # ring carrying the inflation port
    illumination_ring: str = ""  # ring the UV source enters through


@dataclass(frozen=True)
class Command:
    """One G-code line of the program."""

    code: str  # empty for a pure comment line
    comment: str = ""
    kind: str = "other"  # setup | dispense | refill | valve | tool | puncture | wait | uv | cool | operator | host | other
    tool: int | None = None
    steps: int = 0  # signed motor steps of a plunger move
    duration_s: float = 0.0


@dataclass(frozen=True)
class DispensePlan:
    """How one volume is dispensed by one pump."""

    pump: str
    tool: int
    volume_mm3: float  # requested (from the solution)
    steps: int  # whole motor steps
    dispensed_mm3: float  # what the steps deliver
    travel_mm: float
    feed_mm_min: float
    duration_s: float
    refills: int
    syringe_swaps: int


@dataclass(frozen=True)
class CurePlan:
    """UV dose from the working curve (Jacobs: Cd = Dp ln(E / Ec))."""

    thickness_max_mm: float
    cure_depth_mm: float  # margin * thickness
    dose_mj_cm2: float  # Ec exp(Cd / Dp)
    cure_distance_mm: float
    irradiance_far_mw_cm2: float  # I_ref (d_ref / d)² * power/255
    exposure_s: float  # dose / irradiance
    stages: int
    stage_s: float
    cool_pause_s: float
    cooling: bool
    duration_s: float


@dataclass(frozen=True)
class StepPlan:
    """All numbers of one brick (one assembly step)."""

    index: int
    source: BrickProcessInput
    polymer: DispensePlan
    inflation: DispensePlan | None
    puncture_order: tuple[tuple[int, str], ...]
    relax_tau_s: float
    relax_length_mm: float
    relax_s: float
    cure: CurePlan
    duration_s: float


@dataclass(frozen=True)
class ProcessProgram:
    """The whole program: settings, tank mix, every step and the flat command list."""

    rig: RigConfig
    settings: FirmwareSettings
    tank: TankMix | None
    steps: tuple[StepPlan, ...]
    commands: tuple[Command, ...] = field(repr=False)

    @property
    def duration_s(self) -> float:
        return sum(c.duration_s for c in self.commands)

    def dispensed_steps(self) -> dict[int, int]:
        """Net forward steps per tool (what a rig that ran the program once has dispensed)."""
        out = {0: 0, 1: 0}
        for c in self.commands:
            if c.kind == "dispense" and c.tool is not None:
                out[c.tool] += c.steps
        return out


def _puncture_order(membranes: Sequence[str]) -> tuple[tuple[int, str], ...]:
    """Opposite faces in turn (+x, -x, +y, -y, +z, -z), so the pressure is released symmetrically."""

    def key(item: tuple[int, str]) -> tuple[int, int, str]:
        index, label = item
        face, _, ring = label.partition("#")
        rank = FACE_ORDER.index(face) if face in FACE_ORDER else len(FACE_ORDER)
        return (rank, int(ring) if ring.isdigit() else 0, f"{index:06d}")

    return tuple(sorted(enumerate(membranes), key=key))


class _Planner:
    """Emits the commands of one dialect; the process logic (what happens when) is shared."""

    def __init__(self, rig: RigConfig, fw: FirmwareSettings) -> None:
        self.rig = rig
        self.fw = fw
        self.dialect = rig.firmware.dialect
        self.commands: list[Command] = []
        self.position = {0: 0, 1: 0}  # plunger steps from "full"
        self.tool: int | None = None

    def add(self, code: str, comment: str = "", **kw) -> None:
        self.commands.append(Command(code, comment, **kw))

    def sync(self, why: str) -> None:
        """Stock Marlin runs M42 / M3 at once, not after the queued moves: wait for them first."""
        if self.dialect == "marlin":
            self.add("M400", f"wait for the moves before {why}", kind="other")

    def select(self, pump: PumpSettings) -> None:
        if self.tool != pump.tool:
            if self.dialect != "klipper":  # Klipper names the stepper in every move
                self.add(f"T{pump.tool}", f"select {pump.label} syringe", kind="tool", tool=pump.tool)
            self.tool = pump.tool

    def move(self, pump: PumpSettings, steps: int, kind: str, comment: str) -> None:
        mm = pump.mm_for_steps(steps)
        duration = abs(mm) / pump.feed_mm_min * 60.0
        if self.dialect == "klipper":
            target = pump.mm_for_steps(self.position[pump.tool] + steps)
            code = (f"MANUAL_STEPPER STEPPER={KLIPPER_STEPPERS[pump.tool]} MOVE={fmt(target, 5)} "
                    f"SPEED={fmt(pump.feed_mm_min / 60.0, 5)}")
        else:
            code = f"G1 E{fmt(mm, 5)} F{fmt(pump.feed_mm_min, 2)}"
        self.add(code, comment, kind=kind, tool=pump.tool, steps=steps, duration_s=duration)
        self.position[pump.tool] += steps

    def valve(self, pump: PumpSettings, reservoir: bool) -> None:
        where = "reservoir" if reservoir else "outlet"
        comment = f"{pump.label} valve -> {where}"
        if self.dialect == "klipper":
            self.add(f"SET_PIN PIN={KLIPPER_VALVES[pump.tool]} VALUE={1 if reservoir else 0}", comment, kind="valve")
            return
        self.sync(f"switching the {pump.label} valve")
        self.add(f"M42 P{pump.refill_valve_pin} S{255 if reservoir else 0}", comment, kind="valve")

    def new_syringe(self, pump: PumpSettings) -> None:
        comment = f"new full {pump.label} syringe: plunger at 0"
        if self.dialect == "klipper":
            self.add(f"MANUAL_STEPPER STEPPER={KLIPPER_STEPPERS[pump.tool]} SET_POSITION=0", comment, kind="setup",
                     tool=pump.tool)
        else:
            self.add("G92 E0", comment, kind="setup", tool=pump.tool)
        self.position[pump.tool] = 0

    def operator(self, text: str, comment: str) -> None:
        if self.dialect == "liquifab":
            self.add(f"M0 {text}", comment, kind="operator")
            return
        # Stock Marlin ignores M0 without a display or EMERGENCY_PARSER, and Klipper needs [pause_resume]: the
        # sender pauses itself (a host command, never sent) once the rig is idle.
        self.add("M400", "wait for the rig to be idle before the operator step", kind="other")
        self.add(f"@pause {text}", comment, kind="host")

    def dispense(self, pump: PumpSettings, volume_mm3: float, what: str) -> DispensePlan:
        steps_total = pump.steps_for_volume(volume_mm3)
        capacity_steps = int(math.floor(pump.stroke_mm * pump.steps_per_mm + 1e-9))
        if steps_total <= 0:
            raise RigError(f"{pump.field}: {what} volume {volume_mm3:.3f} mm³ is less than one motor step")
        refills = swaps = 0
        if not pump.allow_refill and steps_total > capacity_steps:
            raise RigError(
                f"{pump.field}: {what} volume {fmt(volume_mm3 / 1000.0, 1)} ml exceeds the syringe capacity "
                f"{fmt(pump.capacity_mm3 / 1000.0, 1)} ml and refills are disabled "
                f"({pump.field}.allow_refill = false)"
            )
        self.select(pump)
        if not pump.allow_refill and self.position[pump.tool] + steps_total > capacity_steps:
            self.operator(f"Replace the T{pump.tool} {pump.label} syringe with a full one",
                          "operator: syringe swap (refills disabled)")
            self.new_syringe(pump)
            swaps += 1
        remaining = steps_total
        part = 0
        while remaining > 0:
            available = capacity_steps - self.position[pump.tool]
            if available <= 0:
                pos_steps = self.position[pump.tool]
                self.valve(pump, True)
                self.move(pump, -pos_steps, "refill", f"refill {pump.label}: withdraw to full")
                self.valve(pump, False)
                refills += 1
                continue
            chunk = min(available, remaining)
            part += 1
            vol = pump.volume_for_steps(chunk)
            self.move(pump, chunk, "dispense", f"{what}: {fmt(vol / 1000.0, 4)} ml ({chunk} steps)")
            remaining -= chunk
        travel = pump.mm_for_steps(steps_total)
        return DispensePlan(
            pump=pump.label,
            tool=pump.tool,
            volume_mm3=volume_mm3,
            steps=steps_total,
            dispensed_mm3=pump.volume_for_steps(steps_total),
            travel_mm=travel,
            feed_mm_min=pump.feed_mm_min,
            duration_s=travel / pump.feed_mm_min * 60.0,
            refills=refills,
            syringe_swaps=swaps,
        )

    def wait(self, seconds: float, comment: str, kind: str = "wait") -> None:
        if seconds <= 0:
            return
        if self.dialect == "liquifab":
            self.add(f"G4 S{fmt(seconds, 2)}", comment, kind=kind, duration_s=round(seconds, 2))
        else:  # Marlin's G4 S takes whole seconds, Klipper's G4 reads only P: milliseconds everywhere
            ms = int(round(seconds * 1000.0))
            self.add(f"G4 P{ms}", comment, kind=kind, duration_s=ms / 1000.0)

    def puncture(self, k: int, label: str) -> None:
        pulse = self.rig.puncture.pulse_ms
        comment = f"puncture membrane {label}"
        if self.dialect == "liquifab":
            self.add(f"M760 P{k} S{pulse}", comment, kind="puncture", duration_s=pulse / 1000.0)
        elif self.dialect == "klipper":
            self.add(f"LIQUIFAB_JET MEMBRANE={k} PULSE_MS={pulse}", comment, kind="puncture",
                     duration_s=pulse / 1000.0)
        else:
            pin = self.rig.puncture.jet_pins[k]
            self.sync(f"opening the jet of membrane {label}")
            self.add(f"M42 P{pin} S255", comment, kind="puncture")
            self.add(f"G4 P{pulse}", f"jet pulse {pulse} ms", kind="puncture", duration_s=pulse / 1000.0)
            self.sync(f"closing the jet of membrane {label}")
            self.add(f"M42 P{pin} S0", f"jet of membrane {label} closed", kind="puncture")

    def uv(self, on: bool, comment: str) -> None:
        power = self.rig.uv.power_s
        if self.dialect == "klipper":
            self.add(f"LIQUIFAB_UV_ON POWER={power}" if on else "LIQUIFAB_UV_OFF", comment, kind="uv")
            return
        self.sync("switching the UV source")
        self.add(f"M3 S{power}" if on else "M5", comment, kind="uv")

    def exposure(self, seconds: float, comment: str) -> None:
        """Klipper: ``LIQUIFAB_UV_EXPOSE POWER=<0-255> MS=<ms>``, the whole exposure in one command. Sent as three
        lines (UV on, ``G4 P``, UV off) the exposure would depend on the host: Klipper schedules a command that
        follows an idle toolhead 0.25 s ahead (toolhead.BUFFER_TIME_START), so a host pause between the lines adds
        up to 0.25 s of UV (tests/test_klipper_live.py measured 2.72 s for a planned 2.47 s); in one macro Klipper
        queues the UV-off with the dwell, exact to the MCU clock, and switches it off even if the host goes away."""
        ms = int(round(seconds * 1000.0))
        self.add(f"LIQUIFAB_UV_EXPOSE POWER={self.rig.uv.power_s} MS={ms}", comment, kind="exposure",
                 duration_s=ms / 1000.0)

    def cooler(self, on: bool, comment: str) -> None:
        power = self.rig.cooling.power_s
        if self.dialect == "klipper":
            self.add(f"SET_PIN PIN=cooler VALUE={power if on else 0}", comment, kind="cool")
        else:
            self.add(f"M106 S{power}" if on else "M107", comment, kind="cool")


def _cure_plan(rig: RigConfig, brick: BrickProcessInput) -> CurePlan:
    uv, poly = rig.uv, rig.polymer
    depth = uv.cure_margin * brick.thickness_max_mm
    dose = poly.ec_mj_cm2 * math.exp(depth / poly.dp_mm)
    irradiance = uv.irradiance_mw_cm2 * (uv.reference_distance_mm / brick.cure_distance_mm) ** 2 * uv.power_s / 255.0
    exposure = dose / irradiance
    stages = max(1, math.ceil(exposure / uv.max_stage_s - 1e-9))
    stage = exposure / stages
    cooling = rig.cooling_active
    duration = exposure + (stages - 1) * uv.cool_pause_s + (rig.cooling.precool_s if cooling else 0.0)
    return CurePlan(
        thickness_max_mm=brick.thickness_max_mm,
        cure_depth_mm=depth,
        dose_mj_cm2=dose,
        cure_distance_mm=brick.cure_distance_mm,
        irradiance_far_mw_cm2=irradiance,
        exposure_s=exposure,
        stages=stages,
        stage_s=stage,
        cool_pause_s=uv.cool_pause_s,
        cooling=cooling,
        duration_s=duration,
    )


def _check_input(brick: BrickProcessInput, index: int) -> None:
    where = f"step {index} ({brick.label})"
    checks = (
        ("polymer_volume_mm3", brick.polymer_volume_mm3, False),
        ("inflation_volume_mm3", brick.inflation_volume_mm3, True),
        ("thickness_max_mm", brick.thickness_max_mm, False),
        ("cure_distance_mm", brick.cure_distance_mm, False),
    )
    for name, value, zero_ok in checks:
        if not math.isfinite(value) or value < 0 or (value == 0 and not zero_ok):
            raise RigError(f"{where}: {name} = {value!r} must be {'>= 0' if zero_ok else '> 0'} and finite")
    if brick.inflate and brick.inflation_volume_mm3 <= 0:
        raise RigError(f"{where}: inflation_volume_mm3 must be > 0 when inflate is true")


def _check_jets(rig: RigConfig, brick: BrickProcessInput, index: int) -> None:
    dialect = rig.firmware.dialect
    if dialect == "liquifab":
        return  # M760 P<k> addresses the membrane itself
    field = "jet_pins" if dialect == "marlin" else "jet_klipper_pins"
    pins = getattr(rig.puncture, field)
    if len(brick.membranes) > len(pins):
        raise RigError(
            f"rig.puncture.{field}: step {index} ({brick.label}) has {len(brick.membranes)} membranes to puncture, "
            f"but only {len(pins)} jet pins are configured (need 1 pin per membrane, at most 64; "
            f"firmware.dialect = {dialect})"
        )


def _plan_header(pl: _Planner, rig: RigConfig, fw: FirmwareSettings, count: int) -> None:
    """The program's opening comments (dialect, sender and pump metadata) and the firmware settings commands."""
    pl.add("", f"LiquiFab process program for '{rig.name}' (preset {rig.preset}), {count} step(s)")
    pl.add("", "start with both syringes full and primed (plunger position 0)")
    pl.add("", f"liquifab:dialect {rig.firmware.dialect}")
    pl.add("", f"liquifab:sender uv_watchdog_s={fmt(rig.uv.watchdog_margin_s, 3)} "
               f"confirm_execution={'true' if rig.firmware.confirm_execution else 'false'}")
    for p in fw.pumps:
        stepper = f" stepper={KLIPPER_STEPPERS[p.tool]}" if rig.firmware.dialect == "klipper" else ""
        pl.add(
            "",
            f"liquifab:pump T{p.tool} label={p.label} steps_per_mm={fmt(p.steps_per_mm)} area_mm2={fmt(p.area_mm2)}"
            f"{stepper}",
        )
    for code, comment in settings_commands(fw, rig.firmware.dialect):
        pl.add(code, comment, kind="setup" if code else "other")


def _plan_cure(pl: _Planner, rig: RigConfig, brick: BrickProcessInput, cure: CurePlan) -> None:
    """The operator step inserting the UV source, then the staged exposures with their dark pauses and cooling."""
    port = f" on ring {brick.illumination_ring}" if brick.illumination_ring else ""
    pl.operator(f"Remove the illumination-port plug{port} and insert the UV source", "operator step (Fig. 5g)")
    if cure.cooling:
        pl.cooler(True, "cooler on: the medium cannot convect")
        pl.wait(rig.cooling.precool_s, "precool")
    for s in range(cure.stages):
        if pl.dialect == "klipper":  # one command: Klipper schedules UV on, dwell and UV off together
            pl.exposure(round(cure.stage_s, 2), f"UV exposure {fmt(cure.stage_s, 2)} s, stage {s + 1}/{cure.stages}")
        else:
            pl.uv(True, f"UV on, stage {s + 1}/{cure.stages}")
            pl.wait(round(cure.stage_s, 2), f"exposure {fmt(cure.stage_s, 2)} s", kind="exposure")
            pl.uv(False, "UV off")
        if s + 1 < cure.stages:
            pl.wait(cure.cool_pause_s, "dark pause: limit the exotherm")
    if cure.cooling:
        pl.cooler(False, "cooler off")


def _plan_step(pl: _Planner, rig: RigConfig, fw: FirmwareSettings, index: int, brick: BrickProcessInput) -> StepPlan:
    """Append the commands of step ``index`` (inject, inflate, puncture, relax, cure) and return its plan."""
    _check_input(brick, index)
    _check_jets(rig, brick, index)
    start = len(pl.commands)
    pl.add("", f"==== step {index}: {brick.label} ====")
    pl.add("", f"liquifab:step {index} {brick.label}")
    if brick.inlet_ring:
        pl.add("", f"liquifab:ports inlet={brick.inlet_ring} inflation={brick.inflation_ring} "
                   f"illumination={brick.illumination_ring}")
    pl.add("M400", "wait for the rig to be idle", kind="other")
    pl.add("", f"inject polymer through the inlet on ring {brick.inlet_ring} (Fig. 5b)" if brick.inlet_ring
           else "inject polymer through the ring inlet (Fig. 5b)")
    poly = pl.dispense(fw.polymer, brick.polymer_volume_mm3, "polymer")
    pl.wait(rig.process.inject_settle_s, "let the blob settle")
    infl = None
    if brick.inflate:
        through = f" through the port on ring {brick.inflation_ring}" if brick.inflation_ring else ""
        pl.add("", f"inflate with {rig.inflation.medium}{through} to the solved cavity volume (Fig. 5c-d)")
        infl = pl.dispense(fw.inflation, brick.inflation_volume_mm3, "inflation")
        pl.wait(rig.process.inflate_settle_s, "let the body contact every ring")
    order = _puncture_order(brick.membranes)
    if order:
        pl.add("", "puncture the membranes inside the rings (Fig. 5e)")
    for k, label in order:
        pl.puncture(k, label)
        pl.wait(rig.puncture.settle_s, "settle after puncture")
    length = RELAX_LENGTH_FACTOR * brick.cure_distance_mm
    tau = rig.polymer.viscosity_pa_s * (length / 1000.0) / rig.polymer.interfacial_tension_n_m
    relax = round(max(rig.process.relax_min_s, rig.process.relax_factor * tau), 2)
    pl.wait(relax, "relax to the constant-mean-curvature shape (Fig. 5f)")
    cure = _cure_plan(rig, brick)
    _plan_cure(pl, rig, brick, cure)
    pl.add("M400", f"step {index} done", kind="other")
    duration = sum(c.duration_s for c in pl.commands[start:])
    return StepPlan(
        index=index,
        source=brick,
        polymer=poly,
        inflation=infl,
        puncture_order=order,
        relax_tau_s=tau,
        relax_length_mm=length,
        relax_s=relax,
        cure=cure,
        duration_s=duration,
    )


def plan_program(rig: RigConfig, steps: Sequence[BrickProcessInput]) -> ProcessProgram:
    """Plan the process for one brick or for each assembly step in order; RigError on bad input."""
    if not steps:
        raise RigError("no brick to plan: the program needs at least one step")
    fw = firmware_settings(rig)
    mix = (
        tank_mix(rig.polymer.density_kg_m3, rig.tank.temperature_c, rig.tank.volume_l)
        if rig.tank.enabled
        else None
    )
    pl = _Planner(rig, fw)
    _plan_header(pl, rig, fw, len(steps))
    plans = [_plan_step(pl, rig, fw, index, brick) for index, brick in enumerate(steps, start=1)]
    pl.add("", "end of program")
    return ProcessProgram(rig=rig, settings=fw, tank=mix, steps=tuple(plans), commands=tuple(pl.commands))


def program_gcode(program: ProcessProgram) -> str:
    """``rig.gcode``: one command per line, comments after ``;``."""
    lines = []
    for c in program.commands:
        if not c.code:
            lines.append(f"; {c.comment}")
        elif c.comment:
            lines.append(f"{c.code} ; {c.comment}")
        else:
            lines.append(c.code)
    return "\n".join(lines) + "\n"

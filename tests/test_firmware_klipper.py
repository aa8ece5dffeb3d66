"""The klipper dialect run by Klipper's own host in batch mode (``klippy.py printer.cfg -i rig.gcode -o out``).

The host is Klipper's source at commit 84104bbbd7625d28b4eaaad83f4562972460ecd9, vendored under
``tests/vendor/klipper`` (GPL-3.0, its COPYING beside it; only the modules batch mode loads for a LiquiFab
config); the MCU dictionary is ``../shared/reference/klipper/atmega2560.dict``, built from the same commit. Batch
mode parses the config, runs every G-code line and writes the MCU commands it would send; ``parsedump.py``
decodes them. From the decoded commands the tests read what the MCU would do — the step count of each pump, the
clock of every jet, valve and UV switch — and compare it with the plan computed by hand (independent of the
program's own numbers).
"""

from __future__ import annotations

import atexit
import functools
import math
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from firmware_cfg import BrickProcessInput, RigConfig, plan_program, write_outputs

ROOT = Path(__file__).resolve().parent.parent
VENDOR = ROOT / "tests" / "vendor" / "klipper"
DICTIONARY = ROOT.parent / "shared" / "reference" / "klipper" / "atmega2560.dict"
MCU_HZ = 16_000_000  # CLOCK_FREQ of the atmega2560 dictionary
FACES = ("+x#0", "-x#0", "+y#0", "-y#0", "+z#0", "-z#0")
REFERENCE = BrickProcessInput("reference brick", 60000.0, 80000.0, 8.0, 45.0, FACES)
PRINTER_CFG = """[mcu]
serial: /dev/ttyACM0

[printer]
kinematics: none
max_velocity: 300
max_accel: 3000

[include klipper.cfg]
"""
# Klipper schedules the first move 0.25 s after start (toolhead BUFFER_TIME_START) and each plunger move adds
# v/a of acceleration and deceleration (0.5 mm/s / 10 mm/s² = 0.05 s); 1 s covers both for these programs.
PRINT_TIME_SLACK_S = 1.0


def _dictionary() -> Path:
    if not DICTIONARY.is_file():  # CI lays shared/ beside the clone; a checkout elsewhere keeps a copy here
        local = VENDOR / "atmega2560.dict"
        return local
    return DICTIONARY


@functools.lru_cache(maxsize=1)
def _klippy_copy() -> Path:
    """One private copy of the vendored host per test process: klippy compiles its C helper into its own folder on
    first start (gcc, 10-30 s here), so this module and tests/test_klipper_live.py share the compiled copy."""
    root = Path(tempfile.mkdtemp(prefix="liquifab-klipper-")) / "klipper"
    atexit.register(shutil.rmtree, root.parent, True)
    shutil.copytree(VENDOR, root)
    return root / "klippy"


@pytest.fixture(scope="module")
def klippy() -> Path:
    """The vendored host (a private copy, see :func:`_klippy_copy`)."""
    return _klippy_copy()


def run_batch(klippy: Path, folder: Path, rig: RigConfig, steps, extra_gcode: str = ""):
    """Write the rig outputs, run batch mode on rig.gcode (host @pause lines left out, as the sender does)."""
    write_outputs(folder, rig, steps)
    (folder / "printer.cfg").write_text(PRINTER_CFG)
    text = (folder / "rig.gcode").read_text()
    batch = [line for line in text.splitlines() if not line.lstrip().startswith("@")]
    (folder / "batch.gcode").write_text("\n".join(batch) + "\n" + extra_gcode)
    log = folder / "klippy.log"
    proc = subprocess.run(
        [sys.executable, str(klippy / "klippy.py"), str(folder / "printer.cfg"), "-i", str(folder / "batch.gcode"),
         "-o", str(folder / "out.serial"), "-d", str(_dictionary()), "-l", str(log)],
        capture_output=True, text=True, timeout=300,
    )
    decoded = ""
    if (folder / "out.serial").exists():
        decoded = subprocess.run(
            [sys.executable, str(klippy / "parsedump.py"), str(_dictionary()), str(folder / "out.serial")],
            capture_output=True, text=True, timeout=120, check=True,
        ).stdout
    return proc.returncode, log.read_text(errors="replace"), decoded


def mcu_events(decoded: str):
    """Pins by oid, net and forward steps per stepper pin, and (time s, pin, value) of every digital / PWM output.

    The MCU clock is 32 bits and batch mode writes the streams of different outputs out of time order, so the
    clock of a switch is unambiguous only within the first wrap: programs whose outputs are timed here are planned
    to finish before ``MCU_WRAP_S`` (checked by the tests).
    """
    pins, steps, forward, events = {}, {}, {}, []
    direction: dict[int, int] = {}
    for line in decoded.splitlines():
        words = dict(w.split("=", 1) for w in line.split()[1:] if "=" in w)
        name = line.split(" ", 1)[0]
        if name == "config_stepper":
            pins[int(words["oid"])] = words["step_pin"]
        elif name == "config_digital_out":
            pins[int(words["oid"])] = words["pin"]
        elif name == "set_next_step_dir":
            direction[int(words["oid"])] = 1 if words["dir"] == "1" else -1
        elif name == "queue_step":
            oid, count = int(words["oid"]), int(words["count"])
            pin = pins[oid]
            steps[pin] = steps.get(pin, 0) + direction.get(oid, 1) * count
            if direction.get(oid, 1) > 0:
                forward[pin] = forward.get(pin, 0) + count
        elif name == "queue_digital_out":
            events.append((int(words["clock"]) / MCU_HZ, pins[int(words["oid"])], int(words["on_ticks"])))
    events.sort()
    return pins, steps, forward, events


def switch_order(decoded: str):
    """(pin, value) of every output switch in the order batch mode wrote them."""
    pins = {}
    for line in decoded.splitlines():
        words = dict(w.split("=", 1) for w in line.split()[1:] if "=" in w)
        if line.startswith("config_digital_out"):
            pins[int(words["oid"])] = words["pin"]
        elif line.startswith("queue_digital_out"):
            yield pins[int(words["oid"])], int(words["on_ticks"])


MCU_WRAP_S = 2**32 / MCU_HZ  # 268.4 s
# A small, fast lab-tank rig whose programs finish within one MCU clock wrap (hand-checked numbers below).
FAST = {"firmware": {"dialect": "klipper"}, "process": {"relax_min_s": 20.0, "relax_factor": 0.0,
        "inject_settle_s": 2.0, "inflate_settle_s": 2.0}, "puncture": {"settle_s": 1.5},
        "uv": {"irradiance_mw_cm2": 400.0, "max_stage_s": 4.0, "cool_pause_s": 3.0}}
SMALL = BrickProcessInput("small brick", 10000.0, 12000.0, 8.0, 45.0, FACES)


def pulses(events, pin):
    """(start, length) in s of each interval the pin is on."""
    out, since = [], None
    for t, p, value in events:
        if p != pin:
            continue
        if value and since is None:
            since = t
        elif not value and since is not None:
            out.append((since, t - since))
            since = None
    return out


def print_time(log: str) -> float:
    return float(re.findall(r"Exiting \(print time ([0-9.]+)s\)", log)[-1])


def test_reference_program_runs_in_klipper_batch_mode(klippy, tmp_path):
    rig = RigConfig.model_validate({"firmware": {"dialect": "klipper"}})
    rc, log, decoded = run_batch(klippy, tmp_path, rig, [REFERENCE])
    assert rc == 0, log[-2000:]
    assert "Unknown command" not in log and "Extrude when no extruder" not in log
    pins, steps, forward, events = mcu_events(decoded)
    # hand calculation: 60 ml through a 29 mm bore, 80 ml through 38 mm, 200 * 16 / 2 = 1600 steps/mm
    polymer = round(60000.0 / (math.pi / 4 * 29.0**2) * 1600)
    inflation = round(80000.0 / (math.pi / 4 * 38.0**2) * 1600)
    assert steps == {"PF0": polymer, "PF6": inflation} == forward
    order = list(switch_order(decoded))  # the stream of one output is in time order
    for pin in rig.puncture.jet_klipper_pins:  # each jet opens and closes once
        assert [v for p, v in order if p == pin] == [1, 0]
    assert [v for p, v in order if p == rig.uv.klipper_pin] == [0, 160000, 0, 160000, 0]  # two full stages
    # moves 180 s + 160 s, settles 2 x 10 s, punctures 6 x (0.15 + 5) s, relaxation 90 s, UV 2 x 19.74 + 30 s
    exposure = 8.0 * math.exp(10.0 / 4.0) / (50.0 * (10.0 / 45.0) ** 2)
    planned = 180.0 + 160.0 + 20.0 + 6 * 5.15 + 90.0 + 2 * round(exposure / 2, 2) + 30.0
    assert plan_program(rig, [REFERENCE]).duration_s == pytest.approx(planned, abs=0.01)
    assert 0.0 <= print_time(log) - planned <= PRINT_TIME_SLACK_S


def test_dwells_jets_and_uv_run_as_planned(klippy, tmp_path):
    rig = RigConfig.model_validate(FAST)
    rc, log, decoded = run_batch(klippy, tmp_path, rig, [SMALL])
    assert rc == 0, log[-2000:]
    assert print_time(log) < MCU_WRAP_S
    pins, steps, forward, events = mcu_events(decoded)
    a_poly, a_infl = math.pi / 4 * 29.0**2, math.pi / 4 * 38.0**2
    assert forward == steps == {"PF0": round(10000.0 / a_poly * 1600), "PF6": round(12000.0 / a_infl * 1600)}
    # plunger moves: 10 ml at 20 ml/min, 12 ml at 30 ml/min
    t_inject, t_inflate = 10.0 / 20.0 * 60.0, 12.0 / 30.0 * 60.0
    jets = [pulses(events, pin) for pin in rig.puncture.jet_klipper_pins]
    assert [len(p) for p in jets] == [1] * 6
    starts = [p[0][0] for p in jets]  # membranes 0..5 are +x -x +y -y +z -z: punctured in that order
    assert starts == sorted(starts)
    assert [p[0][1] for p in jets] == pytest.approx([0.150] * 6, abs=1e-6)
    assert [b - a for a, b in zip(starts, starts[1:])] == pytest.approx([0.150 + 1.5] * 5, abs=1e-6)
    # the first jet after both moves and both settles (Klipper starts 0.25 s in; accel adds v/a = 0.05 s per move)
    assert starts[0] - 0.25 - (t_inject + 2.0 + t_inflate + 2.0) == pytest.approx(0.1, abs=0.02)
    # UV: E = 8 exp(10 / 4) mJ/cm², I = 400 (10 / 45)² mW/cm² -> 4.93 s: two stages of 2.47 s, 3 s apart
    exposure = 8.0 * math.exp(10.0 / 4.0) / (400.0 * (10.0 / 45.0) ** 2)
    stage = round(exposure / 2, 2)
    uv = pulses(events, rig.uv.klipper_pin)
    assert [length for _, length in uv] == pytest.approx([stage, stage], abs=1e-6)
    assert uv[1][0] - (uv[0][0] + uv[0][1]) == pytest.approx(3.0, abs=1e-6)
    # UV on after the last jet, its 1.5 s settle and the 20 s relaxation
    assert uv[0][0] - (starts[-1] + 0.150) == pytest.approx(1.5 + 20.0, abs=1e-6)
    assert not pulses(events, rig.cooling.klipper_pin)  # Earth: the tank convects, no cooling


def test_refills_switch_the_valves_around_each_withdrawal(klippy, tmp_path):
    rig = RigConfig.model_validate({**FAST, "syringe": {"stroke_mm": 10.0}})  # 6.6 ml syringe
    big = BrickProcessInput("big", 15000.0, 12000.0, 8.0, 45.0, FACES[:2])
    rc, log, decoded = run_batch(klippy, tmp_path, rig, [big])
    assert rc == 0, log[-2000:]
    assert print_time(log) < MCU_WRAP_S
    pins, steps, forward, events = mcu_events(decoded)
    area = math.pi / 4 * 29.0**2
    want = round(15000.0 / area * 1600)
    assert forward["PF0"] == want  # dispensed
    assert steps["PF0"] == want - 2 * 10 * 1600  # two refills withdrew two full 10 mm strokes
    valve = pulses(events, rig.syringe.valve_klipper_pin)
    assert len(valve) == 2  # to the reservoir and back, once per refill
    for _start, length in valve:  # open for the withdrawal of a full stroke at the program feed
        assert length == pytest.approx(10.0 / (20.0 * 1000 / area / 60.0), abs=0.1)


def test_orbit_assembly_cools_and_swaps_syringes(klippy, tmp_path):
    rig = RigConfig.model_validate({**FAST, "preset": "orbit", "cooling": {"precool_s": 5.0},
                                    "syringe": {"stroke_mm": 15.0}})  # 14.4 ml syringe, refills disabled
    steps_in = [BrickProcessInput(f"brick {k}", 10000.0, 12000.0, 8.0, 45.0, FACES[: 6 - k]) for k in range(2)]
    rc, log, decoded = run_batch(klippy, tmp_path, rig, steps_in)
    assert rc == 0, log[-2000:]
    assert print_time(log) < MCU_WRAP_S
    assert "@pause Replace the T0 polymer syringe" in (tmp_path / "rig.gcode").read_text()
    pins, steps, forward, events = mcu_events(decoded)
    area = math.pi / 4 * 35.0**2
    assert forward["PF0"] == 2 * round(10000.0 / area * 1600)  # a fresh syringe (SET_POSITION=0) for brick 2
    cooler = pulses(events, rig.cooling.klipper_pin)
    uv = pulses(events, rig.uv.klipper_pin)
    assert len(cooler) == 2 and len(uv) == 4  # 2 stages per brick (orbit: 1.5 x 8 mm cure depth)
    for start, length in cooler:  # the cooler precools 5 s and spans both UV stages of its step
        inside = [u for u in uv if start < u[0] < start + length]
        assert len(inside) == 2 and inside[0][0] - start == pytest.approx(5.0, abs=1e-6)
        assert inside[-1][0] + inside[-1][1] == pytest.approx(start + length, abs=1e-6)
    assert sum(len(pulses(events, p)) for p in rig.puncture.jet_klipper_pins) == 6 + 5


def test_klipper_cfg_soft_limit_refuses_a_move_beyond_the_stroke(klippy, tmp_path):
    rig = RigConfig.model_validate(FAST)
    rc, log, _ = run_batch(klippy, tmp_path, rig, [SMALL],
                           extra_gcode="MANUAL_STEPPER STEPPER=polymer_syringe MOVE=100.5 SPEED=1\n")
    assert rc != 0 and "Move out of range" in log

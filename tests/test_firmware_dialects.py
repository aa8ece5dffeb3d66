"""The three firmware dialects of rig.gcode: what each may contain, what they share, and the [rig.firmware] checks."""

from __future__ import annotations

import re

import pytest
from pydantic import ValidationError

from firmware_cfg import BrickProcessInput, RigConfig, RigError, plan_program, program_gcode
from firmware_cfg.config import load_preset, validation_messages
from firmware_cfg.protocol import parse_program
from firmware_cfg.settings import firmware_settings, marlin_preamble
from tests.output_checker import parse_rig

FACES = ("+x#0", "-x#0", "+y#0", "-y#0", "+z#0", "-z#0")
REFERENCE = BrickProcessInput("reference brick", 60000.0, 80000.0, 8.0, 45.0, FACES, inlet_ring="+x#0",
                              inflation_ring="-x#0", illumination_ring="+z#0")
BIG = BrickProcessInput("big", 150000.0, 80000.0, 8.0, 45.0, FACES[:3])  # two refills of the 66 ml syringe
# G- and M-codes of Marlin 2.x's documentation (marlinfw.org/meta/gcode) that a syringe rig needs; M3/M5 need
# SPINDLE_FEATURE or LASER_FEATURE, everything else is in a stock EXTRUDERS 2 build.
MARLIN_DOCUMENTED = {"G1", "G4", "G92", "M3", "M5", "M42", "M83", "M92", "M106", "M107", "M201", "M203", "M204",
                     "M302", "M400", "M500", "T0", "T1"}
KLIPPER_COMMANDS = {"MANUAL_STEPPER", "SET_PIN", "G4", "M400", "LIQUIFAB_JET", "LIQUIFAB_UV_EXPOSE"}


def gcode(dialect: str, steps=(REFERENCE,), **table) -> str:
    rig = RigConfig.model_validate({**table, "firmware": {"dialect": dialect}})
    return program_gcode(plan_program(rig, list(steps)))


def codes(text: str) -> list[str]:
    return [line.split(";")[0].strip() for line in text.splitlines() if line.split(";")[0].strip()]


@pytest.mark.parametrize("steps", [(REFERENCE,), (BIG,)], ids=["reference", "refills"])
def test_marlin_program_uses_documented_codes_only(steps):
    lines = codes(gcode("marlin", steps))
    heads = {line.split()[0] for line in lines if not line.startswith("@")}
    assert heads <= MARLIN_DOCUMENTED, heads - MARLIN_DOCUMENTED
    for i, line in enumerate(lines):  # M42 and M3/M5 do not wait for queued moves: M400 first
        if line.split()[0] in ("M42", "M3", "M5"):
            assert lines[i - 1] == "M400", (i, line)
    assert all(re.fullmatch(r"G4 P\d+", line) for line in lines if line.startswith("G4"))
    first_move = next(i for i, line in enumerate(lines) if line.startswith("G1"))
    assert {"M302 P1", "M204 R10.0", "M83"} <= set(lines[:first_move])
    # operator steps are host commands after an M400, never M0 (ignored by Marlin without a display)
    assert [lines[i - 1] for i, line in enumerate(lines) if line.startswith("@pause")] == ["M400"] * len(steps)


def test_marlin_jets_pulse_their_own_pin_for_the_planned_time():
    lines = codes(gcode("marlin"))
    pins = RigConfig().puncture.jet_pins
    opened = [i for i, line in enumerate(lines) if re.fullmatch(r"M42 P\d+ S255", line) and
              int(line.split()[1][1:]) in pins]
    assert [int(lines[i].split()[1][1:]) for i in opened] == list(pins)  # membranes 0..5 = +x -x +y -y +z -z
    for i in opened:
        assert lines[i + 1:i + 4] == ["G4 P150", "M400", lines[i].replace("S255", "S0")]


def test_klipper_program_uses_klipper_commands_and_absolute_positions():
    text = gcode("klipper", (BIG,))
    lines = codes(text)
    assert {line.split()[0] for line in lines if not line.startswith("@")} <= KLIPPER_COMMANDS
    assert all(re.fullmatch(r"G4 P\d+", line) for line in lines if line.startswith("G4"))
    # MOVE is an absolute plunger position: after two refills (back to 0) the polymer pump ends at 150 ml - 2 x
    # the 100 mm stroke, in mm of plunger travel
    moves = [float(re.search(r"MOVE=([0-9.]+)", line)[1]) for line in lines if "STEPPER=polymer_syringe MOVE" in line]
    total_mm = round(150000.0 / (3.141592653589793 / 4 * 29.0**2) * 1600) / 1600
    assert moves[-1] == pytest.approx(total_mm - 200.0, abs=1e-5)
    assert moves.count(0.0) == 2 and max(moves) == pytest.approx(100.0)


def test_every_dialect_dispenses_the_same_steps_in_the_same_time_with_the_same_sections():
    texts = {d: gcode(d, (REFERENCE, BIG)) for d in ("liquifab", "marlin", "klipper")}
    parsed = {d: parse_program(t) for d, t in texts.items()}
    assert parsed["liquifab"].dispensed[-1] == parsed["marlin"].dispensed[-1] == parsed["klipper"].dispensed[-1]
    durations = {d: sum(p.durations_s) for d, p in parsed.items()}
    assert durations["marlin"] == pytest.approx(durations["liquifab"], abs=0.01)  # G4 P ms vs G4 S 2 decimals
    assert durations["klipper"] == pytest.approx(durations["liquifab"], rel=1e-4)  # SPEED printed to 5 decimals
    sections = {d: parse_rig(t) for d, t in texts.items()}  # the checker's comments survive in every dialect
    for d, (found, problems) in sections.items():
        assert not problems, d
        assert [(s.number, s.label, s.ports, [p for _, p in s.punctures]) for s in found] == [
            (1, "reference brick", [{"inlet": "+x#0", "inflation": "-x#0", "illumination": "+z#0"}], list(FACES)),
            (2, "big", [], list(FACES[:3])),
        ], d
    assert texts["liquifab"].count("M0 ") == texts["marlin"].count("@pause") == texts["klipper"].count("@pause")


def test_marlin_dialect_refuses_pins_ramps_uses(tmp_path):
    with pytest.raises(ValidationError) as info:
        RigConfig.model_validate({"firmware": {"dialect": "marlin"}, "syringe": {"refill_valve_pin": 8}})
    (message,) = validation_messages(info.value)
    assert message.startswith("rig: syringe.refill_valve_pin = 8: Marlin's M42 refuses pins RAMPS 1.4 uses itself")
    assert "choose a free pin 0-255" in message
    with pytest.raises(ValidationError, match=r"puncture.jet_pins\[1\] = 23: the same pin as puncture.jet_pins\[0\]"):
        RigConfig.model_validate({"firmware": {"dialect": "marlin"}, "puncture": {"jet_pins": [23, 23]}})
    RigConfig.model_validate({"syringe": {"refill_valve_pin": 8}})  # the LiquiFab firmware has no such rule
    with pytest.raises(ValidationError, match="dialect"):
        RigConfig.model_validate({"firmware": {"dialect": "reprap"}})


def test_too_few_jet_pins_for_the_membranes():
    rig = RigConfig.model_validate({"firmware": {"dialect": "klipper"}, "puncture": {"jet_klipper_pins": ["PA1"]}})
    with pytest.raises(RigError, match=r"rig.puncture.jet_klipper_pins: step 1 \(reference brick\) has 6 membranes"):
        plan_program(rig, [REFERENCE])


def test_firmware_gcode_per_dialect():
    for dialect, present, absent in (("liquifab", ["M771 T0 S0 L100.0000"], ["M302"]),
                                     ("marlin", ["M302 P1", "M204 R10.0", "M92 T1 E1600.0000"], ["M771"]),
                                     ("klipper", ["include klipper.cfg"], ["M92", "M500"])):
        rig = RigConfig.model_validate({"firmware": {"dialect": dialect}})
        text = marlin_preamble(rig, firmware_settings(rig))
        assert all(p in text for p in present) and not any(a in text for a in absent), dialect


def test_orbit_marlin_program_cools_with_the_stock_fan_codes():
    lines = codes(gcode("marlin", (REFERENCE,), preset="orbit"))
    assert lines.count("M106 S255") == 1 and lines.count("M107") == 1
    assert load_preset("orbit").firmware.dialect == "liquifab"

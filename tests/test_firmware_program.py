"""Process program, rig.md hand calculation, write_outputs."""

from __future__ import annotations

import math
import re

import pytest

from firmware_cfg import BrickProcessInput, RigConfig, RigError, plan_program, program_gcode, write_outputs
from firmware_cfg.config import load_preset
from firmware_cfg.report import OUTPUT_NAMES, run_sheet

FACES = ("+x#0", "-x#0", "+y#0", "-y#0", "+z#0", "-z#0")
# The reference brick (Fig. 6 of the seed paper: 60 ml of polymer); the inflation volume is a plausible
# stand-in (80 ml cavity) until the solver provides it.
REFERENCE = BrickProcessInput(
    label="reference brick",
    polymer_volume_mm3=60000.0,
    inflation_volume_mm3=80000.0,
    thickness_max_mm=8.0,
    cure_distance_mm=45.0,
    membranes=("-z#0", "+x#0", "-x#0", "+z#0", "+y#0", "-y#0"),
)


def rows(markdown: str, section: str) -> dict[str, str]:
    """The value column of the table rows under the heading that starts with ``section``."""
    part = markdown.split(f"## {section}", 1)[1].split("\n## ", 1)[0]
    out = {}
    for line in part.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[0] not in ("quantity", "---"):
            out[cells[0]] = cells[1]
    return out


def test_rig_md_numbers_match_a_hand_calculation(tmp_path):
    write_outputs(tmp_path, RigConfig(), [REFERENCE])
    md = (tmp_path / "rig.md").read_text()
    # Hand calculation for the lab-tank rig (values from firmware_cfg/rigs/lab-tank.toml).
    area_polymer = math.pi * 29.0**2 / 4  # 660.52 mm²
    area_infl = math.pi * 38.0**2 / 4  # 1134.11 mm²
    spmm = 200 * 16 / 2.0  # 1600 steps/mm
    fw = rows(md, "Firmware settings")
    assert float(fw["T0 polymer steps/mm"]) == pytest.approx(1600.0)
    assert float(fw["T0 polymer steps/ml"]) == pytest.approx(spmm * 1000 / area_polymer, abs=1e-4)
    assert float(fw["T0 polymer capacity"]) == pytest.approx(area_polymer * 100.0 / 1000, abs=1e-4)
    assert float(fw["T1 inflation capacity"]) == pytest.approx(area_infl * 120.0 / 1000, abs=1e-4)

    step = rows(md, "Step 1: reference brick")
    steps_poly = round(60000.0 / area_polymer * spmm)
    assert int(step["polymer motor steps"]) == steps_poly == 145340
    assert float(step["polymer plunger travel"]) == pytest.approx(steps_poly / spmm, abs=1e-4)
    assert float(step["polymer feed"]) == pytest.approx(20.0 * 1000 / area_polymer, abs=0.005)
    assert float(step["polymer time"]) == pytest.approx(60.0 / 20.0 * 60.0, abs=0.1)  # 60 ml at 20 ml/min
    assert int(step["polymer refills"]) == 0
    steps_infl = round(80000.0 / area_infl * spmm)
    assert int(step["inflation motor steps"]) == steps_infl
    assert float(step["inflation time"]) == pytest.approx(80.0 / 30.0 * 60.0, abs=0.1)
    assert step["puncture order"] == "+x#0, -x#0, +y#0, -y#0, +z#0, -z#0"
    # relaxation: tau = mu L / gamma = 1 Pa s * 0.090 m / 0.03 N/m = 3 s; wait max(60, 30 * 3) = 90 s
    assert float(step["visco-capillary time"]) == pytest.approx(3.0, abs=1e-3)
    assert float(step["relaxation wait"]) == pytest.approx(90.0)
    # UV: Cd = 1.25 * 8 = 10 mm; E = 8 exp(10 / 4) = 97.46 mJ/cm²; I = 50 (10/45)² = 2.469 mW/cm²
    dose = 8.0 * math.exp(10.0 / 4.0)
    irr = 50.0 * (10.0 / 45.0) ** 2
    assert float(step["cure depth"]) == pytest.approx(10.0)
    assert float(step["UV dose"]) == pytest.approx(dose, abs=1e-3)
    assert float(step["irradiance at cure distance"]) == pytest.approx(irr, abs=1e-4)
    assert float(step["UV exposure time"]) == pytest.approx(dose / irr, abs=0.005)  # 39.47 s
    assert int(step["UV stages"]) == 2  # 39.47 s > 20 s per stage
    assert float(step["UV stage length"]) == pytest.approx(dose / irr / 2, abs=0.005)
    assert step["active cooling"] == "off"
    tank = rows(md, "Tank preparation")
    assert float(tank["glycerol"]) + float(tank["water"]) == pytest.approx(1.1 * 40.0, abs=0.002)


def test_gcode_program_structure_and_volumes():
    prog = plan_program(RigConfig(), [REFERENCE])
    text = program_gcode(prog)
    code = [line.split(";")[0].strip() for line in text.splitlines() if line.split(";")[0].strip()]
    assert code[:2] == ["M92 T0 E1600.0000", "M203 T0 E2.0000"]
    punct = [c for c in code if c.startswith("M760")]
    assert punct == [f"M760 P{i} S150" for i in (1, 2, 4, 5, 3, 0)]  # +x -x +y -y +z -z of REFERENCE
    uv_on = [i for i, c in enumerate(code) if c.startswith("M3 ")]
    assert len(uv_on) == 2 and code[uv_on[0] + 1] == "G4 S19.74" and code[uv_on[0] + 2] == "M5"
    assert "M106" not in text  # immersion liquid convects: no cooling on Earth
    # the E moves on each tool add up to the solved volumes to the step
    tool, travel = None, {0: 0.0, 1: 0.0}
    for c in code:
        if re.fullmatch(r"T\d", c):
            tool = int(c[1])
        elif c.startswith("G1 E"):
            travel[tool] += float(c.split()[1][1:])
    assert round(travel[0] * 1600) == prog.dispensed_steps()[0] == 145340
    assert round(travel[1] * 1600) == prog.dispensed_steps()[1]


def test_orbit_program_cools_during_the_cure():
    prog = plan_program(load_preset("orbit"), [REFERENCE])
    text = program_gcode(prog)
    lines = [line.split(";")[0].strip() for line in text.splitlines()]
    first_uv = lines.index("M3 S255")
    assert "M106 S255" in lines[:first_uv] and "M107" in lines[first_uv:]
    assert prog.tank is None and "Tank preparation" not in run_sheet(prog)
    assert "Tank preparation" in run_sheet(plan_program(RigConfig(), [REFERENCE]))


def test_refills_are_planned_for_a_volume_larger_than_the_syringe():
    big = BrickProcessInput("big", 150000.0, 80000.0, 8.0, 45.0, FACES)
    prog = plan_program(RigConfig(), [big])
    text = program_gcode(prog)
    assert text.count("M42 P40 S255") == 2  # 150 ml from a 66 ml syringe: two refills
    assert prog.steps[0].polymer.refills == 2
    assert prog.dispensed_steps()[0] == round(150000.0 / (math.pi * 29.0**2 / 4) * 1600)
    # the plunger never leaves [0, stroke]
    pos = 0
    for c in prog.commands:
        if c.steps and c.tool == 0:
            pos += c.steps
            assert 0 <= pos <= 100 * 1600


def test_volume_beyond_the_syringe_without_refills_is_refused():
    rig = RigConfig.model_validate({"syringe": {"bore_mm": 25.231325, "allow_refill": False}})
    big = BrickProcessInput("big", 75000.0, 80000.0, 8.0, 45.0, FACES)
    with pytest.raises(RigError) as info:
        plan_program(rig, [big])
    assert str(info.value) == (
        "rig.syringe: polymer volume 75.0 ml exceeds the syringe capacity 50.0 ml and refills are disabled "
        "(rig.syringe.allow_refill = false)"
    )


def test_assembly_steps_are_sections_and_swaps_when_refill_is_disabled():
    rig = load_preset("orbit")  # polymer refills disabled, 105.8 ml syringe
    steps = [
        BrickProcessInput(f"brick (0,0,{k})", 60000.0, 80000.0, 8.0, 45.0, FACES[: 6 - k]) for k in range(3)
    ]
    prog = plan_program(rig, steps)
    text = program_gcode(prog)
    for k in range(3):
        assert f"; ==== step {k + 1}: brick (0,0,{k}) ====" in text
    assert sum(p.polymer.syringe_swaps for p in prog.steps) == 2
    assert text.count("M760") == 6 + 5 + 4


def test_bad_brick_input():
    with pytest.raises(RigError, match="thickness_max_mm"):
        plan_program(RigConfig(), [BrickProcessInput("b", 60000.0, 1.0, -1.0, 45.0, FACES)])
    with pytest.raises(RigError, match="at least one step"):
        plan_program(RigConfig(), [])


def test_write_outputs_is_deterministic(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    pa = write_outputs(a, RigConfig(), [REFERENCE])
    pb = write_outputs(b, RigConfig(), [REFERENCE])
    assert [p.name for p in pa] == list(OUTPUT_NAMES)
    for x, y in zip(pa, pb, strict=True):
        assert x.read_bytes() == y.read_bytes() and x.stat().st_size > 100

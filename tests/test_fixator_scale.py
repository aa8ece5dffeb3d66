"""Scale: the generator keeps its own wall rule on a 200 mm brick and says what to do when a part exceeds the
bed; a ring too narrow for the inlet gets an error whose suggested fixes work."""

from __future__ import annotations

import re

import pytest

from bricks import BrickSpec, Ring
from fixators import FixatorConfig, FixatorError, PrinterConfig
from fixators.testing import standin_liquid

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")


def _scaled(size: float, width: float) -> BrickSpec:
    return BrickSpec(size=size, volume=60000.0 * (size / 80.0) ** 3,
                     rings=[Ring(face=f, r_in=size / 4, r_out=size / 4 + width) for f in FACES])


@pytest.mark.slow
def test_200_mm_brick_walls_and_build_volume_message():
    import fixators

    spec = _scaled(200.0, 12.5)
    fixator = fixators.build_fixator(spec, standin_liquid(spec))
    for part in fixator.checks.parts:
        assert part.wall_ok, (part.name, part.wall_min_mm)  # issue 12 measured 0.05 mm on ring_px0 before
    too_big = [p for p in fixator.checks.problems if "does not fit the build volume in its print pose" in p]
    # lying flat, the z panels are 223 × 223 mm and the y panels 223 × 207 mm: over a 220 mm bed
    assert {p.split(":")[0] for p in too_big} == {"panel_py", "panel_my", "panel_pz", "panel_mz"}
    assert all("no shipped printer profile fits it" in p and "at least 223 × " in p and " × 8 mm" in p for p in too_big)
    assert set(fixator.checks.problems) == set(too_big)


def test_fitting_profiles_names_a_profile_that_fits():
    from fixators.build import _fitting_profiles

    assert _fitting_profiles((215.0, 215.0, 8.0)) == "it fits printer profile fdm"
    assert _fitting_profiles((100.0, 150.0, 240.0)) == "it fits printer profile fdm or sla"  # x and y may swap
    assert _fitting_profiles((215.0, 8.0, 215.0), upright=False) == "it fits printer profile fdm or sla"


@pytest.mark.parametrize("width", [2.5, 3.5, 4.0])
def test_narrow_inlet_ring_error_suggests_fixes_that_work(width):
    """Apply each suggested fix (as the message words it) and the layout passes the rule that failed."""
    from fixators.layout import plan_layout

    spec = _scaled(40.0, width)
    with pytest.raises(FixatorError) as error:
        plan_layout(spec, PrinterConfig().settings(), FixatorConfig())
    message = str(error.value)
    assert message.startswith("fixator.inlet_ring: ring +x#0 is ")
    fixes = message.split("fixes that work: ")[1].split("; or ")
    tried = 0
    for fix in fixes:
        printer, fixator = {}, {}
        channel = re.search(r"inlet_channel_diameter_mm (?:≤|=) ([\d.]+)", fix)
        wall = re.search(r"min_wall_mm ≤ ([\d.]+)", fix)
        if channel:
            fixator["inlet_channel_diameter_mm"] = float(channel.group(1))
        if wall:
            printer["min_wall_mm"] = float(wall.group(1))
        if not (channel or wall):
            assert fix.startswith("a ring ≥ ")
            wider = float(re.search(r"≥ ([\d.]+)", fix).group(1))
            plan_layout(_scaled(40.0, wider + 0.01), PrinterConfig().settings(), FixatorConfig())
        else:
            plan_layout(spec, PrinterConfig(**printer).settings(), FixatorConfig(**fixator))
        tried += 1
    assert tried == len(fixes) >= 2

"""Every validation rule of rings and bricks: a failing input and its exact message (field path + range)."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from bricks import BrickSpec, Face, Ring, SpecError
from bricks.errors import field_path, validation_messages
from bricks.units import ml_to_mm3, mm3_to_ml

GOOD_RING = {"face": "+x", "r_in": 20.0, "r_out": 25.0}


def brick(**changes):
    data = {"size": 80.0, "volume": 60000.0, "rings": [dict(GOOD_RING)]}
    data.update(changes)
    return data


def messages(data, prefix=("bricks", 2)) -> list[str]:
    with pytest.raises(ValidationError) as info:
        BrickSpec.model_validate(data)
    return validation_messages(info.value, prefix=prefix)


def ring(**changes):
    return brick(rings=[{**GOOD_RING, **changes}])


CASES = [
    # ring radii
    (ring(r_in=30.0), "bricks[2].rings[0].r_in: must be < r_out (25)"),
    (ring(r_in=25.0), "bricks[2].rings[0].r_in: must be < r_out (25)"),
    ({**brick(), "rings": [{"face": "+x", "r_in": 20.0}]}, "bricks[2].rings[0].r_out: required when r_in is given"),
    ({**brick(), "rings": [{"face": "+x", "r_out": 20.0}]}, "bricks[2].rings[0].r_in: required when r_out is given"),
    ({**brick(), "rings": [{"face": "+x"}]},
     "bricks[2].rings[0].r_out: required (give r_in and r_out, or r for the sheet model)"),
    (ring(r_in=0.0), "bricks[2].rings[0].r_in: Input should be greater than 0"),
    (ring(r_out=-5.0), "bricks[2].rings[0].r_out: Input should be greater than 0"),
    (ring(r_in=float("nan")), "bricks[2].rings[0].r_in: Input should be a finite number"),
    (ring(r_out=float("inf")), "bricks[2].rings[0].r_out: Input should be a finite number"),
    (ring(r_in=True), "bricks[2].rings[0].r_in: Input should be a valid number"),
    (ring(r_in="20"), "bricks[2].rings[0].r_in: Input should be a valid number"),
    (ring(r=0.0), "bricks[2].rings[0].r: Input should be greater than 0"),
    (ring(center=(float("nan"), 0.0)), "bricks[2].rings[0].center[0]: Input should be a finite number"),
    (ring(center=(0.0,)), "bricks[2].rings[0].center[1]: Field required"),
    (ring(face="+w"), "bricks[2].rings[0].face: Input should be '+x', '-x', '+y', '-y', '+z' or '-z'"),
    (ring(colour="red"), "bricks[2].rings[0].colour: unknown key (not allowed here)"),
    # ring placement
    (ring(r_in=35.0, r_out=40.0),
     "bricks[2].rings[0].r_out: ring reaches 40 mm from the face centre; must be ≤ 39 mm (size/2 − edge_margin)"),
    (ring(center=(20.0, 0.0)),
     "bricks[2].rings[0].r_out: ring reaches 45 mm from the face centre; must be ≤ 39 mm (size/2 − edge_margin)"),
    (brick(rings=[{"face": "+x", "center": (-12.0, 0.0), "r_in": 5.0, "r_out": 10.0},
                  {"face": "+x", "center": (8.0, 0.0), "r_in": 5.0, "r_out": 10.0}]),
     "bricks[2].rings[1].center: overlaps rings[0] on face +x (centre distance 20 mm; must be ≥ 21 mm = sum of radii "
     "+ edge_margin)"),
    # brick
    (brick(size=0.0), "bricks[2].size: Input should be greater than 0"),
    (brick(size=float("inf")), "bricks[2].size: Input should be a finite number"),
    (brick(size=True), "bricks[2].size: Input should be a valid number"),
    (brick(rings=[]), "bricks[2].rings: at least one ring is required"),
    (brick(rings=5), "bricks[2].rings: Input should be a valid tuple"),
    (brick(model="foam"), "bricks[2].model: Input should be 'shell' or 'sheet'"),
    (brick(edge_margin=-1.0), "bricks[2].edge_margin: Input should be greater than or equal to 0"),
    (brick(weight=3), "bricks[2].weight: unknown key (not allowed here)"),
    (brick(rings=[{"face": "+x", "r": 20.0}]),
     "bricks[2].rings[0].r_out: required for the shell model (r_in and r_out, mm)"),
    (brick(rings=[{**GOOD_RING, "r": 22.0}]), "bricks[2].rings[0].r: only for the sheet model; give r_in and r_out"),
    (brick(volume=None), "bricks[2].volume: required for the shell model (mm³, or closing | uniform | zero-pressure)"),
    (brick(volume=0), "bricks[2].volume: must be a finite number of mm³ > 0 (got 0)"),
    (brick(volume=float("nan")), "bricks[2].volume: must be a finite number of mm³ > 0 (got nan)"),
    (brick(volume="lots"),
     "bricks[2].volume: must be a number of mm³ > 0 or one of closing, uniform, zero-pressure (got 'lots')"),
    (brick(volume=True),
     "bricks[2].volume: must be a number of mm³ > 0 or one of closing, uniform, zero-pressure (got True)"),
    (brick(volume=512000.0), "bricks[2].volume: must be < size³ (512000 mm³)"),
    (brick(model="sheet", rings=[{"face": "+x", "r": 20.0}], volume="uniform"),
     "bricks[2].volume: 'uniform' applies to the shell model only (sheet: mm³, zero-pressure or none)"),
    (brick(model="sheet", rings=[{"face": "+x", "r": 20.0}], volume="closing"),
     "bricks[2].volume: 'closing' applies to the shell model only (sheet: mm³, zero-pressure or none)"),
]


@pytest.mark.parametrize(("data", "expected"), CASES, ids=[c[1].split(":")[0] + "|" + c[1][-24:] for c in CASES])
def test_rule_and_message(data, expected):
    assert expected in messages(data)


def test_several_problems_give_several_messages():
    found = messages(brick(size=-1.0, model="foam"), prefix=())
    assert found == ["size: Input should be greater than 0", "model: Input should be 'shell' or 'sheet'"]


def test_valid_bricks():
    spec = BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in Face])
    assert spec.rings[0].thickness == 5.0
    assert spec.faces_with_rings == tuple(Face)
    sheet = BrickSpec(size=80.0, model="sheet", rings=[Ring(face="+x", r=20.0), Ring(face="-x", r_in=18.0, r_out=22.0)])
    assert sheet.volume is None
    assert [r.pinning_radius for r in sheet.rings] == [20.0, 20.0]
    # Exactly at the limits: reach = size/2 − edge_margin; ring distance = sum of radii + edge_margin.
    BrickSpec(size=80.0, volume=1.0, rings=[Ring(face="+x", r_in=38.0, r_out=39.0)])
    BrickSpec(size=80.0, volume=1.0, rings=[Ring(face="+x", center=(-10.5, 0), r_in=5, r_out=10),
                                            Ring(face="+x", center=(10.5, 0), r_in=5, r_out=10)])
    BrickSpec(size=80.0, volume=1.0, edge_margin=0.0, rings=[Ring(face="+x", r_in=39.0, r_out=40.0)])


def test_specs_are_frozen_and_compare_by_content():
    spec = BrickSpec.model_validate(brick())
    with pytest.raises(ValidationError):
        spec.size = 10.0  # type: ignore[misc]
    east, west = Ring(face="+x", r_in=20, r_out=25), Ring(face="-x", r_in=20, r_out=25)
    reordered = BrickSpec(size=80.0, volume=60000.0, rings=[west, east])
    same = BrickSpec(size=80.0, volume=60000.0, rings=[east, west])
    assert reordered == same and hash(reordered) == hash(same)


def test_ring_geometries_labels_and_points():
    spec = BrickSpec(size=80.0, volume=1.0, rings=[Ring(face="+y", center=(-18, 0), r_in=10, r_out=14),
                                                   Ring(face="+y", center=(18, 0), r_in=10, r_out=14)])
    geometries = spec.ring_geometries()
    assert [g.label for g in geometries] == ["+y#0", "+y#1"]
    assert geometries[0].center == (0.0, 40.0, -18.0)
    assert geometries[1].normal == (0, 1, 0)


def test_field_path_and_spec_error():
    assert field_path(("bricks", 2, "rings", 0, "r_in")) == "bricks[2].rings[0].r_in"
    assert field_path(()) == ""
    error = SpecError("bricks[1].size", "must be > 0")
    assert str(error) == "bricks[1].size: must be > 0" and isinstance(error, ValueError)
    assert str(SpecError("", "no field")) == "no field"


def test_units():
    assert ml_to_mm3(60) == 60000.0
    assert mm3_to_ml(60000) == 60.0

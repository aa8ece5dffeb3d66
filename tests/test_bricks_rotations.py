"""The cube symmetry group: 24 rotations, 24 mirrors, closure, inverses, and the canonical form of a brick."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bricks import ROTATIONS, BrickSpec, CubeRotation, Face, Ring
from bricks.rotations import IDENTITY, MIRRORS
from tests.conftest import brick_specs


def test_24_distinct_rotations_and_24_mirrors():
    assert len(ROTATIONS) == 24 and len(set(ROTATIONS)) == 24
    assert len(MIRRORS) == 24 and len(set(MIRRORS)) == 24
    assert not set(ROTATIONS) & set(MIRRORS)
    assert IDENTITY in ROTATIONS
    assert all(not r.is_mirror for r in ROTATIONS) and all(m.is_mirror for m in MIRRORS)


def test_rotations_are_closed_under_composition():
    group = set(ROTATIONS)
    for a, b in itertools.product(ROTATIONS, repeat=2):
        assert a @ b in group


def test_mirrors_compose_like_a_coset():
    rotations = set(ROTATIONS)
    for a, b in itertools.product(MIRRORS[:6], MIRRORS):
        assert a @ b in rotations
    for a, b in itertools.product(ROTATIONS[:6], MIRRORS):
        assert a @ b in set(MIRRORS)


@pytest.mark.parametrize("rotation", ROTATIONS + MIRRORS)
def test_inverse(rotation):
    assert rotation @ rotation.inverse() == IDENTITY
    assert rotation.inverse() @ rotation == IDENTITY


def test_composition_order():
    a = CubeRotation.about_axis("z", 1)
    b = CubeRotation.about_axis("x", 1)
    point = (1.0, 2.0, 3.0)
    assert (a @ b).apply(point) == a.apply(b.apply(point))
    assert a @ b != b @ a


def test_quarter_turns_are_right_handed():
    assert CubeRotation.about_axis("z", 1).apply((1.0, 0.0, 0.0)) == (0.0, 1.0, 0.0)
    assert CubeRotation.about_axis("x", 1).apply((0.0, 1.0, 0.0)) == (0.0, 0.0, 1.0)
    assert CubeRotation.about_axis("y", 1).apply((0.0, 0.0, 1.0)) == (1.0, 0.0, 0.0)
    for axis in "xyz":
        quarter = CubeRotation.about_axis(axis, 1)
        assert quarter @ quarter @ quarter @ quarter == IDENTITY
        assert CubeRotation.about_axis(axis, 4) == IDENTITY
        assert CubeRotation.about_axis(axis, -1) == quarter.inverse()


def test_quarter_turns_generate_the_group():
    generators = [CubeRotation.about_axis("x", 1), CubeRotation.about_axis("z", 1)]
    group = {IDENTITY}
    while True:
        grown = group | {g @ r for g in generators for r in group}
        if grown == group:
            break
        group = grown
    assert group == set(ROTATIONS)


def test_not_a_signed_permutation():
    with pytest.raises(ValueError, match="not a signed permutation matrix"):
        CubeRotation(((1, 0, 0), (1, 0, 0), (0, 0, 1)))
    with pytest.raises(ValueError, match="not a signed permutation matrix"):
        CubeRotation(((2, 0, 0), (0, 1, 0), (0, 0, 1)))


@pytest.mark.parametrize("rotation", ROTATIONS + MIRRORS)
def test_faces_map_to_faces_bijectively(rotation):
    images = [rotation.face(f) for f in Face]
    assert sorted(images, key=lambda f: f.index) == list(Face)
    for face in Face:
        assert rotation.face(face.opposite) == rotation.face(face).opposite


def test_ring_carried_to_the_right_face_and_point():
    size = 80.0
    ring = Ring(face="+x", center=(5.0, 7.0), r_in=10.0, r_out=12.0)
    quarter = CubeRotation.about_axis("z", 1)  # +x → +y
    moved = ring.rotated(quarter, size)
    assert moved.face == Face.PY
    assert moved.face.point(moved.center, size) == quarter.apply(ring.face.point(ring.center, size))
    assert (moved.r_in, moved.r_out) == (10.0, 12.0)
    # +x point (40, 5, 7) → (-5, 40, 7) on +y, whose frame is u = +z, v = +x.
    assert moved.center == (7.0, -5.0)


@given(brick_specs(), st.sampled_from(ROTATIONS + MIRRORS))
def test_rotating_a_brick_keeps_every_ring_point(spec, rotation):
    rotated = spec.rotated(rotation)
    before = sorted(rotation.apply(g.center) for g in spec.ring_geometries())
    after = sorted(g.center for g in rotated.ring_geometries())
    assert before == after  # integer centres: exact
    assert rotated.rotated(rotation.inverse()) == spec


@settings(max_examples=25)  # 25 specs × 24 rotations × 24 candidates each
@given(brick_specs())
def test_canonical_form_is_invariant_under_all_24_rotations(spec):
    canonical, rotation = spec.canonical()
    assert spec.rotated(rotation) == canonical
    for other in ROTATIONS:
        assert spec.rotated(other).canonical()[0] == canonical


@given(brick_specs())
def test_canonical_form_is_a_valid_brick_of_the_same_kind(spec):
    canonical, _ = spec.canonical()
    BrickSpec.model_validate(canonical.model_dump())
    assert (canonical.size, canonical.model, canonical.volume) == (spec.size, spec.model, spec.volume)
    assert sorted(len(canonical.rings_on(f)) for f in Face) == sorted(len(spec.rings_on(f)) for f in Face)


def test_different_bricks_have_different_canonical_forms():
    one = BrickSpec(size=80, volume=1000.0, rings=[Ring(face="+x", r_in=10, r_out=12), Ring(face="-x", r_in=10, r_out=12)])
    two = BrickSpec(size=80, volume=1000.0, rings=[Ring(face="+x", r_in=10, r_out=12), Ring(face="+y", r_in=10, r_out=12)])
    assert one.canonical()[0] != two.canonical()[0]


def test_a_chiral_brick_and_its_mirror_image_differ_under_rotations():
    # Three rings off-centre on three adjacent faces, arranged with a handedness.
    spec = BrickSpec(size=80, volume=1000.0, rings=[
        Ring(face="+x", center=(10.0, 0.0), r_in=5, r_out=6),
        Ring(face="+y", center=(10.0, 0.0), r_in=5, r_out=6),
        Ring(face="+z", center=(10.0, 0.0), r_in=5, r_out=6)])
    mirror = spec.rotated(MIRRORS[0])
    canonical = spec.canonical()[0]
    assert all(mirror.rotated(r) != canonical for r in ROTATIONS)


def test_ring_labels_follow_the_rings_through_every_rotation():
    """Labels count rings per face in order, and ``rotated`` sorts rings: the label map must name the same
    physical ring (same centre in 3D, same radii) on both sides, also with two rings on one face."""
    from bricks import BrickSpec, Ring
    from bricks.rotations import ROTATIONS

    spec = BrickSpec(size=80.0, volume=6e4, rings=[Ring(face="+z", center=(-15.0, 0.0), r_in=5.0, r_out=8.0),
                                                   Ring(face="+z", center=(12.0, 3.0), r_in=6.0, r_out=9.0),
                                                   Ring(face="-x", r_in=20.0, r_out=25.0)])
    before = {g.label: g for g in spec.ring_geometries()}
    for rotation in ROTATIONS:
        after = {g.label: g for g in spec.rotated(rotation).ring_geometries()}
        labels = spec.ring_labels_rotated(rotation)
        assert sorted(labels) == sorted(before) and sorted(labels.values()) == sorted(after)
        for old, new in labels.items():
            a, b = before[old], after[new]
            assert b.face == rotation.face(a.face) and (a.r_in, a.r_out) == (b.r_in, b.r_out)
            assert max(abs(x - y) for x, y in zip(rotation.apply(a.center), b.center, strict=True)) < 1e-9

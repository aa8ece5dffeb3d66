"""Face frames: right-handed, documented, invertible; mirrored coordinates on shared faces."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bricks import Face


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@pytest.mark.parametrize("face", list(Face))
def test_frames_are_right_handed(face):
    assert cross(face.u_axis, face.v_axis) == face.normal
    assert sum(abs(c) for c in face.normal) == 1


# The table in bricks/faces.py and README.md.
FRAME_TABLE = {
    "+x": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "-x": ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    "+y": ((0, 1, 0), (0, 0, 1), (1, 0, 0)),
    "-y": ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    "+z": ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
    "-z": ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
}


@pytest.mark.parametrize("name", FRAME_TABLE)
def test_frames_match_the_documented_table(name):
    face = Face(name)
    assert (face.normal, face.u_axis, face.v_axis) == FRAME_TABLE[name]


def test_opposite_and_from_normal():
    assert {f: f.opposite for f in Face} == {Face.PX: Face.NX, Face.NX: Face.PX, Face.PY: Face.NY, Face.NY: Face.PY,
                                            Face.PZ: Face.NZ, Face.NZ: Face.PZ}
    for face in Face:
        assert Face.from_normal(face.normal) is face
    with pytest.raises(ValueError, match="not a signed unit axis"):
        Face.from_normal((0, 0, 0))


def test_face_order_and_index():
    assert [f.value for f in Face] == ["+x", "-x", "+y", "-y", "+z", "-z"]
    assert [f.index for f in Face] == list(range(6))


def test_point_examples():
    assert Face("+x").point((3.0, 4.0), size=80.0) == (40.0, 3.0, 4.0)
    assert Face("-z").point((3.0, 4.0), size=80.0) == (4.0, 3.0, -40.0)


coordinate = st.floats(-30, 30, allow_nan=False)


@given(st.sampled_from(list(Face)), coordinate, coordinate)
def test_uv_inverts_point(face, u, v):
    point = face.point((u, v), 80.0)
    assert face.uv(point) == pytest.approx((u, v))
    assert sum(p * n for p, n in zip(point, face.normal, strict=True)) == pytest.approx(40.0)


@given(st.sampled_from(list(Face)), coordinate, coordinate)
def test_mirrored_uv_is_the_same_physical_point(face, u, v):
    size = 80.0
    mirrored = face.mirrored_uv((u, v))
    here = face.point((u, v), size)
    # The neighbour sits one cell along the normal; its touching face is the opposite one.
    there = tuple(p + n * size for p, n in zip(face.opposite.point(mirrored, size), face.normal, strict=True))
    assert there == pytest.approx(here)
    assert face.opposite.mirrored_uv(mirrored) == pytest.approx((u, v))


@pytest.mark.parametrize("face", list(Face))
def test_mirrored_uv_swaps_u_and_v(face):
    assert face.mirrored_uv((3.0, 4.0)) == (4.0, 3.0)

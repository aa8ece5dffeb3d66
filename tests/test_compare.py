"""Scan comparison on fast synthetic bodies (the stand-in liquid): alignment, deviation, pinning circles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bricks import BrickSpec, Ring
from fixators.testing import standin_liquid
from liquifab.report import compare as C
from liquifab.report.model import from_result
from solver.result import OUTER

# tolerances stated in liquifab/report/README.md
ROTATION_TOL_DEG = 0.1
TRANSLATION_TOL_MM = 0.05


def _asymmetric_model():
    rings = [Ring(face="+x", r_in=20.0, r_out=25.0), Ring(face="-x", center=(5.0, -3.0), r_in=12.0, r_out=16.0),
             Ring(face="+y", r_in=16.0, r_out=21.0), Ring(face="+z", r_in=18.0, r_out=24.0),
             Ring(face="-z", r_in=14.0, r_out=18.0)]
    spec = BrickSpec(size=80.0, volume=60000.0, rings=rings)
    return spec, from_result(standin_liquid(spec, segments=64), "asymmetric")


@pytest.fixture(scope="module")
def asymmetric():
    return _asymmetric_model()


def _rotation(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return C._rotation_from_vector(axis * math.radians(degrees))


def _angle_deg(R):
    return math.degrees(math.acos(np.clip((np.trace(R) - 1) / 2, -1, 1)))


def test_cube_rotations_are_the_24_proper_ones():
    rotations = C.cube_rotations()
    assert len(rotations) == 24
    assert len({tuple(np.round(R, 6).ravel()) for R in rotations}) == 24
    for R in rotations:
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(rotations[0], np.eye(3))


def test_pinning_circles_of_the_standin_are_the_outer_ring_circles(asymmetric):
    spec, model = asymmetric
    circles = model.pinning_circles()
    assert len(circles) == len(spec.rings)
    radii = sorted(float(np.linalg.norm(model.vertices[c] - model.vertices[c].mean(axis=0), axis=1).mean())
                   for c in circles)
    assert radii == pytest.approx(sorted(r.r_out for r in spec.rings), abs=0.05)


@pytest.mark.parametrize("axis, degrees, shift", [((1, 2, 3), 130.0, (12.0, -7.0, 30.0)),
                                                   ((-0.3, 1.0, 0.2), 35.0, (-4.0, 2.0, 1.5))])
def test_rigid_motion_of_an_asymmetric_body_is_recovered(asymmetric, axis, degrees, shift):
    _, model = asymmetric
    F = model.liquid_faces
    used = np.unique(F)
    rng = np.random.default_rng(3)
    V = model.vertices + rng.normal(0.0, 0.02, model.vertices.shape)
    R_m = _rotation(axis, degrees)
    scan = V @ R_m.T + np.array(shift)
    result = C.compare(scan[used], np.searchsorted(used, F), model)
    a = result.alignment
    residual_R = a.rotation @ R_m  # scan → model undoes the motion: identity (no symmetry to hide behind)
    residual_t = a.rotation @ np.array(shift) + a.translation
    assert _angle_deg(residual_R) < ROTATION_TOL_DEG, a.start
    assert np.linalg.norm(residual_t) < TRANSLATION_TOL_MM
    ext = result.stats["external_surface"]
    assert ext["max_abs_mm"] < 0.15  # noise of 0.02 mm per coordinate, nothing else
    assert len(result.circles) == 5 and max(c["max_abs_mm"] for c in result.circles) < 0.15
    assert "warning" not in result.stats and result.stats["coverage_of_outer_surface"] > 0.95


def test_a_local_bump_is_measured_and_does_not_pull_the_fit(asymmetric):
    _, model = asymmetric
    F = model.liquid_faces
    used = np.unique(F)
    normals = C._vertex_normals(model.vertices, F)
    outer = np.unique(model.faces[model.labels == OUTER])
    direction = np.array([1.0, -1.0, 1.0]) / math.sqrt(3)
    centre = model.vertices[outer[np.argmax(model.vertices[outer] @ direction
                                            / np.linalg.norm(model.vertices[outer], axis=1))]]
    bump = 2.0 * np.exp(-np.sum((model.vertices - centre) ** 2, axis=1) / (2 * 5.0**2))
    V = model.vertices + bump[:, None] * normals
    R_m = _rotation((0.2, 0.1, 1.0), 60.0)
    result = C.compare(V[used] @ R_m.T + [3.0, 4.0, 5.0], np.searchsorted(used, F), model)
    assert _angle_deg(result.alignment.rotation @ R_m) < ROTATION_TOL_DEG
    ext = result.stats["external_surface"]
    # truth: the displaced points' distance to the model in the model's own frame (before the rigid motion);
    # the stand-in's creases make that differ from the bump height, the registration must not change it
    truth, _, _ = C.point_surface_distance(V[used], model.vertices, F)
    assert bump[used].max() > 1.9 and truth.max() > 1.0
    assert ext["max_abs_mm"] == pytest.approx(truth.max(), abs=0.05)
    assert ext["max_signed_mm"] > 0  # pushed out of the liquid
    assert np.linalg.norm(np.array(ext["max_at_mm"]) - centre) < 3.0


def test_scan_of_another_shape_is_flagged():
    import trimesh

    _, model = _asymmetric_model()
    blob = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    blob.apply_scale((30.0, 20.0, 10.0))
    result = C.compare(np.asarray(blob.vertices) * 1.0, np.asarray(blob.faces), model)
    assert "warning" in result.stats


def test_load_scan_errors(tmp_path):
    with pytest.raises(ValueError, match="no such scan"):
        C.load_scan(tmp_path / "missing.stl")
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"solid nothing\nendsolid nothing\n")
    with pytest.raises(ValueError, match="scan"):
        C.load_scan(bad)


def test_too_small_scan_is_rejected(asymmetric):
    _, model = asymmetric
    with pytest.raises(ValueError, match="too few"):
        C.compare(np.zeros((3, 3)), np.array([[0, 1, 2]]), model)

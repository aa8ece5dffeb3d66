"""The same brick in any orientation gives the same answer (issue 13, item 1).

``liquifab.solving.solve_brick`` meshes and solves a brick in its canonical frame under all 48 cube maps
(24 rotations, 24 mirrors) and carries the result back, so a rotated or mirrored copy gets the same area,
H, volume, walls and verdict, with its surface in its own frame. The first level is the coarse mesh only
(the check is about frames, not accuracy; ``tests/test_solver_starts.py`` checks the answer against Surface
Evolver).
"""

from __future__ import annotations

import numpy as np
import pytest

from bricks import BrickSpec, Ring
from bricks.rotations import IDENTITY, MIRRORS, ROTATIONS
from liquifab.project import load_project
from liquifab.solving import canonical_frame, solve_brick
from solver import OUTER, WETTED, SolverSettings
from tests.conftest import EXAMPLES

FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
ISSUE_RADII = ((23.3, 27.2), (14.3, 20.2), (15.5, 20.5), (16.3, 22.0), (12.0, 17.3), (21.6, 29.7))
COARSE = SolverSettings(edge_length_mm=8.0, tolerance=1e-2)
"""The first level only (coarse edge: 1.6 × the thinnest ring)."""
SAME_RTOL = 1e-6
"""Issue 13: every orientation agrees to 1e-6 relative (solved in one frame, they agree to round-off of the
rotation: measured 0)."""
ON_CIRCLE_ATOL_MM = 1e-9
"""A pinned vertex of the returned surface lies on its ring's circle in the caller's frame (placed exactly,
then carried by a signed permutation: round-off only)."""


def issue_brick() -> BrickSpec:
    return BrickSpec(size=80.0, volume=63800.0, rings=[Ring(face=f, r_in=a, r_out=b)
                                                       for f, (a, b) in zip(FACES, ISSUE_RADII)])


def asymmetric_example() -> BrickSpec:
    return load_project(EXAMPLES / "asymmetric-brick.toml").bricks[0].spec


def two_off_centre() -> BrickSpec:
    """Two rings on +x and off-centre rings elsewhere: no cube map fixes it, and every ring is at least 5 mm
    wide, so its first level has the 8 mm edge (a cheap solve)."""
    rings = [Ring(face="+x", center=(18.0, 3.0), r_in=9.0, r_out=14.0),
             Ring(face="+x", center=(-18.0, 0.0), r_in=8.0, r_out=14.0),
             Ring(face="-x", r_in=20.0, r_out=25.0), Ring(face="+y", center=(3.0, -2.0), r_in=18.0, r_out=23.0),
             Ring(face="-y", center=(4.0, -2.0), r_in=17.0, r_out=22.0), Ring(face="+z", r_in=20.0, r_out=25.0),
             Ring(face="-z", r_in=19.0, r_out=25.0)]
    return BrickSpec(size=80.0, volume=60000.0, rings=rings)


@pytest.mark.parametrize("make", [issue_brick, asymmetric_example, two_off_centre])
def test_every_cube_map_of_a_brick_has_one_canonical_frame(make):
    spec = make()
    canonical, cube_map = canonical_frame(spec)
    assert spec.rotated(cube_map) == canonical
    for m in (*ROTATIONS, *MIRRORS):
        copy = spec.rotated(m)
        assert canonical_frame(copy)[0] == canonical, m
    # the bricks are asymmetric: their 48 images are 48 different specs, so the check above is not vacuous
    assert len({spec.rotated(m) for m in (*ROTATIONS, *MIRRORS)}) == 48


def _rim_off_circles(result, spec: BrickSpec) -> float:
    """Largest distance of an outer-rim vertex (outer surface against a wetted annulus) from the nearest
    r_out circle of ``spec`` in ``spec``'s frame, mm."""
    outer = np.unique(result.faces[result.face_labels == OUTER])
    wetted = np.unique(result.faces[result.face_labels == WETTED])
    points = result.vertices[np.intersect1d(outer, wetted)]
    distances = []
    for ring in spec.ring_geometries():
        c, n = np.asarray(ring.center), np.asarray(ring.normal)
        along = (points - c) @ n
        radial = np.linalg.norm((points - c) - np.outer(along, n), axis=1)
        distances.append(np.hypot(radial - ring.r_out, along))
    return float(np.min(distances, axis=0).max())


@pytest.mark.parametrize(("make", "first", "second"), [
    (issue_brick, IDENTITY, MIRRORS[11]),
    (two_off_centre, ROTATIONS[7], MIRRORS[2]),
], ids=["issue-brick", "two-off-centre"])
def test_rotated_and_mirrored_copies_solve_alike(make, first, second):
    spec = make()
    results = []
    for m in (first, second):
        copy = spec.rotated(m)
        result = solve_brick(copy, COARSE)
        assert _rim_off_circles(result, copy) <= ON_CIRCLE_ATOL_MM  # the surface is in the copy's own frame
        results.append(result)
    a, b = results
    assert a.converged and b.converged, (a.reason, b.reason)
    for name in ("area", "mean_curvature", "volume", "thickness_min", "thickness_max", "area_outer", "area_inner"):
        assert getattr(b, name) == pytest.approx(getattr(a, name), rel=SAME_RTOL), name
    assert a.stable == b.stable
    assert a.reason == b.reason

"""Scale invariance (benchmarks.md, "Scale"): the same problem in mm and in m gives the same answer up to
round-off: areas ×1e-6, volumes ×1e-9, H ×1e3 — a solver with an absolute tolerance somewhere fails here."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bricks import BrickSpec, Ring
from liquifab.solving import brick_problem
from solver import shapes, solve

SCALE_RTOL = 1e-9
"""Relative disagreement allowed between the mm and the m solve (round-off accumulates over the
iterations; measured ~1e-14)."""
MM_TO_M = 1e-3


def _assert_same(mm, m, size_mm: float):
    assert mm.converged == m.converged, (mm.reason, m.reason)
    assert mm.iterations == m.iterations
    assert m.area / MM_TO_M**2 == pytest.approx(mm.area, rel=SCALE_RTOL)
    assert m.volume / MM_TO_M**3 == pytest.approx(mm.volume, rel=SCALE_RTOL)
    assert m.mean_curvature * MM_TO_M == pytest.approx(mm.mean_curvature, rel=SCALE_RTOL, abs=SCALE_RTOL / size_mm)
    assert np.abs(m.vertices / MM_TO_M - mm.vertices).max() <= SCALE_RTOL * size_mm
    assert mm.stable == m.stable


def test_bridge_in_mm_and_in_m():
    problem = shapes.liquid_bridge(radius=10.0, length=20.0, volume=7539.823, edge=3.5)
    mm = solve(problem, levels=2)
    m = solve(problem.scaled(MM_TO_M), levels=2)
    assert len(mm.levels) == len(m.levels) >= 2
    _assert_same(mm, m, 20.0)


@pytest.mark.slow
def test_coarse_brick_in_mm_and_in_m():
    spec = BrickSpec(size=80.0, volume=60000.0,
                     rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    problem = replace(brick_problem(spec), volume=60000.0)
    mm = solve(problem, levels=1)
    m = solve(problem.scaled(MM_TO_M), levels=1)
    assert mm.converged, mm.reason
    _assert_same(mm, m, 80.0)
    assert m.thickness_min / MM_TO_M == pytest.approx(mm.thickness_min, rel=SCALE_RTOL)

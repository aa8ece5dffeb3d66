"""Richardson extrapolation of an O(h²) quantity on meshes whose edge length halves from level to level.

Our solver (:func:`solver.solve.solve`) and the Surface Evolver bridge (:func:`solver.evolver.run_evolver`)
both refine by midpoint subdivision, so a level's area (or multiplier) converges as ``q(h) = q* + c h²``
and two levels give ``q* ≈ q_fine + (q_fine - q_coarse) / 3``::

    >>> extrapolate_pair(5.9, 5.98)
    6.006666666666667
    >>> estimate, error = extrapolate([5.6, 5.9, 5.98])
    >>> round(estimate, 6), round(error, 6)
    (6.006667, 0.006667)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

ORDER = 2
"""Convergence order in the edge length h: the solvers' area and multiplier converge as h²."""
DIVISOR = 2.0**ORDER - 1.0
"""``2^ORDER - 1`` = 3: with h halved per level, ``q* - q_fine = (q_fine - q_coarse) / DIVISOR``."""


def extrapolate_pair(coarse: float, fine: float) -> float:
    """The extrapolated value from two consecutive levels: ``fine + (fine - coarse) / 3``."""
    return fine + (fine - coarse) / DIVISOR


def pair_error(coarse: float, fine: float) -> float:
    """The error estimate of the finer of two consecutive levels: ``|fine - coarse| / 3`` (what the
    extrapolation adds), e.g. ``pair_error(5.9, 5.98)`` ≈ 0.0267."""
    return abs(fine - coarse) / DIVISOR


def extrapolate(values: Sequence[float]) -> tuple[float, float]:
    """(estimate, error estimate) from the per-level values, coarsest first.

    The estimate extrapolates the last two levels; its error estimate is the change from the previous
    pair's extrapolation when there are three levels or more, else :func:`pair_error` (``inf`` for a
    single level, which is returned unchanged): ``extrapolate([5.9, 5.98])`` → ``(6.00667, 0.02667)``.
    """
    if len(values) == 1:
        return values[0], math.inf
    fine, coarse = values[-1], values[-2]
    estimate = extrapolate_pair(coarse, fine)
    if len(values) >= 3:
        previous = extrapolate_pair(values[-3], coarse)
        return estimate, abs(estimate - previous)
    return estimate, pair_error(coarse, fine)

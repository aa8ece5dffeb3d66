"""Solve each brick configuration once: the canonical form is solved, every copy gets it rotated into place."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from bricks.rotations import IDENTITY, CubeRotation
from bricks.spec import BrickSpec
from solver.result import SolveResult


def rotate_solution(result: SolveResult, rotation: CubeRotation) -> SolveResult:
    """``result`` carried by a cube map: vertices through the matrix; a mirror also flips face orientation so
    faces stay oriented outward from the liquid. Per-vertex and per-face data keep their order."""
    if rotation == IDENTITY:
        return result
    matrix = np.array(rotation.matrix, dtype=float)
    vertices = np.asarray(result.vertices, dtype=float) @ matrix.T
    faces = np.asarray(result.faces)
    if rotation.is_mirror:
        faces = faces[:, ::-1].copy()
    return dataclasses.replace(result, vertices=vertices + 0.0, faces=faces)


class SolutionCache:
    """The single place that deduplicates solves.

    ``get(spec)`` computes ``spec.canonical() -> (canonical, rotation)`` with ``spec.rotated(rotation) ==
    canonical``, solves ``canonical`` once (``solve(canonical)``) and returns the solution in ``spec``'s own
    frame (``rotation.inverse()`` applied). ``solves`` counts distinct solves, ``hits`` the answers served
    from the cache. Bricks equal up to a cube rotation cost one solve.
    """

    def __init__(self, solve: Callable[[BrickSpec], SolveResult]):
        self._solve = solve
        self._canonical: dict[BrickSpec, tuple[BrickSpec, CubeRotation]] = {}
        self._solutions: dict[BrickSpec, SolveResult] = {}
        self._rotated: dict[tuple[BrickSpec, CubeRotation], SolveResult] = {}
        self.solves = 0
        self.hits = 0

    def canonical(self, spec: BrickSpec) -> tuple[BrickSpec, CubeRotation]:
        """``spec.canonical()``, memoised."""
        if spec not in self._canonical:
            self._canonical[spec] = spec.canonical()
        return self._canonical[spec]

    def canonical_solution(self, spec: BrickSpec) -> SolveResult:
        """The solution of ``spec``'s canonical form (in the canonical frame), solving it if needed."""
        canon, _ = self.canonical(spec)
        if canon in self._solutions:
            self.hits += 1
        else:
            self._solutions[canon] = self._solve(canon)
            self.solves += 1
        return self._solutions[canon]

    def get(self, spec: BrickSpec) -> SolveResult:
        """The solution of ``spec`` in its own frame."""
        canon, rotation = self.canonical(spec)
        solution = self.canonical_solution(spec)
        key = (canon, rotation)
        if key not in self._rotated:
            self._rotated[key] = rotate_solution(solution, rotation.inverse())
        return self._rotated[key]

    def __len__(self) -> int:
        return len(self._solutions)

    @property
    def distinct(self) -> tuple[BrickSpec, ...]:
        """The canonical specs solved so far, in solve order."""
        return tuple(self._solutions)

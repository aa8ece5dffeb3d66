"""Per-step collision check: the step's fixator must not overlap the bricks already cured.

The fixator variant of a step (holding only the step's free-face rings) comes from an injected
``fixator_builder(placement, solution, held_faces) -> list of trimesh meshes`` in the brick's own frame
(the cube centred on the origin). Cured bricks are their liquid bodies translated to ``position · L``. The
overlap volume is the volume of the manifold3d intersection. Without a builder nothing is claimed: the
report says the check was not run.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from assembly.planner import Plan
from bricks.faces import Face
from solver.result import SolveResult


@dataclass(frozen=True)
class Overlap:
    part: int          # index of the fixator part (mesh) in the builder's list
    brick: str         # the cured brick it overlaps
    volume: float      # mm³


@dataclass(frozen=True)
class StepCollision:
    step: int
    brick: str
    checked: bool
    overlap_volume: float                 # mm³, summed over parts and cured bricks
    overlaps: tuple[Overlap, ...] = ()
    parts: int = 0
    cured_checked: int = 0                # cured bricks near enough to be tested
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.checked and not self.overlaps


@dataclass(frozen=True)
class CollisionReport:
    checked: bool
    steps: tuple[StepCollision, ...]
    tolerance_mm3: float
    message: str

    @property
    def ok(self) -> bool:
        """True only if every step was checked and none overlaps (an unchecked report is not ok)."""
        return self.checked and all(s.ok for s in self.steps)

    @property
    def colliding(self) -> tuple[StepCollision, ...]:
        return tuple(s for s in self.steps if s.overlaps)

    def to_dict(self) -> dict:
        return {"checked": self.checked, "ok": self.ok, "tolerance_mm3": self.tolerance_mm3, "message": self.message,
                "steps": [{"step": s.step, "brick": s.brick, "checked": s.checked,
                           "overlap_volume_mm3": round(s.overlap_volume, 6), "parts": s.parts,
                           "cured_checked": s.cured_checked, "message": s.message,
                           "overlaps": [{"part": o.part, "brick": o.brick, "volume_mm3": round(o.volume, 6)}
                                        for o in s.overlaps]} for s in self.steps]}


FixatorBuilder = Callable[[object, SolveResult, tuple[Face, ...]], Sequence]


def solution_for(solutions, placement) -> SolveResult | None:
    """A brick's solution from a ``{name: SolveResult}`` mapping or anything with ``.get(spec)`` (SolutionCache)."""
    if solutions is None:
        return None
    if isinstance(solutions, Mapping):
        return solutions.get(placement.name)
    return solutions.get(placement.spec)


def _manifold(vertices: np.ndarray, faces: np.ndarray):
    import manifold3d

    mesh = manifold3d.Mesh(vert_properties=np.ascontiguousarray(vertices, dtype=np.float32),
                           tri_verts=np.ascontiguousarray(faces, dtype=np.uint32))
    solid = manifold3d.Manifold(mesh)
    if solid.status() != manifold3d.Error.NoError:
        return None
    return solid


def body_manifold(solution: SolveResult):
    """The liquid body as a manifold3d solid (free + wetted faces; with the closures if that is what closes it)."""
    faces = solution.liquid_faces
    solid = _manifold(solution.vertices, faces)
    if solid is None and len(faces) != len(solution.faces):
        solid = _manifold(solution.vertices, solution.faces)
    return solid


def check_step_collisions(plan: Plan, placements: Sequence, solutions, fixator_builder: FixatorBuilder | None = None,
                          *, tolerance_mm3: float = 1e-3) -> CollisionReport:
    """For every step, the overlap volume between the step's fixator parts and the cured bricks' bodies."""
    if fixator_builder is None:
        return CollisionReport(False, tuple(StepCollision(s.index, s.brick, False, 0.0, message="not checked")
                                            for s in plan.steps), tolerance_mm3,
                               "not checked: no fixator builder given (fixators not available) — no collision "
                               "check was made")
    import trimesh

    by_name = {p.name: p for p in placements}
    size = plan.size or next(iter(by_name.values())).spec.size
    bodies: dict[int, object] = {}     # id(solution) -> Manifold in the brick frame (shared by equal bricks)
    keep: list = []
    cured: dict[tuple[int, int, int], str] = {}
    results = []
    for step in plan.steps:
        placement = by_name[step.brick]
        solution = solution_for(solutions, placement)
        if solution is None:
            results.append(StepCollision(step.index, step.brick, False, 0.0, message="no solution for this brick"))
            cured[tuple(placement.position)] = step.brick
            continue
        offset = np.array(placement.position, float) * size
        meshes = list(fixator_builder(placement, solution, step.held_faces))
        overlaps, problems, tested = [], [], set()
        for k, mesh in enumerate(meshes):
            mesh = mesh if isinstance(mesh, trimesh.Trimesh) else mesh.mesh
            part = _manifold(np.asarray(mesh.vertices) + offset, np.asarray(mesh.faces))
            if part is None:
                problems.append(f"part {k} is not a closed manifold mesh (not checked)")
                continue
            lo, hi = np.asarray(mesh.bounds[0]) + offset, np.asarray(mesh.bounds[1]) + offset
            cells = [range(math.floor(lo[i] / size + 0.5), math.ceil(hi[i] / size - 0.5) + 1) for i in range(3)]
            for i in cells[0]:
                for j in cells[1]:
                    for kk in cells[2]:
                        name = cured.get((i, j, kk))
                        if name is None:
                            continue
                        other = by_name[name]
                        other_solution = solution_for(solutions, other)
                        if other_solution is None:
                            continue
                        key = id(other_solution)
                        if key not in bodies:
                            bodies[key] = body_manifold(other_solution)
                            keep.append(other_solution)
                        body = bodies[key]
                        if body is None:
                            problems.append(f"body of '{name}' is not a closed manifold mesh (not checked)")
                            continue
                        tested.add(name)
                        moved = body.translate(tuple(float(c) * size for c in other.position))
                        volume = float((part ^ moved).volume())
                        if volume > tolerance_mm3:
                            overlaps.append(Overlap(k, name, volume))
        total = sum(o.volume for o in overlaps)
        message = "; ".join(problems) if problems else (
            "overlaps " + ", ".join(f"'{o.brick}' by {o.volume:.3g} mm³ (part {o.part})" for o in overlaps)
            if overlaps else "clear")
        results.append(StepCollision(step.index, step.brick, not problems, total, tuple(overlaps), len(meshes),
                                     len(tested), message))
        cured[tuple(placement.position)] = step.brick
    checked = all(r.checked for r in results)
    bad = [r for r in results if r.overlaps]
    message = (f"{len(bad)} of {len(results)} steps collide (worst: step {max(bad, key=lambda r: r.overlap_volume).step})"
               if bad else f"all {len(results)} steps clear" if checked else
               f"{sum(not r.checked for r in results)} step(s) could not be checked")
    return CollisionReport(checked, tuple(results), tolerance_mm3, message)

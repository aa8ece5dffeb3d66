"""Per-step checks of the placed fixator against the bricks already cured: overlap, and the way out.

For every step of a :class:`~assembly.planner.Plan`, each part of the step's fixator variant (meshes in the
variant's frame, see :attr:`Step.to_variant`) is

* intersected with the liquid body of every cured brick it can reach (the full solution mesh, manifold3d
  booleans): the **overlap** must stay below ``tolerance_mm3``;
* swept along the outward normal of the face it sits on — the way it leaves after curing — and the swept
  volume is intersected with the cured bodies ahead of it: the **removal** overlap must stay below it too.
  The sweep is the part's shadow on the plane normal to that direction, extruded from the part's rearmost
  point forwards (a superset of the true swept volume, so a pass is conservative).

Cured bodies are obstacles, not their cubes: a cured brick is solid polymer only where its liquid was; a
panel may overhang a cube edge into an empty corner of a diagonal neighbour's cell.

Everything is computed in the step's variant frame, so results repeat across steps: an overlap depends only on
(variant, part, the cured brick's canonical body and its orientation in that frame, its offset), and a removal
overlap only on the offset *across* the direction (a body two cells ahead blocks exactly when one a cell ahead
would). Both are cached, which is what lets a 10×10×10 block be checked in seconds.

    >>> report = check_steps(plan, {0: parts_of_variant_0, ...}, {step.canonical_key: (V, F), ...})
    >>> report.ok, report.message
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from assembly.planner import Plan
from bricks.faces import Face
from bricks.rotations import CubeRotation

SWEEP_LENGTH_CELLS = 2.5
"""Length of the removal sweep in cells, from the part's rearmost point. A body one cell ahead spans 0.5–1.5
cells from the face plane, so 2.5 reaches past it; bodies farther ahead are tested at one cell (same shadow)."""


@dataclass(frozen=True)
class PartShape:
    """One fixator part for the check: its closed mesh in the variant frame and the face it sits on."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    face: Face


@dataclass(frozen=True)
class Overlap:
    part: str          # the fixator part's name (its file in the variant folder)
    brick: str         # the cured brick it runs into
    volume: float      # mm³
    kind: str          # "overlap" (in place) or "removal" (on its way out)


@dataclass(frozen=True)
class StepCollision:
    step: int
    brick: str
    checked: bool
    overlap_volume: float                 # mm³, the largest in-place overlap (parts × cured bricks)
    removal_volume: float = 0.0           # mm³, the largest overlap on the way out
    overlaps: tuple[Overlap, ...] = ()
    parts: int = 0
    cured_checked: int = 0                # cured bricks near enough to be tested
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.checked and not self.overlaps

    def to_dict(self) -> dict:
        return {"step": self.step, "brick": self.brick, "checked": self.checked, "ok": self.ok,
                "overlap_volume_mm3": round(self.overlap_volume, 6), "removal_volume_mm3": round(self.removal_volume, 6),
                "parts": self.parts, "cured_checked": self.cured_checked, "message": self.message,
                "overlaps": [{"part": o.part, "brick": o.brick, "volume_mm3": round(o.volume, 6), "kind": o.kind}
                             for o in self.overlaps]}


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
                "steps": [s.to_dict() for s in self.steps]}

    def errors(self) -> list[str]:
        """One line per offending part: step, part, brick and volume."""
        return [f"step {s.step} ({s.brick}): part {o.part} "
                f"{'overlaps' if o.kind == 'overlap' else 'cannot be taken out: on its way out it hits'} cured brick "
                f"'{o.brick}' by {o.volume:.3g} mm³" for s in self.steps for o in s.overlaps]


def manifold_of(vertices: np.ndarray, faces: np.ndarray):
    """A manifold3d solid of a closed triangle mesh, or None if the mesh is not a closed manifold."""
    import manifold3d

    mesh = manifold3d.Mesh(vert_properties=np.ascontiguousarray(vertices, dtype=np.float32),
                           tri_verts=np.ascontiguousarray(faces, dtype=np.uint32))
    solid = manifold3d.Manifold(mesh)
    if solid.status() != manifold3d.Error.NoError:
        return None
    return solid


def _matrix(rotation: CubeRotation) -> np.ndarray:
    return np.array(rotation.matrix, dtype=float)


def _affine(rotation: np.ndarray, offset=(0.0, 0.0, 0.0)) -> list[list[float]]:
    return [[float(rotation[r][0]), float(rotation[r][1]), float(rotation[r][2]), float(offset[r])] for r in range(3)]


def _to_plus_z(face: Face) -> np.ndarray:
    """An orthonormal matrix taking ``face``'s outward normal to +z (a right-handed frame u, v, n)."""
    return np.array([face.u_axis, face.v_axis, face.normal], dtype=float)


class _Shapes:
    """Manifolds of parts, their removal sweeps and the oriented cured bodies, each made once."""

    def __init__(self, variant_parts: Mapping[int, Sequence[PartShape]], bodies: Mapping[str, tuple], size: float):
        self.variant_parts, self.bodies, self.size = variant_parts, bodies, size
        self._parts: dict[tuple[int, int], tuple] = {}
        self._oriented: dict[tuple[str, tuple], tuple] = {}

    def part(self, variant: int, k: int):
        """(manifold, bounds lo, hi, sweep manifold, sweep lo, hi) of part k of a variant, or None if not closed."""
        key = (variant, k)
        if key not in self._parts:
            shape = self.variant_parts[variant][k]
            solid = manifold_of(shape.vertices, shape.faces)
            if solid is None:
                self._parts[key] = None
            else:
                q = _to_plus_z(shape.face)
                local = solid.transform(_affine(q))
                lo_z = float(local.bounding_box()[2])
                import manifold3d

                shadow = local.project()
                prism = manifold3d.Manifold.extrude(shadow, SWEEP_LENGTH_CELLS * self.size).translate((0.0, 0.0, lo_z))
                sweep = prism.transform(_affine(q.T))
                self._parts[key] = (solid, *_bounds(solid), sweep, *_bounds(sweep))
        return self._parts[key]

    def body(self, canonical_key: str, orientation: np.ndarray):
        """The canonical body of ``canonical_key`` turned by ``orientation`` (manifold, lo, hi), or None."""
        key = (canonical_key, tuple(int(round(x)) for x in orientation.ravel()))
        if key not in self._oriented:
            vertices, faces = self.bodies[canonical_key]
            turned = np.asarray(vertices, float) @ orientation.T
            if np.linalg.det(orientation) < 0:
                faces = np.asarray(faces)[:, ::-1]
            solid = manifold_of(turned, faces)
            self._oriented[key] = None if solid is None else (solid, *_bounds(solid))
        return self._oriented[key]


def _bounds(solid) -> tuple[np.ndarray, np.ndarray]:
    box = solid.bounding_box()
    return np.array(box[:3], float), np.array(box[3:], float)


def _overlap_volume(a, a_lo, a_hi, b, b_lo, b_hi, shift: np.ndarray) -> float:
    lo, hi = b_lo + shift, b_hi + shift
    if np.any(a_hi <= lo) or np.any(hi <= a_lo):
        return 0.0
    return float((a ^ b.translate(tuple(float(c) for c in shift))).volume())


def _cells(lo: np.ndarray, hi: np.ndarray, size: float) -> list[range]:
    """Lattice offsets whose cells the box [lo, hi] (relative to the brick centre) reaches, per axis."""
    return [range(math.floor(lo[i] / size + 0.5), math.ceil(hi[i] / size - 0.5) + 1) for i in range(3)]


def check_steps(plan: Plan, variant_parts: Mapping[int, Sequence[PartShape]], bodies: Mapping[str, tuple], *,
                tolerance_mm3: float = 1e-3, progress: Callable[[int, int], None] | None = None) -> CollisionReport:
    """Overlap and removal of every step's fixator parts against the bricks cured before it (module docstring).

    ``variant_parts[v]``: the parts of variant ``v`` in its frame; ``bodies[key]``: ``(V, F)`` of the closed liquid
    body of each canonical brick in its canonical frame. A variant or body missing is reported as not checked.
    """
    size = plan.size
    shapes = _Shapes(variant_parts, bodies, size)
    positions = [s.position for s in plan.steps]
    lo_cell = np.min(np.array(positions), axis=0) - 1
    hi_cell = np.max(np.array(positions), axis=0) + 1
    cured: dict[tuple[int, int, int], object] = {}
    static_cache: dict[tuple, float] = {}
    sweep_cache: dict[tuple, float] = {}
    results = []
    for number, step in enumerate(plan.steps, 1):
        results.append(_check_step(step, shapes, cured, static_cache, sweep_cache, tolerance_mm3, lo_cell, hi_cell))
        cured[tuple(step.position)] = step
        if progress is not None:
            progress(number, len(plan.steps))
    checked = all(r.checked for r in results)
    bad = [r for r in results if r.overlaps]
    if bad:
        message = f"{len(bad)} of {len(results)} steps collide (first: step {bad[0].step})"
    elif checked:
        worst = max((max(r.overlap_volume, r.removal_volume) for r in results), default=0.0)
        message = f"all {len(results)} steps clear (largest overlap {worst:.3g} mm³, in place or on the way out)"
    else:
        message = f"{sum(not r.checked for r in results)} step(s) could not be checked"
    return CollisionReport(checked, tuple(results), tolerance_mm3, message)


def _check_step(step, shapes: _Shapes, cured: dict, static_cache: dict, sweep_cache: dict, tolerance: float,
                lo_cell: np.ndarray, hi_cell: np.ndarray) -> StepCollision:
    parts = shapes.variant_parts.get(step.variant)
    if parts is None:
        return StepCollision(step.index, step.brick, False, 0.0, message="no fixator built for this variant")
    to_brick = _matrix(step.to_variant).T          # variant frame -> brick (= habitat axes) frame
    S = _matrix(step.to_variant)
    p = np.array(step.position)
    overlaps, problems, tested = [], [], set()
    worst_static = worst_sweep = 0.0
    for k, part in enumerate(parts):
        made = shapes.part(step.variant, k)
        if made is None:
            problems.append(f"part {part.name} is not a closed manifold mesh (not checked)")
            continue
        solid, lo, hi, sweep, sweep_lo, sweep_hi = made
        d = np.array(part.face.normal, dtype=int)
        # in place: every cured brick in the cells the part reaches
        for offset in _offsets(lo, hi, shapes.size):
            other = cured.get(tuple(int(c) for c in p + to_brick @ offset))
            if other is None:
                continue
            key = (step.variant, k, other.canonical_key, _orient(S, other), tuple(offset))
            if key not in static_cache:
                static_cache[key] = _against(shapes, solid, lo, hi, other, S, offset)
            volume = static_cache[key]
            if volume is None:
                problems.append(f"body of '{other.brick}' is not a closed manifold mesh (not checked)")
                continue
            tested.add(other.brick)
            worst_static = max(worst_static, volume)
            if volume > tolerance:
                overlaps.append(Overlap(part.name, other.brick, volume, "overlap"))
        # on the way out: cured bricks in the columns ahead of the part
        lateral = _lateral_offsets(sweep_lo, sweep_hi, d, shapes.size)
        reach = _cells_ahead(p, to_brick @ d, lo_cell, hi_cell)
        for side in lateral:
            for t in range(0, reach + 1):
                offset = side + t * d
                other = cured.get(tuple(int(c) for c in p + to_brick @ offset))
                if other is None:
                    continue
                shifted = side + min(t, 1) * d
                key = (step.variant, k, other.canonical_key, _orient(S, other), tuple(shifted))
                if key not in sweep_cache:
                    sweep_cache[key] = _against(shapes, sweep, sweep_lo, sweep_hi, other, S, shifted)
                volume = sweep_cache[key]
                if volume is None:
                    continue
                tested.add(other.brick)
                worst_sweep = max(worst_sweep, volume)
                if volume > tolerance:
                    overlaps.append(Overlap(part.name, other.brick, volume, "removal"))
                    break
    message = "; ".join(problems) if problems else (
        "; ".join(f"{o.part} {'overlaps' if o.kind == 'overlap' else 'is blocked on its way out by'} '{o.brick}' "
                  f"by {o.volume:.3g} mm³" for o in overlaps) if overlaps else "clear")
    return StepCollision(step.index, step.brick, not problems, worst_static, worst_sweep, tuple(overlaps), len(parts),
                         len(tested), message)


def _offsets(lo: np.ndarray, hi: np.ndarray, size: float) -> list[np.ndarray]:
    """The cells the box reaches, and always the 26 around the brick (each cured neighbour is tested, cheaply
    when the boxes are apart), the brick's own cell left out."""
    rx, ry, rz = (range(min(r.start, -1), max(r.stop, 2)) for r in _cells(lo, hi, size))
    return [np.array((i, j, k)) for i in rx for j in ry for k in rz if (i, j, k) != (0, 0, 0)]


def _lateral_offsets(lo: np.ndarray, hi: np.ndarray, d: np.ndarray, size: float) -> list[np.ndarray]:
    """Offsets across ``d`` (zero along it) of the columns the box [lo, hi] reaches, the part's own included."""
    ranges = _cells(lo, hi, size)
    axis = int(np.argmax(np.abs(d)))
    ranges[axis] = range(0, 1)
    return [np.array((i, j, k)) for i in ranges[0] for j in ranges[1] for k in ranges[2]]


def _cells_ahead(p: np.ndarray, direction: np.ndarray, lo_cell: np.ndarray, hi_cell: np.ndarray) -> int:
    """How many cells lie ahead of ``p`` along ``direction`` (a unit lattice vector) inside the grown box."""
    axis = int(np.argmax(np.abs(direction)))
    return int(hi_cell[axis] - p[axis]) if direction[axis] > 0 else int(p[axis] - lo_cell[axis])


def _orient(S: np.ndarray, other) -> tuple:
    """The cured brick's canonical body orientation in this step's variant frame, as a hashable matrix."""
    return tuple(int(x) for x in (S @ _matrix(other.rotation).T).ravel())


def _against(shapes: _Shapes, solid, lo, hi, other, S: np.ndarray, offset: np.ndarray) -> float | None:
    body = shapes.body(other.canonical_key, S @ _matrix(other.rotation).T)
    if body is None:
        return None
    return _overlap_volume(solid, lo, hi, *body, np.asarray(offset, float) * shapes.size)

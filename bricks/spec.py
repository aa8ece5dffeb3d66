"""Ring and brick specifications: typed, immutable and validated on construction.

    >>> from bricks import BrickSpec, Ring
    >>> spec = BrickSpec(size=80.0, volume=60000.0,
    ...                  rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    >>> spec.rings[0].thickness
    5.0
    >>> spec == spec.rotated(ROTATIONS[5])
    True

Validation rules (each failure is a :class:`pydantic.ValidationError` whose messages name the field):
radii positive and finite; ``r_in < r_out`` (shell); each ring inside its face with ``edge_margin``
to spare; rings on one face apart by at least ``edge_margin``; a volume for the shell model.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from bricks.faces import Face, Vector
from bricks.rotations import IDENTITY, ROTATIONS, CubeRotation

NamedVolume = Literal["closing", "uniform", "zero-pressure"]
NAMED_VOLUMES: tuple[str, ...] = ("closing", "uniform", "zero-pressure")
Length = Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)]
Coordinate = Annotated[float, Field(allow_inf_nan=False, strict=True)]  # strict: no bools or numeric strings

_FROZEN = ConfigDict(extra="forbid", frozen=True)


class Ring(BaseModel):
    """A flat annular ring lying in a face plane of the brick.

    ``center`` is ``(u, v)`` in the face frame (see :mod:`bricks.faces`), mm. The shell model needs
    ``r_in < r_out``; the sheet model needs only ``r``, its pinning circle (default ``(r_in + r_out)/2``).
    """

    model_config = _FROZEN

    face: Face = Field(description="Face the ring lies on: +x -x +y -y +z -z.")
    center: tuple[Coordinate, Coordinate] = Field(
        default=(0.0, 0.0), description="Ring centre (u, v) in the face frame, mm.")
    r_in: Length | None = Field(default=None, description="Inner pinning radius, mm (shell model).")
    r_out: Length | None = Field(default=None, description="Outer pinning radius, mm (shell model).")
    r: Length | None = Field(default=None, description="Pinning radius of the sheet model, mm.")

    @model_validator(mode="after")
    def _radii_ordered(self) -> Ring:
        if self.r_in is not None and self.r_out is not None and not self.r_in < self.r_out:
            raise ValueError(f"r_in: must be < r_out ({self.r_out:g})")
        if (self.r_in is None) != (self.r_out is None):
            missing = "r_out" if self.r_out is None else "r_in"
            raise ValueError(f"{missing}: required when {'r_in' if missing == 'r_out' else 'r_out'} is given")
        if self.r is None and self.r_in is None:
            raise ValueError("r_out: required (give r_in and r_out, or r for the sheet model)")
        return self

    @property
    def thickness(self) -> float:
        """``t = r_out - r_in``, the width of the wetted annulus (mm)."""
        return float(self.r_out - self.r_in) if self.r_out is not None and self.r_in is not None else 0.0

    @property
    def pinning_radius(self) -> float:
        """The sheet model's circle: ``r``, else the mid radius ``(r_in + r_out)/2``."""
        return float(self.r) if self.r is not None else 0.5 * (self.r_in + self.r_out)

    @property
    def outer_radius(self) -> float:
        """The largest radius the ring occupies on its face (mm)."""
        return max(x for x in (self.r_out, self.r, self.r_in) if x is not None)

    def rotated(self, rotation: CubeRotation, size: float) -> Ring:
        """This ring carried by a cube symmetry onto its new face."""
        point = rotation.apply(self.face.point(self.center, size))
        face = rotation.face(self.face)
        u, v = face.uv(point)
        return self.model_copy(update={"face": face, "center": (u + 0.0, v + 0.0)})

    def sort_key(self) -> tuple:
        return (self.face.index, self.center, self.r_in or 0.0, self.r_out or 0.0, self.r or 0.0)


@dataclass(frozen=True)
class RingGeometry:
    """A ring placed in 3D, for solvers and CAD: centre, face normal, in-plane axes (mm)."""

    label: str
    face: Face
    center: Vector
    normal: Vector
    u_axis: Vector
    v_axis: Vector
    r_in: float | None
    r_out: float | None
    r: float


def _point_key(point: Vector) -> tuple[float, float, float]:
    """A point rounded so that the same ring centre reached by two exact routes compares equal (µm)."""
    return tuple(round(c, 3) + 0.0 for c in point)  # type: ignore[return-value]


class BrickSpec(BaseModel):
    """One LiquiBrick: a cube of side ``size`` centred on the origin, its rings, the model and the volume.

    ``volume`` is a number in mm³ or a named target (``closing``, ``uniform``, ``zero-pressure``);
    the sheet model may leave it out for the free minimal surface (``H = 0``).
    """

    model_config = _FROZEN

    size: Length = Field(description="Cube side L, mm.")
    rings: tuple[Ring, ...] = Field(description="Rings on the faces (at least one).")
    model: Literal["shell", "sheet"] = Field(default="shell", description="shell: thick body; sheet: zero thickness.")
    volume: float | NamedVolume | None = Field(
        default=None, description="Liquid volume, mm³, or closing | uniform | zero-pressure.")
    edge_margin: Annotated[float, Field(ge=0, allow_inf_nan=False, strict=True)] = Field(
        default=1.0, description="Least distance from a ring to a face edge or to another ring, mm.")

    @field_validator("volume", mode="before")
    @classmethod
    def _volume_kind(cls, value: object) -> object:
        if value is None or (isinstance(value, str) and value in NAMED_VOLUMES):
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"must be a number of mm³ > 0 or one of {', '.join(NAMED_VOLUMES)} (got {value!r})")
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"must be a finite number of mm³ > 0 (got {value!r})")
        return float(value)

    @model_validator(mode="after")
    def _geometry(self) -> BrickSpec:
        if not self.rings:
            raise ValueError("rings: at least one ring is required")
        half = self.size / 2.0
        limit = half - self.edge_margin
        for i, ring in enumerate(self.rings):
            if self.model == "shell" and ring.r_out is None:
                raise ValueError(f"rings[{i}].r_out: required for the shell model (r_in and r_out, mm)")
            if self.model == "shell" and ring.r is not None:
                raise ValueError(f"rings[{i}].r: only for the sheet model; give r_in and r_out")
            radius = ring.r_out if self.model == "shell" else ring.pinning_radius
            reach = max(abs(ring.center[0]), abs(ring.center[1])) + radius
            if reach > limit:
                raise ValueError(
                    f"rings[{i}].r_out: ring reaches {reach:g} mm from the face centre; must be ≤ {limit:g} mm "
                    f"(size/2 − edge_margin)")
            for j in range(i):
                other = self.rings[j]
                if other.face != ring.face:
                    continue
                other_radius = other.r_out if self.model == "shell" else other.pinning_radius
                distance = math.dist(ring.center, other.center)
                needed = radius + other_radius + self.edge_margin
                if distance < needed:
                    raise ValueError(
                        f"rings[{i}].center: overlaps rings[{j}] on face {ring.face.value} (centre distance "
                        f"{distance:g} mm; must be ≥ {needed:g} mm = sum of radii + edge_margin)")
        if self.model == "shell" and self.volume is None:
            raise ValueError("volume: required for the shell model (mm³, or closing | uniform | zero-pressure)")
        if self.model == "sheet" and self.volume in ("closing", "uniform"):
            raise ValueError(f"volume: {self.volume!r} applies to the shell model only (sheet: mm³, zero-pressure or none)")
        if isinstance(self.volume, float) and self.volume >= self.size ** 3:
            raise ValueError(f"volume: must be < size³ ({self.size ** 3:g} mm³)")
        return self

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BrickSpec):
            return NotImplemented
        return self._identity() == other._identity()

    def __hash__(self) -> int:
        return hash(self._identity())

    def _identity(self) -> tuple:
        return (self.size, self.model, self.volume, self.edge_margin,
                tuple(sorted(r.sort_key() for r in self.rings)))

    def rings_on(self, face: Face | str) -> tuple[Ring, ...]:
        """The rings lying on ``face``."""
        face = Face(face)
        return tuple(r for r in self.rings if r.face == face)

    def ring_geometries(self) -> tuple[RingGeometry, ...]:
        """Every ring placed in 3D with a label ``"<face>#<k>"`` (k counts rings on that face in order)."""
        counts: dict[Face, int] = {}
        result = []
        for ring in self.rings:
            k = counts.get(ring.face, 0)
            counts[ring.face] = k + 1
            result.append(RingGeometry(
                label=f"{ring.face.value}#{k}", face=ring.face, center=ring.face.point(ring.center, self.size),
                normal=ring.face.normal, u_axis=ring.face.u_axis, v_axis=ring.face.v_axis,
                r_in=ring.r_in, r_out=ring.r_out, r=ring.pinning_radius))
        return tuple(result)

    def rotated(self, rotation: CubeRotation) -> BrickSpec:
        """The same brick carried by a cube rotation (or mirror); rings come out in canonical order."""
        rings = sorted((ring.rotated(rotation, self.size) for ring in self.rings), key=Ring.sort_key)
        return self.model_copy(update={"rings": tuple(rings)})

    def ring_labels_rotated(self, rotation: CubeRotation) -> dict[str, str]:
        """Each ring label of this brick and the label the same ring carries in ``self.rotated(rotation)``.

            >>> spec = BrickSpec(size=80.0, volume=6e4, rings=[Ring(face="+x", r_in=20.0, r_out=25.0)])
            >>> spec.ring_labels_rotated(CubeRotation.about_axis("z", 1))
            {'+x#0': '+y#0'}
        """
        rotated = self.rotated(rotation)
        new_labels = {(g.face, _point_key(g.center)): g.label for g in rotated.ring_geometries()}
        result = {}
        for g in self.ring_geometries():
            key = (rotation.face(g.face), _point_key(rotation.apply(g.center)))
            result[g.label] = new_labels[key]
        return result

    def canonical(self) -> tuple[BrickSpec, CubeRotation]:
        """The representative of this brick's class under the 24 rotations, and the rotation reaching it.

        ``spec.rotated(rotation) == canonical``, and every rotated copy of ``spec`` has the same canonical
        form, so bricks equal up to rotation can be solved once.
        """
        return _canonical(self)

    @property
    def faces_with_rings(self) -> tuple[Face, ...]:
        """Faces carrying at least one ring, in the order ``+x -x +y -y +z -z``."""
        return tuple(f for f in Face if self.rings_on(f))


CANONICAL_MEMO = 4096
"""Canonical forms remembered (equal specs share one): a cache lookup, a plan and a sweep ask for the same brick's
form many times, and each costs 25 rotations (~8 ms)."""


@functools.lru_cache(maxsize=CANONICAL_MEMO)
def _canonical(spec: BrickSpec) -> tuple[BrickSpec, CubeRotation]:
    best: tuple | None = None
    # identity first: a brick that is already canonical keeps its own frame (and its solution's vertices)
    for rotation in (IDENTITY, *ROTATIONS):
        candidate = spec.rotated(rotation)
        key = tuple(r.sort_key() for r in candidate.rings)
        if best is None or key < best[0]:
            best = (key, candidate, rotation)
    if best is None:
        raise AssertionError("no rotation tried")
    return best[1], best[2]

"""The optional ``[assembly]`` table of a project file.

    >>> AssemblyConfig(layout="grid", shape=(2, 2, 1), brick_types=[{"brick": "ref"}]).shape
    (2, 2, 1)

No build123d (nor numpy) at import time: the project loader imports this module to validate files.
Every field has a unit (or says it has none), a description and bounds; a bad value is rejected with the
allowed range in the message.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from bricks.faces import Face

_FROZEN = ConfigDict(extra="forbid", frozen=True)

QuarterTurns = Annotated[int, Field(ge=0, le=3, description="Quarter turns (0–3), right-handed.")]
Count = Annotated[int, Field(ge=1, le=100, description="Number of bricks along one axis (1–100).")]
Index = Annotated[int, Field(ge=-10_000, le=10_000, description="Lattice index (−10000 … 10000).")]

DEFAULT_PORT_ORDER: tuple[Face, ...] = (Face.PZ, Face.PX, Face.PY, Face.NX, Face.NY, Face.NZ)
EMPTY_CELLS = frozenset(".  ")
"""Characters of a voxel layer that are no brick."""


class BrickTypeRef(BaseModel):
    """One brick type used by a generated layout: a brick of the project, optionally turned.

    The rotation is applied as quarter turns about x, then y, then z (``spec.rotated``), so rings move
    with the brick and the generated bricks' shared faces can be checked for compatibility.
    """

    model_config = _FROZEN

    brick: str = Field(min_length=1, max_length=200, description="Name of a brick of the project ([[bricks]] name).")
    rotation: tuple[QuarterTurns, QuarterTurns, QuarterTurns] = Field(
        default=(0, 0, 0), description="Quarter turns about x, y, z (each 0–3), applied in that order; no unit.")


class PortPreferences(BaseModel):
    """Where the polymer inlet and the UV illumination port should go, among a step's usable faces.

    A usable port face is free (no cured brick against it), carries a ring (the inlet opens on a ring's
    wetted face; the UV source enters through a ring opening) and faces a lattice cell connected to the
    outside of the structure through empty cells.
    """

    model_config = _FROZEN

    order: tuple[Face, ...] = Field(
        default=DEFAULT_PORT_ORDER, min_length=1, max_length=6,
        description="Faces in order of preference for the illumination port (then the inlet); faces left out "
                    "come after, in the order +x -x +y -y +z -z.")
    distinct: bool = Field(
        default=False, description="Require the inlet and the illumination port on two different faces "
                                   "(otherwise preferred, not required).")

    @model_validator(mode="after")
    def _unique(self) -> PortPreferences:
        if len(set(self.order)) != len(self.order):
            raise ValueError("order: each face at most once (faces +x -x +y -y +z -z)")
        return self

    def ranked(self) -> tuple[Face, ...]:
        """All six faces, preferred first."""
        return tuple(self.order) + tuple(f for f in Face if f not in self.order)


class AssemblyConfig(BaseModel):
    """``[assembly]``: how bricks are laid out on the lattice and how the build is planned."""

    model_config = _FROZEN

    layout: Literal["explicit", "line", "grid", "shell", "voxels"] = Field(
        default="explicit",
        description="explicit: the [[bricks]] with their positions; line / grid / shell: generated from brick_types; "
                    "voxels: drawn cell by cell in `layers` with the `legend`.")
    layers: tuple[tuple[str, ...], ...] = Field(
        default=(), max_length=1000,
        description="voxels: one list of rows per layer k = 0, 1, …; row j = 0 first, one character per cell i: '.' "
                    "(or ' ') empty, any other character a brick of that legend entry; no unit.")
    cells_file: str | None = Field(
        default=None, min_length=1, max_length=1000,
        description="voxels: the cells from a file instead of `layers`, relative to the project file: a CSV with the "
                    "columns i, j, k, type (a legend key), or a .npy integer array indexed [i, j, k] (0 empty, n the "
                    "legend key \"n\").")
    legend: dict[str, BrickTypeRef] = Field(
        default_factory=dict,
        description="voxels: brick type of each layer character, e.g. {A = {brick = \"ref\"}, B = {brick = \"tube\", "
                    "rotation = [0, 1, 0]}}.")
    openings: tuple[tuple[Index, Index, Index], ...] = Field(
        default=(), max_length=100_000,
        description="Cells (i, j, k) removed from a generated layout (doors, windows), relative to `origin`; each must "
                    "be a cell of the layout.")
    shape: tuple[Count, Count, Count] = Field(
        default=(1, 1, 1), description="Bricks along x, y, z (each 1–100; no unit). line: one entry > 1; "
                                       "shell: the outer size of the hollow box.")
    origin: tuple[Index, Index, Index] = Field(
        default=(0, 0, 0), description="Lattice position (i, j, k) of the first generated brick; no unit.")
    brick_types: tuple[BrickTypeRef, ...] = Field(
        default=(), max_length=64,
        description="Brick types of a generated layout; brick (i, j, k) gets type (i + j + k) mod len(brick_types).")
    tolerance_mm: float = Field(
        default=0.01, gt=0.0, le=1.0, allow_inf_nan=False,
        description="Largest mismatch of ring centres and radii across a shared face, mm (0 < t ≤ 1).")
    include_fixators_in_step: bool = Field(
        default=False, description="Also write each step's fixator parts into assembly.step.")
    collision_tolerance_mm3: float = Field(
        default=1e-3, ge=0.0, le=1e6, allow_inf_nan=False,
        description="Overlap volume between a fixator and cured bricks above which a step fails, mm³ (0–1e6).")
    ports: PortPreferences = Field(
        default_factory=PortPreferences, description="Port-face preferences ([assembly.ports]).")
    first_brick: str | None = Field(
        default=None, min_length=1, max_length=200,
        description="Name of the brick to build first (default: chosen by the planner).")
    picture: bool = Field(default=True, description="Write build-order.png.")

    @model_validator(mode="after")
    def _layout(self) -> AssemblyConfig:
        if self.layout == "voxels":
            return self._voxels()
        if self.layers or self.legend or self.cells_file:
            raise ValueError(f"layers: only for layout = \"voxels\" (layout is {self.layout!r})")
        if self.layout != "explicit" and not self.brick_types:
            raise ValueError(f"brick_types: at least one brick type is required for layout = {self.layout!r}")
        if self.layout == "line" and sum(1 for n in self.shape if n > 1) > 1:
            raise ValueError(f"shape: a line has at most one entry > 1 (got {list(self.shape)})")
        if self.layout == "shell" and min(self.shape) < 3:
            raise ValueError(f"shape: a hollow shell needs each entry ≥ 3 (got {list(self.shape)})")
        if self.layout == "explicit" and self.openings:
            raise ValueError("openings: only for a generated layout (leave the bricks out of [[bricks]] instead)")
        return self

    def _voxels(self) -> AssemblyConfig:
        if self.cells_file is not None:
            if self.layers:
                raise ValueError("cells_file: give the cells either in `layers` or in `cells_file`, not both")
            return self
        if not self.layers:
            raise ValueError("layers: at least one layer of rows is required for layout = \"voxels\" (or a cells_file)")
        if self.brick_types:
            raise ValueError("brick_types: not used by layout = \"voxels\" (give the types in `legend`)")
        for key in self.legend:
            if len(key) != 1 or key in EMPTY_CELLS:
                raise ValueError(f"legend.{key}: a legend key is one character other than '.' and ' '")
        for k, rows in enumerate(self.layers):
            for j, row in enumerate(rows):
                for i, char in enumerate(row):
                    if char not in EMPTY_CELLS and char not in self.legend:
                        known = ", ".join(sorted(self.legend)) or "none"
                        raise ValueError(f"layers[{k}][{j}]: cell ({i}, {j}, {k}) is {char!r}, which is not in the "
                                         f"legend (keys: {known}; '.' is an empty cell)")
        cells = set(self.voxel_cells())
        for n, cell in enumerate(self.openings):
            if tuple(cell) not in cells:
                raise ValueError(f"openings[{n}]: cell {tuple(cell)} is not a brick of the layers")
        if len(cells) == len(self.openings):
            raise ValueError("layers: no brick left (every cell is empty or an opening)")
        return self

    def voxel_cells(self) -> dict[tuple[int, int, int], str]:
        """voxels: every drawn brick cell (i, j, k) and its legend key, openings not removed."""
        found = {}
        for k, rows in enumerate(self.layers):
            for j, row in enumerate(rows):
                for i, char in enumerate(row):
                    if char not in EMPTY_CELLS:
                        found[(i, j, k)] = char
        return found

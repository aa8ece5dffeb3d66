"""The fixator's result types: parts, check results, bill-of-materials rows."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class FixatorPart:
    """One part of the fixture. ``solid`` is a build123d Part in the brick frame (mm); ``mesh`` its watertight
    tessellation (trimesh). ``printed`` is False for reference bodies (the liquid)."""

    name: str
    material: str
    color: tuple[float, float, float]
    printed: bool
    solid: Any
    mesh: Any
    role: str = ""
    ring: str | None = None
    face: Any = None
    """The :class:`bricks.Face` the part sits on (a panel's face, a ring's face); it leaves along that face's
    outward normal after curing. None for reference bodies."""
    print_to_frame: tuple[tuple[float, ...], ...] | None = None
    """4×4 rigid motion (mm) from the part's print pose — the coordinates of its STL and 3MF: on the bed z = 0,
    centred on x = y = 0, support-free, no pinning face down — to the fixator's frame (``solid`` and ``mesh``).
    None for reference bodies."""
    bed_face: str = ""
    """Which face of the part lies on the print bed (for the shop and the drawings)."""
    part_number: str = ""
    """``LF-<variant>-<code>`` (:mod:`fixators.partnumbers`): in the BOM, on the drawing and debossed on the part.
    Empty for reference bodies."""
    marking: Any = None
    """Where the part number is debossed (:class:`fixators.geometry.Marking`), None if no spot fits (or a reference
    body)."""
    marking_bounds: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    """Axis-aligned box (fixator frame, mm) around the marking and the material under it: the wall check skips the
    islands between the letters there."""

    def print_mesh(self):
        """``mesh`` moved into the print pose (a new trimesh).

            >>> fixator.part("ring_px0").print_mesh().bounds[0][2]   # 0.0: on the bed
        """
        import numpy as np

        to_print = np.linalg.inv(np.array(self.print_to_frame, float))
        return self.mesh.copy().apply_transform(to_print)


@dataclass(frozen=True)
class PartCheck:
    """Checks of one printed part."""

    name: str
    valid_solid: bool
    watertight: bool
    wall_min_mm: float
    wall_min_where: tuple[float, float, float]
    wall_ok: bool
    bbox_mm: tuple[tuple[float, float, float], tuple[float, float, float]]
    size_mm: tuple[float, float, float]
    fits_build_volume: bool
    clearance_min_mm: float
    clearance_where: tuple[float, float, float]
    volume_mm3: float


@dataclass(frozen=True)
class FixatorChecks:
    """Every check of a fixator; ``ok`` is True when ``problems`` is empty."""

    clearance_margin_mm: float
    clearance_min_mm: float
    clearance_where: tuple[float, float, float]
    clearance_part: str
    clearance_ok: bool
    min_wall_mm: float
    wall_min_mm: dict[str, float]
    bbox: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]]
    fits_build_volume: dict[str, bool]
    parts: tuple[PartCheck, ...]
    uv_clear_radius_mm: float
    uv_ok: bool
    interference_mm3: float
    problems: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass(frozen=True)
class BomRow:
    """One line of the bill of materials."""

    part: str
    kind: str
    material: str
    quantity: int
    notes: str = ""
    print_time_h: float | None = None
    """PrusaSlicer's print time estimate of a printed part (``[fixator] slice_parts``), hours."""
    filament_g: float | None = None
    """PrusaSlicer's filament estimate of a printed part (``[fixator] slice_parts``), grams."""


@dataclass(frozen=True)
class Fixator:
    """The fixture of one brick: parts (printed and reference), checks, bill of materials, port assignment."""

    parts: tuple[FixatorPart, ...]
    checks: FixatorChecks
    bom: tuple[BomRow, ...]
    ports: dict[str, str] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    layout: Any = None
    """The :class:`fixators.layout.Layout` the parts were built from (the drawings dimension it)."""
    variant: str = "v1"
    """The fixator variant the part numbers name (``build_fixator(..., variant=)``)."""

    @property
    def printed_parts(self) -> tuple[FixatorPart, ...]:
        return tuple(p for p in self.parts if p.printed)

    def part(self, name: str) -> FixatorPart:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(name)

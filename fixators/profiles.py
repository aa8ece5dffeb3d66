"""The ``[printer]`` and ``[fixator]`` tables of a project file: typed, frozen, validated.

No CAD imports here (the project loader imports this module to validate a project file)::

    >>> PrinterConfig().settings().min_wall_mm
    1.2
    >>> PrinterConfig(profile="sla", min_wall_mm=0.8).settings().min_wall_mm
    0.8
    >>> FixatorConfig().clearance_margin_mm
    3.0

Profile defaults live in ``fixators/data/printers.json``; fastener sizes in ``fixators/data/fasteners.csv``;
AS568 O-ring sizes in ``fixators/data/as568.csv``.
"""

from __future__ import annotations

import csv
import itertools
import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

DATA = Path(__file__).with_name("data")
PROFILES: tuple[str, ...] = ("fdm", "sla")
FITTINGS: tuple[str, ...] = ("luer-lock", "hose-barb")

_FROZEN = ConfigDict(extra="forbid", frozen=True)


@cache
def printer_table() -> dict[str, dict]:
    """The shipped printer profiles, ``{"fdm": {...}, "sla": {...}}``."""
    return json.loads((DATA / "printers.json").read_text())


@cache
def fastener_table() -> dict[str, dict[str, float]]:
    """Metric screw and heat-set insert sizes, ``{"M3": {"clearance_hole_mm": 3.4, ...}}``."""
    with (DATA / "fasteners.csv").open(newline="") as handle:
        return {row.pop("size"): {k: float(v) for k, v in row.items()} for row in csv.DictReader(handle)}


def _choices(values) -> str:
    return ", ".join(str(v) for v in values)


@dataclass(frozen=True)
class PrinterSettings:
    """A printer profile with its overrides applied: every value set."""

    profile: str
    clearance_mm: float
    min_wall_mm: float
    build_volume_mm: tuple[float, float, float]
    max_overhang_deg: float
    material: str
    layer_height_mm: float
    tolerance_mm: float = 0.1
    """Dimensional tolerance of a printed radius, ± mm (the O-ring gland is designed over it)."""


Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class PrinterConfig(BaseModel):
    """``[printer]``: a profile (``fdm`` or ``sla``) and optional overrides of its values."""

    model_config = _FROZEN

    profile: Literal["fdm", "sla"] = Field(
        default="fdm", description="Printer profile: fdm (FFF, PETG) or sla (resin). Defaults per profile in data/printers.json.")
    clearance_mm: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)] | None = Field(
        default=None, description="Fit clearance per side between mating printed parts, mm (0–1). fdm 0.2, sla 0.1.")
    min_wall_mm: Annotated[float, Field(ge=0.3, le=10.0, allow_inf_nan=False)] | None = Field(
        default=None, description="Thinnest wall the printer makes reliably, mm (0.3–10). fdm 1.2, sla 0.6.")
    build_volume_mm: tuple[Annotated[float, Field(gt=10.0, le=2000.0, allow_inf_nan=False)],
                           Annotated[float, Field(gt=10.0, le=2000.0, allow_inf_nan=False)],
                           Annotated[float, Field(gt=10.0, le=2000.0, allow_inf_nan=False)]] | None = Field(
        default=None, description="Build volume x, y, z, mm (each 10–2000). fdm 220×220×250, sla 218×123×250.")
    max_overhang_deg: Annotated[float, Field(ge=0.0, le=90.0, allow_inf_nan=False)] | None = Field(
        default=None, description="Largest overhang from vertical printable without support, degrees (0–90). fdm 45, sla 30.")
    material: Annotated[str, Field(min_length=1, max_length=60)] | None = Field(
        default=None, description="Material of the printed parts (bill of materials). fdm PETG, sla tough resin.")
    layer_height_mm: Annotated[float, Field(ge=0.01, le=1.0, allow_inf_nan=False)] | None = Field(
        default=None, description="Layer height, mm (0.01–1); enters the positional error budget. fdm 0.2, sla 0.05.")
    tolerance_mm: Annotated[float, Field(ge=0.01, le=1.0, allow_inf_nan=False)] | None = Field(
        default=None, description="Dimensional tolerance of a printed radius, ± mm (0.01–1); the O-ring glands are "
                                  "designed to hold their squeeze over it. fdm 0.1, sla 0.05.")

    @field_validator("profile", mode="before")
    @classmethod
    def _known_profile(cls, value: object) -> object:
        if value not in PROFILES:
            raise ValueError(f"unknown printer profile {value!r}; must be one of {_choices(PROFILES)}")
        return value

    def settings(self) -> PrinterSettings:
        """The profile's defaults with this table's overrides applied."""
        base = dict(printer_table()[self.profile])
        base.pop("description", None)
        for name in ("clearance_mm", "min_wall_mm", "build_volume_mm", "max_overhang_deg", "material", "layer_height_mm",
                     "tolerance_mm"):
            value = getattr(self, name)
            if value is not None:
                base[name] = value
        base["build_volume_mm"] = tuple(float(x) for x in base["build_volume_mm"])
        return PrinterSettings(profile=self.profile, **base)


RingLabel = Annotated[str, Field(pattern=r"^[+-][xyz]#[0-9]+$", description="Ring label '<face>#<k>', e.g. '+x#0'.")]


class FixatorConfig(BaseModel):
    """``[fixator]``: margins, ports, fittings and fasteners of the fixture hardware."""

    model_config = _FROZEN

    clearance_margin_mm: Annotated[float, Field(ge=0.0, le=30.0, allow_inf_nan=False)] = Field(
        default=3.0, description="Least distance between any hardware surface and the liquid's free surface "
                                 "(outside the pinning zones), mm (0–30).")
    pin_zone_mm: Annotated[float, Field(ge=0.5, le=20.0, allow_inf_nan=False)] | None = Field(
        default=None, description="Ring surface within this distance of its wetted annulus is the pinning edge and is exempt "
                                  "from the clearance and wall checks, mm (0.5–20). Default: knife height·√2 + 0.5.")
    fitting: Literal["luer-lock", "hose-barb"] = Field(
        default="luer-lock", description="Fitting of the inlet and inflation ports: luer-lock (female, ISO 80369-7 "
                                         "geometry) or hose-barb.")
    hose_inner_diameter_mm: Annotated[float, Field(ge=1.0, le=8.0, allow_inf_nan=False)] = Field(
        default=3.0, description="Inner diameter of the hose for a hose barb, mm (1–8).")
    inlet_ring: RingLabel | None = Field(
        default=None, description="Ring carrying the polymer inlet channel. Default: the first held ring.")
    inflation_ring: RingLabel | None = Field(
        default=None, description="Ring whose bore carries the inflation port plug. Default: a held ring other than the "
                                  "illumination ring (the one opposite it if possible); the illumination ring if it is "
                                  "the only one.")
    illumination_ring: RingLabel | None = Field(
        default=None, description="Ring through which the UV source enters, closed by the sealing plug. Default: the held "
                                  "ring with the largest r_in, not the inlet ring when there is a choice.")
    uv_source_diameter_mm: Annotated[float, Field(gt=0.0, le=200.0, allow_inf_nan=False)] = Field(
        default=10.0, description="Diameter of the UV illumination device that must reach the brick centre, mm (0–200).")
    inlet_channel_diameter_mm: Annotated[float, Field(ge=0.8, le=4.0, allow_inf_nan=False)] = Field(
        default=1.5, description="Diameter of the polymer inlet channel in the ring, mm (0.8–4).")
    inflation_channel_diameter_mm: Annotated[float, Field(ge=0.8, le=6.0, allow_inf_nan=False)] = Field(
        default=2.0, description="Diameter of the inflation port channel, mm (0.8–6).")
    oring_cord_mm: float | None = Field(
        default=None, description="O-ring cord of the plug glands, mm: an AS568 cord from data/as568.csv (1.78, 2.62, "
                                  "3.53). Default: the smallest cord that holds 15–25 % squeeze over printer.tolerance_mm "
                                  "(fdm 3.53, sla 1.78).")
    fastener: Literal["M2", "M2.5", "M3", "M4"] = Field(
        default="M3", description="Screw size for ring and frame joints (heat-set inserts), from data/fasteners.csv.")
    panel_thickness_mm: Annotated[float, Field(ge=4.0, le=30.0, allow_inf_nan=False)] = Field(
        default=8.0, description="Thickness of the frame panels along the face normal, mm (4–30).")
    rim_width_mm: Annotated[float, Field(ge=4.0, le=30.0, allow_inf_nan=False)] = Field(
        default=9.0, description="Width of the square rim of each frame panel, mm (4–30).")
    arm_width_mm: Annotated[float, Field(ge=3.0, le=30.0, allow_inf_nan=False)] = Field(
        default=8.0, description="Width of the arms from the rim to the ring seats, mm (3–30).")
    flange_thickness_mm: Annotated[float, Field(ge=2.0, le=20.0, allow_inf_nan=False)] = Field(
        default=4.0, description="Thickness of the ring's screw flange resting on the panel (axial datum), mm (2–20).")
    tessellation_mm: Annotated[float, Field(ge=0.02, le=1.0, allow_inf_nan=False)] = Field(
        default=0.1, description="Chordal tolerance of the STL/3MF tessellation, mm (0.02–1).")
    slice_parts: bool = Field(
        default=False, description="Slice every printed part with PrusaSlicer's command line (prusa-slicer must be "
                                   "installed): print time and filament per part into the BOM, a check that auto-support "
                                   "adds < 3 % filament. 6–8 s per part.")

    @field_validator("oring_cord_mm")
    @classmethod
    def _standard_cord(cls, value: float | None) -> float | None:
        from fixators.gland import as568_cords

        if value is None:
            return None
        cords = as568_cords()
        for cord in cords:
            if abs(cord - value) < 1e-6:
                return cord
        raise ValueError(f"must be a standard AS568 O-ring cord, one of {_choices(cords)} mm (got {value!r})")

    @field_validator("fastener", mode="before")
    @classmethod
    def _known_fastener(cls, value: object) -> object:
        if value not in fastener_table():
            raise ValueError(f"unknown fastener {value!r}; must be one of {_choices(fastener_table())}")
        return value

    @field_validator("fitting", mode="before")
    @classmethod
    def _known_fitting(cls, value: object) -> object:
        if value not in FITTINGS:
            raise ValueError(f"unknown fitting {value!r}; must be one of {_choices(FITTINGS)}")
        return value


def fits(size: tuple[float, float, float], volume: tuple[float, float, float], upright: bool = False) -> tuple[bool, str]:
    """Whether an axis-aligned box fits the build volume in some axis-aligned orientation (``upright``: z stays z,
    only x and y may swap — a part in its print pose); else which axis fails.

        >>> fits((215.0, 215.0, 8.0), (218.0, 123.0, 250.0), upright=True)[0]
        False
    """
    best = None
    perms = [(0, 1, 2), (1, 0, 2)] if upright else list(itertools.permutations(range(3)))
    for perm in perms:
        excess = [size[perm[k]] - volume[k] for k in range(3)]
        worst = max(excess)
        if best is None or worst < best[0]:
            best = (worst, perm, excess)
    worst, perm, excess = best
    if worst <= 1e-6:
        return True, ""
    k = max(range(3), key=lambda axis: excess[axis])
    return False, (f"{size[perm[k]]:.1f} mm along {'xyz'[perm[k]]} exceeds the build volume's {'xyz'[k]} "
                   f"{volume[k]:.1f} mm (best orientation)")


def fitting_profiles(size: tuple[float, float, float], upright: bool = True) -> str:
    """Which shipped printer profiles a part of print-pose ``size`` fits, else the bed it needs, mm.

        >>> fitting_profiles((215.0, 215.0, 8.0))
        'it fits printer profile fdm'
    """
    fitting = [name for name, row in printer_table().items() if fits(size, tuple(row["build_volume_mm"]), upright)[0]]
    if fitting:
        return f"it fits printer profile {' or '.join(fitting)}"
    need = " × ".join(f"{x:.0f}" for x in (sorted(size[:2], reverse=True) + [size[2]] if upright else sorted(size, reverse=True)))
    shipped = ", ".join(f"{name} {' × '.join(f'{x:g}' for x in row['build_volume_mm'])}"
                        for name, row in printer_table().items())
    return (f"no shipped printer profile fits it ({shipped} mm): set printer.build_volume_mm to a printer with at least "
            f"{need} mm")

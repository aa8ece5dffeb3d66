"""Radial O-ring gland of a plug in a printed bore, sized to an orderable SAE AS568 O-ring.

The groove is on the plug (a piston-type static gland); the O-ring seals between the groove bottom and the ring's
bore. The design holds the squeeze within :data:`SQUEEZE_RANGE` over the printer's tolerance, the stretch on the
groove within :data:`STRETCH_RANGE`, and the groove fill below :data:`MAX_FILL` (Parker O-Ring Handbook ORD 5700,
static radial seals)::

    >>> design_gland(40.69, 0.1).dash
    'AS568-220'
"""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass
from functools import cache
from pathlib import Path

from fixators.errors import FixatorError

INCH_MM = 25.4
SQUEEZE_RANGE = (0.15, 0.25)
"""Allowed squeeze of a static radial seal, as a fraction of the stretched cord (issue 12; Parker: 15–30 % static)."""
SQUEEZE_TARGET = 0.20
"""The nominal squeeze aimed at: the middle of :data:`SQUEEZE_RANGE`."""
STRETCH_RANGE = (0.0, 0.05)
"""Stretch of the O-ring's inner diameter onto the groove bottom: ≥ 0 so it sits tight, < 5 % (Parker's maximum
for static glands; more thins the cord and shortens its life)."""
MAX_FILL = 0.85
"""Largest gland fill (O-ring section / groove section) at the smallest printed groove: room for swell and heat."""
FILL_TARGET = 0.75
"""Fill the groove width is sized for at the smallest printed groove (10 % below :data:`MAX_FILL`)."""
TOLERANCE_STACK = math.sqrt(2.0)
"""The gland depth is the difference of two printed radii (bore and groove bottom), each ± the printer's tolerance,
made independently: their statistical (root-sum-square) stack is √2 × the tolerance. The worst-case sum (2 ×) is
reported too (``squeeze_worst_case``)."""


@dataclass(frozen=True)
class OringSize:
    """One AS568 size: dash number, nominal inner diameter and cord (mm)."""

    dash: str
    id_mm: float
    cord_mm: float


@dataclass(frozen=True)
class Gland:
    """A designed gland and its O-ring (mm, fractions)."""

    dash: str
    id_mm: float
    cord_mm: float
    bore_diameter_mm: float
    groove_diameter_mm: float
    groove_depth_mm: float
    groove_width_mm: float
    stretch: float
    squeeze: float
    squeeze_min: float
    squeeze_max: float
    squeeze_worst_case: tuple[float, float]
    fill_max: float
    tolerance_mm: float

    def to_dict(self) -> dict:
        """Every field, for fixator.json."""
        return asdict(self)


@cache
def as568_sizes() -> tuple[OringSize, ...]:
    """The AS568 sizes of ``data/as568.csv`` (cords 1.78, 2.62, 3.53 mm), ID ascending within each cord."""
    path = Path(__file__).with_name("data") / "as568.csv"
    with path.open(newline="") as handle:
        lines = [line for line in handle if not line.startswith("#")]
    return tuple(OringSize(dash=f"AS568{row['dash']}", id_mm=round(float(row["id_in"]) * INCH_MM, 2),
                           cord_mm=round(float(row["cord_in"]) * INCH_MM, 2)) for row in csv.DictReader(lines))


def as568_cords() -> tuple[float, ...]:
    """The cords of the AS568 table, mm.

        >>> as568_cords()
        (1.78, 2.62, 3.53)
    """
    return tuple(sorted({s.cord_mm for s in as568_sizes()}))


STRETCH_TARGET = 0.02
"""The stretch the groove diameter is made for (inside :data:`STRETCH_RANGE`, 2 % as Parker recommends)."""


def gland_for(size: OringSize, tolerance: float) -> Gland:
    """The gland of ``size``: the groove stretches it by :data:`STRETCH_TARGET`, the bore gives
    :data:`SQUEEZE_TARGET` on the stretched cord; the squeeze range over ± ``tolerance`` per printed radius.

        >>> gland_for(OringSize("AS568-220", 34.52, 3.53), 0.1).bore_diameter_mm   # doctest: +SKIP
    """
    cord = size.cord_mm
    groove_d = size.id_mm * (1 + STRETCH_TARGET)
    cord_eff = cord / math.sqrt(1 + STRETCH_TARGET)  # the section keeps its volume when the ring is stretched
    depth = (1 - SQUEEZE_TARGET) * cord_eff
    bore_d = groove_d + 2 * depth
    delta = TOLERANCE_STACK * tolerance
    lo, hi = 1 - (depth + delta) / cord_eff, 1 - (depth - delta) / cord_eff
    shallow = depth - delta
    area = math.pi / 4 * cord ** 2
    width = max((area / FILL_TARGET - shallow ** 2 / 2) / shallow, 1.1 * cord)
    width = math.ceil(width * 20) / 20  # 0.05 mm steps
    fill = area / (width * shallow + shallow ** 2 / 2)
    worst = (1 - (depth + 2 * tolerance) / cord_eff, 1 - (depth - 2 * tolerance) / cord_eff)
    return Gland(dash=size.dash, id_mm=size.id_mm, cord_mm=cord, bore_diameter_mm=round(bore_d, 3),
                 groove_diameter_mm=round(groove_d, 3), groove_depth_mm=round(depth, 4), groove_width_mm=width,
                 stretch=STRETCH_TARGET, squeeze=SQUEEZE_TARGET, squeeze_min=round(lo, 4), squeeze_max=round(hi, 4),
                 squeeze_worst_case=(round(worst[0], 4), round(worst[1], 4)), fill_max=round(fill, 4),
                 tolerance_mm=tolerance)


def design_gland(min_bore_diameter_mm: float, tolerance_mm: float, cord_mm: float | None = None,
                 max_bore_diameter_mm: float = math.inf, where: str = "the plug bore") -> Gland:
    """The gland of a plug in a bore at least ``min_bore_diameter_mm`` wide (the seal bore is widened to the O-ring,
    up to ``max_bore_diameter_mm``), printed to ± ``tolerance_mm`` per radius: the smallest AS568 cord (or
    ``cord_mm``) whose squeeze stays in :data:`SQUEEZE_RANGE` over the tolerance, and of its sizes the one needing
    the least widening. Raises :class:`FixatorError` naming ``fixator.oring_cord_mm`` when there is none.

        >>> g = design_gland(40.69, 0.05)
        >>> g.dash, g.cord_mm
        ('AS568-029', 1.78)
    """
    cords = as568_cords() if cord_mm is None else (cord_mm,)
    lo, hi = SQUEEZE_RANGE
    for cord in cords:
        options = [g for s in as568_sizes() if s.cord_mm == cord for g in [gland_for(s, tolerance_mm)]
                   if min_bore_diameter_mm <= g.bore_diameter_mm <= max_bore_diameter_mm
                   and g.squeeze_min >= lo - 1e-9 and g.squeeze_max <= hi + 1e-9 and g.fill_max < MAX_FILL]
        if options:
            return min(options, key=lambda g: g.bore_diameter_mm)
    raise FixatorError(
        f"fixator.oring_cord_mm: no AS568 O-ring {'' if cord_mm is None else f'with a {cord_mm:g} mm cord '}seals "
        f"{where} (Ø{min_bore_diameter_mm:.2f}–{max_bore_diameter_mm:.2f} mm) at {lo:.0%}–{hi:.0%} squeeze over the "
        f"printer's ±{tolerance_mm:g} mm per radius; cords that hold the squeeze at this tolerance: "
        + (", ".join(f"{c:g}" for c in as568_cords() if 1 - (1 - SQUEEZE_TARGET) - TOLERANCE_STACK * tolerance_mm
                     / (c / math.sqrt(1 + STRETCH_TARGET)) >= lo - 1e-9) or "none (tighten printer.tolerance_mm)") + " mm")

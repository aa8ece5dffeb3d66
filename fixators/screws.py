"""Stock screws and the length rule for heat-set inserts: pure numbers, no CAD (the layout checks screw lengths
before anything is built, and ``liquifab check`` must not load the CAD stack for it).

    >>> screw_length(4.0, 6.7, 5.7, "M3")
    (8, 4.0, 2.7)
"""

from __future__ import annotations

from fixators.errors import FixatorError

STANDARD_SCREW_LENGTHS = (4, 5, 6, 8, 10, 12, 14, 16, 18, 20, 25, 30)
"""Stock lengths of ISO 4762 / DIN 912 socket head cap screws M2–M4, mm."""
SCREW_FLOOR_MM = 1.0
"""Least distance from a screw's tip to the floor of its insert hole (issue 12): the screw never bottoms out."""
MIN_ENGAGEMENT = 0.5
"""Least thread engagement in a heat-set insert, as a fraction of the insert's length."""


def screw_length(clamped: float, hole_depth: float, insert_length: float, size: str) -> tuple[int, float, float]:
    """The longest stock screw through ``clamped`` mm into an insert hole ``hole_depth`` deep that leaves
    :data:`SCREW_FLOOR_MM` to the hole floor and engages at least :data:`MIN_ENGAGEMENT` of the insert: (length,
    engagement, distance to the floor), mm. Raises :class:`FixatorError` when no stock length does.

        >>> screw_length(4.0, 6.7, 5.7, "M3")
        (8, 4.0, 2.7)
    """
    fitting = [n for n in STANDARD_SCREW_LENGTHS if clamped + MIN_ENGAGEMENT * insert_length - 1e-9 <= n
               <= clamped + hole_depth - SCREW_FLOOR_MM + 1e-9]
    if not fitting:
        raise FixatorError(f"fixator.fastener: no stock {size} screw length ({', '.join(map(str, STANDARD_SCREW_LENGTHS))} mm) "
                           f"goes through {clamped:g} mm and ≥ {MIN_ENGAGEMENT * insert_length:g} mm into a "
                           f"{hole_depth:g} mm insert hole leaving {SCREW_FLOOR_MM:g} mm to its floor")
    n = max(fitting)
    return n, round(n - clamped, 3), round(clamped + hole_depth - n, 3)

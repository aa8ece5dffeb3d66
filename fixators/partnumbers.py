"""Part numbers and revision of the printed parts: what the BOM lists, the drawings' title blocks carry and every
part has debossed on a non-functional face.

A part number is ``LF-<variant>-<code>``: the fixator variant (``v1``, ``v2`` … as the fixator stage names them)
and a code from the part's name — ``P`` panel, ``R`` ring, ``S`` sealing plug, ``I`` inflation plug, then the face
(``PX`` = +x, ``MZ`` = −z) and, for rings and plugs, the ring's index on that face (for the pieces of a panel split to
fit the bed, the piece's index: ``panel_pz1`` is ``LF-v1-PPZ1``)::

    >>> part_number("v1", "ring_px0"), part_number("v2", "plug_sealing_mz0"), part_number("v1", "panel_py")
    ('LF-v1-RPX0', 'LF-v2-SMZ0', 'LF-v1-PPY')
"""

from __future__ import annotations

import re

PREFIX = "LF"
"""Project prefix of every part number (LiquiFab)."""
REVISION = "A"
"""Revision of the fixator design rules that made the parts: bump it when a rule of ``fixators`` changes a part's
geometry, so a shop can tell prints made to an older drawing from current ones."""
DEFAULT_VARIANT = "v1"
"""Variant name of a lone brick's fixator (the fixator stage names an assembly's variants v1, v2, …)."""

_ROLE_CODES = {"panel": "P", "ring": "R", "plug_sealing": "S", "plug_inflation": "I"}
_NAME = re.compile(r"^(panel|ring|plug_sealing|plug_inflation)_([pm][xyz])(\d*)$")
_VARIANT = re.compile(r"^[A-Za-z0-9]{1,8}$")


def part_number(variant: str, name: str) -> str:
    """The part number of part ``name`` of fixator ``variant`` (see the module docstring); ValueError for a name
    that is not a printed fixator part or a variant that is not 1–8 letters and digits."""
    if not _VARIANT.match(variant):
        raise ValueError(f"fixator variant {variant!r}: must be 1–8 letters or digits (e.g. 'v1')")
    match = _NAME.match(name)
    if match is None:
        raise ValueError(f"part {name!r}: not a printed fixator part (panel_<face>, ring_<face><k>, plug_…)")
    role, face, index = match.groups()
    return f"{PREFIX}-{variant}-{_ROLE_CODES[role]}{face.upper()}{index}"


def marking(variant: str, name: str) -> str:
    """The text debossed on the part: part number and revision.

        >>> marking("v1", "ring_px0")
        'LF-v1-RPX0 A'
    """
    return f"{part_number(variant, name)} {REVISION}"

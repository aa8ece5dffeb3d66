"""Fixator hardware: the printable fixture that holds one brick's rings (build123d).

Light on import: ``import fixators`` / ``import fixators.profiles`` do not load build123d; the builders are
imported on first use (``fixators.build_fixator``, ``fixators.write_outputs``).
"""

from __future__ import annotations

from typing import Any

from fixators.errors import FixatorError
from fixators.profiles import FixatorConfig, PrinterConfig, PrinterSettings

__all__ = ["Fixator", "FixatorChecks", "FixatorConfig", "FixatorError", "FixatorPart", "PrinterConfig", "PrinterSettings",
           "BomRow", "build_fixator", "write_outputs"]

_LAZY = {
    "build_fixator": "fixators.build", "Fixator": "fixators.model", "FixatorPart": "fixators.model",
    "FixatorChecks": "fixators.model", "BomRow": "fixators.model", "write_outputs": "fixators.export",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'fixators' has no attribute {name!r}")

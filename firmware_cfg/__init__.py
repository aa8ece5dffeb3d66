"""Rig configuration, process programs and fault-tolerant serial streaming for the LiquiFab rig.

The package's public API is the names below; everything else is imported from its submodule (``config``,
``program``, ``settings``, ``tank``, ``report``, ``protocol``, ``sender``). The simulated rig that tests and
``liquifab rig simulate`` use lives in ``firmware_cfg.testing``. See firmware_cfg/README.md for the ``[rig]``
table, the G-code dialect, the host protocol and the simulator, e.g. ``write_outputs(folder, load_rig(path), steps)``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .config import DIALECTS, RigConfig, load_rig
from .errors import RigError, SenderError

if TYPE_CHECKING:
    from .program import BrickProcessInput, ProcessProgram, plan_program, program_gcode
    from .report import write_outputs
    from .sender import Sender, send_file

__all__ = [
    "DIALECTS", "RigConfig", "load_rig", "RigError", "SenderError", "BrickProcessInput", "ProcessProgram",
    "plan_program", "program_gcode", "write_outputs", "Sender", "send_file",
]

_LAZY = {
    "BrickProcessInput": ".program", "ProcessProgram": ".program", "plan_program": ".program",
    "program_gcode": ".program", "write_outputs": ".report", "Sender": ".sender", "send_file": ".sender",
}
"""Names loaded on first use: reading a project's ``[rig]`` table needs only ``config``, not the program, report
and serial modules (a shorter start-up for every command)."""


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'firmware_cfg' has no attribute {name!r}")

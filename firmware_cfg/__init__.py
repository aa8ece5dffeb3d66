"""Rig configuration, process programs and fault-tolerant serial streaming for the LiquiFab rig.

The package's public API is the names below; everything else is imported from its submodule (``config``,
``program``, ``settings``, ``tank``, ``report``, ``protocol``, ``sender``). The simulated rig that tests and
``liquifab rig simulate`` use lives in ``firmware_cfg.testing``. See firmware_cfg/README.md for the ``[rig]``
table, the G-code dialect, the host protocol and the simulator, e.g. ``write_outputs(folder, load_rig(path), steps)``.
"""

from .config import DIALECTS, RigConfig, load_rig
from .errors import RigError, SenderError
from .program import BrickProcessInput, ProcessProgram, plan_program, program_gcode
from .report import write_outputs
from .sender import Sender, send_file

__all__ = [
    "DIALECTS", "RigConfig", "load_rig", "RigError", "SenderError", "BrickProcessInput", "ProcessProgram",
    "plan_program", "program_gcode", "write_outputs", "Sender", "send_file",
]

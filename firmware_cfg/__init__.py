"""Rig configuration, process programs and fault-tolerant serial streaming for the LiquiFab rig.

See firmware_cfg/README.md for the ``[rig]`` table, the G-code dialect, the host protocol and the simulator.
"""

from .config import (
    DIALECTS,
    PRESETS,
    CoolingConfig,
    FirmwareConfig,
    InflationConfig,
    PolymerConfig,
    ProcessConfig,
    PumpConfig,
    PunctureConfig,
    RigConfig,
    SerialConfig,
    TankConfig,
    UVConfig,
    load_preset,
    load_rig,
    preset_table,
    validation_messages,
)
from .errors import RigError, SenderError
from .program import (
    BrickProcessInput,
    Command,
    CurePlan,
    DispensePlan,
    ProcessProgram,
    StepPlan,
    plan_program,
    program_gcode,
)
from .report import OUTPUT_NAMES, run_sheet, write_outputs
from .sender import Journal, Sender, SendReport, send_file
from .settings import FirmwareSettings, PumpSettings, firmware_settings, klipper_fragment, marlin_preamble
from .simulator import Faults, RigServer, SimulatedRig
from .tank import TankMix, solution_density, tank_mix

__all__ = [
    "DIALECTS", "PRESETS", "CoolingConfig", "FirmwareConfig", "InflationConfig", "PolymerConfig", "ProcessConfig", "PumpConfig",
    "PunctureConfig", "RigConfig", "SerialConfig", "TankConfig", "UVConfig", "load_preset", "load_rig",
    "preset_table", "validation_messages", "RigError", "SenderError", "BrickProcessInput", "Command",
    "CurePlan", "DispensePlan", "ProcessProgram", "StepPlan", "plan_program", "program_gcode", "OUTPUT_NAMES",
    "run_sheet", "write_outputs", "FirmwareSettings", "PumpSettings", "firmware_settings", "klipper_fragment",
    "marlin_preamble", "TankMix", "solution_density", "tank_mix", "Journal", "SendReport", "Sender",
    "send_file", "Faults", "RigServer", "SimulatedRig",
]

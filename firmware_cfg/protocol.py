"""Marlin host-protocol helpers shared by the sender and the simulated rig.

A numbered line is ``N<n> <command>*<checksum>\\n`` where the checksum is the XOR of every byte before ``*``.
The rig answers ``ok N<last>`` (Marlin ADVANCED_OK style: the number of the last line it executed),
``Resend: <n>`` after ``Error:`` for a bad line, ``busy: processing`` while a long command runs, ``echo:`` for
information. LiquiFab rig extensions: ``M790`` reports the executed-line counter, ``M791`` completes a move
interrupted by a reset, ``M771`` sets plunger soft limits, ``M760`` fires the puncture jet.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass

STATE_RE = re.compile(
    r"^LF LAST:(\d+) PENDING:(\d+) BOOT:(\d+) T0:(-?\d+) T1:(-?\d+) D0:(\d+) D1:(\d+) HALTED:([01])"
    r" CFG:([0-9a-f]{8}) Q:(\d+)$"
)
OK_RE = re.compile(r"^ok(?: N(\d+))?\b")
RESEND_RE = re.compile(r"^(?:Resend|rs):\s*N?(\d+)\s*$")
META_PUMP_RE = re.compile(r"liquifab:pump T(\d) label=(\S+) steps_per_mm=([0-9.]+) area_mm2=([0-9.]+)")
RECOVERABLE_ERRORS = ("checksum mismatch", "Line Number is not Last Line Number+1", "No Checksum", "No Line Number")


def checksum(payload: bytes) -> int:
    """XOR of the bytes (Marlin's line checksum)."""
    value = 0
    for byte in payload:
        value ^= byte
    return value


def numbered(n: int, command: str) -> bytes:
    """``N<n> <command>*<checksum>\\n``."""
    body = f"N{n} {command}".encode("ascii")
    return body + f"*{checksum(body)}\n".encode("ascii")


def unnumbered(command: str) -> bytes:
    """``<command>*<checksum>\\n``: a query or state command that does not advance the line counter."""
    body = command.encode("ascii")
    return body + f"*{checksum(body)}\n".encode("ascii")


def code_of(line: str) -> str:
    """The command part of a G-code line (comments after ``;`` removed, whitespace stripped)."""
    return line.split(";", 1)[0].strip()


@dataclass(frozen=True)
class PumpMeta:
    tool: int
    label: str
    steps_per_mm: float
    area_mm2: float


@dataclass(frozen=True)
class Program:
    """A G-code file as the sender streams it: command ``i`` (1-based) is sent as line ``N<i>``."""

    commands: tuple[str, ...]
    pumps: tuple[PumpMeta, ...]

    @property
    def total(self) -> int:
        return len(self.commands)


def parse_program(text: str) -> Program:
    """Commands (non-empty, comments stripped) and the ``; liquifab:pump`` metadata of a rig.gcode file."""
    commands, pumps = [], []
    for raw in text.splitlines():
        match = META_PUMP_RE.search(raw)
        if match and raw.lstrip().startswith(";"):
            pumps.append(PumpMeta(int(match[1]), match[2], float(match[3]), float(match[4])))
        code = code_of(raw)
        if code:
            if "*" in code or any(ord(ch) > 126 or ord(ch) < 32 for ch in code):
                raise ValueError(f"G-code line {raw!r} contains '*' or a non-ASCII character")
            commands.append(code)
    return Program(tuple(commands), tuple(pumps))


def words(command: str) -> dict[str, str]:
    """Parameter letters of a command: ``G1 E1.5 F30`` -> {"G": "1", "E": "1.5", "F": "30"}."""
    out: dict[str, str] = {}
    for token in command.split():
        if token and token[0].isalpha():
            out.setdefault(token[0].upper(), token[1:])
    return out


def expected_duration_s(command: str) -> float:
    """Seconds the rig needs for ``command`` (dwell, plunger move, puncture pulse); 0 for instant ones."""
    w = words(command)
    head = command.split()[0].upper() if command.split() else ""
    try:
        if head == "G4":
            return float(w.get("S", 0) or 0) + float(w.get("P", 0) or 0) / 1000.0
        if head in ("G1", "G0") and "E" in w and "F" in w:
            feed = float(w["F"])
            return abs(float(w["E"])) / feed * 60.0 if feed > 0 else 0.0
        if head == "M760":
            return float(w.get("S", 0) or 0) / 1000.0
    except ValueError:
        return 0.0
    return 0.0


@dataclass(frozen=True)
class RigState:
    """Answer to ``M790``."""

    last: int
    pending: int
    boot: int
    position_steps: tuple[int, int]
    dispensed_steps: tuple[int, int]
    halted: bool
    cfg: str = "00000000"  # crc32 of the volatile settings (see modal_digest)
    query: int = 0  # the Q number of the M790 this answers


def parse_state(line: str) -> RigState | None:
    match = STATE_RE.match(line.strip())
    if not match:
        return None
    g = match.groups()
    return RigState(
        last=int(g[0]),
        pending=int(g[1]),
        boot=int(g[2]),
        position_steps=(int(g[3]), int(g[4])),
        dispensed_steps=(int(g[5]), int(g[6])),
        halted=g[7] == "1",
        cfg=g[8],
        query=int(g[9]),
    )


def format_state(state: RigState) -> str:
    return (
        f"LF LAST:{state.last} PENDING:{state.pending} BOOT:{state.boot} T0:{state.position_steps[0]} "
        f"T1:{state.position_steps[1]} D0:{state.dispensed_steps[0]} D1:{state.dispensed_steps[1]} "
        f"HALTED:{1 if state.halted else 0} CFG:{state.cfg} Q:{state.query}"
    )


_MODAL_HEADS = ("M92", "M203", "M201", "M771", "M83", "M82", "T0", "T1", "M42", "M106", "M107", "M3", "M5")


def modal_key(command: str) -> str | None:
    """The volatile setting a command sets (None if it sets none): the last command per key is the state."""
    parts = command.split()
    if not parts:
        return None
    head = parts[0].upper()
    if head not in _MODAL_HEADS:
        return None
    w = words(command)
    if head in ("M92", "M203", "M201", "M771"):
        return f"{head} T{w.get('T', '0')}"
    if head == "M42":
        return f"M42 P{w.get('P', '')}"
    if head in ("M83", "M82"):
        return "extrusion"
    if head in ("T0", "T1"):
        return "tool"
    if head in ("M106", "M107"):
        return "fan"
    return "uv"


def modal_digest(state: dict[str, str]) -> str:
    """crc32 (8 hex digits) of the key=command pairs, sorted by key."""
    text = "\n".join(f"{k}={v}" for k, v in sorted(state.items()))
    return f"{zlib.crc32(text.encode('ascii')) & 0xFFFFFFFF:08x}"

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
from dataclasses import dataclass, field

STATE_RE = re.compile(
    r"^LF LAST:(\d+) PENDING:(\d+) BOOT:(\d+) T0:(-?\d+) T1:(-?\d+) D0:(\d+) D1:(\d+) HALTED:([01])"
    r" CFG:([0-9a-f]{8}) Q:(\d+)$"
)
OK_RE = re.compile(r"^ok(?:\s+N(\d+))?\b")
# Marlin "Resend: 5", Repetier/Smoothie "rs 5" / "rs N5", OctoPrint's VirtualPrinter "Resend:5"
RESEND_RE = re.compile(r"^(?:Resend:|rs:?)\s*N?(\d+)\s*$", re.IGNORECASE)
META_PUMP_RE = re.compile(
    r"liquifab:pump T(\d) label=(\S+) steps_per_mm=([0-9.]+) area_mm2=([0-9.]+)(?: stepper=(\S+))?"
)
META_DIALECT_RE = re.compile(r"liquifab:dialect (\w+)")
META_SENDER_RE = re.compile(r"liquifab:sender uv_watchdog_s=([0-9.]+) confirm_execution=(true|false)")
RECOVERABLE_ERRORS = ("checksum mismatch", "Line Number is not Last Line Number+1", "No Checksum", "No Line Number")
# A firmware's answer that it did not run the command (Marlin's echo:, Klipper's "!! ", OctoPrint's VirtualPrinter).
REJECTIONS = ("unknown command", "invalid extruder", "cold extrusion prevented", "unknown g-code", "unknown m-code",
              "protected pin", "printer halted", "killed")


LINE_ERROR_RE = re.compile(r"checksum|line ?number|last line|expected line", re.IGNORECASE)


def is_line_error(text: str) -> bool:
    """An ``Error:`` about the transmission (checksum, line number): a resend follows, the command did not run."""
    return bool(LINE_ERROR_RE.search(text))


def is_rejection(line: str) -> bool:
    """True for a reply saying the firmware refused or could not run a command."""
    lowered = line.lower()
    return line.startswith("!!") or any(tag in lowered for tag in REJECTIONS)


POSITION_RE = re.compile(r"(?:^|\s)E:\s*(-?\d+(?:\.\d+)?)")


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
    stepper: str = ""  # Klipper manual_stepper name (klipper dialect)


# what a line does, for the sender: move (plunger), dwell, jet, uv-on, uv-off, exposure (Klipper's
# LIQUIFAB_UV_EXPOSE: UV on, dwell, UV off in one command), switch (valve, cooler), setup, other
LINE_KINDS = ("move", "dwell", "jet", "uv-on", "uv-off", "exposure", "switch", "setup", "other")


@dataclass(frozen=True)
class Program:
    """A G-code file as the sender streams it: command ``i`` (1-based) is sent as line ``N<i>``.

    Host commands (``@pause <text>``) are not sent and take no line number; ``host[i]`` lists those before line
    i (``host[total + 1]``: after the last). Everything the sender needs per line is computed once here, so the
    sender does O(1) work per line: ``dispensed[i]`` the forward steps per tool after lines 1..i, ``kinds``,
    ``durations_s``, ``uv_on[i - 1]`` (the UV source is on while line i runs), ``e_moves`` (tool and signed mm of
    a plunger move, else None).
    """

    commands: tuple[str, ...]
    pumps: tuple[PumpMeta, ...]
    dialect: str = "liquifab"
    host: dict[int, tuple[str, ...]] = field(default_factory=dict)
    dispensed: tuple[tuple[int, int], ...] = ((0, 0),)
    kinds: tuple[str, ...] = ()
    durations_s: tuple[float, ...] = ()
    uv_on: tuple[bool, ...] = ()
    e_moves: tuple[tuple[int, float] | None, ...] = ()
    uv_watchdog_s: float | None = None  # from ``; liquifab:sender`` (rig.uv.watchdog_margin_s)
    confirm_execution: bool | None = None  # from ``; liquifab:sender`` (rig.firmware.confirm_execution)

    @property
    def total(self) -> int:
        return len(self.commands)

    def dispensed_mm3(self, upto: int) -> tuple[float, float]:
        steps = self.dispensed[upto]
        meta = {p.tool: p for p in self.pumps}
        return tuple(  # type: ignore[return-value]
            steps[t] / meta[t].steps_per_mm * meta[t].area_mm2 if t in meta and meta[t].steps_per_mm else 0.0
            for t in (0, 1)
        )


def _klipper_params(command: str) -> dict[str, str]:
    out = {}
    for token in command.split()[1:]:
        key, sep, value = token.partition("=")
        if sep:
            out[key.upper()] = value
    return out


@dataclass
class _Lines:
    """The commands, host commands and ``; liquifab:`` metadata read from the lines of a rig.gcode."""

    commands: list[str] = field(default_factory=list)
    pumps: list[PumpMeta] = field(default_factory=list)
    host: dict[int, list[str]] = field(default_factory=dict)
    dialect: str = "liquifab"
    watchdog: float | None = None
    confirm: bool | None = None


def _read_lines(text: str) -> _Lines:
    """Split a rig.gcode into commands (``*`` and non-ASCII refused), ``@`` host commands and metadata."""
    out = _Lines()
    for raw in text.splitlines():
        stripped = raw.lstrip()
        if stripped.startswith(";"):
            match = META_PUMP_RE.search(raw)
            if match:
                out.pumps.append(PumpMeta(int(match[1]), match[2], float(match[3]), float(match[4]), match[5] or ""))
            match = META_DIALECT_RE.search(raw)
            if match:
                out.dialect = match[1]
            match = META_SENDER_RE.search(raw)
            if match:
                out.watchdog, out.confirm = float(match[1]), match[2] == "true"
        code = code_of(raw)
        if not code:
            continue
        if code.startswith("@"):
            out.host.setdefault(len(out.commands) + 1, []).append(code)
            continue
        if "*" in code or any(ord(ch) > 126 or ord(ch) < 32 for ch in code):
            raise ValueError(f"G-code line {raw!r} contains '*' or a non-ASCII character")
        out.commands.append(code)
    return out


class _Classifier:
    """Walks the commands in order, tracking tool, dispensed steps, Klipper positions and the UV output."""

    def __init__(self, pumps: list[PumpMeta]) -> None:
        """E.g. ``_Classifier(lines.pumps).classify("G1 E1.5 F30")``."""
        self.spmm = {p.tool: p.steps_per_mm for p in pumps}
        self.by_stepper = {p.stepper: p.tool for p in pumps if p.stepper}
        self.steps = [0, 0]
        self.tool = 0
        self.klipper_pos = {0: 0.0, 1: 0.0}
        self.uv = False

    def _manual_stepper(self, command: str) -> tuple[str, float, tuple[int, float] | None]:
        kp = _klipper_params(command)
        t = self.by_stepper.get(kp.get("STEPPER", ""))
        kind, duration, move = "setup", 0.0, None
        if t is not None and "SET_POSITION" in kp:
            self.klipper_pos[t] = float(kp["SET_POSITION"])
        if t is not None and "MOVE" in kp:
            target = float(kp["MOVE"])
            s = int(round(target * self.spmm.get(t, 0.0))) - int(round(self.klipper_pos[t] * self.spmm.get(t, 0.0)))
            if s > 0:
                self.steps[t] += s
            speed = float(kp.get("SPEED", 0) or 0)
            duration = abs(target - self.klipper_pos[t]) / speed if speed > 0 else 0.0
            kind, move = "move", (t, target - self.klipper_pos[t])
            self.klipper_pos[t] = target
        return kind, duration, move

    def classify(self, command: str) -> tuple[str, float, tuple[int, float] | None]:
        """The kind, expected duration (s) and plunger move ``(tool, mm)`` of one command; ValueError if malformed."""
        head = command.split()[0].upper()
        w = words(command)
        kind, duration, move = "other", 0.0, None
        if head in ("T0", "T1"):
            self.tool, kind = int(head[1]), "setup"
        elif head in ("G1", "G0") and "E" in w:
            mm = float(w["E"])
            s = int(round(mm * self.spmm.get(self.tool, 0.0)))
            if s > 0:
                self.steps[self.tool] += s
            feed = float(w.get("F", 0) or 0)
            duration = abs(mm) / feed * 60.0 if feed > 0 else 0.0
            kind, move = "move", (self.tool, mm)
        elif head == "MANUAL_STEPPER":
            kind, duration, move = self._manual_stepper(command)
        elif head == "G4":
            duration = float(w.get("S", 0) or 0) + float(w.get("P", 0) or 0) / 1000.0
            kind = "dwell"
        elif head == "M760" or head == "LIQUIFAB_JET":
            kp = _klipper_params(command)
            duration = float(w.get("S", 0) or 0) / 1000.0 if head == "M760" else float(kp.get("PULSE_MS", 0)) / 1000.0
            kind = "jet"
        elif head == "LIQUIFAB_UV_EXPOSE":  # UV on, dwell, UV off in one command: the UV is on while it runs
            duration, kind = float(_klipper_params(command).get("MS", 0)) / 1000.0, "exposure"
        elif head == "M3" or head == "LIQUIFAB_UV_ON":
            power = float(w.get("S", 255) or 0) if head == "M3" else 1.0
            self.uv = power > 0
            kind = "uv-on" if self.uv else "uv-off"
        elif head == "M5" or head == "LIQUIFAB_UV_OFF":
            self.uv, kind = False, "uv-off"
        elif head == "M42" or head == "SET_PIN" or head in ("M106", "M107"):
            kind = "switch"
        elif head in ("M92", "M203", "M201", "M204", "M302", "M83", "M82", "M771", "G92", "M110"):
            kind = "setup"
        return kind, duration, move


def parse_program(text: str) -> Program:
    """Commands (non-empty, comments stripped), host commands and the ``; liquifab:`` metadata of a rig.gcode."""
    lines = _read_lines(text)
    walker = _Classifier(lines.pumps)
    dispensed = [(0, 0)]
    kinds, durations, uv_flags, e_moves = [], [], [], []
    for command in lines.commands:
        uv_flags.append(walker.uv)
        try:
            kind, duration, move = walker.classify(command)
        except ValueError as error:
            raise ValueError(f"G-code line {command!r}: {error}") from None
        if kind == "exposure":
            uv_flags[-1] = True
        kinds.append(kind)
        durations.append(duration)
        e_moves.append(move)
        dispensed.append((walker.steps[0], walker.steps[1]))
    return Program(
        tuple(lines.commands), tuple(lines.pumps), lines.dialect, {k: tuple(v) for k, v in lines.host.items()},
        tuple(dispensed), tuple(kinds), tuple(durations), tuple(uv_flags), tuple(e_moves), lines.watchdog, lines.confirm,
    )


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


_MODAL_HEADS = ("M92", "M203", "M201", "M771", "M83", "M82", "T0", "T1", "M42", "M106", "M107", "M3", "M5",
                "M204", "M302", "SET_PIN", "LIQUIFAB_UV_ON", "LIQUIFAB_UV_OFF")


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
    if head in ("M204", "M302"):
        return head
    if head == "SET_PIN":
        pin = _klipper_params(command).get("PIN", "")
        return "uv" if pin == "uv" else "fan" if pin == "cooler" else f"SET_PIN {pin}"
    if head.startswith("LIQUIFAB_UV"):
        return "uv"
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

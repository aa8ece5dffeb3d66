"""Test doubles: a simulated LiquiFab rig speaking the Marlin host protocol, with fault injection.

Used by the tests and ``liquifab rig simulate`` (e.g. ``with RigServer(SimulatedRig()) as server: ...``).

The firmware model: two syringe pumps (T0, T1) counted in motor steps, valves (M42), puncture jet (M760), UV
(M3/M5), cooler (M106/M107). A numbered line is executed only if its number is the last executed + 1, so a
line can never run twice. Like Marlin's power-loss recovery, the rig keeps in non-volatile memory the last
executed line, the plunger positions and the progress of an interrupted long command; after a reset the
host reads them with ``M790`` and finishes the interrupted command with ``M791``.

Faults (seeded): corrupted bytes (both directions; bytes replaced by non-ASCII noise), dropped incoming
lines, lost ``ok``, delayed replies, a disconnect while a given line runs (the move goes on), a firmware
reset while a given line runs (volatile settings lost, the move stops half-way).

Transports: a TCP port on 127.0.0.1 (:class:`RigServer` with ``tcp_port``) or a pseudo-terminal (``pty=True``).
The transport reads on its own thread, like a firmware's serial interrupt: ``M112`` is acted on at once
(Marlin's emergency parser: UV off, pumps stop, the running command is abandoned) even while a long command
runs or the firmware hangs; every other line waits in the receive queue for the command loop.

``ok_format="plain"`` answers a bare ``ok`` and forgets its line counter on a reset, like stock Marlin without
ADVANCED_OK. ``uv_real_s`` is the wall-clock time the UV output was on (from ``M3`` to ``M5``, ``M112`` or a reset).
"""

from __future__ import annotations

import errno
import os
import queue
import random
import re
import select
import socket
import threading
import time
from dataclasses import dataclass, field

from .protocol import RigState, checksum, format_state, modal_digest, modal_key, words

_LINE_RE = re.compile(r"^N(\d+)\s+(.*)$")
# Marlin's defaults: BUFSIZE (command queue slots, the running command included), RX_BUFFER_SIZE (serial receive
# buffer in bytes) and BLOCK_BUFFER_SIZE (planner blocks). The simulator runs moves as it reads them, so its
# planner is always empty: it reports P = SIM_PLANNER_BLOCKS.
SIM_BUFSIZE = 4
SIM_RX_BUFFER_BYTES = 128
SIM_PLANNER_BLOCKS = 16
# Real seconds a reset takes before the ``start`` banner (Marlin's bootloader and setup take longer; any delay
# that lets the host see the banner after the lost replies will do).
RESET_DELAY_S = 0.01
# Poll period (real seconds) of a hung command loop waiting for M112, and the longest sleep of a running
# command between two progress updates (a finer step only costs CPU).
HANG_POLL_S = 0.005
COMMAND_STEP_S = 0.02
# How long the transport threads wait on the socket / queue before looking at the stop flag again.
TRANSPORT_POLL_S = 0.05
# Default interval (real seconds) of the ``busy: processing`` keepalive while a command runs (Marlin's default
# HOST_KEEPALIVE is 2 s; the tests use short ones so that the sender's busy handling is exercised quickly).
KEEPALIVE_S = 0.05
# The fault triggers (disconnect, reset, hang) act half-way through a long command.
FAULT_FRACTION = 0.5
# How long ``RigServer.stop`` waits for each of its threads to end (they poll every TRANSPORT_POLL_S).
THREAD_JOIN_S = 5.0


@dataclass(frozen=True)
class Faults:
    """Fault injection settings (rates are probabilities per line, 0..1)."""

    corrupt_rate: float = 0.0  # per line, each direction: one byte replaced by noise
    drop_rate: float = 0.0  # per incoming line: silently lost
    lose_ack_rate: float = 0.0  # per executed numbered line: its ok is not sent
    delay_s: float = 0.0  # a delayed reply waits this long (real seconds)
    delay_rate: float = 0.0  # per reply line: probability of the delay
    disconnect_at_line: int | None = None  # drop the connection while this line runs (once)
    reset_at_line: int | None = None  # reset the firmware while this line runs (once)
    hang_at_line: int | None = None  # the command loop hangs half-way through this line (only M112 is heard)
    lose_ack_lines: tuple[int, ...] = ()  # the ok of these numbered lines is not sent (once each)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("corrupt_rate", "drop_rate", "lose_ack_rate", "delay_rate"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} = {value} must be within [0, 1]")
        if self.delay_s < 0:
            raise ValueError("delay_s must be >= 0")


@dataclass
class _Pending:
    line: int
    command: str
    tool: int
    steps_total: int
    steps_done: int
    dwell_total_s: float
    dwell_done_s: float


class _Reset(Exception):
    pass


class _CommandError(Exception):
    pass


class _Args:
    """The parameter words of one command read as numbers, e.g. ``_Args("M92 T1 E400").num("E")`` -> 400.0."""

    def __init__(self, command: str) -> None:
        """Split ``command`` into its first word, its upper-cased head and its parameter letters."""
        self.word = command.split()[0]
        self.head = self.word.upper()
        self.w = words(command)

    def num(self, letter: str, default: float | None = None) -> float:
        """The value of ``letter`` (``default`` when absent or empty); _CommandError when required or not a number."""
        if letter not in self.w or self.w[letter] == "":
            if default is None:
                raise _CommandError(f"{self.head}: missing {letter}")
            return default
        try:
            return float(self.w[letter])
        except ValueError as exc:
            raise _CommandError(f"{self.head}: bad {letter} value {self.w[letter]!r}") from exc

    def tool(self, current: int) -> int:
        """The ``T`` parameter (``current`` when absent); _CommandError for a tool other than 0 or 1."""
        t = int(self.num("T", current))
        if t not in (0, 1):
            raise _CommandError(f"{self.head}: no tool T{t}")
        return t


class _Halted(Exception):
    pass


@dataclass
class _Volatile:
    tool: int = 0
    relative_e: bool = False
    steps_per_mm: dict = field(default_factory=lambda: {0: 100.0, 1: 100.0})
    max_feed_mm_s: dict = field(default_factory=lambda: {0: 1000.0, 1: 1000.0})
    limits_mm: dict = field(default_factory=dict)
    pins: dict = field(default_factory=dict)
    uv: int = 0
    fan: int = 0
    modal: dict = field(default_factory=dict)  # modal key -> last command (reported as CFG in M790)


class SimulatedRig:
    """The firmware. ``feed(raw_line)`` processes one received line; replies go to ``self.output``."""

    def __init__(self, faults: Faults | None = None, time_scale: float = 0.0, keepalive_s: float = KEEPALIVE_S,
                 ok_format: str = "advanced") -> None:
        if ok_format not in ("advanced", "plain"):
            raise ValueError(f"ok_format = {ok_format!r}: allowed advanced, plain")
        self.ok_format = ok_format
        self.faults = faults or Faults()
        self.rng = random.Random(self.faults.seed)
        self.time_scale = time_scale  # real seconds per simulated second
        self.keepalive_s = keepalive_s
        self.lock = threading.RLock()
        # non-volatile state (survives a reset)
        self.last = 0
        self.boot = 0
        self.position = {0: 0, 1: 0}
        self.dispensed = {0: 0, 1: 0}
        self.pending: _Pending | None = None
        self.halted = False
        # volatile
        self.v = _Volatile()
        self.uv_exposure_s = 0.0
        self.uv_real_s = 0.0  # wall-clock seconds with the UV output on
        self.uv_intervals: list[tuple[float, float]] = []  # (on, off) monotonic times
        self._uv_on_at: float | None = None
        self.stopping = False
        self.punctures: list[int] = []
        self.log: list[tuple] = []
        self.executed: dict[int, int] = {}
        self.counters = {"received": 0, "dropped": 0, "corrupt_in": 0, "corrupt_out": 0, "lost_ack": 0,
                         "delayed": 0, "rejected": 0, "resets": 0, "disconnects": 0}
        self._disconnect_done = False
        self._reset_done = False
        self._hang_done = False
        self._lost_once: set[int] = set()
        self.output = None  # callable(bytes) set by the transport
        self.buffer_free = None  # callable() -> free command slots, set by the transport (ADVANCED_OK's B)
        self.on_disconnect = None  # callable() set by the transport

    # ------------------------------------------------------------------ output
    def _emit(self, text: str) -> None:
        data = text.encode("ascii")
        f = self.faults
        if f.corrupt_rate and self.rng.random() < f.corrupt_rate and data:
            i = self.rng.randrange(len(data))
            data = data[:i] + bytes([self.rng.randrange(0x80, 0x100)]) + data[i + 1:]
            self.counters["corrupt_out"] += 1
        if f.delay_s and f.delay_rate and self.rng.random() < f.delay_rate:
            self.counters["delayed"] += 1
            time.sleep(f.delay_s)
        if self.output is not None:
            self.output(data + b"\n")

    def _ok(self, numbered: bool) -> None:
        lose_now = numbered and self.last in self.faults.lose_ack_lines and self.last not in self._lost_once
        if lose_now or (numbered and self.faults.lose_ack_rate and self.rng.random() < self.faults.lose_ack_rate):
            self._lost_once.add(self.last)
            self.counters["lost_ack"] += 1
            self.log.append(("lost-ack", self.last))
            return
        self._emit(self._ok_text())

    def _ok_text(self) -> str:
        """``ok``, or ADVANCED_OK's ``ok N<last> P<planner free> B<command slots free>``."""
        if self.ok_format == "plain":
            return "ok"
        free = self.buffer_free() if self.buffer_free is not None else SIM_BUFSIZE - 1
        return f"ok N{self.last} P{SIM_PLANNER_BLOCKS} B{free}"

    def set_uv(self, power: int) -> None:
        """Switch the UV output, measuring the real time it is on."""
        now = time.monotonic()
        if power > 0 and self._uv_on_at is None:
            self._uv_on_at = now
        elif power <= 0 and self._uv_on_at is not None:
            self.uv_real_s += now - self._uv_on_at
            self.uv_intervals.append((self._uv_on_at, now))
            self._uv_on_at = None
        self.v.uv = max(0, power)

    def emergency(self) -> None:
        """M112 from the emergency parser: halt, UV off, the running command stops (no lock: it may be busy)."""
        self.halted = True
        self.set_uv(0)
        self.log.append(("halt", self.last))
        self._emit("Error:Printer halted. kill() called!")

    def state(self, query: int = 0) -> RigState:
        return RigState(
            last=self.last,
            pending=self.pending.line if self.pending else 0,
            boot=self.boot,
            position_steps=(self.position[0], self.position[1]),
            dispensed_steps=(self.dispensed[0], self.dispensed[1]),
            halted=self.halted,
            cfg=modal_digest(self.v.modal),
            query=query,
        )

    def banner(self) -> None:
        self._emit("start")
        self._emit("echo:LiquiFab rig simulator (Marlin host protocol, ADVANCED_OK, M790/M791)")

    # ------------------------------------------------------------------ input
    def feed(self, raw: bytes) -> None:
        with self.lock:
            self._feed(raw)

    def _feed(self, raw: bytes) -> None:
        raw = raw.rstrip(b"\r\n")
        if not raw.strip():
            return
        self.counters["received"] += 1
        emergency = b"M112" in raw
        f = self.faults
        if not emergency and f.drop_rate and self.rng.random() < f.drop_rate:
            self.counters["dropped"] += 1
            self.log.append(("drop", raw.decode("ascii", "replace")))
            return
        if not emergency and f.corrupt_rate and self.rng.random() < f.corrupt_rate:
            i = self.rng.randrange(len(raw))
            raw = raw[:i] + bytes([self.rng.randrange(0x80, 0x100)]) + raw[i + 1:]
            self.counters["corrupt_in"] += 1
        if emergency:
            self.emergency()
            return
        if self.halted:
            self._emit("Error:Printer halted. kill() called!")
            return
        try:
            text = raw.decode("ascii").strip()
            if any(ord(ch) < 32 or ord(ch) > 126 for ch in text):
                raise UnicodeDecodeError("ascii", raw, 0, 1, "control")
        except UnicodeDecodeError:
            self._line_error("checksum mismatch")
            return
        number = None
        if "*" in text:
            body, _, given = text.rpartition("*")
            if not given.strip().isdigit() or checksum(body.encode("ascii")) != int(given):
                self._line_error("checksum mismatch")
                return
            text = body.strip()
        match = _LINE_RE.match(text)
        if match:
            if "*" not in raw.decode("ascii"):
                self._line_error("No Checksum with line number")
                return
            number, command = int(match[1]), match[2].strip()
            if number != self.last + 1 and not command.upper().startswith("M110"):
                self._line_error("Line Number is not Last Line Number+1")
                return
        else:
            command = text
        self._run(command, number)

    def _line_error(self, message: str) -> None:
        self.counters["rejected"] += 1
        self._emit(f"Error:{message}, Last Line: {self.last}")
        self._emit(f"Resend: {self.last + 1}")
        self._emit(self._ok_text())

    # ------------------------------------------------------------------ execution
    def _run(self, command: str, number: int | None) -> None:
        try:
            self._execute(command, number)
        except _CommandError as error:
            if number is not None:
                self.last = number
                self.log.append(("error", number, command, str(error)))
            self._emit(f"Error:{error}")
            self._ok(False)
            return
        except _Reset:
            self._do_reset()
            return
        except _Halted:
            return
        key = modal_key(command)
        if key is not None:
            self.v.modal[key] = command
        if number is not None and not command.upper().startswith("M110"):
            self.last = number
            self.executed[number] = self.executed.get(number, 0) + 1
            self.log.append(("exec", number, command))
        try:
            self._fault_point(number)  # instant commands: the faults hit after execution, before the ok
        except _Reset:
            self._do_reset()
            return
        except _Halted:
            return
        self._ok(number is not None)

    def _fault_point(self, number: int | None) -> None:
        """Mid-command fault triggers (called half-way through a long command)."""
        f = self.faults
        if number is not None and number == f.disconnect_at_line and not self._disconnect_done:
            self._disconnect_done = True
            self.counters["disconnects"] += 1
            self.log.append(("disconnect", number))
            if self.on_disconnect is not None:
                self.on_disconnect()
        if number is not None and number == f.reset_at_line and not self._reset_done:
            self._reset_done = True
            raise _Reset
        if number is not None and number == f.hang_at_line and not self._hang_done:
            self._hang_done = True
            self.counters["hangs"] = self.counters.get("hangs", 0) + 1
            self.log.append(("hang", number))
            while not self.halted and not self.stopping:
                time.sleep(HANG_POLL_S)
            raise _Halted

    def _do_reset(self) -> None:
        self.counters["resets"] += 1
        self.boot += 1
        self.set_uv(0)
        self.v = _Volatile()
        if self.ok_format == "plain":  # stock Marlin: the line counter and the move in progress are gone
            self.last = 0
            self.pending = None
        self.log.append(("reset", self.pending.line if self.pending else self.last))
        time.sleep(RESET_DELAY_S)
        self.banner()

    def _sleep(self, sim_s: float, number: int | None, on_fraction=None) -> None:
        """Run a long command for ``sim_s`` simulated seconds, with busy keepalives and the mid-point faults."""
        real = sim_s * self.time_scale
        start = time.monotonic()
        last_busy = start
        half_done = False
        while True:
            now = time.monotonic()
            fraction = 1.0 if real <= 0 else min(1.0, (now - start) / real)
            if on_fraction is not None:
                on_fraction(fraction)
            if not half_done and fraction >= FAULT_FRACTION:
                half_done = True
                self._fault_point(number)
            if fraction >= 1.0:
                return
            if self.halted:
                raise _Halted
            if now - last_busy >= self.keepalive_s:
                self._emit("busy: processing")
                last_busy = now
            time.sleep(min(self.keepalive_s, max(0.0, start + real - now), COMMAND_STEP_S))

    def _progress_move(self, pending: _Pending, number: int | None) -> None:
        """Move the plunger for the rest of ``pending``, updating position and dispensed steps as it goes."""
        remaining_steps = pending.steps_total - pending.steps_done
        feed_mm_s = self._feed_of(pending.command, pending.tool)
        spmm = self.v.steps_per_mm[pending.tool] or 1.0
        duration = abs(remaining_steps) / spmm / feed_mm_s if feed_mm_s > 0 else 0.0
        start_done = pending.steps_done

        def advance(fraction: float) -> None:
            target = start_done + int(round(remaining_steps * fraction)) if fraction < 1.0 else pending.steps_total
            delta = target - pending.steps_done
            if delta:
                self.position[pending.tool] += delta
                if delta > 0:
                    self.dispensed[pending.tool] += delta
                pending.steps_done = target

        self._sleep(duration, number, advance)

    def _feed_of(self, command: str, tool: int) -> float:
        w = words(command)
        try:
            feed = float(w.get("F", 0)) / 60.0
        except ValueError:
            feed = 0.0
        limit = self.v.max_feed_mm_s.get(tool, 1000.0)
        return min(feed, limit) if feed > 0 else limit

    def _execute(self, command: str, number: int | None) -> None:
        """Run one command: a setting, a machine action or a host query; unknown commands are echoed back."""
        args = _Args(command)
        if not (self._execute_setting(args) or self._execute_action(args, command, number) or self._execute_host(args)):
            self._emit(f'echo:Unknown command: "{command}"')

    def _execute_setting(self, args: _Args) -> bool:
        """Tool, E mode, steps/mm, feed limit, soft limits and position (the modal settings); False if not one."""
        head = args.head
        if head in ("T0", "T1"):
            self.v.tool = int(head[1])
        elif head == "M83":
            self.v.relative_e = True
        elif head == "M82":
            self.v.relative_e = False
        elif head == "M92":
            self.v.steps_per_mm[args.tool(self.v.tool)] = args.num("E")
        elif head == "M203":
            self.v.max_feed_mm_s[args.tool(self.v.tool)] = args.num("E")
        elif head == "M201" or head in ("M500", "M400", "M84", "M17", "M18", "M204", "M302", "M117"):
            pass
        elif head == "M771":
            self.v.limits_mm[args.tool(self.v.tool)] = (args.num("S", 0.0), args.num("L"))
        elif head == "G92":
            self.position[self.v.tool] = int(round(args.num("E", 0.0) * self.v.steps_per_mm[self.v.tool]))
        else:
            return False
        return True

    def _execute_move(self, args: _Args, command: str, number: int | None) -> None:
        """A relative plunger move (``G1 E``), refused outside the soft limits; recorded as pending while it runs."""
        if "E" not in args.w:
            return
        if not self.v.relative_e:
            raise _CommandError("absolute E is not supported by the syringe firmware; send M83 first")
        tool = self.v.tool
        spmm = self.v.steps_per_mm[tool]
        steps = int(round(args.num("E") * spmm))
        new = self.position[tool] + steps
        if tool in self.v.limits_mm:
            low, high = self.v.limits_mm[tool]
            if not (round(low * spmm) <= new <= round(high * spmm)):
                raise _CommandError(
                    f"soft limit: T{tool} plunger would move to {new / spmm:.4f} mm, outside "
                    f"[{low:.4f}, {high:.4f}] mm"
                )
        pending = _Pending(number or 0, command, tool, steps, 0, 0.0, 0.0)
        if number is not None:
            self.pending = pending
        self._progress_move(pending, number)
        self.pending = None

    def _execute_action(self, args: _Args, command: str, number: int | None) -> bool:
        """Moves, dwells, valves, jets, UV, cooler and operator pauses; False if ``args`` is none of them."""
        head = args.head
        if head in ("G1", "G0"):
            self._execute_move(args, command, number)
        elif head == "G4":
            seconds = args.num("S", 0.0) + args.num("P", 0.0) / 1000.0
            self._dwell(command, seconds, number)
        elif head == "M42":
            self.v.pins[int(args.num("P"))] = int(args.num("S"))
        elif head == "M760":
            self.punctures.append(int(args.num("P")))
            self._sleep(args.num("S", 100.0) / 1000.0, number)
        elif head == "M3":
            self.set_uv(int(args.num("S", 255.0)))
        elif head == "M5":
            self.set_uv(0)
        elif head == "M106":
            self.v.fan = int(args.num("S", 255.0))
        elif head == "M107":
            self.v.fan = 0
        elif head == "M0" or head == "M1":
            self._emit("busy: paused for user")
            self._emit("echo:" + command[len(args.word):].strip() + " (simulated operator: confirmed)")
        else:
            return False
        return True

    def _execute_host(self, args: _Args) -> bool:
        """Line counter, position, firmware info and the recovery pair M790/M791; False if not one of them."""
        head = args.head
        if head == "M110":
            self.last = int(args.num("N"))
            if self.last == 0:  # a new run: forget the interrupted command and the settings record
                self.pending = None
                self.v.modal.clear()
            elif self.pending and self.pending.line != self.last + 1:
                self.pending = None
        elif head == "M114":
            t = self.v.tool
            self._emit(f"X:0.00 Y:0.00 Z:0.00 E:{self.position[t] / self.v.steps_per_mm[t]:.5f} Count E:{self.position[t]}")
        elif head == "M115":
            self._emit("FIRMWARE_NAME:LiquiFab-Sim 1.0 PROTOCOL_VERSION:1.0 EXTRUDER_COUNT:2")
            self._emit("Cap:ADVANCED_OK:1")
            self._emit("Cap:HOST_KEEPALIVE:1")
        elif head == "M790":
            self._emit(format_state(self.state(int(args.num("Q", 0.0)))))
        elif head == "M791":
            self._complete_pending()
        else:
            return False
        return True

    def _dwell(self, command: str, seconds: float, number: int | None, done: float = 0.0) -> None:
        pending = _Pending(number or 0, command, self.v.tool, 0, 0, seconds, done)
        if number is not None:
            self.pending = pending
        start_done = done
        uv_on = self.v.uv > 0

        def track(fraction: float) -> None:
            new_done = start_done + (seconds - start_done) * fraction
            if uv_on:
                self.uv_exposure_s += new_done - pending.dwell_done_s
            pending.dwell_done_s = new_done

        self._sleep(seconds - done, number, track)
        self.pending = None

    def _complete_pending(self) -> None:
        p = self.pending
        if p is None:
            self._emit("echo:M791: nothing to complete")
            return
        if p.steps_total:
            if not self.v.relative_e or p.tool not in self.v.steps_per_mm:
                raise _CommandError("M791: restore the settings (M92, M83) before completing a move")
            self._progress_move(p, None)
        elif p.dwell_total_s:
            self._dwell(p.command, p.dwell_total_s, None, p.dwell_done_s)
        self.pending = None
        self.last = p.line
        self.executed[p.line] = self.executed.get(p.line, 0) + 1
        self.log.append(("exec", p.line, p.command + " (completed by M791)"))


# ---------------------------------------------------------------------- transports


class RigServer:
    """Serve a :class:`SimulatedRig` on a TCP port (127.0.0.1) or a pseudo-terminal, in a thread."""

    def __init__(self, rig: SimulatedRig, *, pty: bool = False, tcp_port: int = 0, host: str = "127.0.0.1",
                 baud: int | None = None, bufsize: int = SIM_BUFSIZE,
                 rx_buffer_bytes: int = SIM_RX_BUFFER_BYTES) -> None:
        """Serve ``rig`` on a pty or TCP; ``baud`` paces the bytes like a UART. Like Marlin, the firmware holds
        ``bufsize`` commands (the running one included) and ``rx_buffer_bytes`` of serial input behind them; a line
        that finds both full is lost (counted as ``overflow``), e.g. ``RigServer(SimulatedRig(), pty=True)``."""
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError("the simulator only listens on the loopback interface")
        if baud is not None and not 1200 <= baud <= 4_000_000:
            raise ValueError(f"baud = {baud}: allowed 1200..4000000 bit/s")
        if not 1 <= bufsize <= 1000 or not 1 <= rx_buffer_bytes <= 1_000_000:
            raise ValueError(f"bufsize = {bufsize} (allowed 1..1000), rx_buffer_bytes = {rx_buffer_bytes} "
                             "(allowed 1..1000000)")
        self.rig = rig
        self.bufsize = bufsize
        self.rx_buffer_bytes = rx_buffer_bytes
        self._waiting: list[int] = []  # byte counts of the lines received and not yet finished, in order
        self._waiting_lock = threading.Lock()
        self.max_waiting = 0  # most lines the firmware held at once (queue and receive buffer): lines in flight
        rig.counters.setdefault("overflow", 0)
        rig.buffer_free = lambda: max(0, self.bufsize - len(self._waiting))
        # a pty or a socket has no baud rate: with ``baud`` every byte takes 10 bit times each way (8N1), like a UART
        self.byte_s = 10.0 / baud if baud else 0.0
        self._in_free = self._out_free = 0.0
        self.bytes_in = self.bytes_out = 0  # bytes received (lines, with their newline) and sent
        self.use_pty = pty
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._conn: socket.socket | None = None
        self._out_lock = threading.Lock()
        self._discard_output = False
        self._inbox: queue.Queue[tuple[float, bytes]] = queue.Queue()
        self._executor: threading.Thread | None = None
        if pty:
            self.master, self.slave = os.openpty()
            import tty

            tty.setraw(self.slave)
            tty.setraw(self.master)
            os.set_blocking(self.master, False)
            self.url = os.ttyname(self.slave)
        else:
            self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.listener.bind((host, tcp_port))
            self.listener.listen(4)
            self.listener.settimeout(TRANSPORT_POLL_S)
            self.port = self.listener.getsockname()[1]
            self.url = f"socket://{host}:{self.port}"
        rig.output = self._write
        rig.on_disconnect = self._disconnect

    # output side -------------------------------------------------------
    def _write(self, data: bytes) -> None:
        with self._out_lock:
            if self._discard_output:
                return
            self.bytes_out += len(data)
            if self.byte_s:
                self._out_free = max(self._out_free, time.monotonic()) + len(data) * self.byte_s
                delay = self._out_free - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            if self.use_pty:
                try:
                    os.write(self.master, data)
                except OSError as error:  # nobody reading, buffer full: the bytes are lost like on a wire
                    if error.errno not in (errno.EAGAIN, errno.EIO):
                        raise
            elif self._conn is not None:
                try:
                    self._conn.sendall(data)
                except OSError:
                    self._conn = None

    def _disconnect(self) -> None:
        with self._out_lock:
            if self.use_pty:
                self._discard_output = True  # a pty cannot hang up: the rig goes silent until the move ends
            elif self._conn is not None:
                try:
                    self._conn.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                self._conn.close()
                self._conn = None

    # input side --------------------------------------------------------
    def start(self) -> RigServer:
        self._executor = threading.Thread(target=self._execute_forever, name="rig-sim-exec", daemon=True)
        self._executor.start()
        self._thread = threading.Thread(target=self.serve_forever, name="rig-sim", daemon=True)
        self._thread.start()
        return self

    def _receive(self, line: bytes) -> None:
        """The serial interrupt: M112 acts at once (emergency parser), anything else waits for the command loop."""
        self.bytes_in += len(line) + 1
        if b"M112" in line:
            self.rig.counters["received"] += 1
            self.rig.emergency()
        else:
            if self.byte_s:  # the line is there once its last byte has crossed the wire
                self._in_free = max(self._in_free, time.monotonic()) + (len(line) + 1) * self.byte_s
            with self._waiting_lock:  # the command queue, then the serial receive buffer behind it
                in_rx = sum(self._waiting[self.bufsize:]) + len(line) + 1
                if len(self._waiting) >= self.bufsize and in_rx > self.rx_buffer_bytes:
                    self.rig.counters["overflow"] += 1
                    self.rig.log.append(("overflow", line.decode("ascii", "replace")))
                    return
                self._waiting.append(len(line) + 1)
                self.max_waiting = max(self.max_waiting, len(self._waiting))
            self._inbox.put((self._in_free, line))

    def _execute_forever(self) -> None:
        while not self._stop.is_set():
            try:
                arrival, line = self._inbox.get(timeout=TRANSPORT_POLL_S)
            except queue.Empty:
                continue
            delay = arrival - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            try:
                self.rig.feed(line)
            finally:
                with self._waiting_lock:
                    self._waiting.pop(0)
            if self._discard_output:  # the "disconnect" is over once the command has finished
                with self._out_lock:
                    self._discard_output = False

    def stop(self) -> None:
        self._stop.set()
        self.rig.stopping = True
        if self._thread is not None:
            self._thread.join(timeout=THREAD_JOIN_S)
        if self._executor is not None:
            self._executor.join(timeout=THREAD_JOIN_S)
        if self.use_pty:
            for fd in (self.master, self.slave):
                try:
                    os.close(fd)
                except OSError:
                    pass
        else:
            self.listener.close()
            if self._conn is not None:
                self._conn.close()

    def __enter__(self) -> RigServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def serve_forever(self) -> None:
        if self.use_pty:
            self.rig.banner()
            self._serve_fd()
            return
        while not self._stop.is_set():
            try:
                conn, _ = self.listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._out_lock:
                self._conn = conn
            self.rig.banner()
            self._serve_socket(conn)

    def _serve_socket(self, conn: socket.socket) -> None:
        buffer = b""
        while not self._stop.is_set():
            if self._conn is not conn:
                return  # dropped by a fault
            try:
                ready, _, _ = select.select([conn], [], [], TRANSPORT_POLL_S)
            except (OSError, ValueError):
                return
            if not ready:
                continue
            try:
                chunk = conn.recv(4096)
            except OSError:
                chunk = b""
            if not chunk:
                with self._out_lock:
                    if self._conn is conn:
                        self._conn = None
                conn.close()
                return
            buffer += chunk
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                self._receive(line)
            if self._conn is not conn:
                conn.close()
                return

    def _serve_fd(self) -> None:
        buffer = b""
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.master], [], [], TRANSPORT_POLL_S)
            except (OSError, ValueError):
                return
            if not ready:
                continue
            try:
                chunk = os.read(self.master, 4096)
            except BlockingIOError:
                continue
            except OSError:
                return
            buffer += chunk
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                self._receive(line)

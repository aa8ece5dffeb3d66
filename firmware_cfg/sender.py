"""Fault-tolerant G-code sender over pyserial (a device, ``socket://``, ``loop://``, any pyserial URL).

Numbered lines (``N<n> <cmd>*<checksum>``): one in flight with a plain ``ok``, several when the firmware reports
ADVANCED_OK's ``B<free slots>`` (:mod:`firmware_cfg.window`, bounded by the firmware's command queue and serial
receive buffer). Two protocols, chosen by the program's dialect (``; liquifab:dialect``, see
firmware_cfg/README.md); e.g. ``Sender("/dev/ttyACM0", journal=Path("rig.gcode.journal")).send(text)``:

- **liquifab** (the LiquiFab rig firmware): ``ok N<n>`` means line n *ran*; after a timeout, a doubtful resend
  request, a reset or a reconnect the sender asks the rig (``M790``) which line it ran last, finishes an
  interrupted command with ``M791`` and restores the volatile settings.
- **marlin** (stock Marlin, OctoPrint's VirtualPrinter, Klipper's serial port; dialects ``marlin`` and
  ``klipper``): a plain ``ok`` or ADVANCED_OK's ``ok N<n>`` means the line was *accepted*; ``Resend:``/``rs``
  after any ``Error:`` resends; ``busy:`` extends the timeout; ``echo:Unknown command`` and other rejections
  stop the run; ``start`` (a reset) sets the line counter, replays the settings and resends the line in flight
  when that is safe; after a doubt (timeout, garbled reply) the sender resynchronises with ``M400`` + ``M114``
  and resends the line as a probe (the firmware's line-number check rejects a duplicate); whether a plunger move
  ran is checked against the ``M114`` position. With ``confirm_execution`` each move, dwell, valve, jet and UV
  line is followed by ``M400`` and journaled only after its ``ok`` (the command has run, not only been queued).

In both, a **UV watchdog** switches the UV source off (the dialect's UV-off command) when no reply arrives within
the planned duration plus ``uv_watchdog_s`` while the UV is on, and stops the rig (``M112``: pumps stop, and the
firmware switches the UV output off) if the rig does not answer at once. Every acknowledged line is appended to
the journal and fsync'ed; progress is O(1) per line (prefix sums computed once by :func:`parse_program`).
On an unrecoverable error the sender sends ``M112`` and raises :class:`SenderError` naming the line.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import serial

from .errors import SenderError
from .protocol import (
    OK_RE,
    POSITION_RE,
    RESEND_RE,
    Program,
    RigState,
    is_line_error,
    is_rejection,
    modal_digest,
    modal_key,
    numbered,
    parse_program,
    parse_state,
    unnumbered,
)
from .window import MAX_IN_FLIGHT, RX_BUFFER_BYTES, WindowedStreaming

JOURNAL_MAGIC = "# liquifab-journal v1"
# A plunger move is taken as run when M114's E moved by the line's travel within this many mm (Marlin prints
# E with 2 decimals in its short report; 0.02 mm is 32 steps at 1600 steps/mm, far below any planned move).
POSITION_TOLERANCE_MM = 0.02
# Lines whose repetition cannot change the result (settings, tool select, valve / cooler / UV-off switches, waits):
# a doubtful one of these may run again.
_REPEATABLE_KINDS = ("setup", "switch", "uv-off", "uv-on", "other")
# Lines with an effect in the world; with confirm_execution they are journaled after M400's ok.
_EFFECT_KINDS = ("move", "dwell", "jet", "uv-on", "uv-off", "exposure", "switch")
_UV_OFF = {"liquifab": "M5", "marlin": "M5", "klipper": "LIQUIFAB_UV_OFF"}
# liquifab protocol: the journal is fsync'ed at most this long after a line was acknowledged (group commit). The
# rig's executed-line counter is non-volatile, so after a host crash the sender acknowledges the lines the rig ran
# beyond the journal from that counter (M790) and never runs one twice; the marlin protocol fsyncs every line.
JOURNAL_GROUP_S = 0.05
# Read poll (s) of the serial port: the longest a reply waits in the OS buffer before the sender looks at it.
READ_POLL_S = 0.02
# A write that cannot go out within this many seconds means the link is gone (a disconnect).
WRITE_TIMEOUT_S = 2.0
# Seconds of replies read and dropped after opening (leftovers of an earlier run) and after a reconnect.
OPEN_DRAIN_S = 0.05
# Seconds for the stock-firmware banner after opening (Marlin prints start, echo lines and its SD status on reset)
# and after a restart (``start``) before the sender talks again.
BANNER_DRAIN_S = 0.2
RESTART_DRAIN_S = 0.3
# After the UV watchdog fires, the rig gets this many answer attempts of timeout_s each (a lossy link may eat one)
# before the sender stops it with M112: the UV is on at most planned + uv_watchdog_s + 3 * timeout_s.
WATCHDOG_ATTEMPTS = 3


@dataclass(frozen=True)
class SendReport:
    """What the sender did (all counts are lines or events)."""

    url: str
    lines_total: int
    acknowledged: tuple[int, ...]  # line numbers acknowledged in this session, in order
    first_line: int  # first line this session had to send (> 1 on resume)
    resends: int
    timeouts: int
    reconnects: int
    recoveries: int
    completed_by_m791: int
    dispensed_steps: tuple[int, int]  # T0, T1 forward steps of all acknowledged lines (journal included)
    dispensed_mm3: tuple[float, float]
    duration_s: float
    events: tuple[str, ...]
    finished: bool
    stopped_at: int | None = None
    protocol: str = "liquifab"
    watchdog_trips: int = 0
    operator_steps: int = 0
    bytes_sent: int = 0  # program lines as sent (numbered, with checksum), not counting queries

    @property
    def lines_per_s(self) -> float:
        return len(self.acknowledged) / self.duration_s if self.duration_s > 0 else 0.0


class Journal:
    """Append-only record of acknowledged line numbers (one ``ack <n>`` per line, fsync'ed).

    The file is created with the first acknowledged line (header and line in one write), so a run that
    acknowledged nothing leaves no journal; a header-only journal left by an older version counts as no run.
    """

    def __init__(self, path: Path | None, program_text: str, total: int, resume: bool, fsync: bool = True) -> None:
        self.path = Path(path) if path else None
        self.fsync = fsync
        self.digest = hashlib.sha256(program_text.encode("utf-8")).hexdigest()
        self.acked: list[int] = []
        self.last = 0
        self.header = f"{JOURNAL_MAGIC} sha256={self.digest} lines={total}\n"
        self._file = None
        self._pending = False
        self._synced_at = 0.0
        if self.path is None or not self.path.exists() or self.path.stat().st_size == 0:
            return
        lines = self.path.read_text(encoding="ascii", errors="replace").splitlines()
        acks = [line for line in lines[1:] if line.startswith("ack ")]
        if not acks and lines and lines[0].startswith(JOURNAL_MAGIC):
            return  # header only: nothing was acknowledged, nothing to resume
        if not resume:
            raise SenderError(
                f"journal {self.path} already exists: pass --resume to continue that run, or remove it to start over"
            )
        if not lines or lines[0] != self.header.rstrip("\n"):
            raise SenderError(f"journal {self.path} belongs to a different program (sha256 mismatch)")
        for line in acks:
            parts = line.split()
            if len(parts) == 2 and parts[1].isdigit():
                self.acked.append(int(parts[1]))
        self.last = max(self.acked, default=0)
        self._file = open(self.path, "a", encoding="ascii")  # noqa: SIM115

    def ack(self, n: int, durable: bool = True) -> None:
        """Append ``ack n``; with ``durable`` fsync now, else at the next :meth:`sync` (the sender fsyncs while
        the next line is on the wire, so the journal is at most one line behind the rig's executed counter)."""
        self.acked.append(n)
        self.last = max(self.last, n)
        if self.path is None:
            return
        if self._file is None:
            self._file = open(self.path, "w", encoding="ascii")  # noqa: SIM115
            self._file.write(self.header + f"ack {n}\n")
            self._pending = True
            self.sync()
            if self.fsync:  # the new file's directory entry too
                fd = os.open(self.path.parent, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            return
        self._file.write(f"ack {n}\n")
        self._pending = True
        if durable:
            self.sync()
        else:
            self._file.flush()

    def sync(self) -> None:
        """Make every appended line durable (flush and fsync)."""
        if self._file is None or not self._pending:
            return
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())
        self._pending = False
        self._synced_at = time.monotonic()

    def sync_due(self, lag_s: float) -> None:
        """Group commit: fsync once the oldest line not yet durable is ``lag_s`` old."""
        if self._pending and time.monotonic() - self._synced_at >= lag_s:
            self.sync()

    def _sync(self) -> None:
        self._pending = True
        self.sync()

    def close(self) -> None:
        if self._file is not None:
            self.sync()
            self._file.close()
            self._file = None


class _Disconnected(Exception):
    pass


@dataclass
class _Reply:
    """Everything the rig said in answer to one line, up to its ok (or the deadline)."""

    ok: bool = False
    ok_n: int | None = None
    resend: int | None = None
    errors: list[str] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)
    garbled: bool = False
    start: bool = False
    halted: bool = False
    timeout: bool = False
    watchdog: bool = False
    position_e: float | None = None


def _auto_operator(text: str) -> None:
    """Default operator for ``@pause`` steps in library use: confirm at once (the CLI asks a person)."""


class Sender(WindowedStreaming):
    """Stream a program to the rig; see the module docstring for the protocols."""

    def __init__(
        self,
        url: str,
        *,
        baud: int = 115200,
        journal: Path | None = None,
        timeout_s: float = 2.0,
        long_timeout_s: float = 30.0,
        window: int = 64,
        max_retries: int = 12,
        reconnect_attempts: int = 20,
        reconnect_delay_s: float = 0.5,
        fsync: bool = True,
        time_scale: float = 1.0,
        keepalive_s: float = 2.0,
        progress: Callable[[int, int, tuple[float, float]], None] | None = None,
        uv_watchdog_s: float | None = None,
        confirm_execution: bool | None = None,
        operator: Callable[[str], None] | None = None,
        protocol: str = "auto",
        max_in_flight: int = MAX_IN_FLIGHT,
        rx_buffer_bytes: int = RX_BUFFER_BYTES,
    ) -> None:
        if protocol not in ("auto", "liquifab", "marlin"):
            raise ValueError(f"protocol = {protocol!r}: allowed auto, liquifab, marlin")
        self.url = url
        self.baud = baud
        self.journal_path = journal
        self.timeout_s = timeout_s
        self.long_timeout_s = long_timeout_s
        self.window = window
        self.max_retries = max_retries
        self.reconnect_attempts = reconnect_attempts
        self.reconnect_delay_s = reconnect_delay_s
        self.fsync = fsync
        self.time_scale = time_scale  # real seconds per program second (1 for a real rig; a simulator may be faster)
        self.keepalive_s = keepalive_s  # the rig's busy: interval (Marlin's default 2 s)
        self.progress = progress
        # None: the program's ``; liquifab:sender`` values (rig.uv.watchdog_margin_s, rig.firmware.confirm_execution)
        self._uv_watchdog_option = uv_watchdog_s
        self._confirm_option = confirm_execution
        self.uv_watchdog_s = 2.0 if uv_watchdog_s is None else uv_watchdog_s  # real s beyond a UV line's plan
        self.confirm_execution = True if confirm_execution is None else confirm_execution
        self.operator = operator or _auto_operator
        self.protocol = protocol
        if not 1 <= max_in_flight <= 1000:
            raise ValueError(f"max_in_flight = {max_in_flight}: allowed 1..1000 lines")
        if not 16 <= rx_buffer_bytes <= 1_000_000:
            raise ValueError(f"rx_buffer_bytes = {rx_buffer_bytes}: allowed 16..1000000 bytes")
        self.max_in_flight = max_in_flight  # 1: one line in flight even with ADVANCED_OK (firmware_cfg/window.py)
        self.rx_buffer_bytes = rx_buffer_bytes  # the firmware's serial receive buffer: bytes in flight at most
        self.port: serial.SerialBase | None = None
        self._buffer = b""

    # ------------------------------------------------------------------ I/O
    def _open(self) -> None:
        try:
            self.port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=READ_POLL_S,
                                                  write_timeout=WRITE_TIMEOUT_S)
        except (serial.SerialException, OSError, ValueError) as error:
            raise _Disconnected(f"cannot open {self.url}: {error}") from error
        self._buffer = b""

    def _close(self) -> None:
        if self.port is not None:
            try:
                self.port.close()
            except Exception:  # noqa: BLE001 - closing a broken port must not hide the real error
                pass
        self.port = None

    def _write(self, data: bytes) -> None:
        if self.port is None:
            raise _Disconnected("not connected")
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as error:
            raise _Disconnected(str(error)) from error

    def _readline(self, deadline: float) -> str | None:
        """One reply line, or None at the deadline. Lines with non-ASCII noise are returned as '\\ufffd'."""
        while True:
            i = self._buffer.find(b"\n")
            if i >= 0:
                line, self._buffer = self._buffer[:i], self._buffer[i + 1:]
                try:
                    text = line.decode("ascii").strip()
                except UnicodeDecodeError:
                    self._events.append("garbled reply ignored")
                    return "\ufffd"
                if text.startswith("ok"):
                    self._note_buffer(text)
                return text
            now = time.monotonic()
            if now >= deadline:
                return None
            if self.port is None:
                raise _Disconnected("not connected")
            try:
                chunk = self.port.read(max(1, self.port.in_waiting or 1))
            except (serial.SerialException, OSError) as error:
                raise _Disconnected(str(error)) from error
            if chunk:
                self._buffer += chunk

    # ------------------------------------------------------------------ public
    def send(self, program_text: str, *, resume: bool = False) -> SendReport:
        """Stream ``program_text``; with ``resume`` continue after the journal's last acknowledged line."""
        program = parse_program(program_text)
        self._program = program
        if self._uv_watchdog_option is None:
            self.uv_watchdog_s = program.uv_watchdog_s if program.uv_watchdog_s is not None else 2.0
        if self._confirm_option is None:
            self.confirm_execution = program.confirm_execution if program.confirm_execution is not None else True
        self._events: list[str] = []
        self._acked_now: list[int] = []
        self._stats = {"resends": 0, "timeouts": 0, "reconnects": 0, "recoveries": 0, "m791": 0, "watchdog": 0,
                       "operator": 0, "bytes": 0}
        self._known_boot: int | None = None
        self._nonce = 0
        self._buffer_free = 0  # largest ADVANCED_OK B seen: the lines that may be in flight (window.py)
        self._window_sent = 0
        self._sizes: dict[int, int] = {}  # bytes of each line sent in the window (the receive-buffer bound)
        self._host_done: set[int] = set()
        self._uv_forced_off = False
        self._uv_since: float | None = None
        self._start = time.monotonic()
        self._dialect = program.dialect if program.dialect in _UV_OFF else "liquifab"
        self._mode = self.protocol if self.protocol != "auto" else (
            "liquifab" if self._dialect == "liquifab" else "marlin")
        self.journal = Journal(self.journal_path, program_text, program.total, resume, self.fsync)
        first = self.journal.last + 1
        self._next = first
        try:
            try:
                self._open()
            except _Disconnected as error:
                raise SenderError(str(error), line=first, report=self._report(first, False, None)) from None
            if self._mode == "liquifab":
                self._drain(OPEN_DRAIN_S)
                self._sync(initial=True, resume=resume)
                self._stream()
            else:
                self._handshake(resume)
                self._stream_marlin()
            self._host_actions(program.total + 1)
            return self._report(first, True, None)
        except SenderError as error:
            if error.report is None:
                error.report = self._report(first, False, error.line)
            raise
        finally:
            self.journal.close()
            self._close()

    # ------------------------------------------------------------------ shared
    def _drain(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while self._readline(deadline) is not None:
            pass

    def _line_timeout(self, n: int) -> float:
        duration = self._program.durations_s[n - 1]
        command = self._program.commands[n - 1]
        head = command.split()[0].upper()
        if duration > 0 or head in ("M0", "M1", "M400", "M791"):
            return self.timeout_s + duration * self.time_scale + self.long_timeout_s
        return self.timeout_s

    def _watchdog_deadline(self, n: int, sent_at: float) -> float | None:
        """While the UV is on, the line must be answered within its planned duration plus the margin."""
        if not self._program.uv_on[n - 1] or self._uv_forced_off:
            return None
        return sent_at + self._program.durations_s[n - 1] * self.time_scale + self.uv_watchdog_s

    _watchdog_attempts = WATCHDOG_ATTEMPTS

    @property
    def _uv_off_command(self) -> str:
        return _UV_OFF[self._dialect]

    def _group_commit(self) -> None:
        """liquifab protocol: fsync the journal once its oldest unsynced line is JOURNAL_GROUP_S old."""
        self.journal.sync_due(JOURNAL_GROUP_S)

    def _host_actions(self, n: int) -> None:
        """The host steps (``@pause``) before line n, once each (a line sent again does not repeat them)."""
        if n in self._host_done:
            return
        self._host_done.add(n)
        if n in self._program.host:
            self.journal.sync()
        for action in self._program.host.get(n, ()):
            head, _, text = action.partition(" ")
            if head.lower() == "@pause":
                self._stats["operator"] += 1
                self._events.append(f"operator step before line {n}: {text}")
                self.operator(text)
            else:
                self._events.append(f"host command {action!r} ignored")

    def _acknowledge(self, n: int, durable: bool = True) -> None:
        self.journal.ack(n, durable)
        self._acked_now.append(n)
        self._next = n + 1
        kind = self._program.kinds[n - 1]
        if kind == "uv-on":
            self._uv_since = time.monotonic()
            self._uv_forced_off = False
        elif kind in ("uv-off", "exposure"):  # an exposure command ends with the UV off
            self._uv_since = None
            self._uv_forced_off = False
        if self.progress is not None:
            self.progress(n, self._program.total, self._program.dispensed_mm3(n))

    def _fatal(self, message: str, n: int) -> None:
        stopped = "rig stopped with M112"
        try:
            for _ in range(3):
                self._write(b"M112\n")
        except _Disconnected:
            stopped = "could not send M112 (disconnected)"
        self._events.append(f"fatal at line {n}: {message}")
        raise SenderError(f"{message}; {stopped} at line {n}", line=n)

    def _uv_off_now(self, n: int) -> None:
        """Watchdog: the UV-off command, unnumbered, at once (the firmware runs it when it reads it)."""
        self._stats["watchdog"] += 1
        self._uv_forced_off = True
        command = _UV_OFF[self._dialect]
        self._events.append(f"watchdog: no reply to line {n} within its planned time + {self.uv_watchdog_s:g} s "
                            f"with the UV on: sent {command}")
        data = unnumbered(command) if self._mode == "liquifab" else f"{command}\n".encode("ascii")
        self._write(data)

    def _reconnect(self, n: int) -> None:
        self._close()
        for attempt in range(self.reconnect_attempts):
            time.sleep(self.reconnect_delay_s)
            try:
                self._open()
            except _Disconnected:
                continue
            self._stats["reconnects"] += 1
            self._events.append(f"reconnected after {attempt + 1} attempt(s)")
            self._drain(OPEN_DRAIN_S)
            return
        raise SenderError(
            f"lost the connection to {self.url} at line {n} and could not reconnect after "
            f"{self.reconnect_attempts} attempt(s); the rig was not stopped. Resume with --resume "
            f"(journal {self.journal_path})",
            line=n,
        )

    def _report(self, first: int, finished: bool, stopped_at: int | None) -> SendReport:
        program = getattr(self, "_program", None)
        upto = self._next - 1 if hasattr(self, "_next") else 0
        steps = program.dispensed[upto] if program is not None else (0, 0)
        mm3 = program.dispensed_mm3(upto) if program is not None else (0.0, 0.0)
        stats = getattr(self, "_stats", {})
        return SendReport(
            url=self.url,
            lines_total=program.total if program is not None else 0,
            acknowledged=tuple(getattr(self, "_acked_now", ())),
            first_line=first,
            resends=stats.get("resends", 0),
            timeouts=stats.get("timeouts", 0),
            reconnects=stats.get("reconnects", 0),
            recoveries=stats.get("recoveries", 0),
            completed_by_m791=stats.get("m791", 0),
            dispensed_steps=steps,
            dispensed_mm3=mm3,
            duration_s=time.monotonic() - self._start,
            events=tuple(getattr(self, "_events", ())),
            finished=finished,
            stopped_at=stopped_at,
            protocol=getattr(self, "_mode", "liquifab"),
            watchdog_trips=stats.get("watchdog", 0),
            operator_steps=stats.get("operator", 0),
            bytes_sent=stats.get("bytes", 0),
        )

    # ================================================================== liquifab protocol (M790 / M791)
    def _stream(self) -> None:
        program = self._program
        while self._next <= program.total:
            n = self._next
            self._host_actions(n)
            if self._window() > 1 and self._streamable(n, n):
                try:
                    self._window_liquifab()
                except _Disconnected as error:
                    self._events.append(f"disconnected while streaming from line {self._next}: {error}")
                    self._reconnect(self._next)
                    self._recover()
                continue
            retries = 0
            while self._next == n:
                if retries > self.max_retries:
                    self._fatal(f"line {n} was not acknowledged after {self.max_retries} retries", n)
                retries += 1
                try:
                    outcome = self._send_line(n)
                except _Disconnected as error:
                    self._events.append(f"disconnected at line {n}: {error}")
                    self._reconnect(n)
                    self._recover()
                    continue
                if outcome == "ack":
                    self._acknowledge(n, durable=False)  # made durable while the next line is on the wire
                elif outcome == "resend":
                    self._stats["resends"] += 1
                else:  # timeout, watchdog or doubtful resend: ask the rig
                    try:
                        self._recover(attempts=WATCHDOG_ATTEMPTS if outcome == "watchdog" else None)
                    except _Disconnected as error:
                        self._events.append(f"disconnected at line {n}: {error}")
                        self._reconnect(n)
                        self._recover()

    def _send_line(self, n: int) -> str:
        """Send line n once; 'ack', 'resend' (of n), 'doubt' (timeout or resend of another line), 'watchdog'."""
        command = self._program.commands[n - 1]
        data = numbered(n, command)
        self._write(data)
        self.journal.sync_due(JOURNAL_GROUP_S)  # group commit while this line travels and runs
        self._stats["bytes"] += len(data)
        sent = time.monotonic()
        deadline = sent + self._line_timeout(n)
        watchdog = self._watchdog_deadline(n, sent)
        error_seen: str | None = None
        while True:
            limit = deadline if watchdog is None else min(deadline, watchdog)
            line = self._readline(limit)
            if line is None:
                if watchdog is not None and time.monotonic() >= watchdog:
                    self._uv_off_now(n)
                    return "watchdog"
                self._stats["timeouts"] += 1
                self._events.append(f"timeout on line {n}")
                return "doubt"
            if not line or line == "\ufffd":
                continue
            ok = OK_RE.match(line)
            if ok:
                if error_seen is not None and not is_line_error(error_seen):
                    self._fatal(f"rig error at line {n} ({command}): {error_seen}", n)
                if ok[1] is not None and int(ok[1]) == n:
                    return "ack"
                continue  # an ok for an earlier line (after an error, or delayed): not ours
            resend = RESEND_RE.match(line)
            if resend:
                k = int(resend[1])
                if k < n - self.window:
                    self._fatal(f"resend request for line {k}, outside the resend window of {self.window}", n)
                if k == n:
                    self._drain_ok(deadline)
                    return "resend"
                self._events.append(f"resend request for line {k} while {n} in flight: verifying")
                return "doubt"
            if "busy:" in line:
                deadline = max(deadline, time.monotonic() + self.timeout_s + self.keepalive_s)
                continue
            if line.startswith("Error:"):
                if "halted" in line or "kill" in line.lower():
                    self._fatal(f"the rig is halted at line {n}: {line[6:].strip()}", n)
                error_seen = line[6:].strip()  # a Resend follows a line error; an ok without one: rejected
                continue
            if is_rejection(line):
                error_seen = line
                continue
            if line == "start":
                self._events.append(f"rig restarted while line {n} was in flight")
                return "doubt"
            # echo: and anything else: information only

    def _drain_ok(self, deadline: float) -> None:
        """Consume the ok that follows a Resend (so it is not taken for the next line's)."""
        end = min(deadline, time.monotonic() + self.timeout_s)
        while True:
            line = self._readline(end)
            if line is None or OK_RE.match(line or ""):
                return

    def _query(self, attempts: int | None = None) -> RigState:
        """Ask the rig for its state (M790 Q<nonce>); only the answer carrying our nonce counts. With ``attempts``
        (the watchdog) each attempt waits timeout_s; otherwise the wait grows with the attempt."""
        quick = attempts is not None
        attempts = self.max_retries + 1 if attempts is None else attempts
        for attempt in range(attempts):
            self._nonce += 1
            nonce = self._nonce
            self._write(unnumbered(f"M790 Q{nonce}"))
            deadline = time.monotonic() + self.timeout_s * (1 if quick else 1 + attempt)
            state = None
            while True:
                line = self._readline(deadline)
                if line is None:
                    break
                if line.startswith("busy:"):
                    deadline = max(deadline, time.monotonic() + self.timeout_s + self.keepalive_s)
                    continue
                if "halted" in line:
                    self._fatal("the rig is halted (M112 or kill); reset it", self._next)
                if line.startswith("Error:") and state is None:
                    break  # our query was garbled: ask again
                parsed = parse_state(line)
                if parsed is not None and parsed.query == nonce:
                    state = parsed
                    continue
                if state is not None and OK_RE.match(line):
                    return state
            self._events.append(f"state query attempt {attempt + 1} failed")
        if self._uv_forced_off and quick:
            self._fatal("watchdog: the rig does not answer with the UV on: UV switched off and pumps stopped",
                        self._next)
        self._fatal(f"the rig did not answer M790 after {attempts} attempts", self._next)
        raise AssertionError  # unreachable

    def _command(self, command: str) -> None:
        """An unnumbered state command, repeated until the rig acknowledges it with a clean ok."""
        head = command.split()[0].upper()
        wait = self.long_timeout_s if head in ("M791", "M400") else 0.0
        for _ in range(self.max_retries + 1):
            self._write(unnumbered(command))
            deadline = time.monotonic() + self.timeout_s + wait
            error_seen: str | None = None
            while True:
                line = self._readline(deadline)
                if line is None:
                    break
                if line.startswith("busy:"):
                    deadline = max(deadline, time.monotonic() + self.timeout_s + self.keepalive_s)
                    continue
                if RESEND_RE.match(line):
                    self._drain_ok(deadline)
                    break  # a line error: send again
                if line.startswith("Error:"):
                    error_seen = line[6:].strip()
                    continue
                if is_rejection(line):
                    self._fatal(f"rig refused {command}: {line}", self._next)
                if OK_RE.match(line):
                    if error_seen is not None:
                        self._fatal(f"rig error on {command}: {error_seen}", self._next)
                    return
        self._fatal(f"the rig did not acknowledge {command}", self._next)

    def _modal_state(self, upto: int) -> dict[str, str]:
        latest: dict[str, str] = {}
        for command in self._program.commands[:upto]:
            key = modal_key(command)
            if key is not None:
                latest[key] = command
        return latest

    def _replay(self, latest: dict[str, str]) -> None:
        # the tool select goes last, so a pending move runs on its own pump
        for _key, command in sorted(latest.items(), key=lambda kv: kv[0] == "tool"):
            self._command(command)

    def _sync(self, initial: bool, resume: bool) -> None:
        state = self._query()
        self._known_boot = state.boot
        if initial and not resume:
            if state.last != 0 or state.pending:
                self._events.append(f"rig line counter was {state.last}; reset to 0 for a new run")
            for _ in range(self.max_retries + 1):
                self._command("M110 N0")
                state = self._query()
                if state.last == 0 and not state.pending:
                    return
            self._fatal("the rig did not reset its line counter (M110 N0)", 1)
        self._reconcile(state)

    def _recover(self, attempts: int | None = None) -> None:
        self._stats["recoveries"] += 1
        self._reconcile(self._query(attempts))

    def _expected_modal(self, state: RigState) -> dict[str, str]:
        expected = self._modal_state(self._next - 1)
        if self._uv_forced_off and not state.pending:
            expected["uv"] = "M5"  # the watchdog switched it off after the exposure: keep it off
        return expected

    def _reconcile(self, state: RigState) -> None:
        """Bring the sender and the rig to the same line, settings and no interrupted command."""
        if state.boot != self._known_boot:
            self._events.append(f"rig was reset (boot {self._known_boot} -> {state.boot})")
            self._known_boot = state.boot
        if state.last > self._program.total:
            self._fatal(f"the rig reports line {state.last}, beyond the line in flight {self._next}", self._next)
        while state.last >= self._next:  # ran, but not journaled: the ok was lost (or the host stopped first)
            self._events.append(f"line {self._next} executed, ack lost: acknowledged from the rig's counter")
            forced = self._uv_forced_off
            self._acknowledge(self._next)
            self._uv_forced_off = forced and self._program.uv_on[self._next - 1]
        for _ in range(self.max_retries + 1):
            expected = self._expected_modal(state)
            if state.cfg == modal_digest(expected):
                break
            self._events.append(f"restoring the rig's volatile settings before line {self._next}")
            self._replay(expected)
            state = self._query()
        else:
            self._fatal("could not restore the rig's settings (CFG digest mismatch)", self._next)
        for _ in range(self.max_retries + 1):
            if not state.pending:
                break
            if state.pending != self._next:
                self._fatal(
                    f"the rig reports an interrupted line {state.pending}, but line {self._next} is next", self._next
                )
            self._command("M791")
            state = self._query()
            if not state.pending and state.last == self._next:
                self._stats["m791"] += 1
                self._events.append(f"line {self._next} interrupted by a reset: completed with M791")
                self._acknowledge(self._next)
                state = self._query()
        else:
            self._fatal(f"could not complete the interrupted line {self._next} (M791)", self._next)
        if state.last < self._next - 1:
            self._events.append(
                f"rig counter {state.last} is behind the journal ({self._next - 1}): the journal is authoritative"
            )
            for _ in range(self.max_retries + 1):
                self._command(f"M110 N{self._next - 1}")
                state = self._query()
                if state.last == self._next - 1:
                    break
            else:
                self._fatal("could not set the rig's line counter (M110)", self._next)

    # ================================================================== marlin protocol (stock firmware)
    def _exchange(self, data: bytes, timeout: float, watchdog: float | None = None, *,
                  want_position: bool = False, expect_n: int | None = None) -> _Reply:
        """Write one line and read the replies up to its ok (or the deadline, the watchdog, a reset)."""
        self._write(data)
        reply = _Reply()
        deadline = time.monotonic() + timeout
        while True:
            limit = deadline if watchdog is None else min(deadline, watchdog)
            line = self._readline(limit)
            if line is None:
                if watchdog is not None and time.monotonic() >= watchdog:
                    reply.watchdog = True
                else:
                    reply.timeout = True
                return reply
            if not line:
                continue
            if line == "\ufffd" or any(ord(ch) > 126 for ch in line):
                reply.garbled = True
                continue
            if want_position and reply.position_e is None:
                match = POSITION_RE.search(line) if ("X:" in line or line.startswith("ok")) else None
                if match and "E:" in line:
                    reply.position_e = float(match[1])
                    if line.startswith("ok"):  # VirtualPrinter answers "ok X:.. E:.." on one line
                        reply.ok = True
                        return reply
                    continue
            ok = OK_RE.match(line)
            if ok:
                if want_position and reply.position_e is None:
                    continue  # an ok from before the resync: a stray
                if expect_n is not None and ok[1] is not None and int(ok[1]) < expect_n and reply.resend is None:
                    continue  # ADVANCED_OK for an earlier line (a late reply): not ours
                reply.ok = True
                reply.ok_n = int(ok[1]) if ok[1] is not None else None
                return reply
            resend = RESEND_RE.match(line)
            if resend:
                reply.resend = int(resend[1])
                continue
            if "busy:" in line or line.startswith("echo:busy"):
                deadline = max(deadline, time.monotonic() + self.timeout_s + self.keepalive_s)
                continue
            if line == "start":
                reply.start = True
                return reply
            if line.startswith("Error:") or line.startswith("Error "):
                text = line[6:].strip()
                if "halted" in text or "kill" in text.lower():
                    reply.halted = True
                    return reply
                reply.errors.append(text)
                continue
            if "EMERGENCY" in line or "KILLED" in line:
                reply.halted = True
                return reply
            if is_rejection(line):
                reply.rejected.append(line)
                continue
            # wait, echo:, //action:, Active Extruder, temperatures: information only

    def _plain(self, command: str) -> bytes:
        return f"{command}\n".encode("ascii")

    def _handshake(self, resume: bool) -> None:
        """Set the firmware's line counter (``N<m> M110 N<m>``) and, on resume, replay the settings."""
        self._drain(BANNER_DRAIN_S)
        m = self._next - 1
        for attempt in range(self.max_retries + 1):
            reply = self._exchange(numbered(m, f"M110 N{m}"), self.timeout_s * (1 + attempt))
            if reply.halted:
                self._fatal("the rig is halted (M112 or kill); reset it", self._next)
            if reply.start:
                self._events.append("rig restarted during the handshake")
                self._drain(RESTART_DRAIN_S)
                continue
            if reply.ok and reply.resend is None and not reply.errors:
                break
        else:
            self._fatal(f"the rig did not answer M110 N{m} after {self.max_retries + 1} attempts", self._next)
        if resume and m > 0:
            self._events.append(f"resuming after line {m}: replaying the settings of lines 1..{m}")
            self._replay_marlin(m)

    def _replay_marlin(self, upto: int) -> None:
        """Re-send the last value of each setting up to line ``upto``; the UV is never switched on by a replay."""
        latest = self._modal_state(upto)
        if "uv" in latest:
            latest["uv"] = _UV_OFF[self._dialect]
        for _key, command in sorted(latest.items(), key=lambda kv: kv[0] == "tool"):
            self._simple(command)

    def _simple(self, command: str, timeout: float | None = None) -> _Reply:
        """A repeatable unnumbered command, sent until acknowledged with a clean ok (a lost copy is sent again)."""
        for _ in range(self.max_retries + 1):
            reply = self._exchange(self._plain(command), timeout or self.timeout_s)
            if reply.halted:
                self._fatal(f"the rig is halted (on {command})", self._next)
            command_errors = [e for e in reply.errors if not is_line_error(e)]
            if reply.rejected or (command_errors and reply.resend is None and reply.ok):
                self._fatal(f"rig refused {command}: {(reply.rejected or command_errors)[0]}", self._next)
            if reply.start:
                self._fatal(f"the rig reset again while restoring its settings ({command})", self._next)
            if reply.ok and reply.resend is None and not reply.garbled and not reply.errors:
                return reply
            if reply.timeout or reply.garbled or (reply.errors and reply.resend is None):
                self._resync()  # every earlier reply is in: send it again
        self._fatal(f"the rig did not acknowledge {command}", self._next)
        raise AssertionError  # unreachable

    def _resync(self, attempts: int | None = None) -> float:
        """``M400`` then ``M114``: after the position report every earlier ok has arrived. Returns E (mm).
        With ``attempts`` (the watchdog) each attempt waits timeout_s; otherwise the wait grows with the attempt."""
        quick = attempts is not None
        attempts = self.max_retries + 1 if attempts is None else attempts
        self._stats["recoveries"] += 1
        for attempt in range(attempts):
            self._write(self._plain("M400"))
            wait = self.timeout_s if quick else self.timeout_s * (1 + attempt) + self.long_timeout_s
            reply = self._exchange(self._plain("M114"), wait, want_position=True)
            if reply.halted:
                self._fatal("the rig is halted (M112 or kill); reset it", self._next)
            if reply.start:
                raise _Reset
            if reply.position_e is not None and reply.ok:
                return reply.position_e
            self._events.append(f"resync attempt {attempt + 1} failed")
        if self._uv_forced_off and quick:
            self._fatal("watchdog: the rig does not answer with the UV on: UV switched off and pumps stopped",
                        self._next)
        self._fatal(f"the rig did not answer M400/M114 after {attempts} attempts", self._next)
        raise AssertionError  # unreachable

    def _stream_marlin(self) -> None:
        program = self._program
        while self._next <= program.total:
            n = self._next
            self._host_actions(n)
            try:
                if self._window() > 1 and self._streamable(n, n):
                    self._window_marlin()
                else:
                    self._send_marlin(n)
            except _Reset:
                self._after_reset(self._next)
            except _Disconnected as error:
                self._events.append(f"disconnected at line {n}: {error}")
                self._reconnect(n)
                self._resync()

    def _position(self) -> float:
        return self._resync()

    def _send_marlin(self, n: int) -> None:
        program = self._program
        command = program.commands[n - 1]
        kind = program.kinds[n - 1]
        verify = kind == "move" and self._dialect == "marlin"
        e_before = self._position() if verify else None
        data = numbered(n, command)
        probing = False
        for _attempt in range(self.max_retries + 1):
            sent = time.monotonic()
            self._stats["bytes"] += len(data)
            reply = self._exchange(data, self._line_timeout(n), self._watchdog_deadline(n, sent), expect_n=n)
            if reply.halted:
                self._fatal(f"the rig is halted at line {n} ({command})", n)
            if reply.start:
                raise _Reset
            if reply.watchdog:  # UV off first; then find out whether line n arrived (a probe, as after a timeout)
                self._watchdog_marlin(n)
                self._check_probe(n)
                probing = True
                continue
            if reply.rejected:
                self._fatal(f"rig refused line {n} ({command}): {reply.rejected[0]}", n)
            if reply.resend is not None:
                k = reply.resend
                self._stats["resends"] += 1
                if k == n:
                    continue
                if k == n + 1:  # the rig already has line n: did it run it?
                    self._resolve_duplicate(n, kind, e_before, probing)
                    break
                if k < n and n - k <= self.window:
                    self._events.append(f"rig asks for line {k} while {n} in flight: resending from {k}")
                    self._next = k
                    return
                self._fatal(f"resend request for line {k} while line {n} is in flight (window {self.window})", n)
            command_errors = [e for e in reply.errors if not is_line_error(e)]
            if command_errors and reply.ok:
                self._fatal(f"rig error at line {n} ({command}): {command_errors[0]}", n)
            if reply.errors and reply.ok:  # a line error whose Resend was lost: probe
                reply.garbled = True
            if reply.ok and not reply.garbled and not reply.timeout:
                break
            # a timeout or a garbled reply: resynchronise, then send line n again as a probe
            if reply.timeout:
                self._stats["timeouts"] += 1
                self._events.append(f"timeout on line {n}")
            else:
                self._events.append(f"garbled reply to line {n}: probing")
            self._resync()
            self._check_probe(n)
            probing = True
        else:
            self._fatal(f"line {n} was not acknowledged after {self.max_retries} retries", n)
        if self.confirm_execution and kind in _EFFECT_KINDS:
            self._confirm(n)
        self._acknowledge(n)

    def _check_probe(self, n: int) -> None:
        """Before line n is sent again as a probe: Klipper checks no line numbers, so a probe always runs the line
        again. That is harmless for settings, switches, dark dwells and moves (MANUAL_STEPPER MOVE= is an absolute
        position), not for a jet pulse or a UV exposure: stop instead (the UV is off by then)."""
        program = self._program
        kind = program.kinds[n - 1]
        if self._dialect == "klipper" and (kind in ("jet", "exposure") or (kind == "dwell" and program.uv_on[n - 1])):
            self._fatal(f"no reply to line {n} ({program.commands[n - 1]}) and Klipper checks no line numbers: "
                        f"cannot tell whether it ran; check the rig, then resume with --resume (line {n} runs again)",
                        n)

    def _resolve_duplicate(self, n: int, kind: str, e_before: float | None, probing: bool) -> bool:
        """The rig says it has line n although no clean ok for it arrived. True once line n has run: it ran
        (its ok was lost), or it had not (the firmware counted a line it never ran) and was run now, unnumbered
        (the firmware's counter already stands at n)."""
        program = self._program
        command = program.commands[n - 1]
        if kind == "move" and e_before is not None:
            e_now = self._position()
            travel = program.e_moves[n - 1][1]
            if abs(e_now - e_before - travel) <= POSITION_TOLERANCE_MM:
                self._events.append(f"line {n} ran (M114 E moved {e_now - e_before:+.4f} mm), its ok was lost")
                return True
            if abs(e_now - e_before) > POSITION_TOLERANCE_MM:
                self._fatal(f"line {n} ({command}) ran in part: M114 E moved {e_now - e_before:+.4f} mm of "
                            f"{travel:+.4f} mm", n)
            self._events.append(f"the rig counted line {n} without running it (M114 E unchanged): running it")
        elif kind == "dwell" and program.uv_on[n - 1]:
            elapsed = time.monotonic() - (self._uv_since or time.monotonic())
            if elapsed >= program.durations_s[n - 1] * self.time_scale:
                self._events.append(f"exposure line {n}: the UV has been on {elapsed:.2f} s, as planned: done")
                return True
            self._fatal(f"cannot tell whether the exposure of line {n} ran (UV on {elapsed:.2f} s)", n)
        elif kind == "move":
            self._fatal(f"cannot tell whether the plunger move of line {n} ({command}) ran: this firmware reports no "
                        "plunger position", n)
        elif kind not in _REPEATABLE_KINDS and kind != "dwell":
            self._fatal(f"cannot tell whether line {n} ({command}) ran", n)
        else:
            self._events.append(f"the rig claims line {n} without an ok: running it again, unnumbered (repeatable)")
        is_move = kind == "move" and e_before is not None
        for _ in range(self.max_retries + 1):
            sent = time.monotonic()
            reply = self._exchange(self._plain(command), self._line_timeout(n), self._watchdog_deadline(n, sent))
            if reply.halted:
                self._fatal(f"the rig is halted at line {n} ({command})", n)
            if reply.start:
                raise _Reset
            command_errors = [e for e in reply.errors if not is_line_error(e)]
            if reply.rejected or (command_errors and reply.ok):
                self._fatal(f"could not run line {n} ({command}) again: {(reply.rejected or command_errors)[0]}", n)
            if reply.errors and reply.resend is None:
                reply.garbled = True  # a line error whose Resend was lost
            if reply.watchdog:
                self._watchdog_marlin(n)
                return True
            if reply.ok and reply.resend is None and not reply.garbled:
                if is_move:
                    self._check_moved(n, e_before)
                return True
            if reply.resend is not None and reply.ok:
                continue  # a line error on the way: the command did not run, send it again
            # a timeout or a garbled reply: did it run? A move is checked by its position, the rest may repeat
            e_now = self._resync()
            if is_move:
                travel = program.e_moves[n - 1][1]
                if abs(e_now - e_before - travel) <= POSITION_TOLERANCE_MM:
                    return True
                if abs(e_now - e_before) > POSITION_TOLERANCE_MM:
                    self._fatal(f"line {n} ({command}) ran in part: M114 E moved {e_now - e_before:+.4f} mm", n)
        self._fatal(f"could not run line {n} ({command}) again after {self.max_retries} retries", n)
        return True

    def _check_moved(self, n: int, e_before: float) -> None:
        e_now = self._position()
        if abs(e_now - e_before - self._program.e_moves[n - 1][1]) > POSITION_TOLERANCE_MM:
            self._fatal(f"line {n} ({self._program.commands[n - 1]}) run again did not move the plunger as planned", n)

    def _watchdog_marlin(self, n: int) -> None:
        """UV off at once; a rig that does not answer within WATCHDOG_ATTEMPTS is stopped (M112). Once it answers,
        the UV-off command is repeated until acknowledged (the first may have been lost on the link)."""
        self._uv_off_now(n)
        self._resync(attempts=WATCHDOG_ATTEMPTS)
        self._simple(_UV_OFF[self._dialect])

    def _set_line(self, m: int) -> None:
        for _ in range(self.max_retries + 1):
            reply = self._exchange(numbered(m, f"M110 N{m}"), self.timeout_s)
            if reply.start:
                raise _Reset
            if reply.ok and reply.resend is None and not reply.errors:
                return
        self._fatal(f"could not set the line counter (M110 N{m})", m + 1)

    def _confirm(self, n: int) -> None:
        """``M400`` + ok: line n has run (Marlin acknowledges a move when it is queued, not when it is done)."""
        program = self._program
        sent = time.monotonic()
        timeout = self.timeout_s + program.durations_s[n - 1] * self.time_scale + self.long_timeout_s
        reply = self._exchange(self._plain("M400"), timeout, self._watchdog_deadline(n, sent))
        if reply.halted:
            self._fatal(f"the rig is halted at line {n}", n)
        if reply.start:
            raise _Reset
        if reply.watchdog:
            self._watchdog_marlin(n)
            return
        if reply.rejected:
            self._fatal(f"rig refused line {n} ({program.commands[n - 1]}): {reply.rejected[0]}", n)
        if reply.ok and reply.resend is None and not reply.errors and not reply.garbled:
            return
        self._resync()  # after the position report everything received has run

    def _after_reset(self, n: int) -> None:
        """The firmware restarted (``start``) with line n not confirmed: resume if repeating n is safe."""
        program = self._program
        kind = program.kinds[n - 1]
        command = program.commands[n - 1]
        self._events.append(f"rig restarted (start) while line {n} was in flight")
        self._drain(RESTART_DRAIN_S)
        unsafe = kind in ("move", "jet", "exposure") or (kind == "dwell" and program.uv_on[n - 1])
        if unsafe:
            what = {"move": "plunger move", "jet": "jet pulse"}.get(kind, "UV exposure")
            self._fatal(
                f"the rig reset during line {n} ({command}), a {what} of unknown progress: check the rig, then "
                f"resume with --resume (line {n} runs again)", n)
        self._set_line(n - 1)
        self._replay_marlin(n - 1)
        self._next = n


class _Reset(Exception):
    pass


def send_file(url: str, path: Path, *, resume: bool = False, **options) -> SendReport:
    """Convenience: stream the G-code file ``path`` to ``url``."""
    return Sender(url, **options).send(Path(path).read_text(encoding="utf-8"), resume=resume)


__all__ = ["Journal", "SendReport", "Sender", "Program", "send_file"]

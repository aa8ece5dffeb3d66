"""Fault-tolerant G-code sender over pyserial (a device, ``socket://``, ``loop://``, any pyserial URL).

Protocol (Marlin host conventions, see firmware_cfg/README.md): one numbered line in flight
(``N<n> <cmd>*<checksum>``); the line counts as acknowledged only on ``ok N<n>`` (the rig reports the number of
its last executed line, and executes a line only if its number is last + 1, so a line never runs twice);
``Resend: <n>`` resends the line in flight, a request older than the resend window is fatal; ``busy:``
extends the timeout; after a timeout, a bad resend request or a reconnect the sender asks the rig
(``M790``) which line it executed last and continues after it, finishing an interrupted command with
``M791`` and restoring the volatile settings after a reset. Every acknowledged line is appended to the
journal and fsync'ed, so a later ``resume`` continues after the last acknowledged line.
On an unrecoverable error the sender sends ``M112`` and raises :class:`SenderError` naming the line.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import serial

from .errors import SenderError
from .protocol import (
    OK_RE,
    RECOVERABLE_ERRORS,
    RESEND_RE,
    Program,
    RigState,
    expected_duration_s,
    modal_digest,
    modal_key,
    numbered,
    parse_program,
    parse_state,
    unnumbered,
    words,
)

JOURNAL_MAGIC = "# liquifab-journal v1"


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

    @property
    def lines_per_s(self) -> float:
        return len(self.acknowledged) / self.duration_s if self.duration_s > 0 else 0.0


class Journal:
    """Append-only record of acknowledged line numbers (one ``ack <n>`` per line, fsync'ed)."""

    def __init__(self, path: Path | None, program_text: str, total: int, resume: bool, fsync: bool = True) -> None:
        self.path = Path(path) if path else None
        self.fsync = fsync
        self.digest = hashlib.sha256(program_text.encode("utf-8")).hexdigest()
        self.acked: list[int] = []
        self.header = f"{JOURNAL_MAGIC} sha256={self.digest} lines={total}\n"
        self._file = None
        if self.path is None:
            return
        if self.path.exists() and self.path.stat().st_size > 0:
            if not resume:
                raise SenderError(
                    f"journal {self.path} already exists: pass --resume to continue that run, "
                    "or remove it to start over"
                )
            lines = self.path.read_text(encoding="ascii").splitlines()
            if not lines or lines[0] != self.header.rstrip("\n"):
                raise SenderError(f"journal {self.path} belongs to a different program (sha256 mismatch)")
            for line in lines[1:]:
                parts = line.split()
                if len(parts) == 2 and parts[0] == "ack" and parts[1].isdigit():
                    self.acked.append(int(parts[1]))
            self._file = open(self.path, "a", encoding="ascii")  # noqa: SIM115
        else:
            self._file = open(self.path, "w", encoding="ascii")  # noqa: SIM115
            self._file.write(self.header)
            self._sync()

    @property
    def last(self) -> int:
        return max(self.acked, default=0)

    def ack(self, n: int) -> None:
        self.acked.append(n)
        if self._file is not None:
            self._file.write(f"ack {n}\n")
            self._sync()

    def _sync(self) -> None:
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class _Disconnected(Exception):
    pass


class Sender:
    """Stream a program to the rig; see the module docstring for the protocol."""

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
    ) -> None:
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
        self.port: serial.SerialBase | None = None
        self._buffer = b""

    # ------------------------------------------------------------------ I/O
    def _open(self) -> None:
        try:
            self.port = serial.serial_for_url(self.url, baudrate=self.baud, timeout=0.02, write_timeout=2.0)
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
            if b"\n" in self._buffer:
                line, self._buffer = self._buffer.split(b"\n", 1)
                try:
                    text = line.decode("ascii").strip()
                except UnicodeDecodeError:
                    self._events.append("garbled reply ignored")
                    return "\ufffd"
                return text
            if time.monotonic() >= deadline:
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
        self._events: list[str] = []
        self._acked_now: list[int] = []
        self._stats = {"resends": 0, "timeouts": 0, "reconnects": 0, "recoveries": 0, "m791": 0}
        self._known_boot: int | None = None
        self._nonce = 0
        self._start = time.monotonic()
        self.journal = Journal(self.journal_path, program_text, program.total, resume, self.fsync)
        self._spmm = {p.tool: p.steps_per_mm for p in program.pumps}
        self._area = {p.tool: p.area_mm2 for p in program.pumps}
        self._dispensed_cache: dict[int, tuple[int, int]] = {}
        first = self.journal.last + 1
        self._next = first
        try:
            try:
                self._open()
            except _Disconnected as error:
                raise SenderError(str(error), line=first, report=self._report(first, False, None)) from None
            self._drain(0.05)
            self._sync(initial=True, resume=resume)
            self._stream()
            return self._report(first, True, None)
        except SenderError as error:
            if error.report is None:
                error.report = self._report(first, False, error.line)
            raise
        finally:
            self.journal.close()
            self._close()

    # ------------------------------------------------------------------ internals
    def _drain(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while self._readline(deadline) is not None:
            pass

    def _stream(self) -> None:
        program = self._program
        while self._next <= program.total:
            n = self._next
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
                    self._acknowledge(n)
                elif outcome == "resend":
                    self._stats["resends"] += 1
                else:  # timeout or doubtful resend: ask the rig
                    try:
                        self._recover()
                    except _Disconnected as error:
                        self._events.append(f"disconnected at line {n}: {error}")
                        self._reconnect(n)
                        self._recover()

    def _line_timeout(self, command: str) -> float:
        duration = expected_duration_s(command)
        head = command.split()[0].upper()
        if duration > 0 or head in ("M0", "M1", "M400", "M791"):
            return self.timeout_s + duration * self.time_scale + self.long_timeout_s
        return self.timeout_s

    def _send_line(self, n: int) -> str:
        """Send line n once; 'ack', 'resend' (of n), 'doubt' (timeout or resend of another line)."""
        command = self._program.commands[n - 1]
        self._write(numbered(n, command))
        deadline = time.monotonic() + self._line_timeout(command)
        while True:
            line = self._readline(deadline)
            if line is None:
                self._stats["timeouts"] += 1
                self._events.append(f"timeout on line {n}")
                return "doubt"
            if not line or line == "\ufffd":
                continue
            ok = OK_RE.match(line)
            if ok:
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
            if line.startswith("busy:"):
                deadline = max(deadline, time.monotonic() + self.timeout_s + self.keepalive_s)
                continue
            if line.startswith("Error:"):
                if any(tag in line for tag in RECOVERABLE_ERRORS):
                    continue  # a Resend follows
                self._fatal(f"rig error at line {n} ({command}): {line[6:].strip()}", n)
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

    def _query(self) -> RigState:
        """Ask the rig for its state (M790 Q<nonce>); only the answer carrying our nonce counts."""
        for attempt in range(self.max_retries + 1):
            self._nonce += 1
            nonce = self._nonce
            self._write(unnumbered(f"M790 Q{nonce}"))
            deadline = time.monotonic() + self.timeout_s * (1 + attempt)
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
        self._fatal(f"the rig did not answer M790 after {self.max_retries + 1} attempts", self._next)
        raise AssertionError  # unreachable

    def _command(self, command: str) -> None:
        """An unnumbered state command, repeated until the rig acknowledges it with a clean ok."""
        for _ in range(self.max_retries + 1):
            self._write(unnumbered(command))
            deadline = time.monotonic() + self._line_timeout(command)
            while True:
                line = self._readline(deadline)
                if line is None:
                    break
                if line.startswith("busy:"):
                    deadline = max(deadline, time.monotonic() + self.timeout_s + self.keepalive_s)
                    continue
                if line.startswith("Error:"):
                    if any(tag in line for tag in RECOVERABLE_ERRORS):
                        break
                    self._fatal(f"rig error on {command}: {line[6:].strip()}", self._next)
                if OK_RE.match(line):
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

    def _recover(self) -> None:
        self._stats["recoveries"] += 1
        self._reconcile(self._query())

    def _reconcile(self, state: RigState) -> None:
        """Bring the sender and the rig to the same line, settings and no interrupted command."""
        if state.boot != self._known_boot:
            self._events.append(f"rig was reset (boot {self._known_boot} -> {state.boot})")
            self._known_boot = state.boot
        if state.last > self._next:
            self._fatal(f"the rig reports line {state.last}, beyond the line in flight {self._next}", self._next)
        if state.last == self._next:
            self._events.append(f"line {self._next} executed, ack lost: acknowledged from the rig's counter")
            self._acknowledge(self._next)
        for _ in range(self.max_retries + 1):
            expected = self._modal_state(self._next - 1)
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

    def _acknowledge(self, n: int) -> None:
        self.journal.ack(n)
        self._acked_now.append(n)
        self._next = n + 1
        if self.progress is not None:
            self.progress(n, self._program.total, self._dispensed_mm3(n))

    def _dispensed_steps(self, upto: int) -> tuple[int, int]:
        steps = [0, 0]
        tool = 0
        for command in self._program.commands[:upto]:
            head = command.split()[0].upper()
            if head in ("T0", "T1"):
                tool = int(head[1])
            elif head in ("G1", "G0"):
                w = words(command)
                if "E" in w:
                    s = int(round(float(w["E"]) * self._spmm.get(tool, 0.0)))
                    if s > 0:
                        steps[tool] += s
        return (steps[0], steps[1])

    def _dispensed_mm3(self, upto: int) -> tuple[float, float]:
        s = self._dispensed_steps(upto)
        return tuple(
            s[t] / self._spmm[t] * self._area[t] if self._spmm.get(t) else 0.0 for t in (0, 1)
        )  # type: ignore[return-value]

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
            self._drain(0.05)
            return
        raise SenderError(
            f"lost the connection to {self.url} at line {n} and could not reconnect after "
            f"{self.reconnect_attempts} attempt(s); the rig was not stopped. Resume with --resume "
            f"(journal {self.journal_path})",
            line=n,
        )

    def _fatal(self, message: str, n: int) -> None:
        stopped = "rig stopped with M112"
        try:
            for _ in range(3):
                self._write(b"M112\n")
        except _Disconnected:
            stopped = "could not send M112 (disconnected)"
        self._events.append(f"fatal at line {n}: {message}")
        raise SenderError(f"{message}; {stopped} at line {n}", line=n)

    def _report(self, first: int, finished: bool, stopped_at: int | None) -> SendReport:
        upto = self._next - 1 if hasattr(self, "_next") else 0
        steps = self._dispensed_steps(upto) if hasattr(self, "_program") else (0, 0)
        mm3 = self._dispensed_mm3(upto) if hasattr(self, "_program") else (0.0, 0.0)
        return SendReport(
            url=self.url,
            lines_total=self._program.total if hasattr(self, "_program") else 0,
            acknowledged=tuple(self._acked_now),
            first_line=first,
            resends=self._stats["resends"],
            timeouts=self._stats["timeouts"],
            reconnects=self._stats["reconnects"],
            recoveries=self._stats["recoveries"],
            completed_by_m791=self._stats["m791"],
            dispensed_steps=steps,
            dispensed_mm3=mm3,
            duration_s=time.monotonic() - self._start,
            events=tuple(self._events),
            finished=finished,
            stopped_at=stopped_at,
        )


def send_file(url: str, path: Path, *, resume: bool = False, **options) -> SendReport:
    """Convenience: stream the G-code file ``path`` to ``url``."""
    return Sender(url, **options).send(Path(path).read_text(encoding="utf-8"), resume=resume)


__all__ = ["Journal", "SendReport", "Sender", "Program", "send_file"]

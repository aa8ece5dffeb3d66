"""More than one line in flight: streaming with Marlin's ADVANCED_OK (``ok N<line> P<planner> B<buffer>``).

A firmware that reports ``B<free command slots>`` in its ``ok`` lets the host keep several numbered lines on the
wire, so the link carries lines while the firmware answers (one line in flight leaves the wire idle for every
round trip: 73 % of a 115 200 baud link at best, see bench/bench_firmware.py). Marlin reports B while the command
it acknowledges still holds its slot, so ``B <= BUFSIZE - 1``: keeping at most the largest B seen in flight never
overfills the firmware's command queue, and its serial receive buffer holds at most the line being read. A
firmware without B (plain ``ok``, Klipper, OctoPrint's default VirtualPrinter) keeps one line in flight.

Only plain lines are streamed this way: settings, tool selects, moves, dark dwells, valves, jets and the cooler.
Every line while the UV is on (and the UV-on line itself), an ``M0``, and a line with a host step (``@pause``)
before it go one at a time through the one-line path with its UV watchdog, after the window has drained.

- **liquifab protocol**: ``ok N<k>`` means lines up to k *ran* (the LiquiFab firmware runs them in order), so they
  are journaled at once (group commit). Anything else (``Resend:``, a line error, ``start``, a timeout) stops
  the window and asks the rig (``M790``): its non-volatile counter says what ran.
- **marlin protocol**: each ``ok`` acknowledges the oldest line in flight (Marlin's ``ok N`` is that line's
  number; an ``ok N<k>`` with k below it is a late reply and is skipped). An acknowledged line has *run* unless it
  is a plunger move: Marlin acknowledges a move when it is planned. With ``confirm_execution`` a move is journaled
  only once a later ``G4`` / ``M400`` (both wait for the planner) is acknowledged, or an ``M400`` the sender adds
  when no such line follows; at most one move is unconfirmed at a time, so a host crash leaves at most one move
  of doubt, as with one line in flight. Anything unexpected stops the window: ``M400`` + ``M114`` (after the
  position report every earlier reply is in and every accepted line has run), then the first line not journaled
  is sent again as a probe: run now (``ok``), or the firmware has it and names the next line it wants
  (``Resend: k``), so lines up to k - 1 ran. Limit: a firmware that counts a line without running it (OctoPrint's
  ``resend_with_timeout``) is caught by the M114 position check of the one-line path only.

Journal durability: in the window both protocols fsync the journal at most ``JOURNAL_GROUP_S`` after a line was
journaled (group commit), while the next lines are on the wire; one line in flight with a plain ``ok`` fsyncs every
line. A host crash leaves the lines in flight (at most the window) of doubt either way: the firmware may have run
them. The liquifab protocol resolves them from the rig's non-volatile counter (``M790``); with stock firmware check
the rig before ``--resume`` (the README's "Stock firmware" section).

Rejections (``echo:Unknown command``, ``Error:`` without a resend, Klipper's ``!!``) are fatal at the line they
answer, as in one-line mode; lines behind it may already be queued, and the ``M112`` that follows stops them.
"""

from __future__ import annotations

import re
import time
from collections import deque

from .protocol import OK_RE, RESEND_RE, is_line_error, is_rejection, numbered

# Most lines the sender keeps in flight, whatever the firmware's B says.
MAX_IN_FLIGHT = 16
# Marlin's default RX_BUFFER_SIZE (bytes of serial input waiting behind a full command queue; most 32-bit boards
# have more). Lines beyond the B the firmware reported are kept in flight only while their bytes fit in it, so a
# full queue never makes the receive buffer overflow (the simulator counts an overflow as a lost line). A firmware
# whose commands all pass through a smaller buffer needs ``rx_buffer_bytes`` set (OctoPrint's VirtualPrinter:
# every command waits in its ``rxBuffer`` of 64 bytes, and its B counts free move slots only).
RX_BUFFER_BYTES = 128
OK_BUFFER_RE = re.compile(r"^ok\b.*?\sB(\d+)")
# Commands after which Marlin's queue holds no unfinished move (G4 and M400 call planner.synchronize()).
SYNC_HEADS = ("G4", "M400")
# Kinds the sender does not know (kind "other") are sent alone, nothing behind them until they are acknowledged:
# the firmware may refuse them, and then the sender's M112 comes before any later line could run. Every other
# line shares the wire: when one of those is refused, the (at most B - 1) lines behind it are already in the
# firmware's queue and may start before the M112 lands (M112 stops the steppers and the UV at once); none of them
# is journaled. ``max_in_flight = 1`` (``liquifab rig send --max-in-flight 1``) keeps one line in flight.
SOLO_HEADS_EXCEPT = (*SYNC_HEADS, "M0", "M1")  # known commands of kind "other"
# Kinds a streamed line may have (a Klipper exposure goes through the one-line path; a line after a host step
# starts a new window once the window before it has drained). An M0 streams: the lines behind it wait in the
# firmware's queue until the operator confirms, as after a one-line host's next line.
_STREAM_KINDS = ("move", "dwell", "jet", "uv-on", "uv-off", "switch", "setup", "other")


class _Anomaly(Exception):
    """The window met a reply it does not handle (resend, line error, reset, timeout): resolve, then go on."""


class _WatchdogTrip(Exception):
    """No reply within the planned time + uv_watchdog_s of the oldest line in flight while the UV is on."""


class WindowedStreaming:
    """The windowed stream of :class:`firmware_cfg.sender.Sender` (a mixin: it uses the sender's I/O and journal)."""

    def _note_buffer(self, line: str) -> None:
        """Remember the largest ``B<free slots>`` an ``ok`` reported (ADVANCED_OK)."""
        match = OK_BUFFER_RE.match(line)
        if match:
            self._buffer_free = max(self._buffer_free, int(match[1]))

    def _window(self) -> int:
        """1 without ADVANCED_OK's B (one line in flight), else the largest B seen (at most max_in_flight)."""
        return max(1, min(self._buffer_free, self.max_in_flight))

    def _room(self, inflight: deque, size: int) -> bool:
        """One more line of ``size`` bytes may be sent (Marlin's buffers): the oldest ``_window()`` lines in flight
        are in the command queue (B free slots), the newer ones and this one wait in the serial receive buffer,
        whose ``rx_buffer_bytes`` they must fit; never more than max_in_flight lines."""
        if len(inflight) >= self.max_in_flight:
            return False
        queued = self._window()
        if len(inflight) < queued:
            return True
        waiting = sum(self._sizes[k] for k in list(inflight)[queued:])
        return waiting + size <= self.rx_buffer_bytes

    def _streamable(self, n: int, first: int) -> bool:
        """Line n may be streamed in the window that starts at line ``first`` (whose host steps have run)."""
        program = self._program
        if n > program.total or program.kinds[n - 1] not in _STREAM_KINDS:
            return False
        return n == first or n not in program.host

    def _solo(self, n: int) -> bool:
        """Line n is sent alone: a command the sender does not know, which the firmware may refuse."""
        return (self._program.kinds[n - 1] == "other" and
                self._program.commands[n - 1].split()[0].upper() not in SOLO_HEADS_EXCEPT)

    def _fill(self, inflight: deque, sent_upto: int, first: int, may_send=None) -> int:
        """Send lines after ``sent_upto`` while the window has room; returns the last line sent."""
        program = self._program
        while True:
            n = sent_upto + 1
            if not self._streamable(n, first) or (may_send is not None and not may_send(n)):
                break
            if inflight and (self._solo(n) or self._solo(inflight[-1])):
                break  # an unknown command goes alone: nothing runs behind it if it is refused
            data = numbered(n, program.commands[n - 1])
            if not self._room(inflight, len(data)):
                break
            self._sizes[n] = len(data)
            self._write(data)
            self._stats["bytes"] += len(data)
            inflight.append(n)
            sent_upto = n
        return sent_upto

    def _window_watchdog(self, head: int, since: float) -> float | None:
        """While the UV is on, the oldest line in flight (running since ``since``, when the line before it was
        acknowledged) must be answered within its planned duration plus uv_watchdog_s, as in one-line mode."""
        program = self._program
        if not program.uv_on[head - 1] or self._uv_forced_off:
            return None
        return since + program.durations_s[head - 1] * self.time_scale + self.uv_watchdog_s

    def _window_reply(self, head: int, deadline: float, watchdog: float | None) -> tuple[str, int | None]:
        """One reply while line ``head`` is the oldest in flight: ('ok', N or None), ('busy', None), ('info', None);
        fatal for a rejection, a command error or a halted rig; _WatchdogTrip, or _Anomaly for everything else
        the window does not handle."""
        line = self._readline(deadline if watchdog is None else min(deadline, watchdog))
        if line is None:
            if watchdog is not None and time.monotonic() >= watchdog:
                raise _WatchdogTrip
            self._stats["timeouts"] += 1
            raise _Anomaly(f"timeout on line {head}")
        ok = OK_RE.match(line)
        if ok:
            return "ok", int(ok[1]) if ok[1] is not None else None
        if line == "\ufffd" or any(ord(ch) > 126 for ch in line):
            raise _Anomaly(f"garbled reply while line {head} was in flight")
        if RESEND_RE.match(line):
            self._stats["resends"] += 1
            raise _Anomaly(f"{line} while lines from {head} were in flight")
        if line == "start":
            raise _Anomaly("start")
        if "busy:" in line:
            return "busy", None
        if line.startswith("Error:") or line.startswith("Error "):
            text = line[6:].strip()
            if "halted" in text or "kill" in text.lower():
                self._fatal(f"the rig is halted at line {head}: {text}", head)
            if is_line_error(text):
                return "info", None  # its Resend follows
            self._fatal(f"rig error at line {head} ({self._program.commands[head - 1]}): {text}", head)
        if "EMERGENCY" in line or "KILLED" in line:
            self._fatal(f"the rig is halted at line {head}", head)
        if is_rejection(line):
            self._fatal(f"rig refused line {head} ({self._program.commands[head - 1]}): {line}", head)
        return "info", None

    def _head_deadline(self, head: int, since: float, extra_s: float = 0.0) -> float:
        return since + self._line_timeout(head) + extra_s * self.time_scale

    # ------------------------------------------------------------------ liquifab protocol
    def _window_liquifab(self) -> None:
        """Stream from ``self._next`` while lines are streamable; returns with nothing in flight (after an M790
        recovery if anything unexpected happened)."""
        inflight: deque[int] = deque()
        first = self._next
        sent_upto = self._next - 1
        since = time.monotonic()
        try:
            while True:
                sent_upto = self._fill(inflight, sent_upto, first)
                if not inflight:
                    return
                self._group_commit()
                head = inflight[0]
                kind, k = self._window_reply(head, self._head_deadline(head, since), self._window_watchdog(head, since))
                if kind == "busy" and not self._program.uv_on[head - 1]:
                    since = time.monotonic()
                if kind != "ok" or k is None or k < inflight[0]:
                    continue  # a late ok, or an ok without a number: not for the lines in flight
                if k > sent_upto:
                    raise _Anomaly(f"the rig reports line {k}, beyond the last line sent ({sent_upto})")
                while inflight and inflight[0] <= k:
                    self._acknowledge(inflight.popleft(), durable=False)
                since = time.monotonic()
        except _WatchdogTrip:
            self._uv_off_now(inflight[0])
            self._recover(attempts=self._watchdog_attempts)
        except _Anomaly as why:
            self._events.append(f"window stopped: {why}; asking the rig (M790)")
            self._drain_inflight(inflight, sent_upto)
            self._recover()

    def _drain_inflight(self, inflight: deque, sent_upto: int) -> None:
        """liquifab protocol, after an anomaly: read the replies of the lines still in flight (each line the rig
        received ends its answer with one ``ok``; a line behind a bad one gets ``Error:`` + ``Resend:`` + ``ok``),
        journaling the ``ok N`` of lines that ran, until every line has answered or the link is quiet for
        timeout_s. Then the recovery's own commands are not taken for those replies."""
        program = self._program
        expected = len(inflight)
        planned = sum(program.durations_s[k - 1] for k in inflight) * self.time_scale
        deadline = time.monotonic() + self.timeout_s + planned
        while expected > 0:
            line = self._readline(deadline)
            if line is None:
                return
            deadline = max(deadline, time.monotonic() + self.timeout_s)
            ok = OK_RE.match(line)
            if not ok:
                continue
            expected -= 1
            k = int(ok[1]) if ok[1] is not None else None
            if k is not None and inflight and inflight[0] <= k <= sent_upto:
                while inflight and inflight[0] <= k:
                    self._acknowledge(inflight.popleft(), durable=False)

    # ------------------------------------------------------------------ marlin protocol
    def _journal_accepted(self, n: int, state: dict) -> None:
        """Line n was acknowledged (marlin protocol): journal what has run, in order."""
        program = self._program
        head = program.commands[n - 1].split()[0].upper()
        if program.kinds[n - 1] == "move" and self.confirm_execution:
            state["move"] = n  # planned, not yet run: a later G4 / M400 confirms it
            state["accepted"] = n
            return
        state["accepted"] = n
        if state["move"] is not None and head not in SYNC_HEADS:
            return  # ran, but behind a move that may still be running: journaled with it
        state["move"] = None
        while self._next <= n:
            self._acknowledge(self._next, durable=False)  # group commit (see the module docstring)

    def _barrier(self, state: dict) -> None:
        """``M400``: every acknowledged line has run; journal them."""
        if self._next > state["accepted"]:
            return
        move = state["move"]
        extra = self._program.durations_s[move - 1] * self.time_scale if move else 0.0
        self._simple("M400", self.timeout_s + extra + self.long_timeout_s)
        state["move"] = None
        while self._next <= state["accepted"]:
            self._acknowledge(self._next, durable=False)

    def _window_marlin(self) -> None:
        """Stream from ``self._next`` while lines are streamable (marlin protocol, ADVANCED_OK); returns with
        nothing in flight and every acknowledged line journaled."""
        program = self._program
        inflight: deque[int] = deque()
        first = self._next
        state = {"move": None, "accepted": self._next - 1}
        self._window_sent = self._next - 1
        since = time.monotonic()

        def may_send(n: int) -> bool:  # at most one move not yet confirmed
            return program.kinds[n - 1] != "move" or not self.confirm_execution or (
                state["move"] is None and not any(program.kinds[k - 1] == "move" for k in inflight))

        try:
            while True:
                self._window_sent = self._fill(inflight, self._window_sent, first, may_send)
                if not inflight:
                    nxt = self._window_sent + 1
                    self._barrier(state)
                    if not (self._streamable(nxt, first) and program.kinds[nxt - 1] == "move"):
                        return
                    since = time.monotonic()
                    continue  # a move after a move: confirmed by the M400, go on
                self._group_commit()
                head = inflight[0]
                pending = state["move"]
                extra = program.durations_s[pending - 1] if pending and head != pending else 0.0
                kind, k = self._window_reply(head, self._head_deadline(head, since, extra),
                                             self._window_watchdog(head, since))
                if kind == "busy" and not program.uv_on[head - 1]:
                    since = time.monotonic()
                if kind != "ok" or (k is not None and k < head):
                    continue  # a late ok (ADVANCED_OK numbers the line it acknowledges)
                self._journal_accepted(inflight.popleft(), state)
                since = time.monotonic()
        except _WatchdogTrip:
            self._uv_off_now(inflight[0])
            self._resync(attempts=self._watchdog_attempts)  # M112 if the rig stays silent
            self._simple(self._uv_off_command)
            self._resolve_window(state)
        except _Anomaly as why:
            self._events.append(f"window stopped: {why}; resynchronising (M400 + M114)")
            if str(why) == "start":
                self._reset_in_window()
            self._resolve_window(state)

    def _reset_in_window(self) -> None:
        """The firmware restarted with lines in flight: resume only if every line not journaled may run again."""
        from .sender import _Reset  # noqa: PLC0415 - the sender module imports this one

        program = self._program
        for n in range(self._next, self._window_sent + 1):
            kind = program.kinds[n - 1]
            if kind in ("move", "jet") or (kind == "dwell" and program.uv_on[n - 1]):
                what = {"move": "plunger move", "jet": "jet pulse"}.get(kind, "UV exposure")
                self._fatal(f"the rig reset with lines {self._next}..{self._window_sent} in flight, among them line "
                            f"{n} ({program.commands[n - 1]}), a {what} of unknown progress: check the rig, then "
                            f"resume with --resume (line {self._next} runs again)", self._next)
        raise _Reset

    def _resolve_window(self, state: dict) -> None:
        """After an anomaly: M400 + M114 (every reply is in, every accepted line has run), then probe the first
        line not journaled until the firmware says where it stands."""
        from .sender import _EFFECT_KINDS, _Reset  # noqa: PLC0415 - the sender module imports this one

        program = self._program
        for _ in range(self.max_retries + 1):
            try:
                self._resync()
            except _Reset:
                self._reset_in_window()
            h = self._next
            reply = self._exchange(numbered(h, program.commands[h - 1]), self._line_timeout(h), expect_n=h)
            if reply.halted:
                self._fatal(f"the rig is halted at line {h}", h)
            if reply.start:
                self._reset_in_window()
            if reply.rejected:
                self._fatal(f"rig refused line {h} ({program.commands[h - 1]}): {reply.rejected[0]}", h)
            command_errors = [e for e in reply.errors if not is_line_error(e)]
            if command_errors and reply.ok:
                self._fatal(f"rig error at line {h} ({program.commands[h - 1]}): {command_errors[0]}", h)
            k = reply.resend
            if k is not None and k > h:  # the firmware has lines up to k - 1, and they have run (M400)
                if k - 1 > max(self._window_sent, h):
                    self._fatal(f"the rig asks for line {k}, beyond the last line sent ({self._window_sent})", h)
                self._events.append(f"lines {h}..{k - 1} had reached the rig: acknowledged after M400")
                while self._next < k:
                    self._acknowledge(self._next)
                return
            if k is not None and k < h:
                self._fatal(f"the rig asks for line {k}, already confirmed (line {h} next)", h)
            if reply.ok and k is None and not reply.errors and not reply.garbled and not reply.timeout:
                if self.confirm_execution and program.kinds[h - 1] in _EFFECT_KINDS:
                    self._confirm(h)
                self._acknowledge(h)
                return
        self._fatal(f"line {self._next} could not be resolved after {self.max_retries} probes", self._next)

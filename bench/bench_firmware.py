"""Streaming throughput of ``liquifab rig send`` (the CLI path: journal with fsync, progress bar) on a pty.

The responder runs in its own process, as a rig is its own device, behind a pseudo-terminal: a fast responder
(:func:`serve_fast`: one select loop that answers ``ok N<n> P16 B3`` (ADVANCED_OK, Marlin's default BUFSIZE 4) and
the M110 / M790 handshake, nothing else), or the full simulated rig (``liquifab rig simulate --pty``, instant
commands, ADVANCED_OK with a 4-slot command queue and a 128-byte receive buffer, or ``--plain-ok``). A pty has no
baud rate, so for the paced rows the transport paces every byte at 10 bit times of 115 200 baud (8N1) both ways,
like a UART. ``ratio to link`` = program bytes per second (the numbered lines as sent) / 11 520 bytes/s, the
share of the link's line capacity (host to rig) the stream uses; with ADVANCED_OK the sender keeps up to B lines
in flight (firmware_cfg/window.py), with a plain ok one. The reference, measured in the same run on the same
transport, is a bare loop with one line in flight (write the numbered line, read to its ok: no journal, no
progress, no checks): ``ratio to reference`` = CLI lines/s / reference lines/s. The program is the reference
brick's step body repeated (waits instant), so line lengths are those of real programs.

Last rows: 2 000 and 20 000 lines without pacing, the time per line of each (linear time: equal).
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import serial
from rich.console import Console
from rich.table import Table
from typer.testing import CliRunner

from firmware_cfg import BrickProcessInput, RigConfig, plan_program, program_gcode
from firmware_cfg.protocol import numbered, parse_program
from firmware_cfg.window import RX_BUFFER_BYTES
from liquifab.rig_cli import app

BAUD = 115_200
LINK_LINES = 4000
LINEAR = (2000, 20_000)
TARGET_LINK_RATIO = 0.90  # issue 14: at least 90 % of the 115 200 baud link limit
# The fast responder answers like Marlin with its default BUFSIZE 4 and ADVANCED_OK: B = 3 free slots.
FAST_FREE_SLOTS = 3
REFERENCE = BrickProcessInput("reference brick", 60000.0, 80000.0, 8.0, 45.0,
                              ("+x#0", "-x#0", "+y#0", "-y#0", "+z#0", "-z#0"))


def program(dialect: str, lines: int) -> str:
    """Header and settings (no soft limits: the repeated body would run past the stroke), then step bodies."""
    text = program_gcode(plan_program(RigConfig.model_validate({"firmware": {"dialect": dialect}}), [REFERENCE]))
    all_lines = [line for line in text.splitlines() if not line.startswith("M771")]
    start = next(i for i, line in enumerate(all_lines) if line.startswith("; ==== step"))
    head, body = all_lines[:start], all_lines[start:]
    out = list(head)
    count = sum(1 for line in head if line.split(";")[0].strip())
    while count < lines:
        for line in body:
            if count >= lines:
                break
            out.append(line)
            if line.split(";")[0].strip() and not line.startswith("@"):
                count += 1
    return "\n".join(out) + "\n"


def serve_fast(baud: int) -> None:
    """The fast responder: prints its pty path, then answers until stdin closes; each byte paced at ``baud``."""
    import os
    import select
    import tty

    from firmware_cfg.protocol import RigState, checksum, format_state

    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    print(os.ttyname(slave), flush=True)
    byte_s = 10.0 / baud if baud else 0.0
    last, buffer, in_free, out_free = 0, b"", 0.0, 0.0
    outbox: list[tuple[float, bytes]] = []  # (due time, bytes), in order
    counted = [0, 0]
    while True:
        timeout = max(0.0, outbox[0][0] - time.monotonic()) if outbox else 0.5
        ready, _, _ = select.select([master, sys.stdin], [], [], timeout)
        now = time.monotonic()
        if sys.stdin in ready and not sys.stdin.readline():
            print(json.dumps({"bytes": counted, "last": last}), flush=True)
            return
        if master in ready:
            buffer += os.read(master, 4096)
            while b"\n" in buffer:
                line, buffer = buffer.split(b"\n", 1)
                counted[0] += len(line) + 1
                in_free = max(in_free, now) + (len(line) + 1) * byte_s
                body = line.rsplit(b"*", 1)[0]
                text = body.decode("ascii", "replace")
                reply = []
                if text.startswith("N"):
                    number, _, command = text.partition(" ")
                    n = int(number[1:])
                    if b"*" in line and int(line.rsplit(b"*", 1)[1]) == checksum(body) and (
                            n == last + 1 or command.startswith("M110")):
                        last = int(command.split("N")[1]) if command.startswith("M110") else n
                    reply.append(f"ok N{last} P16 B{FAST_FREE_SLOTS}")
                elif text.startswith("M790"):
                    query = int(text.split("Q")[1])
                    reply += [format_state(RigState(last, 0, 0, (0, 0), (0, 0), False, "00000000", query)),
                              f"ok N{last} P16 B{FAST_FREE_SLOTS}"]
                else:
                    if text.startswith("M110"):
                        last = int(text.split("N")[1])
                    reply.append(f"ok N{last} P16 B{FAST_FREE_SLOTS}")
                for item in reply:
                    data = (item + "\n").encode("ascii")
                    out_free = max(out_free, in_free) + len(data) * byte_s
                    outbox.append((out_free, data))
        while outbox and outbox[0][0] <= time.monotonic():
            counted[1] += len(outbox[0][1])
            os.write(master, outbox.pop(0)[1])


class _Fast:
    """:func:`serve_fast` in a subprocess."""

    def __init__(self, baud: int) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", f"import bench.bench_firmware as b; b.serve_fast({baud})"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=str(Path(__file__).resolve().parent.parent))
        self.url = self.proc.stdout.readline().strip()

    def stop(self) -> dict:
        self.proc.stdin.close()
        log = json.loads(self.proc.stdout.readline())
        self.proc.wait(timeout=30)
        return log


class _Responder:
    """``liquifab rig simulate --pty`` in a subprocess; ``stop()`` returns its log (executed lines, bytes)."""

    def __init__(self, tmp: Path, baud: int | None, plain_ok: bool) -> None:
        self.log = tmp / "sim.json"
        args = [sys.executable, "-c", "from liquifab.rig_cli import app; app()", "simulate", "--pty",
                "--time-scale", "0", "--keepalive-s", "1", "--log", str(self.log)]
        args += ["--baud", str(baud)] if baud else []
        args += ["--plain-ok"] if plain_ok else []
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        self.url = self.proc.stdout.readline().strip()

    def stop(self) -> dict:
        self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=30)
        return json.loads(self.log.read_text())


def _check(log: dict, total: int) -> int:
    assert [n for n, _ in log["executed"]] == list(range(1, total + 1)), "not every line ran exactly once"
    return sum(log["bytes"])


def _cli(dialect: str, lines: int, baud: int | None, fast: bool = False, plain_ok: bool = False) -> dict:
    """``liquifab rig send`` of a ``lines``-line program to the fast responder or the simulated rig (ADVANCED_OK
    unless ``plain_ok``); the run's lines, seconds, exchanged bytes and program bytes (numbered lines as sent)."""
    text = program(dialect, lines)
    total = parse_program(text).total
    with tempfile.TemporaryDirectory() as tmp:
        responder = _Fast(baud or 0) if fast else _Responder(Path(tmp), baud, plain_ok=plain_ok)
        path = Path(tmp) / "rig.gcode"
        path.write_text(text)
        try:
            start = time.perf_counter()
            result = CliRunner().invoke(app, ["send", responder.url, str(path), "--time-scale", "0",
                                              "--timeout-s", "2", "--yes"])
            seconds = time.perf_counter() - start
        finally:
            log = responder.stop()
        journal = (Path(tmp) / "rig.gcode.journal").read_text().count("ack ")
    assert result.exit_code == 0, result.output
    assert journal == total
    sent = sum(len(numbered(n, c)) for n, c in enumerate(parse_program(text).commands, start=1))
    if fast:
        assert log["last"] == total
        return {"lines": total, "seconds": seconds, "bytes": sum(log["bytes"]), "program_bytes": sent}
    return {"lines": total, "seconds": seconds, "bytes": _check(log, total), "program_bytes": sent}


def _reference(dialect: str, lines: int, baud: int | None, window: int = 1, simulated: bool = False) -> dict:
    """A bare loop (no journal, no progress, no checks) keeping ``window`` numbered lines in flight, on the fast
    responder or the simulated rig: what the transport and the responder allow."""
    commands = parse_program(program(dialect, lines)).commands
    with tempfile.TemporaryDirectory() as tmp:
        responder = _Responder(Path(tmp), baud, plain_ok=False) if simulated else _Fast(baud or 0)
        try:
            port = serial.serial_for_url(responder.url, baudrate=BAUD, timeout=1.0)
            time.sleep(0.2)
            port.reset_input_buffer()
            start = time.perf_counter()
            sent = done = 0
            sizes = [len(numbered(n, c)) for n, c in enumerate(commands, start=1)]
            while done < len(commands):
                # the sender's bound (firmware_cfg/window.py): 3 lines in the queue, the rest in 128 bytes
                while sent < len(commands) and sent - done < window and (
                        sent - done < 3 or sum(sizes[done + 3:sent]) + sizes[sent] <= RX_BUFFER_BYTES):
                    sent += 1
                    port.write(numbered(sent, commands[sent - 1]))
                reply = port.readline()
                if reply.startswith(b"ok"):
                    done += 1
                elif not reply and time.perf_counter() - start > 600:
                    raise RuntimeError("the responder stopped answering")
            seconds = time.perf_counter() - start
            port.close()
        finally:
            log = responder.stop()
    if simulated:
        _check(log, len(commands))
    else:
        assert log["last"] == len(commands)
    sent_bytes = sum(len(numbered(n, c)) for n, c in enumerate(commands, start=1))
    return {"lines": len(commands), "seconds": seconds, "bytes": sum(log["bytes"]), "program_bytes": sent_bytes}


def _table() -> Table:
    table = Table(title="liquifab rig send throughput on a pty (journal fsync + progress on in every CLI row)")
    for column in ("case", "lines", "time (s)", "lines/s", "program bytes/s", "ratio to link", "ratio to reference"):
        table.add_column(column, justify="left" if column == "case" else "right")
    return table


def main(console: Console) -> None:
    """Every row: lines/s and ``ratio to link`` = program bytes/s over what the 115 200 baud link carries one way
    (11 520 bytes/s, 8N1): the share of the link's line capacity the stream uses."""
    link_bytes_s = BAUD / 10.0
    table = _table()

    def row(label, run, ref):
        rate = run["lines"] / run["seconds"]
        link = run["program_bytes"] / run["seconds"] / link_bytes_s
        table.add_row(label, str(run["lines"]), f"{run['seconds']:.2f}", f"{rate:,.0f}",
                      f"{run['program_bytes'] / run['seconds']:,.0f}", f"{link:.3f}",
                      f"{rate / (ref['lines'] / ref['seconds']):.3f}")
        return link

    # 1. the sender's capacity on an unpaced pty (one line in flight in the reference loop)
    ref = _reference("liquifab", LINK_LINES, None)
    row("reference loop (1 line in flight), fast responder, unpaced", ref, ref)
    for label, args in (("CLI, liquifab, fast responder, unpaced", ("liquifab", True, False)),
                        ("CLI, liquifab, simulated rig, unpaced", ("liquifab", False, False)),
                        ("CLI, marlin ADVANCED_OK, simulated rig, unpaced", ("marlin", False, False)),
                        ("CLI, marlin plain ok (1 in flight), simulated rig, unpaced", ("marlin", False, True))):
        row(label, _cli(args[0], LINK_LINES, None, fast=args[1], plain_ok=args[2]), ref)
    # 2. an emulated 115 200 baud wire (every byte paced both ways, like a UART)
    ref_paced = _reference("liquifab", LINK_LINES, BAUD)
    row(f"reference loop (1 line in flight), fast responder, paced {BAUD}", ref_paced, ref_paced)
    row(f"bare loop (the sender's window, no journal), simulated rig, paced {BAUD}",
        _reference("liquifab", LINK_LINES, BAUD, window=16, simulated=True), ref_paced)
    paced = {}
    for label, args in (("CLI, liquifab, fast responder", ("liquifab", True, False)),
                        ("CLI, liquifab, simulated rig", ("liquifab", False, False)),
                        ("CLI, marlin ADVANCED_OK, simulated rig", ("marlin", False, False)),
                        ("CLI, marlin plain ok (1 in flight), simulated rig", ("marlin", False, True))):
        run = _cli(args[0], LINK_LINES, BAUD, fast=args[1], plain_ok=args[2])
        paced[label] = row(f"{label}, paced {BAUD}", run, ref_paced)
    # 3. linear time: the time per line of a long program over a short one
    per_line = {}
    for lines in LINEAR:
        run = _cli("liquifab", lines, None, True)
        per_line[lines] = run["seconds"] / run["lines"]
        row(f"CLI, liquifab, fast responder, unpaced, {lines} lines", run, ref)
    console.print(table)
    for label in ("CLI, liquifab, fast responder", "CLI, liquifab, simulated rig",
                  "CLI, marlin ADVANCED_OK, simulated rig"):
        verdict = "meets" if paced[label] >= TARGET_LINK_RATIO else "MISSES"
        console.print(f"{label} at {BAUD} baud: {paced[label]:.0%} of the link's line capacity ({verdict} the "
                      f"{TARGET_LINK_RATIO:.0%} target).")
    console.print(f"{LINEAR[1]} lines cost {per_line[LINEAR[1]] / per_line[LINEAR[0]]:.2f}x the time per line of "
                  f"{LINEAR[0]}.")


if __name__ == "__main__":
    main(Console())

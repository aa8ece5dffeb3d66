"""Streaming throughput (lines per second) of the sender through the simulated rig.

A pseudo-terminal is the measured transport (what a USB serial rig looks like to the host); a TCP socket on
127.0.0.1 is the reference in the same run. Commands are instant (no dwell), so the numbers measure the
protocol: one numbered, checksummed line in flight, ``ok N<n>`` per line, a journal fsync per line.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from rich.console import Console
from rich.table import Table

from firmware_cfg import Faults, RigServer, Sender, SimulatedRig

LINES = 2000


def _program(lines: int) -> str:
    out = ["; liquifab:pump T0 label=polymer steps_per_mm=1600.0000 area_mm2=660.5199",
           "M92 T0 E1600.0000", "M83", "T0"]
    while len(out) < lines + 1:
        out += ["M42 P8 S0", "G1 E0.00125 F6000.00"]  # two steps of plunger per move, instant at this feed
    return "\n".join(out[: lines + 1]) + "\n"


def _measure(pty: bool, fsync: bool, faults: Faults, text: str) -> tuple[float, int, float]:
    rig = SimulatedRig(faults, time_scale=0.0, keepalive_s=0.05)
    with tempfile.TemporaryDirectory() as tmp, RigServer(rig, pty=pty) as server:
        sender = Sender(server.url, journal=Path(tmp) / "bench.journal", fsync=fsync, timeout_s=0.2,
                        long_timeout_s=0.2, time_scale=0.0, keepalive_s=0.05, reconnect_delay_s=0.02)
        report = sender.send(text)
    assert rig.executed == {n: 1 for n in range(1, report.lines_total + 1)}
    return report.lines_per_s, len(report.acknowledged), report.duration_s


def main(console: Console) -> None:
    text = _program(LINES)
    table = Table(title=f"Rig streaming throughput ({LINES} lines through the simulator)")
    for column in ("transport", "journal", "faults", "lines", "time (s)", "lines/s"):
        table.add_column(column, justify="right" if column in ("lines", "time (s)", "lines/s") else "left")
    cases = [
        ("pty", True, "fsync", Faults(), text),
        ("pty", False, "no fsync", Faults(), text),
        ("tcp (reference)", True, "fsync", Faults(), text),
        ("tcp (reference)", False, "no fsync", Faults(), text),
        ("pty", False, "no fsync", Faults(corrupt_rate=0.01, seed=1), _program(LINES // 4)),
    ]
    for name, fsync, journal, faults, program in cases:
        rate, lines, seconds = _measure(name == "pty", fsync, faults, program)
        label = "none" if faults == Faults() else "1% corrupt (0.2 s timeout)"
        table.add_row(name, journal, label, str(lines), f"{seconds:.2f}", f"{rate:,.0f}")
    console.print(table)


if __name__ == "__main__":
    main(Console())

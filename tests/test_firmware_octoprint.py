"""The marlin dialect and the sender against OctoPrint's VirtualPrinter (a Marlin emulation nobody here wrote).

The printer runs in OctoPrint's own venv (``firmware_cfg.peers``: OctoPrint pins psutil<7, this project needs
psutil>=7) behind a pseudo-terminal (``firmware_cfg/peers/octoprint_bridge.py``), with OctoPrint's default
plugin settings: plain ``ok`` (no ADVANCED_OK), ``wait`` when idle, the start banner with a non-ASCII byte,
and its ``simulated_errors`` (line 100: resend; 105: resend, then the next line ignored while the counter says
105 was received; 110: an error without a resend; 115: checksum mismatch). The bridge records every command
that reached the printer's command handlers, so the tests see what ran, in which order, how often.
"""

from __future__ import annotations

import json
import subprocess

import pytest

from firmware_cfg import BrickProcessInput, RigConfig, Sender, SenderError, plan_program, program_gcode
from firmware_cfg.peers import BRIDGE, octoprint_python
from firmware_cfg.protocol import parse_program

FACES = ("+x#0", "-x#0", "+y#0", "-y#0", "+z#0", "-z#0")
# A marlin-dialect rig with millisecond waits and tiny volumes: the VirtualPrinter sleeps every G4 in real time
# and a tenth of every move.
FAST = {"firmware": {"dialect": "marlin"},
        "process": {"relax_min_s": 0.3, "relax_factor": 0.0, "inject_settle_s": 0.05, "inflate_settle_s": 0.05},
        "puncture": {"settle_s": 0.05, "pulse_ms": 20},
        "uv": {"irradiance_mw_cm2": 8000.0, "max_stage_s": 0.2, "cool_pause_s": 0.1}}
RIG = RigConfig.model_validate(FAST)
STEPS = [BrickProcessInput(f"brick {k}", 300.0, 400.0, 8.0, 45.0, FACES[: 6 - k]) for k in range(3)]
TEXT = program_gcode(plan_program(RIG, STEPS))
PROGRAM = parse_program(TEXT)
TWO_EXTRUDERS = {"numExtruders": 2}  # the rig has two syringe pumps: Marlin's EXTRUDERS 2
SYNC = ("M400", "M114")  # the sender's own confirmations and resyncs, and the program's M400s


def line_of(prefix: str, after: int = 0) -> int:
    return next(i + 1 for i, c in enumerate(PROGRAM.commands) if c.startswith(prefix) and i + 1 > after)


@pytest.fixture(scope="module")
def python():
    return octoprint_python()


class Printer:
    def __init__(self, python, tmp_path, settings, reset_at_line=None):
        self.log = tmp_path / "virtual-printer.json"
        args = [str(python), str(BRIDGE), "--settings", json.dumps(settings), "--log", str(self.log)]
        if reset_at_line:
            args += ["--reset-at-line", str(reset_at_line)]
        self.proc = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.url = self.proc.stdout.readline().strip()
        assert self.url.startswith("/dev/"), self.url

    def stop(self) -> dict:
        self.proc.stdin.close()
        self.proc.wait(timeout=20)
        return json.loads(self.log.read_text())


def send(url, journal, **kw):
    options = dict(journal=journal, timeout_s=0.5, long_timeout_s=1.0, uv_watchdog_s=1.0)
    options.update(kw)
    return Sender(url, **options).send(TEXT)


def program_order(commands):
    return [c for c in commands if c not in SYNC]


def test_program_reaches_the_simulated_error_lines():
    assert PROGRAM.total > 115  # VirtualPrinter's default simulated_errors are at lines 100, 105, 110, 115
    assert all(not c.startswith(("M760", "M771", "M790", "M791", "M0 ", "G4 S")) for c in PROGRAM.commands)


def test_stock_virtual_printer_refuses_the_second_syringe(python, tmp_path):
    """Stock settings: one extruder. T1 answers 'echo:T1 Invalid extruder' and ok: a rejection, not a success."""
    printer = Printer(python, tmp_path, {})
    journal = tmp_path / "run.journal"
    t1 = line_of("T1")
    try:
        with pytest.raises(SenderError, match=rf"refused line {t1} \(T1\): echo:T1 Invalid extruder") as info:
            send(printer.url, journal)
    finally:
        log = printer.stop()
    assert info.value.line == t1
    assert journal.read_text().splitlines()[1:] == [f"ack {n}" for n in range(1, t1)]
    assert program_order(log["executed"]) == program_order(PROGRAM.commands[:t1])


def test_two_extruder_virtual_printer_runs_every_line_once_through_its_errors(python, tmp_path):
    printer = Printer(python, tmp_path, TWO_EXTRUDERS)
    journal = tmp_path / "run.journal"
    try:
        report = send(printer.url, journal)
    finally:
        log = printer.stop()
    assert report.finished and report.protocol == "marlin"
    assert program_order(log["executed"]) == program_order(PROGRAM.commands)
    assert journal.read_text().splitlines()[1:] == [f"ack {n}" for n in range(1, PROGRAM.total + 1)]
    assert report.dispensed_steps == PROGRAM.dispensed[-1]
    assert report.operator_steps == 3  # one @pause per brick, never sent to the printer
    assert report.resends >= 2 and report.timeouts >= 2  # lines 100 / 115 resent; 105 and 110 timed out
    # line 105 was counted by the printer but never ran: the sender ran it (unnumbered) instead of skipping it
    assert any("line 105" in e and "running it again" in e for e in report.events)
    # every move, dwell, valve and UV line was confirmed with M400 after its ok
    effects = sum(1 for k in PROGRAM.kinds if k in ("move", "dwell", "jet", "uv-on", "uv-off", "switch"))
    assert log["executed"].count("M400") >= effects + PROGRAM.commands.count("M400")


def test_resend_ratio_ten_percent(python, tmp_path):
    """Every 10th received line answered with a checksum error and a resend of the next line (not run)."""
    printer = Printer(python, tmp_path, {**TWO_EXTRUDERS, "resend_ratio": 10, "simulated_errors": []})
    try:
        report = send(printer.url, tmp_path / "run.journal")
    finally:
        log = printer.stop()
    assert report.finished and report.resends > 0  # ~1 in 10 numbered lines (the ratio counts every line)
    assert program_order(log["executed"]) == program_order(PROGRAM.commands)


def test_a_move_counted_but_not_run_is_found_by_its_position(python, tmp_path):
    """resend_with_timeout on the first plunger move: the printer counts the line, never runs it, and ignores the
    resent copy. The sender reads M114 before and after: E unchanged, so the move is run (once), not skipped."""
    n = line_of("G1 E")
    printer = Printer(python, tmp_path, {**TWO_EXTRUDERS, "simulated_errors": [f"{n}:resend_with_timeout"]})
    try:
        report = send(printer.url, tmp_path / "run.journal")
    finally:
        log = printer.stop()
    assert report.finished
    assert any(f"counted line {n} without running it (M114 E unchanged)" in e for e in report.events)
    assert program_order(log["executed"]) == program_order(PROGRAM.commands)


def test_reset_on_a_valve_line_replays_the_settings_and_resumes(python, tmp_path):
    n = line_of("M42 P25 S255")  # a jet valve line: repeating it is harmless
    printer = Printer(python, tmp_path, {**TWO_EXTRUDERS, "simulated_errors": []}, reset_at_line=n)
    try:
        report = send(printer.url, tmp_path / "run.journal")
    finally:
        log = printer.stop()
    assert log["counters"]["resets"] == 1 and report.finished
    assert any(f"while line {n} was in flight" in e for e in report.events)
    executed = program_order(log["executed"])
    replayed = ("M92", "M203", "M201", "M204", "M302", "M83", "T0", "T1", "M42", "M5")
    effects = [c for c in executed if not c.startswith(replayed)]
    assert effects == [c for c in program_order(PROGRAM.commands) if not c.startswith(replayed)]
    # the lost line ran once after the reset (pin 25 had not been set before it, so no replay touched it)
    assert executed.count(PROGRAM.commands[n - 1]) == PROGRAM.commands.count(PROGRAM.commands[n - 1])


def test_reset_during_a_plunger_move_stops_safely(python, tmp_path):
    n = line_of("G1 E", after=line_of("T1"))  # the first inflation move
    printer = Printer(python, tmp_path, {**TWO_EXTRUDERS, "simulated_errors": []}, reset_at_line=n)
    journal = tmp_path / "run.journal"
    try:
        with pytest.raises(SenderError, match=rf"reset during line {n} .*plunger move of unknown progress") as info:
            send(printer.url, journal)
    finally:
        log = printer.stop()
    assert info.value.line == n
    assert journal.read_text().splitlines()[1:] == [f"ack {k}" for k in range(1, n)]
    assert program_order(log["executed"]) == program_order(PROGRAM.commands[: n - 1])

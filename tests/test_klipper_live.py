"""The klipper dialect streamed live by our sender to Klipper's own host over a pseudo-terminal.

Klipper's host (the vendored ``tests/vendor/klipper/klippy/klippy.py``, commit 84104bbb) reads its G-code from a
pty it creates (``-I <folder>/printer``, the serial port OctoPrint or Mainsail would open) and, in its
``debugoutput`` mode (``-o out.serial -d atmega2560.dict``), writes the MCU commands it would send to a file
instead of a serial port. ``liquifab rig send <folder>/printer rig.gcode`` — the real CLI path, numbered lines,
checksums, ``M400`` confirmation, journal — streams the program to it as to a printer. Klipper answers every
command with its own ``ok`` / ``!!`` replies; ``parsedump.py`` (Klipper's decoder) turns the MCU stream into
commands, from which the tests read what the MCU would do: the step count of each pump, the clock of every jet
and UV switch. The expected numbers are hand calculations from the rig settings (independent of our simulator
and of the program's own numbers), as in tests/test_firmware_klipper.py (batch mode).

Klipper schedules a command that follows an idle toolhead ``BUFFER_TIME_START`` = 0.25 s ahead (toolhead.py), so
the sender's ``M400`` after each line stretches the *settle* waits that follow it by up to that much; inside a UV
exposure the sender sends no ``M400`` (see ``Sender._defers_confirmation``), and the exposure must last exactly
its planned time.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from firmware_cfg import RigConfig, write_outputs
from firmware_cfg.protocol import parse_program
from liquifab.rig_cli import app
from tests.test_firmware_klipper import (
    FAST,
    MCU_WRAP_S,
    PRINTER_CFG,
    SMALL,
    _dictionary,
    klippy,  # noqa: F401 - the module fixture (a private copy of the vendored host)
    mcu_events,
    pulses,
)

# Klipper's toolhead.BUFFER_TIME_START: how far ahead Klipper schedules a command after its toolhead went idle
# (each M400 the sender sends between two lines lets it go idle once).
BUFFER_TIME_START_S = 0.25
# klippy builds its C helper on first start (gcc, ~10 s on this machine) and connects to the file "MCU" in ~1 s.
KLIPPY_READY_TIMEOUT_S = 90.0
# One MCU clock tick at 16 MHz is 62.5 ns; switch times are compared to 1 µs.
TICK_TOLERANCE_S = 1e-6
# Host-side delays inside one gap between two switches (the sender's reads and writes, a loaded machine): they
# move Klipper's print time on after an idle toolhead. Measured: 1 ms per gap (a gap = planned + 0.251 s).
HOST_DELAY_S = 0.1


class LiveKlippy:
    """``klippy.py printer.cfg -I <folder>/printer -o out.serial -d <dict>`` in a subprocess, until ``stop()``."""

    def __init__(self, klippy_dir: Path, folder: Path) -> None:
        self.klippy_dir = klippy_dir
        self.tty = folder / "printer"
        self.log = folder / "klippy.log"
        self.out = folder / "out.serial"
        self.proc = subprocess.Popen(
            [sys.executable, str(klippy_dir / "klippy.py"), str(folder / "printer.cfg"), "-I", str(self.tty),
             "-o", str(self.out), "-d", str(_dictionary()), "-l", str(self.log)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + KLIPPY_READY_TIMEOUT_S
        while time.monotonic() < deadline:  # ready once the (file) MCU is configured and the pty exists
            text = self.log.read_text(errors="replace") if self.log.exists() else ""
            if "Configured MCU" in text and self.tty.exists():
                time.sleep(0.2)  # klippy:ready follows the configuration in the same reactor pass
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        self.stop()
        raise AssertionError(f"klippy did not get ready: {text[-2000:]}")

    def stop(self) -> str:
        """Terminate klippy; the decoded MCU commands (parsedump.py) of everything it wrote."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        if not self.out.exists():
            return ""
        return subprocess.run(
            [sys.executable, str(self.klippy_dir / "parsedump.py"), str(_dictionary()), str(self.out)],
            capture_output=True, text=True, timeout=120, check=True).stdout


def _prepare(folder: Path, rig: RigConfig, extra_gcode: str = "") -> Path:
    write_outputs(folder, rig, [SMALL])
    (folder / "printer.cfg").write_text(PRINTER_CFG)
    gcode = folder / "rig.gcode"
    if extra_gcode:
        gcode.write_text(gcode.read_text() + extra_gcode)
    return gcode


def _send(klippy_live: LiveKlippy, gcode: Path):
    """``liquifab rig send <pty> rig.gcode --yes`` (the @pause before the UV is confirmed by --yes)."""
    return CliRunner().invoke(app, ["send", str(klippy_live.tty), str(gcode), "--yes", "--time-scale", "0.001",
                                    "--timeout-s", "5"])


def test_klipper_host_runs_the_program_streamed_live_over_its_pty(klippy, tmp_path):  # noqa: F811
    rig = RigConfig.model_validate(FAST)
    gcode = _prepare(tmp_path, rig)
    program = parse_program(gcode.read_text())
    live = LiveKlippy(klippy, tmp_path)
    try:
        result = _send(live, gcode)
    finally:
        decoded = live.stop()
    log = live.log.read_text(errors="replace")
    assert result.exit_code == 0, result.output + log[-2000:]
    assert f"sent {program.total} of {program.total} lines" in result.output
    assert "marlin protocol" in result.output and "operator steps 1" in result.output
    journal = (tmp_path / "rig.gcode.journal").read_text().splitlines()
    assert journal[1:] == [f"ack {n}" for n in range(1, program.total + 1)]  # every line, once, in order
    assert "Unknown command" not in log and "Shutdown" not in log
    pins, steps, forward, events = mcu_events(decoded)
    # hand calculation: 10 ml through a 29 mm bore, 12 ml through 38 mm, 200 * 16 / 2 = 1600 steps/mm
    a_poly, a_infl = math.pi / 4 * 29.0**2, math.pi / 4 * 38.0**2
    assert forward == steps == {"PF0": round(10000.0 / a_poly * 1600), "PF6": round(12000.0 / a_infl * 1600)}
    assert max(t for t, _, _ in events) < MCU_WRAP_S  # the clocks below are unambiguous
    jets = [pulses(events, pin) for pin in rig.puncture.jet_klipper_pins]
    assert [len(p) for p in jets] == [1] * 6
    starts = [p[0][0] for p in jets]  # +x -x +y -y +z -z: membranes 0..5 in order
    assert starts == sorted(starts)
    assert [p[0][1] for p in jets] == pytest.approx([0.150] * 6, abs=TICK_TOLERANCE_S)  # inside the jet macro
    for a, b in zip(starts, starts[1:]):  # pulse + 1.5 s settle, plus at most one idle restart per M400
        assert 0.150 + 1.5 - TICK_TOLERANCE_S <= b - a <= 0.150 + 1.5 + 2 * BUFFER_TIME_START_S + HOST_DELAY_S
    # UV: E = 8 exp(10 / 4) mJ/cm², I = 400 (10 / 45)² mW/cm² -> 4.93 s: two stages of 2.47 s, >= 3 s apart
    stage = round(8.0 * math.exp(10.0 / 4.0) / (400.0 * (10.0 / 45.0) ** 2) / 2, 2)
    uv = pulses(events, rig.uv.klipper_pin)
    assert [length for _, length in uv] == pytest.approx([stage, stage], abs=TICK_TOLERANCE_S)
    assert 3.0 - TICK_TOLERANCE_S <= uv[1][0] - (uv[0][0] + uv[0][1]) <= 3.0 + 2 * BUFFER_TIME_START_S + HOST_DELAY_S
    assert uv[0][0] - (starts[-1] + 0.150) >= 1.5 + 20.0 - TICK_TOLERANCE_S  # settle and relaxation first
    assert [v for t, p, v in events if p == rig.uv.klipper_pin][-1] == 0  # the UV ends off


STOPPED = ("M112", "Shutdown")
"""What Klippy's log says once the sender's emergency stop arrived."""
SHUTDOWN_LOGGED_S = 10.0
"""How long the shutdown may take to appear in Klippy's log after the sender returned (it raced ``stop()``: CI once
read the log before the M112 had been processed)."""


def test_klipper_refusal_over_the_pty_stops_the_run_before_the_line(klippy, tmp_path):  # noqa: F811
    rig = RigConfig.model_validate(FAST)
    gcode = _prepare(tmp_path, rig, extra_gcode="MANUAL_STEPPER STEPPER=polymer_syringe MOVE=100.5 SPEED=1\n")
    program = parse_program(gcode.read_text())
    live = LiveKlippy(klippy, tmp_path)
    try:
        result = _send(live, gcode)
        # the sender's M112 reaches Klippy after the refusal: its shutdown is logged a moment later
        deadline = time.monotonic() + SHUTDOWN_LOGGED_S
        while time.monotonic() < deadline and not any(w in live.log.read_text(errors="replace") for w in STOPPED):
            time.sleep(0.05)
    finally:
        decoded = live.stop()
    log = live.log.read_text(errors="replace")
    assert result.exit_code == 1
    assert "Move out of range" in result.output and f"at line {program.total}" in result.output
    journal = (tmp_path / "rig.gcode.journal").read_text().splitlines()
    assert journal[1:] == [f"ack {n}" for n in range(1, program.total)]  # the refused line is not journaled
    assert any(word in log for word in STOPPED), log  # the sender stopped the rig
    _, steps, _, _ = mcu_events(decoded)
    assert steps["PF0"] == round(10000.0 / (math.pi / 4 * 29.0**2) * 1600)  # the refused move never stepped

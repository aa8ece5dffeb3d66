"""More than one line in flight with ADVANCED_OK (firmware_cfg/window.py): exact under faults, within the firmware's
buffers, the journal holding only lines that ran; against the simulated rig and OctoPrint's VirtualPrinter."""

from __future__ import annotations

import pytest

from firmware_cfg import BrickProcessInput, RigConfig, Sender, SenderError, plan_program, program_gcode
from firmware_cfg.protocol import numbered, parse_program
from firmware_cfg.testing import SIM_BUFSIZE, SIM_RX_BUFFER_BYTES, Faults, RigServer, SimulatedRig
from firmware_cfg.window import RX_BUFFER_BYTES

SCALE = 0.0005  # the simulated rig runs 2000x faster than real time
FACES = ("+x#0", "-x#0", "+y#0", "-y#0", "+z#0", "-z#0")
REFERENCE = BrickProcessInput("reference brick", 60000.0, 80000.0, 8.0, 45.0, FACES)


def program(dialect: str):
    text = program_gcode(plan_program(RigConfig.model_validate({"firmware": {"dialect": dialect}}), [REFERENCE]))
    return text, parse_program(text)


def make_sender(url, journal, **kw):
    options = dict(journal=journal, timeout_s=0.15, long_timeout_s=0.3, time_scale=SCALE, keepalive_s=0.02,
                   reconnect_delay_s=0.02, max_retries=20)
    options.update(kw)
    return Sender(url, **options)


def check_exact(rig, parsed, report, journal):
    assert rig.executed == {n: 1 for n in range(1, parsed.total + 1)}  # every line once
    assert [e[1] for e in rig.log if e[0] == "exec"] == list(range(1, parsed.total + 1))  # in order
    assert tuple(rig.dispensed.values()) == parsed.dispensed[-1] == report.dispensed_steps
    assert journal.read_text().splitlines()[1:] == [f"ack {n}" for n in range(1, parsed.total + 1)]
    assert rig.counters["overflow"] == 0  # never more than the firmware's queue and receive buffer hold


@pytest.mark.parametrize("dialect", ["liquifab", "marlin"])
def test_advanced_ok_keeps_several_lines_in_flight_under_all_faults(dialect, tmp_path):
    """5 % corrupted bytes both ways, dropped lines and lost oks; ADVANCED_OK (``ok N P B``): the window stops at
    each fault, resolves it (M790, or M400 + M114 and a probe) and goes on."""
    text, parsed = program(dialect)
    rig = SimulatedRig(Faults(corrupt_rate=0.05, drop_rate=0.05, lose_ack_rate=0.05, seed=8), time_scale=SCALE,
                       keepalive_s=0.02, ok_format="advanced")
    with RigServer(rig, pty=True) as server:
        sender = make_sender(server.url, tmp_path / "run.journal")
        report = sender.send(text)
    assert report.protocol == ("liquifab" if dialect == "liquifab" else "marlin") and report.finished
    assert sender._buffer_free == SIM_BUFSIZE - 1  # B: the slots free while the acknowledged command holds one
    assert server.max_waiting > SIM_BUFSIZE  # the queue was full and lines waited in the receive buffer
    assert rig.counters["dropped"] and rig.counters["corrupt_in"] and rig.counters["corrupt_out"]
    assert rig.counters["lost_ack"] and report.resends
    check_exact(rig, parsed, report, tmp_path / "run.journal")


def test_the_simulator_loses_lines_that_overflow_its_buffers():
    """The model behind ``overflow == 0``: a host that ignores B loses lines behind a long command."""
    rig = SimulatedRig(time_scale=1.0)
    lines = [numbered(1, "G4 P300")] + [numbered(n, "M42 P40 S0") for n in range(2, 40)]
    with RigServer(rig) as server:
        import socket  # noqa: PLC0415 - a raw client, not the sender

        client = socket.create_connection(("127.0.0.1", server.port))
        client.sendall(b"".join(lines))  # all at once: far beyond 4 commands + 128 bytes
        client.settimeout(2.0)
        received = b""
        while b"ok N1" not in received:
            received += client.recv(4096)
        client.close()
    held = SIM_BUFSIZE + SIM_RX_BUFFER_BYTES // len(lines[1])
    assert rig.counters["overflow"] == len(lines) - held
    assert RX_BUFFER_BYTES == SIM_RX_BUFFER_BYTES  # the sender's bound is the simulated firmware's buffer


@pytest.mark.parametrize("dialect", ["liquifab", "marlin"])
def test_the_journal_holds_only_lines_that_ran_when_the_rig_hangs(dialect, tmp_path):
    """The rig hangs in the relaxation dwell with lines queued behind it: none of them is journaled (they never
    ran), and the sender gives up with M112 naming the dwell."""
    text, parsed = program(dialect)
    hang = parsed.commands.index("G4 S90.00" if dialect == "liquifab" else "G4 P90000") + 1  # 90 s relaxation
    assert not parsed.uv_on[hang - 1]
    rig = SimulatedRig(Faults(hang_at_line=hang), time_scale=SCALE, keepalive_s=0.02, ok_format="advanced")
    journal = tmp_path / "run.journal"
    with RigServer(rig) as server, pytest.raises(SenderError, match=f"M112 at line {hang}") as info:
        make_sender(server.url, journal, max_retries=2).send(text)
    assert info.value.line == hang and rig.halted
    assert max(rig.executed) == hang - 1
    assert journal.read_text().splitlines()[-1] == f"ack {hang - 1}"
    assert server.max_waiting > 1  # lines were queued behind the dwell when it hung


def test_virtual_printer_with_advanced_ok_runs_every_line_once(tmp_path):
    """OctoPrint's VirtualPrinter reporting ADVANCED_OK (``okFormatString``): its own resend and checksum errors
    at lines 100 / 115, every line once, in order, with fewer M400 round trips than one line in flight. Its
    ``rxBuffer`` holds every command (Marlin's queue holds BUFSIZE of them outside its 128-byte receive buffer),
    so it is given 256 bytes: four queued lines of up to 32 bytes plus Marlin's 128."""
    from firmware_cfg.peers import octoprint_python  # noqa: PLC0415
    from tests.test_firmware_octoprint import PROGRAM, TEXT, TWO_EXTRUDERS, Printer, program_order  # noqa: PLC0415

    settings = {**TWO_EXTRUDERS, "okFormatString": "ok N{lastN} P15 B{buffer}", "rxBuffer": 256,
                "simulated_errors": ["100:resend", "115:checksum_mismatch"]}
    printer = Printer(octoprint_python(), tmp_path, settings)
    journal = tmp_path / "run.journal"
    try:
        sender = Sender(printer.url, journal=journal, timeout_s=0.5, long_timeout_s=1.0, uv_watchdog_s=1.0)
        report = sender.send(TEXT)
    finally:
        log = printer.stop()
    assert report.finished and report.protocol == "marlin" and report.resends >= 2
    assert sender._buffer_free == 4  # VirtualPrinter's commandBuffer, free
    assert program_order(log["executed"]) == program_order(PROGRAM.commands)
    assert journal.read_text().splitlines()[1:] == [f"ack {n}" for n in range(1, PROGRAM.total + 1)]
    # one line in flight confirms every move, dwell, valve and UV line with its own M400; the window only where
    # no G4 / M400 of the program follows a move (and the UV lines, which go one at a time)
    effects = sum(1 for k in PROGRAM.kinds if k in ("move", "dwell", "jet", "uv-on", "uv-off", "switch"))
    assert log["executed"].count("M400") < effects

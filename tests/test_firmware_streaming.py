"""Streaming the reference brick's program through the simulated rig, under each fault kind."""

from __future__ import annotations

import pytest

from firmware_cfg import BrickProcessInput, RigConfig, Sender, SenderError, plan_program, program_gcode
from firmware_cfg.protocol import checksum, numbered, parse_program
from firmware_cfg.testing import Faults, RigServer, SimulatedRig

SCALE = 0.0005  # simulated rig runs 2000x faster than real time
REFERENCE = BrickProcessInput(
    "reference brick", 60000.0, 80000.0, 8.0, 45.0, ("+x#0", "-x#0", "+y#0", "-y#0", "+z#0", "-z#0")
)
PROGRAM = plan_program(RigConfig(), [REFERENCE])
TEXT = program_gcode(PROGRAM)
TOTAL = parse_program(TEXT).total
DISPENSE_LINES = [i + 1 for i, c in enumerate(parse_program(TEXT).commands) if c.startswith("G1 E")]
DWELL_LINES = [i + 1 for i, c in enumerate(parse_program(TEXT).commands) if c.startswith("G4 S90")]


def sender(url, journal, **kw):
    options = dict(timeout_s=0.15, long_timeout_s=0.15, time_scale=SCALE, keepalive_s=0.02,
                   reconnect_delay_s=0.02, reconnect_attempts=20, journal=journal, max_retries=20)
    options.update(kw)
    return Sender(url, **options)


def run(faults: Faults, tmp_path, pty: bool = False):
    rig = SimulatedRig(faults, time_scale=SCALE, keepalive_s=0.02)
    with RigServer(rig, pty=pty) as server:
        report = sender(server.url, tmp_path / "run.journal").send(TEXT)
    return rig, report


def check_exact(rig: SimulatedRig, report, tmp_path):
    expected = PROGRAM.dispensed_steps()
    # final volumes equal the program to the step
    assert rig.dispensed == expected
    assert report.dispensed_steps == (expected[0], expected[1])
    # every line ran exactly once, in order; none twice
    assert rig.executed == {n: 1 for n in range(1, TOTAL + 1)}
    executed_order = [entry[1] for entry in rig.log if entry[0] == "exec"]
    assert executed_order == list(range(1, TOTAL + 1))
    # the sender's report matches the simulator's log, and the journal holds each line once
    assert report.finished and report.acknowledged == tuple(executed_order[report.first_line - 1:])
    journal = (tmp_path / "run.journal").read_text().splitlines()
    assert journal[1:] == [f"ack {n}" for n in range(1, TOTAL + 1)]
    # the UV dose was delivered as planned (sum of the exposure dwells)
    assert rig.uv_exposure_s == pytest.approx(2 * 19.74, abs=1e-6)
    assert rig.punctures == [0, 1, 2, 3, 4, 5]


def test_checksum_is_xor_of_the_bytes_before_the_star():
    body = b"N3 T0"
    expected = 0
    for byte in body:
        expected ^= byte
    assert numbered(3, "T0") == body + f"*{expected}\n".encode()
    assert numbered(1, "M110 N0") == b"N1 M110 N0*" + str(checksum(b"N1 M110 N0")).encode() + b"\n"


def test_clean_run_over_tcp(tmp_path):
    rig, report = run(Faults(), tmp_path)
    check_exact(rig, report, tmp_path)
    assert report.resends == report.timeouts == report.reconnects == 0


def test_clean_run_over_a_pseudo_terminal(tmp_path):
    rig, report = run(Faults(), tmp_path, pty=True)
    check_exact(rig, report, tmp_path)


@pytest.mark.parametrize(
    "faults, counter",
    [
        (Faults(corrupt_rate=0.1, seed=1), "corrupt_in"),
        (Faults(drop_rate=0.1, seed=2), "dropped"),
        (Faults(lose_ack_rate=0.15, seed=3), "lost_ack"),
        (Faults(delay_s=0.03, delay_rate=0.2, seed=4), "delayed"),
        (Faults(disconnect_at_line=DISPENSE_LINES[0]), "disconnects"),
        (Faults(reset_at_line=DISPENSE_LINES[1]), "resets"),
        (Faults(reset_at_line=DWELL_LINES[0]), "resets"),
    ],
    ids=["corrupt", "drop", "lost-ack", "delay", "disconnect-mid-dispense", "reset-mid-dispense", "reset-mid-dwell"],
)
def test_each_fault_kind(faults, counter, tmp_path):
    rig, report = run(faults, tmp_path)
    assert rig.counters[counter] > 0, "the fault was not injected"
    check_exact(rig, report, tmp_path)
    if counter == "disconnects":
        assert report.reconnects == 1
    if counter == "resets" and faults.reset_at_line in DISPENSE_LINES:
        assert report.completed_by_m791 == 1


def test_all_faults_at_once_at_5_percent(tmp_path):
    faults = Faults(corrupt_rate=0.05, drop_rate=0.05, lose_ack_rate=0.05, delay_s=0.03, delay_rate=0.05,
                    disconnect_at_line=DISPENSE_LINES[0], reset_at_line=DISPENSE_LINES[1], seed=7)
    rig, report = run(faults, tmp_path)
    assert rig.counters["resets"] == rig.counters["disconnects"] == 1
    check_exact(rig, report, tmp_path)


def test_all_faults_over_a_pseudo_terminal(tmp_path):
    faults = Faults(corrupt_rate=0.05, drop_rate=0.05, lose_ack_rate=0.05, reset_at_line=DISPENSE_LINES[0], seed=11)
    rig, report = run(faults, tmp_path, pty=True)
    check_exact(rig, report, tmp_path)


def test_interrupted_run_resumes_from_the_journal_without_repeating(tmp_path):
    rig = SimulatedRig(Faults(disconnect_at_line=DISPENSE_LINES[1]), time_scale=SCALE, keepalive_s=0.02)
    journal = tmp_path / "run.journal"
    with RigServer(rig) as server:
        with pytest.raises(SenderError, match=rf"at line {DISPENSE_LINES[1]} .*--resume") as info:
            sender(server.url, journal, reconnect_attempts=0).send(TEXT)
        assert info.value.line == DISPENSE_LINES[1]
        with pytest.raises(SenderError, match="already exists"):
            sender(server.url, journal).send(TEXT)
        report = sender(server.url, journal).send(TEXT, resume=True)
    assert report.first_line == DISPENSE_LINES[1]
    assert report.acknowledged == tuple(range(DISPENSE_LINES[1], TOTAL + 1))
    check_exact(rig, report, tmp_path)


def test_journal_of_another_program_is_refused(tmp_path):
    journal = tmp_path / "run.journal"
    journal.write_text("# liquifab-journal v1 sha256=00 lines=3\nack 1\n")
    rig = SimulatedRig(time_scale=SCALE)
    with RigServer(rig) as server, pytest.raises(SenderError, match="different program"):
        sender(server.url, journal).send(TEXT, resume=True)
    assert rig.executed == {}


def test_unrecoverable_link_stops_the_rig_with_m112(tmp_path):
    rig = SimulatedRig(Faults(drop_rate=1.0), time_scale=SCALE)
    with RigServer(rig) as server, pytest.raises(SenderError, match=r"M112 at line 1") as info:
        sender(server.url, None, max_retries=2).send(TEXT)
    assert info.value.line == 1 and rig.halted and rig.executed == {}


@pytest.mark.parametrize("in_flight", [1, None], ids=["one-line", "window"])
def test_firmware_error_stops_the_rig_and_names_the_line(in_flight, tmp_path):
    text = "M83\nM771 T0 S0 L1.0\nT0\nG1 E0.5 F60\nG1 E5.0 F60 ; beyond the 1 mm soft limit\nG1 E0.1 F60\n"
    rig = SimulatedRig(time_scale=SCALE)
    journal = tmp_path / "run.journal"
    options = {"max_in_flight": in_flight} if in_flight else {}
    with RigServer(rig) as server, pytest.raises(SenderError, match=r"soft limit.*M112 at line 5") as info:
        sender(server.url, journal, **options).send(text)
    assert info.value.line == 5 and rig.halted
    assert journal.read_text().splitlines()[1:] == [f"ack {n}" for n in range(1, 5)]  # never the refused line
    if in_flight == 1:  # nothing behind the refused line was sent
        assert rig.position[0] == 50 and 6 not in rig.executed  # 0.5 mm at the default 100 steps/mm
    else:  # line 6 was already in the firmware's queue behind it (ADVANCED_OK window): it may have run, unjournaled
        assert rig.position[0] in (50, 60) and set(rig.executed) <= {1, 2, 3, 4, 6}

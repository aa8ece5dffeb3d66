"""The sender's safety and protocol behaviour against the simulated rig: the UV watchdog (real UV-on time measured
by the simulator), stock-Marlin replies (plain ok, no M790) under faults, rejections, the journal, O(1) progress."""

from __future__ import annotations

import math

import pytest

from firmware_cfg import BrickProcessInput, RigConfig, Sender, SenderError, plan_program, program_gcode
from firmware_cfg.protocol import parse_program
from firmware_cfg.sender import WATCHDOG_ATTEMPTS
from firmware_cfg.testing import Faults, RigServer, SimulatedRig

FACES = ("+x#0", "-x#0", "+y#0", "-y#0", "+z#0", "-z#0")
SCALE = 0.01  # the simulated rig runs 100x faster than real time: a 19.74 s exposure lasts 0.197 s
MARGIN_S = 0.1  # the watchdog margin (real seconds) used here
# The sender notices the deadline within one read poll (20 ms) and the rig switches at once; 50 ms also covers
# scheduling on a 2-core machine shared by two test workers (measured: 2 ms).
REACTION_S = 0.05
# Short waits and small volumes; the UV dose is the reference brick's (two stages of 19.74 s).
QUICK = {"process": {"relax_min_s": 1.0, "relax_factor": 0.0, "inject_settle_s": 0.2, "inflate_settle_s": 0.2},
         "puncture": {"settle_s": 0.2}, "uv": {"watchdog_margin_s": MARGIN_S}}
BRICK = BrickProcessInput("quick brick", 2000.0, 2500.0, 8.0, 45.0, FACES)
STAGE_S = round(8.0 * math.exp(10.0 / 4.0) / (50.0 * (10.0 / 45.0) ** 2) / 2, 2)  # Jacobs dose / irradiance / 2


def program(dialect: str):
    rig = RigConfig.model_validate({**QUICK, "firmware": {"dialect": dialect}})
    text = program_gcode(plan_program(rig, [BRICK]))
    return text, parse_program(text)


def exposure_lines(parsed) -> list[int]:
    return [i + 1 for i, (kind, uv) in enumerate(zip(parsed.kinds, parsed.uv_on)) if kind == "dwell" and uv]


def make_rig(dialect: str, faults: Faults) -> SimulatedRig:
    return SimulatedRig(faults, time_scale=SCALE, keepalive_s=0.02,
                        ok_format="advanced" if dialect == "liquifab" else "plain")


def make_sender(url, journal=None, **kw):
    options = dict(journal=journal, timeout_s=0.15, long_timeout_s=5.0, time_scale=SCALE, keepalive_s=0.02,
                   uv_watchdog_s=MARGIN_S, reconnect_delay_s=0.02, max_retries=20)
    options.update(kw)
    return Sender(url, **options)


def check_exact(rig: SimulatedRig, parsed, report, dwell_dose: bool = True):
    assert rig.executed == {n: 1 for n in range(1, parsed.total + 1)}
    assert tuple(rig.dispensed.values()) == parsed.dispensed[-1] == report.dispensed_steps
    # the dose: two stages, each with the UV on at least as planned (real time)
    assert len(rig.uv_intervals) == 2 and all(off - on >= STAGE_S * SCALE for on, off in rig.uv_intervals)
    if dwell_dose:  # and the exposure dwells ran with the UV on (in simulated seconds)
        assert rig.uv_exposure_s == pytest.approx(2 * STAGE_S, abs=1e-6)


@pytest.mark.parametrize("dialect", ["liquifab", "marlin"])
def test_watchdog_switches_the_uv_off_when_the_exposure_reply_is_lost(dialect, tmp_path):
    """One line in flight (plain ok, or ADVANCED_OK with max_in_flight=1): nothing follows the lost reply, the
    watchdog ends the exposure. With the window (next test) the UV-off line is already queued."""
    text, parsed = program(dialect)
    first, second = exposure_lines(parsed)
    rig = make_rig(dialect, Faults(lose_ack_lines=(first,)))
    with RigServer(rig) as server:
        report = make_sender(server.url, max_in_flight=1).send(text)
    assert report.finished and report.watchdog_trips == 1 and rig.counters["lost_ack"] == 1
    check_exact(rig, parsed, report)
    (on1, off1), (on2, off2) = rig.uv_intervals
    planned = STAGE_S * SCALE
    # without the watchdog the UV would stay on until the line timeout: planned + long_timeout_s (5 s here)
    assert planned <= off1 - on1 <= planned + MARGIN_S + REACTION_S
    assert planned <= off2 - on2 <= planned + REACTION_S  # the second stage: its ok arrived
    assert rig.uv_real_s == pytest.approx((off1 - on1) + (off2 - on2))


def test_a_lost_exposure_reply_is_covered_by_the_next_ok_in_the_window(tmp_path):
    """ADVANCED_OK window: the UV-off line is on the wire behind the exposure, so the rig switches the UV off on
    time although the exposure's ok is lost; the next ok (ok N<k> = lines up to k ran) acknowledges both."""
    text, parsed = program("liquifab")
    first, _ = exposure_lines(parsed)
    rig = make_rig("liquifab", Faults(lose_ack_lines=(first,)))
    with RigServer(rig) as server:
        report = make_sender(server.url, tmp_path / "run.journal").send(text)
    assert report.finished and rig.counters["lost_ack"] == 1 and report.watchdog_trips == 0
    check_exact(rig, parsed, report)
    for on, off in rig.uv_intervals:
        assert STAGE_S * SCALE <= off - on <= STAGE_S * SCALE + REACTION_S
    assert (tmp_path / "run.journal").read_text().splitlines()[1:] == [f"ack {n}" for n in range(1, parsed.total + 1)]


@pytest.mark.parametrize("dialect", ["liquifab", "marlin"])
def test_watchdog_stops_a_rig_that_hangs_with_the_uv_on(dialect, tmp_path):
    text, parsed = program(dialect)
    first, _ = exposure_lines(parsed)
    rig = make_rig(dialect, Faults(hang_at_line=first))
    journal = tmp_path / "run.journal"
    with RigServer(rig) as server, pytest.raises(SenderError, match="watchdog.*UV switched off.*M112") as info:
        make_sender(server.url, journal).send(text)
    assert info.value.line == first and rig.halted and rig.v.uv == 0
    assert rig.counters["hangs"] == 1
    ((on, off),) = rig.uv_intervals
    # planned, the margin, the answer attempts (timeout_s = 0.15 s each, each may be late by the reaction time),
    # then M112 through the emergency parser
    limit = STAGE_S * SCALE + MARGIN_S + WATCHDOG_ATTEMPTS * (0.15 + REACTION_S) + REACTION_S
    assert STAGE_S * SCALE / 2 <= off - on <= limit
    assert 1 + max(rig.executed) == first  # the pumps and everything after stopped
    assert journal.read_text().splitlines()[-1] == f"ack {first - 1}"


@pytest.mark.parametrize("pty", [False, True], ids=["tcp", "pty"])
def test_stock_marlin_replies_plain_ok_under_all_faults(pty, tmp_path):
    """Plain ok (no line number), no M790: lost, dropped and corrupted lines are found by resync and probe."""
    text, parsed = program("marlin")
    faults = Faults(corrupt_rate=0.05, drop_rate=0.05, lose_ack_rate=0.05, seed=8)
    rig = make_rig("marlin", faults)
    with RigServer(rig, pty=pty) as server:
        report = make_sender(server.url, tmp_path / "run.journal", long_timeout_s=0.15).send(text)
    assert report.protocol == "marlin" and report.finished
    assert rig.counters["dropped"] and rig.counters["corrupt_in"] and rig.counters["corrupt_out"]
    # a watchdog trip ends an exposure whose reply was lost after planned + margin; the dwell line then runs dark
    check_exact(rig, parsed, report, dwell_dose=False)
    assert (tmp_path / "run.journal").read_text().splitlines()[1:] == [f"ack {n}" for n in range(1, parsed.total + 1)]
    assert not any(entry[0] == "exec" and "M790" in entry[2] for entry in rig.log)


@pytest.mark.parametrize("dialect", ["liquifab", "marlin"])
def test_an_unknown_command_is_an_error_not_a_success(dialect, tmp_path):
    text = "; liquifab:dialect " + dialect + "\nM83\nM9999 P1\nG4 P10\n"
    rig = make_rig(dialect, Faults())
    journal = tmp_path / "run.journal"
    with RigServer(rig) as server, pytest.raises(SenderError, match=r"Unknown command.*M112 at line 2") as info:
        make_sender(server.url, journal).send(text)
    assert info.value.line == 2 and 3 not in rig.executed
    assert journal.read_text().splitlines()[1:] == ["ack 1"]


def test_no_journal_is_left_when_nothing_was_acknowledged(tmp_path):
    text, _ = program("liquifab")
    journal = tmp_path / "run.journal"
    rig = SimulatedRig(Faults(drop_rate=1.0), time_scale=SCALE)
    with RigServer(rig) as server, pytest.raises(SenderError, match="M112 at line 1"):
        make_sender(server.url, journal, max_retries=1).send(text)
    assert not journal.exists()
    journal.write_text(f"# liquifab-journal v1 sha256={'0' * 64} lines=3\n")  # a header-only leftover
    rig = SimulatedRig(time_scale=SCALE)
    with RigServer(rig) as server:
        report = make_sender(server.url, journal).send(text)  # no --resume needed: nothing was acknowledged
    assert report.finished and journal.read_text().count("ack ") == report.lines_total


def _bulk(lines: int) -> str:
    body = ["; liquifab:dialect liquifab", "; liquifab:pump T0 label=polymer steps_per_mm=1600.0000 area_mm2=660.5199",
            "M92 T0 E1600.0000", "M83", "T0"]
    while len(body) < lines + 2:
        body.append("G1 E0.00125 F6000.00")  # two motor steps, instant at this feed
    return "\n".join(body) + "\n"


def test_progress_reports_every_line_and_the_dispensed_volume():
    """Progress counts the lines and the volume dispensed so far (by hand: 2 mm of plunger per move at 1600
    steps/mm ... 660.5199 mm³ per mm), for a short and a long program. Time per line (linear in the program,
    the old sender re-scanned the program per ack) is a benchmark: ``python -m bench firmware``, last rows."""
    for lines in (500, 2000):
        text = _bulk(lines)
        seen = []
        rig = SimulatedRig(time_scale=0.0)
        with RigServer(rig) as server:
            make_sender(server.url, time_scale=0.0, progress=lambda n, total, mm3, seen=seen: seen.append((n, mm3))).send(text)
        moves = sum(1 for n, _ in seen if n > 3)
        assert seen[-1][1][0] == pytest.approx(moves * 2 / 1600.0 * 660.5199)  # dispensed so far, by hand
        assert [n for n, _ in seen] == sorted(n for n, _ in seen) and seen[-1][0] >= lines

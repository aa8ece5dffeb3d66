"""liquifab rig send / simulate (the typer app in liquifab/rig_cli.py)."""

from __future__ import annotations

import json
import subprocess
import sys

from typer.testing import CliRunner

from firmware_cfg import BrickProcessInput, RigConfig, write_outputs
from firmware_cfg.testing import RigServer, SimulatedRig
from liquifab.rig_cli import app

SCALE = 0.0005
REFERENCE = BrickProcessInput(
    "reference brick", 60000.0, 80000.0, 8.0, 45.0, ("+x#0", "-x#0", "+y#0", "-y#0", "+z#0", "-z#0")
)
FAST = ["--timeout-s", "0.2", "--long-timeout-s", "0.2", "--time-scale", str(SCALE), "--keepalive-s", "0.02"]


def test_send_streams_the_program_and_reports_volumes(tmp_path):
    write_outputs(tmp_path, RigConfig(), [REFERENCE])
    rig = SimulatedRig(time_scale=SCALE, keepalive_s=0.02)
    with RigServer(rig) as server:
        result = CliRunner().invoke(app, ["send", server.url, str(tmp_path / "rig.gcode"), *FAST])
    assert result.exit_code == 0, result.output
    assert "polymer 60.0000 ml (145340 steps)" in result.output
    assert rig.dispensed[0] == 145340
    assert (tmp_path / "rig.gcode.journal").read_text().count("ack ") == len(rig.executed)


def test_send_to_a_port_that_does_not_open(tmp_path):
    write_outputs(tmp_path, RigConfig(), [REFERENCE])
    result = CliRunner().invoke(app, ["send", "/dev/does-not-exist-liquifab", str(tmp_path / "rig.gcode"), *FAST])
    assert result.exit_code == 1
    assert "cannot open /dev/does-not-exist-liquifab" in result.output
    assert "Traceback" not in result.output


def test_send_to_loop_url_finds_no_rig(tmp_path):
    write_outputs(tmp_path, RigConfig(), [REFERENCE])
    result = CliRunner().invoke(
        app, ["send", "loop://", str(tmp_path / "rig.gcode"), "--retries", "1", *FAST]
    )
    assert result.exit_code == 1
    assert "did not answer M790" in result.output and "M112 at line 1" in result.output


def test_simulate_cli_serves_tcp_and_logs(tmp_path):
    write_outputs(tmp_path, RigConfig(), [REFERENCE])
    log = tmp_path / "sim.json"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from liquifab.rig_cli import app; app()", "simulate", "--tcp", "0",
         "--time-scale", str(SCALE), "--keepalive-s", "0.02", "--lose-ack-rate", "0.1", "--seed", "5",
         "--log", str(log), "--duration-s", "30"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("socket://127.0.0.1:")
        result = CliRunner().invoke(app, ["send", url, str(tmp_path / "rig.gcode"), *FAST])
        assert result.exit_code == 0, result.output
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    summary = json.loads(log.read_text())
    assert summary["dispensed_steps"][0] == 145340
    assert [n for n, _ in summary["executed"]] == list(range(1, len(summary["executed"]) + 1))
    assert summary["counters"]["lost_ack"] > 0


def test_simulate_needs_one_transport():
    result = CliRunner().invoke(app, ["simulate"])
    assert result.exit_code == 1 and "--pty or --tcp" in result.output


def test_send_a_marlin_program_asks_the_operator_at_each_pause(tmp_path):
    rig_cfg = RigConfig.model_validate({"firmware": {"dialect": "marlin"}})
    write_outputs(tmp_path, rig_cfg, [REFERENCE])
    text = (tmp_path / "rig.gcode").read_text()
    assert text.count("@pause") == 1 and "M0 " not in text
    rig = SimulatedRig(time_scale=SCALE, keepalive_s=0.02, ok_format="plain")
    with RigServer(rig) as server:
        result = CliRunner().invoke(app, ["send", server.url, str(tmp_path / "rig.gcode"), *FAST], input="\n")
    assert result.exit_code == 0, result.output
    assert "operator step: Remove the illumination-port plug and insert the UV source" in result.output
    assert "operator steps 1 (marlin protocol)" in result.output
    assert rig.dispensed[0] == 145340 and not any("M790" in entry[2] for entry in rig.log if entry[0] == "exec")


def test_a_closed_stdin_at_an_operator_step_stops_there_and_resume_continues(tmp_path):
    """No one to press Enter (stdin at EOF, as under CI or nohup): the run stops at the @pause with a clear error,
    the rig idle after the M400 before it; --resume --yes goes on from there, every line once."""
    write_outputs(tmp_path, RigConfig.model_validate({"firmware": {"dialect": "marlin"}}), [REFERENCE])
    gcode = tmp_path / "rig.gcode"
    commands = [line.split(";")[0].strip() for line in gcode.read_text().splitlines() if line.split(";")[0].strip()]
    before_pause = commands.index(next(c for c in commands if c.startswith("@pause")))  # program lines before it
    rig = SimulatedRig(time_scale=SCALE, keepalive_s=0.02, ok_format="plain")
    with RigServer(rig) as server:
        stopped = CliRunner().invoke(app, ["send", server.url, str(gcode), *FAST], input="")
        executed_at_stop = dict(rig.executed)
        resumed = CliRunner().invoke(app, ["send", server.url, str(gcode), "--resume", "--yes", *FAST])
    assert stopped.exit_code == 1
    assert "operator step not confirmed (stdin closed): Remove the illumination-port plug" in stopped.output
    assert f"the journal ends at line {before_pause}: continue with --resume" in stopped.output
    assert executed_at_stop == {n: 1 for n in range(1, before_pause + 1)}  # nothing after the pause was sent
    assert resumed.exit_code == 0, resumed.output
    assert "operator step (confirmed by --yes)" in resumed.output
    assert rig.executed == {n: 1 for n in range(1, len(commands))}  # the @pause takes no line number
    assert rig.dispensed[0] == 145340

"""``liquifab rig send`` and ``liquifab rig simulate``: stream a rig program, or pretend to be the rig."""

from __future__ import annotations

import json
import signal
import threading
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

app = typer.Typer(
    help="Stream a rig program to the LiquiFab rig (numbered lines, checksums, resend, journal) or run a "
    "simulated rig with fault injection.",
    no_args_is_help=True,
)
console = Console()
err_console = Console(stderr=True)


def _fail(message: str) -> None:
    err_console.print(f"[red]error:[/red] {message}", highlight=False, soft_wrap=True)
    raise typer.Exit(1)


@app.command()
def send(
    port: Annotated[str, typer.Argument(help="Serial device or pyserial URL: /dev/ttyACM0, socket://HOST:PORT, loop://")],
    gcode: Annotated[Path, typer.Argument(help="The rig program (rig.gcode)")],
    journal: Annotated[
        Path | None, typer.Option(help="Journal of acknowledged lines (default: <gcode>.journal)")
    ] = None,
    resume: Annotated[bool, typer.Option(help="Continue after the journal's last acknowledged line")] = False,
    baud: Annotated[int, typer.Option(min=1200, max=4_000_000, help="Baud rate in bit/s")] = 115200,
    timeout_s: Annotated[float, typer.Option(min=0.01, help="Acknowledgement timeout in s (short commands)")] = 2.0,
    long_timeout_s: Annotated[
        float, typer.Option(min=0.0, help="Extra timeout in s on top of a long command's duration")
    ] = 30.0,
    retries: Annotated[int, typer.Option(min=1, help="Retries of one line before M112")] = 12,
    reconnect_attempts: Annotated[int, typer.Option(min=0, help="Reopen attempts after a disconnect")] = 20,
    reconnect_delay_s: Annotated[float, typer.Option(min=0.0, help="Seconds between reopen attempts")] = 0.5,
    time_scale: Annotated[
        float, typer.Option(min=0.0, help="Real seconds per program second (use the simulator's --time-scale)")
    ] = 1.0,
    keepalive_s: Annotated[float, typer.Option(min=0.0, help="The rig's busy: interval in s")] = 2.0,
    uv_watchdog_s: Annotated[
        float | None, typer.Option(min=0.001, max=600.0, help="UV watchdog: s beyond a UV line's planned time "
                                   "without a reply before the UV is switched off (then M112 if the rig stays "
                                   "silent); default: the program's rig.uv.watchdog_margin_s")
    ] = None,
    confirm: Annotated[
        bool | None, typer.Option("--confirm/--no-confirm", help="marlin / klipper programs: M400 after each move, "
                                  "dwell, valve, jet and UV line, journaled after its ok; default: the program's "
                                  "rig.firmware.confirm_execution")
    ] = None,
    yes: Annotated[
        bool, typer.Option("--yes", help="Confirm operator steps (@pause) without asking (unattended runs)")
    ] = False,
    max_in_flight: Annotated[
        int | None, typer.Option(min=1, max=1000, help="Most lines in flight when the firmware reports "
                                 "ADVANCED_OK's B (1: one line at a time); default firmware_cfg.window.MAX_IN_FLIGHT")
    ] = None,
    rx_buffer_bytes: Annotated[
        int | None, typer.Option(min=16, max=1_000_000, help="The firmware's serial receive buffer in bytes "
                                 "(Marlin's RX_BUFFER_SIZE): lines beyond its free queue slots must fit in it; "
                                 "default firmware_cfg.window.RX_BUFFER_BYTES (128)")
    ] = None,
) -> None:
    """Stream GCODE to the rig at PORT, showing progress and the volume dispensed so far.

    The protocol follows the program's dialect (``; liquifab:dialect``): the LiquiFab firmware (ok N, M790
    recovery) or stock firmware (Marlin, Klipper: plain ok or ADVANCED_OK, resend, M400 confirmation).
    Operator steps (``@pause`` lines of the marlin and klipper dialects) wait for Enter on stdin; a closed stdin
    stops the run there (the rig idle, the journal kept: continue with --resume), --yes confirms them unattended.
    """
    if not gcode.is_file():
        _fail(f"{gcode}: no such G-code file")
    options = dict(baud=baud, journal=journal or gcode.with_name(gcode.name + ".journal"), timeout_s=timeout_s,
                   long_timeout_s=long_timeout_s, max_retries=retries, reconnect_attempts=reconnect_attempts,
                   reconnect_delay_s=reconnect_delay_s, time_scale=time_scale, keepalive_s=keepalive_s,
                   uv_watchdog_s=uv_watchdog_s, confirm_execution=confirm)
    from firmware_cfg.window import MAX_IN_FLIGHT, RX_BUFFER_BYTES

    options.update(max_in_flight=max_in_flight or MAX_IN_FLIGHT, rx_buffer_bytes=rx_buffer_bytes or RX_BUFFER_BYTES)
    text = gcode.read_text(encoding="utf-8", errors="replace")
    report = _stream(port, gcode, text, options, resume=resume, yes=yes)
    console.print(_summary(report), highlight=False)


class _OperatorStopped(Exception):
    """stdin closed at an operator step: the run stops there (the rig is idle, the journal kept)."""


def _operator(progress: Progress, yes: bool):
    """The ``@pause`` handler: confirm with --yes, else ask on stdin (Enter); EOF stops the run."""

    def operator(text: str) -> None:
        if yes:
            progress.console.print(f"operator step (confirmed by --yes): {text}", highlight=False)
            return
        progress.stop()
        try:
            typer.prompt(f"operator step: {text}. Press Enter when done", default="", show_default=False)
        except (typer.Abort, EOFError):
            raise _OperatorStopped(text) from None
        progress.start()

    return operator


def _stream(port: str, gcode: Path, text: str, options: dict, *, resume: bool, yes: bool):
    """Run the sender with a progress bar; any failure becomes a one-line error and exit code 1."""
    from firmware_cfg import Sender, SenderError

    columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[volumes]}"), TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        task = progress.add_task("streaming", total=None, volumes="")

        def update(n: int, total: int, mm3: tuple[float, float]) -> None:
            progress.update(task, completed=n, total=total,
                            volumes=f"polymer {mm3[0] / 1000.0:8.3f} ml  inflation {mm3[1] / 1000.0:8.3f} ml")

        sender = Sender(port, progress=update, operator=_operator(progress, yes), **options)
        try:
            return sender.send(text, resume=resume)
        except SenderError as error:
            progress.stop()
            _fail(str(error))
        except _OperatorStopped as stopped:
            progress.stop()
            _fail(f"operator step not confirmed (stdin closed): {stopped}. The rig is idle after the M400 before "
                  f"it; the journal ends at line {sender.journal.last}: continue with --resume (in a terminal, or "
                  "with --yes to confirm operator steps unattended)")
        except ValueError as error:  # a malformed program
            progress.stop()
            _fail(f"{gcode}: {error}")
    raise AssertionError  # unreachable: _fail exits


def _summary(report) -> str:
    return (
        f"sent {len(report.acknowledged)} of {report.lines_total} lines (from line {report.first_line}) in "
        f"{report.duration_s:.1f} s: polymer {report.dispensed_mm3[0] / 1000.0:.4f} ml "
        f"({report.dispensed_steps[0]} steps), inflation {report.dispensed_mm3[1] / 1000.0:.4f} ml "
        f"({report.dispensed_steps[1]} steps); resends {report.resends}, timeouts {report.timeouts}, "
        f"reconnects {report.reconnects}, completed after reset {report.completed_by_m791}, "
        f"watchdog {report.watchdog_trips}, operator steps {report.operator_steps} ({report.protocol} protocol)"
    )


@app.command()
def simulate(
    pty: Annotated[bool, typer.Option("--pty", help="Serve on a pseudo-terminal (prints its path)")] = False,
    tcp: Annotated[
        int | None, typer.Option("--tcp", min=0, max=65535, help="Serve on TCP 127.0.0.1:PORT (0 = any free port)")
    ] = None,
    time_scale: Annotated[float, typer.Option(min=0.0, help="Real seconds per simulated second")] = 1.0,
    keepalive_s: Annotated[float, typer.Option(min=0.001, help="busy: interval in real seconds")] = 2.0,
    corrupt_rate: Annotated[float, typer.Option(min=0.0, max=1.0, help="Per line: one byte replaced by noise")] = 0.0,
    drop_rate: Annotated[float, typer.Option(min=0.0, max=1.0, help="Per incoming line: lost")] = 0.0,
    lose_ack_rate: Annotated[float, typer.Option(min=0.0, max=1.0, help="Per executed line: ok not sent")] = 0.0,
    delay_s: Annotated[float, typer.Option(min=0.0, help="Delay of a delayed reply in s")] = 0.0,
    delay_rate: Annotated[
        float | None, typer.Option(min=0.0, max=1.0, help="Per reply: probability of the delay (default 0.1)")
    ] = None,
    disconnect_at_line: Annotated[int | None, typer.Option(min=1, help="Disconnect while line N runs")] = None,
    reset_at_line: Annotated[int | None, typer.Option(min=1, help="Reset the firmware while line N runs")] = None,
    hang_at_line: Annotated[
        int | None, typer.Option(min=1, help="The firmware hangs half-way through line N (only M112 is heard)")
    ] = None,
    baud: Annotated[
        int | None, typer.Option(min=1200, max=4_000_000, help="Pace every byte like a UART at this baud rate (8N1)")
    ] = None,
    plain_ok: Annotated[
        bool, typer.Option("--plain-ok", help="Answer a bare ok and forget the line counter on a reset (stock Marlin)")
    ] = False,
    seed: Annotated[int, typer.Option(help="Seed of the fault generator")] = 0,
    log: Annotated[Path | None, typer.Option(help="Write the executed-line log and counters (JSON) on exit")] = None,
    duration_s: Annotated[
        float | None, typer.Option(min=0.0, help="Stop after this many seconds (default: until Ctrl-C)")
    ] = None,
) -> None:
    """Run a simulated rig speaking the Marlin host protocol, with optional fault injection."""
    from firmware_cfg.testing import Faults, RigServer, SimulatedRig

    if pty == (tcp is not None):
        _fail("choose exactly one of --pty or --tcp PORT")
    try:
        faults = Faults(
            corrupt_rate=corrupt_rate,
            drop_rate=drop_rate,
            lose_ack_rate=lose_ack_rate,
            delay_s=delay_s,
            delay_rate=(0.1 if delay_s > 0 else 0.0) if delay_rate is None else delay_rate,
            disconnect_at_line=disconnect_at_line,
            reset_at_line=reset_at_line,
            hang_at_line=hang_at_line,
            seed=seed,
        )
    except ValueError as error:
        _fail(str(error))
    rig = SimulatedRig(faults, time_scale=time_scale, keepalive_s=keepalive_s,
                       ok_format="plain" if plain_ok else "advanced")
    try:
        server = RigServer(rig, pty=pty, tcp_port=tcp or 0, baud=baud)
    except OSError as error:
        _fail(f"cannot listen on 127.0.0.1:{tcp}: {error.strerror or error}")
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    server.start()
    print(server.url, flush=True)
    err_console.print(f"simulated rig listening on {server.url} (Ctrl-C to stop)", highlight=False)
    try:
        stop.wait(duration_s)
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
        signal.signal(signal.SIGTERM, previous)
    _write_summary(server, rig, log)


def _write_summary(server, rig, log: Path | None) -> None:
    """The simulator's log (executed lines, dispensed steps, counters, bytes, UV times) as JSON, and a summary."""
    summary = {
        "url": server.url,
        "executed": [[entry[1], entry[2]] for entry in rig.log if entry[0] == "exec"],
        "dispensed_steps": [rig.dispensed[0], rig.dispensed[1]],
        "counters": rig.counters,
        "halted": rig.halted,
        "uv_real_s": rig.uv_real_s,
        "bytes": [server.bytes_in, server.bytes_out],
        "uv_exposure_s": rig.uv_exposure_s,
        "max_waiting": server.max_waiting,
    }
    if log is not None:
        from firmware_cfg.report import write_atomic

        write_atomic(log, (json.dumps(summary, indent=1) + "\n").encode("utf-8"))
    err_console.print(
        f"executed {len(summary['executed'])} lines; dispensed steps T0 {rig.dispensed[0]}, T1 {rig.dispensed[1]}; "
        f"faults {json.dumps({k: v for k, v in rig.counters.items() if v and k != 'received'})}",
        highlight=False,
    )

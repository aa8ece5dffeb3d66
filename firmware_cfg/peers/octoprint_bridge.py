"""OctoPrint's VirtualPrinter (a Marlin emulation) on a pseudo-terminal, for testing a sender against firmware
this project did not write.

Run with the Python of a venv that has OctoPrint installed (see ``firmware_cfg.peers``)::

    python octoprint_bridge.py --settings '{"numExtruders": 2}' --log run.json [--reset-at-line N]

It prints the pty path (``/dev/pts/N``) on the first stdout line, then serves until SIGTERM / stdin closes, and
writes ``--log`` (JSON): every command the printer reached its command handler with (after the line-number and
checksum checks, so a rejected or lost line is not in it), the settings used and the counters. The settings are
OctoPrint's own defaults for the plugin (``VirtualPrinterPlugin.get_settings_defaults``) updated with
``--settings``. ``--reset-at-line N`` makes the printer reset (its own ``_reset``: counters and queues cleared,
the ``start`` banner sent) when the numbered line N arrives, dropping that line. Standard library and OctoPrint
only: this file runs in OctoPrint's venv, not in the project's.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import signal
import sys
import tempfile
import threading
import tty


class _Settings:
    """The part of OctoPrint's plugin settings API the VirtualPrinter uses."""

    def __init__(self, values: dict, folder: str) -> None:
        self.values = values
        self.folder = folder

    def global_get_basefolder(self, name, **_kw):
        path = os.path.join(self.folder, name)
        os.makedirs(path, exist_ok=True)
        return path

    def get(self, path, merged=False, **_kw):  # noqa: ARG002 - OctoPrint's signature
        node = self.values
        for key in path:
            node = node[key]
        return copy.deepcopy(node)

    def get_int(self, path, **_kw):
        value = self.get(path)
        return None if value is None else int(value)

    def get_float(self, path, **_kw):
        value = self.get(path)
        return None if value is None else float(value)

    def get_boolean(self, path, **_kw):
        return bool(self.get(path))


class _NoHooks:
    def get_hooks(self, _name):
        return {}


class _Profiles:
    def get_current_or_default(self):
        return {"volume": {"width": 200, "depth": 200, "height": 200, "origin": "lowerleft",
                           "formFactor": "rectangular"}, "extruder": {"count": 2}}


def _deep_update(base: dict, override: dict) -> dict:
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _deep_update(base[key], value)
        else:
            base[key] = value
    return base


READ_CHUNK_BYTES = 4096
"""Bytes read from the pty master at a time: far more than a burst of G-code lines, so one read drains it."""


def _parse_args() -> argparse.Namespace:
    """``--settings`` (JSON over the plugin defaults), ``--log`` (required) and ``--reset-at-line N``."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--settings", default="{}")
    parser.add_argument("--log", required=True)
    parser.add_argument("--reset-at-line", type=int, default=None)
    return parser.parse_args()


def _recording_printer(virtual, executed: list[str], counters: dict[str, int], reset_at_line: int | None) -> type:
    """A VirtualPrinter subclass that appends to ``executed`` and resets once when line ``reset_at_line`` arrives."""
    reset_prefix = f"N{reset_at_line} ".encode() if reset_at_line else None

    class Recorded(virtual.VirtualPrinter):
        """Records each command that reaches the command handlers (letter handlers run first for every G/M/T)."""

        def _gcode_G(self, code, data):
            executed.append(data.strip())
            return False

        def _gcode_M(self, code, data):
            executed.append(data.strip())
            return False

        def _gcode_T(self, code, data):
            executed.append(data.strip())
            return super()._gcode_T(code, data)

        def write(self, data):
            nonlocal reset_prefix
            counters["received_lines"] += data.count(b"\n")
            if reset_prefix is not None and data.startswith(reset_prefix):
                reset_prefix = None
                counters["resets"] += 1
                self._reset()  # the firmware restarts while this line arrives: the line is lost
                return len(data)
            return super().write(data)

    return Recorded


def _start_pumps(printer, master: int, stop: threading.Event) -> None:
    """Daemon threads copying pty input to the printer (one line per write) and its replies back to the pty."""

    def pump_in() -> None:
        pending = b""
        while not stop.is_set():
            try:
                pending += os.read(master, READ_CHUNK_BYTES)
            except OSError:
                return
            # one line per write(), as OctoPrint writes: the printer handles one line per chunk it receives
            while b"\n" in pending and not stop.is_set():
                line, pending = pending.split(b"\n", 1)
                chunk = line + b"\n"
                while chunk and not stop.is_set():  # the receive buffer takes what fits (64 bytes by default)
                    try:
                        written = printer.write(chunk)
                    except Exception:  # noqa: BLE001 - a write timeout on a full buffer loses the bytes
                        break
                    chunk = chunk[written:]

    def pump_out() -> None:
        while not stop.is_set():
            line = printer.readline()
            if line:
                os.write(master, line.rstrip(b"\r\n") + b"\n")

    threading.Thread(target=pump_in, daemon=True).start()
    threading.Thread(target=pump_out, daemon=True).start()


def _wait_for_close() -> None:
    """Block until the caller closes our stdin or sends SIGTERM."""

    def finish(*_args) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, finish)
    try:
        while sys.stdin.readline() != "":  # until the caller closes our stdin (or SIGTERM)
            pass
    except (KeyboardInterrupt, SystemExit):
        pass


def main() -> int:
    """Serve the VirtualPrinter on a pty (its path on stdout) until stdin closes, then write ``--log``."""
    args = _parse_args()

    from octoprint.plugins import virtual_printer
    from octoprint.plugins.virtual_printer import virtual

    virtual.plugin_manager = lambda: _NoHooks()  # no plugin system running: no hooks
    defaults = virtual_printer.VirtualPrinterPlugin().get_settings_defaults()
    settings = _deep_update(defaults, json.loads(args.settings))
    executed: list[str] = []
    counters = {"received_lines": 0, "resets": 0}
    recorded = _recording_printer(virtual, executed, counters, args.reset_at_line)

    data_folder = tempfile.mkdtemp(prefix="virtual-printer-")
    printer = recorded(_Settings(settings, data_folder), _Profiles(), data_folder)
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    stop = threading.Event()
    _start_pumps(printer, master, stop)
    print(os.ttyname(slave), flush=True)
    _wait_for_close()
    stop.set()
    with open(args.log, "w", encoding="utf-8") as handle:
        json.dump({"executed": executed, "settings": settings, "counters": counters}, handle, indent=1)
    printer.close()
    os._exit(0)  # the printer's reader threads are not daemons


if __name__ == "__main__":
    raise SystemExit(main())

"""A task for the Ctrl-C tests of :mod:`liquifab.compute`: says that it runs (on the worker's stdout, which the worker
shares with the command's), then sleeps. Importable by a spawned worker (no test imports)."""

import time

RUNNING = "task running"


def announce_and_sleep(seconds: float) -> None:
    print(RUNNING, flush=True)
    time.sleep(seconds)

"""Run every benchmark module (``bench/bench_*.py``); each prints its own rich table.

Usage: ``python -m bench`` (all) or ``python -m bench solver fixator`` (modules whose name contains a word).
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time

from rich.console import Console


def main(argv: list[str]) -> int:
    console = Console()
    import bench

    names = sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if m.name.startswith("bench_"))
    if argv:
        names = [n for n in names if any(word in n for word in argv)]
    failures = 0
    for name in names:
        console.rule(f"[bold]{name}")
        start = time.perf_counter()
        try:
            importlib.import_module(f"bench.{name}").main(console)
        except Exception as error:  # a failing benchmark must not hide the others
            failures += 1
            console.print(f"[red]{name} failed: {error!r}")
        console.print(f"[dim]{name}: {time.perf_counter() - start:.1f} s")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

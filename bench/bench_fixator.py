"""Time to generate the reference fixator (80 mm cube, six rings r_in = 20, r_out = 25): model, checks, export."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

TARGET_S = 15.0


def main(console: Console) -> None:
    root = Path(__file__).resolve().parent.parent
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    from bricks import BrickSpec, Ring
    from fixators.testing import standin_liquid

    spec = BrickSpec(size=80.0, volume=60000.0,
                     rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    liquid = standin_liquid(spec)
    t0 = time.perf_counter()
    import build123d  # noqa: F401  (the CAD kernel's import time is reported separately)

    import fixators

    t_import = time.perf_counter() - t0
    start = time.perf_counter()
    fixator = fixators.build_fixator(spec, liquid)
    t_build = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        files = fixators.write_outputs(Path(tmp), fixator)
        t_export = time.perf_counter() - start
        from fixators.drawings import write_drawings

        start = time.perf_counter()
        write_drawings(Path(tmp) / "again", fixator)
        t_drawings = time.perf_counter() - start
    total = t_build + t_export
    table = Table(title="reference fixator (stand-in liquid body)")
    table.add_column("phase")
    table.add_column("seconds", justify="right")
    table.add_column("ratio to 15 s target", justify="right")
    rows = [("import build123d (once per process)", t_import), ("model (parts, tessellation)", fixator.timings["model_s"]),
            ("checks (walls, clearance, UV, interference)", fixator.timings["checks_s"]),
            ("liquid reference solid", fixator.timings["reference_s"]),
            ("export (STEP, STL, 3MF, BOM, JSON, instructions, drawings)", t_export),
            ("  of which drawings (DXF, SVG, PDF; timed again alone)", t_drawings)]
    for name, seconds in rows:
        table.add_row(name, f"{seconds:.2f}", "")
    table.add_row("[bold]total (model + checks + export)", f"[bold]{total:.2f}", f"[bold]{total / TARGET_S:.2f}")
    console.print(table)
    console.print(f"{len(fixator.printed_parts)} printed parts, {len(files)} files, problems: {len(fixator.checks.problems)}")
    from fixators import PrinterConfig
    from fixators.slicer import slice_fixator, slicer_path

    if slicer_path() is not None:  # optional ([fixator] slice_parts): not in the 15 s target
        start = time.perf_counter()
        sliced = slice_fixator(fixator, PrinterConfig().settings())
        seconds = time.perf_counter() - start
        grams = sum(r.filament_g or 0.0 for r in sliced.bom)
        hours = sum(r.print_time_h or 0.0 for r in sliced.bom)
        console.print(f"PrusaSlicer check (optional, two slices per part): {seconds:.1f} s "
                      f"({seconds / len(fixator.printed_parts):.1f} s per part); {grams:.0f} g, {hours:.1f} h to print")

"""Time to render the reference report (80 mm cube, six rings r_in = 20, r_out = 25, 60 ml) against 30 s.

The brick is solved first at the project's default settings (timed separately, not part of the target); the
report stage then renders thickness.png, section.png, convergence.png, liquid.glb and report.html.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

TARGET_S = 30.0


def main(console: Console) -> None:
    root = Path(__file__).resolve().parent.parent
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    from liquifab.project import load_project
    from liquifab.solving import solve_brick
    from liquifab.stages import Context, StageReport
    from liquifab.stages.report import STAGE

    project = load_project(root / "examples" / "reference-brick.toml")
    brick = project.bricks[0]
    start = time.perf_counter()
    result = solve_brick(brick.spec, project.solver)
    t_solve = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as tmp:
        context = Context(project=project, out_dir=Path(tmp), console=console, cache={"solutions": {brick.name: result}},
                          reports={"solve": StageReport(summary={"vertices": len(result.vertices)})})
        timings = {}
        from liquifab.report import glb, render
        from liquifab.report.model import from_result

        model = from_result(result, brick.name)
        for name, function in (("thickness map", render.thickness_map), ("section", render.section_plot)):
            start = time.perf_counter()
            function(model, Path(tmp) / "probe.png")
            timings[name] = time.perf_counter() - start
        start = time.perf_counter()
        render.convergence_plot(result.history, Path(tmp) / "probe.png")
        timings["convergence plot"] = time.perf_counter() - start
        start = time.perf_counter()
        glb.write_glb(model, Path(tmp) / "probe.glb")
        timings["liquid.glb"] = time.perf_counter() - start
        start = time.perf_counter()
        report = STAGE.run(context)
        t_report = time.perf_counter() - start
        size = (Path(tmp) / "report.html").stat().st_size
    table = Table(title=f"reference report ({len(result.vertices)} vertices, {len(result.faces)} faces)")
    table.add_column("phase")
    table.add_column("seconds", justify="right")
    table.add_column("ratio to 30 s target", justify="right")
    table.add_row("solve (default settings; not part of the target)", f"{t_solve:.1f}", "")
    for name, seconds in timings.items():
        table.add_row(f"  {name} (alone)", f"{seconds:.2f}", "")
    table.add_row("[bold]report stage (all pictures, glb, report.html)", f"[bold]{t_report:.2f}",
                  f"[bold]{t_report / TARGET_S:.2f}")
    console.print(table)
    console.print(f"{len(report.files)} files, report.html {size / 1e6:.2f} MB")

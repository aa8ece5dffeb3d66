"""A notebook-style walk through the Python API (`.venv/bin/python examples/notebook.py [OUT] [EDGE_MM]`; the
tests run it).

Each cell is what a designer types in a notebook: load a project, look at the plan before anything is solved,
solve, inspect the fixators, write the files.
"""

# %% load a project and check it: no solve needed
import sys
from pathlib import Path

import liquifab

here = Path(__file__).resolve().parent
job = liquifab.load(here / "small-assembly.toml")
if len(sys.argv) > 2:  # a coarser finest edge (mm), e.g. 8 for a quick look
    job = job.with_solver(edge_length_mm=float(sys.argv[2]))
print("problems:", job.check() or "none")

# %% the plan: one source of every per-step fact
plan = job.plan()
for step in plan.steps:
    print(f"step {step.index}: {step.brick} at {step.position}, holds {' '.join(f.value for f in step.held_faces)}, "
          f"against cured {' '.join(f.value for f in step.against_cured) or '-'}, inlet {step.ports.inlet}")

# %% solve and look at the numbers
solutions = job.solve()
for name, result in solutions.items():
    print(f"{name}: area {result.area:.1f} mm², H {result.mean_curvature:.6f} /mm, walls "
          f"{result.thickness_min:.2f}–{result.thickness_max:.2f} mm")

# %% the fixators, one per variant
for variant, fixator in job.fixators().items():
    print(variant, len(fixator.printed_parts), "printed parts; problems:", list(fixator.checks.problems) or "none")

# %% every file, as `liquifab build` writes them
out = Path(sys.argv[1]) if len(sys.argv) > 1 else here.parent / "out" / "notebook"
print("wrote", job.write(out))

"""The Python face of the front door, for notebooks and Grasshopper-style scripts: the same stages and typed
results the ``liquifab`` command uses, one call each.

    >>> import liquifab
    >>> job = liquifab.load("examples/small-assembly.toml")
    >>> job.check()                          # [] or one line per problem, no solve needed
    >>> job.solve()["A"].area                # {brick: SolveResult}
    >>> job.plan().steps[1].ports.inlet      # the assembly.Plan
    >>> job.fixators()["v0"].checks.problems # {variant: Fixator}
    >>> job.write("out/small")               # every file of `liquifab build`, atomically

Each call runs the stages it needs (once: later calls reuse the results) in a private working folder; ``write``
runs what is left and commits everything into the output folder like the command does. Errors are the same
:class:`bricks.LiquifabError` family the command reports.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from liquifab.project import Project, dumps_project, load_project
from liquifab.stages import STAGE_ORDER, Context, StageError, StageReport, available_stages, resolve, run_stages


class Job:
    """One project and the results of the stages run on it so far (see the module docstring)."""

    def __init__(self, project: Project, console=None):
        self.project = project
        self._work = Path(tempfile.mkdtemp(prefix="liquifab-"))
        self.context = Context(project=project, out_dir=self._work, console=console)
        self._stages = available_stages()

    def __del__(self):
        shutil.rmtree(getattr(self, "_work", ""), ignore_errors=True)

    def with_solver(self, **settings) -> Job:
        """A new job on the same project with some ``[solver]`` settings changed (validated), nothing run yet.

            >>> coarse = liquifab.load("examples/reference-brick.toml").with_solver(edge_length_mm=8.0)
        """
        import dataclasses

        from pydantic import ValidationError

        from bricks.errors import validation_messages
        from liquifab.project import ProjectError
        from solver.settings import SolverSettings

        try:
            solver = SolverSettings.model_validate({**self.project.solver.model_dump(), **settings})
        except ValidationError as error:
            raise ProjectError(self.project.source, validation_messages(error, prefix=("solver",),
                                                                        model=SolverSettings)) from None
        return Job(dataclasses.replace(self.project, solver=solver), console=self.context.console)

    @property
    def reports(self) -> dict[str, StageReport]:
        """What every stage run so far reported (files, numbers, ok, message)."""
        return dict(self.context.reports)

    def run(self, *names: str, raise_on_failure: bool = True) -> dict[str, StageReport]:
        """Run the named stages (default: all) and what they need, each at most once; StageError when one of the
        named stages failed (``raise_on_failure=False``: just report it)."""
        names = names or STAGE_ORDER
        wanted = [n for n in resolve(names, self._stages) if n not in self.context.reports]
        if "plan" in wanted:
            self._check_or_raise(layouts="fixator" in wanted)
        run_stages(self.context, wanted, self._stages)
        failed = [f"stage {n} failed: {r.message}" for n, r in self.context.reports.items()
                  if n in names and not r.ok and not r.skipped]
        if failed and raise_on_failure:
            raise StageError("\n".join(failed))
        return self.reports

    def check(self) -> list[str]:
        """Every problem found without a solve (plan, fixator layouts), one line each; [] when none."""
        from liquifab.planning import check_project

        return check_project(self.project)[1]

    def solve(self):
        """``{brick name: SolveResult}`` in each brick's own frame."""
        self.run("solve")
        return dict(self.context.solutions)

    def plan(self):
        """The :class:`assembly.Plan`: the one source of every per-step fact."""
        self.run("plan")
        assert self.context.habitat is not None
        return self.context.habitat.plan

    def fixators(self):
        """``{variant name: Fixator}`` (a lone brick: one variant, in its own frame)."""
        self.run("fixator")
        return dict(self.context.fixators)

    def write(self, directory: str | Path) -> Path:
        """Run every remaining stage and commit all files into ``directory`` (atomically, as ``liquifab build``)."""
        from liquifab.output import render_summary_json, render_summary_md, staged_output, write_text_atomic

        self.run(raise_on_failure=False)
        reports = [(n, self.context.reports[n]) for n in STAGE_ORDER if n in self.context.reports]
        with staged_output(directory) as staging:
            for path in sorted(p for p in self._work.rglob("*") if p.is_file()):
                target = staging / path.relative_to(self._work)
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(path, target)
            write_text_atomic(staging / "project.toml", dumps_project(self.project))
            produced = sorted(str(p.relative_to(staging)) for p in staging.rglob("*") if p.is_file())
            files = sorted({*produced, "summary.json", "summary.md"})
            habitat = self.context.habitat
            write_text_atomic(staging / "summary.json", render_summary_json(self.project, reports, files, habitat))
            write_text_atomic(staging / "summary.md", render_summary_md(self.project, reports, files, habitat))
        return Path(directory)

    def _check_or_raise(self, layouts: bool) -> None:
        from liquifab.planning import check_project

        _, problems = check_project(self.project, layouts=layouts)
        if problems:
            raise StageError("\n".join(f"{self.project.source}: {p}" for p in problems))


def load(path: str | Path, console=None) -> Job:
    """Read and validate a project file (ProjectError naming every problem) and return its :class:`Job`."""
    return Job(load_project(path), console=console)

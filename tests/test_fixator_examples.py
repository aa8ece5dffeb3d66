"""The three example projects: every brick's fixator passes its checks; the stage writes the files.

The fast tests use the stand-in body. The end-to-end tests solve each example for real at the coarse mesh
(``COARSE_EDGE_MM``) and build its fixators on that solution; they run in the default ``make test``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from fixators.testing import standin_liquid

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
NAMES = ("reference-brick", "asymmetric-brick", "small-assembly")
COARSE_EDGE_MM = 8.0
"""Finest edge of the end-to-end solves: the coarse level only (seconds), the real solver and a real body."""


def _project(name):
    from liquifab.project import load_project

    return load_project(EXAMPLES / f"{name}.toml")


@pytest.mark.parametrize("name", NAMES)
def test_example_fixators_pass_checks_on_standin(name):
    import fixators

    project = _project(name)
    for placed in project.bricks:
        fixator = fixators.build_fixator(placed.spec, standin_liquid(placed.spec), project.printer, project.fixator)
        assert fixator.checks.problems == (), (placed.name, fixator.checks.problems)
        assert all(p.mesh.is_watertight for p in fixator.printed_parts)


def test_stage_writes_one_fixator_per_variant_and_a_placement_per_step(tmp_path):
    import json

    import numpy as np
    import trimesh

    from assembly.cache import SolutionCache
    from liquifab.planning import plan_project
    from liquifab.stages import Context, available_stages

    stage = available_stages()["fixator"]
    project = _project("small-assembly")
    context = Context(project=project, out_dir=tmp_path, console=None,
                      solutions={b.name: standin_liquid(b.spec) for b in project.bricks},
                      solution_cache=SolutionCache(standin_liquid), habitat=plan_project(project))
    report = stage.run(context)
    assert report.ok, report.message
    plan = context.habitat.plan
    for variant in plan.variants:
        folder = tmp_path / "fixators" / variant.name
        assert (folder / "fixator.step").is_file() and (folder / "bom.csv").is_file() and (folder / "fixator.json").is_file()
    for step in plan.steps:
        placement = json.loads((tmp_path / "steps" / f"{step.index:02d}-{step.brick}" / "placement.json").read_text())
        assert placement["ports"] == step.ports.to_dict() and placement["checks"]["ok"]
        assert {p["face"] for p in placement["parts"]}.isdisjoint(f.value for f in step.against_cured)
        # each part's file (print pose) placed by its world_transform is the variant's part placed by the step's motion
        fixator = context.fixators[placement["variant"]]
        step_motion = np.array(placement["world_transform"])
        for entry in placement["parts"]:
            stl = trimesh.load(tmp_path / entry["file"])
            placed = trimesh.transformations.transform_points(stl.vertices, np.array(entry["world_transform"]))
            expected = trimesh.transformations.transform_points(fixator.part(entry["name"]).mesh.vertices, step_motion)
            assert placed.min(axis=0) == pytest.approx(expected.min(axis=0), abs=1e-3), entry["name"]
            assert placed.max(axis=0) == pytest.approx(expected.max(axis=0), abs=1e-3), entry["name"]
            assert stl.bounds[0][2] == pytest.approx(0.0, abs=1e-3)  # the file is in its print pose
    assert all((tmp_path / f).is_file() for f in report.files)
    assert report.summary["problems"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_example_fixators_pass_checks_on_solution(name, tmp_path):
    """Every example's real (coarse) solution, planned, with every fixator variant built and checked against it."""
    import dataclasses

    from liquifab.stages import Context, available_stages, resolve, run_stages

    stages = available_stages()
    project = _project(name)
    project = dataclasses.replace(project, solver=project.solver.model_copy(update={"edge_length_mm": COARSE_EDGE_MM}))
    context = Context(project=project, out_dir=tmp_path, console=None)
    done = dict(run_stages(context, resolve(["fixator"], stages), stages))
    assert done["solve"].ok, done["solve"].message
    assert done["fixator"].ok, done["fixator"].message

"""The liquifab command: exit codes 0/1/2/130, one-line errors, atomic builds, the stage registry."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from liquifab import cli, stages
from liquifab.stages import Stage, StageError, StageReport
from tests.conftest import EXAMPLES, REFERENCE_TOML

runner = CliRunner()
ROOT = Path(__file__).resolve().parent.parent
LIQUIFAB = [sys.executable, "-m", "liquifab"]


def invoke(*args, app=None):
    return runner.invoke(app or cli.app, [str(a) for a in args])


@pytest.fixture
def project_file(tmp_path) -> Path:
    path = tmp_path / "p.toml"
    path.write_text(REFERENCE_TOML)
    return path


def snapshot(directory: Path) -> dict:
    return {str(p.relative_to(directory)): p.read_bytes() for p in sorted(directory.rglob("*")) if p.is_file()}


# ---------------------------------------------------------------------------------------------- real processes


def test_check_in_a_real_process_ok():
    done = subprocess.run([*LIQUIFAB, "check", EXAMPLES / "reference-brick.toml"], capture_output=True, text=True,
                          cwd=ROOT, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "reference-brick.toml is valid" in done.stdout and "60000" in done.stdout


def test_check_error_in_a_real_process_is_one_line_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(REFERENCE_TOML.replace("r_in = 20.0", "r_in = 30.0"))
    done = subprocess.run([*LIQUIFAB, "check", bad], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 1
    assert done.stderr.splitlines() == [f"error: {bad}: brick.rings[0].r_in: must be < r_out (25)"]
    assert "Traceback" not in done.stdout + done.stderr


def test_debug_shows_the_traceback_in_a_real_process(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[brick\n")
    done = subprocess.run([*LIQUIFAB, "--debug", "check", bad], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 1
    assert "Traceback" in done.stderr and done.stderr.strip().splitlines()[-1].startswith("error: ")


def test_usage_error_in_a_real_process():
    done = subprocess.run([*LIQUIFAB, "check"], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert done.returncode == 2 and "Missing argument" in done.stderr


def test_console_script_exists():
    script = Path(sys.executable).parent / "liquifab"
    if not script.exists():
        pytest.skip("console script not installed in this interpreter's environment")
    done = subprocess.run([script, "--version"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.startswith("liquifab ")


BLAS_THREADS_AFTER_MAIN = """
import sys
from liquifab import cli
sys.argv = ["liquifab", "--version"]
try:
    cli.main()
except SystemExit:
    pass
import numpy, threadpoolctl
print(max(pool["num_threads"] for pool in threadpoolctl.threadpool_info() if pool["user_api"] == "blas"))
"""


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: BLAS's default is one thread already")
def test_the_command_runs_blas_on_one_thread_unless_the_user_set_it():
    clean = {k: v for k, v in os.environ.items() if k not in cli.BLAS_THREAD_VARIABLES}
    ours = subprocess.run([sys.executable, "-c", BLAS_THREADS_AFTER_MAIN], capture_output=True, text=True, cwd=ROOT,
                          env=clean, timeout=60)
    assert ours.returncode == 0, ours.stderr
    assert ours.stdout.split()[-1] == "1"
    users = subprocess.run([sys.executable, "-c", BLAS_THREADS_AFTER_MAIN], capture_output=True, text=True, cwd=ROOT,
                           env={**clean, "OPENBLAS_NUM_THREADS": "2"}, timeout=60)
    assert users.stdout.split()[-1] == "2", users.stderr


def test_one_blas_thread_keeps_what_the_user_set():
    environ = {"OMP_NUM_THREADS": "4"}
    cli.one_blas_thread(environ)
    assert environ == {"OMP_NUM_THREADS": "4", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


# ---------------------------------------------------------------------------------------------- in process


@pytest.mark.parametrize("name", ["reference-brick", "asymmetric-brick", "small-assembly"])
def test_check_examples(name):
    result = invoke("check", EXAMPLES / f"{name}.toml")
    assert result.exit_code == 0, result.output
    assert f"{name}.toml is valid" in result.stdout


def test_check_all_lists_every_problem(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("junk = 1\n" + REFERENCE_TOML.replace("size = 80.0", "size = -80.0"))
    result = invoke("check", bad, "--all")
    assert result.exit_code == 1
    lines = result.stderr.splitlines()
    allowed = "brick, bricks, solver, printer, fixator, rig, assembly, compute"
    assert lines == [f"error: {bad}: junk: unknown key (allowed: {allowed})",
                     f"error: {bad}: brick.size: Input should be greater than 0"]
    assert len(invoke("check", bad).stderr.splitlines()) == 1


def test_missing_file_is_a_user_error(tmp_path):
    result = invoke("check", tmp_path / "nope.toml")
    assert result.exit_code == 1
    assert result.stderr == f"error: {tmp_path / 'nope.toml'}: cannot read the file: No such file or directory\n"


@pytest.mark.parametrize("args", [[], ["check"], ["build"], ["frobnicate"], ["check", "a", "b"], ["--nope"],
                                  ["build", "x.toml", "-o", "out", "--only", "bogus"],
                                  ["build", "x.toml", "-o", "out", "-O", "novalue"]])
def test_usage_errors_exit_2(args):
    assert invoke(*args).exit_code == 2


@pytest.mark.parametrize("args", [["--help"], ["check", "--help"], ["build", "--help"]])
def test_help_everywhere(args):
    result = invoke(*args)
    assert result.exit_code == 0 and "Usage" in result.stdout


def test_version():
    result = invoke("--version")
    assert result.exit_code == 0 and result.stdout.startswith("liquifab ")


def test_build_without_stages_writes_project_and_summary(fake_stages, project_file, tmp_path):
    app = fake_stages()
    out = tmp_path / "out"
    result = invoke("build", project_file, "-o", out, app=app)
    assert result.exit_code == 0, result.output
    assert sorted(snapshot(out)) == ["project.toml", "summary.json", "summary.md"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] is True and summary["files"] == ["project.toml", "summary.json", "summary.md"]
    first = snapshot(out)
    assert invoke("build", project_file, "-o", out, app=app).exit_code == 0
    assert snapshot(out) == first  # deterministic: no timestamps
    assert [p.name for p in tmp_path.iterdir() if "partial" in p.name] == []


def test_build_with_the_real_registry(project_file, tmp_path):
    """What `make demo` does, with every stage of this checkout, on the reference brick at a coarse mesh."""
    text = (EXAMPLES / "reference-brick.toml").read_text()
    assert "\n[solver]\n" in text
    coarse = tmp_path / "reference-coarse.toml"
    coarse.write_text(text.replace("\n[solver]\n", "\n[solver]\nedge_length_mm = 8.0\n", 1))
    result = invoke("build", coarse, "-o", tmp_path / "out")
    assert result.exit_code == 0, result.output
    written = set(snapshot(tmp_path / "out"))
    assert {"project.toml", "summary.json", "summary.md", "solution.json", "fixator.step", "rig.gcode",
            "report.html"} <= written


def test_build_of_an_invalid_project_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[brick]\nsize = 1\n")
    out = tmp_path / "out"
    result = invoke("build", bad, "-o", out)
    assert result.exit_code == 1 and result.stderr.startswith("error: ") and len(result.stderr.splitlines()) == 1
    assert not out.exists()


def test_unwritable_output_is_a_user_error(project_file, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = invoke("build", project_file, "-o", blocker)
    assert result.exit_code == 1 and result.stderr.startswith("error: ")
    result = invoke("build", project_file, "-o", blocker / "sub")
    assert result.exit_code == 1 and result.stderr.startswith("error: ")


# ---------------------------------------------------------------------------------------------- fake stages


def write_stage(name, content="x", requires=(), fail=None, ok=True):
    def run(context):
        context.solutions[name] = None  # a typed result slot the next stage reads
        (context.out_dir / f"{name}.txt").write_text(content)
        if fail is not None:
            raise fail
        return StageReport(files=(f"{name}.txt",), summary={"value": 1.5}, ok=ok, message="" if ok else "did not converge")

    return Stage(name=name, help=f"fake {name}", requires=tuple(requires), run=run)


@pytest.fixture
def fake_stages(monkeypatch):
    """Replace the registry by fake stages; returns a function building the app from them."""
    registry: dict[str, Stage] = {}

    def install(*fakes: Stage):
        registry.clear()
        registry.update({s.name: s for s in fakes})
        monkeypatch.setattr(stages, "available_stages", lambda: dict(registry))
        monkeypatch.setattr(stages, "STAGE_ORDER", tuple(registry))
        return cli.make_app()

    return install


def test_build_runs_every_stage_in_order(fake_stages, project_file, tmp_path):
    app = fake_stages(write_stage("solve"), write_stage("fixator", requires=["solve"]))
    out = tmp_path / "out"
    result = invoke("build", project_file, "-o", out, app=app)
    assert result.exit_code == 0, result.output
    assert sorted(snapshot(out)) == ["fixator.txt", "project.toml", "solve.txt", "summary.json", "summary.md"]
    summary = json.loads((out / "summary.json").read_text())
    assert [s["name"] for s in summary["stages"]] == ["solve", "fixator"]
    assert summary["stages"][0] == {"name": "solve", "ok": True, "skipped": False, "message": "",
                                    "files": ["solve.txt"], "summary": {"value": 1.5}}


def test_stage_command_runs_its_requirements(fake_stages, project_file, tmp_path):
    app = fake_stages(write_stage("solve"), write_stage("fixator", requires=["solve"]), write_stage("plan"))
    result = invoke("fixator", project_file, "-o", tmp_path / "out", app=app)
    assert result.exit_code == 0, result.output
    assert sorted(snapshot(tmp_path / "out")) == ["fixator.txt", "project.toml", "solve.txt", "summary.json", "summary.md"]
    assert invoke("fixator", "--help", app=app).exit_code == 0
    result = invoke("build", project_file, "-o", tmp_path / "only", "--only", "plan", app=app)
    assert result.exit_code == 0 and "plan.txt" in snapshot(tmp_path / "only") and "solve.txt" not in snapshot(tmp_path / "only")


def test_build_skips_a_stage_whose_requirement_is_not_in_this_version(fake_stages, project_file, tmp_path):
    app = fake_stages(write_stage("fixator", requires=["solve"]), write_stage("plan", requires=["fixator"]),
                      write_stage("rig"))
    out = tmp_path / "out"
    result = invoke("build", project_file, "-o", out, app=app)
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert [(s["name"], s["ok"], s["skipped"], s["message"]) for s in summary["stages"]] == [
        ("fixator", True, True, "requires solve, which is not in this version"),
        ("plan", True, True, "requires solve, which is not in this version"),
        ("rig", True, False, "")]
    assert "### fixator — skipped" in (out / "summary.md").read_text()


def test_missing_requirement_of_an_asked_stage_is_a_user_error(fake_stages, project_file, tmp_path):
    app = fake_stages(write_stage("fixator", requires=["solve"]))
    result = invoke("fixator", project_file, "-o", tmp_path / "out", app=app)
    assert result.exit_code == 1
    assert result.stderr == "error: stage solve is not available in this version (needed by fixator; available: fixator)\n"


@pytest.mark.parametrize(("error", "code", "first_words"), [
    (StageError("ring too large for the printer"), 1, "error: ring too large for the printer"),
    (ValueError("bad value"), 3, "internal error: ValueError: bad value"),  # not ours: a bug, not bad input
    (OSError(28, "No space left on device"), 1, "error: No space left on device"),
    (ZeroDivisionError("division by zero"), 3, "internal error: ZeroDivisionError: division by zero"),
    (KeyboardInterrupt(), 130, "interrupted; nothing written"),
])
def test_a_failing_stage_leaves_the_output_folder_untouched(fake_stages, project_file, tmp_path, error, code, first_words):
    app = fake_stages(write_stage("solve", content="new"), write_stage("fixator", requires=["solve"], fail=error))
    out = tmp_path / "out"
    out.mkdir()
    (out / "solve.txt").write_text("from an earlier run")
    (out / "notes.txt").write_text("mine")
    before = snapshot(out)
    result = invoke("build", project_file, "-o", out, app=app)
    assert result.exit_code == code
    assert result.stderr.startswith(first_words) and len(result.stderr.splitlines()) == 1
    assert "Traceback" not in result.output
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "p.toml"]


def test_stage_error_with_debug_shows_traceback(fake_stages, project_file, tmp_path):
    app = fake_stages(write_stage("solve", fail=StageError("nope")))
    result = invoke("build", project_file, "-o", tmp_path / "out", "--debug", app=app)
    assert result.exit_code == 1 and "Traceback" in result.stderr and result.stderr.splitlines()[-1] == "error: nope"


def test_a_failed_result_is_written_marked_and_skips_dependents(fake_stages, project_file, tmp_path):
    app = fake_stages(write_stage("solve", ok=False), write_stage("fixator", requires=["solve"]), write_stage("plan"))
    out = tmp_path / "out"
    result = invoke("build", project_file, "-o", out, app=app)
    assert result.exit_code == 1
    assert result.stderr.startswith("error: stage solve failed: did not converge; see ")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"] is False
    assert [(s["name"], s["ok"], s["message"]) for s in summary["stages"]] == [
        ("solve", False, "did not converge"), ("fixator", False, "not run: solve failed"), ("plan", True, "")]
    assert "fixator.txt" not in snapshot(out)


def test_a_stage_reporting_a_file_it_did_not_write_is_a_bug(fake_stages, project_file, tmp_path):
    liar = Stage(name="solve", help="", requires=(), run=lambda context: StageReport(files=("ghost.stl",)))
    result = invoke("build", project_file, "-o", tmp_path / "out", app=fake_stages(liar))
    assert result.exit_code == 3 and "ghost.stl" in result.stderr
    assert not (tmp_path / "out").exists()


def test_stages_share_typed_results(fake_stages, project_file, tmp_path):
    seen = {}

    def second(context):
        seen.update(order=list(context.solutions), reports=list(context.reports))
        return StageReport()

    app = fake_stages(write_stage("solve"), Stage(name="plan", help="", requires=("solve",), run=second))
    result = invoke("build", project_file, "-o", tmp_path / "out", app=app)
    assert result.exit_code == 0, result.output
    assert seen == {"order": ["solve"], "reports": ["solve"]}


# ---------------------------------------------------------------------------------------------- the registry itself


def test_registry_is_the_static_stage_list_in_build_order():
    found = stages.available_stages()
    assert tuple(found) == stages.STAGE_ORDER == ("solve", "plan", "tolerance", "fixator", "rig", "report")
    assert all(isinstance(stage, Stage) and stage.name == name for name, stage in found.items())
    assert found["fixator"].requires == ("solve", "plan") and found["rig"].requires == ("solve", "plan", "tolerance")
    assert found["tolerance"].requires == ("solve",)


def test_resolve_orders_and_detects_cycles():
    run = lambda context: StageReport()  # noqa: E731
    registry = {"solve": Stage("solve", "", (), run), "fixator": Stage("fixator", "", ("solve",), run),
                "plan": Stage("plan", "", ("fixator",), run)}
    assert stages.resolve(["plan"], registry) == ["solve", "fixator", "plan"]
    assert stages.resolve(["fixator", "solve"], registry) == ["solve", "fixator"]
    loop = {"a": Stage("a", "", ("b",), run), "b": Stage("b", "", ("a",), run)}
    with pytest.raises(StageError, match="requires itself"):
        stages.resolve(["a"], loop)


def test_rig_tools_are_mounted_and_the_rig_stage_joins_them(fake_stages, project_file, tmp_path, monkeypatch):
    import importlib.machinery
    import types

    import typer

    rig_app = typer.Typer()

    @rig_app.command()
    def send(port: str) -> None:
        typer.echo(f"sending to {port}")

    @rig_app.command()
    def simulate() -> None:
        typer.echo("simulating")

    module = types.ModuleType("liquifab.rig_cli")
    module.__spec__ = importlib.machinery.ModuleSpec("liquifab.rig_cli", None)
    module.app = rig_app
    monkeypatch.setitem(sys.modules, "liquifab.rig_cli", module)
    app = fake_stages(write_stage("rig"))
    assert invoke("rig", "send", "/dev/null", app=app).stdout == "sending to /dev/null\n"
    result = invoke("rig", "program", project_file, "-o", tmp_path / "out", app=app)
    assert result.exit_code == 0, result.output
    assert "rig.txt" in snapshot(tmp_path / "out")
    assert invoke("rig", "--help", app=app).exit_code == 0

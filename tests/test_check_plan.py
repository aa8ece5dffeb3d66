"""``liquifab check`` plans the assembly on the specs alone (issue 11 item 6): what ``build`` found only after
every solve is reported up front, before any solve, each problem on its own line."""

from __future__ import annotations

import subprocess
import sys

RING = """
[[bricks.rings]]
face = {faces}
r_in = {r_in}
r_out = 25.0
"""


def brick(name: str, position, *, size: float = 80.0, faces='"all"', r_in: float = 20.0, extra: str = "") -> str:
    return (f'\n[[bricks]]\nname = "{name}"\nposition = {list(position)}\nsize = {size}\nvolume = 60000.0\n'
            + RING.format(faces=faces, r_in=r_in) + extra)


def check(tmp_path, text: str, *options: str):
    project = tmp_path / "p.toml"
    project.write_text(text, encoding="utf-8")
    return subprocess.run([sys.executable, "-m", "liquifab", "check", str(project), *options],
                          capture_output=True, text=True, timeout=120)


def test_mismatched_shared_rings_each_on_its_own_line(tmp_path):
    text = (brick("a", (0, 0, 0)) + brick("b", (1, 0, 0), r_in=18.0)   # b's -x ring differs from a's +x ring
            + brick("c", (0, 1, 0), r_in=19.0))                       # and c's -y from a's +y
    run = check(tmp_path, text)
    assert run.returncode == 1, run.stdout
    lines = [line for line in run.stderr.splitlines() if line.startswith("error: ")]
    assert len(lines) >= 2, run.stderr
    assert any("'a' (0,0,0) +x and 'b' (1,0,0) -x" in line for line in lines)
    assert any("'a' (0,0,0) +y and 'c' (0,1,0) -y" in line for line in lines)
    assert "Traceback" not in run.stderr


def test_sizes_and_disconnected(tmp_path):
    run = check(tmp_path, brick("a", (0, 0, 0)) + brick("b", (1, 0, 0), size=90.0))
    assert run.returncode == 1 and "sizes differ" in run.stderr
    run = check(tmp_path, brick("a", (0, 0, 0)) + brick("b", (3, 0, 0)))
    assert run.returncode == 1 and "not connected" in run.stderr


def test_closed_room_is_refused_before_any_solve(tmp_path):
    text = ('[[bricks]]\nname = "ref"\nposition = [0, 0, 0]\nsize = 80.0\nvolume = 60000.0\n'
            + RING.format(faces='"all"', r_in=20.0)
            + '\n[assembly]\nlayout = "shell"\nshape = [3, 3, 3]\nbrick_types = [{ brick = "ref" }]\n')
    run = check(tmp_path, text)
    assert run.returncode == 1, run.stdout
    assert "towards an enclosed cavity" in run.stderr and "cannot be taken out" in run.stderr


def test_valid_assembly_prints_its_plan(tmp_path):
    run = check(tmp_path, brick("a", (0, 0, 0)) + brick("b", (0, 0, 1)))
    assert run.returncode == 0, run.stderr
    assert "plan: 2 steps" in run.stdout


def test_port_ring_override_in_an_assembly_is_an_error(tmp_path):
    text = brick("a", (0, 0, 0)) + brick("b", (1, 0, 0)) + '\n[fixator]\ninlet_ring = "+z#0"\n'
    run = check(tmp_path, text)
    assert run.returncode == 1 and "fixator.inlet_ring" in run.stderr and "[assembly.ports]" in run.stderr


def test_check_warns_about_syringe_refills(tmp_path):
    """200 ml in a rig whose polymer syringe holds less: `check` says how often the program refills it — the same
    count the process program plans."""
    from firmware_cfg import BrickProcessInput, RigConfig, plan_program

    text = '[brick]\nsize = 80.0\nvolume = 200000.0\n' + RING.replace("bricks.rings", "brick.rings").format(
        faces='"all"', r_in=20.0)
    run = check(tmp_path, text)
    assert run.returncode == 0, run.stderr
    planned = plan_program(RigConfig(), [BrickProcessInput("b", 200000.0, 1000.0, 5.0, 40.0, ("+x#0",))]).steps[0]
    assert f"refills it {planned.polymer.refills} time(s)" in " ".join(run.stdout.split())


def test_check_warns_about_panels_larger_than_the_bed(tmp_path):
    """A 200 mm brick's panels (223 mm with their flanges) do not fit the default fdm profile's 220 × 220 bed
    (fixators/data/printers.json): `check` says so before anything is built; the 80 mm reference brick gets no such
    warning."""
    text = '[brick]\nsize = 200.0\nvolume = 600000.0\n' + RING.replace("bricks.rings", "brick.rings").format(
        faces='"all"', r_in=50.0).replace("r_out = 25.0", "r_out = 62.0")
    run = check(tmp_path, text)
    out = " ".join(run.stdout.split())
    assert run.returncode == 0 and "panel +z (223 × 223 × 8 mm, printed flat) will not fit the printer" in out, out
    reference = '[brick]\nsize = 80.0\nvolume = 60000.0\n' + RING.replace("bricks.rings", "brick.rings").format(
        faces='"all"', r_in=20.0)
    run = check(tmp_path, reference)
    assert run.returncode == 0 and "will not fit" not in run.stdout

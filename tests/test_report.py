"""Pictures, report.html (checked in headless Chromium), .glb and the scan comparison on a solved brick.

One coarse solve of the reference brick (edge 8 mm, one level) is shared by the module: the report stage is
run through the CLI's build (``--only report``: solve + report), then ``liquifab compare`` is run on a
perturbed, moved and noisy copy of the solved surface.
"""

from __future__ import annotations

import base64
import io
import json
import math
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from liquifab import cli
from liquifab.report import compare as C
from liquifab.report import render
from liquifab.report.glb import glb_bytes
from liquifab.report.model import read_model
from solver.result import CLOSURE, INNER, OUTER, WETTED

ROOT = Path(__file__).resolve().parent.parent
runner = CliRunner()

COARSE = """
[brick]
size = 80.0
model = "shell"
volume = 60000.0
[[brick.rings]]
face = "all"
r_in = 20.0
r_out = 25.0
[solver]
edge_length_mm = 8.0
tolerance = 0.01
"""

# tolerances of the Figure 6 comparison (README of liquifab/report)
ROTATION_TOL_DEG = 0.1
TRANSLATION_TOL_MM = 0.05
MAX_DEVIATION_TOL_MM = 0.05


def invoke(*args):
    return runner.invoke(cli.app, [str(a) for a in args])


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    project = root / "coarse.toml"
    project.write_text(COARSE)
    out = root / "out"
    result = invoke("build", project, "-o", out, "--only", "report")
    assert result.exit_code == 0, result.output
    return out


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.links, self.scripts, self.stylesheets = [], [], [], []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "img":
            self.images.append(attrs.get("src", ""))
        elif tag == "a":
            self.links.append(attrs.get("href", ""))
        elif tag == "script":
            self.scripts.append(attrs.get("src"))
        elif tag == "link":
            self.stylesheets.append(attrs.get("href"))


def _page(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    return page


def test_report_stage_writes_every_picture(built):
    for name in ("thickness.png", "section.png", "convergence.png", "liquid.glb", "report.html"):
        assert (built / name).is_file(), name
    summary = json.loads((built / "summary.json").read_text())
    assert "report" in json.dumps(summary)
    for name in ("thickness.png", "section.png", "convergence.png"):
        image = np.asarray(Image.open(built / name).convert("RGB"), float)
        assert image.shape[0] > 300 and image.shape[1] > 300
        assert image.std() > 10.0, f"{name} looks blank"


def test_thickness_map_uses_the_thickness_colours(built):
    image = np.asarray(Image.open(built / "thickness.png").convert("RGB"), float)
    saturation = image.max(axis=2) - image.min(axis=2)
    assert (saturation > 120).mean() > 0.05  # a coloured map, not a grey rendering


def test_report_html_is_self_contained_and_links_every_file(built):
    page = _page(built / "report.html")
    text = (built / "report.html").read_text(encoding="utf-8")
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text), "no network resources"
    assert page.scripts and all(src is None for src in page.scripts) and page.stylesheets == []  # inline only
    assert len(page.images) >= 3
    for src in page.images:
        assert src.startswith("data:image/png;base64,")
        Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1]))).verify()
    links = set(page.links)
    for path in built.rglob("*"):
        if path.is_file():
            assert str(path.relative_to(built)) in links, path.name
    assert any(link.startswith("data:model/gltf-binary;base64,") for link in page.links)
    assert "solve converged" in text and "wall closed" in text


def test_glb_has_the_labelled_surfaces_and_is_deterministic(built):
    import trimesh

    model = read_model(built)
    data = glb_bytes(model)
    assert data == glb_bytes(model)
    assert data == (built / "liquid.glb").read_bytes()
    scene = trimesh.load(io.BytesIO(data), file_type="glb")
    counts = {name: len(g.faces) for name, g in scene.geometry.items()}
    assert counts == {"outer_free_surface": int((model.labels == OUTER).sum()),
                      "inner_free_surface": int((model.labels == INNER).sum()),
                      "wetted_annuli": int((model.labels == WETTED).sum())}


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _dump_dom(browser: str, page: Path, profile: Path) -> str:
    command = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               f"--user-data-dir={profile}", "--virtual-time-budget=10000", "--dump-dom", page.as_uri()]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_report_renders_in_headless_chromium(built, tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("chromium is not installed (CI installs it: .ci/run)")
    dom = _dump_dom(browser, built / "report.html", tmp_path / "profile")
    images = len(_page(built / "report.html").images)
    title = re.search(r"<title>(.*?)</title>", dom, re.S).group(1)
    assert title == f"ok {images}", title
    # the check can fail: a copy with a broken picture is reported as such
    broken = tmp_path / "broken.html"
    broken.write_text((built / "report.html").read_text(encoding="utf-8").replace(
        "data:image/png;base64,", "data:image/png;base64,AAAA", 1), encoding="utf-8")
    title = re.search(r"<title>(.*?)</title>", _dump_dom(browser, broken, tmp_path / "profile2"), re.S).group(1)
    assert title.startswith("error"), title


def test_report_stage_command_exists():
    result = invoke("report", "--help")
    assert result.exit_code == 0 and "report.html" in result.output


def _rotation(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return C._rotation_from_vector(axis * math.radians(degrees))


def test_compare_recovers_rigid_motion_and_maximum_deviation(built, tmp_path):
    """Figure 6 on a known answer: the solved surface, refined (so scan vertices are not model vertices), pushed
    out by a smooth bump of 1.5 mm on the free belly, with 0.03 mm normal noise, rotated by 25° and moved."""
    import trimesh

    model = read_model(built)
    F = model.liquid_faces
    V, F2 = trimesh.remesh.subdivide(model.vertices, F)
    normals = C._vertex_normals(V, F2)
    outer = np.unique(model.faces[model.labels == OUTER])
    u = model.vertices[outer]
    centre = u[np.argmax(u.sum(axis=1) / np.linalg.norm(u, axis=1))]  # towards the (1, 1, 1) corner
    rng = np.random.default_rng(11)
    displacement = 1.5 * np.exp(-np.sum((V - centre) ** 2, axis=1) / (2 * 6.0**2)) + rng.normal(0, 0.03, len(V))
    perturbed = V + displacement[:, None] * normals
    _, face, _ = C.point_surface_distance(V, model.vertices, F)
    external = model.labels[model.labels != CLOSURE][face] == OUTER
    true_max = float(np.abs(displacement[external]).max())
    R_m, t_m = _rotation((1.0, 2.0, 3.0), 25.0), np.array([12.0, -7.0, 30.0])
    scan = tmp_path / "scan.stl"
    trimesh.Trimesh(perturbed @ R_m.T + t_m, F2, process=False).export(scan)
    out = tmp_path / "cmp"
    result = invoke("compare", scan, "--model", built, "-o", out)
    assert result.exit_code == 0, result.output
    report = json.loads((out / "compare.json").read_text())
    M = np.array(report["alignment"]["matrix_scan_to_model"])
    R, t = M[:3, :3] @ R_m, M[:3, :3] @ t_m + M[:3, 3]
    # the reference brick has the cube's symmetry: the motion is recovered up to one of its 24 rotations
    Q = min(C.cube_rotations(), key=lambda Q: np.linalg.norm(R - Q))
    angle = math.degrees(math.acos(np.clip((np.trace(R @ Q.T) - 1) / 2, -1, 1)))
    assert angle < ROTATION_TOL_DEG
    assert np.linalg.norm(t) < TRANSLATION_TOL_MM
    ext = report["external_surface"]
    assert ext["max_abs_mm"] == pytest.approx(true_max, abs=MAX_DEVIATION_TOL_MM)
    assert ext["rms_mm"] < 0.3
    assert len(report["pinning_circles"]) == 6
    assert sorted(c["face"] for c in report["pinning_circles"]) == sorted(["+x", "-x", "+y", "-y", "+z", "-z"])
    for circle in report["pinning_circles"]:
        assert circle["radius_mm"] == pytest.approx(25.0, abs=0.1)
    image = np.asarray(Image.open(out / "deviation.png").convert("RGB"), float)
    assert image.std() > 10.0
    assert (out / "scan-aligned.ply").is_file()


def test_compare_bad_input_is_one_line_error(built, tmp_path):
    result = invoke("compare", tmp_path / "missing.stl", "--model", built)
    assert result.exit_code == 1
    result = invoke("compare", built / "solution.stl", "--model", tmp_path / "nowhere")
    assert result.exit_code == 1 and "no such folder" in result.output


# ---------------------------------------------------------------------------------------------- unit


def test_section_of_a_sphere_is_one_counter_clockwise_disc():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=10.0)
    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    points, segments, _ = render.section_loops(V, F, render.DIAGONAL_NORMAL, np.array([0.0, 0.0, 1.0]))
    assert sorted(segments[:, 0].tolist()) == list(range(len(points)))
    assert sorted(segments[:, 1].tolist()) == list(range(len(points)))
    loops = render._chain(segments)
    assert len(loops) == 1
    u, v = render._plane_frame(render.DIAGONAL_NORMAL)
    xy = np.c_[points @ u, points @ v][loops[0]]
    area = 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
    # a plane 1 mm off the centre: a disc of radius sqrt(99) (polygon slightly inside the sphere)
    assert area == pytest.approx(math.pi * 99.0, rel=0.01)


def test_errors_of_the_pictures(tmp_path):
    with pytest.raises(ValueError, match="history"):
        render.convergence_plot([], tmp_path / "c.png")


def test_fixator_picture_from_parts(tmp_path, built):
    import trimesh

    model = read_model(built)
    box = trimesh.creation.box(extents=(90.0, 90.0, 5.0))
    box.apply_translation((0.0, 0.0, -47.0))
    path = render.fixator_picture([("panel_mz", np.asarray(box.vertices), np.asarray(box.faces), (0.8, 0.8, 0.8))],
                                  model, tmp_path / "fixator.png")
    image = np.asarray(Image.open(path).convert("RGB"), float)
    assert image.std() > 10.0


def _viewer_status(browser: str, page: Path, profile: Path) -> tuple[str, str]:
    command = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               f"--user-data-dir={profile}", "--virtual-time-budget=20000", "--enable-logging=stderr", "--v=0",
               "--dump-dom", page.as_uri()]
    done = subprocess.run(command, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-2000:]
    found = re.search(r'id="viewer-status">([^<]*)<', done.stdout)
    return (found.group(1) if found else "no viewer"), done.stderr


def _screenshot(browser: str, page: Path, profile: Path, out: Path) -> np.ndarray:
    import matplotlib.image

    command = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               f"--user-data-dir={profile}", "--virtual-time-budget=20000", "--window-size=1100,1300",
               f"--screenshot={out}", page.as_uri()]
    done = subprocess.run(command, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0 and out.is_file(), done.stderr[-2000:]
    return matplotlib.image.imread(out)


def test_report_3d_view_draws_in_headless_chromium(built, tmp_path):
    """Issue 17 item 3: the page's own 3D view (no network, no library) draws the solved body: its status line
    counts what it painted, no script error reaches the console, and the screenshot differs from the same page
    with nothing to draw."""
    browser = _chromium()
    if browser is None:
        pytest.skip("chromium is not installed (CI installs it: .ci/run)")
    page = built / "report.html"
    status, log = _viewer_status(browser, page, tmp_path / "p1")
    found = re.fullmatch(r"drew (\d+) triangles, (\d+) painted pixels", status)
    assert found, status
    assert int(found.group(1)) > 1000 and int(found.group(2)) > 20_000, status
    assert "Uncaught" not in log
    text = page.read_text(encoding="utf-8")
    start = text.index('<script type="application/json" id="viewer-data">')
    end = text.index("</script>", start)
    empty = tmp_path / "empty.html"
    empty.write_text(text[:start] + '<script type="application/json" id="viewer-data">{"layers":[],"steps":1}'
                     + text[end:], encoding="utf-8")
    status, _ = _viewer_status(browser, empty, tmp_path / "p2")
    assert status == "drew 0 triangles, 0 painted pixels", status
    drawn = _screenshot(browser, page, tmp_path / "p3", tmp_path / "drawn.png")
    blank = _screenshot(browser, empty, tmp_path / "p4", tmp_path / "blank.png")
    assert drawn.shape == blank.shape and np.mean(np.any(np.abs(drawn - blank) > 0.1, axis=-1)) > 0.05

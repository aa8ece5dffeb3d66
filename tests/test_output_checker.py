"""Unit tests of the independent output checker (``tests/output_checker.py``) on small hand-made output folders.

The folder: two bricks of L = 80 mm along x, A at (0,0,0) built first, B at (1,0,0) pinned on A's +x ring. Each
brick has one ring r_in 20 / r_out 25 on -x and on +x; its "liquid body" is the thick tube between them (outer
cylinder label 0, inner label 1, wetted end annuli label 2, closure discs label 3), its fixator ring parts are
tubes r 20–30 just outside the faces, B also has a flat panel over +y; each variant folder has the documents
(bom.csv, drawings/ with DXF title blocks, SVG and PDF, 3MFs, instructions.md and its picture). Every wrong variant
changes one thing of the correct folder and must be reported. Nothing here needs the product code.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from tests import output_checker as oc

L = 80.0
R_IN, R_OUT = 20.0, 25.0
SEGMENTS = 64


# ------------------------------------------------------------------------------------------------ meshes


def tube(r_in: float, r_out: float, x0: float, x1: float, closures: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A thick tube along x (vertices, outward triangles, labels 0 outer 1 inner 2 end annuli 3 closure discs)."""
    angles = 2 * np.pi * np.arange(SEGMENTS) / SEGMENTS

    def circle(r: float, x: float) -> np.ndarray:
        return np.column_stack([np.full(SEGMENTS, x), r * np.cos(angles), r * np.sin(angles)])

    vertices = np.vstack([circle(r_out, x0), circle(r_out, x1), circle(r_in, x0), circle(r_in, x1),
                          [[x0, 0, 0], [x1, 0, 0]]])
    o0, o1, i0, i1 = (np.arange(SEGMENTS) + k * SEGMENTS for k in range(4))
    c0, c1 = 4 * SEGMENTS, 4 * SEGMENTS + 1
    faces, labels, outward = [], [], []
    for k in range(SEGMENTS):
        n = (k + 1) % SEGMENTS
        radial = np.array([0, math.cos(angles[k] + np.pi / SEGMENTS), math.sin(angles[k] + np.pi / SEGMENTS)])
        for quad, label, direction in (((o0[k], o0[n], o1[n], o1[k]), 0, radial), ((i0[k], i0[n], i1[n], i1[k]), 1, -radial),
                                       ((o0[k], o0[n], i0[n], i0[k]), 2, np.array([-1.0, 0, 0])),
                                       ((o1[k], o1[n], i1[n], i1[k]), 2, np.array([1.0, 0, 0]))):
            for tri in ((quad[0], quad[1], quad[2]), (quad[0], quad[2], quad[3])):
                faces.append(tri)
                labels.append(label)
                outward.append(direction)
        if closures:
            for tri, direction in (((c0, i0[k], i0[n]), [1.0, 0, 0]), ((c1, i1[k], i1[n]), [-1.0, 0, 0])):
                faces.append(tri)
                labels.append(3)
                outward.append(np.array(direction))
    faces = np.array(faces)
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), np.array(outward)) < 0
    faces[flip] = faces[flip][:, ::-1]
    if not closures:
        vertices, faces = vertices[:4 * SEGMENTS], faces
    return vertices, faces, np.array(labels)


def box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    mesh = trimesh.creation.box(bounds=np.array([lo, hi], float))
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def ply_bytes(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, fmt: str = "binary_little_endian") -> bytes:
    """A PLY like solver.io.ply_bytes writes (double x y z, uchar-int vertex_indices, uchar label); or ascii."""
    header = ["ply", f"format {fmt} 1.0", "comment test body", f"element vertex {len(vertices)}", "property double x",
              "property double y", "property double z", f"element face {len(faces)}", "property list uchar int vertex_indices",
              "property uchar label", "end_header"]
    head = ("\n".join(header) + "\n").encode("ascii")
    if fmt == "ascii":
        lines = [" ".join(f"{c!r}" for c in v) for v in vertices.tolist()]
        lines += [f"3 {a} {b} {c} {label}" for (a, b, c), label in zip(faces.tolist(), labels.tolist())]
        return head + ("\n".join(lines) + "\n").encode("ascii")
    order = "<" if fmt == "binary_little_endian" else ">"
    records = np.zeros(len(faces), dtype=[("n", "u1"), ("i", order + "i4", (3,)), ("label", "u1")])
    records["n"], records["i"], records["label"] = 3, faces, labels
    return head + np.asarray(vertices, order + "f8").tobytes() + records.tobytes()


def write_stl(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    import trimesh

    path.parent.mkdir(parents=True, exist_ok=True)
    trimesh.Trimesh(vertices, faces, process=False).export(str(path), file_type="stl")


def translation(x: float, y: float = 0.0, z: float = 0.0) -> list[list[float]]:
    return [[1.0, 0.0, 0.0, x], [0.0, 1.0, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]]


@functools.cache
def step_text(bricks: tuple[tuple[str, float, float], ...]) -> str:
    """assembly.step with one tube solid R_IN/r_out from x - L/2 to x + L/2 per (name, r_out, x)."""
    import tempfile

    from build123d import Compound, Cylinder, Location, export_step

    children = []
    for name, r_out, x in bricks:
        solid = (Cylinder(r_out, L, rotation=(0, 90, 0)) - Cylinder(R_IN, L, rotation=(0, 90, 0))).moved(Location((x, 0, 0)))
        solid.label = name
        children.append(solid)
    assembly = Compound(children=children)
    assembly.label = "assembly"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "assembly.step"
        export_step(assembly, str(path))
        return path.read_text(encoding="utf-8")


# ------------------------------------------------------------------------------------------------ documents

CODES = {"ring_px0": "RPX0", "ring_mx0": "RMX0", "panel_py": "PPY", "block_py": "PPY1"}


def part_number(variant: str, name: str) -> str:
    return f"LF-{variant}-{CODES[name]}"


def dxf_bytes(title: dict[str, str]) -> bytes:
    """A drawing DXF whose title block is ``title`` (label TEXT, then value TEXT), as the product writes it."""
    import io

    import ezdxf

    doc = ezdxf.new("R2010")
    msp = doc.modelspace()
    msp.add_line((0, 0), (10, 0))
    for label, value in title.items():
        msp.add_text(label, height=2.5)
        msp.add_text(value, height=3.5)
    stream = io.StringIO()
    doc.write(stream)
    return stream.getvalue().encode("utf-8")


SVG_A3 = '<?xml version="1.0"?>\n<svg xmlns="http://www.w3.org/2000/svg" width="420mm" height="297mm"></svg>\n'


def pdf_bytes(pages: int) -> bytes:
    kids = " ".join(f"{3 + i} 0 R" for i in range(pages))
    body = ["1 0 obj << /Type /Catalog /Pages 2 0 R >> endobj",
            f"2 0 obj << /Type /Pages /Kids [{kids}] /Count {pages} >> endobj"]
    body += [f"{3 + i} 0 obj << /Type /Page /Parent 2 0 R >> endobj" for i in range(pages)]
    return ("%PDF-1.4\n" + "\n".join(body) + "\n%%EOF\n").encode()


def tmf_bytes(name: str, description: str) -> bytes:
    import io
    import zipfile

    model = (f'<?xml version="1.0"?><model xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">'
             f'<metadata name="Title">{name}</metadata><metadata name="Description">{description}</metadata>'
             f'<resources><object id="1" name="{name}" type="model"/></resources></model>')
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("3D/3dmodel.model", model)
    return buffer.getvalue()


def write_documents(folder: Path, variant: str, parts: list[str]) -> None:
    """bom.csv, drawings/ (DXF, SVG, PDF), 3MFs, instructions.md and its picture of one variant folder."""
    drawings = folder / "drawings"
    drawings.mkdir(parents=True, exist_ok=True)
    rows = ["part,kind,material,quantity,notes,print_time_h,filament_g"]
    rows += [f"{name},printed,PETG,1,{part_number(variant, name)} rev A; ring; prints top,," for name in parts]
    rows += ["M3 screw,fastener,steel,4,,,"]
    (folder / "bom.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    for index, name in enumerate(parts, start=1):
        title = {"PART NUMBER": part_number(variant, name), "PART": name, "REVISION": "A",
                 "SHEET": f"{index} of {len(parts)}; first-angle projection"}
        (drawings / f"{name}.dxf").write_bytes(dxf_bytes(title))
        (drawings / f"{name}.svg").write_text(SVG_A3, encoding="utf-8")
        (folder / f"{name}.3mf").write_bytes(tmf_bytes(name, f"{part_number(variant, name)}; ring; PETG"))
    (drawings / "drawings.pdf").write_bytes(pdf_bytes(len(parts)))
    table = "\n".join(f"| {part_number(variant, name)} | `{name}` |" for name in parts)
    (folder / "instructions.md").write_text(f"# Fixator {variant}\n\n{table}\n\n![exploded view](exploded.png)\n",
                                           encoding="utf-8")
    (folder / "exploded.png").write_bytes(b"\x89PNG\r\n\x1a\n stand-in")


# ------------------------------------------------------------------------------------------------ the folder


def ring(face: str, center=(0.0, 0.0)) -> dict:
    return {"label": f"{face}#0", "face": face, "center": list(center), "r_in": R_IN, "r_out": R_OUT}


BODY_VERTICES, BODY_FACES, BODY_LABELS = tube(R_IN, R_OUT, -L / 2, L / 2, closures=True)
BODY_VOLUME = oc.volume_and_centroid(*oc.merge_vertices(BODY_VERTICES, BODY_FACES[BODY_LABELS != 3]))[0]


def part(name: str, variant: str, face: str, ring_label: str | None, role: str, x: float, removal) -> dict:
    return {"name": name, "file": f"fixators/{variant}/{name}.stl", "role": role, "face": face, "ring": ring_label,
            "world_transform": translation(x), "removal_direction": list(removal)}


@dataclass
class Folder:
    """The files of a correct two-brick output folder, as data: change them, then :meth:`write`."""

    plan: dict = field(default_factory=dict)
    placements: dict[int, dict] = field(default_factory=dict)
    meshes: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)   # part file → mesh (file frame)
    gcode: str = ""
    step_bricks: tuple = (("A", R_OUT, 0.0), ("B", R_OUT, L))
    habitat_bom: str = ""
    missing: list[str] = field(default_factory=list)

    @classmethod
    def correct(cls) -> Folder:
        folder = cls()
        steps = []
        for number, brick, x, held, cured, ports, variant in (
                (1, "A", 0, ["+x", "-x"], [], {"inlet": "-x#0", "inflation": "+x#0", "illumination": "+x#0"}, "v1"),
                (2, "B", 1, ["+x"], ["-x"], {"inlet": "+x#0", "inflation": "+x#0", "illumination": "+x#0"}, "v2")):
            steps.append({
                "step": number, "brick": brick, "position": [x, 0, 0], "rings": [ring("+x"), ring("-x")],
                "held_faces": held, "against_cured": cured,
                "cured_neighbours": [{"brick": "A", "position": [0, 0, 0], "face": "-x", "neighbour_face": "+x"}
                                     ] if cured else [],
                "ports": ports, "fixator": f"steps/{number:02d}-{brick}",
                "body": {"file": f"solutions/{brick}/solution.ply", "world_transform": translation(x * L)},
                "polymer_volume_mm3": BODY_VOLUME, "variant": variant})
        folder.plan = {"size_mm": L, "bricks": 2, "steps": steps, "rules": ["fewest variants"]}
        parts = {
            1: [part("ring_mx0", "v1", "-x", "-x#0", "ring (inlet)", 0.0, (-1, 0, 0)),
                part("ring_px0", "v1", "+x", "+x#0", "ring", 0.0, (1, 0, 0))],
            2: [part("ring_px0", "v2", "+x", "+x#0", "ring (inlet)", L, (1, 0, 0)),
                part("panel_py", "v2", "+y", None, "panel", L, (0, 1, 0))],
        }
        for step in steps:
            n = step["step"]
            folder.placements[n] = {
                "step": n, "brick": step["brick"], "position": step["position"], "size_mm": L,
                "variant": step["variant"], "variant_folder": f"fixators/{step['variant']}",
                "held_faces": list(step["held_faces"]), "against_cured": list(step["against_cured"]),
                "ports": dict(step["ports"]), "parts": parts[n], "checks": {"ok": True}}
        ring_mesh = tube(R_IN, 30.0, L / 2, L / 2 + 6)[:2]
        folder.meshes = {"fixators/v1/ring_px0.stl": ring_mesh,
                         "fixators/v1/ring_mx0.stl": tube(R_IN, 30.0, -L / 2 - 6, -L / 2)[:2],
                         "fixators/v2/ring_px0.stl": ring_mesh,
                         "fixators/v2/panel_py.stl": box((-L / 2, L / 2 + 1, -L / 2), (L / 2, L / 2 + 5, L / 2))}
        folder.gcode = "\n".join([
            "; LiquiFab process program, 2 step(s)", "G21 ; mm",
            "; ==== step 1: A ====", "; liquifab:step 1 A", "; liquifab:ports inlet=-x#0 inflation=+x#0 illumination=+x#0",
            "G1 E10 ; inject", "M760 P0 S50 ; puncture membrane -x#0", "M760 P1 S50 ; puncture membrane +x#0",
            "M400 ; step 1 done",
            "; ==== step 2: B ====", "; liquifab:step 2 B", "; liquifab:ports inlet=+x#0 inflation=+x#0 illumination=+x#0",
            "G1 E10 ; inject", "M760 P1 S50 ; puncture membrane +x#0", "M400 ; step 2 done", "; end of program", ""])
        folder.habitat_bom = ("variant,part,print,used_in_steps,steps\nv1,ring_mx0,1,1,1\nv1,ring_px0,1,1,1\n"
                              "v2,ring_px0,1,1,2\nv2,panel_py,1,1,2\n")
        return folder

    def step(self, n: int) -> dict:
        return self.plan["steps"][n - 1]

    def part(self, n: int, name: str) -> dict:
        return next(p for p in self.placements[n]["parts"] if p["name"] == name)

    def write(self, root: Path) -> Path:
        root.mkdir(parents=True, exist_ok=True)
        (root / "plan.json").write_text(json.dumps(self.plan, indent=1, sort_keys=True), encoding="utf-8")
        for step in self.plan["steps"]:
            solution = root / "solutions" / step["brick"]
            solution.mkdir(parents=True, exist_ok=True)
            (solution / "solution.ply").write_bytes(ply_bytes(BODY_VERTICES, BODY_FACES, BODY_LABELS))
            (solution / "solution.json").write_text(json.dumps({"converged": True, "volume_mm3": BODY_VOLUME}))
        for n, placement in self.placements.items():
            path = root / self.step(n)["fixator"] / "placement.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(placement, indent=1, sort_keys=True), encoding="utf-8")
            variant = root / placement["variant_folder"]
            variant.mkdir(parents=True, exist_ok=True)
            for name in ("fixator.step", "bom.md", "fixator.json"):
                (variant / name).write_text("stand-in\n")
            names = sorted(Path(f).stem for f in self.meshes if f.startswith(placement["variant_folder"] + "/"))
            write_documents(variant, placement["variant"], names)
        for file, (vertices, faces) in self.meshes.items():
            write_stl(root / file, vertices, faces)
        (root / "fixators" / "habitat-bom.csv").write_text(self.habitat_bom, encoding="utf-8")
        (root / "rig.gcode").write_text(self.gcode, encoding="utf-8")
        (root / "assembly.step").write_text(step_text(tuple(self.step_bricks)), encoding="utf-8")
        for name in self.missing:
            (root / name).unlink()
        return root


@pytest.fixture
def folder() -> Folder:
    return Folder.correct()


def problems_of(folder: Folder, tmp_path: Path) -> list[str]:
    return oc.check_output(folder.write(tmp_path / "out"))


def assert_reported(problems: list[str], *fragments: str) -> None:
    """Some problem contains every fragment (the messages name step, brick and part/face)."""
    assert any(all(f in p for f in fragments) for p in problems), "\n".join(["not reported:", *fragments, "got:", *problems])


# ------------------------------------------------------------------------------------------------ the correct folder


def test_correct_folder_passes(folder: Folder, tmp_path: Path) -> None:
    assert problems_of(folder, tmp_path) == []


def test_correct_folder_with_an_ascii_ply_passes(folder: Folder, tmp_path: Path) -> None:
    root = folder.write(tmp_path / "out")
    (root / "solutions/B/solution.ply").write_bytes(ply_bytes(BODY_VERTICES, BODY_FACES, BODY_LABELS, "ascii"))
    assert oc.check_output(root) == []


def test_panel_sliding_past_a_cured_body_is_not_a_collision(folder: Folder, tmp_path: Path) -> None:
    """B's +y panel pulled out along -x passes 16 mm above A's body; a block passing 1 mm above it too."""
    folder.part(2, "panel_py")["removal_direction"] = [-1, 0, 0]
    block = part("block_py", "v2", "+y", None, "panel", L, (-1, 0, 0))
    folder.placements[2]["parts"].append(block)
    folder.meshes[block["file"]] = box((-10, R_OUT + 1, -10), (10, R_OUT + 5, 10))
    folder.habitat_bom += "v2,block_py,1,1,2\n"
    assert problems_of(folder, tmp_path) == []


# ------------------------------------------------------------------------------------------------ 1. build order


def test_against_cured_not_matching_the_build_order(folder: Folder, tmp_path: Path) -> None:
    folder.step(1)["against_cured"] = ["+x"]
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 1 brick 'A'", "against_cured is [+x] but the build order gives []")


def test_swapped_build_order_is_caught(folder: Folder, tmp_path: Path) -> None:
    """B listed first but with A's cured face lists: every cured list contradicts the order."""
    a, b = folder.plan["steps"]
    a["step"], b["step"] = 2, 1
    folder.plan["steps"] = [b, a]
    problems = oc.check_build_order(oc.read_output(folder.write(tmp_path / "out"))[0])
    assert_reported(problems, "step 1 brick 'B'", "against_cured is [-x] but the build order gives []")
    assert_reported(problems, "step 2 brick 'A'", "build order gives [+x]")
    assert_reported(problems, "step 2 brick 'A'", "cured_neighbours misses 'B' (1,0,0) on +x / -x")


def test_cured_neighbours_inconsistent(folder: Folder, tmp_path: Path) -> None:
    folder.step(2)["cured_neighbours"][0]["position"] = [0, 1, 0]
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "lists 'A' (0,1,0)")
    assert_reported(problems, "step 2 brick 'B'", "misses 'A' (0,0,0) on -x / +x")


def test_shared_rings_must_coincide_mirrored(folder: Folder, tmp_path: Path) -> None:
    """A ring at (0, 4) on +x of A is the ring at (4, 0) on -x of B (u and v swapped); (0, 4) on B is wrong."""
    folder.step(1)["rings"][0]["center"] = [0.0, 4.0]
    folder.step(2)["rings"][1]["center"] = [4.0, 0.0]
    out = oc.read_output(folder.write(tmp_path / "good"))[0]
    assert oc.check_build_order(out) == []
    folder.step(2)["rings"][1]["center"] = [0.0, 4.0]
    problems = oc.check_build_order(oc.read_output(folder.write(tmp_path / "bad"))[0])
    assert_reported(problems, "bricks 'A' (0,0,0) +x and 'B' (1,0,0) -x", "ring +x#0 of 'A' at (0, 4)",
                    "expected on -x at (4, 0)")


def test_shared_ring_radius_mismatch(folder: Folder, tmp_path: Path) -> None:
    folder.step(2)["rings"][1]["r_out"] = R_OUT + 0.02
    problems = oc.check_build_order(oc.read_output(folder.write(tmp_path / "out"))[0])
    assert_reported(problems, "'B' (1,0,0) -x", "no matching ring")


def test_brick_not_attached_through_rings(folder: Folder, tmp_path: Path) -> None:
    """B without its -x ring (and A without +x): they touch on bare faces only."""
    folder.step(1)["rings"] = [ring("-x")]
    folder.step(2)["rings"] = [ring("+x")]
    problems = oc.check_build_order(oc.read_output(folder.write(tmp_path / "out"))[0])
    assert_reported(problems, "step 2 brick 'B'", "touches no earlier brick through a face where both have rings")


def test_face_frames_are_right_handed_and_mirror_on_shared_faces() -> None:
    for face, (normal, u, v) in oc.FACE_FRAMES.items():
        assert tuple(np.cross(u, v)) == normal, face
        other = oc.OPPOSITE[face]
        here = oc.face_point(face, (3.0, 7.0), L)
        there = np.array(normal, float) * L + oc.face_point(other, (7.0, 3.0), L)
        assert np.allclose(here, there), face


# ------------------------------------------------------------------------------------------------ 2. held faces, ports


def test_port_on_a_face_against_a_cured_brick(folder: Folder, tmp_path: Path) -> None:
    folder.step(2)["ports"]["inlet"] = "-x#0"
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "inlet port -x#0 is on -x, against cured brick 'A'")


def test_held_face_against_a_cured_brick(folder: Folder, tmp_path: Path) -> None:
    folder.step(2)["held_faces"] = ["+x", "-x"]
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "held_faces is [+x, -x] but", "are [+x]")


def test_port_that_is_not_a_ring(folder: Folder, tmp_path: Path) -> None:
    folder.step(1)["ports"]["illumination"] = "+z#0"
    problems = oc.check_held_faces_and_ports(oc.read_output(folder.write(tmp_path / "out"))[0])
    assert_reported(problems, "step 1 brick 'A'", "illumination port '+z#0' is not a ring of the brick")


def test_port_facing_an_enclosed_cell(tmp_path: Path) -> None:
    """A ring of bricks around (1,1,0) in a 3×3×1 layer, then lids above and below: the last lid's inlet (+z)
    faces the closed cavity."""
    layer = [(i, j, 0) for i in range(3) for j in range(3) if (i, j) != (1, 1)]
    lids = [(1, 1, 1), (1, 1, -1)]
    positions = layer + lids
    answers = oc.reachable_from_outside(positions, [[(1, 1, 0)] for _ in positions])
    assert [a[0] for a in answers] == [True] * (len(positions) - 1) + [False]
    assert oc.reachable_from_outside([(0, 0, 0)], [[(1, 0, 0), (0, 0, 0)]]) == [[True, False]]
    # the same through check_held_faces_and_ports: the last lid (below the cavity) has its inlet on +z
    steps = []
    for n, p in enumerate(positions, start=1):
        steps.append({"step": n, "brick": f"b{n}", "position": list(p), "rings": [ring("-z"), ring("+z")],
                      "held_faces": [], "against_cured": [], "cured_neighbours": [], "fixator": None, "body": None,
                      "ports": {"inlet": "+z#0", "inflation": "+z#0", "illumination": "-z#0"}})
    (tmp_path / "plan.json").write_text(json.dumps({"size_mm": L, "bricks": len(steps), "steps": steps}))
    out = oc.read_output(tmp_path)[0]
    for step in out.steps:
        step.held_faces = sorted(out.free_faces(step))
    problems = oc.check_held_faces_and_ports(out)
    assert_reported(problems, f"step {len(steps)} brick 'b{len(steps)}'", "inlet port +z#0 on +z faces cell (1,1,0)",
                    "enclosed")
    assert len([p for p in problems if "enclosed" in p]) == 1, problems


# ------------------------------------------------------------------------------------------------ 3. fixators


def test_part_on_a_face_against_a_cured_brick(folder: Folder, tmp_path: Path) -> None:
    stray = part("ring_mx0", "v2", "-x", "-x#0", "ring", L, (-1, 0, 0))
    stray["world_transform"] = translation(L + 200)   # far away: only the face is wrong
    folder.placements[2]["parts"].append(stray)
    folder.meshes[stray["file"]] = tube(R_IN, 30.0, -L / 2 - 6, -L / 2)[:2]
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "part 'ring_mx0'", "sits on -x, which is against cured brick 'A'")
    assert_reported(problems, "step 2 brick 'B'", "part 'ring_mx0'", "holds ring -x#0 on -x, which is not a held face")


def test_held_ring_without_ring_part(folder: Folder, tmp_path: Path) -> None:
    folder.placements[1]["parts"] = [p for p in folder.placements[1]["parts"] if p["name"] != "ring_px0"]
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 1 brick 'A'", "held ring +x#0 on +x has no ring part")


def test_part_moved_into_a_cured_body(folder: Folder, tmp_path: Path) -> None:
    folder.part(2, "ring_px0")["world_transform"] = translation(-L / 2 - 3)   # world x -3…3: through A's tube wall
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "part 'ring_px0'", "overlaps the cured body of 'A'")


def test_part_blocked_along_its_removal_direction(folder: Folder, tmp_path: Path) -> None:
    folder.part(2, "ring_px0")["removal_direction"] = [-1, 0, 0]
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "part 'ring_px0'", "cannot be removed along [-1.0, 0.0, 0.0]",
                    "hits the cured body of 'A'")


def test_part_grazing_a_cured_body_on_its_way_out(folder: Folder, tmp_path: Path) -> None:
    """A block whose path dips 1 mm into the top of A's tube (r_out 25): the sweep finds it."""
    block = part("block_py", "v2", "+y", None, "panel", L, (-1, 0, 0))
    folder.placements[2]["parts"].append(block)
    folder.meshes[block["file"]] = box((-10, R_OUT - 1, -10), (10, R_OUT + 3, 10))
    folder.habitat_bom += "v2,block_py,1,1,2\n"
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "part 'block_py'", "cannot be removed", "'A'")


def test_placement_facts_differ_from_the_plan(folder: Folder, tmp_path: Path) -> None:
    folder.placements[2]["ports"] = {"inlet": "+x#0", "inflation": "+x#0", "illumination": "-x#0"}
    folder.placements[2]["position"] = [2, 0, 0]
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "placement.json: ports is")
    assert_reported(problems, "step 2 brick 'B'", "placement.json: position is [2, 0, 0] but plan.json says [1, 0, 0]")


def test_missing_part_files_and_placement(folder: Folder, tmp_path: Path) -> None:
    folder.missing = ["fixators/v2/panel_py.stl", "fixators/v1/ring_mx0.3mf", "steps/01-A/placement.json"]
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "part 'panel_py'", "fixators/v2/panel_py.stl", "missing")
    assert_reported(problems, "step 1 brick 'A'", "steps/01-A/placement.json: missing")
    assert_reported(problems, "step 1 brick 'A'", "not checked")


def test_habitat_bom_must_list_the_parts(folder: Folder, tmp_path: Path) -> None:
    folder.habitat_bom = "variant,part,print,used_in_steps,steps\nv1,ring_mx0,1,1,1\nv1,ring_px0,1,2,1\nv2,ring_px0,1,1,1\n"
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "habitat-bom.csv", "'v2' part 'panel_py'", "no row")
    assert_reported(problems, "habitat-bom.csv", "'v1' part 'ring_px0'", "used_in_steps = 2, but 1 steps use it")
    assert_reported(problems, "habitat-bom.csv", "'v2' part 'ring_px0'", "steps = '1', but steps [2] use it")


# ------------------------------------------------------------------------------------------------ bodies


def test_body_placed_in_the_wrong_cell(folder: Folder, tmp_path: Path) -> None:
    folder.step(2)["body"]["world_transform"] = translation(L, 5.0)
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "wetted body vertices lie on no ring annulus")
    assert_reported(problems, "step 2 brick 'B'", "assembly.step: 'B' has its centroid", "5.00 mm from the solved body's")
    folder.step(2)["body"]["world_transform"] = translation(L, 60.0)
    problems = problems_of(folder, tmp_path / "far")
    assert_reported(problems, "step 2 brick 'B'", "ring +x#0", "not wetted on its annulus")
    assert_reported(problems, "step 2 brick 'B'", "ring -x#0", "not wetted on its annulus")


def test_body_overlapping_a_cured_body_and_wrong_volumes(folder: Folder, tmp_path: Path) -> None:
    folder.step(2)["body"]["world_transform"] = translation(L - 10)
    folder.step(2)["polymer_volume_mm3"] = BODY_VOLUME * 1.05
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "body overlaps the cured body of 'A'")
    assert_reported(problems, "step 2 brick 'B'", "polymer_volume_mm3 is")


def test_read_ply_formats_agree(tmp_path: Path) -> None:
    for fmt in ("binary_little_endian", "binary_big_endian", "ascii"):
        path = tmp_path / f"{fmt}.ply"
        path.write_bytes(ply_bytes(BODY_VERTICES, BODY_FACES, BODY_LABELS, fmt))
        vertices, faces, labels = oc.ply_triangles(path)
        assert np.array_equal(vertices, BODY_VERTICES) and np.array_equal(faces, BODY_FACES), fmt
        assert np.array_equal(labels, BODY_LABELS), fmt


# ------------------------------------------------------------------------------------------------ 4. rig


def test_rig_punctures_a_ring_against_a_cured_brick(folder: Folder, tmp_path: Path) -> None:
    folder.gcode = folder.gcode.replace("M400 ; step 2 done", "M760 P0 S50 ; puncture membrane -x#0\nM400 ; step 2 done")
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "rig.gcode line", "punctures ring -x#0 on -x, which is against cured brick 'A'")


@pytest.mark.parametrize("role, verb", [("inlet", "injects through"), ("inflation", "inflates through")])
def test_rig_injects_or_inflates_through_a_cured_ring(folder: Folder, tmp_path: Path, role: str, verb: str) -> None:
    folder.gcode = folder.gcode.replace("; liquifab:ports inlet=+x#0 inflation=+x#0",
                                        "; liquifab:ports " + ("inlet=-x#0 inflation=+x#0" if role == "inlet"
                                                               else "inlet=+x#0 inflation=-x#0"))
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", f"{verb} ring -x#0 on -x, which is against cured brick 'A'")
    assert_reported(problems, "step 2 brick 'B'", "rig ports", "differ from plan.json's")


def test_rig_ports_differ_from_the_plan(folder: Folder, tmp_path: Path) -> None:
    folder.gcode = folder.gcode.replace("inlet=-x#0 inflation=+x#0", "inlet=+x#0 inflation=-x#0")
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 1 brick 'A'", "rig ports {'inlet': '+x#0', 'inflation': '-x#0'")
    assert not [p for p in problems if "step 2" in p], problems


def test_rig_sections_out_of_order_and_missing_ports(folder: Folder, tmp_path: Path) -> None:
    text = folder.gcode
    first, second = text.index("; ==== step 1"), text.index("; ==== step 2")
    end = text.index("; end of program")
    folder.gcode = text[:first] + text[second:end] + text[first:second] + text[end:]
    folder.gcode = folder.gcode.replace("; liquifab:ports inlet=+x#0 inflation=+x#0 illumination=+x#0\n", "")
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "rig.gcode: sections for steps [2, 1], but plan.json has steps [1, 2]")
    assert_reported(problems, "step 2 brick 'B'", "0 '; liquifab:ports' lines")


def test_rig_punctures_a_ring_the_brick_lacks(folder: Folder, tmp_path: Path) -> None:
    folder.gcode = folder.gcode.replace("M400 ; step 1 done", "M760 P4 S50 ; puncture membrane +z#0\nM400 ; step 1 done")
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 1 brick 'A'", "punctures ring '+z#0', which the brick does not have")


# ------------------------------------------------------------------------------------------------ 5. assembly.step


def test_step_missing_a_brick(folder: Folder, tmp_path: Path) -> None:
    folder.step_bricks = (("A", R_OUT, 0.0),)
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "assembly.step has no solid named 'B'")


def test_step_duplicate_names(folder: Folder, tmp_path: Path) -> None:
    folder.step_bricks = (("A", R_OUT, 0.0), ("A", R_OUT, L), ("B", R_OUT, L))
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "assembly.step: the name 'A' is used by 2 solids")


def test_step_volume_off_by_more_than_one_percent(folder: Folder, tmp_path: Path) -> None:
    folder.step_bricks = (("A", R_OUT, 0.0), ("B", R_OUT + 0.3, L))    # +3 % wall area
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "assembly.step: 'B' has volume", "% off solutions/B/solution.json")
    assert not [p for p in problems if "'A'" in p and "volume" in p], problems


def test_step_brick_at_the_wrong_place_and_unknown_solid(folder: Folder, tmp_path: Path) -> None:
    folder.step_bricks = (("A", R_OUT, 0.0), ("B", R_OUT, L + 2.0), ("C", R_OUT, 2 * L), ("step2-B-fixator0", R_OUT, 3 * L))
    problems = problems_of(folder, tmp_path)
    assert_reported(problems, "step 2 brick 'B'", "centroid", "2.00 mm from the solved body's")
    assert_reported(problems, "assembly.step: solid 'C' is not a brick of plan.json")
    assert not [p for p in problems if "fixator0" in p], problems


# ------------------------------------------------------------------------------------------------ 6. documents


def test_corrupted_copy_of_the_documents_fails_with_clear_messages(folder: Folder, tmp_path: Path) -> None:
    """A copy of the correct folder with one thing broken per document: a missing SVG, a title block naming the
    wrong part number, a PDF page short, a 3MF under another name, instructions.md missing a part number and linking a
    missing picture. Each is reported naming the variant folder, the file and what is wrong; the original passes."""
    import shutil

    root = folder.write(tmp_path / "out")
    assert oc.check_documents(oc.read_output(root)[0]) == []
    copy = tmp_path / "corrupted"
    shutil.copytree(root, copy)
    v1, v2 = copy / "fixators/v1", copy / "fixators/v2"
    (v2 / "drawings/panel_py.svg").unlink()
    (v1 / "drawings/ring_px0.dxf").write_bytes(dxf_bytes({"PART NUMBER": "LF-v1-RPX9", "PART": "ring_px0",
                                                          "REVISION": "A", "SHEET": "2 of 2"}))
    (v1 / "drawings/drawings.pdf").write_bytes(pdf_bytes(1))
    (v1 / "ring_mx0.3mf").write_bytes(tmf_bytes("ring_mx1", "LF-v1-RMX0; ring; PETG"))
    text = (v2 / "instructions.md").read_text(encoding="utf-8").replace("LF-v2-PPY", "LF-v2-P??")
    (v2 / "instructions.md").write_text(text + "\n![demolding](demolding.png)\n", encoding="utf-8")
    (v1 / "exploded.png").write_bytes(b"GIF89a")
    problems = oc.check_output(copy)
    assert_reported(problems, "fixators/v2", "part 'panel_py' (LF-v2-PPY)", "drawings/panel_py.svg is missing")
    assert_reported(problems, "fixators/v1", "drawings/ring_px0.dxf", "title block PART NUMBER is 'LF-v1-RPX9'",
                    "bom.csv says 'LF-v1-RPX0'")
    assert_reported(problems, "fixators/v1", "drawings/drawings.pdf has 1 pages but bom.csv lists 2 printed parts")
    assert_reported(problems, "fixators/v1", "ring_mx0.3mf", "'ring_mx1'")
    assert_reported(problems, "fixators/v2", "instructions.md does not name part 'panel_py' (LF-v2-PPY)")
    assert_reported(problems, "fixators/v2", "instructions.md links picture 'demolding.png', which is missing")
    assert_reported(problems, "fixators/v1", "instructions.md links picture 'exploded.png', which is not a PNG")
    assert len([p for p in problems if "fixators/v" in p]) == 7, problems


def test_documents_of_a_one_brick_folder_and_a_missing_bom() -> None:
    """check_fixator_documents works on any fixator folder; without bom.csv it says what it could not check."""
    problems = oc.check_fixator_documents(Path("/nonexistent-liquifab-fixator"), "out")
    assert problems == ["out: bom.csv: missing", "out: documents: not checked: bom.csv is missing"]


# ------------------------------------------------------------------------------------------------ missing files


def test_missing_files_are_problems_and_their_checks_say_not_checked(folder: Folder, tmp_path: Path) -> None:
    folder.missing = ["rig.gcode", "assembly.step", "fixators/habitat-bom.csv", "solutions/B/solution.ply"]
    problems = problems_of(folder, tmp_path)
    for fragment in ("rig.gcode: missing", "rig: not checked", "assembly.step: missing", "assembly.step: not checked",
                     "fixators/habitat-bom.csv: missing", "step 2 brick 'B': body file solutions/B/solution.ply is missing"):
        assert_reported(problems, fragment)
    folder.missing = ["solutions/A/solution.ply"]
    problems = problems_of(folder, tmp_path / "no-body")
    assert_reported(problems, "step 1 brick 'A'", "centroid: not checked")
    assert_reported(problems, "step 2 brick 'B'", "part 'ring_px0'", "collision with 'A' not checked")


def test_no_plan() -> None:
    problems = oc.check_output(Path("/nonexistent-liquifab-output"))
    assert problems == ["plan.json: missing", "everything: not checked: plan.json is missing"]


def test_the_checker_imports_no_product_package() -> None:
    source = Path(oc.__file__).read_text(encoding="utf-8")
    for package in ("bricks", "solver", "fixators", "assembly", "firmware_cfg", "liquifab"):
        assert f"import {package}" not in source and f"from {package}" not in source, package


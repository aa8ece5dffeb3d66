"""Print orientation of every printed part: on the bed, support-free by design, no pinning face down; the STL,
3MF and fixator.json agree with the model; PrusaSlicer (when installed) slices every part with < 3 % support."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import trimesh

from bricks import BrickSpec, Ring
from fixators import FixatorConfig
from fixators.build import PRINT_POSE_DIGITS
from fixators.slicer import MAX_SUPPORT_FRACTION, slicer_path
from fixators.testing import standin_liquid

MAX_BRIDGE_SPAN_MM = 4.0
"""Widest downward-facing patch steeper than the printer's overhang limit a part may keep above the first layer
(its shorter extent): the flat end of a Luer bore (Ø 3.8 mm) and the ~1 mm flats of truncated teardrops — short
bridges a slicer prints without support (PrusaSlicer confirms it below)."""
FIRST_LAYER_MM = 0.05
"""Facets lower than this lie on the bed."""


def reference_spec() -> BrickSpec:
    """The paper's prototype: an 80 mm cube, six rings r_in 20, r_out 25 mm."""
    faces = ("+x", "-x", "+y", "-y", "+z", "-z")
    return BrickSpec(size=80.0, volume=60000.0, rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in faces])


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    import fixators

    spec = reference_spec()
    fixator = fixators.build_fixator(spec, standin_liquid(spec))
    folder = tmp_path_factory.mktemp("print")
    fixators.write_outputs(folder, fixator)
    return spec, fixator, folder


def _overhangs(mesh: trimesh.Trimesh, max_overhang_deg: float) -> np.ndarray:
    down = -mesh.face_normals[:, 2]
    steep = down > np.cos(np.radians(max_overhang_deg)) + 1e-6
    return np.flatnonzero(steep & (mesh.triangles_center[:, 2] > FIRST_LAYER_MM))


def _overhang_area(mesh: trimesh.Trimesh, max_overhang_deg: float) -> float:
    return float(mesh.area_faces[_overhangs(mesh, max_overhang_deg)].sum())


def _widest_bridge(mesh: trimesh.Trimesh, max_overhang_deg: float) -> float:
    """The largest hydraulic diameter (4 × area / perimeter: a disc's diameter, twice a strip's width, an annulus's
    width) of the connected overhanging patches, mm."""
    faces = _overhangs(mesh, max_overhang_deg)
    widest = 0.0
    for group in trimesh.graph.connected_components(mesh.face_adjacency, nodes=faces):
        group = np.asarray(sorted(group))
        edges = np.sort(mesh.faces[group][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        unique, counts = np.unique(edges, axis=0, return_counts=True)
        boundary = unique[counts == 1]
        perimeter = np.linalg.norm(mesh.vertices[boundary[:, 0]] - mesh.vertices[boundary[:, 1]], axis=1).sum()
        widest = max(widest, 4.0 * float(mesh.area_faces[group].sum()) / max(float(perimeter), 1e-9))
    return widest


def test_every_part_lies_on_the_bed_support_free(built):
    _, fixator, _ = built
    for part in fixator.printed_parts:
        matrix = np.array(part.print_to_frame)
        assert np.allclose(matrix[:3, :3] @ matrix[:3, :3].T, np.eye(3)) and np.linalg.det(matrix[:3, :3]) == pytest.approx(1)
        mesh = part.print_mesh()
        lo, hi = mesh.bounds
        pose_digits = 10.0 ** -PRINT_POSE_DIGITS  # the pose is rounded to this
        assert lo[2] == pytest.approx(0.0, abs=pose_digits), part.name
        assert (lo[:2] + hi[:2]) / 2 == pytest.approx([0.0, 0.0], abs=pose_digits), part.name
        on_bed = mesh.area_faces[(mesh.triangles_center[:, 2] < FIRST_LAYER_MM) & (mesh.face_normals[:, 2] < -0.99)].sum()
        assert on_bed > 100.0, (part.name, on_bed)  # a real footprint, not an edge or a point
        assert _widest_bridge(mesh, 45.0) < MAX_BRIDGE_SPAN_MM, (part.name, _widest_bridge(mesh, 45.0))


def test_the_old_assembly_pose_would_need_support(built):
    """The measure above is not blind: the assembly pose of a side panel and of a ring overhangs a lot."""
    _, fixator, _ = built
    for name in ("panel_px", "ring_pz0"):
        mesh = fixator.part(name).mesh.copy()
        mesh.apply_translation([0, 0, -mesh.bounds[0][2]])
        assert _widest_bridge(mesh, 45.0) > MAX_BRIDGE_SPAN_MM, name


def test_pinning_face_is_the_top_layer_of_every_ring(built):
    _, fixator, _ = built
    for part in fixator.printed_parts:
        if not part.role.startswith("ring"):
            continue
        ring = next(r for r in _layout_rings(built) if r.label == part.ring)
        to_print = np.linalg.inv(np.array(part.print_to_frame))
        centre = to_print @ np.r_[ring.geo.center, 1.0]
        mesh = part.print_mesh()
        # the wetted annulus is the top layer
        assert centre[2] == pytest.approx(mesh.bounds[1][2], abs=10.0 ** -PRINT_POSE_DIGITS), part.name
        assert centre[2] > 10.0


def _layout_rings(built):
    from fixators import PrinterConfig
    from fixators.layout import plan_layout

    return plan_layout(built[0], PrinterConfig().settings(), FixatorConfig()).rings


def test_stl_3mf_and_json_carry_the_print_pose(built):
    import lib3mf

    _, fixator, folder = built
    report = json.loads((folder / "fixator.json").read_text())
    wrapper = lib3mf.get_wrapper()
    for part in fixator.printed_parts:
        stl = trimesh.load(folder / f"{part.name}.stl")
        assert stl.bounds[0][2] == pytest.approx(0.0, abs=1e-4)
        pose = np.array(report["parts"][part.name]["print_to_frame"])
        assert np.array_equal(pose, np.array(part.print_to_frame))
        # the file mapped by its pose is the part in the fixator frame
        back = trimesh.transformations.transform_points(stl.vertices, pose)
        assert back.min(axis=0) == pytest.approx(part.mesh.bounds[0], abs=1e-3)
        assert back.max(axis=0) == pytest.approx(part.mesh.bounds[1], abs=1e-3)
        model = wrapper.CreateModel()
        model.QueryReader("3mf").ReadFromFile(str(folder / f"{part.name}.3mf"))
        items = model.GetBuildItems()
        assert items.MoveNext()
        transform = items.GetCurrent().GetObjectTransform()
        assert (transform.Fields[3][0], transform.Fields[3][1], transform.Fields[3][2]) == pytest.approx((110.0, 110.0, 0.0))
        objects = model.GetMeshObjects()
        assert objects.MoveNext() and objects.GetCurrentMeshObject().GetName() == part.name
        with zipfile.ZipFile(folder / f"{part.name}.3mf") as archive:
            text = archive.read("3D/3dmodel.model").decode()
        assert f'<base name="{part.material}"' in text


@pytest.mark.slow
@pytest.mark.skipif(slicer_path() is None, reason="prusa-slicer is not installed (.ci/run installs it)")
def test_prusaslicer_slices_every_reference_part_support_free(built):
    """The independent check: PrusaSlicer's CLI slices every part's 3MF where it is placed (no re-arranging), and
    auto-support adds < 3 % filament; the times and grams go into the BOM."""
    from fixators import PrinterConfig
    from fixators.slicer import slice_fixator

    _, fixator, _ = built
    sliced = slice_fixator(fixator, PrinterConfig().settings())
    assert sliced.checks.problems == ()
    results = sliced.settings["slicer"]
    assert set(results) == {p.name for p in fixator.printed_parts}
    for name, r in results.items():
        assert r["support_fraction"] < MAX_SUPPORT_FRACTION, (name, r)
        volume = fixator.checks.parts[[p.name for p in fixator.checks.parts].index(name)].volume_mm3
        # PETG 1.27 g/cm³; 3 perimeters and 20 % infill put between 30 % and 100 % of the solid volume into filament
        assert 0.3 * volume * 1.27e-3 < r["filament_g"] < 1.0 * volume * 1.27e-3 + 1.0, (name, r, volume)
        assert r["print_time_s"] > 60
    rows = {r.part: r for r in sliced.bom if r.kind == "printed"}
    assert all(rows[n].filament_g == pytest.approx(results[n]["filament_g"]) for n in results)
    assert all(rows[n].print_time_h == pytest.approx(results[n]["print_time_s"] / 3600, abs=1e-3) for n in results)

"""Meshes as exact B-rep solids (fixators.brep), assembly.step with one product per brick, build-order.png."""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest
import trimesh

from assembly.picture import write_build_order_png
from assembly.step_export import read_step_shapes, read_step_solids, write_assembly_step
from fixators.brep import clean_mesh, mesh_solid, solid_is_valid

REL = 1e-6


def _volume_and_centre(shape) -> tuple[float, np.ndarray]:
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    properties = GProp_GProps()
    BRepGProp.VolumeProperties_s(shape, properties)
    c = properties.CentreOfMass()
    return properties.Mass(), np.array([c.X(), c.Y(), c.Z()])


def _with_degenerate_triangles(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """The mesh with a cap (a vertex in the middle of an edge, three collinear corners) and a needle (a vertex on
    top of a corner): still closed and consistently oriented, same volume, two zero-area triangles each."""
    V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)

    def split(V, F, f, point):
        a, b, c = F[f]
        V = np.vstack([V, point])
        m = len(V) - 1
        # (a, b, c) → (a, m, c) + (m, b, c); the neighbour keeps (b, a, ·), so (a, b, m) closes the gap: zero area
        return V, np.vstack([np.delete(F, f, axis=0), [[a, m, c], [m, b, c], [a, b, m]]])

    V, F = split(V, F, 0, (V[F[0, 0]] + V[F[0, 1]]) / 2)   # cap
    V, F = split(V, F, 7, V[F[7, 0]].copy())                # needle: m on a
    return V, F


def test_mesh_solid_icosphere_either_orientation():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=12.0)
    for faces in (sphere.faces, sphere.faces[:, ::-1]):
        solid = mesh_solid(sphere.vertices, faces)
        assert solid_is_valid(solid)
        assert len(solid.faces()) == len(sphere.faces) and len(solid.shells()) == 1
        assert solid.volume == pytest.approx(sphere.volume, rel=REL) and solid.volume > 0


def test_mesh_solid_torus():
    torus = trimesh.creation.torus(major_radius=20.0, minor_radius=6.0, major_sections=32, minor_sections=16)
    assert torus.is_watertight
    solid = mesh_solid(torus.vertices, torus.faces)
    assert solid_is_valid(solid)
    assert solid.volume == pytest.approx(torus.volume, rel=REL)
    assert len(solid.edges()) == len(torus.edges_unique)  # every mesh edge once, shared by its two faces


def test_mesh_solid_drops_degenerate_triangles():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    V, F = _with_degenerate_triangles(sphere)
    broken = trimesh.Trimesh(V, F, process=False)
    assert broken.is_watertight and (broken.area_faces < 1e-12).sum() == 3
    solid = mesh_solid(V, F)
    assert solid_is_valid(solid)
    assert solid.volume == pytest.approx(sphere.volume, rel=REL)
    V2, F2 = clean_mesh(V, F)
    assert len(F2) == len(F) - 2 and (trimesh.Trimesh(V2, F2, process=False).area_faces > 1e-6).all()


def test_mesh_solid_soup_cavity_and_errors():
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    soup = sphere.triangles.reshape(-1, 3)  # every triangle with its own three vertices: merged back
    assert mesh_solid(soup, np.arange(len(soup)).reshape(-1, 3)).volume == pytest.approx(sphere.volume, rel=REL)
    n = len(sphere.vertices)  # plus a floating two-sided triangle (a zero-volume fin): dropped
    finned = np.vstack([sphere.vertices, [[30.0, 0, 0], [31.0, 0, 0], [30.0, 1.0, 0]]])
    fin = np.vstack([sphere.faces, [[n, n + 1, n + 2], [n, n + 2, n + 1]]])
    assert clean_mesh(finned, fin)[1].shape == sphere.faces.shape
    assert solid_is_valid(mesh_solid(finned, fin))
    inner = trimesh.creation.icosphere(subdivisions=1, radius=4.0)
    inner.invert()
    hollow = trimesh.util.concatenate([sphere, inner])
    solid = mesh_solid(hollow.vertices, hollow.faces)
    assert solid_is_valid(solid) and len(solid.shells()) == 2
    assert solid.volume == pytest.approx(sphere.volume + inner.volume, rel=REL)
    with pytest.raises(ValueError, match="not closed"):
        mesh_solid(sphere.vertices, sphere.faces[1:])
    two = trimesh.util.concatenate([sphere, sphere.copy().apply_translation((30.0, 0, 0))])
    with pytest.raises(ValueError, match="separate bodies"):
        mesh_solid(two.vertices, two.faces)


def test_step_one_product_per_brick_read_back(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    offsets = {"a": (0.0, 0.0, 0.0), "b": (80.0, 0.0, 0.0), "c": (0.0, 80.0, 160.0)}
    bodies = [(name, sphere.vertices + offset, sphere.faces) for name, offset in offsets.items()]
    path = write_assembly_step(tmp_path / "assembly.step", bodies)
    first = path.read_bytes()
    solids = read_step_solids(path)
    assert [name for name, _, _ in solids] == ["a", "b", "c"]
    for _, volume, valid in solids:
        assert valid and volume == pytest.approx(sphere.volume, rel=REL)
    for name, shape in read_step_shapes(path):
        volume, centre = _volume_and_centre(shape)
        assert centre == pytest.approx(np.array(offsets[name]), abs=1e-6)
    products = re.findall(rb"PRODUCT\('([^']*)'", first)
    assert sorted(products) == [b"a", b"assembly", b"b", b"c"]
    assert b"2000-01-01T00:00:00" in first
    assert write_assembly_step(path, bodies).read_bytes() == first  # same input, same bytes (same process)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["assembly.step"]  # no temporary file left


def test_step_equal_bricks_of_a_floor_stay_separate(tmp_path):
    cube = trimesh.creation.box(extents=(60.0, 60.0, 60.0))
    cells = list(itertools.product(range(3), range(3)))
    bodies = [(f"b_{i}_{j}_0", cube.vertices + (80.0 * i, 80.0 * j, 0.0), cube.faces) for i, j in cells]
    solids = read_step_solids(write_assembly_step(tmp_path / "floor.step", bodies))
    assert [name for name, _, _ in solids] == [name for name, _, _ in bodies]
    assert all(valid and volume == pytest.approx(60.0 ** 3, rel=REL) for _, volume, valid in solids)


def test_step_extra_solids_get_their_own_products(tmp_path):
    import build123d as bd

    cube = trimesh.creation.box(extents=(10.0, 10.0, 10.0))
    part = bd.Box(4, 4, 4).moved(bd.Location((0, 0, 40)))
    part.color = bd.Color(0.9, 0.5, 0.1)
    moved = part.moved(bd.Location((20, 0, 0)))  # the same geometry at another place
    ring = bd.Cylinder(6, 2) - bd.Cylinder(4, 2)
    extra = [("step1-a-plate", part), ("step2-b-plate", moved), ("step2-b-ring", ring)]
    path = write_assembly_step(tmp_path / "a.step", [("a", cube.vertices, cube.faces)], extra=extra)
    assert part.label != "step1-a-plate" and part.parent is None  # the caller's shape is left alone
    shapes = dict(read_step_shapes(path))
    assert list(shapes) == ["a", "step1-a-plate", "step2-b-plate", "step2-b-ring"]
    assert _volume_and_centre(shapes["step2-b-plate"])[1] == pytest.approx([20.0, 0.0, 40.0], abs=1e-6)
    assert all(valid for _, _, valid in read_step_solids(path))
    assert _volume_and_centre(shapes["step2-b-ring"])[0] == pytest.approx(np.pi * (36 - 16) * 2, rel=1e-6)
    assert write_assembly_step(tmp_path / "b.step", [("a", cube.vertices, cube.faces)], extra=extra).read_bytes() \
        == path.read_bytes()


def test_step_rejects_duplicate_names_and_keeps_the_old_file(tmp_path):
    import build123d as bd

    cube = trimesh.creation.box(extents=(10.0, 10.0, 10.0))
    path = write_assembly_step(tmp_path / "a.step", [("a", cube.vertices, cube.faces)])
    before = path.read_bytes()
    with pytest.raises(ValueError, match="'a' is used twice"):
        write_assembly_step(path, [("a", cube.vertices, cube.faces), ("a", cube.vertices + 20.0, cube.faces)])
    with pytest.raises(ValueError, match="used twice"):
        write_assembly_step(path, [("a", cube.vertices, cube.faces)], extra=[("a", bd.Box(1, 1, 1))])
    with pytest.raises(ValueError, match="body 'b'.*not closed"):
        write_assembly_step(path, [("a", cube.vertices, cube.faces), ("b", cube.vertices, cube.faces[1:])])
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.step"]


@pytest.fixture(scope="module")
def solved():
    from bricks import BrickSpec, Face, Ring
    from liquifab.solving import solve_brick
    from solver.settings import SolverSettings

    rings = [Ring(face=f, r_in=20.0, r_out=25.0) for f in Face]
    return solve_brick(BrickSpec(size=80.0, volume=60000.0, rings=rings), SolverSettings(edge_length_mm=8.0, tolerance=1e-2))


def test_solved_body_exact_in_step_and_fixator_reference(tmp_path, solved):
    from fixators.build import liquid_solid

    V, F = solved.vertices, solved.liquid_faces
    reference = liquid_solid(solved)
    assert solid_is_valid(reference) and len(reference.faces()) == len(F)  # nothing decimated
    assert reference.volume == pytest.approx(solved.volume, rel=REL)
    offset = np.array([80.0, -160.0, 240.0])
    path = write_assembly_step(tmp_path / "assembly.step", [("b_1_-2_3", V + offset, F)])
    [(name, volume, valid)] = read_step_solids(path)
    assert name == "b_1_-2_3" and valid and volume == pytest.approx(solved.volume, rel=REL)


def _grid(nx: int, ny: int, nz: int) -> list[tuple[int, str, tuple[int, int, int]]]:
    cells = itertools.product(range(nz), range(ny), range(nx))
    return [(n + 1, f"b_{i}_{j}_{k}", (i, j, k)) for n, (k, j, i) in enumerate(cells)]


def test_build_order_png_tower_is_deterministic(tmp_path):
    steps = _grid(1, 1, 3)
    first = write_build_order_png(tmp_path / "a.png", steps, 80.0).read_bytes()
    assert first.startswith(b"\x89PNG") and write_build_order_png(tmp_path / "b.png", steps, 80.0).read_bytes() == first
    assert b"Software" not in first and sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.png"]


def test_build_order_png_large_and_tall(tmp_path):
    path = write_build_order_png(tmp_path / "grid.png", _grid(10, 10, 10), 80.0)
    assert path.read_bytes().startswith(b"\x89PNG") and path.stat().st_size > 10_000
    tall = [(n, b, (i, j, k)) for n, b, (i, j, k) in _grid(1, 2, 15)]  # more layers than panels: a note, no error
    assert write_build_order_png(tmp_path / "tall.png", tall, 60.0).stat().st_size > 10_000
    with pytest.raises(ValueError):
        write_build_order_png(tmp_path / "none.png", [], 80.0)


def test_reduced_mesh_keeps_volume_and_closure():
    """Bodies written to STEP are reduced (1 kB of STEP per triangle) with the volume held to 0.5 %; a mesh already
    small enough is returned unchanged."""
    import trimesh

    from fixators.brep import STEP_BODY_TRIANGLES, STEP_BODY_VOLUME_TOLERANCE, reduced_mesh

    sphere = trimesh.creation.icosphere(subdivisions=6, radius=30.0)  # 81 920 triangles
    V, F = reduced_mesh(sphere.vertices, sphere.faces)
    assert len(F) <= STEP_BODY_TRIANGLES
    reduced = trimesh.Trimesh(V, F, process=False)
    assert reduced.is_watertight and reduced.is_winding_consistent
    assert abs(reduced.volume - sphere.volume) <= STEP_BODY_VOLUME_TOLERANCE * sphere.volume
    small = trimesh.creation.icosphere(subdivisions=2)
    V2, F2 = reduced_mesh(small.vertices, small.faces)
    assert np.array_equal(F2, small.faces) and np.allclose(V2, small.vertices)

"""Assembly: compatibility, connectivity, build order, symmetry dedup (fast: a stand-in solver)."""

from __future__ import annotations

import random

import numpy as np
import pytest
import trimesh

import assembly
from assembly import AssemblyConfig, AssemblyError, Placement
from assembly.cache import SolutionCache, rotate_solution
from assembly.compat import check_compatibility
from bricks import ROTATIONS, BrickSpec, Face, Ring
from bricks.rotations import MIRRORS, CubeRotation
from tests.test_assembly_helpers import FACES, fake_solve, reference, validate_plan

# --------------------------------------------------------------------------------------------- config


def test_config_rejects_bad_values_with_range():
    with pytest.raises(ValueError, match="less than or equal to 1"):
        AssemblyConfig(tolerance_mm=2.0)
    with pytest.raises(ValueError, match="greater than or equal to 1"):
        AssemblyConfig(shape=(0, 2, 2))
    with pytest.raises(ValueError, match="brick_types"):
        AssemblyConfig(layout="grid", shape=(2, 2, 2))
    with pytest.raises(ValueError, match="at most one entry"):
        AssemblyConfig(layout="line", shape=(2, 2, 1), brick_types=[{"brick": "a"}])
    with pytest.raises(ValueError, match="unexpected|extra|not permitted"):
        AssemblyConfig(colour="red")
    with pytest.raises(ValueError, match="each face at most once"):
        AssemblyConfig(ports={"order": ["+x", "+x"]})


def test_generate_from_config_applies_rotation():
    asym = BrickSpec(size=80.0, volume="uniform", rings=[Ring(face="+x", r_in=10, r_out=15), Ring(face="-x", r_in=10, r_out=15)])
    cfg = AssemblyConfig(layout="line", shape=(1, 1, 3), brick_types=[{"brick": "tube", "rotation": (0, 1, 0)}])
    placements = assembly.generate(cfg, {"tube": asym})
    assert [p.position for p in placements] == [(0, 0, 0), (0, 0, 1), (0, 0, 2)]
    # a quarter turn about y carries the x tube onto z: the line along z is then connected
    assert set(placements[0].spec.faces_with_rings) == {Face.PZ, Face.NZ}
    assert len(assembly.plan(placements).steps) == 3
    with pytest.raises(ValueError, match="no brick named 'nope'"):
        assembly.generate(AssemblyConfig(layout="grid", brick_types=[{"brick": "nope"}]), {"tube": asym})


# --------------------------------------------------------------------------------------------- compatibility


def _pair(spec_a, spec_b, offset=(1, 0, 0)):
    return (Placement("a", (0, 0, 0), spec_a), Placement("b", offset, spec_b))


def test_mirrored_rings_match_and_unmirrored_do_not():
    # ring at (u, v) = (0, 5) on +x of a is the ring at (5, 0) on -x of b (u and v swap across the face)
    a = BrickSpec(size=80.0, volume=1e5, rings=[Ring(face="+x", center=(0.0, 5.0), r_in=20, r_out=25)])
    b_ok = BrickSpec(size=80.0, volume=1e5, rings=[Ring(face="-x", center=Face.PX.mirrored_uv((0.0, 5.0)), r_in=20, r_out=25)])
    assert Face.PX.mirrored_uv((0.0, 5.0)) == (5.0, 0.0)
    check_compatibility(_pair(a, b_ok))
    b_bad = BrickSpec(size=80.0, volume=1e5, rings=[Ring(face="-x", center=(0.0, 5.0), r_in=20, r_out=25)])
    with pytest.raises(AssemblyError) as info:
        check_compatibility(_pair(a, b_bad))
    text = str(info.value)
    assert ("bricks 'a' (0,0,0) +x and 'b' (1,0,0) -x: ring +x#0 at (0.0, 5.0) r_in 20 r_out 25 "
            "has no match on the neighbour") in text
    assert set(info.value.bricks) == {"a", "b"}


def test_tolerance_and_radius_mismatch():
    a = BrickSpec(size=80.0, volume=1e5, rings=[Ring(face="+y", r_in=20, r_out=25)])
    near = BrickSpec(size=80.0, volume=1e5, rings=[Ring(face="-y", center=(0.004, 0.0), r_in=20.005, r_out=25)])
    check_compatibility(_pair(a, near, (0, 1, 0)), tolerance_mm=0.01)
    with pytest.raises(AssemblyError, match=r"'a' \(0,0,0\) \+y and 'b' \(0,1,0\) -y"):
        check_compatibility(_pair(a, near, (0, 1, 0)), tolerance_mm=0.001)
    wider = BrickSpec(size=80.0, volume=1e5, rings=[Ring(face="-y", r_in=20, r_out=26)])
    with pytest.raises(AssemblyError, match="r_out 25 has no match"):
        check_compatibility(_pair(a, wider, (0, 1, 0)))


def test_rings_on_one_side_only():
    a = reference()
    b = reference(faces=("+x", "+y", "-y", "+z", "-z"))  # no ring on -x, which touches a's +x
    with pytest.raises(AssemblyError) as info:
        check_compatibility(_pair(a, b))
    assert "bricks 'a' (0,0,0) +x and 'b' (1,0,0) -x: 'a' has 1 ring(s) on +x, 'b' has none on -x" in str(info.value)


def test_overlapping_positions_sizes_and_names():
    with pytest.raises(AssemblyError, match=r"bricks 'a' \(0,0,0\) and 'b' \(0,0,0\): overlapping positions"):
        check_compatibility(_pair(reference(), reference(), (0, 0, 0)))
    with pytest.raises(AssemblyError, match="sizes differ"):
        check_compatibility(_pair(reference(), reference(size=60.0, r_in=10, r_out=15)))
    with pytest.raises(AssemblyError, match="the same name twice"):
        check_compatibility((Placement("a", (0, 0, 0), reference()), Placement("a", (1, 0, 0), reference())))


def test_disconnected_bricks_are_named():
    placements = assembly.line(reference(), 3) + (Placement("lost", (5, 0, 0), reference()),)
    with pytest.raises(AssemblyError) as info:
        check_compatibility(placements)
    text = str(info.value)
    assert "bricks 'lost' (5,0,0) and 'b_2_0_0' (2,0,0): not connected" in text
    assert set(info.value.bricks) == {"lost", "b_2_0_0"}
    # touching without rings on either side is no attachment either
    pair = (Placement("top", (0, 0, 1), reference(faces=("+x", "-x", "+y", "-y", "+z"))),
            Placement("bottom", (0, 0, 0), reference(faces=("+x", "-x", "+y", "-y", "-z"))))
    expected = r"bricks 'top' \(0,0,1\) -z and 'bottom' \(0,0,0\) \+z: not connected.*share no rings"
    with pytest.raises(AssemblyError, match=expected):
        check_compatibility(pair)


def test_generated_layouts_are_compatible():
    ref = reference()
    assert len(check_compatibility(assembly.grid(ref, 3, 2, 2)).positions) == 12
    # an off-centre tube along x stays compatible with itself along x (the -x ring sits at the mirrored place)
    tube = BrickSpec(size=80.0, volume=1e5, rings=[Ring(face="+x", center=(0.0, 5.0), r_in=10, r_out=15),
                                                   Ring(face="-x", center=(5.0, 0.0), r_in=10, r_out=15)])
    check_compatibility(assembly.line(tube, 4, axis="x"))
    # rotated copies: the same tube turned onto z forms a compatible line along z
    turned = assembly.line((tube, CubeRotation.about_axis("y", 1)), 4, axis="z")
    check_compatibility(turned)
    with pytest.raises(AssemblyError):
        check_compatibility(assembly.line(tube, 2, axis="y"))  # no rings on ±y: not connected
    assert len(assembly.hollow_shell(ref, 4, 3, 3)) == 4 * 3 * 3 - 2


# --------------------------------------------------------------------------------------------- ordering


def test_block_3x3x3_centre_stays_buildable():
    placements = assembly.grid(reference(), 3, 3, 3)
    plan = assembly.plan(placements)
    validate_plan(plan, placements)
    centre = plan.step_of("b_1_1_1")
    assert centre.port_faces.reachable  # a free ring face reachable from outside at its step
    assert len(centre.cured_neighbours) < 6
    assert plan.fixator_variants == len(plan.variants) >= 1
    assert any("fewest fixator variants" in r for r in plan.rules)


@pytest.mark.parametrize("layout", ["line", "grid", "slab"])
def test_every_step_valid(layout):
    ref = reference()
    placements = {"line": lambda: assembly.line(ref, 6, axis="z"),
                  "grid": lambda: assembly.grid(ref, 4, 3, 3),
                  "slab": lambda: assembly.grid(ref, 5, 5, 1)}[layout]()
    plan = assembly.plan(placements)
    validate_plan(plan, placements)
    for step in plan.steps:
        faces = {Face(label.split("#")[0]) for label in step.ports.to_dict().values()}
        assert faces <= set(step.held_faces) and not faces & set(step.against_cured)
        occupied = {s.position for s in plan.steps[:step.index - 1]}
        touching = {f for f in Face if tuple(step.position[i] + int(f.normal[i]) for i in range(3)) in occupied}
        assert set(step.against_cured) == touching


def test_closed_room_with_inner_rings_is_refused():
    """A hollow shell of reference bricks: the last brick must hold a ring towards the closed cavity, and that
    fixator part could never be taken out (issue 11: 87–103 mm panels through a 40 mm ring opening)."""
    with pytest.raises(AssemblyError) as info:
        assembly.plan(assembly.hollow_shell(reference(), 4, 4, 4))
    assert "towards an enclosed cavity" in str(info.value) and "cannot be taken out" in str(info.value)
    assert len(info.value.bricks) == 1


def _random_polycube(rng: random.Random, n: int) -> list[tuple[int, int, int]]:
    cells = {(0, 0, 0)}
    while len(cells) < n:
        c = rng.choice(sorted(cells))
        d = rng.choice([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)])
        cells.add((c[0] + d[0], c[1] + d[1], c[2] + d[2]))
    return sorted(cells)


@pytest.mark.parametrize("seed", range(8))
def test_random_structures_valid(seed):
    rng = random.Random(seed)
    cells = _random_polycube(rng, rng.randint(10, 60))
    placements = [Placement(f"p{i}", c, reference()) for i, c in enumerate(cells)]
    plan = assembly.plan(placements)
    validate_plan(plan, placements)


def test_distinct_ports_policy():
    placements = assembly.grid(reference(), 3, 3, 3)
    plan = assembly.plan(placements, ports=assembly.PortPreferences(distinct=True, order=("-z",)))
    validate_plan(plan, placements)
    for step in plan.steps:
        assert step.port_faces.inlet != step.port_faces.illumination
    first = plan.steps[0]
    assert first.port_faces.illumination == Face.NZ  # preferred face, free on the first brick


def test_sealed_pair_is_unbuildable():
    a = BrickSpec(size=80.0, volume=1e5, rings=[Ring(face="+x", r_in=10, r_out=15)])
    b = BrickSpec(size=80.0, volume=1e5, rings=[Ring(face="-x", r_in=10, r_out=15)])
    with pytest.raises(AssemblyError) as info:
        assembly.plan(_pair(a, b))
    text = str(info.value)
    assert "no build order" in text and "'a' (0,0,0)" in text and "'b' (1,0,0)" in text
    assert "against cured" in text


def _sealed_shell(n: int = 3) -> list[Placement]:
    """A hollow shell whose bricks have no rings on their outward faces: the last brick closes the cavity."""
    result = []
    for p in assembly.hollow_shell(reference(), n, n, n):
        faces = []
        for f in FACES:
            d = tuple(int(c) for c in Face(f).normal)
            q = tuple(p.position[i] + d[i] for i in range(3))
            if all(0 <= q[i] < n for i in range(3)):
                faces.append(f)
        result.append(Placement(p.name, p.position, reference(faces=faces)))
    return result


def test_unbuildable_enclosure_is_rejected_with_names():
    placements = _sealed_shell()
    with pytest.raises(AssemblyError) as info:
        assembly.plan(placements)
    text = str(info.value)
    assert "no build order" in text and "enclosed" in text
    assert info.value.bricks and all(name in {p.name for p in placements} for name in info.value.bricks)
    assert f"'{info.value.bricks[0]}'" in text
    # with one outward ring an order exists, but the last brick still holds a ring towards the closed cavity:
    # that fixator part could not be taken out, so the plan is refused with the step named
    fixed = list(placements)
    corner = fixed[0]
    fixed[0] = Placement(corner.name, corner.position,
                         reference(faces=tuple(f.value for f in corner.spec.faces_with_rings) + ("-z",)))
    with pytest.raises(AssemblyError, match="towards an enclosed cavity"):
        assembly.plan(fixed)


def test_plan_is_deterministic_and_order_independent():
    placements = list(assembly.grid(reference(), 4, 3, 2))
    first = assembly.plan(placements).to_dict()
    assert assembly.plan(placements).to_dict() == first
    random.Random(3).shuffle(placements)
    assert assembly.plan(placements).to_dict() == first


def test_first_brick_option():
    placements = assembly.grid(reference(), 3, 3, 1)
    plan = assembly.plan(placements, first_brick="b_2_2_0")
    assert plan.steps[0].brick == "b_2_2_0"
    validate_plan(plan, placements)
    with pytest.raises(AssemblyError, match="no brick named"):
        assembly.plan(placements, first_brick="zzz")


def test_fixator_variants_counted_up_to_rotation():
    # a line of reference bricks built from one end: the first holds 6 faces, each later one 5 (its cured
    # neighbour on one side) → two variants, whichever end it starts from
    plan = assembly.plan(assembly.line(reference(), 5))
    assert plan.fixator_variants == 2
    assert [len(s.held_faces) for s in plan.steps] == [6, 5, 5, 5, 5]


# --------------------------------------------------------------------------------------------- solution cache


def _asymmetric() -> BrickSpec:
    return BrickSpec(size=80.0, volume=1e5, rings=[Ring(face="+x", center=(3.0, 5.0), r_in=10, r_out=14),
                                                   Ring(face="+y", r_in=8, r_out=12),
                                                   Ring(face="-z", center=(-4.0, 0.0), r_in=6, r_out=9)])


def _rows(a) -> np.ndarray:
    a = np.round(np.asarray(a, float), 6) + 0.0
    return a[np.lexsort(a.T[::-1])]


def test_cache_solves_once_and_rotates_into_place():
    calls = []

    def solve(spec):
        calls.append(spec)
        return fake_solve(spec)

    cache = SolutionCache(solve)
    base = _asymmetric()
    for rotation in ROTATIONS:
        spec = base.rotated(rotation)
        got = cache.get(spec)
        direct = fake_solve(spec)
        np.testing.assert_allclose(_rows(got.vertices), _rows(direct.vertices), atol=1e-6)
        mesh = trimesh.Trimesh(got.vertices, got.faces, process=False)
        assert mesh.volume == pytest.approx(direct.volume, rel=1e-9)
    assert cache.solves == 1 and cache.hits == 23 and len(calls) == 1
    canon, rotation = base.canonical()
    assert calls[0] == canon and base.rotated(rotation) == canon


def test_mirror_keeps_faces_outward():
    result = fake_solve(_asymmetric())
    mirrored = rotate_solution(result, MIRRORS[0])
    mesh = trimesh.Trimesh(mirrored.vertices, mirrored.faces, process=False)
    assert mesh.volume == pytest.approx(result.volume, rel=1e-9) and mesh.volume > 0


def test_grid_of_one_type_one_solve_per_distinct_configuration():
    base = _asymmetric()
    types = [(base, r) for r in ROTATIONS[:3]] + [reference()]
    placements = [Placement(f"p{i}", (i, 0, 0), types_spec) for i, types_spec in
                  enumerate(t if isinstance(t, BrickSpec) else t[0].rotated(t[1]) for t in types * 5)]
    cache = SolutionCache(fake_solve)
    for p in placements:
        cache.get(p.spec)
    assert cache.solves == len({p.spec.canonical()[0] for p in placements}) == 2
    assert cache.hits == len(placements) - 2
    grid_cache = SolutionCache(fake_solve)
    for p in assembly.grid(reference(), 6, 6, 6):
        grid_cache.get(p.spec)
    assert grid_cache.solves == 1


def test_voxel_layout_with_legend_and_openings():
    """Issue 17 item 1: a habitat drawn layer by layer, with two brick types (one turned) and a door."""
    ref = reference()
    tube = reference(faces=("+x", "-x", "+z", "-z"))
    config = AssemblyConfig(layout="voxels", layers=[["ABA", "A.A", "AAA"], ["AAA", "A.A", "AAA"]],
                            legend={"A": {"brick": "ref"}, "B": {"brick": "tube", "rotation": (0, 0, 1)}},
                            openings=[(1, 0, 1)], origin=(10, 0, 0))
    placements = assembly.generate(config, {"ref": ref, "tube": tube})
    at = {p.position: p for p in placements}
    assert len(placements) == 8 + 8 - 1 and (11, 0, 1) not in at and (11, 1, 0) not in at
    assert at[(11, 0, 0)].spec == tube.rotated(CubeRotation.about_axis("z", 1))  # B, turned a quarter about z
    assert at[(10, 0, 0)].spec == ref and at[(10, 0, 0)].name == "b_10_0_0"


@pytest.mark.parametrize(("changes", "message"), [
    ({"layers": [["AX"]]}, r"layers\[0\]\[0\]: cell \(1, 0, 0\) is 'X', which is not in the legend \(keys: A"),
    ({"openings": [(5, 5, 5)]}, r"openings\[0\]: cell \(5, 5, 5\) is not a brick of the layers"),
    ({"legend": {"AB": {"brick": "ref"}}, "layers": [["A"]]}, "legend.AB: a legend key is one character"),
    ({"layers": []}, "at least one layer"),
    ({"brick_types": [{"brick": "ref"}]}, "brick_types: not used by layout"),
])
def test_voxel_layout_errors_name_the_cell(changes, message):
    base = {"layout": "voxels", "layers": [["AA"]], "legend": {"A": {"brick": "ref"}}}
    with pytest.raises(ValueError, match=message):
        AssemblyConfig(**{**base, **changes})


def test_openings_in_a_grid_and_unknown_legend_brick():
    ref = reference()
    config = AssemblyConfig(layout="grid", shape=(3, 1, 2), brick_types=[{"brick": "ref"}], openings=[(1, 0, 0)])
    assert (1, 0, 0) not in {p.position for p in assembly.generate(config, {"ref": ref})}
    with pytest.raises(AssemblyError, match=r"openings\[0\]: cell \(7, 0, 0\) is not a brick"):
        assembly.generate(config.model_copy(update={"openings": ((7, 0, 0),)}), {"ref": ref})
    voxels = AssemblyConfig(layout="voxels", layers=[["A"]], legend={"A": {"brick": "nope"}})
    with pytest.raises(AssemblyError, match=r"legend.A.brick: no brick named 'nope' \(bricks: ref\)"):
        assembly.generate(voxels, {"ref": ref})


def test_voxel_cells_from_csv_and_npy(tmp_path):
    ref = reference()
    (tmp_path / "cells.csv").write_text("i,j,k,type\n0,0,0,A\n1,0,0,A\n1,0,1,A\n")
    config = AssemblyConfig(layout="voxels", cells_file="cells.csv", legend={"A": {"brick": "ref"}})
    placed = assembly.generate(config, {"ref": ref}, base_dir=tmp_path)
    assert sorted(p.position for p in placed) == [(0, 0, 0), (1, 0, 0), (1, 0, 1)]
    grid3 = np.zeros((2, 1, 2), dtype=np.int8)
    grid3[0, 0, 0] = grid3[1, 0, 0] = 1
    np.save(tmp_path / "cells.npy", grid3)
    config = AssemblyConfig(layout="voxels", cells_file="cells.npy", legend={"1": {"brick": "ref"}})
    assert sorted(p.position for p in assembly.generate(config, {"ref": ref}, base_dir=tmp_path)) == [(0, 0, 0), (1, 0, 0)]
    (tmp_path / "bad.csv").write_text("i,j,k,type\n0,0,0,A\nx,0,0,A\n")
    with pytest.raises(AssemblyError, match=r"bad.csv: line 3: needs integer columns"):
        assembly.generate(config.model_copy(update={"cells_file": "bad.csv"}), {"ref": ref}, base_dir=tmp_path)
    with pytest.raises(AssemblyError, match=r"cell \(0, 0, 0\) has type 'A', which is not in the legend \(keys: 1\)"):
        assembly.generate(config.model_copy(update={"cells_file": "cells.csv"}), {"ref": ref}, base_dir=tmp_path)


def test_outside_region_matches_scipy_label():
    """The planner's flood fill of the empty cells reachable from outside, against scipy.ndimage.label (the peer)."""
    from scipy import ndimage

    from assembly.planner import _outside

    rng = np.random.default_rng(7)
    for _ in range(200):
        occupied = rng.random(tuple(rng.integers(3, 9, size=3))) < rng.random() * 0.7
        occupied[0] = False  # the planner's grid is padded by one empty layer
        labels, _ = ndimage.label(~occupied)
        assert np.array_equal(_outside(~occupied), labels == labels[0, 0, 0])

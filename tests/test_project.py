"""Project files: loading, every project-level rule with its message, the examples, the TOML round trip."""

from __future__ import annotations

import tomllib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bricks import ROTATIONS, BrickSpec, Face
from liquifab.project import (
    PlacedBrick,
    Project,
    ProjectError,
    dumps_project,
    dumps_toml,
    load_project,
    loads_project,
)
from solver.settings import SolverSettings
from tests.conftest import EXAMPLES, REFERENCE_TOML, brick_specs

RING = '[[{table}.rings]]\nface = "+x"\nr_in = 10.0\nr_out = 12.0\n'


def bricks_entry(position, extra=""):
    return f"[[bricks]]\nposition = {position}\nsize = 80.0\nvolume = 1000.0\n{extra}" + RING.format(table="bricks")


def errors(text: str) -> list[str]:
    with pytest.raises(ProjectError) as info:
        loads_project(text, source="p.toml")
    assert info.value.source == "p.toml"
    return info.value.messages


def test_reference_brick_example():
    project = load_project(EXAMPLES / "reference-brick.toml")
    assert project.source.endswith("reference-brick.toml")
    (placed,) = project.bricks
    assert (placed.name, placed.position) == ("brick", (0, 0, 0))
    spec = placed.spec
    assert (spec.size, spec.model, spec.volume) == (80.0, "shell", 60000.0)
    assert sorted(r.face for r in spec.rings) == sorted(Face)
    assert {(r.r_in, r.r_out, r.thickness, r.center) for r in spec.rings} == {(20.0, 25.0, 5.0, (0.0, 0.0))}
    assert project.solver == SolverSettings()


def test_asymmetric_example():
    spec = load_project(EXAMPLES / "asymmetric-brick.toml").bricks[0].spec
    counts = {f.value: len(spec.rings_on(f)) for f in Face}
    assert counts == {"+x": 1, "-x": 1, "+y": 1, "-y": 1, "+z": 1, "-z": 1}
    assert any(r.center != (0.0, 0.0) for r in spec.rings_on("-x"))
    assert len({(r.r_in, r.r_out) for r in spec.rings}) >= 4
    assert spec.volume == 50000.0
    # asymmetric: no rotation but the identity maps the brick onto itself
    assert sum(spec.rotated(rotation) == spec for rotation in ROTATIONS) == 1


def test_small_assembly_example_has_matching_rings_on_shared_faces():
    project = load_project(EXAMPLES / "small-assembly.toml")
    assert [b.name for b in project.bricks] == ["A", "B", "C"]
    by_position = {b.position: b for b in project.bricks}
    shared = 0
    for placed in project.bricks:
        for face in Face:
            neighbour = by_position.get(tuple(p + n for p, n in zip(placed.position, face.normal, strict=True)))
            if neighbour is None:
                continue
            shared += 1
            mine = {(face.mirrored_uv(r.center), r.r_in, r.r_out) for r in placed.spec.rings_on(face)}
            theirs = {(r.center, r.r_in, r.r_out) for r in neighbour.spec.rings_on(face.opposite)}
            assert mine == theirs, (placed.name, face)
    assert shared == 4  # A|B and B|C, seen from both sides
    assert any(r.center != (0.0, 0.0) for r in project.brick("A").spec.rings_on("+x"))
    assert len(project.distinct_specs()) == 2


def test_face_all_expands_to_six_rings():
    (placed,) = loads_project(REFERENCE_TOML).bricks
    assert [r.face for r in placed.spec.rings] == list(Face)


def test_face_list_expands_to_each_face():
    text = '[brick]\nsize = 80.0\nvolume = 1.0\n[[brick.rings]]\nface = ["+z", "-x"]\nr_in = 1.0\nr_out = 2.0\n'
    assert [r.face.value for r in loads_project(text).bricks[0].spec.rings] == ["+z", "-x"]


def test_bricks_default_names_and_explicit_names():
    text = bricks_entry("[0, 0, 0]") + bricks_entry("[1, 0, 0]", 'name = "east"\n') + bricks_entry("[2, 0, 0]")
    project = loads_project(text)
    assert [(b.name, b.position) for b in project.bricks] == [("brick-0", (0, 0, 0)), ("east", (1, 0, 0)),
                                                              ("brick-2", (2, 0, 0))]
    assert project.brick("east").position == (1, 0, 0)
    with pytest.raises(KeyError):
        project.brick("west")


def test_brick_table_may_name_and_place_its_brick():
    text = REFERENCE_TOML.replace("[brick]\n", '[brick]\nname = "solo"\nposition = [2, 3, 4]\n')
    (placed,) = loads_project(text).bricks
    assert (placed.name, placed.position) == ("solo", (2, 3, 4))


PROJECT_RULES = [
    ("", "brick: required: a [brick] table or [[bricks]] tables (the project describes no brick)"),
    ("# only a comment\n", "brick: required: a [brick] table or [[bricks]] tables (the project describes no brick)"),
    (REFERENCE_TOML.replace("[brick]\n", "[brick]\ncolour = 1\n"),
     "brick.colour: unknown key (allowed: edge_margin, model, name, position, rings, size, volume)"),
    (REFERENCE_TOML + "colour = 1\n", "brick.rings[0].colour: unknown key (allowed: center, face, r, r_in, r_out)"),
    ("extras = 1\n" + REFERENCE_TOML,
     "extras: unknown key (allowed: brick, bricks, solver, printer, fixator, rig, assembly, compute)"),
    ('"odd key" = 1\n' + REFERENCE_TOML,
     '"odd key": unknown key (allowed: brick, bricks, solver, printer, fixator, rig, assembly, compute)'),
    (REFERENCE_TOML + "[[bricks]]\n", "bricks: give either one [brick] table or several [[bricks]], not both"),
    ("brick = 5\n", "brick: must be a table (got an integer)"),
    ("bricks = 5\n", "bricks: must be an array of tables ([[bricks]]) with at least one brick"),
    ("bricks = []\n", "bricks: must be an array of tables ([[bricks]]) with at least one brick"),
    ("bricks = [1]\n", "bricks[0]: must be a table (got an integer)"),
    (bricks_entry("[0, 0, 0]") + bricks_entry("[0, 0, 0]"),
     "bricks[1].position: [0, 0, 0] is already taken by bricks[0] (positions must be unique)"),
    (bricks_entry("[0, 0, 0]", 'name = "a"\n') + bricks_entry("[1, 0, 0]", 'name = "a"\n'),
     "bricks[1].name: 'a' is already the name of bricks[0] (names must be unique)"),
    ("[[bricks]]\nsize = 80.0\nvolume = 1.0\n" + RING.format(table="bricks"),
     "bricks[0].position: required for [[bricks]] entries: three integers [i, j, k]"),
    (bricks_entry("[0, 0]"), "bricks[0].position: must be three integers [i, j, k] (lattice cells; got [0, 0])"),
    (bricks_entry("[0, 0, 0.5]"),
     "bricks[0].position: must be three integers [i, j, k] (lattice cells; got [0, 0, 0.5])"),
    (bricks_entry("[0, 0, true]"),
     "bricks[0].position: must be three integers [i, j, k] (lattice cells; got [0, 0, True])"),
    (bricks_entry("[0, 0, 10000000]"), "bricks[0].position: each coordinate must be between -1000000 and 1000000"),
    (bricks_entry("[0, 0, 0]", 'name = "a/b"\n'),
     "bricks[0].name: must be a string of 1 to 64 letters, digits, '_', '-' or '.', not starting with '.' or '-' "
     "(got 'a/b')"),
    (bricks_entry("[0, 0, 0]", "name = 3\n"),
     "bricks[0].name: must be a string of 1 to 64 letters, digits, '_', '-' or '.', not starting with '.' or '-' "
     "(got 3)"),
    (REFERENCE_TOML.replace('face = "all"', 'face = ["+x", "+x"]'),
     "brick.rings[0].face: must be a face (+x -x +y -y +z -z), \"all\", or a non-empty list of faces "
     "(got ['+x', '+x'])"),
    (REFERENCE_TOML.replace('face = "all"', "face = []"),
     'brick.rings[0].face: must be a face (+x -x +y -y +z -z), "all", or a non-empty list of faces (got [])'),
    (REFERENCE_TOML.replace("r_in = 20.0", "r_in = 30.0"), "brick.rings[0].r_in: must be < r_out (25)"),
    (REFERENCE_TOML.replace("size = 80.0", "size = nan"), "brick.size: Input should be a finite number"),
    (REFERENCE_TOML.replace("size = 80.0", "size = -inf"), "brick.size: Input should be a finite number"),
    (REFERENCE_TOML.replace("size = 80.0", "size = " + "9" * 400), "brick.size: Input should be a valid number"),
    (REFERENCE_TOML.replace("size = 80.0", 'size = "80"'), "brick.size: Input should be a valid number"),
    (REFERENCE_TOML.replace("size = 80.0", "size = 1979-05-27"), "brick.size: Input should be a valid number"),
    (REFERENCE_TOML + "[solver]\nlevels = 99\n", "solver.levels: Input should be less than or equal to 6"),
    (REFERENCE_TOML + "[solver]\nlevels = 2\n", "solver.levels: applies to generic solver problems (solver.solve), not to "
                                                "bricks: a brick's levels run from its coarse edge down to edge_length_mm, "
                                                "halving (set edge_length_mm)"),
    (REFERENCE_TOML + "[solver]\nspeed = 1\n", "solver.speed: unknown key (allowed: bath_density_kg_m3, "
     "density_mismatch_kg_m3, edge_length_mm, gravity_direction, interfacial_tension_mN_m, levels, "
     "liquid_density_kg_m3, max_iterations, tolerance, volume_tolerance)"),
    ("solver = 3\n" + REFERENCE_TOML, "solver: must be a table (got an integer)"),
    ("[brick\n", "line 1, column 7: TOML syntax error: Expected ']' at the end of a table declaration"),
    ("a = [1,", "end of file: TOML syntax error: Invalid value"),
    ("a = " + "[" * 3000 + "]" * 3000, "nesting too deep"),
]


@pytest.mark.parametrize(("text", "expected"), PROJECT_RULES, ids=[r[1][:50] for r in PROJECT_RULES])
def test_project_rule_and_message(text, expected):
    assert expected in errors(text)


def test_ring_indices_refer_to_the_file_not_the_expansion():
    text = (REFERENCE_TOML.replace("r_out = 25.0", "r_out = 25.0\n")
            + '[[brick.rings]]\nface = "+y"\ncenter = [10.0, 0.0]\nr_in = 1.0\nr_out = 2.0\n')
    # rings[0] ("all") becomes six rings; the extra ring is still rings[1] in messages.
    assert errors(text) == ["brick.rings[1].center: overlaps rings[0] on face +y (centre distance 10 mm; "
                            "must be ≥ 28 mm = sum of radii + edge_margin)"]


def test_expanded_rings_report_their_problem_once():
    assert errors(REFERENCE_TOML.replace("r_in = 20.0", "r_in = 30.0")) == ["brick.rings[0].r_in: must be < r_out (25)"]


def test_all_problems_are_collected_and_str_names_the_file():
    text = "junk = 1\n" + bricks_entry("[0, 0, 0]").replace("size = 80.0", "size = -1.0") + bricks_entry("[0, 0, 0]")
    with pytest.raises(ProjectError) as info:
        loads_project(text, source="proj.toml")
    error = info.value
    assert error.messages == [
        "junk: unknown key (allowed: brick, bricks, solver, printer, fixator, rig, assembly, compute)",
        "bricks[0].size: Input should be greater than 0",
    ]
    assert str(error).startswith("proj.toml: junk: unknown key")
    assert str(error).endswith("(and 1 more)")
    assert isinstance(error, ValueError)


def test_single_message_has_no_count():
    with pytest.raises(ProjectError) as info:
        loads_project("", source="x.toml")
    assert str(info.value) == "x.toml: brick: required: a [brick] table or [[bricks]] tables (the project describes no brick)"


def test_file_errors(tmp_path):
    with pytest.raises(ProjectError, match=r"missing.toml: cannot read the file: No such file or directory"):
        load_project(tmp_path / "missing.toml")
    with pytest.raises(ProjectError, match=r"cannot read the file: Is a directory"):
        load_project(tmp_path)
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"size = \xff\xfe\n")
    with pytest.raises(ProjectError, match=r"bad.toml: not UTF-8 text \(byte 7\)"):
        load_project(bad)
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + REFERENCE_TOML.encode())
    assert len(load_project(bom).bricks[0].spec.rings) == 6


def test_optional_tables_are_validated_by_their_packages_models():
    import liquifab.project as project_module
    from assembly.config import AssemblyConfig
    from firmware_cfg.config import RigConfig
    from fixators.profiles import FixatorConfig, PrinterConfig

    assert project_module.OPTIONAL_TABLES["printer"] is PrinterConfig
    assert project_module.OPTIONAL_TABLES["fixator"] is FixatorConfig
    assert project_module.OPTIONAL_TABLES["rig"] is RigConfig and project_module.OPTIONAL_TABLES["assembly"] is AssemblyConfig
    assert any(e.startswith("printer.") for e in errors(REFERENCE_TOML + "[printer]\nprofile = 3\n"))


def test_optional_tables_absent_are_none():
    project = loads_project(REFERENCE_TOML)
    assert (project.printer, project.fixator, project.rig, project.assembly) == (None, None, None, None)
    assert project.raw["brick"]["size"] == 80.0
    assert project.stem == "project" and project.base_dir.is_dir()


# ---------------------------------------------------------------------------------------------- round trip


@pytest.mark.parametrize("name", ["reference-brick", "asymmetric-brick", "small-assembly"])
def test_examples_round_trip(name):
    project = load_project(EXAMPLES / f"{name}.toml")
    text = dumps_project(project)
    again = loads_project(text)
    assert again == project
    assert dumps_project(again) == text.replace(f"normalized from {name}.toml", "normalized from <string>")


def test_round_trip_with_every_optional_table():
    text = REFERENCE_TOML + "[solver]\nmax_iterations = 200\n"
    for table in ("printer", "fixator", "rig", "assembly"):
        text += f"[{table}]\n"
    try:
        project = loads_project(text)
    except ProjectError as error:  # a table whose owner has not shipped its model yet
        pytest.skip(str(error))
    again = loads_project(dumps_project(project))
    assert again == project and again.solver.max_iterations == 200


@st.composite
def projects(draw) -> Project:
    specs = draw(st.lists(brick_specs(), min_size=1, max_size=3))
    positions = draw(st.lists(st.tuples(*[st.integers(-5, 5)] * 3), min_size=len(specs), max_size=len(specs),
                              unique=True))
    if len(specs) == 1 and draw(st.booleans()):
        bricks = (PlacedBrick("brick", (0, 0, 0), specs[0]),)
    else:
        bricks = tuple(PlacedBrick(f"b{i}", p, s) for i, (p, s) in enumerate(zip(positions, specs, strict=True)))
    solver = SolverSettings(tolerance=draw(st.floats(1e-8, 1e-2)),  # levels: not a project setting (bricks)
                            edge_length_mm=draw(st.none() | st.floats(0.01, 10.0)))
    return Project(source="<generated>", bricks=bricks, solver=solver)


@given(projects())
def test_round_trip_of_random_projects(project):
    again = loads_project(dumps_project(project))
    assert again == project
    for mine, theirs in zip(project.bricks, again.bricks, strict=True):
        assert mine.spec == theirs.spec and mine.spec.edge_margin == theirs.spec.edge_margin


toml_keys = st.text(min_size=1, max_size=8)
toml_scalars = (st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats(allow_nan=False)
                | st.text(st.characters(exclude_categories=["Cs"]), max_size=10))
toml_values = st.recursive(toml_scalars, lambda inner: st.lists(inner, max_size=3)
                           | st.dictionaries(toml_keys, inner, max_size=3), max_leaves=12)


@given(st.dictionaries(toml_keys, toml_values, max_size=5))
def test_dumps_toml_writes_valid_toml_that_reads_back(data):
    assert tomllib.loads(dumps_toml(data)) == data


def test_dumps_toml_special_values():
    text = dumps_toml({"a": float("inf"), "b": "tab\tquote\"\x7f\x01", "c": {}, "d": [{"x": 1}, {"x": 2}],
                       "e": [{"x": 1}, 2], "f": []})
    back = tomllib.loads(text)
    assert back["a"] == float("inf") and back["b"] == "tab\tquote\"\x7f\x01"
    assert back["c"] == {} and back["d"] == [{"x": 1}, {"x": 2}] and back["e"] == [{"x": 1}, 2] and back["f"] == []


def test_canonical_groups():
    project = load_project(EXAMPLES / "small-assembly.toml")
    groups = project.distinct_specs()
    assert sum(len(v) for v in groups.values()) == 3
    assert all(isinstance(k, BrickSpec) for k in groups)

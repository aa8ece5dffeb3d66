"""Property-based tests: random and malformed project files never crash ``check`` — it accepts (exit 0) or
rejects with a one-line message (exit 1), never a traceback."""

from __future__ import annotations

import copy
import tempfile
import tomllib
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from liquifab import cli
from liquifab.project import Project, ProjectError, dumps_toml, load_project, loads_project
from tests.conftest import EXAMPLES

runner = CliRunner()
REFERENCE = tomllib.loads((EXAMPLES / "reference-brick.toml").read_text())
ASSEMBLY = tomllib.loads((EXAMPLES / "small-assembly.toml").read_text())
ASYMMETRIC = tomllib.loads((EXAMPLES / "asymmetric-brick.toml").read_text())

keys = st.sampled_from(["brick", "bricks", "rings", "size", "volume", "face", "r_in", "r_out", "r", "center",
                        "position", "name", "model", "solver", "printer", "fixator", "rig", "assembly", "levels",
                        "edge_margin", "x"]) | st.text(min_size=1, max_size=6)
nasty_scalars = st.one_of(
    st.booleans(), st.integers(), st.integers(-(2**80), 2**80), st.floats(), st.just(float("nan")),
    st.just(float("inf")), st.just(-float("inf")), st.just(1e308), st.just(5e-324),
    st.text(st.characters(exclude_categories=["Cs"]), max_size=8),
    st.sampled_from(["all", "+x", "-z", "shell", "sheet", "uniform", "closing", "zero-pressure", ""]),
)
values = st.recursive(nasty_scalars, lambda inner: st.lists(inner, max_size=4) | st.dictionaries(keys, inner, max_size=4),
                      max_leaves=16)


def check_text(text: str | bytes) -> tuple[int, str]:
    """Run ``liquifab check`` on a file with this content; assert the contract; return (code, stderr)."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.toml"
        path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "surrogatepass"))
        result = runner.invoke(cli.app, ["check", str(path)])
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code in (0, 1), (result.exit_code, result.output)
    assert "Traceback" not in result.output
    if result.exit_code == 1:
        lines = result.stderr.splitlines()  # one line per problem (a plan can have several)
        assert lines and all(line.startswith(f"error: {path}: ") for line in lines), result.stderr
    return result.exit_code, result.stderr


def load_text(text: str) -> Project | None:
    """``loads_project`` raises ProjectError (with messages) or returns a Project; nothing else."""
    try:
        return loads_project(text, source="fuzz.toml")
    except ProjectError as error:
        assert error.messages and all(isinstance(m, str) and m and "\n" not in m for m in error.messages)
        assert str(error).startswith("fuzz.toml: ")
        return None


def mutate(document: dict, data) -> dict:
    """Replace, delete or add one entry somewhere in the document."""
    document = copy.deepcopy(document)
    node = document
    for _ in range(data.draw(st.integers(0, 4))):
        children = ([(k, v) for k, v in node.items() if isinstance(v, dict | list)] if isinstance(node, dict)
                    else [(i, v) for i, v in enumerate(node) if isinstance(v, dict | list)])
        if not children:
            break
        _, node = data.draw(st.sampled_from(children))
    action = data.draw(st.sampled_from(["replace", "delete", "add"]))
    if isinstance(node, dict):
        if action == "add" or not node:
            node[data.draw(keys)] = data.draw(values)
        else:
            key = data.draw(st.sampled_from(sorted(node)))
            if action == "delete":
                del node[key]
            else:
                node[key] = data.draw(values)
    elif isinstance(node, list):
        if action == "add" or not node:
            node.append(data.draw(values))
        else:
            index = data.draw(st.integers(0, len(node) - 1))
            if action == "delete":
                del node[index]
            else:
                node[index] = data.draw(values)
    return document


@settings(max_examples=200)
@given(st.binary(max_size=200))
def test_random_bytes_never_crash_the_loader(blob):
    """Bytes as a file (not valid UTF-8 most of the time): load_project gives a Project or a ProjectError."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "fuzz.toml"
        path.write_bytes(blob)
        try:
            load_project(path)
        except ProjectError as error:
            assert error.messages and all(isinstance(m, str) and m and "\n" not in m for m in error.messages)
            assert str(error).startswith(f"{path}: ")


@settings(max_examples=50)
@given(st.binary(max_size=120))
def test_random_bytes_never_crash_check(blob):
    check_text(blob)


@settings(max_examples=200)
@given(st.text(alphabet=st.sampled_from(list('[]{}=".,\n #abrickszefl01+-x_\'')), max_size=80))
def test_toml_like_junk_never_crashes_the_loader(text):
    load_text(text)


@settings(max_examples=200)
@given(st.dictionaries(keys, values, max_size=5))
def test_random_documents_never_crash_the_loader(document):
    load_text(dumps_toml(document))


@settings(max_examples=300)
@given(st.sampled_from([REFERENCE, ASSEMBLY, ASYMMETRIC]), st.data())
def test_mutated_examples_are_accepted_or_rejected_with_messages(document, data):
    mutated = mutate(document, data)
    mutated = mutate(mutated, data) if data.draw(st.booleans()) else mutated
    load_text(dumps_toml(mutated))


@settings(max_examples=60)
@given(st.sampled_from([REFERENCE, ASSEMBLY, ASYMMETRIC]), st.data())
def test_mutated_examples_through_check(document, data):
    check_text(dumps_toml(mutate(document, data)))


def test_the_unmutated_examples_pass_check():
    for document in (REFERENCE, ASSEMBLY, ASYMMETRIC):
        assert check_text(dumps_toml(document))[0] == 0


def test_specific_nasty_files():
    for text in ["", "\x00", "[brick]\nsize = nan\n", "[[bricks]]\n" * 50, "brick = []\n", "bricks = [[]]\n",
                 "[brick]\nrings = [{face = \"all\"}]\n", "a = " + "[" * 10000 + "]" * 10000,
                 "[brick]\nsize = 80\nvolume = 1e400\nrings = [{face=\"+x\", r_in=1, r_out=2}]\n",
                 "[brick]\nsize = 80\nvolume = 1\nrings = [{face=\"+x\", r_in=1, r_out=2, center=[1e308, 1e308]}]\n",
                 "[brick]\nsize = 1e308\nvolume = 1e308\nrings = [{face=\"+x\", r_in=1e300, r_out=1e301}]\n",
                 "[brick]\nsize = 80\nvolume = 1\nrings = [{face=\"all\", r_in=1, r_out=2}]\n[rig]\npreset = 5\n",
                 "[brick]\nsize = 80\nvolume = 1\nrings = [{face=\"all\", r_in=1, r_out=2}]\n[printer]\nprofile = []\n",
                 "[brick]\nsize = 80\nvolume = 1\nrings = [{face=\"all\", r_in=1, r_out=2}]\n[assembly]\nshape = 'x'\n",
                 ]:
        check_text(text)

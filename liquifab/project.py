"""Project files: one TOML file describing the bricks, and optional ``[solver]``, ``[printer]``, ``[fixator]``,
``[rig]``, ``[assembly]`` tables.

    >>> project = loads_project('''
    ... [brick]
    ... size = 80.0
    ... volume = 60000.0
    ... [[brick.rings]]
    ... face = "all"
    ... r_in = 20.0
    ... r_out = 25.0
    ... ''')
    >>> [b.name for b in project.bricks], len(project.bricks[0].spec.rings)
    (['brick'], 6)
    >>> loads_project(dumps_project(project)) == project
    True

Every problem becomes a message naming the file, the field path and the allowed range; all messages are
collected in one :class:`ProjectError`. Nothing here raises anything else for bad input.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from assembly.config import AssemblyConfig
from bricks import BrickSpec, Face
from bricks.errors import LiquifabError, field_path, validation_messages
from firmware_cfg.config import RigConfig
from fixators.profiles import FixatorConfig, PrinterConfig
from liquifab.compute import ComputeSettings
from solver.settings import SolverSettings

__all__ = [
    "OPTIONAL_TABLES", "PlacedBrick", "Project", "ProjectError", "TOP_LEVEL_KEYS", "dumps_project", "dumps_toml",
    "load_project", "loads_project",
]

OPTIONAL_TABLES: dict[str, type[BaseModel]] = {
    "solver": SolverSettings,
    "printer": PrinterConfig,
    "fixator": FixatorConfig,
    "rig": RigConfig,
    "assembly": AssemblyConfig,
    "compute": ComputeSettings,
}
"""Optional top-level tables and the pydantic model that validates each (light modules: no CAD, no solver)."""

TOP_LEVEL_KEYS: tuple[str, ...] = ("brick", "bricks", *OPTIONAL_TABLES)
BRICK_KEYS: tuple[str, ...] = ("name", "position", "size", "model", "volume", "edge_margin", "rings")
RING_KEYS: tuple[str, ...] = ("face", "center", "r_in", "r_out", "r")
BRICK_IGNORED_SOLVER_KEYS: tuple[str, ...] = ("levels",)
"""``SolverSettings`` fields a project file may not set: they steer generic problems, not bricks."""
POSITION_LIMIT = 10**6
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}$")
_RING_INDEX = re.compile(r"\brings\[(\d+)\]")


class ProjectError(LiquifabError):
    """A project file is invalid. ``messages`` lists every problem (``"<field path>: <what is wrong>"``);
    ``str()`` is ``"<file>: <first message>"`` plus ``" (and N more)"``."""

    def __init__(self, source: str, messages: list[str]):
        self.source = source
        self.messages = [" ".join(str(m).split()) for m in messages] or ["invalid project"]
        more = len(self.messages) - 1
        super().__init__(f"{source}: {self.messages[0]}" + (f" (and {more} more)" if more else ""))


@dataclass(frozen=True)
class PlacedBrick:
    """A brick of the project: its name (used in file names), its lattice position and its specification."""

    name: str
    position: tuple[int, int, int]
    spec: BrickSpec


@dataclass(frozen=True)
class Project:
    """A validated project. Equality ignores ``source`` and ``raw`` (so a dump/load round trip compares equal)."""

    source: str = field(compare=False)
    bricks: tuple[PlacedBrick, ...]
    solver: SolverSettings = field(default_factory=SolverSettings)
    printer: Any = None
    fixator: Any = None
    rig: Any = None
    assembly: Any = None
    compute: Any = field(default=None, compare=False)
    """``[compute]`` (``liquifab.compute.ComputeSettings``): where the work runs, not what it gives — so it is not
    compared and not written to the normalized ``project.toml`` (outputs do not depend on the cluster)."""
    raw: dict = field(default_factory=dict, compare=False, repr=False)
    """The parsed TOML as read (before normalization), for tools that need something not modelled here."""

    @property
    def base_dir(self) -> Path:
        """The directory relative paths in the project refer to (the file's folder, else the working directory)."""
        return Path(self.source).parent if not self.source.startswith("<") else Path.cwd()

    @property
    def stem(self) -> str:
        """The file name without ``.toml`` (``"project"`` for text not read from a file)."""
        return Path(self.source).stem if not self.source.startswith("<") else "project"

    def brick(self, name: str) -> PlacedBrick:
        """The brick called ``name`` (KeyError if none)."""
        for placed in self.bricks:
            if placed.name == name:
                return placed
        raise KeyError(name)

    def distinct_specs(self) -> dict[BrickSpec, tuple[PlacedBrick, ...]]:
        """Bricks grouped by canonical spec (equal up to a cube rotation), in order of first appearance.
        Solve each key once; ``placed.spec.canonical()[1]`` carries a brick onto its key."""
        groups: dict[BrickSpec, list[PlacedBrick]] = {}
        for placed in self.bricks:
            groups.setdefault(placed.spec.canonical()[0], []).append(placed)
        return {spec: tuple(members) for spec, members in groups.items()}


# ---------------------------------------------------------------------------------------------- loading


def load_project(path: str | Path) -> Project:
    """Read and validate a project file. Raises :class:`ProjectError` for anything wrong with it."""
    source = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as error:
        raise ProjectError(source, [f"cannot read the file: {error.strerror or error}"]) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ProjectError(source, [f"not UTF-8 text (byte {error.start})"]) from None
    return loads_project(text, source=source)


def loads_project(text: str, source: str = "<string>") -> Project:
    """Validate project text (TOML). ``source`` names it in messages."""
    try:
        raw = tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as error:
        raise ProjectError(source, [_toml_error_message(error)]) from None
    except RecursionError:
        raise ProjectError(source, ["nesting too deep"]) from None
    try:
        return _build_project(raw, source)
    except RecursionError:
        raise ProjectError(source, ["nesting too deep"]) from None


def _toml_error_message(error: tomllib.TOMLDecodeError) -> str:
    lineno, colno = getattr(error, "lineno", None), getattr(error, "colno", None)
    message = getattr(error, "msg", None) or str(error)
    found = re.search(r"^(.*?) \(at line (\d+), column (\d+)\)$", str(error))
    if found:
        message, lineno, colno = found.group(1), int(found.group(2)), int(found.group(3))
    elif "(at end of document)" in str(error):
        message = str(error).replace(" (at end of document)", "")
        return f"end of file: TOML syntax error: {message}"
    if lineno is not None:
        return f"line {lineno}, column {colno}: TOML syntax error: {message}"
    return f"TOML syntax error: {message}"


def _build_project(raw: dict, source: str) -> Project:
    messages: list[str] = []
    for key in raw:
        if key not in TOP_LEVEL_KEYS:
            messages.append(f"{_key(key)}: unknown key (allowed: {', '.join(TOP_LEVEL_KEYS)})")
    bricks: list[PlacedBrick] = []
    if "brick" in raw and "bricks" in raw:
        messages.append("bricks: give either one [brick] table or several [[bricks]], not both")
    elif "brick" in raw:
        placed = _placed_brick(raw["brick"], ("brick",), default_name="brick", need_position=False, messages=messages)
        if placed:
            bricks.append(placed)
    elif "bricks" in raw:
        entries = raw["bricks"]
        if not isinstance(entries, list) or not entries:
            messages.append("bricks: must be an array of tables ([[bricks]]) with at least one brick")
        else:
            bricks = _placed_bricks(entries, messages)
    else:
        messages.append("brick: required: a [brick] table or [[bricks]] tables (the project describes no brick)")

    tables: dict[str, Any] = {}
    for name, model in OPTIONAL_TABLES.items():
        if name in raw:
            tables[name] = _optional_table(name, model, raw[name], messages)
    if isinstance(raw.get("solver"), dict) and "levels" in raw["solver"]:
        messages.append("solver.levels: applies to generic solver problems (solver.solve), not to bricks: a brick's "
                        "levels run from its coarse edge down to edge_length_mm, halving (set edge_length_mm)")
    if messages:
        raise ProjectError(source, list(dict.fromkeys(messages)))  # a face = "all" ring repeats its problems
    solver = tables.get("solver") or SolverSettings()
    return Project(source=source, bricks=tuple(bricks), solver=solver, printer=tables.get("printer"),
                   fixator=tables.get("fixator"), rig=tables.get("rig"), assembly=tables.get("assembly"),
                   compute=tables.get("compute"), raw=raw)


def _placed_bricks(entries: list, messages: list[str]) -> list[PlacedBrick]:
    bricks: list[PlacedBrick] = []
    where: dict[str, int] = {}
    positions: dict[tuple[int, int, int], int] = {}
    for i, entry in enumerate(entries):
        placed = _placed_brick(entry, ("bricks", i), default_name=f"brick-{i}", need_position=True, messages=messages)
        if placed is None:
            continue
        if placed.name in where:
            messages.append(f"bricks[{i}].name: {placed.name!r} is already the name of bricks[{where[placed.name]}] "
                            f"(names must be unique)")
        else:
            where[placed.name] = i
        if placed.position in positions:
            messages.append(f"bricks[{i}].position: {list(placed.position)} is already taken by "
                            f"bricks[{positions[placed.position]}] (positions must be unique)")
        else:
            positions[placed.position] = i
        bricks.append(placed)
    return bricks


def _placed_brick(table: object, path: tuple, default_name: str, need_position: bool,
                  messages: list[str]) -> PlacedBrick | None:
    here = field_path(path)
    if not isinstance(table, dict):
        messages.append(f"{here}: must be a table (got {_kind(table)})")
        return None
    table = dict(table)
    failed = False
    name = table.pop("name", default_name)
    if not isinstance(name, str) or not _NAME.match(name):
        messages.append(f"{here}.name: must be a string of 1 to 64 letters, digits, '_', '-' or '.', not starting "
                        f"with '.' or '-' (got {_short(name)})")
        failed = True
    if "position" in table:
        position = table.pop("position")
        if (not isinstance(position, list) or len(position) != 3
                or not all(isinstance(p, int) and not isinstance(p, bool) for p in position)):
            messages.append(f"{here}.position: must be three integers [i, j, k] (lattice cells; got {_short(position)})")
            failed = True
        elif any(abs(p) > POSITION_LIMIT for p in position):
            messages.append(f"{here}.position: each coordinate must be between -{POSITION_LIMIT} and {POSITION_LIMIT}")
            failed = True
    elif need_position:
        messages.append(f"{here}.position: required for [[bricks]] entries: three integers [i, j, k]")
        failed = True
        position = [0, 0, 0]
    else:
        position = [0, 0, 0]

    rings = table.get("rings")
    origin: list[int] = []
    if isinstance(rings, list):
        expanded = []
        for i, ring in enumerate(rings):
            faces = _ring_faces(ring)
            if faces is None:
                expanded.append(ring)
                origin.append(i)
                continue
            if not faces:
                messages.append(f"{here}.rings[{i}].face: must be a face (+x -x +y -y +z -z), \"all\", or a "
                                f"non-empty list of faces (got {_short(ring['face'])})")
                failed = True
                continue
            for face in faces:
                expanded.append({**ring, "face": face})
                origin.append(i)
        table["rings"] = expanded
    try:
        spec = BrickSpec.model_validate(table)
    except ValidationError as error:
        for message in validation_messages(error, prefix=path, model=BrickSpec, extra_keys=("name", "position")):
            messages.append(_RING_INDEX.sub(lambda m: f"rings[{_origin(origin, m.group(1))}]", message))
        return None
    except (TypeError, ValueError, OverflowError) as error:  # defensive: a validator tripping on odd input
        messages.append(f"{here}: {error}")
        return None
    if failed:
        return None
    return PlacedBrick(name=name, position=tuple(position), spec=spec)  # type: ignore[arg-type]


def _ring_faces(ring: object) -> list[str] | None:
    """Faces a ring entry expands to (``"all"`` → six, a list → each), ``[]`` if the list is bad, None if no expansion."""
    if not isinstance(ring, dict) or "face" not in ring:
        return None
    face = ring["face"]
    if face == "all":
        return [f.value for f in Face]
    if isinstance(face, list):
        if face and all(isinstance(f, str) and f in {g.value for g in Face} for f in face) and len(set(face)) == len(face):
            return list(face)
        return []
    return None


def _origin(origin: list[int], index: str) -> int:
    i = int(index)
    return origin[i] if i < len(origin) else i


def _optional_table(name: str, model: type[BaseModel], table: object, messages: list[str]) -> Any:
    if not isinstance(table, dict):
        messages.append(f"{name}: must be a table (got {_kind(table)})")
        return None
    try:
        return model.model_validate(table)
    except ValidationError as error:
        messages.extend(validation_messages(error, prefix=(name,), model=model))
    except (TypeError, ValueError, OverflowError) as error:
        messages.append(f"{name}: {error}")
    return None


def _kind(value: object) -> str:
    return {dict: "a table", list: "an array", str: "a string", bool: "a boolean", int: "an integer",
            float: "a float"}.get(type(value), type(value).__name__)


def _short(value: object, limit: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_string(key)


# ---------------------------------------------------------------------------------------------- dumping


def dumps_project(project: Project) -> str:
    """The project as normalized TOML (every value explicit; ``load(dump(p)) == p``)."""
    data: dict[str, Any] = {}
    if len(project.bricks) == 1 and project.bricks[0].name == "brick" and project.bricks[0].position == (0, 0, 0):
        data["brick"] = _brick_table(project.bricks[0], with_position=False)
    else:
        data["bricks"] = [_brick_table(b, with_position=True) for b in project.bricks]
    data["solver"] = {k: v for k, v in _model_table(project.solver).items() if k not in BRICK_IGNORED_SOLVER_KEYS}
    for name in ("printer", "fixator", "rig", "assembly"):
        value = getattr(project, name)
        if value is not None:
            data[name] = _model_table(value)
    header = f"# LiquiFab project (normalized from {Path(project.source).name})\n"
    if project.solver.edge_length_mm is None:
        sizes = sorted({b.spec.size for b in project.bricks})
        header += (f"# solver.edge_length_mm is unset: each brick's finest edge is size/40 "
                   f"({', '.join(f'{x / 40:g} mm' for x in sizes)})\n")
    header += "\n"
    return header + dumps_toml(data)


def _ring_tables(spec: BrickSpec) -> list[dict]:
    rings = [r.model_dump(mode="json", exclude_none=True) for r in spec.rings]
    for ring in rings:
        ring["center"] = [float(c) for c in ring["center"]]
    if len(rings) == 6:
        first = {k: v for k, v in rings[0].items() if k != "face"}
        if {r["face"] for r in rings} == {f.value for f in Face} and all(
                {k: v for k, v in r.items() if k != "face"} == first for r in rings):
            return [{"face": "all", **first}]
    return rings


def _brick_table(placed: PlacedBrick, with_position: bool) -> dict:
    spec = placed.spec
    table: dict[str, Any] = {}
    if with_position:
        table["name"] = placed.name
        table["position"] = list(placed.position)
    table["size"] = spec.size
    table["model"] = spec.model
    if spec.volume is not None:
        table["volume"] = spec.volume
    table["edge_margin"] = spec.edge_margin
    table["rings"] = _ring_tables(spec)
    return table


def _model_table(value: Any) -> dict:
    if isinstance(value, BaseModel):
        return _drop_none(value.model_dump(mode="json", exclude_none=True))
    if hasattr(value, "to_table"):
        return _drop_none(value.to_table())
    if isinstance(value, Mapping):
        return _drop_none(dict(value))
    raise TypeError(f"cannot write {type(value).__name__} as a TOML table")


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [_drop_none(v) for v in value if v is not None]
    return value


def dumps_toml(data: Mapping[str, Any]) -> str:
    """A small TOML writer (``tomllib`` only reads): tables, arrays of tables, inline arrays and tables,
    strings, booleans, integers and finite floats. Non-finite floats are written as ``nan``/``inf``."""
    lines: list[str] = []
    _emit_table(lines, (), data)
    return "\n".join(lines).strip("\n") + "\n"


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list | tuple) and bool(value) and all(isinstance(v, Mapping) for v in value)


def _emit_table(lines: list[str], path: tuple[str, ...], table: Mapping[str, Any]) -> None:
    simple = [(k, v) for k, v in table.items() if not isinstance(v, Mapping) and not _is_table_array(v)]
    nested = [(k, v) for k, v in table.items() if isinstance(v, Mapping)]
    arrays = [(k, v) for k, v in table.items() if _is_table_array(v)]
    for key, value in simple:
        lines.append(f"{_key(key)} = {_toml_value(value)}")
    for key, value in nested:
        sub = (*path, _key(key))
        lines.append("")
        lines.append(f"[{'.'.join(sub)}]")
        _emit_table(lines, sub, value)
    for key, value in arrays:
        sub = (*path, _key(key))
        for item in value:
            lines.append("")
            lines.append(f"[[{'.'.join(sub)}]]")
            _emit_table(lines, sub, item)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, Mapping):
        return "{ " + ", ".join(f"{_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }" if value else "{}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if hasattr(value, "isoformat"):  # dates and times are TOML values too
        return value.isoformat()
    raise TypeError(f"cannot write {type(value).__name__} as a TOML value")


_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _toml_string(text: str) -> str:
    out = []
    for char in text:
        if char in _ESCAPES:
            out.append(_ESCAPES[char])
        elif ord(char) < 0x20 or ord(char) == 0x7F:
            out.append(f"\\u{ord(char):04x}")
        elif 0xD800 <= ord(char) <= 0xDFFF:
            out.append("\\ufffd")  # a lone surrogate is not a Unicode scalar value; TOML cannot carry it
        else:
            out.append(char)
    return '"' + "".join(out) + '"'

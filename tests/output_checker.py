"""An independent checker of a multi-brick build output folder (``liquifab build … -o DIR``).

It reads only the written files — ``plan.json``, ``steps/*/placement.json``, the fixator part meshes, the solved
bodies (``solutions/<brick>/solution.ply`` / ``.json``), ``rig.gcode``, ``assembly.step`` and each fixator's
``bom.csv``, ``drawings/``, 3MFs and ``instructions.md`` — and checks that they
agree with each other and with the physics of building bricks one after the other on a cubic lattice. It imports
none of the project's packages (the face frames, the flood fill, the PLY reader, the sweeps are written here again),
so a bug in the product cannot hide itself by being repeated in the check.

    >>> from pathlib import Path
    >>> problems = check_output(Path("out/small-assembly"))     # doctest: +SKIP
    >>> print("\\n".join(problems) or "all good")               # doctest: +SKIP

Every problem is one line naming the step, the brick and the part or face, e.g.
``step 2 brick 'B': part 'ring_mx0': sits on -x, which is against cured brick 'A'``. A check whose file is missing
says ``… not checked: <why>`` after the line reporting the missing file. The checks, one function each:

0. :func:`check_plan_format` (while reading): steps numbered 1…n, unique bricks and positions, well-formed rings;
1. :func:`check_build_order`: ``against_cured`` / ``cured_neighbours`` follow from the build order, every later
   brick attaches through ring faces, rings on shared faces coincide;
2. :func:`check_held_faces_and_ports`: held faces = ring faces − cured faces, ports on held rings, inlet and
   illumination faces reachable from outside (own 6-connected flood fill);
3. :func:`check_fixators`: placement.json agrees with plan.json, part files exist, no part on a cured face, every
   held ring has a ring part, parts do not overlap cured bodies and can be pulled out along their removal direction;
4. :func:`check_rig`: one ``rig.gcode`` section per step in order, ports as planned, no puncture / injection /
   inflation through a cured face;
5. :func:`check_assembly_step`: every brick once in ``assembly.step``, a valid closed solid, volume and centroid
   as solved;

6. :func:`check_documents`: in every variant folder, each printed part of bom.csv has its drawing (DXF, SVG, a
   page of drawings.pdf), the title blocks and 3MF names carry the BOM's part numbers, instructions.md names every
   part number and its pictures exist (:func:`check_fixator_documents`, also usable on a one-brick output folder);

and one more, :func:`check_bodies`: each step's liquid body is readable and closed, is as large as its
``solution.json`` and ``polymer_volume_mm3`` say, is wetted exactly on its rings' annuli, and does not overlap a
cured body.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections import Counter, deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# ------------------------------------------------------------------------------------------------ tolerances

RING_TOLERANCE_MM = 0.01
"""Largest mismatch of ring centres and radii across a shared face, and of wetted vertices off their annulus."""
COLLISION_TOLERANCE_MM3 = 1e-3
"""Intersection volume (manifold3d) above which a part or a body overlaps a cured body."""
VOLUME_TOLERANCE = 0.01
"""Relative volume difference allowed between a body, its solution.json, plan.json and assembly.step."""
CENTROID_TOLERANCE_MM = 1.0
"""Largest distance between a brick's centroid in assembly.step and the centroid of its solved body."""
TRANSFORM_TOLERANCE = 1e-6
"""A world_transform is rigid when its rotation is orthonormal to this and its last row is (0, 0, 0, 1)."""
SWEEP_SEARCH_MM = 5.0
"""Gap searched for by ``min_gap`` in one sweep step: a part that far from a body moves that far at once."""
SWEEP_STEP_MM = 0.5
"""Where the gap to a body is below this, the sweep samples translations at this step (≤ 1 mm) instead."""

PORT_ROLES = ("inlet", "inflation", "illumination")

# ------------------------------------------------------------------------------------------------ face frames

Vector = tuple[int, int, int]

FACE_FRAMES: dict[str, tuple[Vector, Vector, Vector]] = {
    #        normal       u axis      v axis      (README.md, "Face frames"; every frame right-handed)
    "+x": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "-x": ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    "+y": ((0, 1, 0), (0, 0, 1), (1, 0, 0)),
    "-y": ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    "+z": ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
    "-z": ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
}
FACES = tuple(FACE_FRAMES)
OPPOSITE = {"+x": "-x", "-x": "+x", "+y": "-y", "-y": "+y", "+z": "-z", "-z": "+z"}


def face_point(face: str, center: Iterable[float], size: float) -> np.ndarray:
    """The brick-frame point ``normal·L/2 + u·u_axis + v·v_axis`` of face-frame coordinates ``center = (u, v)``."""
    normal, u_axis, v_axis = (np.array(axis, float) for axis in FACE_FRAMES[face])
    u, v = center
    return normal * size / 2.0 + u * u_axis + v * v_axis


def neighbour_cell(position: Iterable[int], face: str) -> Vector:
    """The lattice cell across ``face`` of the brick at ``position``."""
    return tuple(int(p) + int(n) for p, n in zip(position, FACE_FRAMES[face][0]))  # type: ignore[return-value]


def fmt_pos(position: Iterable[int]) -> str:
    return "(" + ",".join(str(int(c)) for c in position) + ")"


def fmt_faces(faces: Iterable[str]) -> str:
    return "[" + ", ".join(sorted(faces)) + "]"


def label_face(label: str) -> str | None:
    """The face of a ring label ``"<face>#<k>"`` (None if the label is malformed)."""
    match = re.fullmatch(r"([+-][xyz])#(\d+)", str(label))
    return match.group(1) if match else None


# ------------------------------------------------------------------------------------------------ the plan


@dataclass(frozen=True)
class Ring:
    """One ring of a step's brick, brick frame: ``radii`` holds those of r_in, r_out, r given in plan.json."""

    label: str
    face: str
    center: tuple[float, float]
    radii: dict[str, float]

    @property
    def outer(self) -> float:
        return self.radii.get("r_out", self.radii.get("r", 0.0))


@dataclass
class Step:
    """One step of plan.json, parsed (``raw`` keeps the dictionary)."""

    number: int
    brick: str
    position: Vector
    rings: dict[str, Ring]
    held_faces: list[str]
    against_cured: list[str]
    cured_neighbours: list
    ports: dict
    fixator: str | None
    body: dict | None
    polymer_volume: float | None
    raw: dict

    @property
    def where(self) -> str:
        return f"step {self.number} brick '{self.brick}'"

    @property
    def ring_faces(self) -> set[str]:
        return {ring.face for ring in self.rings.values()}


@dataclass
class Body:
    """A step's liquid body in the habitat frame: the faces with label != 3 of its solution.ply."""

    vertices: np.ndarray
    faces: np.ndarray
    labels: np.ndarray
    volume: float
    centroid: np.ndarray
    _manifold: list = field(default_factory=list)

    @property
    def box(self) -> np.ndarray:
        return np.array([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    def manifold(self):
        """The body as a manifold3d solid (None if manifold3d rejects the mesh), built once."""
        if not self._manifold:
            self._manifold.append(to_manifold(self.vertices, self.faces))
        return self._manifold[0]


@dataclass
class Output:
    """A read output folder: plan.json's steps in build order, and the lazily read bodies and part meshes."""

    folder: Path
    size: float
    steps: list[Step]
    raw: dict
    _bodies: dict[int, tuple[Body | None, str | None]] = field(default_factory=dict)
    _meshes: dict[Path, tuple[np.ndarray, np.ndarray] | str] = field(default_factory=dict)
    _first_at: dict[Vector, Step] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for step in self.steps:
            self._first_at.setdefault(step.position, step)

    def earlier(self, step: Step) -> list[Step]:
        return [s for s in self.steps if s.number < step.number]

    def cured_faces(self, step: Step) -> dict[str, Step]:
        """Face → the step of the brick across it, for the neighbours built before ``step`` (from positions)."""
        across = {face: self._first_at.get(neighbour_cell(step.position, face)) for face in FACES}
        return {face: other for face, other in across.items() if other is not None and other.number < step.number}

    def free_faces(self, step: Step) -> set[str]:
        """Faces with rings of ``step``'s brick that no earlier brick covers: what the fixator must hold."""
        return step.ring_faces - set(self.cured_faces(step))

    def lattice_box(self) -> np.ndarray:
        """The bounding box of every brick's cube, habitat frame, mm: [[x, y, z]min, [x, y, z]max]."""
        cells = np.array([s.position for s in self.steps], float)
        return np.array([cells.min(axis=0) * self.size - self.size / 2, cells.max(axis=0) * self.size + self.size / 2])

    def body(self, step: Step) -> tuple[Body | None, str | None]:
        """The step's body, or None and why it is not available (read once)."""
        if step.number not in self._bodies:
            self._bodies[step.number] = load_body(self.folder, step)
        return self._bodies[step.number]

    def part_mesh(self, path: Path) -> tuple[np.ndarray, np.ndarray] | str:
        """(vertices, faces) of a part STL in its file frame, or why it cannot be read (read once)."""
        if path not in self._meshes:
            try:
                self._meshes[path] = read_stl(path)
            except Exception as error:  # noqa: BLE001 - any unreadable file is a problem to report
                self._meshes[path] = f"cannot read {path.name}: {error}"
        return self._meshes[path]


def _number(value) -> float | None:
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) else None


def _parse_rings(raw_rings, where: str, problems: list[str]) -> dict[str, Ring]:
    rings: dict[str, Ring] = {}
    for index, raw in enumerate(raw_rings if isinstance(raw_rings, list) else []):
        label = str(raw.get("label", "")) if isinstance(raw, dict) else ""
        face = raw.get("face") if isinstance(raw, dict) else None
        center = raw.get("center") if isinstance(raw, dict) else None
        radii = {key: _number(raw.get(key)) for key in ("r_in", "r_out", "r")} if isinstance(raw, dict) else {}
        radii = {key: value for key, value in radii.items() if value is not None}
        if face not in FACE_FRAMES or not (isinstance(center, list) and len(center) == 2
                                           and all(_number(c) is not None for c in center)) or not radii:
            problems.append(f"{where}: rings[{index}] is malformed (needs label, face, center [u, v], radii): {raw!r}")
            continue
        if label_face(label) != face:
            problems.append(f"{where}: ring {label!r} on {face}: the label must be '<face>#<k>' with its own face")
        if label in rings:
            problems.append(f"{where}: ring label {label!r} used twice")
        rings[label] = Ring(label, face, (float(center[0]), float(center[1])), radii)
    if not isinstance(raw_rings, list) or not raw_rings:
        problems.append(f"{where}: no rings")
    return rings


def _parse_step(raw, index: int, problems: list[str]) -> Step | None:
    if not isinstance(raw, dict):
        problems.append(f"plan.json: steps[{index}] is not an object")
        return None
    number, brick, position = raw.get("step"), raw.get("brick"), raw.get("position")
    where = f"step {number} brick '{brick}'"
    if not isinstance(number, int) or not isinstance(brick, str) or not (
            isinstance(position, list) and len(position) == 3 and all(isinstance(c, int) for c in position)):
        problems.append(f"plan.json: steps[{index}] needs an int 'step', a 'brick' name and an integer [i, j, k] "
                        f"'position': {({k: raw.get(k) for k in ('step', 'brick', 'position')})!r}")
        return None
    lists = {}
    for key in ("held_faces", "against_cured"):
        value = raw.get(key)
        if not (isinstance(value, list) and all(face in FACE_FRAMES for face in value)):
            problems.append(f"{where}: {key} must be a list of faces (+x -x +y -y +z -z), got {value!r}")
            value = [face for face in value if face in FACE_FRAMES] if isinstance(value, list) else []
        lists[key] = list(value)
    ports = raw.get("ports")
    if not isinstance(ports, dict):
        problems.append(f"{where}: ports must be an object {{inlet, inflation, illumination}}, got {ports!r}")
        ports = {}
    neighbours = raw.get("cured_neighbours")
    if not isinstance(neighbours, list):
        problems.append(f"{where}: cured_neighbours must be a list, got {neighbours!r}")
        neighbours = []
    body = raw.get("body")
    if not (isinstance(body, dict) and isinstance(body.get("file"), str)):
        problems.append(f"{where}: body must be {{file, world_transform}}, got {body!r}")
        body = None
    fixator = raw.get("fixator")
    return Step(number, brick, tuple(position), _parse_rings(raw.get("rings"), where, problems), lists["held_faces"],
                lists["against_cured"], neighbours, ports, fixator if isinstance(fixator, str) else None, body,
                _number(raw.get("polymer_volume_mm3")), raw)


def read_output(folder: Path) -> tuple[Output | None, list[str]]:
    """Read plan.json of ``folder``; (None, problems) when there is nothing to check against."""
    path = Path(folder) / "plan.json"
    if not path.is_file():
        return None, ["plan.json: missing", "everything: not checked: plan.json is missing"]
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        return None, [f"plan.json: unreadable: {error}", "everything: not checked: plan.json is unreadable"]
    size = _number(raw.get("size_mm")) if isinstance(raw, dict) else None
    if size is None or size <= 0 or not isinstance(raw.get("steps"), list) or not raw["steps"]:
        return None, ["plan.json: needs a positive 'size_mm' and a non-empty 'steps' list",
                      "everything: not checked: plan.json has no steps"]
    problems: list[str] = []
    steps = [step for index, item in enumerate(raw["steps"]) if (step := _parse_step(item, index, problems))]
    output = Output(Path(folder), size, steps, raw)
    problems += check_plan_format(output)
    return output, problems


def check_plan_format(out: Output) -> list[str]:
    """0. Steps numbered 1…n in order, ``bricks`` = n, unique brick names and positions, rings valid and inside
    their faces (``max(|u|, |v|) + r_out ≤ L/2``, ``r_in < r_out``)."""
    problems = []
    numbers = [s.number for s in out.steps]
    if numbers != list(range(1, len(out.steps) + 1)):
        problems.append(f"plan.json: steps must be numbered 1…{len(out.steps)} in order, got {numbers}")
    if out.raw.get("bricks") != len(out.raw["steps"]):
        problems.append(f"plan.json: bricks = {out.raw.get('bricks')!r} but there are {len(out.raw['steps'])} steps")
    for what, values in (("brick", [s.brick for s in out.steps]), ("position", [fmt_pos(s.position) for s in out.steps])):
        for value, count in Counter(values).items():
            if count > 1:
                problems.append(f"plan.json: {what} {value} appears in {count} steps")
    for step in out.steps:
        for ring in step.rings.values():
            if "r_in" in ring.radii and "r_out" in ring.radii and not 0 < ring.radii["r_in"] < ring.radii["r_out"]:
                problems.append(f"{step.where}: ring {ring.label}: needs 0 < r_in < r_out, got {ring.radii}")
            reach = max(abs(ring.center[0]), abs(ring.center[1])) + ring.outer
            if reach > out.size / 2 + RING_TOLERANCE_MM:
                problems.append(f"{step.where}: ring {ring.label} at {ring.center} r {ring.outer:g} leaves its face "
                                f"(reaches {reach:g} mm from the face centre, half side {out.size / 2:g})")
    return problems


# ------------------------------------------------------------------------------------------------ 1. build order


def _rings_match(a: Ring, b: Ring, a_point: np.ndarray, b_point: np.ndarray) -> bool:
    if float(np.linalg.norm(a_point - b_point)) > RING_TOLERANCE_MM or set(a.radii) != set(b.radii):
        return False
    return all(abs(a.radii[key] - b.radii[key]) <= RING_TOLERANCE_MM for key in a.radii)


def check_shared_rings(out: Output, a: Step, face: str, b: Step) -> list[str]:
    """Rings of ``a`` on ``face`` and of its neighbour ``b`` on the opposite face are the same circles: compared as
    habitat-frame points (so the (u, v) → (v, u) mirror is checked, not assumed), radii equal, both ways."""
    problems = []
    other = OPPOSITE[face]

    def world(step: Step, ring: Ring) -> np.ndarray:
        return np.array(step.position, float) * out.size + face_point(ring.face, ring.center, out.size)

    a_rings = [r for r in a.rings.values() if r.face == face]
    b_rings = [r for r in b.rings.values() if r.face == other]
    pair = f"bricks '{a.brick}' {fmt_pos(a.position)} {face} and '{b.brick}' {fmt_pos(b.position)} {other}"
    for mine, theirs, mine_step, their_step, their_face in ((a_rings, b_rings, a, b, other), (b_rings, a_rings, b, a, face)):
        for ring in mine:
            if not any(_rings_match(ring, candidate, world(mine_step, ring), world(their_step, candidate))
                       for candidate in theirs):
                u, v = ring.center
                problems.append(f"{pair}: ring {ring.label} of '{mine_step.brick}' at ({u:g}, {v:g}) {ring.radii} has no "
                                f"matching ring on '{their_step.brick}' (expected on {their_face} at ({v:g}, {u:g}))")
    return problems


def check_build_order(out: Output) -> list[str]:
    """1. ``against_cured`` = the faces whose lattice neighbour was built in an earlier step; ``cured_neighbours``
    names exactly those bricks, positions and faces; every brick after the first attaches to an earlier one through a
    face where both have rings; rings on every shared face of the structure coincide."""
    problems = []
    by_position = {s.position: s for s in reversed(out.steps)}  # the first step at a position wins
    for index, step in enumerate(out.steps):
        cured = out.cured_faces(step)
        if sorted(step.against_cured) != sorted(cured):
            named = ", ".join(f"{f}: '{s.brick}' {fmt_pos(s.position)} step {s.number}" for f, s in sorted(cured.items()))
            problems.append(f"{step.where}: against_cured is {fmt_faces(step.against_cured)} but the build order gives "
                            f"{fmt_faces(cured)} ({named or 'no cured neighbour'})")
        expected = {(s.brick, fmt_pos(s.position), face, OPPOSITE[face]) for face, s in cured.items()}
        given = set()
        for entry in step.cured_neighbours:
            try:
                given.add((str(entry["brick"]), fmt_pos(entry["position"]), str(entry["face"]), str(entry["neighbour_face"])))
            except (KeyError, TypeError, ValueError):
                problems.append(f"{step.where}: cured_neighbours entry {entry!r} needs brick, position, face, neighbour_face")
        for brick, position, face, neighbour_face in sorted(given - expected):
            problems.append(f"{step.where}: cured_neighbours lists '{brick}' {position} on {face} / {neighbour_face}, "
                            "which is not a brick built earlier across that face")
        for brick, position, face, neighbour_face in sorted(expected - given):
            problems.append(f"{step.where}: cured_neighbours misses '{brick}' {position} on {face} / {neighbour_face}")
        if index > 0 and not any(face in step.ring_faces and OPPOSITE[face] in s.ring_faces for face, s in cured.items()):
            problems.append(f"{step.where}: touches no earlier brick through a face where both have rings "
                            f"(cured neighbours: {fmt_faces(cured) if cured else 'none'}): nothing to pin on")
    for step in out.steps:
        for face in ("+x", "+y", "+z"):
            neighbour = by_position.get(neighbour_cell(step.position, face))
            if neighbour is not None and by_position.get(step.position) is step:
                problems += check_shared_rings(out, step, face, neighbour)
    return problems


# ------------------------------------------------------------------------------------------------ 2. held faces, ports


def reachable_from_outside(positions: list[Vector], queries: list[list[Vector]]) -> list[list[bool]]:
    """For each step ``s`` (bricks ``positions[:s + 1]`` built), whether each cell of ``queries[s]`` is empty and
    6-connected through empty cells to the outside of the lattice bounding box grown by one cell.

    Computed backwards: all bricks present, one flood fill from a corner of the grown box (its boundary layer is
    empty, hence connected); then bricks are taken away last first and the fill grows from each freed cell that
    touches the reached region — reachability only grows, so every cell is visited once.

        >>> reachable_from_outside([(0, 0, 0), (1, 0, 0)], [[(1, 0, 0)], [(2, 0, 0)]])
        [[True], [True]]
    """
    cells = np.array(positions)
    low, high = cells.min(axis=0) - 1, cells.max(axis=0) + 1
    occupied = Counter(positions)
    reached: set[Vector] = set()
    steps_6 = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]

    def inside(cell: Vector) -> bool:
        return all(lo <= c <= hi for c, lo, hi in zip(cell, low, high))

    def fill(seed: Vector) -> None:
        if not inside(seed) or occupied[seed] or seed in reached:
            return
        reached.add(seed)
        queue = deque([seed])
        while queue:
            cell = queue.popleft()
            for d in steps_6:
                nxt = (cell[0] + d[0], cell[1] + d[1], cell[2] + d[2])
                if inside(nxt) and not occupied[nxt] and nxt not in reached:
                    reached.add(nxt)
                    queue.append(nxt)

    fill(tuple(int(c) for c in low))
    answers: list[list[bool]] = [[] for _ in positions]
    for s in reversed(range(len(positions))):
        answers[s] = [tuple(q) in reached for q in queries[s]]
        cell = positions[s]
        occupied[cell] -= 1
        if not occupied[cell] and any((cell[0] + d[0], cell[1] + d[1], cell[2] + d[2]) in reached for d in steps_6):
            fill(cell)
    return answers


def check_held_faces_and_ports(out: Output) -> list[str]:
    """2. ``held_faces`` = faces with rings − cured faces; the three ports are rings on free faces; the inlet's and
    the illumination port's faces open onto a cell connected to the outside at that step."""
    problems = []
    queries: list[list[Vector]] = []
    asked: list[list[tuple[str, str, str]]] = []
    for step in out.steps:
        cured, free = out.cured_faces(step), out.free_faces(step)  # free: ring faces not against a cured brick
        if sorted(step.held_faces) != sorted(free):
            problems.append(f"{step.where}: held_faces is {fmt_faces(step.held_faces)} but its ring faces minus the "
                            f"cured ones are {fmt_faces(free)}")
        queries.append([])
        asked.append([])
        for role in PORT_ROLES:
            label = step.ports.get(role)
            ring = step.rings.get(label) if isinstance(label, str) else None
            if ring is None:
                problems.append(f"{step.where}: {role} port {label!r} is not a ring of the brick "
                                f"(rings: {', '.join(sorted(step.rings)) or 'none'})")
            elif ring.face in cured:
                problems.append(f"{step.where}: {role} port {label} is on {ring.face}, against cured brick "
                                f"'{cured[ring.face].brick}' {fmt_pos(cured[ring.face].position)}")
            elif role != "inflation":
                queries[-1].append(neighbour_cell(step.position, ring.face))
                asked[-1].append((role, label, ring.face))
    answers = reachable_from_outside([s.position for s in out.steps], queries)
    for step, step_asked, step_answers in zip(out.steps, asked, answers):
        for (role, label, face), reachable in zip(step_asked, step_answers):
            if not reachable:
                problems.append(f"{step.where}: {role} port {label} on {face} faces cell "
                                f"{fmt_pos(neighbour_cell(step.position, face))}, which is enclosed at this step "
                                "(not connected to the outside through empty cells)")
    return problems


# ------------------------------------------------------------------------------------------------ meshes


PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2", "ushort": "u2",
             "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4",
             "double": "f8", "float64": "f8"}


def read_ply(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """Every element of a PLY file (ascii, binary little or big endian) as {element: {property: array}}; a list
    property (``vertex_indices``) becomes an (n, k) array when all lists have length k, else an object array.

        >>> read_ply(Path("solutions/B/solution.ply"))["face"]["label"]      # doctest: +SKIP
    """
    data = Path(path).read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise ValueError("not a PLY file")
    body_start = data.index(b"\n", end) + 1
    elements: list[tuple[str, int, list[tuple]]] = []
    fmt = ""
    for line in data[:end].decode("ascii", "replace").splitlines():
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and words[1] == "list":
            elements[-1][2].append((words[4], PLY_TYPES[words[2]], PLY_TYPES[words[3]]))
        elif words[0] == "property":
            elements[-1][2].append((words[2], PLY_TYPES[words[1]]))
    if fmt == "ascii":
        return _ply_ascii(data[body_start:], elements)
    if fmt not in ("binary_little_endian", "binary_big_endian"):
        raise ValueError(f"unknown PLY format {fmt!r}")
    order = "<" if fmt == "binary_little_endian" else ">"
    result: dict[str, dict[str, np.ndarray]] = {}
    offset = body_start
    for name, count, props in elements:
        values, offset = _ply_binary_element(data, offset, count, props, order)
        result[name] = values
    return result


def _ply_binary_element(data: bytes, offset: int, count: int, props: list[tuple], order: str):
    """One binary element: a structured read when every list has the length of the first record, else record by
    record."""
    fixed = []
    probe = offset
    for prop in props:
        if len(prop) == 3:  # list: its length is the first record's count
            n = int(np.frombuffer(data, order + prop[1], 1, probe)[0]) if count else 0
            fixed.append((prop[0] + "#n", order + prop[1]))
            fixed.append((prop[0], order + prop[2], (n,)))
            probe += np.dtype(prop[1]).itemsize + n * np.dtype(prop[2]).itemsize
        else:
            fixed.append((prop[0], order + prop[1]))
            probe += np.dtype(prop[1]).itemsize
    dtype = np.dtype(fixed)
    if offset + count * dtype.itemsize <= len(data):
        records = np.frombuffer(data, dtype, count, offset)
        lists = [p for p in props if len(p) == 3]
        if all((records[p[0] + "#n"] == records.dtype[p[0]].shape[0]).all() for p in lists):
            return {p[0]: np.array(records[p[0]]) for p in props}, offset + count * dtype.itemsize
    values: dict[str, list] = {p[0]: [] for p in props}
    for _ in range(count):
        for prop in props:
            if len(prop) == 3:
                n = int(np.frombuffer(data, order + prop[1], 1, offset)[0])
                offset += np.dtype(prop[1]).itemsize
                values[prop[0]].append(np.frombuffer(data, order + prop[2], n, offset).copy())
                offset += n * np.dtype(prop[2]).itemsize
            else:
                values[prop[0]].append(np.frombuffer(data, order + prop[1], 1, offset)[0])
                offset += np.dtype(prop[1]).itemsize
    return {k: _as_array(v, len(p) == 3) for (k, v), p in zip(values.items(), props)}, offset


def _as_array(values: list, is_list: bool) -> np.ndarray:
    if not is_list:
        return np.array(values)
    if values and len({len(v) for v in values}) == 1:
        return np.array(values)
    array = np.empty(len(values), dtype=object)
    array[:] = values
    return array


def _ply_ascii(text: bytes, elements: list[tuple[str, int, list[tuple]]]) -> dict[str, dict[str, np.ndarray]]:
    tokens = text.split()
    position = 0
    result = {}
    for name, count, props in elements:
        values: dict[str, list] = {p[0]: [] for p in props}
        for _ in range(count):
            for prop in props:
                if len(prop) == 3:
                    n = int(tokens[position])
                    values[prop[0]].append(np.array(tokens[position + 1:position + 1 + n], dtype=prop[2]))
                    position += 1 + n
                else:
                    values[prop[0]].append(np.array(tokens[position]).astype(prop[1]))
                    position += 1
        result[name] = {k: _as_array(v, len(p) == 3) for (k, v), p in zip(values.items(), props)}
    return result


def ply_triangles(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(vertices, triangles, per-triangle label or None) of a PLY mesh; polygons are split into fans."""
    elements = read_ply(path)
    vertex, face = elements["vertex"], elements["face"]
    vertices = np.column_stack([vertex["x"], vertex["y"], vertex["z"]]).astype(float)
    indices = face.get("vertex_indices", face.get("vertex_index"))
    if indices is None:
        raise ValueError("faces have no vertex_indices")
    label = face.get("label")
    polygons = [np.asarray(p, np.int64) for p in indices] if indices.dtype == object else None
    if polygons is None and indices.shape[1] == 3:
        return vertices, indices.astype(np.int64), None if label is None else label.astype(np.int64)
    triangles, labels = [], []
    for k, polygon in enumerate(polygons if polygons is not None else indices):
        for i in range(1, len(polygon) - 1):
            triangles.append((polygon[0], polygon[i], polygon[i + 1]))
            labels.append(0 if label is None else int(label[k]))
    return vertices, np.array(triangles, np.int64).reshape(-1, 3), None if label is None else np.array(labels)


def read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, triangles) of an STL file, vertices merged (trimesh)."""
    import trimesh

    mesh = trimesh.load(str(path), force="mesh")
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64)


def merge_vertices(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices at identical coordinates made one; unused vertices dropped."""
    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    faces = inverse.ravel()[faces]
    used, remap = np.unique(faces, return_inverse=True)
    return unique[used], remap.reshape(faces.shape)


def closure_problem(faces: np.ndarray) -> str | None:
    """Why a triangle mesh is not a closed, consistently oriented surface (None if it is)."""
    if not len(faces):
        return "no triangles"
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]).astype(np.int64)
    base = int(directed.max()) + 1
    undirected = np.sort(directed, axis=1)
    uses = np.unique(undirected[:, 0] * base + undirected[:, 1], return_counts=True)[1]
    same_way = np.unique(directed[:, 0] * base + directed[:, 1], return_counts=True)[1]
    open_edges, shared, repeated = int((uses == 1).sum()), int((uses > 2).sum()), int((same_way > 1).sum())
    if open_edges or shared or repeated:
        return f"{open_edges} open edges, {shared} edges shared by > 2 triangles, {repeated} edges oriented alike twice"
    return None


def volume_and_centroid(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray]:
    """Enclosed volume (positive for outward normals) and volume centroid, by tetrahedra to the origin."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    six = np.einsum("ij,ij->i", a, np.cross(b, c))
    volume = float(six.sum() / 6.0)
    centroid = ((a + b + c) * six[:, None]).sum(axis=0) / (24.0 * volume) if volume else np.full(3, np.nan)
    return volume, centroid


def to_manifold(vertices: np.ndarray, faces: np.ndarray):
    """A manifold3d solid of the mesh (double precision input), or None if manifold3d rejects it."""
    import manifold3d

    try:
        solid = manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.ascontiguousarray(vertices, np.float64),
                                                      tri_verts=np.ascontiguousarray(faces, np.uint32)))
    except Exception:  # noqa: BLE001 - manifold3d raises on some broken meshes instead of setting a status
        return None
    return solid if solid.status() == manifold3d.Error.NoError else None


def parse_transform(raw, what: str) -> tuple[np.ndarray | None, str | None]:
    """A rigid 4×4 transform (rotation with det +1, last row 0 0 0 1), or None and the problem."""
    try:
        matrix = np.array(raw, float)
    except (TypeError, ValueError):
        return None, f"{what}: world_transform is not a 4×4 matrix: {raw!r}"
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        return None, f"{what}: world_transform is not a finite 4×4 matrix: {raw!r}"
    rotation = matrix[:3, :3]
    if (np.abs(matrix[3] - [0, 0, 0, 1]).max() > TRANSFORM_TOLERANCE
            or np.abs(rotation @ rotation.T - np.eye(3)).max() > TRANSFORM_TOLERANCE
            or np.linalg.det(rotation) < 0):
        return None, f"{what}: world_transform is not a rigid motion (rotation and translation): {matrix.tolist()}"
    return matrix, None


def apply(matrix: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    return vertices @ matrix[:3, :3].T + matrix[:3, 3]


def load_body(folder: Path, step: Step) -> tuple[Body | None, str | None]:
    """A step's liquid body in the habitat frame (faces with label != 3, vertices merged), or None and why not."""
    if step.body is None:
        return None, f"{step.where}: body: not checked: plan.json gives no body file"
    path = folder / step.body["file"]
    if not path.is_file():
        return None, f"{step.where}: body file {step.body['file']} is missing"
    matrix, problem = parse_transform(step.body.get("world_transform"), f"{step.where}: body")
    if matrix is None:
        return None, problem
    try:
        vertices, faces, labels = ply_triangles(path)
    except Exception as error:  # noqa: BLE001 - any unreadable file is a problem to report
        return None, f"{step.where}: body file {step.body['file']} is unreadable: {error}"
    if labels is None:
        return None, f"{step.where}: body file {step.body['file']} has no per-face 'label' (0 outer 1 inner 2 wetted 3 closure)"
    keep = labels != 3
    vertices, faces = merge_vertices(apply(matrix, vertices), faces[keep])
    volume, centroid = volume_and_centroid(vertices, faces)
    return Body(vertices, faces, labels[keep], volume, centroid), None


def solution_volume(out: Output, step: Step) -> tuple[float | None, str]:
    """volume_mm3 of the step's solution.json (next to its body file, else solutions/<brick>/), and its path."""
    candidates = ([out.folder / Path(step.body["file"]).parent / "solution.json"] if step.body else []) + [
        out.folder / "solutions" / step.brick / "solution.json"]
    for path in candidates:
        if path.is_file():
            try:
                return _number(json.loads(path.read_text(encoding="utf-8")).get("volume_mm3")), str(path.relative_to(out.folder))
            except (OSError, ValueError, AttributeError):
                return None, str(path.relative_to(out.folder))
    return None, str(candidates[0].relative_to(out.folder))


def boxes_overlap(a: np.ndarray, b: np.ndarray, margin: float = 0.0) -> bool:
    return bool((a[0] <= b[1] + margin).all() and (b[0] <= a[1] + margin).all())


def overlap_volume(a, b) -> float:
    """Intersection volume of two manifold3d solids, mm³."""
    return float((a ^ b).volume())


# ------------------------------------------------------------------------------------------------ bodies


def check_bodies(out: Output) -> list[str]:
    """Each step's body: readable, closed and outward (label != 3 faces), volume as in its solution.json and as
    plan.json's polymer_volume_mm3 (1 %), wetted (label 2) exactly on the annuli of its rings — which also checks the
    body's world_transform — and not overlapping the bodies cured before it."""
    problems = []
    for step in out.steps:
        body, problem = out.body(step)
        if body is None:
            problems.append(problem)
            continue
        closure = closure_problem(body.faces)
        if closure:
            problems.append(f"{step.where}: body {step.body['file']} is not a closed surface: {closure}")
        if body.volume <= 0:
            problems.append(f"{step.where}: body {step.body['file']} encloses {body.volume:.1f} mm³: inside out or empty")
            continue
        solved, source = solution_volume(out, step)
        if solved is None:
            problems.append(f"{step.where}: {source} is missing or has no volume_mm3")
        elif abs(body.volume - solved) > VOLUME_TOLERANCE * solved:
            problems.append(f"{step.where}: body encloses {body.volume:.1f} mm³ but {source} says {solved:.1f} mm³")
        if step.polymer_volume is None:
            problems.append(f"{step.where}: polymer_volume_mm3 missing in plan.json")
        elif abs(body.volume - step.polymer_volume) > VOLUME_TOLERANCE * body.volume:
            problems.append(f"{step.where}: polymer_volume_mm3 is {step.polymer_volume:.1f} but the body encloses "
                            f"{body.volume:.1f} mm³")
        problems += _check_wetted(out, step, body)
        for cured in out.earlier(step):
            other, _ = out.body(cured)
            if other is None or not boxes_overlap(body.box, other.box):
                continue
            if body.manifold() is None or other.manifold() is None:
                problems.append(f"{step.where}: body overlap with '{cured.brick}': not checked: a body is not a valid solid")
                continue
            volume = overlap_volume(body.manifold(), other.manifold())
            if volume > COLLISION_TOLERANCE_MM3:
                problems.append(f"{step.where}: body overlaps the cured body of '{cured.brick}' by {volume:.3f} mm³")
    return problems


def _check_wetted(out: Output, step: Step, body: Body) -> list[str]:
    """Wetted vertices lie on the annuli ``r_in ≤ ρ ≤ r_out`` of the step's rings (in the face planes) and every
    shell ring's annulus reaches both radii."""
    wetted = np.unique(body.faces[body.labels == 2])
    shell_rings = [r for r in step.rings.values() if "r_in" in r.radii and "r_out" in r.radii]
    if not shell_rings:
        return []
    if not len(wetted):
        return [f"{step.where}: body has no wetted (label 2) faces, but its rings are shell rings"]
    points = body.vertices[wetted]
    claimed = np.zeros(len(points), bool)
    problems = []
    centre = np.array(step.position, float) * out.size
    for ring in shell_rings:
        normal = np.array(FACE_FRAMES[ring.face][0], float)
        offset = points - (centre + face_point(ring.face, ring.center, out.size))
        height = offset @ normal
        radius = np.linalg.norm(offset - height[:, None] * normal, axis=1)
        mine = (np.abs(height) <= RING_TOLERANCE_MM) & (radius >= ring.radii["r_in"] - RING_TOLERANCE_MM) & (
            radius <= ring.radii["r_out"] + RING_TOLERANCE_MM)
        claimed |= mine
        if not mine.any():
            problems.append(f"{step.where}: ring {ring.label}: the body is not wetted on its annulus (no wetted vertex "
                            "there): body file or world_transform does not match the plan")
        elif (abs(radius[mine].min() - ring.radii["r_in"]) > RING_TOLERANCE_MM
              or abs(radius[mine].max() - ring.radii["r_out"]) > RING_TOLERANCE_MM):
            problems.append(f"{step.where}: ring {ring.label}: the wetted annulus spans radii "
                            f"{radius[mine].min():.3f}–{radius[mine].max():.3f}, "
                            f"not {ring.radii['r_in']:g}–{ring.radii['r_out']:g}")
    if not claimed.all():
        stray = points[~claimed][0]
        problems.append(f"{step.where}: {int((~claimed).sum())} wetted body vertices lie on no ring annulus "
                        f"(e.g. at {np.round(stray, 3).tolist()} in the habitat frame)")
    return problems


# ------------------------------------------------------------------------------------------------ 3. fixators


def removal_distance(box: np.ndarray, direction: np.ndarray, lattice: np.ndarray) -> float:
    """How far a box must travel along ``direction`` until it lies entirely outside the ``lattice`` box."""
    exits = []
    for axis in range(3):
        if direction[axis] > 0:
            exits.append((lattice[1, axis] - box[0, axis]) / direction[axis])
        elif direction[axis] < 0:
            exits.append((lattice[0, axis] - box[1, axis]) / direction[axis])
    return max(0.0, min(exits)) if exits else 0.0


def _travel_interval(box: np.ndarray, direction: np.ndarray, other: np.ndarray, margin: float) -> tuple[float, float]:
    """The translations t (along ``direction``) at which ``box + t·direction`` overlaps ``other`` grown by
    ``margin``; empty when lo > hi."""
    lo, hi = -math.inf, math.inf
    for axis in range(3):
        a, b = other[0, axis] - margin - box[1, axis], other[1, axis] + margin - box[0, axis]
        if abs(direction[axis]) < 1e-12:
            if a > 0 or b < 0:
                return 1.0, 0.0
            continue
        t1, t2 = sorted((a / direction[axis], b / direction[axis]))
        lo, hi = max(lo, t1), min(hi, t2)
    return lo, hi


def sweep_collision(part, part_box: np.ndarray, direction: np.ndarray, body, body_box: np.ndarray,
                    distance: float) -> tuple[float, float] | None:
    """The first translation ``t ≤ distance`` along ``direction`` at which the part overlaps the body by more
    than COLLISION_TOLERANCE_MM3, and that overlap; None if it passes.

    Conservative advancement: at each position the gap to the body (``Manifold.min_gap``, searched up to
    SWEEP_SEARCH_MM) is a distance the part can travel without touching it, so it jumps by the gap — exact, no
    sampling. Only where the gap is below SWEEP_STEP_MM (parts sliding along a body) it samples translations every
    SWEEP_STEP_MM (0.5 mm) and tests the intersection volume there. Outside the interval where the moving bounding
    box comes within SWEEP_SEARCH_MM of the body's, nothing is computed.
    """
    lo, hi = _travel_interval(part_box, direction, body_box, SWEEP_SEARCH_MM)
    t, hi = max(lo, 0.0), min(hi, distance)
    while t <= hi:
        moved = part.translate(tuple(float(c) for c in t * direction))
        gap = moved.min_gap(body, SWEEP_SEARCH_MM)
        if gap >= SWEEP_STEP_MM:
            t += gap
            continue
        volume = overlap_volume(moved, body)
        if volume > COLLISION_TOLERANCE_MM3:
            return t, volume
        t += SWEEP_STEP_MM
    return None


def _read_json(path: Path) -> tuple[dict | None, str | None]:
    if not path.is_file():
        return None, "missing"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        return None, f"unreadable: {error}"
    return (data, None) if isinstance(data, dict) else (None, "not a JSON object")


def check_fixators(out: Output) -> list[str]:
    """3. For each step: ``<fixator>/placement.json`` exists and repeats plan.json's facts; its variant folder and
    every part file (.stl and .3mf) exist; no part sits on (or holds a ring of) a cured face; every held ring has a
    ring part; no part, placed by its world_transform, overlaps a body cured before the step, nor hits one while
    pulled out along its removal_direction until it leaves the lattice box (:func:`sweep_collision`); and
    fixators/habitat-bom.csv lists every variant's parts."""
    problems = []
    lattice = out.lattice_box()
    used: dict[tuple[str, str], set[int]] = {}
    for step in out.steps:
        if step.fixator is None:
            problems.append(f"{step.where}: fixator: plan.json gives no fixator folder")
            problems.append(f"{step.where}: fixator: not checked: no placement.json")
            continue
        placement, why = _read_json(out.folder / step.fixator / "placement.json")
        if placement is None:
            problems.append(f"{step.where}: {step.fixator}/placement.json: {why}")
            problems.append(f"{step.where}: fixator: not checked: {step.fixator}/placement.json is {why.split(':')[0]}")
            continue
        problems += _check_placement_facts(out, step, placement)
        variant = str(placement.get("variant"))
        variant_folder = placement.get("variant_folder")
        if not isinstance(variant_folder, str) or not (out.folder / variant_folder).is_dir():
            problems.append(f"{step.where}: variant folder {variant_folder!r} is missing")
        else:
            for name in ("fixator.step", "bom.csv", "bom.md", "fixator.json"):
                if not (out.folder / variant_folder / name).is_file():
                    problems.append(f"{step.where}: {variant_folder}/{name} is missing")
        parts = placement.get("parts")
        if not isinstance(parts, list) or not parts:
            problems.append(f"{step.where}: placement.json has no parts")
            continue
        for name, count in Counter(str(p.get("name")) for p in parts if isinstance(p, dict)).items():
            if count > 1:
                problems.append(f"{step.where}: part name {name!r} used {count} times")
        for part in parts:
            if isinstance(part, dict):
                used.setdefault((variant, str(part.get("name"))), set()).add(step.number)
        problems += _check_part_faces(out, step, parts)
        problems += _check_part_collisions(out, step, parts, lattice)
    problems += _check_habitat_bom(out, used)
    return problems


def _check_placement_facts(out: Output, step: Step, placement: dict) -> list[str]:
    problems = []
    where = f"{step.where}: {step.fixator}/placement.json"
    expected = {"step": step.number, "brick": step.brick, "position": list(step.position), "size_mm": out.size,
                "ports": step.ports}
    for key, value in expected.items():
        if placement.get(key) != value:
            problems.append(f"{where}: {key} is {placement.get(key)!r} but plan.json says {value!r}")
    for key in ("held_faces", "against_cured"):
        given = placement.get(key)
        if not isinstance(given, list) or sorted(map(str, given)) != sorted(getattr(step, key)):
            problems.append(f"{where}: {key} is {given!r} but plan.json says {getattr(step, key)!r}")
    return problems


def _check_part_faces(out: Output, step: Step, parts: list) -> list[str]:
    """No part on a cured face (by the build order or by against_cured), ring parts hold free rings of their own
    face, every held ring has a ring part."""
    problems = []
    cured = out.cured_faces(step)
    blocked = set(cured) | set(step.against_cured)
    free = out.free_faces(step)
    holders: dict[str, list[str]] = {}
    for part in parts:
        if not isinstance(part, dict):
            problems.append(f"{step.where}: part entry {part!r} is not an object")
            continue
        name, face, ring, role = str(part.get("name")), part.get("face"), part.get("ring"), str(part.get("role", ""))
        if face is not None and face not in FACE_FRAMES:
            problems.append(f"{step.where}: part '{name}': face {face!r} is not a face")
        elif face in blocked:
            brick = f"cured brick '{cured[face].brick}'" if face in cured else "a cured brick (against_cured)"
            problems.append(f"{step.where}: part '{name}': sits on {face}, which is against {brick}")
        if ring is not None:
            target = step.rings.get(ring) if isinstance(ring, str) else None
            if target is None:
                problems.append(f"{step.where}: part '{name}': holds ring {ring!r}, which the brick does not have")
            elif target.face not in free:
                problems.append(f"{step.where}: part '{name}': holds ring {ring} on {target.face}, which is not a held face")
            elif face != target.face:
                problems.append(f"{step.where}: part '{name}': sits on {face} but holds ring {ring} on {target.face}")
            if role.startswith("ring"):
                holders.setdefault(str(ring), []).append(name)
        elif role.startswith("ring"):
            problems.append(f"{step.where}: part '{name}': a {role!r} part that names no ring")
    for label, ring in sorted(step.rings.items()):
        if ring.face in free and label not in holders:
            problems.append(f"{step.where}: held ring {label} on {ring.face} has no ring part")
    return problems


def _check_part_collisions(out: Output, step: Step, parts: list, lattice: np.ndarray) -> list[str]:
    problems = []
    cured = [(s, out.body(s)[0]) for s in out.earlier(step)]
    for part in parts:
        if not isinstance(part, dict):
            continue
        name = str(part.get("name"))
        file = part.get("file")
        path = out.folder / str(file)
        if not isinstance(file, str) or not path.is_file():
            problems.append(f"{step.where}: part '{name}': file {file!r} is missing")
            problems.append(f"{step.where}: part '{name}': collisions not checked: its file is missing")
            continue
        if not path.with_suffix(".3mf").is_file():
            problems.append(f"{step.where}: part '{name}': {Path(file).with_suffix('.3mf')} is missing")
        matrix, problem = parse_transform(part.get("world_transform"), f"{step.where}: part '{name}'")
        direction = np.array(part.get("removal_direction", []), float).ravel()
        if direction.shape != (3,) or not np.isfinite(direction).all() or abs(np.linalg.norm(direction) - 1) > 1e-6:
            problems.append(f"{step.where}: part '{name}': removal_direction {part.get('removal_direction')!r} "
                            "is not a unit vector")
            direction = None
        if matrix is None:
            problems.append(problem)
            continue
        if not cured:
            continue
        mesh = out.part_mesh(path)
        if isinstance(mesh, str):
            problems.append(f"{step.where}: part '{name}': {mesh}")
            continue
        vertices = apply(matrix, mesh[0])
        solid = to_manifold(vertices, mesh[1])
        if solid is None:
            problems.append(f"{step.where}: part '{name}': collisions not checked: {file} is not a closed solid mesh")
            continue
        box = np.array([vertices.min(axis=0), vertices.max(axis=0)])
        distance = removal_distance(box, direction, lattice) if direction is not None else 0.0
        for cured_step, body in cured:
            if body is None or body.manifold() is None:
                problems.append(f"{step.where}: part '{name}': collision with '{cured_step.brick}' not checked: its body "
                                "is not available as a solid")
                continue
            if boxes_overlap(box, body.box) and (volume := overlap_volume(solid, body.manifold())) > COLLISION_TOLERANCE_MM3:
                problems.append(f"{step.where}: part '{name}' ({part.get('face')}): overlaps the cured body of "
                                f"'{cured_step.brick}' by {volume:.3f} mm³")
                continue
            if direction is not None and (hit := sweep_collision(solid, box, direction, body.manifold(), body.box, distance)):
                problems.append(f"{step.where}: part '{name}' ({part.get('face')}): cannot be removed along "
                                f"{direction.tolist()}: after {hit[0]:.1f} mm it hits the cured body of '{cured_step.brick}' "
                                f"({hit[1]:.3f} mm³)")
    return problems


STEP_COUNT_COLUMNS = {"usedinsteps", "nsteps", "numsteps", "stepcount", "stepsused", "stepsusing"}
"""Header names (lower case, letters only) of a habitat-bom.csv column that counts the steps using a part."""
STEP_LIST_COLUMN = "steps"
"""Header of a habitat-bom.csv column that lists the step numbers using a part (e.g. ``1 3``)."""


def _check_habitat_bom(out: Output, used: dict[tuple[str, str], set[int]]) -> list[str]:
    """fixators/habitat-bom.csv has a row for every (variant, part) the steps use; a column counting steps
    (``used_in_steps``, ``n_steps`` …) holds the number of steps whose placement uses that part, a ``steps`` column
    their numbers."""
    path = out.folder / "fixators" / "habitat-bom.csv"
    if not path.is_file():
        return ["fixators/habitat-bom.csv: missing", "fixators/habitat-bom.csv: not checked: the file is missing"]
    rows = list(csv.DictReader(path.read_text(encoding="utf-8").splitlines()))
    problems = []
    header = list(rows[0].keys()) if rows else []
    count_columns = [c for c in header if c and re.sub(r"[^a-z]", "", c.lower()) in STEP_COUNT_COLUMNS]
    for (variant, part), steps in sorted(used.items()):
        row = next((r for r in rows if variant in r.values() and part in r.values()), None)
        what = f"fixators/habitat-bom.csv: variant {variant!r} part {part!r}"
        if row is None:
            problems.append(f"{what}: no row (the part is used in steps {sorted(steps)})")
            continue
        for column in count_columns:
            value = (row.get(column) or "").strip()
            if value.isdigit() and int(value) != len(steps):
                problems.append(f"{what}: {column} = {value}, but {len(steps)} steps use it ({sorted(steps)})")
        listed = (row.get(STEP_LIST_COLUMN) or "").strip()
        if listed and {int(n) for n in re.findall(r"\d+", listed)} != steps:
            problems.append(f"{what}: {STEP_LIST_COLUMN} = {listed!r}, but steps {sorted(steps)} use it")
    return problems


# ------------------------------------------------------------------------------------------------ 4. rig


@dataclass
class RigSection:
    """One ``; liquifab:step`` section of rig.gcode: its header, its ports line(s) and punctured membranes."""

    number: int
    label: str
    line: int
    ports: list[dict[str, str]] = field(default_factory=list)
    punctures: list[tuple[int, str]] = field(default_factory=list)


def parse_rig(text: str) -> tuple[list[RigSection], list[str]]:
    """Sections of rig.gcode from its comments only (``; liquifab:step N label``, ``; liquifab:ports k=v …``,
    ``… ; puncture membrane <label>``); the G-code commands are ignored.

        >>> parse_rig("; liquifab:step 1 A\\n; liquifab:ports inlet=+x#0\\nM760 P0 ; puncture membrane +x#0\\n")[0][0].punctures
        [(3, '+x#0')]
    """
    sections: list[RigSection] = []
    problems = []
    for number, line in enumerate(text.splitlines(), start=1):
        if ";" not in line:
            continue
        comment = line.split(";", 1)[1].strip()
        if match := re.match(r"liquifab:step\s+(\d+)\s*(.*)$", comment):
            sections.append(RigSection(int(match.group(1)), match.group(2).strip(), number))
            continue
        ports = re.match(r"liquifab:ports\s+(.*)$", comment)
        puncture = re.search(r"puncture membrane\s+(\S+)", comment)
        if (ports or puncture) and not sections:
            problems.append(f"rig.gcode line {number}: {comment!r} before the first '; liquifab:step' section")
            continue
        if ports:
            sections[-1].ports.append(dict(word.split("=", 1) for word in ports.group(1).split() if "=" in word))
        if puncture:
            sections[-1].punctures.append((number, puncture.group(1)))
    return sections, problems


def _names_brick(label: str, brick: str) -> bool:
    """Whether a section label names the brick: equal, or one of its words (split at spaces and : , / ( ) =)."""
    return label == brick or brick in re.split(r"[\s:,/()=]+", label) or label.endswith(("-" + brick, "_" + brick))


def check_rig(out: Output) -> list[str]:
    """4. rig.gcode has one section per step, in order, naming the step's brick; each section's ports line equals
    plan.json's ports; no port (inlet injects, inflation inflates, illumination lets the UV in) and no punctured
    membrane is a ring on a cured face; every punctured membrane is a ring on a held face."""
    path = out.folder / "rig.gcode"
    if not path.is_file():
        return ["rig.gcode: missing", "rig: not checked: rig.gcode is missing"]
    sections, problems = parse_rig(path.read_text(encoding="utf-8", errors="replace"))
    numbers = [s.number for s in sections]
    if numbers != [s.number for s in out.steps]:
        problems.append(f"rig.gcode: sections for steps {numbers}, but plan.json has steps {[s.number for s in out.steps]}")
    by_number = {}
    for section in sections:
        by_number.setdefault(section.number, section)
    for step in out.steps:
        section = by_number.get(step.number)
        if section is None:
            problems.append(f"{step.where}: rig.gcode has no '; liquifab:step {step.number}' section")
            continue
        where = f"{step.where}: rig.gcode line {section.line}"
        if not _names_brick(section.label, step.brick):
            problems.append(f"{where}: the section is labelled {section.label!r}, not brick '{step.brick}'")
        if len(section.ports) != 1:
            problems.append(f"{where}: {len(section.ports)} '; liquifab:ports' lines in the section (need one)")
        ports = section.ports[0] if section.ports else {}
        if section.ports and any(ports.get(role) != step.ports.get(role) for role in PORT_ROLES):
            problems.append(f"{where}: rig ports {ports} differ from plan.json's {step.ports}")
        cured = out.cured_faces(step)
        blocked = set(cured) | set(step.against_cured)
        free = out.free_faces(step)
        actions = [(role, label, section.line) for role, label in ports.items() if role in PORT_ROLES]
        actions += [("puncture", label, line) for line, label in section.punctures]
        verbs = {"inlet": "injects through", "inflation": "inflates through", "illumination": "illuminates through",
                 "puncture": "punctures"}
        for role, label, line in actions:
            face = label_face(label)
            if face in blocked:
                brick = f"cured brick '{cured[face].brick}'" if face in cured else "a cured brick (against_cured)"
                problems.append(f"{step.where}: rig.gcode line {line}: {verbs[role]} ring {label} on {face}, which is "
                                f"against {brick}")
            elif label not in step.rings:
                problems.append(f"{step.where}: rig.gcode line {line}: {verbs[role]} ring {label!r}, which the brick "
                                "does not have")
            elif role == "puncture" and step.rings[label].face not in free:
                problems.append(f"{step.where}: rig.gcode line {line}: punctures ring {label}, not on a held face")
    return problems


# ------------------------------------------------------------------------------------------------ 5. assembly.step


def read_step_solids(path: Path) -> list[tuple[str, list]]:
    """(name, OCP solids) of each named leaf of a STEP assembly; a leaf without a label takes its parent's."""
    from build123d import import_step

    found: list[tuple[str, list]] = []

    def walk(node, inherited: str) -> None:
        name = getattr(node, "label", "") or inherited
        children = list(getattr(node, "children", ()) or ())
        if children:
            for child in children:
                walk(child, name)
        else:
            found.append((name, [solid.wrapped for solid in node.solids()]))

    walk(import_step(str(path)), "")
    return found


def solid_report(shape) -> tuple[bool, bool, float, np.ndarray]:
    """(valid by BRepCheck_Analyzer, every shell closed, volume mm³, centre of mass) of an OCP solid."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepCheck import BRepCheck_Analyzer
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_SHELL
    from OCP.TopExp import TopExp_Explorer

    valid = BRepCheck_Analyzer(shape).IsValid()
    explorer = TopExp_Explorer(shape, TopAbs_SHELL)
    shells = []
    while explorer.More():
        shells.append(BRep_Tool.IsClosed_s(explorer.Current()))
        explorer.Next()
    props = GProp_GProps()
    BRepGProp.VolumeProperties_s(shape, props)
    centre = props.CentreOfMass()
    return valid, bool(shells) and all(shells), float(props.Mass()), np.array([centre.X(), centre.Y(), centre.Z()])


FIXATOR_SOLID_NAME = re.compile(r"step\d+-.+")
"""Names (other than brick names) of the placed fixator parts ``assembly.step`` may also hold
(``include_fixators_in_step``, e.g. ``step2-B-fixator0``): not checked as bricks."""


def check_assembly_step(out: Output) -> list[str]:
    """5. assembly.step holds every brick exactly once, named after it (other names only for fixator parts), each a
    valid closed solid (OCP BRepCheck_Analyzer, closed shells) whose volume is within 1 % of its solution.json's and
    whose centroid is within 1 mm of its solved body's, placed by the body's world_transform."""
    path = out.folder / "assembly.step"
    if not path.is_file():
        return ["assembly.step: missing", "assembly.step: not checked: the file is missing"]
    try:
        leaves = read_step_solids(path)
    except Exception as error:  # noqa: BLE001 - any unreadable file is a problem to report
        return [f"assembly.step: unreadable: {error}"]
    problems = []
    names = Counter(name for name, _ in leaves)
    bricks = {s.brick: s for s in out.steps}
    for name, count in sorted(names.items()):
        if count > 1:
            problems.append(f"assembly.step: the name {name!r} is used by {count} solids")
        if name not in bricks and not FIXATOR_SOLID_NAME.fullmatch(name):
            problems.append(f"assembly.step: solid {name!r} is not a brick of plan.json")
    for step in out.steps:
        mine = [solids for name, solids in leaves if name == step.brick]
        if not mine:
            problems.append(f"{step.where}: assembly.step has no solid named '{step.brick}'")
            continue
        if len(mine[0]) != 1:
            problems.append(f"{step.where}: assembly.step: '{step.brick}' holds {len(mine[0])} solids, not one")
            continue
        valid, closed, volume, centroid = solid_report(mine[0][0])
        if not valid:
            problems.append(f"{step.where}: assembly.step: '{step.brick}' is not a valid solid (BRepCheck_Analyzer)")
        if not closed:
            problems.append(f"{step.where}: assembly.step: '{step.brick}' is not closed (a shell has free edges)")
        solved, source = solution_volume(out, step)
        if solved is None:
            problems.append(f"{step.where}: assembly.step volume: not checked: {source} is missing or has no volume_mm3")
        elif abs(volume - solved) > VOLUME_TOLERANCE * solved:
            problems.append(f"{step.where}: assembly.step: '{step.brick}' has volume {volume:.1f} mm³, "
                            f"{100 * (volume - solved) / solved:+.2f} % off {source}'s {solved:.1f} mm³")
        body, why = out.body(step)
        if body is None:
            problems.append(f"{step.where}: assembly.step centroid: not checked: {why}")
        elif (distance := float(np.linalg.norm(centroid - body.centroid))) > CENTROID_TOLERANCE_MM:
            problems.append(f"{step.where}: assembly.step: '{step.brick}' has its centroid at "
                            f"{np.round(centroid, 2).tolist()}, {distance:.2f} mm from the solved body's "
                            f"{np.round(body.centroid, 2).tolist()} (habitat frame)")
    return problems


# ------------------------------------------------------------------------------------------------ all



# ------------------------------------------------------------------------------------------------ 6. documents

PART_NUMBER = re.compile(r"^(?P<number>[A-Z]+-[A-Za-z0-9]+-[A-Z0-9]+) rev (?P<revision>[A-Za-z0-9]+)\b")
"""A printed part's row in bom.csv: its notes start with ``<part number> rev <revision>``."""
TITLE_LABELS = ("PART NUMBER", "PART", "REVISION", "SHEET")
"""Title-block labels whose values the checker reads from a drawing's DXF (each label's TEXT is followed by its
value's TEXT)."""
IMAGE_LINK = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)")
"""A Markdown image link ``![caption](file)``: the file it names."""
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _bom_printed(path: Path) -> tuple[dict[str, tuple[str, str]] | None, list[str]]:
    """{part: (part number, revision)} of the printed rows of a fixator's bom.csv, and the problems reading it."""
    if not path.is_file():
        return None, ["missing"]
    try:
        rows = list(csv.DictReader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        return None, [f"unreadable: {error}"]
    printed, problems = {}, []
    for row in rows:
        if (row.get("kind") or "").strip() != "printed":
            continue
        match = PART_NUMBER.match((row.get("notes") or "").strip())
        if match is None:
            problems.append(f"printed part {row.get('part')!r} has no '<part number> rev <revision>' in its notes")
            continue
        printed[str(row.get("part"))] = (match["number"], match["revision"])
    if not printed:
        problems.append("no printed parts")
    return printed, problems


def dxf_texts(path: Path) -> list[str]:
    """The strings of the TEXT entities of an ASCII DXF, in file order: the file is (group code, value) line pairs;
    an entity starts with code 0, a TEXT's string is its code 1 (read here directly, 20× faster than a full ezdxf
    document, which an output with many variants would pay per sheet)."""
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    texts, in_text = [], False
    for code, value in zip(lines[0::2], lines[1::2]):
        code = code.strip()
        if code == "0":
            in_text = value.strip() == "TEXT"
        elif in_text and code == "1":
            texts.append(value)
    return texts


def dxf_title_block(path: Path) -> dict[str, str]:
    """The title-block fields (:data:`TITLE_LABELS`) of a drawing DXF: each label's TEXT entity is followed by its
    value's."""
    texts = dxf_texts(path)
    return {label: texts[i + 1] for i, label in enumerate(texts[:-1]) if label in TITLE_LABELS}


def pdf_page_count(data: bytes) -> int:
    """Pages of a PDF: its page objects (``/Type /Page``, not ``/Pages``)."""
    return len(re.findall(rb"/Type\s*/Page(?![a-zA-Z])", data))


def read_3mf_names(path: Path) -> tuple[str, str, str]:
    """(Title metadata, object name, Description metadata) of a 3MF's model."""
    import xml.etree.ElementTree as ET
    import zipfile

    with zipfile.ZipFile(path) as archive:
        root = ET.fromstring(archive.read("3D/3dmodel.model"))
    ns = root.tag.split("}")[0] + "}" if root.tag.startswith("{") else ""
    meta = {m.get("name"): (m.text or "") for m in root.iter(f"{ns}metadata")}
    objects = [o.get("name") or "" for o in root.iter(f"{ns}object")]
    return meta.get("Title", ""), objects[0] if objects else "", meta.get("Description", "")


def _check_drawing(where: str, folder: Path, part: str, number: str, revision: str, count: int) -> tuple[list[str], int | None]:
    """The part's DXF and SVG exist; the DXF's title block names the part, its number and revision as the BOM does
    and says ``<i> of <count>``; the SVG is an A3 SVG. Returns the problems and the sheet index ``i``."""
    import xml.etree.ElementTree as ET

    problems, index = [], None
    dxf, svg = folder / "drawings" / f"{part}.dxf", folder / "drawings" / f"{part}.svg"
    for path in (dxf, svg):
        if not path.is_file():
            problems.append(f"{where}: part '{part}' ({number}): drawings/{path.name} is missing")
    if dxf.is_file():
        try:
            title = dxf_title_block(dxf)
        except Exception as error:  # noqa: BLE001 - any unreadable file is a problem to report
            title = {}
            problems.append(f"{where}: drawings/{dxf.name}: unreadable: {error}")
        for label, expected in (("PART NUMBER", number), ("PART", part), ("REVISION", revision)):
            if title and title.get(label) != expected:
                problems.append(f"{where}: drawings/{dxf.name}: title block {label} is {title.get(label)!r} but bom.csv "
                                f"says {expected!r}")
        sheet = re.match(r"(\d+) of (\d+)", title.get("SHEET", ""))
        if title and (sheet is None or int(sheet[2]) != count):
            problems.append(f"{where}: drawings/{dxf.name}: title block SHEET is {title.get('SHEET')!r}, expected "
                            f"'<i> of {count}' ({count} printed parts in bom.csv)")
        elif sheet is not None:
            index = int(sheet[1])
    if svg.is_file():
        try:
            root = ET.parse(svg).getroot()
            if not root.tag.endswith("svg") or (root.get("width"), root.get("height")) != ("420mm", "297mm"):
                problems.append(f"{where}: drawings/{svg.name}: not an A3 SVG sheet ({root.tag}, {root.get('width')} × "
                                f"{root.get('height')})")
        except ET.ParseError as error:
            problems.append(f"{where}: drawings/{svg.name}: unreadable: {error}")
    return problems, index


def _check_3mf(where: str, folder: Path, part: str, number: str) -> list[str]:
    path = folder / f"{part}.3mf"
    if not path.is_file():
        return [f"{where}: part '{part}' ({number}): {part}.3mf is missing"]
    try:
        title, name, description = read_3mf_names(path)
    except Exception as error:  # noqa: BLE001 - any unreadable file is a problem to report
        return [f"{where}: {part}.3mf: unreadable: {error}"]
    problems = []
    if title != part or name != part:
        problems.append(f"{where}: {part}.3mf: names the part {title!r} (title) / {name!r} (object), bom.csv {part!r}")
    if not description.startswith(f"{number};"):
        problems.append(f"{where}: {part}.3mf: description {description!r} does not start with the part number "
                        f"{number!r} of bom.csv")
    return problems


def _check_instructions(where: str, folder: Path, printed: dict[str, tuple[str, str]]) -> list[str]:
    path = folder / "instructions.md"
    if not path.is_file():
        return [f"{where}: instructions.md is missing"]
    text = path.read_text(encoding="utf-8")
    problems = [f"{where}: instructions.md does not name part '{part}' ({number})"
                for part, (number, _) in sorted(printed.items()) if number not in text]
    links = IMAGE_LINK.findall(text)
    if not links:
        problems.append(f"{where}: instructions.md links no picture (an exploded view is expected)")
    for link in links:
        picture = folder / link
        if not picture.is_file():
            problems.append(f"{where}: instructions.md links picture {link!r}, which is missing")
        elif picture.suffix.lower() == ".png" and picture.read_bytes()[:8] != PNG_SIGNATURE:
            problems.append(f"{where}: instructions.md links picture {link!r}, which is not a PNG")
    return problems


def check_fixator_documents(folder: Path, where: str = "") -> list[str]:
    """The documents of one fixator folder (a variant folder of an assembly, or the output folder of one brick),
    read from the written files only: every printed part of bom.csv has drawings/<part>.dxf and .svg and a page in
    drawings/drawings.pdf (one page per printed part; the DXF title blocks number the sheets 1…n); the title blocks
    and the 3MF names carry the part, its part number and revision as bom.csv does; instructions.md names every
    part number and every picture it links exists.

        >>> check_fixator_documents(Path("out/ref"))      # doctest: +SKIP
        []
    """
    folder = Path(folder)
    where = where or str(folder)
    printed, bom_problems = _bom_printed(folder / "bom.csv")
    problems = [f"{where}: bom.csv: {p}" for p in bom_problems]
    if printed is None:
        return problems + [f"{where}: documents: not checked: bom.csv is {bom_problems[0].split(':')[0]}"]
    indices = []
    for part, (number, revision) in sorted(printed.items()):
        found, index = _check_drawing(where, folder, part, number, revision, len(printed))
        problems += found + _check_3mf(where, folder, part, number)
        indices.append(index)
    for stray in sorted(p for p in (folder / "drawings").glob("*.dxf") if p.stem not in printed):
        problems.append(f"{where}: drawings/{stray.name}: a drawing of a part bom.csv does not list as printed")
    if None not in indices and sorted(indices) != list(range(1, len(printed) + 1)):
        problems.append(f"{where}: drawings: the title blocks number the sheets {sorted(indices)}, expected 1…{len(printed)}")
    pdf = folder / "drawings" / "drawings.pdf"
    if not pdf.is_file():
        problems.append(f"{where}: drawings/drawings.pdf is missing")
    elif (pages := pdf_page_count(pdf.read_bytes())) != len(printed):
        problems.append(f"{where}: drawings/drawings.pdf has {pages} pages but bom.csv lists {len(printed)} printed parts")
    return problems + _check_instructions(where, folder, printed)


def check_documents(out: Output) -> list[str]:
    """6. :func:`check_fixator_documents` on every variant folder a step's placement.json names (each once)."""
    problems, seen = [], set()
    for step in out.steps:
        placement, _ = _read_json(out.folder / step.fixator / "placement.json") if step.fixator else (None, None)
        variant_folder = placement.get("variant_folder") if placement else None
        if not isinstance(variant_folder, str) or variant_folder in seen or not (out.folder / variant_folder).is_dir():
            continue  # check_fixators reports a missing placement or variant folder
        seen.add(variant_folder)
        problems += check_fixator_documents(out.folder / variant_folder, variant_folder)
    return problems


CHECKS: tuple[Callable[[Output], list[str]], ...] = (
    check_build_order, check_held_faces_and_ports, check_bodies, check_fixators, check_rig, check_assembly_step,
    check_documents)


def check_output(folder: Path) -> list[str]:
    """Every problem of the build output ``folder`` (empty: all good), one line each, naming step, brick, part/face.

        >>> check_output(Path("out/sa"))          # doctest: +SKIP
        []
    """
    output, problems = read_output(Path(folder))
    if output is None:
        return problems
    for check in CHECKS:
        try:
            problems += check(output)
        except Exception as error:  # noqa: BLE001 - a malformed file must give a report, not a crash
            problems.append(f"{check.__name__}: could not finish: {type(error).__name__}: {error}")
    return problems

"""Build order: each brick after the first attaches to a cured one, keeps reachable ports, never gets enclosed.

How it works. A valid build order, read backwards, is a *peeling*: starting from the finished structure,
remove one brick at a time such that

* the removed brick (the one built last among those remaining) has a ring face that is free — no remaining
  brick against it — and whose neighbouring cell is connected to the outside through empty cells (the
  bounding box grown by one cell; a hollow shell's cavity is not outside). That face takes the inlet and
  the illumination port (the inlet opens on a ring's wetted face, the UV source enters through a ring);
* the remaining bricks stay connected through faces with rings (then, forwards, every brick attaches to at
  least one cured brick).

Removing bricks only ever opens cells, so reachability grows monotonically: it is kept incrementally (one
flood fill of the grown box at the start, then each cell is visited once more at most when a pocket opens).
Connectivity is kept with breadth-first distances from the root (the brick built first): a brick may go
when every remaining neighbour one step farther from the root keeps another parent, an O(1) test; only
when no brick passes it is an exact connectivity search run. Total cost is about O(n log n) per candidate
order.

Several candidate orders (different first bricks and tie-breaks) are peeled; the plan keeps the one with
the fewest fixator variants, then the most steps with separate inlet and illumination faces, then the most
reachable port faces; :attr:`Plan.rules` says which rule decided. A brick that blocks every order is named
with the reason.
"""

from __future__ import annotations

import hashlib
import heapq
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from assembly.compat import OFFSETS, Lattice, check_compatibility, fmt_pos, who
from assembly.config import PortPreferences
from assembly.errors import AssemblyError
from bricks.faces import Face
from bricks.rotations import IDENTITY, ROTATIONS, CubeRotation
from bricks.spec import BrickSpec

if TYPE_CHECKING:
    from fixators.profiles import FixatorConfig

Position = tuple[int, int, int]


@dataclass(frozen=True)
class CuredNeighbour:
    """A cured brick the step's brick attaches to: its name, position and the two touching faces."""

    name: str
    position: Position
    face: Face            # the new brick's face
    neighbour_face: Face  # the cured brick's face


@dataclass(frozen=True)
class PortFaces:
    """The step's inlet and illumination faces and every face that could take a port (free, ring, reachable)."""

    inlet: Face
    illumination: Face
    reachable: tuple[Face, ...]


@dataclass(frozen=True)
class Ports:
    """The rings (labels ``"<face>#<k>"``) that carry the polymer inlet, the inflation port and the UV port."""

    inlet: str
    inflation: str
    illumination: str

    def to_dict(self) -> dict[str, str]:
        return {"inlet": self.inlet, "inflation": self.inflation, "illumination": self.illumination}

    def relabelled(self, labels: dict[str, str]) -> Ports:
        """The same rings under another frame's labels (``BrickSpec.ring_labels_rotated``)."""
        return Ports(labels[self.inlet], labels[self.inflation], labels[self.illumination])

    def apply_to(self, config: FixatorConfig | None = None) -> FixatorConfig:
        """The fixator settings with these port rings: the one place a plan's ports become fixator settings.

            >>> Ports("+z#1", "+z#1", "-x#1").apply_to(FixatorConfig()).illumination_ring
            '-x#1'
        """
        from fixators.profiles import FixatorConfig

        return (config or FixatorConfig()).model_copy(update={
            "inlet_ring": self.inlet, "illumination_ring": self.illumination, "inflation_ring": self.inflation})

    @property
    def faces(self) -> tuple[Face, ...]:
        """The faces of the three port rings, without repeats."""
        return tuple(dict.fromkeys(Face(label.split("#")[0]) for label in (self.inlet, self.inflation, self.illumination)))


@dataclass(frozen=True)
class PortRequirements:
    """What a ring must offer to carry a port; the front door fills it from the fixator settings.

    ``illumination_min_r_in``: the UV source passes the ring opening (mm); ``inlet_min_width``: the inlet channel
    fits the wetted annulus, ``r_out − r_in`` (mm). Zero accepts every ring.
    """

    illumination_min_r_in: float = 0.0
    inlet_min_width: float = 0.0


@dataclass(frozen=True)
class Step:
    """One build step (``index`` from 1). Faces and ring labels are in the brick's own frame."""

    index: int
    brick: str
    position: Position
    cured_neighbours: tuple[CuredNeighbour, ...]
    held_faces: tuple[Face, ...]       # free faces with rings: the fixator holds these
    port_faces: PortFaces
    canonical_key: str                 # identifies the brick up to a cube rotation (one solve per key)
    rotation: CubeRotation             # spec.rotated(rotation) == canonical spec
    variant: int                       # fixator variant (index into Plan.variants)
    against_cured: tuple[Face, ...] = ()   # faces touching a cured brick (with or without rings): no fixator part
    ports: Ports | None = None
    to_variant: CubeRotation = IDENTITY    # brick frame -> the variant's frame (a rotation, never a mirror)
    enclosed_held_faces: tuple[Face, ...] = ()  # held faces whose neighbour cell is an enclosed cavity

    def to_dict(self) -> dict:
        return {
            "step": self.index, "brick": self.brick, "position": list(self.position),
            "cured_neighbours": [{"brick": c.name, "position": list(c.position), "face": c.face.value,
                                  "neighbour_face": c.neighbour_face.value} for c in self.cured_neighbours],
            "held_faces": [f.value for f in self.held_faces],
            "against_cured": [f.value for f in self.against_cured],
            "ports": self.ports.to_dict() if self.ports else {},
            "port_faces": {"inlet": self.port_faces.inlet.value, "illumination": self.port_faces.illumination.value,
                           "reachable": [f.value for f in self.port_faces.reachable]},
            "canonical_key": self.canonical_key, "rotation": [list(r) for r in self.rotation.matrix],
            "fixator_variant": self.variant, "to_variant": [list(r) for r in self.to_variant.matrix],
            "enclosed_held_faces": [f.value for f in self.enclosed_held_faces],
        }


@dataclass(frozen=True)
class FixatorVariant:
    """A distinct fixator: a canonical brick with the faces it holds, the faces against cured bricks and the
    port rings, all in the variant's frame (the canonical brick's frame). Steps map onto it by
    :attr:`Step.to_variant`."""

    index: int
    canonical_key: str
    held_faces: tuple[Face, ...]
    steps: tuple[int, ...]
    against_cured: tuple[Face, ...] = ()
    ports: Ports | None = None

    @property
    def name(self) -> str:
        """The variant's folder name, ``v<index>``."""
        return f"v{self.index}"


@dataclass(frozen=True)
class Plan:
    """The chosen build order and why it was chosen."""

    steps: tuple[Step, ...]
    rules: tuple[str, ...]
    fixator_variants: int
    variants: tuple[FixatorVariant, ...] = ()
    size: float = 0.0
    candidates: tuple[dict, ...] = ()
    notes: tuple[str, ...] = ()
    canonical_keys: tuple[str, ...] = field(default=())  # distinct keys, in order of first step

    def step_of(self, brick: str) -> Step:
        for s in self.steps:
            if s.brick == brick:
                return s
        raise KeyError(brick)

    def to_dict(self) -> dict:
        return {
            "size_mm": self.size, "bricks": len(self.steps), "fixator_variants": self.fixator_variants,
            "rules": list(self.rules), "notes": list(self.notes),
            "canonical_keys": list(self.canonical_keys),
            "variants": [{"variant": v.index, "name": v.name, "canonical_key": v.canonical_key,
                          "held_faces": [f.value for f in v.held_faces], "against_cured": [f.value for f in v.against_cured],
                          "ports": v.ports.to_dict() if v.ports else {}, "steps": list(v.steps)} for v in self.variants],
            "candidates": list(self.candidates),
            "steps": [s.to_dict() for s in self.steps],
        }


# --------------------------------------------------------------------------------------------- symmetry

_FACE_MAPS: dict[CubeRotation, dict[Face, Face]] = {r: {f: r.face(f) for f in Face} for r in ROTATIONS}
"""Where each rotation carries each face (the planner asks this thousands of times)."""
_FACE_INDEX: dict[Face, int] = {f: f.index for f in Face}


class _Symmetry:
    """Canonical forms per distinct spec, and canonical held-face sets (for counting fixator variants)."""

    def __init__(self, specs: Sequence[BrickSpec]):
        self.canonical: list[tuple[BrickSpec, CubeRotation]] = []
        self.keys: list[str] = []
        self.stabiliser: list[tuple[CubeRotation, ...]] = []
        for spec in specs:
            canon, rotation = spec.canonical()
            self.canonical.append((canon, rotation))
            self.keys.append(canonical_key(canon))
            # every rotation carrying spec onto its canonical form (more than one for a symmetric brick)
            self.stabiliser.append(tuple(r for r in ROTATIONS if spec.rotated(r) == canon))
        self._held: dict[tuple[int, frozenset], tuple[str, tuple[Face, ...]]] = {}
        self._labels: dict[tuple[int, CubeRotation], dict[str, str]] = {}
        self._frames: dict[tuple, tuple] = {}

    def variant_frame(self, sid: int, spec: BrickSpec, held: tuple[Face, ...], against: tuple[Face, ...],
                      ports: Ports) -> tuple[tuple, CubeRotation, tuple[Face, ...], tuple[Face, ...], Ports]:
        """The fixator variant of a step: its key, the rotation brick → variant frame, and the held faces, faces
        against cured bricks and ports in that frame. Among the rotations onto the canonical brick the one giving
        the smallest description is taken, so equal fixators up to the brick's symmetry share one variant."""
        memo = (sid, held, against, ports)
        if memo in self._frames:
            return self._frames[memo]
        best = None
        for rotation in self.stabiliser[sid]:
            labels = self._labels.get((sid, rotation))
            if labels is None:
                labels = self._labels[(sid, rotation)] = spec.ring_labels_rotated(rotation)
            face_map = _FACE_MAPS[rotation]
            held_v = tuple(sorted((face_map[f] for f in held), key=_FACE_INDEX.__getitem__))
            against_v = tuple(sorted((face_map[f] for f in against), key=_FACE_INDEX.__getitem__))
            ports_v = ports.relabelled(labels)
            key = (self.keys[sid], tuple(f.index for f in held_v), tuple(f.index for f in against_v),
                   (ports_v.inlet, ports_v.inflation, ports_v.illumination))
            if best is None or key < best[0]:
                best = (key, rotation, held_v, against_v, ports_v)
        assert best is not None
        self._frames[memo] = best
        return best

    def variant_key(self, sid: int, held: frozenset) -> tuple[str, tuple[Face, ...]]:
        key = (sid, held)
        if key not in self._held:
            best = min(tuple(sorted((r.face(f) for f in held), key=lambda f: f.index)) for r in self.stabiliser[sid])
            self._held[key] = (self.keys[sid], best)
        return self._held[key]


def canonical_key(canonical_spec: BrickSpec) -> str:
    """A short, stable name of a canonical brick (hash of its JSON)."""
    text = canonical_spec.rotated(IDENTITY).model_dump_json()  # rotated() sorts the rings
    return "c" + hashlib.sha1(text.encode()).hexdigest()[:10]


# --------------------------------------------------------------------------------------------- peeling

@dataclass
class _Removal:
    brick: int
    cured: tuple[tuple[Face, int], ...]
    held: tuple[Face, ...]
    ports: tuple[Face, ...]
    enclosed: tuple[Face, ...]
    against: tuple[Face, ...] = ()


class _Stuck(Exception):
    def __init__(self, remaining: list[int], reasons: dict[int, str]):
        self.remaining = remaining
        self.reasons = reasons


def _outside(empty):
    """The 6-connected region of ``empty`` cells (a 3D boolean array) that holds the corner cell ``[0, 0, 0]``,
    grown one face-neighbour layer at a time (a lattice is small; scipy.ndimage would cost ~0.15 s to import)."""
    import numpy as np

    reached = np.zeros_like(empty)
    reached[0, 0, 0] = empty[0, 0, 0]
    while True:
        grown = reached.copy()
        for axis in range(3):
            lo = [slice(None)] * 3
            hi = [slice(None)] * 3
            lo[axis], hi[axis] = slice(None, -1), slice(1, None)
            grown[tuple(hi)] |= reached[tuple(lo)]
            grown[tuple(lo)] |= reached[tuple(hi)]
        grown &= empty
        if np.array_equal(grown, reached):
            return reached
        reached = grown


class _Grid:
    """Occupancy and outside-reachability of the bounding box grown by one cell, as flat byte arrays."""

    def __init__(self, lattice: Lattice):
        import numpy as np

        pos = np.array(lattice.positions, dtype=np.int64)
        self.lo = pos.min(axis=0) - 1
        dims = pos.max(axis=0) - self.lo + 2
        self.dims = tuple(int(d) for d in dims)
        sy, sz = self.dims[1], self.dims[2]
        self.steps = {f: (OFFSETS[f][0] * sy + OFFSETS[f][1]) * sz + OFFSETS[f][2] for f in Face}
        rel = pos - self.lo
        self.cell = [int(c) for c in (rel[:, 0] * sy + rel[:, 1]) * sz + rel[:, 2]]
        occ = np.zeros(self.dims, dtype=bool)
        occ[rel[:, 0], rel[:, 1], rel[:, 2]] = True
        self.initial_reached = _outside(~occ).ravel()
        self.initial_occupied = occ.ravel()

    def unravel(self, cell: int) -> Position:
        sy, sz = self.dims[1], self.dims[2]
        x, rest = divmod(cell, sy * sz)
        y, z = divmod(rest, sz)
        return (int(x + self.lo[0]), int(y + self.lo[1]), int(z + self.lo[2]))


class _Peeling:
    """One peeling of the structure (see the module docstring): removal order, last-built brick first.

    ``tie[b]``: forward tie-break key (smaller builds earlier); ``port_faces[b]``: the faces of brick b whose rings
    can carry the UV port (default: every ring face); ``need``: how many such free reachable faces a brick needs.
    """

    def __init__(self, lattice: Lattice, grid: _Grid, root: int, tie: Sequence[tuple], need: int,
                 port_faces: Sequence[frozenset] | None = None):
        n = len(lattice.positions)
        self.lattice, self.grid, self.root, self.need, self.n = lattice, grid, root, need, n
        self.port_faces = port_faces or lattice.ring_faces
        self.occupied = bytearray(grid.initial_occupied.tobytes())
        self.reached = bytearray(grid.initial_reached.tobytes())
        self.brick_at = {c: b for b, c in enumerate(grid.cell)}
        self.removed = bytearray(n)
        self.remaining = n
        self.dist = self._distances()
        self.parents = self._parent_counts()
        # open_count[b]: port faces of b that are free and reachable now (monotone: only grows)
        self.open_count = [sum(1 for f in self.port_faces[b] if self.reached[grid.cell[b] + grid.steps[f]])
                           for b in range(n)]
        self.heap: list[tuple] = []
        self.waiting: dict[int, list[int]] = {}
        # pop order = removal order = reverse build order: farthest from the root first, then the largest tie key
        self.back = [tuple(-x for x in t) for t in tie]
        for b in range(n):
            if self.open_count[b] >= need:
                self._push(b)

    def _distances(self) -> list[int]:
        bonds, removed = self.lattice.bonds, self.removed
        dist = [-1] * self.n
        dist[self.root] = 0
        queue = deque([self.root])
        while queue:
            b = queue.popleft()
            for _, nb in bonds[b]:
                if dist[nb] < 0 and not removed[nb]:
                    dist[nb] = dist[b] + 1
                    queue.append(nb)
        return dist

    def _parent_counts(self) -> list[int]:
        bonds, removed, dist = self.lattice.bonds, self.removed, self.dist
        return [sum(1 for _, nb in bonds[b] if not removed[nb] and dist[nb] == dist[b] - 1) for b in range(self.n)]

    def _push(self, b: int) -> None:
        if b != self.root and not self.removed[b]:
            heapq.heappush(self.heap, (-self.dist[b], self.back[b], b))

    def _safe(self, b: int) -> int | None:
        """None if removing b keeps the BFS-parent invariant, else a child blocking it."""
        d = self.dist[b] + 1
        for _, nb in self.lattice.bonds[b]:
            if not self.removed[nb] and self.dist[nb] == d and self.parents[nb] < 2:
                return nb
        return None

    def _connected_without(self, b: int) -> bool:
        seen = {self.root, b}
        stack = [self.root]
        count = 1
        while stack:
            x = stack.pop()
            for _, nb in self.lattice.bonds[x]:
                if nb not in seen and not self.removed[nb]:
                    seen.add(nb)
                    count += 1
                    stack.append(nb)
        return count == self.remaining - 1

    def _remove(self, b: int) -> _Removal:
        lattice, grid, occupied, reached, removed = self.lattice, self.grid, self.occupied, self.reached, self.removed
        steps = grid.steps
        c = grid.cell[b]
        cured = tuple((f, nb) for f, nb in lattice.bonds[b] if not removed[nb])
        cured_faces = {f for f, _ in cured}
        held = tuple(f for f in Face if f in lattice.ring_faces[b] and f not in cured_faces)
        ports = tuple(f for f in held if reached[c + steps[f]])
        enclosed = tuple(f for f in held if not reached[c + steps[f]])
        against = tuple(f for f in Face if occupied[c + steps[f]])
        removed[b] = 1
        self.remaining -= 1
        occupied[c] = 0
        d = self.dist[b] + 1
        for _, nb in lattice.bonds[b]:
            if not removed[nb] and self.dist[nb] == d:
                self.parents[nb] -= 1
        if any(reached[c + s] for s in steps.values()):
            self._open_pocket(c)
        for w in self.waiting.pop(b, ()):
            self._push(w)
        return _Removal(b, cured, held, ports, enclosed, against)

    def _open_pocket(self, c: int) -> None:
        """Cell c just emptied next to the outside: flood the pocket it opens, counting newly reachable port faces."""
        occupied, reached, steps = self.occupied, self.reached, self.grid.steps
        reached[c] = 1
        queue = [c]
        while queue:
            x = queue.pop()
            for f, s in steps.items():
                y = x + s
                if occupied[y]:
                    nb = self.brick_at[y]
                    if f.opposite in self.port_faces[nb]:
                        self.open_count[nb] += 1
                        if self.open_count[nb] == self.need:
                            self._push(nb)
                elif not reached[y]:
                    reached[y] = 1
                    queue.append(y)

    def _next(self) -> int | None:
        """The next brick the O(1) parent test lets go, parking the others behind the child that blocks them."""
        while self.heap:
            _, _, b = heapq.heappop(self.heap)
            if self.removed[b]:
                continue
            blocker = self._safe(b)
            if blocker is None:
                return b
            self.waiting.setdefault(blocker, []).append(b)
        return None

    def _exact_next(self) -> int:
        """The exact connectivity test on every brick left waiting (rare: the parent test is conservative)."""
        candidates = sorted({w for ws in self.waiting.values() for w in ws if not self.removed[w]},
                            key=lambda w: (-self.dist[w], self.back[w], w))
        for w in candidates:
            if self._connected_without(w):
                return w
        reasons = {b: "articulation" if self.open_count[b] >= self.need else "ports"
                   for b in range(self.n) if not self.removed[b] and b != self.root}
        raise _Stuck([b for b in range(self.n) if not self.removed[b]], reasons)

    def _restart(self) -> None:
        self.dist = self._distances()
        self.parents = self._parent_counts()
        self.waiting.clear()
        self.heap = []
        for b in range(self.n):
            if not self.removed[b] and self.open_count[b] >= self.need:
                self._push(b)

    def run(self) -> list[_Removal]:
        order: list[_Removal] = []
        while self.remaining > 1:
            chosen = self._next()
            if chosen is None:
                order.append(self._remove(self._exact_next()))
                self._restart()
                continue
            order.append(self._remove(chosen))
        order.append(self._remove(self.root))
        return order


def _peel(lattice: Lattice, grid: _Grid, root: int, tie: Sequence[tuple], need: int,
          port_faces: Sequence[frozenset] | None = None) -> list[_Removal]:
    """Removal order (last-built first); see :class:`_Peeling`."""
    return _Peeling(lattice, grid, root, tie, need, port_faces).run()


# --------------------------------------------------------------------------------------------- planning

def _ring_table(spec: BrickSpec) -> dict[Face, list[tuple[str, float, float]]]:
    """Per face, its rings as ``(label, r_in, width)``; a sheet ring counts its circle as r_in and no width."""
    table: dict[Face, list[tuple[str, float, float]]] = {}
    for g in spec.ring_geometries():
        r_in = g.r_in if g.r_in is not None else g.r
        width = (g.r_out - g.r_in) if g.r_in is not None and g.r_out is not None else 0.0
        table.setdefault(g.face, []).append((g.label, r_in, width))
    return table


def _uv_faces(lattice: Lattice, requirements: PortRequirements) -> list[frozenset]:
    """Per brick, the faces with a ring the UV source passes through."""
    per_spec = []
    for spec in lattice.specs:
        table = _ring_table(spec)
        per_spec.append(frozenset(f for f, rings in table.items()
                                  if any(r_in >= requirements.illumination_min_r_in for _, r_in, _ in rings)))
    return [per_spec[sid] for sid in lattice.spec_ids]


def choose_ports(spec: BrickSpec, reachable: Sequence[Face], requirements: PortRequirements) -> Ports | None:
    """The port rings of one step among the rings on ``reachable`` faces (in order of preference), or None.

    Illumination: the first face with a ring the UV source passes (the ring with the largest opening).
    Inlet: the widest ring wide enough for the channel, preferably on another face than the UV port.
    Inflation: a ring on the face opposite the UV port (the device pushes the liquid towards the light),
    else another ring than the UV port, else the UV ring itself (one plug with both ports).

        >>> from bricks import BrickSpec, Ring
        >>> ref = BrickSpec(size=80.0, volume=6e4, rings=[Ring(face="all", r_in=20.0, r_out=25.0)])
        >>> choose_ports(ref, [Face.PZ, Face.PX], PortRequirements())
        Ports(inlet='+x#0', inflation='-z#0', illumination='+z#0')
    """
    table = _ring_table(spec)
    order = list(dict.fromkeys(reachable))
    illumination = None
    for f in order:
        fits = [r for r in table.get(f, []) if r[1] >= requirements.illumination_min_r_in]
        if fits:
            illumination = max(fits, key=lambda r: (r[1], -int(r[0].split("#")[1])))
            break
    if illumination is None:
        return None
    uv_face = Face(illumination[0].split("#")[0])
    wide = [(f, r) for f in order for r in table.get(f, []) if r[2] >= requirements.inlet_min_width]
    if not wide:
        return None
    inlet = min(wide, key=lambda fr: (fr[1][0] == illumination[0], fr[0] == uv_face, order.index(fr[0]), -fr[1][2]))[1]
    rings = [(f, r) for f in order for r in table.get(f, [])]
    inflation = min(rings, key=lambda fr: (fr[0] != uv_face.opposite, fr[1][0] == illumination[0],
                                           fr[1][0] == inlet[0], order.index(fr[0])))[1]
    return Ports(inlet=inlet[0], inflation=inflation[0], illumination=illumination[0])


def _steps(lattice: Lattice, symmetry: _Symmetry, removals: Sequence[_Removal], ranked: Sequence[Face],
           requirements: PortRequirements) -> tuple[list[Step], tuple[FixatorVariant, ...]]:
    """The steps of a peeling read forwards, each with its ports and fixator variant."""
    names, positions = [pl.name for pl in lattice.placements], lattice.positions
    steps: list[Step] = []
    variant_index: dict[tuple, int] = {}
    variant_facts: dict[int, tuple] = {}
    variant_steps: dict[int, list[int]] = {}
    for i, r in enumerate(reversed(removals)):
        b = r.brick
        sid = lattice.spec_ids[b]
        spec = lattice.specs[sid]
        reach = tuple(f for f in ranked if f in r.ports)
        if not reach:  # only the first brick may have none (all faces free and outside)
            reach = tuple(f for f in ranked if f in r.held)
        ports = choose_ports(spec, reach, requirements)
        if ports is None:
            raise AssemblyError(
                f"step {i + 1}: brick {who(lattice.placements[b])}: no ring on its reachable free faces "
                f"({' '.join(f.value for f in reach)}) can carry the ports — the UV port needs r_in ≥ "
                f"{requirements.illumination_min_r_in:g} mm and the inlet a ring ≥ {requirements.inlet_min_width:g} mm "
                f"wide", (names[b],))
        key, to_variant, held_v, against_v, ports_v = symmetry.variant_frame(sid, spec, r.held, r.against, ports)
        v = variant_index.setdefault(key, len(variant_index))
        variant_facts.setdefault(v, (key[0], held_v, against_v, ports_v))
        variant_steps.setdefault(v, []).append(i + 1)
        illumination = Face(ports.illumination.split("#")[0])
        inlet = Face(ports.inlet.split("#")[0])
        steps.append(Step(
            index=i + 1, brick=names[b], position=positions[b],
            cured_neighbours=tuple(CuredNeighbour(names[nb], positions[nb], f, f.opposite) for f, nb in r.cured),
            held_faces=r.held, port_faces=PortFaces(inlet, illumination, reach),
            canonical_key=symmetry.keys[sid], rotation=symmetry.canonical[sid][1], variant=v,
            against_cured=r.against, ports=ports, to_variant=to_variant, enclosed_held_faces=r.enclosed))
    variants = tuple(FixatorVariant(v, facts[0], facts[1], tuple(variant_steps[v]), facts[2], facts[3])
                     for v, facts in sorted(variant_facts.items()))
    return steps, variants


def _describe_block(lattice: Lattice, grid: _Grid, remaining: list[int], b: int, reason: str) -> str:
    pl = lattice.placements[b]
    left = set(remaining)
    if reason == "articulation":
        return (f"brick {who(pl)}: it joins parts of the structure; built last among these, the bricks beyond it "
                f"would have had nothing cured to attach to")
    parts = []
    for f in Face:
        nb = lattice.neighbour(b, f)
        if f not in lattice.ring_faces[b]:
            continue
        if nb is not None and nb in left:
            parts.append(f"{f.value} against cured {who(lattice.placements[nb])}")
        else:
            p = pl.position
            d = OFFSETS[f]
            parts.append(f"{f.value} faces enclosed cell {fmt_pos((p[0] + d[0], p[1] + d[1], p[2] + d[2]))}")
    bare = [f.value for f in Face if f not in lattice.ring_faces[b]]
    if bare:
        parts.append(f"no rings on {' '.join(bare)}")
    return f"brick {who(pl)}: no free ring face reachable from outside for the inlet and UV port — " + "; ".join(parts)


def _roots(lattice: Lattice, first_brick: str | None) -> list[tuple[str, int]]:
    """Candidate first bricks: the configured one, else the lowest corner brick and the one nearest the centroid."""
    positions, n = lattice.positions, len(lattice.positions)
    names = [pl.name for pl in lattice.placements]
    if first_brick is not None:
        if first_brick not in names:
            raise AssemblyError(f"first_brick: no brick named {first_brick!r}")
        return [("the configured first brick", names.index(first_brick))]
    roots: list[tuple[str, int]] = []
    centroid = tuple(sum(p[i] for p in positions) / n for i in range(3))
    central = min(range(n), key=lambda b: (sum((positions[b][i] - centroid[i]) ** 2 for i in range(3)), positions[b]))
    low = min(range(n), key=lambda b: (positions[b][2], positions[b][1], positions[b][0]))
    for label, b in (("the lowest corner brick (min z, y, x)", low), ("the brick nearest the centroid", central)):
        if b not in [r for _, r in roots]:
            roots.append((label, b))
    return roots


def _candidate_orders(lattice: Lattice, grid: _Grid, roots, need: int, uv_faces) -> list[tuple]:
    """Every peeling that works, as ``(root label, root, tie label, removals)``; AssemblyError naming the blocking
    bricks when none does."""
    positions = lattice.positions
    names = [pl.name for pl in lattice.placements]
    ties = (("by z, y, x", [(p[2], p[1], p[0]) for p in positions]),
            ("by x, y, z", [p for p in positions]))
    results = []
    stuck: _Stuck | None = None
    for root_label, root in roots:
        for tie_label, tie in ties:
            try:
                removals = _peel(lattice, grid, root, tie, need, uv_faces)
            except _Stuck as error:
                stuck = stuck or error
                continue
            results.append((root_label, root, tie_label, removals))
    if results:
        return results
    assert stuck is not None
    blocking = sorted(stuck.reasons, key=lambda b: (stuck.reasons[b] != "ports", positions[b]))
    shown = [_describe_block(lattice, grid, stuck.remaining, b, stuck.reasons[b]) for b in blocking[:6]]
    names_left = ", ".join(f"'{names[b]}'" for b in stuck.remaining[:8]) + (" …" if len(stuck.remaining) > 8 else "")
    head = (f"no build order: among the {len(stuck.remaining)} brick(s) {names_left}, whichever is built last "
            f"cannot be built — it would be enclosed or cut off. Blocking: "
            f"{who(lattice.placements[blocking[0]]) if blocking else who(lattice.placements[stuck.remaining[0]])}")
    raise AssemblyError([head] + shown, tuple(names[b] for b in blocking[:6]))


def _score(lattice: Lattice, symmetry: _Symmetry, results: list[tuple]) -> list[dict]:
    names = [pl.name for pl in lattice.placements]
    scored = []
    for c, (root_label, root, tie_label, removals) in enumerate(results):
        variants: dict[tuple, int] = {}
        two, total = 0, 0
        for r in removals:
            variants.setdefault(symmetry.variant_key(lattice.spec_ids[r.brick], frozenset(r.held)), len(variants))
            two += len(r.ports) >= 2
            total += len(r.ports)
        scored.append({"candidate": c, "first_brick": names[root], "first_brick_rule": root_label,
                       "tie_break": tie_label, "fixator_variants": len(variants), "steps_with_two_port_faces": two,
                       "reachable_port_faces": total})
    return scored


def _choose(lattice: Lattice, scored: list[dict], results: list[tuple]) -> tuple[dict, list[str]]:
    """The best candidate by the ranking rules, and the rules written out with the one that decided."""
    best = min(scored, key=lambda s: (s["fixator_variants"], -s["steps_with_two_port_faces"],
                                      -s["reachable_port_faces"], s["candidate"]))
    rules = ["required: every brick after the first attaches to a cured brick through matching rings; its inlet and "
             "illumination ports sit on free ring faces reachable from outside; no brick is left enclosed "
             f"({len(scored)} candidate order(s) satisfy this)"]
    pool = scored
    for label, key in (("fewest fixator variants", lambda s: s["fixator_variants"]),
                       ("most steps with separate inlet and illumination faces", lambda s: -s["steps_with_two_port_faces"]),
                       ("most reachable port faces", lambda s: -s["reachable_port_faces"])):
        values = sorted({abs(key(s)) for s in pool})
        top = min(key(s) for s in pool)
        kept = [s for s in pool if key(s) == top]
        if len(pool) == 1:
            break
        if len(kept) < len(pool):
            rules.append(f"{label}: {abs(top)} (candidates ranged {values[0]}–{values[-1]}) — this rule chose")
        else:
            rules.append(f"{label}: all {len(pool)} remaining candidates tie at {abs(top)}")
        pool = kept
    if len(pool) > 1:
        rules.append(f"tie-break: first of {len(pool)} equal candidates in the fixed order (first brick, then order)")
    rules.append(f"chosen: first brick {who(lattice.placements[results[best['candidate']][1]])} "
                 f"({best['first_brick_rule']}); bricks built outward by bond distance from it, ties {best['tie_break']}")
    return best, rules


def plan(placements: Sequence, *, ports: PortPreferences | None = None, tolerance_mm: float = 0.01,
         first_brick: str | None = None, lattice: Lattice | None = None,
         requirements: PortRequirements | None = None) -> Plan:
    """Check compatibility and find a build order (see the module docstring).

    ``placements``: objects with ``.name``, ``.position`` (3 ints) and ``.spec`` (:class:`BrickSpec`).
    ``requirements``: what a ring must offer to carry the UV port or the inlet (default: any ring).
    Raises :class:`AssemblyError` for incompatible faces, disconnected or overlapping bricks, when no
    order works (naming the brick that blocks and why) and when a step would hold a ring towards an enclosed
    cavity (its fixator part could not be taken out).

        >>> plan(grid(reference, 3, 3, 3)).steps[1].ports
        Ports(inlet='+x#0', inflation='-z#0', illumination='+z#0')
    """
    ports = ports or PortPreferences()
    requirements = requirements or PortRequirements()
    lattice = lattice or check_compatibility(placements, tolerance_mm=tolerance_mm)
    grid = _Grid(lattice)
    symmetry = _Symmetry(lattice.specs)
    results = _candidate_orders(lattice, grid, _roots(lattice, first_brick), 2 if ports.distinct else 1,
                                _uv_faces(lattice, requirements))
    scored = _score(lattice, symmetry, results)
    best, rules = _choose(lattice, scored, results)
    steps, variants = _steps(lattice, symmetry, results[best["candidate"]][3], ports.ranked(), requirements)
    enclosed_steps = [s for s in steps if s.enclosed_held_faces]
    if enclosed_steps:
        raise AssemblyError([
            f"step {s.index}: brick {who(lattice.placements[lattice.index[s.position]])} holds rings on "
            f"{' '.join(f.value for f in s.enclosed_held_faces)} towards an enclosed cavity: that fixator part cannot be "
            f"taken out after curing (open the cavity to the outside, or leave those faces without rings)"
            for s in enclosed_steps], tuple(s.brick for s in enclosed_steps))
    keys = tuple(dict.fromkeys(s.canonical_key for s in steps))
    return Plan(steps=tuple(steps), rules=tuple(rules), fixator_variants=len(variants), variants=variants,
                size=lattice.size, candidates=tuple(scored), notes=(), canonical_keys=keys)

"""Shared-face compatibility and connectivity of bricks on the lattice.

On every shared face the two bricks' rings must coincide: a ring at ``(u, v)`` on ``+x`` of one brick is the
ring at ``Face.PX.mirrored_uv((u, v))`` on ``-x`` of its neighbour, with the same radii (within
``tolerance_mm``). Rings on one side only, two bricks at one position, bricks of different sizes and bricks
not connected to the rest (through shared faces with rings) are errors naming both bricks and the face.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from assembly.errors import AssemblyError
from bricks.faces import Face
from bricks.spec import BrickSpec

Position = tuple[int, int, int]
POSITIVE_FACES = (Face.PX, Face.PY, Face.PZ)
OFFSETS: dict[Face, Position] = {f: tuple(int(c) for c in f.normal) for f in Face}  # type: ignore[misc]


def fmt_pos(p: Position) -> str:
    return f"({p[0]},{p[1]},{p[2]})"


def who(placement) -> str:
    return f"'{placement.name}' {fmt_pos(placement.position)}"


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:g}"


@dataclass(frozen=True)
class _RingInfo:
    label: str
    center: tuple[float, float]
    r_in: float | None
    r_out: float | None
    r: float

    def describe(self, center: tuple[float, float] | None = None) -> str:
        u, v = center or self.center
        radii = (f"r_in {_num(self.r_in)} r_out {_num(self.r_out)}" if self.r_out is not None else f"r {_num(self.r)}")
        return f"ring {self.label} at ({round(u, 6) + 0.0}, {round(v, 6) + 0.0}) {radii}"


def _rings_by_face(spec: BrickSpec) -> dict[Face, list[_RingInfo]]:
    result: dict[Face, list[_RingInfo]] = {f: [] for f in Face}
    for g, ring in zip(spec.ring_geometries(), spec.rings, strict=True):
        result[ring.face].append(_RingInfo(g.label, (float(ring.center[0]), float(ring.center[1])),
                                           ring.r_in, ring.r_out, ring.pinning_radius))
    return result


def _close(a: float | None, b: float | None, tol: float) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return abs(a - b) <= tol


def _face_problems(rings_a: list[_RingInfo], rings_b: list[_RingInfo], face: Face, name_b: str, name_a: str,
                   tol: float) -> list[str]:
    """Problems between ``rings_a`` on ``face`` of A and ``rings_b`` on ``face.opposite`` of B (B's frame)."""
    if not rings_a and not rings_b:
        return []
    if not rings_a or not rings_b:
        has, lacks, f_has, f_lacks, n = ((name_a, name_b, face, face.opposite, len(rings_a)) if rings_a
                                         else (name_b, name_a, face.opposite, face, len(rings_b)))
        return [f"'{has}' has {n} ring(s) on {f_has.value}, '{lacks}' has none on {f_lacks.value} "
                f"(a face shared with a cured brick must carry the same rings, mirrored)"]
    problems = []
    unused = list(range(len(rings_b)))
    for ra in rings_a:
        mirrored = face.mirrored_uv(ra.center)
        match = None
        for j in unused:
            rb = rings_b[j]
            if (math.dist(mirrored, rb.center) <= tol and _close(ra.r_in, rb.r_in, tol)
                    and _close(ra.r_out, rb.r_out, tol) and _close(ra.r, rb.r, tol)):
                match = j
                break
        if match is None:
            near = min((rings_b[j] for j in unused), key=lambda rb: math.dist(mirrored, rb.center), default=None)
            hint = (f"; nearest on '{name_b}': {near.describe()}" if near is not None else "")
            problems.append(f"{ra.describe()} has no match on the neighbour (expected on {face.opposite.value} at "
                            f"({round(mirrored[0], 6) + 0.0}, {round(mirrored[1], 6) + 0.0})){hint}")
        else:
            unused.remove(match)
    for j in unused:
        rb = rings_b[j]
        back = face.opposite.mirrored_uv(rb.center)
        problems.append(f"{rb.describe()} on '{name_b}' has no match on '{name_a}' (expected on {face.value} at "
                        f"({round(back[0], 6) + 0.0}, {round(back[1], 6) + 0.0}))")
    return problems


@dataclass(frozen=True)
class Lattice:
    """Checked bricks, indexed in position order, with their bonds (shared faces with matching rings)."""

    placements: tuple            # sorted by position
    size: float
    positions: tuple[Position, ...]
    index: dict                  # position -> brick index
    spec_ids: tuple[int, ...]    # brick index -> distinct-spec index
    specs: tuple[BrickSpec, ...]  # distinct specs, in order of first appearance
    ring_faces: tuple[frozenset, ...]            # brick -> faces carrying rings
    bonds: tuple[tuple[tuple[Face, int], ...], ...]  # brick -> ((own face, neighbour index), ...)

    def neighbour(self, b: int, face: Face) -> int | None:
        p, d = self.positions[b], OFFSETS[face]
        return self.index.get((p[0] + d[0], p[1] + d[1], p[2] + d[2]))


def check_compatibility(placements: Sequence, tolerance_mm: float = 0.01) -> Lattice:
    """Check shared faces, positions, sizes and connectivity; return the bond structure.

    Raises :class:`AssemblyError` listing every problem, each naming both bricks (name and position) and
    the faces involved.
    """
    if not placements:
        raise AssemblyError("no bricks to assemble")
    if not (tolerance_mm > 0 and math.isfinite(tolerance_mm)):
        raise AssemblyError(f"tolerance_mm: must be a finite number > 0 mm (got {tolerance_mm!r})")
    problems: list[str] = []
    names: dict[str, object] = {}
    involved: list[str] = []
    for pl in placements:
        pos = tuple(int(c) for c in pl.position)
        if len(pos) != 3 or any(c != p for c, p in zip(pos, pl.position, strict=True)):
            problems.append(f"brick '{pl.name}': position must be three integers (got {pl.position!r})")
        if pl.name in names:
            problems.append(f"bricks {who(names[pl.name])} and {who(pl)}: the same name twice (names must be unique)")
            involved += [pl.name]
        names[pl.name] = pl
    if problems:
        raise AssemblyError(problems, tuple(involved))
    ordered = sorted(placements, key=lambda pl: (tuple(pl.position), pl.name))
    index: dict[Position, int] = {}
    for b, pl in enumerate(ordered):
        p = tuple(pl.position)
        if p in index:
            other = ordered[index[p]]
            problems.append(f"bricks {who(other)} and {who(pl)}: overlapping positions (both at {fmt_pos(p)})")
            involved += [other.name, pl.name]
        else:
            index[p] = b
    size = ordered[0].spec.size
    for pl in ordered[1:]:
        if pl.spec.size != size:
            problems.append(f"bricks {who(ordered[0])} and {who(pl)}: sizes differ ({size:g} mm vs {pl.spec.size:g} mm); "
                            f"all bricks of an assembly share one size")
            involved += [ordered[0].name, pl.name]
    if problems:
        raise AssemblyError(problems, tuple(dict.fromkeys(involved)))

    spec_index: dict[BrickSpec, int] = {}
    spec_ids = []
    for pl in ordered:
        spec_ids.append(spec_index.setdefault(pl.spec, len(spec_index)))
    specs = tuple(spec_index)
    by_face = [_rings_by_face(s) for s in specs]
    ring_faces = tuple(frozenset(f for f in Face if by_face[spec_ids[b]][f]) for b in range(len(ordered)))
    positions = tuple(tuple(pl.position) for pl in ordered)
    bonds: list[list[tuple[Face, int]]] = [[] for _ in ordered]
    cache: dict[tuple[int, int, Face], list[str]] = {}
    for a, pa in enumerate(positions):
        for face in POSITIVE_FACES:
            d = OFFSETS[face]
            b = index.get((pa[0] + d[0], pa[1] + d[1], pa[2] + d[2]))
            if b is None:
                continue
            key = (spec_ids[a], spec_ids[b], face)
            if key not in cache:
                cache[key] = _face_problems(by_face[key[0]][face], by_face[key[1]][face.opposite], face,
                                            "{B}", "{A}", tolerance_mm)
            found = cache[key]
            if found:
                head = f"bricks {who(ordered[a])} {face.value} and {who(ordered[b])} {face.opposite.value}: "
                for text in found:
                    problems.append(head + text.replace("{A}", ordered[a].name).replace("{B}", ordered[b].name))
                involved += [ordered[a].name, ordered[b].name]
            elif face in ring_faces[a]:
                bonds[a].append((face, b))
                bonds[b].append((face.opposite, a))
    if problems:
        raise AssemblyError(problems, tuple(dict.fromkeys(involved)))

    lattice = Lattice(tuple(ordered), float(size), positions, index, tuple(spec_ids), specs, ring_faces,
                      tuple(tuple(sorted(bs, key=lambda fb: fb[0].index)) for bs in bonds))
    _check_connected(lattice)
    return lattice


def _check_connected(lattice: Lattice) -> None:
    n = len(lattice.positions)
    component = [-1] * n
    sizes = []
    for start in range(n):
        if component[start] >= 0:
            continue
        c = len(sizes)
        component[start] = c
        stack, count = [start], 0
        while stack:
            b = stack.pop()
            count += 1
            for _, nb in lattice.bonds[b]:
                if component[nb] < 0:
                    component[nb] = c
                    stack.append(nb)
        sizes.append(count)
    if len(sizes) == 1:
        return
    main = max(range(len(sizes)), key=lambda c: (sizes[c], -c))
    main_bricks = [b for b in range(n) if component[b] == main]
    problems, involved = [], []
    for c in range(len(sizes)):
        if c == main:
            continue
        members = [b for b in range(n) if component[b] == c]
        # the closest pair between this part and the main part names both bricks (and the face if they touch)
        best = None
        for b in members:
            pb = lattice.positions[b]
            for m in main_bricks:
                pm = lattice.positions[m]
                d = sum(abs(pb[i] - pm[i]) for i in range(3))
                if best is None or d < best[0]:
                    best = (d, b, m)
        _, b, m = best
        pb, pm = lattice.placements[b], lattice.placements[m]
        listed = ", ".join(f"'{lattice.placements[x].name}'" for x in members[:5]) + (" …" if len(members) > 5 else "")
        if best[0] == 1:
            face = next(f for f in Face if lattice.neighbour(b, f) == m)
            why = (f"they touch on {face.value} / {face.opposite.value} but share no rings there, so the later one "
                   f"has nothing cured to attach to")
            where = f"bricks {who(pb)} {face.value} and {who(pm)} {face.opposite.value}"
        else:
            why = f"nearest lattice distance {best[0]} (no shared face)"
            where = f"bricks {who(pb)} and {who(pm)}"
        problems.append(f"{where}: not connected — {len(members)} brick(s) ({listed}) are not attached to the "
                        f"{sizes[main]} other(s) through faces with rings; {why}")
        involved += [pb.name, pm.name]
    raise AssemblyError(problems, tuple(dict.fromkeys(involved)))

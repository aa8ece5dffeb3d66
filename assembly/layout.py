"""Bricks on the lattice: :class:`Placement` and generators for common layouts.

A brick at lattice position ``p = (i, j, k)`` occupies the cube of side ``L`` centred at ``p·L``; face ``+x``
of the brick at ``p`` touches face ``-x`` of the brick at ``p + (1, 0, 0)``.

    >>> from bricks import BrickSpec, Ring
    >>> ref = BrickSpec(size=80.0, volume="uniform",
    ...                 rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    >>> [p.position for p in line(ref, 3, axis="y")]
    [(0, 0, 0), (0, 1, 0), (0, 2, 0)]
    >>> len(hollow_shell(ref, 3, 3, 3))
    26
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from assembly.errors import AssemblyError
from bricks.rotations import IDENTITY, CubeRotation
from bricks.spec import BrickSpec

Position = tuple[int, int, int]


@dataclass(frozen=True)
class Placement:
    """One brick of an assembly: a unique name, a lattice position and its spec (rings in its own frame)."""

    name: str
    position: Position
    spec: BrickSpec


def rotation_from_quarter_turns(turns: Sequence[int]) -> CubeRotation:
    """Quarter turns about x, then y, then z (as in ``[assembly] brick_types.rotation``)."""
    result = IDENTITY
    for axis, n in zip("xyz", turns, strict=True):
        result = CubeRotation.about_axis(axis, int(n)) @ result
    return result


BrickType = BrickSpec | tuple[BrickSpec, CubeRotation]


def _resolve(types: BrickType | Sequence[BrickType]) -> list[BrickSpec]:
    if isinstance(types, BrickSpec) or (isinstance(types, tuple) and len(types) == 2
                                        and isinstance(types[1], CubeRotation)):
        types = [types]  # type: ignore[list-item]
    specs = []
    for item in types:  # type: ignore[union-attr]
        if isinstance(item, BrickSpec):
            specs.append(item)
        else:
            spec, rotation = item
            specs.append(spec if rotation == IDENTITY else spec.rotated(rotation))
    if not specs:
        raise AssemblyError("brick_types: at least one brick type is required")
    return specs


def _name(prefix: str, p: Position) -> str:
    return f"{prefix}_{p[0]}_{p[1]}_{p[2]}"


def _place(specs: list[BrickSpec], cells: Iterable[Position], origin: Position, prefix: str) -> tuple[Placement, ...]:
    result = []
    for c in cells:
        p = (origin[0] + c[0], origin[1] + c[1], origin[2] + c[2])
        result.append(Placement(_name(prefix, p), p, specs[(c[0] + c[1] + c[2]) % len(specs)]))
    return tuple(result)


def _box(nx: int, ny: int, nz: int) -> list[Position]:
    for n, axis in ((nx, "nx"), (ny, "ny"), (nz, "nz")):
        if int(n) < 1:
            raise AssemblyError(f"{axis}: must be ≥ 1 (got {n})")
    return [(i, j, k) for k in range(nz) for j in range(ny) for i in range(nx)]


def line(spec: BrickType | Sequence[BrickType], n: int, axis: str = "x", *, origin: Position = (0, 0, 0),
         prefix: str = "b") -> tuple[Placement, ...]:
    """``n`` bricks in a row along ``axis``; several types alternate (type ``t mod len(types)``)."""
    if axis not in ("x", "y", "z"):
        raise AssemblyError(f"axis: must be x, y or z (got {axis!r})")
    shape = [1, 1, 1]
    shape["xyz".index(axis)] = int(n)
    return grid(spec, *shape, origin=origin, prefix=prefix)


def grid(spec_or_types: BrickType | Sequence[BrickType], nx: int, ny: int, nz: int, *,
         origin: Position = (0, 0, 0), prefix: str = "b") -> tuple[Placement, ...]:
    """A full ``nx × ny × nz`` block. Brick ``(i, j, k)`` gets type ``(i + j + k) mod len(types)``; a type is a
    spec or ``(spec, rotation)`` (the spec turned by ``spec.rotated``)."""
    return _place(_resolve(spec_or_types), _box(nx, ny, nz), origin, prefix)


def hollow_shell(spec: BrickType | Sequence[BrickType], nx: int, ny: int, nz: int, *,
                 origin: Position = (0, 0, 0), prefix: str = "b") -> tuple[Placement, ...]:
    """The bricks on the boundary of an ``nx × ny × nz`` box (each ≥ 3), leaving a closed cavity inside."""
    for n, axis in ((nx, "nx"), (ny, "ny"), (nz, "nz")):
        if int(n) < 3:
            raise AssemblyError(f"{axis}: a hollow shell needs ≥ 3 (got {n})")
    cells = [c for c in _box(nx, ny, nz)
             if c[0] in (0, nx - 1) or c[1] in (0, ny - 1) or c[2] in (0, nz - 1)]
    return _place(_resolve(spec), cells, origin, prefix)


def generate(config, bricks: Mapping[str, BrickSpec], *, prefix: str = "b", base_dir=None) -> tuple[Placement, ...]:
    """The placements of a generated ``[assembly]`` layout (``line``, ``grid`` or ``shell``).

    ``bricks`` maps the project's brick names to their specs; ``config`` is an :class:`AssemblyConfig`.
    """
    if config.layout == "explicit":
        raise AssemblyError("layout: 'explicit' places the [[bricks]] themselves; nothing to generate")
    if config.layout == "voxels":
        return _without(voxels(config, bricks, prefix=prefix, base_dir=base_dir), config.openings, config.origin)
    types = []
    for t, ref in enumerate(config.brick_types):
        if ref.brick not in bricks:
            known = ", ".join(sorted(bricks)) or "none"
            raise AssemblyError(f"brick_types[{t}].brick: no brick named {ref.brick!r} (bricks: {known})")
        types.append((bricks[ref.brick], rotation_from_quarter_turns(ref.rotation)))
    nx, ny, nz = config.shape
    if config.layout == "shell":
        return _without(hollow_shell(types, nx, ny, nz, origin=config.origin, prefix=prefix), config.openings,
                        config.origin)
    return _without(grid(types, nx, ny, nz, origin=config.origin, prefix=prefix), config.openings, config.origin)


def read_cells(path) -> dict[Position, str]:
    """A voxel layout's cells from a file: CSV with columns ``i, j, k, type`` or a ``.npy`` integer array indexed
    ``[i, j, k]`` (0 empty, ``n`` the legend key ``"n"``). AssemblyError naming the file, row or cell."""
    import csv
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        raise AssemblyError(f"cells_file: {path}: no such file")
    cells: dict[Position, str] = {}
    if path.suffix.lower() == ".npy":
        import numpy as np

        try:
            array = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise AssemblyError(f"cells_file: {path}: not a numpy array file ({error})") from None
        if array.ndim != 3 or array.dtype.kind not in "iub":
            raise AssemblyError(f"cells_file: {path}: needs a 3-D integer array [i, j, k] (got {array.ndim}-D "
                                f"{array.dtype})")
        for i, j, k in zip(*np.nonzero(array), strict=True):
            cells[(int(i), int(j), int(k))] = str(int(array[i, j, k]))
        return cells
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    for n, row in enumerate(rows, start=2):
        try:
            cell = (int(row["i"]), int(row["j"]), int(row["k"]))
            key = row["type"].strip()
        except (KeyError, TypeError, ValueError, AttributeError):
            raise AssemblyError(f"cells_file: {path}: line {n}: needs integer columns i, j, k and a type "
                                f"(got {dict(row)})") from None
        if cell in cells:
            raise AssemblyError(f"cells_file: {path}: line {n}: cell {cell} is given twice")
        cells[cell] = key
    return cells


def voxels(config, bricks: Mapping[str, BrickSpec], *, prefix: str = "b", base_dir=None) -> tuple[Placement, ...]:
    """The bricks a ``voxels`` layout draws: each cell's legend entry, turned as it says, at ``origin + (i, j, k)``
    (cells from ``layers``, or from ``cells_file`` relative to ``base_dir``)."""
    from pathlib import Path

    if config.cells_file is not None:
        drawn = read_cells(Path(base_dir or ".") / config.cells_file)
        for cell, key in drawn.items():
            if key not in config.legend:
                known = ", ".join(sorted(config.legend)) or "none"
                raise AssemblyError(f"cells_file: cell {cell} has type {key!r}, which is not in the legend (keys: {known})")
    else:
        drawn = config.voxel_cells()
    types = {}
    for key, ref in config.legend.items():
        if ref.brick not in bricks:
            known = ", ".join(sorted(bricks)) or "none"
            raise AssemblyError(f"legend.{key}.brick: no brick named {ref.brick!r} (bricks: {known})")
        rotation = rotation_from_quarter_turns(ref.rotation)
        types[key] = bricks[ref.brick] if rotation == IDENTITY else bricks[ref.brick].rotated(rotation)
    o = config.origin
    return tuple(Placement(_name(prefix, (o[0] + i, o[1] + j, o[2] + k)), (o[0] + i, o[1] + j, o[2] + k), types[key])
                 for (i, j, k), key in sorted(drawn.items(), key=lambda c: (c[0][2], c[0][1], c[0][0])))


def _without(placements: tuple[Placement, ...], openings, origin: Position) -> tuple[Placement, ...]:
    """The layout with the opening cells (relative to ``origin``) taken out; every opening must be a brick."""
    if not openings:
        return placements
    at = {p.position: p for p in placements}
    removed = set()
    for n, cell in enumerate(openings):
        p = (origin[0] + cell[0], origin[1] + cell[1], origin[2] + cell[2])
        if p not in at:
            raise AssemblyError(f"openings[{n}]: cell {tuple(cell)} is not a brick of the layout")
        removed.add(p)
    return tuple(pl for pl in placements if pl.position not in removed)

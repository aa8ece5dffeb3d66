"""The symmetry group of the cube: 24 rotations and 24 mirrors, as signed permutation matrices.

    >>> len(ROTATIONS), len(MIRRORS)
    (24, 24)
    >>> quarter = CubeRotation.about_axis("z", 1)
    >>> quarter.apply((1.0, 0.0, 0.0))
    (0.0, 1.0, 0.0)
    >>> (quarter @ quarter @ quarter @ quarter) == IDENTITY
    True
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import permutations, product

from bricks.faces import Face, Vector

Matrix = tuple[tuple[int, int, int], tuple[int, int, int], tuple[int, int, int]]


def _det(m: Matrix) -> int:
    return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))


@dataclass(frozen=True, order=True)
class CubeRotation:
    """An orthogonal map of the cube onto itself (``det = +1`` rotation, ``-1`` mirror), exact in integers."""

    matrix: Matrix

    def __post_init__(self) -> None:
        rows = self.matrix
        if sorted(abs(c) for row in rows for c in row) != [0, 0, 0, 0, 0, 0, 1, 1, 1] or abs(_det(rows)) != 1:
            raise ValueError(f"{rows} is not a signed permutation matrix")

    @classmethod
    def about_axis(cls, axis: str, quarter_turns: int) -> CubeRotation:
        """Rotation by ``quarter_turns × 90°`` about ``axis`` (``"x"``, ``"y"`` or ``"z"``), right-handed."""
        i = "xyz".index(axis)
        j, k = (i + 1) % 3, (i + 2) % 3
        turn = [[0] * 3 for _ in range(3)]
        turn[i][i] = 1
        turn[k][j], turn[j][k] = 1, -1
        one = cls(tuple(tuple(r) for r in turn))  # type: ignore[arg-type]
        result = IDENTITY
        for _ in range(quarter_turns % 4):
            result = one @ result
        return result

    @property
    def is_mirror(self) -> bool:
        """True for an improper map (``det = -1``)."""
        return _det(self.matrix) < 0

    def apply(self, vector: tuple[float, float, float]) -> Vector:
        """The image of a 3D vector or point (cube centred on the origin)."""
        return tuple(float(sum(self.matrix[r][c] * vector[c] for c in range(3))) + 0.0 for r in range(3))  # type: ignore[return-value]

    def face(self, face: Face) -> Face:
        """The face that ``face`` is carried to."""
        return Face.from_normal(self.apply(face.normal))

    def inverse(self) -> CubeRotation:
        """The inverse map (the transpose)."""
        return CubeRotation(tuple(tuple(self.matrix[c][r] for c in range(3)) for r in range(3)))  # type: ignore[arg-type]

    def __matmul__(self, other: CubeRotation) -> CubeRotation:
        """Composition: ``(a @ b).apply(x) == a.apply(b.apply(x))``."""
        return CubeRotation(tuple(tuple(sum(self.matrix[r][k] * other.matrix[k][c] for k in range(3))
                                        for c in range(3)) for r in range(3)))  # type: ignore[arg-type]


def _all_maps() -> list[CubeRotation]:
    maps = []
    for perm in permutations(range(3)):
        for signs in product((1, -1), repeat=3):
            rows = [[0] * 3 for _ in range(3)]
            for r in range(3):
                rows[r][perm[r]] = signs[r]
            maps.append(CubeRotation(tuple(tuple(r) for r in rows)))  # type: ignore[arg-type]
    return sorted(maps)


IDENTITY = CubeRotation(((1, 0, 0), (0, 1, 0), (0, 0, 1)))
ROTATIONS: tuple[CubeRotation, ...] = tuple(m for m in _all_maps() if not m.is_mirror)
"""The 24 proper rotations of the cube, in a fixed order."""
MIRRORS: tuple[CubeRotation, ...] = tuple(m for m in _all_maps() if m.is_mirror)
"""The 24 improper symmetries (a reflection composed with a rotation)."""

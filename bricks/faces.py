"""The six faces of a brick cube and their in-plane frames.

The cube of side ``L`` is centred on the origin. Each face has an outward unit ``normal`` and a
right-handed in-plane frame ``(u, v)`` with ``u × v = normal``; a ring centre ``(u, v)`` on a face is the
point ``normal·L/2 + u·u_axis + v·v_axis``::

    >>> Face("+x").point((3.0, 4.0), size=80.0)
    (40.0, 3.0, 4.0)
    >>> Face.from_normal((0, 0, -1))
    <Face.NZ: '-z'>

| face | normal | u axis | v axis |
|------|--------|--------|--------|
| +x   | +x     | +y     | +z     |
| -x   | -x     | +z     | +y     |
| +y   | +y     | +z     | +x     |
| -y   | -y     | +x     | +z     |
| +z   | +z     | +x     | +y     |
| -z   | -z     | +y     | +x     |

Two bricks sharing a face see the same physical point with ``u`` and ``v`` swapped: a point ``(u, v)``
on ``+x`` of one brick is ``(v, u)`` on ``-x`` of its neighbour at ``+x`` (see :meth:`Face.mirrored_uv`).
"""

from __future__ import annotations

from enum import Enum

Vector = tuple[float, float, float]

_AXES: dict[str, tuple[Vector, Vector, Vector]] = {
    # name: (normal, u_axis, v_axis)
    "+x": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "-x": ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    "+y": ((0, 1, 0), (0, 0, 1), (1, 0, 0)),
    "-y": ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    "+z": ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
    "-z": ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
}


def _dot(a: Vector, b: Vector) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


class Face(str, Enum):
    """A face of the brick cube, named by its outward normal."""

    PX = "+x"
    NX = "-x"
    PY = "+y"
    NY = "-y"
    PZ = "+z"
    NZ = "-z"

    @property
    def normal(self) -> Vector:
        """Outward unit normal."""
        return _AXES[self.value][0]

    @property
    def u_axis(self) -> Vector:
        """First in-plane axis (unit vector)."""
        return _AXES[self.value][1]

    @property
    def v_axis(self) -> Vector:
        """Second in-plane axis, ``u × v = normal``."""
        return _AXES[self.value][2]

    @property
    def opposite(self) -> Face:
        """The face on the other side of the cube (and the neighbour's face that touches this one)."""
        return Face.from_normal(tuple(-c for c in self.normal))

    @property
    def index(self) -> int:
        """Position in the fixed order ``+x -x +y -y +z -z`` (used for sorting)."""
        return list(Face).index(self)

    @classmethod
    def from_normal(cls, normal: tuple[float, float, float]) -> Face:
        """The face whose outward normal is ``normal`` (a signed unit axis)."""
        for face in cls:
            if _dot(face.normal, normal) > 0.5:
                return face
        raise ValueError(f"{normal} is not a signed unit axis")

    def point(self, uv: tuple[float, float], size: float) -> Vector:
        """3D point of face coordinates ``uv`` on a cube of side ``size`` (mm)."""
        half = size / 2.0
        n, u, v = _AXES[self.value]
        return tuple(float(n[i] * half + u[i] * uv[0] + v[i] * uv[1]) for i in range(3))  # type: ignore[return-value]

    def uv(self, point: tuple[float, float, float]) -> tuple[float, float]:
        """Face coordinates of a 3D point (its projection on the face frame)."""
        return (float(_dot(point, self.u_axis)), float(_dot(point, self.v_axis)))

    def mirrored_uv(self, uv: tuple[float, float]) -> tuple[float, float]:
        """Coordinates on the neighbour's touching face (``self.opposite``) of the same physical point."""
        point = (uv[0] * self.u_axis[0] + uv[1] * self.v_axis[0],
                 uv[0] * self.u_axis[1] + uv[1] * self.v_axis[1],
                 uv[0] * self.u_axis[2] + uv[1] * self.v_axis[2])
        return self.opposite.uv(point)

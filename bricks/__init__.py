"""The vocabulary of LiquiFab: faces, rings, brick specifications, cube symmetries, units.

    >>> from bricks import BrickSpec, Ring, Face, ROTATIONS
    >>> ring = Ring(face=Face.PZ, r_in=20.0, r_out=25.0)
    >>> BrickSpec(size=80.0, rings=[ring], volume="uniform").canonical()[0].rings[0].face
    <Face.PX: '+x'>

No heavy imports here: numpy-free, so specs load fast everywhere.
"""

from bricks.errors import LiquifabError, SpecError
from bricks.faces import Face
from bricks.rotations import ROTATIONS, CubeRotation
from bricks.spec import NAMED_VOLUMES, BrickSpec, Ring, RingGeometry
from bricks.units import ml_to_mm3, mm3_to_ml

__all__ = [
    "BrickSpec", "CubeRotation", "Face", "LiquifabError", "NAMED_VOLUMES", "ROTATIONS", "Ring", "RingGeometry",
    "SpecError", "ml_to_mm3", "mm3_to_ml",
]

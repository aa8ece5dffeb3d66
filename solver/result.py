"""The frozen result of a solve: the mesh, its measures, and whether (and why not) it converged."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

# Facet labels. Free surfaces carry tension 1; wetted and closure facets carry none but bound the volume.
OUTER = 0
"""Free surface pinned on the outer circles (the sheet itself in the sheet model)."""
INNER = 1
"""Free surface pinned on the inner circles (shell model)."""
WETTED = 2
"""Fixed, wetted solid facets (the ring annuli): zero tension, part of the liquid boundary."""
CLOSURE = 3
"""Fixed virtual facets that only close a volume (discs inside circles, caps on sliding planes)."""

LABEL_NAMES = {OUTER: "outer", INNER: "inner", WETTED: "wetted", CLOSURE: "closure"}


@dataclass(frozen=True)
class SolveResult:
    """A solved surface. ``converged`` is False with a ``reason`` whenever a stated tolerance did not hold.

    Geometry is plain arrays: ``vertices (n, 3)`` mm, ``faces (m, 3)`` oriented outward from the liquid,
    ``face_labels (m,)`` one of :data:`OUTER`, :data:`INNER`, :data:`WETTED`, :data:`CLOSURE`.
    ``mean_curvature`` is ``H`` (1/mm), the volume multiplier over two: ``Δp = 2γH``, positive where the
    surface bulges out of the liquid.

    ``levels`` holds one record per refinement level (and nothing else); ``named_volumes`` the named target
    volumes a caller resolved before the solve (e.g. ``{"closing_volume_mm3": 32133.0}``), empty otherwise.
    ``converged`` is False for a shell whose inner and outer surfaces cross (``thickness_min < 0``).
    """

    converged: bool
    reason: str
    vertices: np.ndarray
    faces: np.ndarray
    face_labels: np.ndarray
    area: float
    area_outer: float
    area_inner: float
    volume: float
    mean_curvature: float
    mean_curvature_spread: float
    vertex_mean_curvature: np.ndarray
    iterations: int
    seconds: float
    stable: bool | None = None
    area_extrapolated: float | None = None
    target_volume: float | None = None
    inflation_volume: float | None = None
    thickness_min: float | None = None
    thickness_max: float | None = None
    thickness_mean: float | None = None
    vertex_thickness: np.ndarray | None = None
    levels: tuple[dict, ...] = field(default_factory=tuple)
    history: tuple[dict, ...] = field(default_factory=tuple)
    named_volumes: Mapping[str, float] = field(default_factory=dict)

    def faces_labelled(self, *labels: int) -> np.ndarray:
        """The faces carrying any of ``labels``."""
        return self.faces[np.isin(self.face_labels, labels)]

    @property
    def liquid_faces(self) -> np.ndarray:
        """Faces of the liquid body's boundary: free and wetted, without virtual closures."""
        return self.faces[self.face_labels != CLOSURE]

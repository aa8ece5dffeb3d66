"""Whole-habitat models for architects' tools: every cured shell placed, one node per brick named by its step and
brick, coloured by step — ``habitat.glb`` (glTF 2.0, the web and most 3D tools) and ``habitat.obj`` (one ``o``
object per brick). Millimetres, the habitat frame; deterministic bytes.

    >>> write_habitat_models(Path("out"), [(1, "A", V_a, F_a), (2, "B", V_b, F_b)])
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from assembly.files import write_bytes_atomic

COLORMAP = "viridis"
"""Step colours (early dark, late bright), the same as build-order.png."""


def node_name(step: int, brick: str, steps: int) -> str:
    """``step<NN>-<brick>``: sorts in build order in any tool's outliner."""
    return f"step{step:0{max(2, len(str(steps)))}d}-{brick}"


def habitat_scene(bodies: Sequence[tuple[int, str, np.ndarray, np.ndarray]]):
    """A trimesh Scene with one node (and geometry) per brick, in build order."""
    import matplotlib
    import trimesh

    cmap = matplotlib.colormaps[COLORMAP]
    scene = trimesh.Scene()
    n = len(bodies)
    for step, brick, vertices, faces in sorted(bodies, key=lambda b: b[0]):
        mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False)
        rgba = (np.array(cmap((step - 1) / max(n - 1, 1))) * 255).round().astype(np.uint8)
        mesh.visual.face_colors = np.tile(rgba, (len(mesh.faces), 1))
        name = node_name(step, brick, n)
        scene.add_geometry(mesh, node_name=name, geom_name=name)
    return scene


def write_habitat_models(directory: Path, bodies: Sequence[tuple[int, str, np.ndarray, np.ndarray]]) -> list[Path]:
    """``habitat.glb`` and ``habitat.obj`` in ``directory`` from ``(step, brick, V, F)`` bodies in the habitat frame."""
    if not bodies:
        raise ValueError("habitat models: no bodies")
    scene = habitat_scene(bodies)
    directory = Path(directory)
    glb = write_bytes_atomic(directory / "habitat.glb", scene.export(file_type="glb"))
    text = scene.export(file_type="obj", include_color=False, include_normals=False)
    obj = write_bytes_atomic(directory / "habitat.obj", (text if isinstance(text, str) else text.decode()).encode())
    return [glb, obj]

"""The liquid body as binary glTF (``.glb``) for any 3D viewer: outer, inner and wetted surfaces as named
meshes, free surfaces coloured by wall thickness (vertex colours). Same model → same bytes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from liquifab.report.model import LiquidModel
from solver.result import INNER, OUTER, WETTED

__all__ = ["glb_bytes", "write_glb"]

_PARTS = ((OUTER, "outer_free_surface", (0.95, 0.65, 0.20)), (INNER, "inner_free_surface", (0.85, 0.35, 0.25)),
          (WETTED, "wetted_annuli", (0.55, 0.55, 0.58)))


def glb_bytes(model: LiquidModel) -> bytes:
    import matplotlib
    import trimesh

    colormap = matplotlib.colormaps["turbo"]
    thickness = model.thickness
    if thickness is not None and np.isfinite(thickness).any():
        finite = thickness[np.isfinite(thickness)]
        low, high = float(finite.min()), float(finite.max())
    scene = trimesh.Scene()
    for label, name, rgb in _PARTS:
        faces = model.faces[model.labels == label]
        if len(faces) == 0:
            continue
        used, local = np.unique(faces, return_inverse=True)
        vertices = model.vertices[used]
        colors = np.tile(np.r_[rgb, 1.0], (len(used), 1))
        if thickness is not None and label in (OUTER, INNER) and high > low:
            t = thickness[used]
            ok = np.isfinite(t)
            colors[ok] = colormap((t[ok] - low) / (high - low))
        mesh = trimesh.Trimesh(vertices=vertices, faces=local.reshape(-1, 3), process=False,
                               vertex_colors=np.round(colors * 255).astype(np.uint8))
        scene.add_geometry(mesh, node_name=name, geom_name=name)
    return trimesh.exchange.gltf.export_glb(scene, include_normals=True)


def write_glb(model: LiquidModel, path: Path) -> Path:
    Path(path).write_bytes(glb_bytes(model))
    return Path(path)

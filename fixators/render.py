"""Offscreen picture of a fixator with its liquid body (matplotlib mplot3d): ``python -m fixators.render OUT.png``."""

from __future__ import annotations

import sys
from pathlib import Path


def render(fixator, path: Path, hide: tuple[str, ...] = ("panel_px", "panel_py", "panel_pz")) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    fig = plt.figure(figsize=(8, 8), dpi=110)
    ax = fig.add_subplot(projection="3d")
    light = np.array([0.4, -0.5, 0.75])
    light /= np.linalg.norm(light)
    for part in fixator.parts:
        if part.name in hide:
            continue
        mesh = part.mesh
        shade = 0.45 + 0.55 * np.clip(mesh.face_normals @ light, 0, 1)
        colors = np.clip(np.outer(shade, part.color), 0, 1)
        alpha = 0.9 if part.printed else 0.75
        poly = Poly3DCollection(mesh.triangles, facecolors=np.c_[colors, np.full(len(colors), alpha)], linewidths=0)
        ax.add_collection3d(poly)
    lim = 60
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_zlim(-lim, lim)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=24, azim=35)
    ax.set_axis_off()
    ax.set_title("Reference fixator (cut away: +x, +y, +z panels) with the liquid body", fontsize=11)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def main(argv: list[str]) -> int:
    root = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root))
    from bricks import BrickSpec, Ring
    from fixators import build_fixator

    liquid_source = "stand-in"
    spec = BrickSpec(size=80.0, volume=60000.0,
                     rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    try:
        from solver import solve_annuli  # type: ignore[attr-defined]

        liquid = solve_annuli(spec)
        liquid_source = "solved"
    except Exception:
        from tests._liquid_standin import standin_liquid

        liquid = standin_liquid(spec)
    out = Path(argv[0]) if argv else root / "fixators" / "docs" / "reference-fixator.png"
    render(build_fixator(spec, liquid), out)
    print(f"wrote {out} ({liquid_source} liquid body)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Offscreen pictures (matplotlib Agg, PNG): wall-thickness maps, diagonal sections, convergence plots,
the fixator with its liquid body, and the deviation map of a scan comparison.

Every function takes plain arrays or a :class:`~liquifab.report.model.LiquidModel` and a path, writes one PNG
and returns the path. Nothing here opens a window: the Agg backend is selected on import.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

from bricks.errors import LiquifabError

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import colors as mcolors  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import PathPatch  # noqa: E402
from matplotlib.path import Path as MplPath  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from liquifab.report.model import LiquidModel  # noqa: E402
from solver.result import CLOSURE, INNER, OUTER, WETTED  # noqa: E402

__all__ = ["DIAGONAL_NORMAL", "convergence_plot", "deviation_map", "fixator_picture", "section_loops", "section_plot",
           "surface_axes", "sweep_plots", "thickness_map"]

DIAGONAL_NORMAL = np.array([1.0, -1.0, 0.0]) / math.sqrt(2.0)
"""Normal of the default section plane: the vertical diagonal plane through the ±x±y edges (contains z and (1, 1, 0))."""

LIGHT = np.array([0.35, -0.55, 0.76]) / np.linalg.norm([0.35, -0.55, 0.76])
WETTED_RGB = np.array([0.55, 0.55, 0.58])
PNG_META = {"Software": None}  # no matplotlib version in the file: same picture, same bytes


def _face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    length = np.linalg.norm(n, axis=1)
    return n / np.where(length > 0, length, 1.0)[:, None]


def _shade(V: np.ndarray, F: np.ndarray, rgb: np.ndarray, strength: float = 0.45) -> np.ndarray:
    """Lambert shading (two-sided, so inner surfaces seen through openings are lit too)."""
    lambert = np.abs(_face_normals(V, F) @ LIGHT)
    factor = (1.0 - strength) + strength * lambert
    return np.clip(rgb[:, :3] * factor[:, None], 0.0, 1.0)


def surface_axes(ax, V: np.ndarray, F: np.ndarray, face_rgb: np.ndarray, *, extent: float, elev: float = 24.0,
                 azim: float = 35.0, alpha: float = 1.0, title: str = "") -> None:
    """Draw one triangle mesh (one collection, so its faces are depth-sorted together) on a 3D axis."""
    rgba = np.c_[_shade(V, F, face_rgb), np.full(len(F), alpha)]
    ax.add_collection3d(Poly3DCollection(V[F], facecolors=rgba, linewidths=0, edgecolors="none"))
    for setter in (ax.set_xlim, ax.set_ylim, ax.set_zlim):
        setter(-extent, extent)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=10)


def _extent(V: np.ndarray) -> float:
    return float(np.abs(V).max()) * 1.02 if len(V) else 1.0


def _half_side(model: LiquidModel, normal: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Faces whose centroid lies on the positive side of the plane (the cut-away view keeps the far half)."""
    centroid = model.vertices[model.faces].mean(axis=1)
    return (centroid - origin) @ normal > 0


def thickness_map(model: LiquidModel, path: Path, *, title: str | None = None, cmap: str = "turbo",
                  dpi: int = 110) -> Path:
    """The body coloured by local wall thickness (the paper's Figure 4e–h): the whole body and the half behind the
    diagonal section plane (which shows the inner surface). Wetted annuli are grey."""
    if model.thickness is None:
        raise LiquifabError("thickness map: the solution has no wall thickness (sheet model)")
    keep = model.labels != CLOSURE
    F_all, labels = model.faces[keep], model.labels[keep]
    t_face = model.face_scalar(model.thickness)[keep]
    free = np.isin(labels, (OUTER, INNER)) & np.isfinite(t_face)
    values = t_face[free]
    low, high = (float(values.min()), float(values.max())) if len(values) else (0.0, 1.0)
    norm = mcolors.Normalize(vmin=max(0.0, low), vmax=high if high > low else low + 1e-6)
    colormap = plt.get_cmap(cmap)
    rgb = np.tile(WETTED_RGB, (len(F_all), 1))
    rgb[free] = colormap(norm(values))[:, :3]
    V = model.vertices
    extent = _extent(V)
    fig = plt.figure(figsize=(11.5, 5.6), dpi=dpi)
    ax1 = fig.add_subplot(1, 2, 1, projection="3d")
    surface_axes(ax1, V, F_all, rgb, extent=extent, title="whole body")
    centroid = V[F_all].mean(axis=1)
    half = centroid @ DIAGONAL_NORMAL < 0
    ax2 = fig.add_subplot(1, 2, 2, projection="3d")
    surface_axes(ax2, V, F_all[half], rgb[half], extent=extent, azim=-45.0 + 180.0, elev=18.0,
                 title="cut along the diagonal plane (inside visible)")
    mappable = plt.cm.ScalarMappable(norm=norm, cmap=colormap)
    bar = fig.colorbar(mappable, ax=[ax1, ax2], shrink=0.7, pad=0.02, fraction=0.03)
    bar.set_label("wall thickness (mm)")
    t_min = model.numbers.get("thickness_min_mm", low)
    t_max = model.numbers.get("thickness_max_mm", high)
    fig.suptitle(title or f"{model.name}: wall thickness {t_min:.2f}–{t_max:.2f} mm (colours: per-face mean; grey: "
                 f"wetted annuli)", fontsize=12)
    fig.savefig(path, metadata=PNG_META)
    plt.close(fig)
    return Path(path)


# ---------------------------------------------------------------------------------------------- sections


def section_loops(V: np.ndarray, F: np.ndarray, normal: np.ndarray, origin: np.ndarray | None = None):
    """Cut the mesh ``(V, F)`` by a plane: ``(points, segments, face_of_segment)``.

    Points are where mesh edges cross the plane (one per crossing edge, so adjacent faces share them exactly);
    each segment is oriented so that the region inside an outward-oriented closed surface lies on its left in
    the plane frame (``u × v = normal``): outer boundaries run counter-clockwise, holes clockwise.
    """
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    origin = np.zeros(3) if origin is None else np.asarray(origin, float)
    d = (V - origin) @ normal
    side = d > 0
    a_side = side[F]
    b_side = np.roll(a_side, -1, axis=1)  # edge k of a face runs from corner k to corner k + 1
    leaving = a_side & ~b_side  # positive → negative along the face's own orientation
    entering = ~a_side & b_side
    cut = leaving.any(axis=1)
    face_ids = np.flatnonzero(cut)
    Fc = F[cut]
    rows = np.arange(len(Fc))
    start_slot = np.argmax(leaving[cut], axis=1)
    end_slot = np.argmax(entering[cut], axis=1)

    def edge_of(slot):
        a = Fc[rows, slot]
        b = Fc[rows, (slot + 1) % 3]
        return np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1)

    # an edge shared by two faces is traversed in opposite directions by them, so a segment that starts on
    # an edge in one face ends on it in the other: the segments chain into loops with exact shared points
    both = np.vstack([edge_of(start_slot), edge_of(end_slot)])
    unique, inverse = np.unique(both, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    segments = np.stack([inverse[: len(Fc)], inverse[len(Fc):]], axis=1)
    da, db = d[unique[:, 0]], d[unique[:, 1]]
    s = da / (da - db)
    points = V[unique[:, 0]] + s[:, None] * (V[unique[:, 1]] - V[unique[:, 0]])
    if len(segments):  # orient all so that the inside is on the left (one global sign)
        p, q = points[segments[:, 0]], points[segments[:, 1]]
        agreement = np.einsum("ij,ij->i", np.cross(q - p, normal), _face_normals(V, Fc)).sum()
        if agreement < 0:
            segments = segments[:, ::-1].copy()
    return points, segments, face_ids


def _plane_frame(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """In-plane axes (u, v) with u × v = normal; v is the projection of +z when the plane is vertical."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    up = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    v = up - (up @ normal) * normal
    v /= np.linalg.norm(v)
    u = np.cross(v, normal)
    return u, v


def _chain(segments: np.ndarray) -> list[list[int]]:
    """Closed loops of point ids from oriented segments (each point starts one segment and ends one)."""
    following = {int(s): int(e) for s, e in segments}
    loops, seen = [], set()
    for start in following:
        if start in seen:
            continue
        loop, point = [], start
        while point not in seen and point in following:
            seen.add(point)
            loop.append(point)
            point = following[point]
        if len(loop) >= 3:
            loops.append(loop)
    return loops


def section_plot(model: LiquidModel, path: Path, *, normal: Sequence[float] = tuple(DIAGONAL_NORMAL),
                 origin: Sequence[float] = (0.0, 0.0, 0.0), title: str | None = None, dpi: int = 110) -> Path:
    """The body cut by a plane (default: the vertical diagonal plane, the paper's Figure 4a–d): the wall (the
    liquid between outer and inner surface) filled, outer and inner surfaces and wetted annuli drawn, and the
    thinnest wall on the section marked."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    origin = np.asarray(origin, float)
    keep = model.labels != CLOSURE
    F, labels = model.faces[keep], model.labels[keep]
    points, segments, face_ids = section_loops(model.vertices, F, normal, origin)
    if len(segments) == 0:
        raise LiquifabError("section: the plane does not cut the body")
    u, v = _plane_frame(normal)
    xy = np.c_[(points - origin) @ u, (points - origin) @ v]
    fig, ax = plt.subplots(figsize=(7.5, 7.5), dpi=dpi)
    loops = _chain(segments)
    vertices_2d, codes = [], []
    for loop in loops:
        ring = xy[loop + [loop[0]]]
        vertices_2d.append(ring)
        codes += [MplPath.MOVETO] + [MplPath.LINETO] * (len(loop) - 1) + [MplPath.CLOSEPOLY]
    if vertices_2d:
        compound = MplPath(np.vstack(vertices_2d), codes)
        ax.add_patch(PathPatch(compound, facecolor="#f3c77a", edgecolor="none", alpha=0.9, label="liquid (wall)"))
    seg_labels = labels[face_ids]
    styles = {OUTER: ("#1f4e99", 1.6, "outer free surface"), INNER: ("#b3261e", 1.6, "inner free surface"),
              WETTED: ("black", 3.0, "wetted annulus (ring)")}
    for label, (color, width, name) in styles.items():
        chosen = segments[seg_labels == label]
        if len(chosen):
            ax.add_collection(LineCollection(xy[chosen], colors=color, linewidths=width, label=name))
    half = model.vertices.max() if len(model.vertices) else 1.0
    ax.plot([], [])
    if model.thickness is not None:
        t_face = model.face_scalar(model.thickness)[keep][face_ids]
        inner_cut = (seg_labels == INNER) & np.isfinite(t_face)
        if inner_cut.any():
            k = int(np.argmin(np.where(inner_cut, t_face, np.inf)))
            where = xy[segments[k]].mean(axis=0)
            ax.plot(*where, marker="o", color="black", markersize=5)
            ax.annotate(f"thinnest on this section: {t_face[k]:.2f} mm", where, xytext=(12, -18),
                        textcoords="offset points", fontsize=9)
    ax.set_aspect("equal")
    lim = max(np.abs(xy).max(), half) * 1.05
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("along the diagonal (mm)")
    ax.set_ylabel("z (mm)")
    ax.grid(True, alpha=0.25)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    name = "diagonal plane x = y" if np.allclose(np.abs(normal), np.abs(DIAGONAL_NORMAL)) else \
        f"plane n = ({normal[0]:.2f}, {normal[1]:.2f}, {normal[2]:.2f})"
    ax.set_title(title or f"{model.name}: section along the {name}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, metadata=PNG_META)
    plt.close(fig)
    return Path(path)


# ---------------------------------------------------------------------------------------------- plots


def convergence_plot(history: Sequence[dict], path: Path, *, title: str = "solver convergence", dpi: int = 100) -> Path:
    """Area, relative volume error and the mean-curvature residual (largest |H_i − H| as the relative force
    the solver drives to zero) against the iteration, over all refinement levels (levels shaded)."""
    if not history:
        raise LiquifabError("convergence plot: the solve has no iteration history")
    it = np.arange(1, len(history) + 1)
    level = np.array([h.get("level", 0) for h in history])
    area = np.array([h.get("area", np.nan) for h in history], float)
    volume_error = np.abs(np.array([h.get("volume_error", np.nan) for h in history], float))
    force = np.array([h.get("force", np.nan) for h in history], float)
    H = 0.5 * np.array([h.get("multiplier", np.nan) for h in history], float)
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), dpi=dpi, sharex=True)
    series = [(area, "area (mm²)", False), (np.maximum(volume_error, 1e-17), "|volume error| (relative)", True),
              (np.maximum(force, 1e-17), "H spread: max |H_i − H| (relative)", True), (H, "H (1/mm)", False)]
    for ax, (values, label, log) in zip(axes, series, strict=True):
        ax.plot(it, values, lw=1.2, marker=".", ms=3)
        if log:
            ax.set_yscale("log")
        ax.set_ylabel(label, fontsize=9)
        ax.grid(True, alpha=0.3)
        for k in np.unique(level):
            span = it[level == k]
            if k % 2:
                ax.axvspan(span[0] - 0.5, span[-1] + 0.5, color="0.92", zorder=0)
    for k in np.unique(level):
        axes[0].annotate(f"level {k}", (it[level == k][0], 1.0), xycoords=("data", "axes fraction"), fontsize=8,
                         va="top")
    axes[-1].set_xlabel("iteration (all levels)")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, metadata=PNG_META)
    plt.close(fig)
    return Path(path)


def sweep_plots(rows: Sequence[dict], path: Path, *, parameter: str, label: str, marks: dict[str, float] | None = None,
                dpi: int = 100) -> Path:
    """Thickness range (min–max band, mean) and H against the swept parameter; vertical lines at ``marks``
    (e.g. the closing and the uniform-thickness volume)."""
    ok = [r for r in rows if r.get("converged")]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 7), dpi=dpi, sharex=True)
    x = np.array([r[parameter] for r in ok], float)
    if len(ok):
        t_min = np.array([np.nan if r.get("thickness_min_mm") is None else r["thickness_min_mm"] for r in ok], float)
        t_max = np.array([np.nan if r.get("thickness_max_mm") is None else r["thickness_max_mm"] for r in ok], float)
        t_mean = np.array([np.nan if r.get("thickness_mean_mm") is None else r["thickness_mean_mm"] for r in ok], float)
        H = np.array([r["mean_curvature_per_mm"] for r in ok], float)
        if np.isfinite(t_min).any():
            ax1.fill_between(x, t_min, t_max, color="#9ecae1", alpha=0.7, label="min–max wall")
            ax1.plot(x, t_mean, "o-", color="#08519c", label="mean wall")
            ax1.plot(x, t_min, ".-", color="#6baed6", lw=0.8)
            ax1.plot(x, t_max, ".-", color="#6baed6", lw=0.8)
        ax2.plot(x, H, "o-", color="#a50f15", label="H")
        ax2.axhline(0.0, color="0.5", lw=0.8)
    failed = [r for r in rows if not r.get("converged")]
    for r in failed:
        for ax in (ax1, ax2):
            ax.axvline(r[parameter], color="0.6", ls=":", lw=1)
    if failed:
        ax1.plot([], [], color="0.6", ls=":", label="no solution")
    for name, value in (marks or {}).items():
        if value is None or not math.isfinite(value):
            continue
        style = {"closing": ("#d62728", "--"), "uniform": ("#2ca02c", "-.")}.get(name.split()[0], ("0.3", "--"))
        for ax in (ax1, ax2):
            ax.axvline(value, color=style[0], ls=style[1], lw=1.3)
        ax1.plot([], [], color=style[0], ls=style[1], label=f"{name} {value:.4g}")
    ax1.set_ylabel("wall thickness (mm)")
    ax2.set_ylabel("mean curvature H (1/mm)")
    ax2.set_xlabel(label)
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(f"sweep over {label}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, metadata=PNG_META)
    plt.close(fig)
    return Path(path)


def fixator_picture(parts: Sequence[tuple[str, np.ndarray, np.ndarray, tuple[float, float, float]]], liquid: LiquidModel,
                    path: Path, *, hide_side: Sequence[float] = (1.0, 1.0, 1.0), dpi: int = 110,
                    title: str = "fixator with the liquid body") -> Path:
    """Fixator parts ``(name, vertices, faces, rgb)`` and the liquid body in one depth-sorted picture; parts whose
    centre lies towards ``hide_side`` (the viewer) are left out so the liquid inside is visible."""
    Vs, Fs, colors, offset = [], [], [], 0
    direction = np.asarray(hide_side, float) / np.linalg.norm(hide_side)
    for _name, V, F, rgb in parts:
        if len(F) == 0:
            continue
        if V.mean(axis=0) @ direction > 0.25 * _extent(V):
            continue  # a panel between the viewer and the liquid
        Vs.append(V)
        Fs.append(F + offset)
        colors.append(np.tile(np.asarray(rgb, float)[:3], (len(F), 1)))
        offset += len(V)
    F_liquid = liquid.liquid_faces
    Vs.append(liquid.vertices)
    Fs.append(F_liquid + offset)
    liquid_rgb = np.where((liquid.labels[liquid.labels != CLOSURE] == WETTED)[:, None], WETTED_RGB, [0.95, 0.65, 0.2])
    colors.append(liquid_rgb)
    V = np.vstack(Vs)
    F = np.vstack(Fs)
    fig = plt.figure(figsize=(7.5, 7.5), dpi=dpi)
    ax = fig.add_subplot(projection="3d")
    surface_axes(ax, V, F, np.vstack(colors), extent=_extent(V) * 0.9, title=title)
    fig.tight_layout()
    fig.savefig(path, metadata=PNG_META)
    plt.close(fig)
    return Path(path)


def deviation_map(V: np.ndarray, F: np.ndarray, deviation: np.ndarray, path: Path, *, limit: float | None = None,
                  circles: Sequence[tuple[np.ndarray, float]] = (), title: str = "deviation scan − model",
                  dpi: int = 110) -> Path:
    """A surface coloured by signed per-vertex deviation (mm, diverging colours, symmetric range), with the
    deviation at each pinning circle written next to it and the largest deviation marked (the paper's Figure 6c)."""
    deviation = np.asarray(deviation, float)
    face_value = np.nanmean(deviation[F], axis=1) if len(F) else np.zeros(0)
    limit = limit or float(np.nanmax(np.abs(deviation))) or 1.0
    norm = mcolors.Normalize(vmin=-limit, vmax=limit)
    colormap = plt.get_cmap("coolwarm")
    rgb = colormap(norm(np.nan_to_num(face_value)))[:, :3]
    extent = _extent(V)
    fig = plt.figure(figsize=(12, 6), dpi=dpi)
    worst = int(np.nanargmax(np.abs(deviation)))
    for k, (elev, azim) in enumerate(((24.0, 35.0), (-24.0, 215.0))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        surface_axes(ax, V, F, rgb, extent=extent, elev=elev, azim=azim, title="front" if k == 0 else "back")
        view = np.array([math.cos(math.radians(elev)) * math.cos(math.radians(azim)),
                         math.cos(math.radians(elev)) * math.sin(math.radians(azim)), math.sin(math.radians(elev))])
        for centre, value in circles:
            if np.asarray(centre) @ view > 0:
                ax.text(*centre, f"{value:+.2f}", fontsize=8, ha="center", color="black", zorder=10,
                        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "alpha": 0.8, "lw": 0})
        if V[worst] @ view > 0:
            ax.scatter(*V[worst], color="black", s=12, depthshade=False)
            ax.text(*V[worst], f" max {deviation[worst]:+.2f}", fontsize=8, color="black")
    mappable = plt.cm.ScalarMappable(norm=norm, cmap=colormap)
    bar = fig.colorbar(mappable, ax=fig.axes, shrink=0.7, pad=0.02, fraction=0.03)
    bar.set_label("deviation (mm, + outside the model)")
    fig.suptitle(title, fontsize=12)
    fig.savefig(path, metadata=PNG_META)
    plt.close(fig)
    return Path(path)

"""``build-order.png``: the build order of an assembly, readable layer by layer.

One panel per lattice layer ``k`` (bottom first): a top view of the cells ``(i, j)``, each brick coloured by its
step (viridis, one colour bar for all panels: early dark, late bright) with its step number written in the cell,
integer lattice ticks. Up to :data:`MAX_LAYERS` layers are drawn (more: the lowest ones and a note), plus a small
3D overview. The PNG is byte-identical for identical input (Agg, fixed size and dpi, no software tag) and written
atomically.

```python
from assembly.picture import write_build_order_png

write_build_order_png("out/build-order.png", [(1, "b_0_0_0", (0, 0, 0)), (2, "b_0_0_1", (0, 0, 1))], 80.0)
```
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from assembly.files import write_bytes_atomic

MAX_LAYERS = 12
"""Layers drawn at most (a 4 × 3 grid of panels stays readable on one page); higher layers are left out with a note."""

COLUMNS = 4
"""Panels per row, up to :data:`MAX_ROWS` rows; beyond (12 layers and the overview) the rows get longer."""

MAX_ROWS = 3
"""Rows of panels at most."""

MARGIN_LEFT_IN, MARGIN_RIGHT_IN, MARGIN_TOP_IN, MARGIN_BOTTOM_IN = 0.8, 1.3, 1.0, 0.6
"""Figure margins (inches): tick labels left, the colour bar right, the title and the panel titles (two lines each)
on top (0.25 in more for the note on left-out layers), axis labels below."""

GAP_X_IN, GAP_Y_IN = 0.75, 1.15
"""Space between panels (inches): the next panel's j labels; the axis label below and the next title (two lines)."""

MIN_PANEL_ASPECT, MAX_PANEL_ASPECT = 0.35, 1.4
"""Height over width of a panel box, clipped: a long line of bricks still gets a readable strip, a deep one does
not make the picture taller than a page."""

GRID_LINES_MAX_CELLS = 60
"""Cell outlines are drawn up to this many cells along a side (beyond they would grey the picture)."""

FIGURE_WIDTH_IN = 14.0
"""Width of the picture (inches); with :data:`DPI` 2100 px, a screen or an A3 page. The height follows from the
number of panel rows."""

DPI = 150
"""Resolution: a 5 pt number is 10 px high, still legible."""

MIN_NUMBER_PT = 5.0
"""Smallest font for step numbers; cells too small for it get no numbers (the panel title says so)."""

MAX_NUMBER_PT = 14.0
"""Largest font for step numbers (a layer of a few big cells)."""

DIGIT_WIDTH_EM = 0.64
"""Width of a digit in DejaVu Sans, in font sizes: how wide a step number is."""

CELL_FILL = 0.8
"""Share of a cell's width (and height) a step number may take."""

OVERVIEW_MAX_BRICKS = 4000
"""Largest assembly that also gets the 3D overview panel (matplotlib's voxels get slow beyond)."""

OVERVIEW_ZOOM = 0.8
"""Scale of the 3D overview's box in its panel (1 is matplotlib's default, which clips a tall tower's top)."""

EMPTY_CELL = (0.93, 0.93, 0.93)
"""Colour of lattice cells without a brick in a layer."""


def _ticks(lo: int, hi: int) -> list[int]:
    """Integer lattice ticks from ``lo`` to ``hi``: every cell when there are few, else round steps."""
    span = hi - lo + 1
    step = next(s for s in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 10 ** 9) if span / s <= 12)
    first = math.ceil(lo / step) * step
    return list(range(first, hi + 1, step))


def _number_font(cell_pt: float, digits: int) -> float | None:
    """Font size (pt) for a ``digits``-digit number in a cell ``cell_pt`` wide and high, or None if it does not fit."""
    size = min(MAX_NUMBER_PT, CELL_FILL * cell_pt / (DIGIT_WIDTH_EM * digits), CELL_FILL * cell_pt)
    return size if size >= MIN_NUMBER_PT else None


def _exposed_faces(cells: np.ndarray, colours: Sequence) -> tuple[np.ndarray, list]:
    """The unit squares on the outside of a set of lattice cubes (cube ``c`` spans ``c … c + 1``), each with the
    colour of its cube: one collection for the 3D overview instead of one per cube."""
    occupied = {tuple(c) for c in cells.tolist()}
    quads, quad_colours = [], []
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    for c, colour in zip(cells.tolist(), colours, strict=True):
        for axis in range(3):
            for sign in (0, 1):
                neighbour = list(c)
                neighbour[axis] += 1 if sign else -1
                if tuple(neighbour) in occupied:
                    continue
                quad = np.zeros((4, 3))
                quad[:, axis] = c[axis] + sign
                quad[:, (axis + 1) % 3] = c[(axis + 1) % 3] + corners[:, 0]
                quad[:, (axis + 2) % 3] = c[(axis + 2) % 3] + corners[:, 1]
                quads.append(quad)
                quad_colours.append(colour)
    return np.array(quads), quad_colours


def _layer_panel(axes, k: int, positions: np.ndarray, index: np.ndarray, lo: np.ndarray, hi: np.ndarray, cmap, norm,
                 size_mm: float, cell_pt: float, small_titles: bool) -> None:
    """Top view of layer ``k``: cells coloured by step, the step number in each (if it fits), integer ticks."""
    ni, nj = (hi - lo + 1)[:2].tolist()
    colours = cmap.with_extremes(bad=EMPTY_CELL)
    extent = (lo[0] - 0.5, hi[0] + 0.5, lo[1] - 0.5, hi[1] + 0.5)
    in_layer = positions[:, 2] == k
    cells = np.full((nj, ni), np.nan)
    cells[positions[in_layer, 1] - lo[1], positions[in_layer, 0] - lo[0]] = index[in_layer]
    axes.imshow(np.ma.masked_invalid(cells), cmap=colours, norm=norm, origin="lower", interpolation="nearest",
                extent=extent)
    axes.set_xticks(_ticks(int(lo[0]), int(hi[0])))
    axes.set_yticks(_ticks(int(lo[1]), int(hi[1])))
    if max(ni, nj) <= GRID_LINES_MAX_CELLS:
        axes.vlines(np.arange(lo[0] + 0.5, hi[0]), extent[2], extent[3], colors="white", linewidth=0.8)
        axes.hlines(np.arange(lo[1] + 0.5, hi[1]), extent[0], extent[1], colors="white", linewidth=0.8)
        axes.set_xlim(extent[0], extent[1])
        axes.set_ylim(extent[2], extent[3])
    axes.set_xlabel(f"i  (x = i × {size_mm:g} mm)", fontsize=9)
    axes.set_ylabel(f"j  (y = j × {size_mm:g} mm)", fontsize=9)
    axes.tick_params(labelsize=8)
    count, first, last = int(in_layer.sum()), int(index[in_layer].min()), int(index[in_layer].max())
    number_pt = _number_font(cell_pt, len(str(last)))
    what = f"1 brick, step {first}" if count == 1 else f"{count} bricks, steps {first}–{last}"
    note = "" if number_pt is not None else "\n(cells too small for step numbers)"
    axes.set_title(f"layer k = {k}: {what}{note}", fontsize=9 if small_titles else 10)
    if number_pt is not None:
        for (i, j), s in zip(positions[in_layer, :2].tolist(), index[in_layer].tolist(), strict=True):
            r, g, b, _ = cmap(norm(s))
            light = 0.2126 * r + 0.7152 * g + 0.0722 * b > 0.45
            axes.text(i, j, str(s), ha="center", va="center", fontsize=number_pt, color="black" if light else "white")


def _overview_panel(axes3d, positions: np.ndarray, index: np.ndarray, lo: np.ndarray, hi: np.ndarray, cmap, norm) -> None:
    """The whole habitat in 3D, only the exposed cube faces drawn, coloured by step."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    dims = (hi - lo + 1).tolist()
    quads, quad_colours = _exposed_faces(positions - lo, [cmap(norm(x)) for x in index.tolist()])
    axes3d.add_collection3d(Poly3DCollection(quads, facecolors=quad_colours, edgecolors=(0, 0, 0, 0.25), linewidths=0.3))
    axes3d.set(xlim=(0, dims[0]), ylim=(0, dims[1]), zlim=(0, dims[2]))
    axes3d.set_box_aspect(dims, zoom=OVERVIEW_ZOOM)
    axes3d.set_title("overview", fontsize=10)
    for axis, d, a, b in zip(("x", "y", "z"), dims, lo.tolist(), hi.tolist(), strict=True):
        centres = [0.5] if d == 1 else [0.5, d - 0.5]
        getattr(axes3d, f"set_{axis}ticks")(centres, [str(a)] if d == 1 else [str(a), str(b)])
        getattr(axes3d, f"set_{axis}label")({"x": "i", "y": "j", "z": "k"}[axis], fontsize=8, labelpad=-8)
        axes3d.tick_params(axis=axis, labelsize=7, pad=0)


def write_build_order_png(path, steps: Sequence[tuple[int, str, tuple[int, int, int]]], size_mm: float) -> Path:
    """Draw ``steps`` (``(step index, brick name, lattice position (i, j, k))``, bricks of ``size_mm``) into the PNG
    at ``path``; return the path.

    ```python
    write_build_order_png(Path("out/build-order.png"), [(s.index, s.brick, s.position) for s in plan.steps], plan.size)
    ```
    """
    import matplotlib
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    path = Path(path)
    steps = [(int(index), str(brick), tuple(int(c) for c in position)) for index, brick, position in steps]
    if not steps:
        raise ValueError("build-order.png: no steps to draw")
    positions = np.array([p for _, _, p in steps], dtype=np.int64)
    index = np.array([s for s, _, _ in steps], dtype=np.int64)
    lo, hi = positions.min(axis=0), positions.max(axis=0)
    ni, nj = (hi - lo + 1)[:2].tolist()
    layers = sorted(set(positions[:, 2].tolist()))
    shown = layers[:MAX_LAYERS]
    overview = len(steps) <= OVERVIEW_MAX_BRICKS
    panels = len(shown) + int(overview)
    rows = min(math.ceil(panels / COLUMNS), MAX_ROWS)
    columns = math.ceil(panels / rows)
    panel_w = (FIGURE_WIDTH_IN - MARGIN_LEFT_IN - MARGIN_RIGHT_IN - GAP_X_IN * (columns - 1)) / columns
    panel_h = panel_w * min(max(nj / ni, MIN_PANEL_ASPECT), MAX_PANEL_ASPECT)
    top_in = MARGIN_TOP_IN + (0.25 if len(layers) > len(shown) else 0.0)
    width, height = FIGURE_WIDTH_IN, top_in + rows * panel_h + (rows - 1) * GAP_Y_IN + MARGIN_BOTTOM_IN
    figure = Figure(figsize=(width, height), dpi=DPI)

    def box(slot: int) -> list[float]:
        x = MARGIN_LEFT_IN + (slot % columns) * (panel_w + GAP_X_IN)
        y = height - top_in - (slot // columns + 1) * panel_h - (slot // columns) * GAP_Y_IN
        return [x / width, y / height, panel_w / width, panel_h / height]

    cmap = matplotlib.colormaps["viridis"]
    norm = Normalize(float(index.min()), float(max(index.max(), index.min() + 1)))
    n = len(steps)
    title = f"Build order: {n} brick{'s' if n != 1 else ''} of {size_mm:g} mm — colour and number = step (1 = first)"
    if len(layers) > len(shown):
        title += f"\nonly the lowest {len(shown)} of {len(layers)} layers are drawn (k = {shown[0]}…{shown[-1]})"
    figure.suptitle(title, fontsize=13, y=1 - 0.15 / height, va="top")
    # step numbers sized to the cells: the panel box, shrunk to the lattice's aspect (equal scales)
    cell_pt = min(panel_w / ni, panel_h / nj) * 72.0
    for slot, k in enumerate(shown):
        _layer_panel(figure.add_axes(box(slot)), k, positions, index, lo, hi, cmap, norm, size_mm, cell_pt,
                     small_titles=columns > COLUMNS)
    top, bottom = box(0), box(len(shown) - 1)
    bar = figure.add_axes([1 - (MARGIN_RIGHT_IN - 0.25) / width, bottom[1], 0.18 / width, top[1] + top[3] - bottom[1]])
    colourbar = figure.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=bar, label="step")
    colourbar.locator = MaxNLocator(integer=True)
    colourbar.update_ticks()
    if overview:
        _overview_panel(figure.add_axes(box(len(shown)), projection="3d"), positions, index, lo, hi, cmap, norm)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    return write_bytes_atomic(path, buffer.getvalue())

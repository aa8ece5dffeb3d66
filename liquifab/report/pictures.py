"""The pictures of one solved brick for the report: thickness map, diagonal section, convergence plot, .glb."""

from __future__ import annotations

from pathlib import Path

from liquifab.report.model import LiquidModel

__all__ = ["FIXATOR_COLORS", "brick_pictures"]

FIXATOR_COLORS = {"ring": (0.25, 0.45, 0.85), "panel": (0.80, 0.80, 0.84), "plug": (0.20, 0.65, 0.35),
                  "fitting": (0.55, 0.35, 0.75)}


def brick_pictures(model: LiquidModel, directory: Path) -> list[tuple[str, Path]]:
    """Write ``thickness.png`` (shell model), ``section.png``, ``convergence.png`` (when the iteration history is
    known) and ``liquid.glb`` into ``directory``; return ``(caption, path)`` for each, pictures first."""
    from liquifab.report import glb, render

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written: list[tuple[str, Path]] = []
    if model.thickness is not None and model.has_inner:
        written.append((f"{model.name}: wall thickness (Figure 4e–h)",
                        render.thickness_map(model, directory / "thickness.png")))
    written.append((f"{model.name}: section along the diagonal plane (Figure 4a–d)",
                    render.section_plot(model, directory / "section.png")))
    if model.history:
        written.append((f"{model.name}: solver convergence (area, volume error, H spread, H per iteration)",
                        render.convergence_plot(model.history, directory / "convergence.png",
                                                title=f"{model.name}: solver convergence")))
    written.append((f"{model.name}: liquid body (glTF)", glb.write_glb(model, directory / "liquid.glb")))
    return written

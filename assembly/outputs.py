"""Plan outputs: plan.json, plan.md, assembly.step (one named solid per brick), build-order.png.

``plan.json`` is the one machine-readable source of every per-step fact; the fixator and rig outputs of a build
repeat those facts and a checker can hold them against each other. Identical input gives identical bytes.

    >>> write_outputs("out/", plan, placements, volumes={"A": 6e4}, bodies={"A": ("solutions/A/solution.ply", T)})
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from assembly.compat import fmt_pos
from assembly.files import write_text_atomic
from assembly.planner import Plan, Step
from bricks.units import mm3_to_ml


def step_folder(step: Step, steps: int) -> str:
    """The folder of a step's placed fixator, relative to the output folder: ``steps/<NN>-<brick>``."""
    width = max(2, len(str(steps)))
    return f"steps/{step.index:0{width}d}-{step.brick}"


def world_transform(position: Sequence[int], size: float, rotation: np.ndarray | None = None) -> list[list[float]]:
    """4×4 matrix (mm): ``rotation`` (file frame → brick axes, default identity), then the brick centre at
    ``position × size``."""
    matrix = np.eye(4)
    if rotation is not None:
        matrix[:3, :3] = rotation
    matrix[:3, 3] = np.asarray(position, float) * size
    return [[float(x) + 0.0 for x in row] for row in matrix]


def rings_data(spec) -> list[dict]:
    """Every ring of a brick with its label, face, (u, v) centre and radii, in the brick frame."""
    rows = []
    for ring, geometry in zip(spec.rings, spec.ring_geometries(), strict=True):
        row = {"label": geometry.label, "face": geometry.face.value, "center": [float(c) for c in ring.center]}
        for key in ("r_in", "r_out", "r"):
            value = getattr(ring, key)
            if value is not None:
                row[key] = float(value)
        rows.append(row)
    return rows


def plan_data(plan: Plan, placements: Sequence, volumes: Mapping[str, float | None] | None = None,
              bodies: Mapping[str, tuple[str, list]] | None = None) -> dict:
    """The plan as JSON data: every step with its rings, held faces, faces against cured bricks, port rings, the
    folder of its fixator, its liquid body (file and placement) and its polymer volume (mm³)."""
    by_name = {p.name: p for p in placements}
    data = plan.to_dict()
    cumulative, known = 0.0, True
    for step, row in zip(plan.steps, data["steps"], strict=True):
        row["rings"] = rings_data(by_name[step.brick].spec)
        row["fixator"] = step_folder(step, len(plan.steps))
        body = (bodies or {}).get(step.brick)
        row["body"] = {"file": body[0], "world_transform": body[1]} if body else None
        volume = (volumes or {}).get(step.brick)
        row["polymer_volume_mm3"] = None if volume is None else round(float(volume), 6)
        if volume is None:
            known = False
        else:
            cumulative += float(volume)
        row["cumulative_volume_mm3"] = round(cumulative, 6) if known else None
    data["total_polymer_volume_mm3"] = round(cumulative, 6) if known else None
    return data


def _ml(value: float | None) -> str:
    return "–" if value is None else f"{mm3_to_ml(value):.3f}"


def render_markdown(data: dict) -> str:
    """plan.md: the plan for people — why this order, every step with its faces and ports, the variants."""
    lines = [f"# Assembly plan: {data['bricks']} bricks of {data['size_mm']:g} mm", ""]
    lines += [f"- polymer in total: {_ml(data['total_polymer_volume_mm3'])} ml",
              f"- fixator variants: {data['fixator_variants']} (one fixator each, reused by its steps; see fixators/)",
              f"- distinct brick configurations (one solve each): {len(data['canonical_keys'])}",
              "- each step's placed fixator, its collision and removal checks: `steps/<NN>-<brick>/placement.json`",
              "", "## Why this order", ""]
    lines += [f"{i}. {rule}" for i, rule in enumerate(data["rules"], 1)]
    if data["notes"]:
        lines += ["", "## Notes", ""] + [f"- {n}" for n in data["notes"]]
    lines += ["", "## Steps", "",
              "| step | brick | position | against cured | held faces (fixator) | inlet | inflation | illumination "
              "| variant | polymer (ml) | cumulative (ml) |",
              "|---:|---|---|---|---|---|---|---|---:|---:|---:|"]
    for s in data["steps"]:
        cured = ", ".join(f"{c['face']} ({c['brick']})" for c in s["cured_neighbours"])
        bare = [f for f in s["against_cured"] if f not in {c["face"] for c in s["cured_neighbours"]}]
        cured = ", ".join(x for x in (cured, " ".join(f"{f} (bare)" for f in bare)) if x) or "–"
        ports = s["ports"]
        lines.append(f"| {s['step']} | {s['brick']} | {fmt_pos(tuple(s['position']))} | {cured} | "
                     f"{' '.join(s['held_faces']) or '–'} | {ports['inlet']} | {ports['inflation']} | "
                     f"{ports['illumination']} | v{s['fixator_variant']} | {_ml(s['polymer_volume_mm3'])} | "
                     f"{_ml(s['cumulative_volume_mm3'])} |")
    lines += ["", "## Fixator variants", "",
              "| variant | canonical brick | held faces | against cured | inlet | inflation | illumination | steps |",
              "|---|---|---|---|---|---|---|---|"]
    for v in data["variants"]:
        steps = v["steps"]
        shown = ", ".join(str(x) for x in steps[:12]) + (f" … ({len(steps)} steps)" if len(steps) > 12 else "")
        ports = v["ports"]
        lines.append(f"| {v['name']} | {v['canonical_key']} | {' '.join(v['held_faces'])} | "
                     f"{' '.join(v['against_cured']) or '–'} | {ports.get('inlet', '')} | {ports.get('inflation', '')} | "
                     f"{ports.get('illumination', '')} | {shown} |")
    lines += ["", "Faces and rings of a variant are in its own frame (the canonical brick's); `to_variant` in plan.json "
              "turns a step's brick frame into it."]
    return "\n".join(lines) + "\n"


def write_outputs(directory, plan: Plan, placements: Sequence, *, volumes: Mapping[str, float | None] | None = None,
                  bodies: Mapping[str, tuple[str, list]] | None = None,
                  meshes: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None, picture: bool = True) -> list[Path]:
    """Write plan.json, plan.md, build-order.png and — given ``meshes`` (``{brick: (V, F)}`` of each liquid body in
    the habitat frame) — assembly.step into ``directory``; return the paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    data = plan_data(plan, placements, volumes, bodies)
    written = [write_text_atomic(directory / "plan.json", json.dumps(data, indent=1, sort_keys=True, ensure_ascii=False) + "\n"),
               write_text_atomic(directory / "plan.md", render_markdown(data))]
    if meshes:
        from assembly.step_export import write_assembly_step

        ordered = [(s.brick, *meshes[s.brick]) for s in plan.steps if s.brick in meshes]
        written.append(write_assembly_step(directory / "assembly.step", ordered))
    if picture:
        from assembly.picture import write_build_order_png

        written.append(write_build_order_png(directory / "build-order.png",
                                             [(s.index, s.brick, s.position) for s in plan.steps], plan.size))
    return written

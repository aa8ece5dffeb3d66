"""``habitat.md``: what a habitat costs to make, from the typed results of the stages (issue 17 item 4).

Bricks per type, polymer and inflation volumes, fixator variants and how many of each part to print (with the
slicer's print estimates where the fixator BOM has them), rig hours per step and in total, and the bond area of
every shared face (the cured annuli two bricks share).

    >>> text = habitat_markdown(context)     # the report stage writes it for an assembly
"""

from __future__ import annotations

import math
from collections import Counter

from liquifab.stages import Context


def bond_areas(context: Context) -> list[tuple[str, str, str, float]]:
    """Every shared face with rings: (brick, its face, the neighbour, annulus area mm²)."""
    habitat = context.habitat
    assert habitat is not None
    at = {p.position: p for p in habitat.placements}
    rows = []
    for placement in habitat.placements:
        for face in ("+x", "+y", "+z"):
            axis = "xyz".index(face[1])
            q = list(placement.position)
            q[axis] += 1
            other = at.get(tuple(q))
            rings = [r for r in placement.spec.rings if r.face.value == face and r.r_in is not None]
            if other is None or not rings:
                continue
            area = sum(math.pi * (r.r_out ** 2 - r.r_in ** 2) for r in rings)
            rows.append((placement.name, face, other.name, area))
    return rows


def habitat_markdown(context: Context) -> str:
    """The make-it summary of an assembly as Markdown (see the module docstring)."""
    habitat = context.habitat
    assert habitat is not None
    plan = habitat.plan
    cache = context.solution_cache
    lines = [f"# What this habitat takes to make: {len(plan.steps)} bricks of {plan.size:g} mm", ""]
    types = Counter(s.canonical_key for s in plan.steps)
    polymer = inflation = 0.0
    known = True
    for placement in habitat.placements:
        solution = cache.get(placement.spec) if cache is not None else None
        if solution is None or solution.inflation_volume is None:
            known = False
            continue
        polymer += float(solution.volume)
        inflation += float(solution.inflation_volume)
    lines += ["## Bricks", "", "| brick type (canonical key) | bricks |", "|---|---:|"]
    lines += [f"| {key} | {count} |" for key, count in types.items()]
    lines += ["", f"- polymer: {polymer / 1000:.1f} ml" + ("" if known else " (solved bricks only)"),
              f"- inflation medium: {inflation / 1000:.1f} ml (what the inflation device supplies, all steps)", ""]
    lines += _print_table(context)
    lines += _rig_table(context)
    bonds = bond_areas(context)
    lines += ["## Bonds (shared cured annuli)", "", f"{len(bonds)} shared faces, {sum(b[3] for b in bonds):.0f} mm² in all.",
              "", "| brick | face | neighbour | bond area (mm²) |", "|---|---|---|---:|"]
    lines += [f"| {a} | {face} | {b} | {area:.0f} |" for a, face, b, area in bonds]
    return "\n".join(lines) + "\n"


def _print_table(context: Context) -> list[str]:
    plan = context.habitat.plan
    lines = ["## Fixators to print", "",
             f"{len(plan.variants)} variants; print each once and reuse it for its steps (`fixators/habitat-bom.csv`).", "",
             "| variant | steps | printed parts | print time (h) | filament (g) |", "|---|---:|---:|---:|---:|"]
    total_parts = 0
    for variant in plan.variants:
        fixator = context.fixators.get(variant.name)
        if fixator is None:
            lines.append(f"| {variant.name} | {len(variant.steps)} | not built | – | – |")
            continue
        parts = fixator.printed_parts
        total_parts += len(parts)
        hours = _bom_sum(fixator, ("print_time_h", "print_hours"))
        grams = _bom_sum(fixator, ("filament_g", "filament_grams"))
        lines.append(f"| {variant.name} | {len(variant.steps)} | {len(parts)} | {_opt(hours, 1)} | {_opt(grams, 0)} |")
    lines += ["", f"{total_parts} printed parts in all.", ""]
    return lines


def _bom_sum(fixator, names: tuple[str, ...]) -> float | None:
    values = [getattr(row, name) for row in fixator.bom for name in names if getattr(row, name, None) is not None]
    return float(sum(values)) if values else None


def _opt(value: float | None, digits: int) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _rig_table(context: Context) -> list[str]:
    program = context.program
    if program is None:
        return ["## Rig time", "", "The rig stage did not run: no process times.", ""]
    lines = ["## Rig time", "", "| step | brick | process time (h) |", "|---:|---|---:|"]
    for step, planned in zip(context.habitat.plan.steps, program.steps, strict=True):
        lines.append(f"| {step.index} | {step.brick} | {planned.duration_s / 3600:.2f} |")
    total = sum(s.duration_s for s in program.steps)
    lines += ["", f"In all {total / 3600:.1f} h of rig time (inject, inflate, relax, cure; operator steps not counted).", ""]
    return lines

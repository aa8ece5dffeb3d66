"""``instructions.md``: numbered assembly, filling, curing and demolding steps generated from one fixator's parts,
layout and bill of materials (which screws where, insert order, O-rings, plugs, the demolding order and directions,
the release clearance and the breakable inlet sprue)::

    >>> text = assembly_instructions(fixator)
    >>> text.splitlines()[0]                     # doctest: +SKIP
    '# Fixator v1: assembly, filling, curing and demolding'
"""

from __future__ import annotations

from bricks import Face

INSERT_TEMPERATURE_C = {"PETG": 235, "PLA": 200, "ABS": 240, "ASA": 240, "tough resin": 0}
"""Soldering-iron temperature for pressing heat-set inserts, °C, by material (insert makers' guidance, e.g. Ruthex
and CNC Kitchen: the printing temperature of the filament, minus about 10 °C); 0: press cold (resin prints are
drilled to size and the insert glued)."""
INSERT_TORQUE_NM = {"M2": 0.2, "M2.5": 0.35, "M3": 0.5, "M4": 1.0}
"""Tightening torque of a screw in a brass heat-set insert, N·m: about half the steel-in-steel torque of class 8.8,
so the insert does not turn in the plastic (insert makers' data sheets)."""


def release_clearance(lay) -> float:
    """The gap between the cured brick and every panel once the rings are off, mm: the panels' inner faces lie at
    the flange height ``c`` outside the cube faces, and the brick lies inside the cube (its free surface keeps the
    clearance margin from all hardware; only the wetted annuli reach the face planes).

        >>> release_clearance(fixator.layout)     # doctest: +SKIP
        3.5
    """
    return lay.c


def _open_face(fixator) -> Face:
    """The face the brick leaves through: the held face whose panel has the fewest joint screws (+z first on a tie),
    so the fewest screws come out."""
    lay = fixator.layout
    joints = {f: sum(1 for hi, lo, _ in lay.joints if f in (hi, lo)) for f in lay.panel_faces}
    order = [Face.PZ, Face.PY, Face.PX, Face.NZ, Face.NY, Face.NX]
    return min(lay.panel_faces, key=lambda f: (joints[f], order.index(f)))


def _bom_item(fixator, kind: str, contains: str = "") -> str:
    rows = [r for r in fixator.bom if r.kind == kind and contains in r.part]
    return rows[0].part if rows else ""


def _inserts(fixator) -> list[str]:
    lay = fixator.layout
    fast = lay.fastener
    material = lay.printer.material
    heat = INSERT_TEMPERATURE_C.get(material, 0)
    how = (f"with a soldering iron at about {heat} °C, straight and flush" if heat else
           "cold, with a drop of cyanoacrylate (resin prints do not soften)")
    lines = [f"Press the {_bom_item(fixator, 'fastener', 'insert')} inserts into their holes (Ø{fast['insert_hole_mm']:g} mm) "
             f"{how}; let each cool before the next. Per panel:"]
    for face in lay.panel_faces:
        rings = sum(len(r.screw_angles) for r in lay.rings if r.geo.face == face)
        joints = sum(1 for _, lo, _ in lay.joints if lo == face)
        pieces = [p for p in fixator.printed_parts if p.role.startswith("panel") and p.face == face]
        names = ", ".join(f"`{p.name}` ({p.part_number})" for p in pieces)
        whole = "" if len(pieces) == 1 else f" (one panel printed in {len(pieces)} pieces)"
        split = lay.splits.get(face)
        cuts = f", {len(split.joints)} in the butt faces of the cuts" if split is not None else ""
        lines.append(f"   - {names}{whole}: {rings} in the outer face for the ring tabs, {joints} in the end "
                     f"faces for the panel joints{cuts}.")
    return lines


def _split_steps(fixator, screws: dict) -> list[str]:
    """One step per panel printed in pieces: the pocket screws across its cuts, before the box is joined."""
    from fixators.build import panel_name

    lay = fixator.layout
    steps = []
    for face, split in lay.splits.items():
        use = screws["split joint"]
        pairs: dict[tuple[int, int], int] = {}
        for joint in split.joints:
            pairs[joint.pieces] = pairs.get(joint.pieces, 0) + 1
        listing = "; ".join(f"`{panel_name(face, pocket)}` into `{panel_name(face, insert)}` ({n})"
                            for (insert, pocket), n in sorted(pairs.items()))
        steps.append(f"Join the {len(split.pieces)} pieces of the {face.value} panel (`panel_{_tag(face)}`) flat on "
                     f"the table, outer faces up and butt faces together: {lay.config.fastener}×{use['length_mm']} "
                     f"screws from the head pockets through the end walls into the inserts of the next piece: "
                     f"{listing}.")
    return steps


def _tag(face: Face) -> str:
    return ("p" if face.value[0] == "+" else "m") + face.value[1]


def _ring_tag(label: str) -> str:
    face, k = label.split("#")
    return f"{_tag(Face(face))}{k}"


def _frame_steps(fixator, screws: dict) -> list[str]:
    lay = fixator.layout
    size = lay.config.fastener
    torque = INSERT_TORQUE_NM.get(size, 0.5)
    steps = _split_steps(fixator, screws)
    if lay.joints:
        use = screws["joint"]
        pairs: dict[tuple[Face, Face], int] = {}
        for hi, lo, _ in lay.joints:
            pairs[(hi, lo)] = pairs.get((hi, lo), 0) + 1
        listing = "; ".join(f"`panel_{_tag(hi)}` onto `panel_{_tag(lo)}` ({n})" for (hi, lo), n in pairs.items())
        steps.append(f"Join the panels into the box, x panels first, then y, then z (a z panel overlaps the y and x "
                     f"panels, a y panel the x panels): {size}×{use['length_mm']} screws through the clearance holes of "
                     f"the overlapping panel into the inserts of the other, {torque:g} N·m: {listing}.")
    for r in lay.rings:
        name = f"ring_{_ring_tag(r.label)}"
        use = next((u for key, u in screws.items() if key.startswith("ring tab") and r.label in u["rings"]),
                   {"length_mm": "?"})  # a ring whose only screw is the latch's has no plain tab screw
        extra = " It carries the inlet channel and fitting." if r.inlet else ""
        count = len(r.screw_angles) - (r.latch_angle is not None)
        latch = (f" Leave the tab at {r.latch_angle:g}° free: the plug's latch screw goes there."
                 if r.latch_angle is not None else "")
        steps.append(f"Seat `{name}` ({fixator.part(name).part_number}) in the hole of `panel_{_tag(r.geo.face)}`: the "
                     f"spigot slides in, the tab underside rests on the panel (the axial datum). {count} "
                     f"{size}×{use['length_mm']} screws, tightened crosswise to {torque:g} N·m.{latch}{extra}")
    return steps


def _plug_steps(fixator, screws: dict) -> list[str]:
    lay = fixator.layout
    steps = []
    for part in fixator.printed_parts:
        if not part.role.startswith("plug"):
            continue
        g = lay.ring(part.ring).gland
        port = " Its port is the inflation port." if "inflation" in part.role else ""
        ring = lay.ring(part.ring)
        latch = ""
        if ring.latch_angle is not None:
            length = next(use["length_mm"] for key, use in screws.items()
                          if key.startswith("plug latch") and ring.label in use["rings"])
            latch = (f" Turn it so its ear lies on the ring's tab at {ring.latch_angle:g}° and latch it with the "
                     f"{lay.config.fastener}×{length} screw through ear and tab.")
        steps.append(f"Roll the O-ring {g.dash} ({g.id_mm:g} × {g.cord_mm:g} mm, lightly greased with silicone grease) "
                     f"into the groove of `{part.name}` ({part.part_number}) and push the plug into the seal bore of "
                     f"`ring_{_ring_tag(part.ring)}` over the lead-in chamfer until the cap rests on the ring top.{port}"
                     f"{latch}")
    return steps


def _fill_cure_steps(fixator) -> list[str]:
    lay = fixator.layout
    fitting = "male Luer lock syringe or connector" if lay.config.fitting == "luer-lock" else \
        f"silicone hose (ID {lay.config.hose_inner_diameter_mm:g} mm) pushed over the barbs"
    infl, illum = lay.ports["inflation"], lay.ports["illumination"]
    volume = fixator.settings.get("liquid_volume_mm3") or 0.0
    return [
        f"Place the fixator in the tank and connect the ports ({fitting}): inlet on ring {lay.ports['inlet']}, "
        f"inflation on ring {infl}.",
        f"Fill {volume:g} mm³ ({volume / 1000:g} ml) of polymer through the inlet; inflate through ring {infl} until "
        f"the liquid pins on every ring's knife edges (r_in and r_out).",
        (f"Take out the sealing plug's latch screw and pry the plug out of ring {illum} (flat screwdriver in the two "
         f"notches under its cap; the ring stays held by its other screws), insert the UV "
         if lay.ring(illum).latch_angle is not None else
         f"Pry the sealing plug out of ring {illum} (flat screwdriver in the two notches under its cap), insert the UV ")
        +
        f"source (≤ Ø{lay.config.uv_source_diameter_mm:g} mm) through the ring to the brick centre and cure as the "
        "resin's data sheet says.",
    ]


def demolding_order(fixator) -> tuple[tuple[str, Face], ...]:
    """The printed parts that come off the cured brick, in order, each with the face whose outward normal it leaves
    along: the plugs, the rings (the inlet ring last: its sprue snaps), then the panel of the open face; the other
    panels stay and the brick slides out through the open face (:func:`assembly_instructions`, the demolding
    picture).

        >>> [name for name, _ in demolding_order(fixator)][-1]     # doctest: +SKIP
        'panel_pz'
    """
    lay = fixator.layout
    inlet = lay.ports["inlet"]
    parts = fixator.printed_parts
    plugs = [p for p in parts if p.role.startswith("plug")]
    rings = sorted((p for p in parts if p.role.startswith("ring")), key=lambda p: p.ring == inlet)
    open_face = _open_face(fixator)
    panel = [p for p in parts if p.role.startswith("panel") and p.face == open_face]
    return tuple((p.name, p.face) for p in plugs + rings + panel)


def _demold_steps(fixator) -> list[str]:
    lay = fixator.layout
    open_face = _open_face(fixator)
    neck = fixator.settings.get("sprue_neck_diameter_mm")
    rings = [fixator.part(name) for name, _ in demolding_order(fixator) if fixator.part(name).role.startswith("ring")]
    order = ", ".join(f"`{p.name}` (along {face.value})" for p, face in ((p, p.face) for p in rings))
    sprue = (f"its inlet channel narrows to a Ø{neck:g} mm neck at the wetted face, where the cured resin in the channel "
             "snaps off flush with the brick" if neck and neck < lay.config.inlet_channel_diameter_mm else
             "cut the cured resin in its channel flush with the brick (the channel is too narrow for a neck)")
    return [
        "Remove the UV source and the inflation connection; take out any latch screws and pull the remaining plugs out "
        "by their pry notches.",
        f"Unscrew the rings and pull each straight out along its face's outward normal (the spigot leaves its seat; "
        f"nothing slides along the brick), in this order: {order}. The inlet ring goes last: {sprue}.",
        f"Unscrew the joint screws of `panel_{_tag(open_face)}` and lift it off along {open_face.value}.",
        f"Slide the brick out through the open face along {open_face.value}: with the rings off, nothing touches it — "
        f"the panels' inner faces keep a release clearance of {release_clearance(lay):g} mm from the cube faces on "
        f"every side (the flange height).",
    ]


SECTION_PICTURES = {"": ("exploded.png",), "Frame and rings": ("exploded-frame.png", "exploded-rings.png"),
                    "Demolding": ("demolding.png",)}
"""Which pictures of :data:`fixators.pictures.PICTURES` each section shows (``""``: under the parts table)."""


def _pictures(title: str, pictures) -> list[str]:
    from fixators.pictures import PICTURES

    lines = []
    for file in SECTION_PICTURES.get(title, ()):
        if file in pictures:
            lines += [f"![{PICTURES.get(file, file)}]({file})", ""]
    return lines


def assembly_instructions(fixator, pictures=()) -> str:
    """The text of ``instructions.md`` for ``fixator`` (needs ``fixator.layout``): parts, then numbered steps;
    ``pictures`` (file names next to it, :data:`SECTION_PICTURES`) are linked where their section begins.

        >>> "![" in assembly_instructions(fixator, pictures=("exploded.png",))      # doctest: +SKIP
        True
    """
    from fixators.build import fasteners

    lay = fixator.layout
    screws = fasteners(lay)
    lines = [f"# Fixator {fixator.variant}: assembly, filling, curing and demolding", "",
             f"Brick: {lay.spec.size:g} mm cube, {fixator.settings.get('liquid_volume_mm3') or 0.0:g} mm³ of polymer (the "
             f"solved liquid body); printer profile "
             f"{lay.printer.profile} ({lay.printer.material}). Drawings: `drawings/drawings.pdf`; hardware: `bom.md`.", "",
             "| part number | part | role | prints |", "|---|---|---|---|"]
    lines += [f"| {p.part_number} | `{p.name}` | {p.role} | {p.bed_face} |" for p in fixator.printed_parts]
    lines += ([""] + _pictures("", pictures))[:-1] if pictures else []
    sections = [("Inserts", _inserts(fixator)), ("Frame and rings", _frame_steps(fixator, screws)),
                ("Plugs and O-rings", _plug_steps(fixator, screws)), ("Filling and curing", _fill_cure_steps(fixator)),
                ("Demolding", _demold_steps(fixator))]
    number = 0
    for title, steps in sections:
        lines += ["", f"## {title}", ""]
        lines += _pictures(title, pictures)
        for step in steps:
            if step.startswith("   - "):
                lines.append(step)
                continue
            number += 1
            lines.append(f"{number}. {step}")
    listing = ", ".join(f"{u['count']} × {lay.config.fastener}×{u['length_mm']} ({k})" for k, u in screws.items())
    ring_screws = sum(len(r.screw_angles) for r in lay.rings)
    lines += ["", f"Screws: {listing}; each leaves ≥ 1 mm to its hole floor ({ring_screws} ring screws, "
                  f"{len(lay.joints)} joint screws). Release clearance {release_clearance(lay):g} mm.", ""]
    return "\n".join(lines)

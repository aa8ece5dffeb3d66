"""The project's build plan: every brick placed, ordered, with its held faces and port rings.

The plan is the one source of every per-step fact (``DESIGN.md`` §4): the fixator stage builds one fixator per
variant from it, the rig stage reads its ports, ``liquifab check`` runs it on the specs alone. A single-brick
project has a one-step plan (every ring face held), so both paths run the same code.

    >>> habitat = plan_project(load_project("examples/small-assembly.toml"))
    >>> [(s.brick, s.ports.inlet) for s in habitat.plan.steps]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from assembly import AssemblyConfig, AssemblyError, Placement, Plan
from assembly.planner import FixatorVariant, PortRequirements, Ports
from bricks import BrickSpec
from liquifab.project import Project

if TYPE_CHECKING:
    from fixators import FixatorConfig

PORT_OVERRIDES = ("inlet_ring", "illumination_ring", "inflation_ring")
"""``[fixator]`` keys that name port rings: honoured for a single brick; an assembly's plan chooses per step."""


@dataclass(frozen=True)
class Habitat:
    """The placed bricks and their plan. ``is_assembly`` is False for a lone ``[brick]``."""

    plan: Plan
    placements: tuple[Placement, ...]
    is_assembly: bool

    def placement(self, name: str) -> Placement:
        for p in self.placements:
            if p.name == name:
                return p
        raise KeyError(name)


def is_assembly(project: Project) -> bool:
    """True when the project describes several bricks (``[[bricks]]`` or a generated ``[assembly]`` layout)."""
    config = project.assembly or AssemblyConfig()
    return config.layout != "explicit" or len(project.bricks) > 1 or "bricks" in (project.raw or {})


def placements_of(project: Project) -> tuple[Placement, ...]:
    """The bricks as placed: the ``[[bricks]]`` themselves, or the layout ``[assembly]`` generates from them."""
    import assembly

    config = project.assembly or AssemblyConfig()
    if config.layout == "explicit":
        return tuple(Placement(b.name, tuple(b.position), b.spec) for b in project.bricks)
    return tuple(assembly.generate(config, {b.name: b.spec for b in project.bricks}, base_dir=project.base_dir))


def port_requirements(project: Project) -> PortRequirements:
    """What a port ring must offer, from the ``[printer]`` and ``[fixator]`` settings (UV source, inlet channel)."""
    from fixators import FixatorConfig, PrinterConfig
    from fixators.layout import port_ring_limits

    printer = (project.printer or PrinterConfig()).settings()
    min_r_in, min_width = port_ring_limits(printer, project.fixator or FixatorConfig())
    return PortRequirements(illumination_min_r_in=min_r_in, inlet_min_width=min_width)


def plan_project(project: Project) -> Habitat:
    """Place, check and order every brick (no solve needed). Raises :class:`AssemblyError` with one problem per
    line: mismatched shared rings, sizes, disconnected layouts, no possible order, enclosed held faces, rings
    too small for the ports."""
    import assembly

    config = project.assembly or AssemblyConfig()
    several = is_assembly(project)
    fixator = project.fixator
    overrides = {key: getattr(fixator, key) for key in PORT_OVERRIDES if fixator is not None and getattr(fixator, key)}
    if several and overrides:
        raise AssemblyError([f"fixator.{key}: names a ring of one brick; in an assembly the plan chooses the port rings "
                             f"of every step (set [assembly.ports] order instead)" for key in overrides])
    placements = placements_of(project)
    requirements = port_requirements(project) if all(p.spec.model == "shell" for p in placements) else PortRequirements()
    plan = assembly.plan(placements, ports=config.ports, tolerance_mm=config.tolerance_mm,
                         first_brick=config.first_brick, requirements=requirements)
    if not several:
        plan = _own_frame(plan, overrides)
    return Habitat(plan=plan, placements=placements, is_assembly=several)


def _own_frame(plan: Plan, overrides: dict[str, str]) -> Plan:
    """A lone brick's plan in the brick's own frame (its fixator is built there, its files sit at the top of the
    output folder), with the ``[fixator]`` port rings the user named (checked by the fixator layout)."""
    import dataclasses

    from bricks.rotations import IDENTITY

    (step,) = plan.steps
    ports = step.ports
    assert ports is not None
    chosen = Ports(inlet=overrides.get("inlet_ring", ports.inlet),
                   inflation=overrides.get("inflation_ring", ports.inflation),
                   illumination=overrides.get("illumination_ring", ports.illumination))
    step = dataclasses.replace(step, ports=chosen, to_variant=IDENTITY)
    (variant,) = plan.variants
    variant = dataclasses.replace(variant, held_faces=step.held_faces, against_cured=step.against_cured, ports=chosen)
    return dataclasses.replace(plan, steps=(step,), variants=(variant,))


@dataclass(frozen=True)
class VariantBuild:
    """What the fixator of one plan variant is built from: the brick in the variant's frame (a lone brick's own
    frame), the ``[fixator]`` settings with the variant's port rings, and the label errors start with."""

    variant: FixatorVariant
    spec: BrickSpec
    config: FixatorConfig
    label: str


def variant_builds(project: Project, habitat: Habitat) -> tuple[VariantBuild, ...]:
    """One :class:`VariantBuild` per fixator variant of the plan, in plan order: the one place a variant becomes
    fixator inputs (``check``, the fit warnings and the fixator stage all read it).

        >>> [b.variant.name for b in variant_builds(project, plan_project(project))]
        ['v1', 'v2']
    """
    from fixators import FixatorConfig

    base = project.fixator or FixatorConfig()
    plan = habitat.plan
    builds = []
    for variant in plan.variants:
        spec = habitat.placement(plan.steps[variant.steps[0] - 1].brick).spec
        label = ""
        if habitat.is_assembly:
            spec = spec.canonical()[0]
            label = f"fixator variant {variant.name} (steps {', '.join(map(str, variant.steps[:8]))}): "
        assert variant.ports is not None
        builds.append(VariantBuild(variant=variant, spec=spec, config=variant.ports.apply_to(base), label=label))
    return tuple(builds)


def _layouts(project: Project, habitat: Habitat):
    """``(build, layout or the FixatorError)`` per variant, for the checks that need no solve."""
    from fixators import FixatorError, PrinterConfig
    from fixators.layout import plan_layout

    printer = (project.printer or PrinterConfig()).settings()
    for build in variant_builds(project, habitat):
        variant = build.variant
        try:
            yield build, plan_layout(build.spec, printer, build.config, variant.held_faces, variant.against_cured)
        except FixatorError as error:
            yield build, error


def _has_hardware(habitat: Habitat) -> bool:
    return all(p.spec.model == "shell" for p in habitat.placements)


def check_project(project: Project, layouts: bool = True) -> tuple[Habitat | None, list[str]]:
    """Everything that can be known without a solve, in seconds: the plan (shared rings, sizes, connectivity,
    order, enclosed held faces, port rings) and every fixator variant's layout (rings too close to an edge for
    the screws, ports that do not fit). Returns the habitat (None if it cannot be planned) and one line per
    problem."""
    from fixators import FixatorError

    try:
        habitat = plan_project(project)
    except AssemblyError as error:
        return None, [f"assembly: {p}" for p in error.problems]
    if not layouts or not _has_hardware(habitat):
        return habitat, []
    return habitat, [f"{build.label}{layout}" for build, layout in _layouts(project, habitat)
                     if isinstance(layout, FixatorError)]


def check_warnings(project: Project) -> list[str]:
    """What `check` can say without a solve that is not an error: the rig syringe refills each brick needs (a
    number volume against the polymer syringe's capacity), and a rig the settings reject."""
    from firmware_cfg import RigConfig, RigError
    from firmware_cfg.settings import firmware_settings

    try:
        pump = firmware_settings(project.rig or RigConfig()).polymer
    except RigError as error:
        return [f"rig: {error}"]
    warnings = []
    for brick in project.bricks:
        volume = brick.spec.volume
        if isinstance(volume, float) and brick.spec.model == "shell" and volume > pump.capacity_mm3:
            refills = int(-(-volume // pump.capacity_mm3)) - 1
            warnings.append(f"{brick.name}: {volume / 1000:g} ml of polymer is more than the {pump.label} syringe holds "
                            f"({pump.capacity_mm3 / 1000:g} ml): the program refills it {refills} time(s)")
    return warnings


def fit_warnings(project: Project, habitat: Habitat | None = None) -> list[str]:
    """Panels that will not fit the printer's build volume, from the layouts alone (a panel prints flat: its two
    in-plane extents on the bed, its thickness up): how a panel split into pieces is cut
    (:func:`fixators.layout.split_panel`), or, for one that cannot be split, the shipped printer profile it fits (or
    the bed it needs); the fixator stage checks the real parts. ``habitat`` is the plan :func:`check_project`
    returned (planned again if not given)."""
    from fixators import FixatorError, PrinterConfig
    from fixators.profiles import fits, fitting_profiles

    if habitat is None:
        try:
            habitat = plan_project(project)
        except AssemblyError:
            return []
    if not _has_hardware(habitat):
        return []
    printer = (project.printer or PrinterConfig()).settings()
    warnings = []
    for build, layout in _layouts(project, habitat):
        if isinstance(layout, FixatorError):
            continue  # reported as a problem by check_project
        where = f"fixator variant {build.variant.name}: " if habitat.is_assembly else ""
        for face in layout.panel_faces:
            u0, u1, v0, v1 = layout.panel_bounds(face)
            split = layout.splits.get(face)
            if split is not None:
                cuts = ", ".join([f"u = {c:g}" for c in split.u_cuts] + [f"v = {c:g}" for c in split.v_cuts])
                warnings.append(f"{where}panel {face.value} ({u1 - u0:.0f} × {v1 - v0:.0f} × {layout.s:g} mm, printed flat) "
                                f"will not fit the printer in one piece: it is printed in {len(split.pieces)} pieces "
                                f"(cut at {cuts} mm in its face frame), joined by {len(split.joints)} pocket screws into "
                                f"heat-set inserts")
                continue
            size = (u1 - u0, v1 - v0, layout.s)
            ok, why = fits(size, printer.build_volume_mm, upright=True)
            if not ok:
                warnings.append(f"{where}panel {face.value} ({size[0]:.0f} × {size[1]:.0f} × {size[2]:g} mm, printed "
                                f"flat) will not fit the printer: {why}; no cut into pieces clears its rings and "
                                f"joints; {fitting_profiles(size)}")
    return warnings

"""Assembly planning: bricks on a lattice, checked face by face, built in an order that keeps ports reachable.

    >>> from bricks import BrickSpec, Ring
    >>> ref = BrickSpec(size=80.0, volume="uniform",
    ...                 rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    >>> p = plan(grid(ref, 3, 3, 3))
    >>> len(p.steps), p.fixator_variants
    (27, 4)

Heavy pieces (mesh booleans, STEP, pictures) are imported only when used.
"""

from assembly.cache import SolutionCache, rotate_solution
from assembly.compat import Lattice, check_compatibility
from assembly.config import AssemblyConfig, BrickTypeRef, PortPreferences
from assembly.errors import AssemblyError
from assembly.layout import Placement, generate, grid, hollow_shell, line, rotation_from_quarter_turns
from assembly.planner import CuredNeighbour, FixatorVariant, Plan, PortFaces, PortRequirements, Ports, Step, plan


def check_steps(*args, **kwargs):
    """See :func:`assembly.collisions.check_steps` (every step's fixator against the cured bricks)."""
    from assembly.collisions import check_steps as run

    return run(*args, **kwargs)


def write_outputs(*args, **kwargs):
    """See :func:`assembly.outputs.write_outputs`."""
    from assembly.outputs import write_outputs as run

    return run(*args, **kwargs)


__all__ = [
    "AssemblyConfig", "AssemblyError", "BrickTypeRef", "CuredNeighbour", "FixatorVariant", "Lattice", "Placement",
    "Plan", "PortFaces", "PortPreferences", "PortRequirements", "Ports", "SolutionCache", "Step", "check_compatibility",
    "check_steps",
    "generate", "grid", "hollow_shell", "line", "plan", "rotate_solution", "rotation_from_quarter_turns",
    "write_outputs",
]

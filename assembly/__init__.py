"""Assembly planning: bricks on a lattice, checked face by face, built in an order that keeps ports reachable.

    >>> from bricks import BrickSpec, Ring
    >>> ref = BrickSpec(size=80.0, volume="uniform",
    ...                 rings=[Ring(face=f, r_in=20.0, r_out=25.0) for f in ("+x", "-x", "+y", "-y", "+z", "-z")])
    >>> p = plan(grid(ref, 3, 3, 3))
    >>> len(p.steps), p.steps[1].ports.inlet, p.steps[1].against_cured
    (27, '+x#0', (<Face.NX: '-x'>,))

The plan is the one source of every per-step fact (held faces, faces against cured bricks, port rings, the
fixator variant and its frame). Heavy pieces (mesh booleans, STEP, pictures) are imported only when used; the
parts behind this API live in ``assembly.compat`` (shared faces), ``assembly.planner`` (the order),
``assembly.collisions`` (fixator against cured bricks), ``assembly.outputs`` (files), ``assembly.cache``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from assembly.config import AssemblyConfig, PortPreferences
from assembly.errors import AssemblyError

if TYPE_CHECKING:
    from assembly.layout import Placement, generate, grid, hollow_shell, line
    from assembly.planner import Plan, Ports, Step, plan


def write_outputs(*args, **kwargs):
    """See :func:`assembly.outputs.write_outputs`."""
    from assembly.outputs import write_outputs as run

    return run(*args, **kwargs)


__all__ = [
    "AssemblyConfig", "AssemblyError", "Placement", "Plan", "PortPreferences", "Ports", "Step", "generate", "grid",
    "hollow_shell", "line", "plan", "write_outputs",
]

_LAZY = {
    "Placement": "assembly.layout", "generate": "assembly.layout", "grid": "assembly.layout",
    "hollow_shell": "assembly.layout", "line": "assembly.layout", "Plan": "assembly.planner", "Ports": "assembly.planner",
    "Step": "assembly.planner", "plan": "assembly.planner",
}
"""Names loaded on first use: reading a project's ``[assembly]`` table needs only ``config`` (a shorter start-up)."""


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'assembly' has no attribute {name!r}")

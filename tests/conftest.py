"""Shared fixtures and hypothesis strategies for the foundation tests (bricks, project files, CLI, outputs)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from bricks import BrickSpec, Face, Ring

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"

settings.register_profile("liquifab", deadline=None, max_examples=100,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
settings.load_profile("liquifab")

REFERENCE_TOML = """\
[brick]
size = 80.0
model = "shell"
volume = 60000.0

[[brick.rings]]
face = "all"
r_in = 20.0
r_out = 25.0
"""


@pytest.fixture(autouse=True)
def _private_compute(monkeypatch, tmp_path_factory):
    """Every test gets its own empty result cache (never the user's ~/.cache/liquifab, never another test's) and
    solves in its own process (the suite already runs on every core; stand-in solves patched into a module must
    run where they were patched). tests/test_compute.py starts real clusters itself."""
    monkeypatch.setenv("LIQUIFAB_CACHE", str(tmp_path_factory.mktemp("liquifab-cache")))
    monkeypatch.setenv("LIQUIFAB_SCHEDULER", "serial")


@pytest.fixture
def examples() -> Path:
    return EXAMPLES


@st.composite
def brick_specs(draw, model: str | None = None) -> BrickSpec:
    """Random valid bricks: 1 to 6 faces with one ring each (sometimes two on one face), random centres."""
    size = draw(st.sampled_from([40.0, 60.0, 80.0, 100.0]))
    model = model or draw(st.sampled_from(["shell", "sheet"]))
    faces = draw(st.lists(st.sampled_from(list(Face)), min_size=1, max_size=6, unique=True))
    rings = []
    for face in faces:
        r_out = draw(st.integers(4, int(size / 4))) * 1.0
        r_in = r_out - draw(st.integers(1, int(r_out) - 1))
        room = size / 2 - 1.0 - r_out
        u = draw(st.integers(-int(room), int(room))) * 1.0 if room >= 1 else 0.0
        v = draw(st.integers(-int(room), int(room))) * 1.0 if room >= 1 else 0.0
        if model == "shell":
            rings.append(Ring(face=face, center=(u, v), r_in=r_in, r_out=r_out))
        else:
            rings.append(Ring(face=face, center=(u, v), r=r_out))
    volume = draw(st.one_of(st.floats(1.0, size ** 3 * 0.9, allow_nan=False),
                            st.sampled_from(["closing", "uniform", "zero-pressure"] if model == "shell"
                                            else ["zero-pressure", None])))
    return BrickSpec(size=size, rings=rings, model=model, volume=volume)

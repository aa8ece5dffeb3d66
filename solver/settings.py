"""Solver settings: the ``[solver]`` table of a project file."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field


class SolverSettings(BaseModel):
    """Accuracy and effort of a solve. Lengths in mm (or the problem's own unit)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    tolerance: Annotated[float, Field(gt=0, le=1e-2)] = Field(
        default=1e-4, description="Target relative accuracy of the area, estimated from the refinement levels; up to two "
                                  "extra levels are added to meet it.")
    edge_length_mm: Annotated[float, Field(gt=0)] | None = Field(
        default=None, description="Edge length of a brick's finest mesh, mm (levels run from size/10 down to it); "
                                  "default size/40.")
    levels: Annotated[int, Field(ge=1, le=6)] = Field(
        default=3, description="Refinement levels of a generic problem (each halves the edge length); the area is "
                                "extrapolated from the last two.")
    max_iterations: Annotated[int, Field(ge=1, le=100000)] = Field(
        default=400, description="Iteration budget per level; a solve that needs more is reported as not converged.")
    volume_tolerance: Annotated[float, Field(gt=0, le=1e-2)] = Field(
        default=1e-9, description="Allowed relative volume error.")

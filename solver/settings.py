"""Solver settings: the ``[solver]`` table of a project file."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

MAX_DENSITY_KG_M3 = 25000.0
"""Upper bound of a density (osmium is 22 590 kg/m³): catches a value given in the wrong unit (g/l is kg/m³)."""
MAX_DENSITY_MISMATCH_KG_M3 = 2000.0
"""Upper bound of |ρ_liquid - ρ_bath| (a polymer in air is ~1100): larger is a unit mistake."""
MAX_TENSION_MN_M = 1000.0
"""Upper bound of an interfacial tension (mercury–air is 485 mN/m): larger is a unit mistake (N/m vs mN/m)."""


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
    # --- gravity on Earth (solver.gravity): unset = weightless (perfect density matching, or orbit) ---
    density_mismatch_kg_m3: Annotated[float, Field(ge=-MAX_DENSITY_MISMATCH_KG_M3, le=MAX_DENSITY_MISMATCH_KG_M3)] | None = Field(
        default=None, description="ρ_liquid - ρ_bath, kg/m³ (positive: the liquid sinks); or give both densities.")
    liquid_density_kg_m3: Annotated[float, Field(gt=0, le=MAX_DENSITY_KG_M3)] | None = Field(
        default=None, description="Density of the liquid polymer, kg/m³ (with bath_density_kg_m3).")
    bath_density_kg_m3: Annotated[float, Field(gt=0, le=MAX_DENSITY_KG_M3)] | None = Field(
        default=None, description="Density of the immersion liquid, kg/m³ (with liquid_density_kg_m3).")
    interfacial_tension_mN_m: Annotated[float, Field(gt=0, le=MAX_TENSION_MN_M)] | None = Field(
        default=None, description="Interfacial tension between the liquid and the bath, mN/m (needed with a mismatch).")
    gravity_direction: tuple[float, float, float] | None = Field(
        default=None, description="Direction of gravity in the brick frame (a non-zero vector; default -z).")

    @model_validator(mode="after")
    def _gravity_fields(self) -> SolverSettings:
        pair = (self.liquid_density_kg_m3, self.bath_density_kg_m3)
        if self.density_mismatch_kg_m3 is not None and any(v is not None for v in pair):
            raise ValueError("density_mismatch_kg_m3: give either the mismatch or both densities, not both")
        if (pair[0] is None) != (pair[1] is None):
            raise ValueError("liquid_density_kg_m3, bath_density_kg_m3: give both densities (or density_mismatch_kg_m3)")
        if self.mismatch_kg_m3 is not None and self.interfacial_tension_mN_m is None:
            raise ValueError("interfacial_tension_mN_m: required with a density mismatch (mN/m, > 0)")
        if self.gravity_direction is not None and sum(c * c for c in self.gravity_direction) == 0:
            raise ValueError("gravity_direction: must be a non-zero vector")
        return self

    @property
    def mismatch_kg_m3(self) -> float | None:
        """ρ_liquid - ρ_bath from either form (None: weightless)."""
        if self.density_mismatch_kg_m3 is not None:
            return self.density_mismatch_kg_m3
        if self.liquid_density_kg_m3 is not None and self.bath_density_kg_m3 is not None:
            return self.liquid_density_kg_m3 - self.bath_density_kg_m3
        return None

    def gravity(self):
        """The :class:`solver.gravity.Gravity` these settings describe (None: weightless)::

            >>> SolverSettings(density_mismatch_kg_m3=0.5, interfacial_tension_mN_m=20.0).gravity().k  # 1/mm²
            0.0002451662...
        """
        from solver.gravity import Gravity

        if self.mismatch_kg_m3 is None or self.mismatch_kg_m3 == 0:
            return None
        return Gravity.from_mismatch(self.mismatch_kg_m3, self.interfacial_tension_mN_m,
                                     self.gravity_direction or (0.0, 0.0, -1.0))

"""Density-matched tank (Plateau's method): how much glycerol and water make the immersion liquid.

Correlation: A. Volk and C. J. Kähler, "Density model for aqueous glycerol solutions", Experiments in
Fluids 59:75 (2018), doi:10.1007/s00348-018-2527-y. With T in °C (fitted for 15-30 °C) and the glycerol mass
fraction w:

    rho_g(T) = 1273 - 0.612 T                              pure glycerol, kg/m³
    rho_w(T) = 1000 (1 - |(T - 3.98) / 615|^1.71)          pure water, kg/m³
    A(T)     = 1.78e-6 T² - 1.82e-4 T + 1.41e-2            amplitude of the volume contraction
    kappa    = 1 + A sin(w^1.31 pi)^0.81                   contraction factor
    rho_s    = kappa (rho_g C_v + rho_w (1 - C_v))          solution, with the volume fraction of the
    C_v      = (w / rho_g) / (w / rho_g + (1 - w) / rho_w)  unmixed components

The mass fraction that matches the polymer density is found by bisection (rho_s is monotonic in w).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import RigError

T_MIN_C = 15.0
T_MAX_C = 30.0


def glycerol_density(t_c: float) -> float:
    """Density of pure glycerol in kg/m³ at ``t_c`` °C (Volk & Kähler 2018)."""
    return 1273.0 - 0.612 * t_c


def water_density(t_c: float) -> float:
    """Density of pure water in kg/m³ at ``t_c`` °C (Volk & Kähler 2018)."""
    return 1000.0 * (1.0 - abs((t_c - 3.98) / 615.0) ** 1.71)


def solution_density(mass_fraction: float, t_c: float) -> float:
    """Density in kg/m³ of an aqueous glycerol solution of glycerol mass fraction ``mass_fraction`` at ``t_c`` °C."""
    w = min(max(mass_fraction, 0.0), 1.0)
    rho_g = glycerol_density(t_c)
    rho_w = water_density(t_c)
    a = 1.78e-6 * t_c**2 - 1.82e-4 * t_c + 1.41e-2
    kappa = 1.0 + a * math.sin(w**1.31 * math.pi) ** 0.81 if 0.0 < w < 1.0 else 1.0
    c_v = (w / rho_g) / (w / rho_g + (1.0 - w) / rho_w)
    return kappa * (rho_g * c_v + rho_w * (1.0 - c_v))


def matching_mass_fraction(density_kg_m3: float, t_c: float) -> float:
    """Glycerol mass fraction whose solution has ``density_kg_m3`` at ``t_c`` °C; RigError if out of range."""
    if not (T_MIN_C <= t_c <= T_MAX_C):
        raise RigError(
            f"rig.tank.temperature_c: {t_c:.1f} °C is outside the range of the Volk & Kähler correlation "
            f"[{T_MIN_C:.0f}, {T_MAX_C:.0f}] °C"
        )
    low, high = solution_density(0.0, t_c), solution_density(1.0, t_c)
    if not (low <= density_kg_m3 <= high):
        raise RigError(
            f"rig.polymer.density_kg_m3: {density_kg_m3:.1f} kg/m³ cannot be matched by water-glycerol at "
            f"{t_c:.1f} °C (possible range {low:.1f} to {high:.1f} kg/m³)"
        )
    a, b = 0.0, 1.0
    for _ in range(80):
        mid = 0.5 * (a + b)
        if solution_density(mid, t_c) < density_kg_m3:
            a = mid
        else:
            b = mid
    return 0.5 * (a + b)


@dataclass(frozen=True)
class TankMix:
    """Masses of glycerol and water that fill the tank with liquid of the polymer's density."""

    temperature_c: float
    target_density_kg_m3: float
    mass_fraction: float  # glycerol, dimensionless
    volume_l: float
    mixture_density_kg_m3: float
    glycerol_kg: float
    water_kg: float


def tank_mix(density_kg_m3: float, t_c: float, volume_l: float) -> TankMix:
    """Glycerol and water masses (kg) for ``volume_l`` litres of solution matching ``density_kg_m3`` at ``t_c``."""
    w = matching_mass_fraction(density_kg_m3, t_c)
    rho = solution_density(w, t_c)
    total_kg = rho * volume_l / 1000.0
    return TankMix(
        temperature_c=t_c,
        target_density_kg_m3=density_kg_m3,
        mass_fraction=w,
        volume_l=volume_l,
        mixture_density_kg_m3=rho,
        glycerol_kg=w * total_kg,
        water_kg=(1.0 - w) * total_kg,
    )

"""Independent reference for gravity: the axisymmetric Young–Laplace equation of a liquid bridge, as an ODE.

A bridge pinned on two coaxial rings of radius R at z = ±L/2, volume V, gravity along -z with
``k = Δρ g / γ``. Its profile r(z) satisfies ``2H = λ - k z``::

    r'' = (1 + r'²) (1/r - (λ - k z) √(1 + r'²))

shooting on (r'(-L/2), λ) so that r(L/2) = R and ∫ π r² dz = V (scipy ``solve_ivp`` at rtol 1e-12, ``root``).
The area ∫ 2π r √(1+r'²) dz and the height integral ∫ π r² z dz are integrated with it::

    >>> ref = bridge_profile(radius=1.0, length=2.0, volume=7.539822, k=0.0)
    >>> round(ref.multiplier, 4)       # the Plateau value 2H = 1.1685 of the weightless bridge
    1.1685
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import root

ODE_TOLERANCE = 1e-12
"""rtol = atol of the integration: far below the 1e-4 the solver is compared at."""


@dataclass(frozen=True)
class BridgeReference:
    """The profile (a dense ``r(z)``), λ (2H at z = 0), free area, height integral ∫ z dV, and the energy."""

    radius_at: object
    multiplier: float
    area: float
    height_integral: float
    k: float
    converged: bool
    shooting: tuple[float, float]
    """(r'(-L/2), λ) found: a start for a nearby problem."""

    @property
    def energy(self) -> float:
        return self.area + self.k * self.height_integral


def _rhs(k: float, lam: float):
    def f(z, y):
        r, dr = y[0], y[1]
        w = 1.0 + dr * dr
        return [dr, w * (1.0 / r - (lam - k * z) * np.sqrt(w)), np.pi * r * r,
                2 * np.pi * r * np.sqrt(w), np.pi * r * r * z]
    return f


def _shoot(slope: float, lam: float, radius: float, length: float, k: float, dense: bool = False):
    return solve_ivp(_rhs(k, lam), (-length / 2, length / 2), [radius, slope, 0.0, 0.0, 0.0], method="DOP853",
                     rtol=ODE_TOLERANCE, atol=ODE_TOLERANCE, dense_output=dense)


def bridge_profile(radius: float, length: float, volume: float, k: float,
                   guess: tuple[float, float] | None = None) -> BridgeReference:
    """Solve the bridge (see the module docstring); ``guess`` = (r'(-L/2), λ), default from the weightless
    bridge (found first from a parabolic-profile guess)."""
    if guess is None:
        bulge = 1.5 * (volume / (np.pi * length) - radius**2) / radius  # parabola with this volume: its slope
        guess = (4 * bulge / length, 1.0 / radius)
        if k != 0:
            guess = bridge_profile(radius, length, volume, 0.0, guess).shooting

    def residual(p):
        sol = _shoot(p[0], p[1], radius, length, k)
        return [sol.y[0, -1] - radius, (sol.y[2, -1] - volume) / radius**3]

    found = root(residual, guess, tol=1e-14)
    sol = _shoot(found.x[0], found.x[1], radius, length, k, dense=True)
    ref = BridgeReference(radius_at=lambda z: sol.sol(z)[0], multiplier=float(found.x[1]), area=float(sol.y[3, -1]),
                          height_integral=float(sol.y[4, -1]), k=k,
                          converged=bool(found.success and np.max(np.abs(residual(found.x))) < 1e-9),
                          shooting=(float(found.x[0]), float(found.x[1])))
    return ref

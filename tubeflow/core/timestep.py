"""The three time-step limits of the thesis (eq. 18-20) and the chosen step. Pure Python."""
from __future__ import annotations

import math
from typing import Dict

from tubeflow.core.params import GRAVITY


def rayleigh_velocity(young_modulus: float, poisson_ratio: float, density: float) -> float:
    """Rayleigh surface-wave speed v_R = (0.1631 nu + 0.876605) sqrt(G / rho), G = E / (2 (1 + nu))."""
    shear_modulus = young_modulus / (2.0 * (1.0 + poisson_ratio))
    return (0.1631 * poisson_ratio + 0.876605) * math.sqrt(shear_modulus / density)


def rayleigh_time(radius_min: float, young_modulus: float, poisson_ratio: float, density: float) -> float:
    """Eq. 18: tau_1 = pi R_min / v_Rayleigh."""
    return math.pi * radius_min / rayleigh_velocity(young_modulus, poisson_ratio, density)


def hertz_impact_time(radius: float, young_modulus: float, poisson_ratio: float, density: float,
                      impact_velocity: float) -> float:
    """Eq. 19: duration of an elastic Hertz impact,
    tau_2 = 2.94 (5 sqrt(2) pi rho (1 - nu^2) / (4 E))^(2/5) R / v_impact^(1/5)."""
    base = 5.0 * math.sqrt(2.0) * math.pi * density * (1.0 - poisson_ratio ** 2) / (4.0 * young_modulus)
    return 2.94 * base ** 0.4 * radius / impact_velocity ** 0.2


def travel_time(radius: float, particle_velocity: float) -> float:
    """Eq. 20 with the thesis' wording ("at least 10 time steps to move the full radius"):
    tau_3 = R / (10 v_particle)."""
    return radius / (10.0 * particle_velocity)


def free_fall_velocity(height: float, gravity: float = GRAVITY) -> float:
    """Velocity after falling ``height``: sqrt(2 g h) (the characteristic velocity of the domain)."""
    return math.sqrt(2.0 * gravity * height)


def choose_time_step(radius_min: float, young_modulus: float, poisson_ratio: float, density: float,
                     velocity: float, dt_safety: float) -> Dict[str, float]:
    """All three limits and dt = dt_safety * min(tau_1, tau_2, tau_3)."""
    if velocity <= 0:
        raise ValueError(f"velocity must be > 0 m/s for eq. 19-20, got {velocity!r}")
    limits = dict(
        dt_rayleigh=rayleigh_time(radius_min, young_modulus, poisson_ratio, density),
        dt_hertz=hertz_impact_time(radius_min, young_modulus, poisson_ratio, density, velocity),
        dt_travel=travel_time(radius_min, velocity),
    )
    limiting = min(limits, key=limits.get)
    out = dict(limits)
    out["dt"] = dt_safety * limits[limiting]
    out["dt_safety"] = dt_safety
    out["dt_limiting"] = limiting
    out["characteristic_velocity"] = velocity
    return out

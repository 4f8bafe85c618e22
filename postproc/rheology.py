"""Rheology: inertial number and mu_eff(I) across runs (thesis Fig. 5.15).

Inertial number (the thesis' definition, after GDR MiDi):

    I = gamma_w d / sqrt(P / rho_p)

gamma_w the wall shear rate from the fitted velocity profile (eq. 22, |dv/dr| at the wall
particles' centre radius), d the particle diameter, P the saturated wall normal stress
(eq. 24's saturation, taken as the mean sigma_w over the saturated zone), rho_p the
particle density. mu_eff is eq. 23 in the saturated zone.

mu(I) fit (Jop, Forterre & Pouliquen 2006):  mu(I) = mu_s + (mu_2 - mu_s) / (1 + I_0 / I),
done when at least 5 runs spread over a decade in I; else a straight line mu = mu_0 + b I
when at least 3 runs; else none (with the reason).

A run is flagged quasi-static when I < ``quasi_static_I`` (1e-3: GDR MiDi's bound of the
quasi-static regime) or its Gaussian profile fits poorly (R² < ``min_gaussian_r2``), the
thesis' observation that the Gaussian profile characterises the dense regime.
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Sequence

import numpy as np

from tubeflow.core.stats import fit_curve


def inertial_number(wall_shear_rate, particle_diameter, pressure, particle_density):
    """I = gamma_w d / sqrt(P / rho_p) (dimensionless); NaN where P <= 0."""
    P = np.asarray(pressure, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(P > 0, np.asarray(wall_shear_rate, float) * np.asarray(particle_diameter, float)
                        / np.sqrt(np.abs(P) / np.asarray(particle_density, float)), np.nan)


def inertial_number_ci95(I, wall_shear_rate, wall_shear_rate_ci95, pressure, pressure_ci95):
    """First-order 95 % half-width of I from those of gamma_w and P (independent):
    (dI/I)² = (dgamma/gamma)² + (dP / 2P)²."""
    rel = math.hypot((wall_shear_rate_ci95 or 0.0) / wall_shear_rate if wall_shear_rate else 0.0,
                     0.5 * (pressure_ci95 or 0.0) / pressure if pressure else 0.0)
    return abs(I) * rel


def mu_of_I(I, mu_s: float, mu_2: float, I_0: float):
    """mu(I) = mu_s + (mu_2 - mu_s) / (1 + I_0 / I) (Jop et al. 2006)."""
    I = np.asarray(I, float)
    return mu_s + (mu_2 - mu_s) / (1.0 + I_0 / I)


def fit_mu_of_I(I, mu, mu_ci95=None) -> Dict[str, object]:
    """Fit mu(I) where the data allow (module docstring). Returns ``model`` ("jop2006",
    "linear" or None), the parameters with ci95, r2, or ``reason`` when no fit is done."""
    I = np.asarray(I, float)
    mu = np.asarray(mu, float)
    good = np.isfinite(I) & np.isfinite(mu) & (I > 0)
    sig = None if mu_ci95 is None else np.asarray(mu_ci95, float)[good]
    I, mu = I[good], mu[good]
    if I.size < 3:
        return dict(model=None, reason=f"{I.size} runs with both I and mu_eff (need >= 3)")
    if I.size >= 5 and I.max() / I.min() >= 10:
        try:
            f = fit_curve(mu_of_I, I, mu, p0=[float(mu.min()), float(mu.max()) * 1.2, float(np.median(I))],
                          sigma=sig, bounds=([0, 0, 1e-8], [10, 10, 10]), names=["mu_s", "mu_2", "I_0"])
            out = dict(model="jop2006", r2=f["r2"], n_points=int(I.size))
            out.update(f["params"])
            out.update({k + "_ci95": v for k, v in f["ci95"].items()})
            return out
        except ValueError:
            pass
    f = fit_curve(lambda x, a, b: a + b * x, I, mu, p0=[float(mu.mean()), 0.0], sigma=sig, names=["mu_0", "slope"])
    out = dict(model="linear", r2=f["r2"], n_points=int(I.size))
    out.update(f["params"])
    out.update({k + "_ci95": v for k, v in f["ci95"].items()})
    return out


def run_rheology(wall_shear_rate: Optional[float], wall_shear_rate_ci95: Optional[float],
                 pressure: Optional[float], pressure_ci95: Optional[float], particle_diameter: float,
                 particle_density: float, gaussian_r2: Optional[float] = None,
                 quasi_static_I: float = 1e-3, min_gaussian_r2: float = 0.95) -> Dict[str, object]:
    """Inertial number of one run with its interval and the quasi-static flag."""
    if wall_shear_rate is None or pressure is None or not pressure > 0:
        return dict(inertial_number=None, inertial_number_ci95=None, quasi_static=None,
                    reason="needs the velocity-profile fit and the saturated wall pressure")
    I = float(inertial_number(wall_shear_rate, particle_diameter, pressure, particle_density))
    ci = inertial_number_ci95(I, wall_shear_rate, wall_shear_rate_ci95, pressure, pressure_ci95)
    reasons = []
    if I < quasi_static_I:
        reasons.append(f"I = {I:.2e} < {quasi_static_I:g}")
    if gaussian_r2 is not None and math.isfinite(gaussian_r2) and gaussian_r2 < min_gaussian_r2:
        reasons.append(f"Gaussian profile R² = {gaussian_r2:.3f} < {min_gaussian_r2}")
    return dict(inertial_number=I, inertial_number_ci95=ci, quasi_static=bool(reasons),
                quasi_static_reason="; ".join(reasons) or None)


def rheology_summary(runs: Sequence[Dict[str, object]]) -> Dict[str, object]:
    """mu_eff vs I across runs (dicts with inertial_number, mu_eff, mu_eff_ci95, quasi_static)
    and the mu(I) fit over the runs that are not quasi-static (all runs if that leaves < 3)."""
    I = np.array([r.get("inertial_number") if r.get("inertial_number") is not None else np.nan for r in runs], float)
    mu = np.array([r.get("mu_eff") if r.get("mu_eff") is not None else np.nan for r in runs], float)
    ci = np.array([r.get("mu_eff_ci95") if r.get("mu_eff_ci95") is not None else np.nan for r in runs], float)
    dense = np.array([not r.get("quasi_static") for r in runs], bool)
    use = dense if np.sum(dense & np.isfinite(I) & np.isfinite(mu)) >= 3 else np.ones(len(runs), bool)
    fit = fit_mu_of_I(I[use], mu[use], ci[use]) if len(runs) else dict(model=None, reason="no runs")
    fit["runs_used"] = "dense runs" if use is dense else "all runs"
    return dict(inertial_number=I.tolist(), mu_eff=mu.tolist(), mu_eff_ci95=ci.tolist(),
                quasi_static=[r.get("quasi_static") for r in runs], fit=fit)

"""Beverloo eq. 1 for the calibration: target flow rates and C with k held. Pure Python.

    W = C rho_b sqrt(g) (D_o - k d)^(5/2),  rho_b = phi rho_p

The model function and both fits are :mod:`postproc.beverloo`'s (``beverloo_mass_flow_rate``,
``fit_beverloo`` for C and k jointly, ``fit_beverloo_k_fixed`` with k held): the calibration
weighs its points exactly as the thesis map does (the runs' own intervals plus the points'
scatter about eq. 1, Paule-Mandel, and Student-t on n - 1 dof). :func:`fit_C_k_held` adds the
one case those fits refuse: a single orifice, where C = W / B with the run's own interval.
"""
from __future__ import annotations

import math
import os
import sys
from typing import Dict, Sequence

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from postproc.beverloo import beverloo_mass_flow_rate, fit_beverloo, fit_beverloo_k_fixed  # noqa: E402,F401
from tubeflow.core.params import GRAVITY  # noqa: E402

G = GRAVITY
THESIS_C, THESIS_K, THESIS_PHI = 0.75, 1.5, 0.6


def fit_C_k_held(orifice_diameter: Sequence[float], mass_flow_rate: Sequence[float],
                 mass_flow_rate_ci95: Sequence[float], particle_diameter: float, bulk_density: float,
                 k: float = THESIS_K, g: float = G, mass_flow_rate_dof=None,
                 extra_scatter="auto") -> Dict[str, float]:
    """C of eq. 1 (thesis) with k held: W_i = C B_i, B_i = rho_b sqrt(g) (D_o,i - k d)^2.5.

    Two or more orifices above k d: :func:`postproc.beverloo.fit_beverloo_k_fixed` (weighted
    least squares, C = sum(w B W) / sum(w B^2), w = 1 / (sigma_i^2 + (tau W_i)^2), tau the points'
    scatter about eq. 1 for ``extra_scatter='auto'``; half-width t_{0.975, n-1}
    sqrt(chi2_red / sum(w B^2))). One orifice: C = W / B with the run's own 95 % half-width
    scaled by 1 / B (no scatter can be estimated; chi2_reduced NaN). Orifices with D_o <= k d or
    no flow rate are skipped; ValueError when none is left.
    Returns C, C_ci95, k, chi2_reduced, n_points, extra_scatter_rel.
    """
    Do = np.asarray(orifice_diameter, dtype=float)
    W = np.array(np.broadcast_to(np.asarray(mass_flow_rate, dtype=float), Do.shape))
    ci = np.array(np.broadcast_to(np.asarray(mass_flow_rate_ci95, dtype=float), Do.shape))
    B = beverloo_mass_flow_rate(Do, 1.0, k, bulk_density, particle_diameter, g)
    good = np.isfinite(W) & (B > 0)
    if not good.any():
        raise ValueError("no orifice with a flow rate above k d: C cannot be fitted")
    if good.sum() >= 2:
        f = fit_beverloo_k_fixed(Do, W, ci, particle_diameter, bulk_density, k_fixed=k, g=g,
                                 mass_flow_rate_dof=mass_flow_rate_dof, extra_scatter=extra_scatter)
        return dict(C=f["C"], C_ci95=f["C_ci95"], k=float(k), chi2_reduced=f["chi2_reduced"],
                    n_points=f["n_points"], extra_scatter_rel=f["extra_scatter_rel"])
    i = int(np.flatnonzero(good)[0])
    return dict(C=float(W[i] / B[i]), C_ci95=float(ci[i] / B[i]) if math.isfinite(ci[i]) else float("nan"),
                k=float(k), chi2_reduced=float("nan"), n_points=1, extra_scatter_rel=0.0)

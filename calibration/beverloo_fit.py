"""Beverloo eq. 1 for the calibration: target flow rates and C with k held. Pure Python.

    W = C rho_b sqrt(g) (D_o - k d)^(5/2),  rho_b = phi rho_p

The model function and the joint (C, k) fit are :mod:`postproc.beverloo`'s
(``beverloo_mass_flow_rate``, ``fit_beverloo``). The fit with k *held* (the thesis: "k stays
1.5") is this module's :func:`fit_C_k_held`: one linear parameter, weighted least squares
with weights 1/sigma_i^2 (sigma_i = ci95_i / t_{0.975, 9} of each run's flow rate).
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

from postproc.beverloo import beverloo_mass_flow_rate, fit_beverloo  # noqa: E402,F401
from tubeflow.flowrate import CI_DOF  # noqa: E402
from tubeflow.params import GRAVITY  # noqa: E402
from tubeflow.stats import sigma_from_ci95, t975  # noqa: E402

G = GRAVITY
THESIS_C, THESIS_K, THESIS_PHI = 0.75, 1.5, 0.6


def fit_C_k_held(orifice_diameter: Sequence[float], mass_flow_rate: Sequence[float],
                 mass_flow_rate_ci95: Sequence[float], particle_diameter: float, bulk_density: float,
                 k: float = THESIS_K, g: float = G, mass_flow_rate_dof=None) -> Dict[str, float]:
    """C of eq. 1 with k held, by weighted least squares (W_i = C B_i, B_i = rho_b sqrt(g) (D_o,i - k d)^2.5).

    C = sum(w B W) / sum(w B^2), w = 1/sigma^2. The 95 % half-width is
    z_{0.975} sqrt(max(1, chi2_reduced) / sum(w B^2)): the runs' own intervals, widened when the
    points scatter about the curve more than those intervals say (chi2_reduced on n - 1 dof;
    with one orifice the runs' interval alone). Orifices with D_o <= k d are skipped.
    """
    Do = np.asarray(orifice_diameter, dtype=float)
    W = np.asarray(mass_flow_rate, dtype=float)
    ci = np.asarray(mass_flow_rate_ci95, dtype=float)
    B = beverloo_mass_flow_rate(Do, 1.0, k, bulk_density, particle_diameter, g)
    good = np.isfinite(W) & (B > 0)
    if not good.any():
        raise ValueError("no orifice with a flow rate above k d: C cannot be fitted")
    B, W, ci = B[good], W[good], ci[good]
    if mass_flow_rate_dof is None:   # the runs' batch-means dof when known, else CI_DOF
        sig = np.asarray(sigma_from_ci95(ci, CI_DOF), dtype=float)
    else:
        dof = np.broadcast_to(np.asarray(mass_flow_rate_dof, dtype=float), Do.shape)[good]
        sig = np.array([c / t975(k_ if np.isfinite(k_) and k_ >= 1 else CI_DOF) for c, k_ in zip(ci, dof)])
    ok = np.isfinite(sig) & (sig > 0)
    sig[~ok] = np.median(sig[ok]) if ok.any() else 0.05 * W[~ok] + 1e-30
    w = 1.0 / sig ** 2
    sbb = float(np.sum(w * B * B))
    C = float(np.sum(w * B * W) / sbb)
    n = int(B.size)
    chi2r = float(np.sum(w * (W - C * B) ** 2) / (n - 1)) if n > 1 else float("nan")
    scale = max(1.0, chi2r) if math.isfinite(chi2r) else 1.0
    return dict(C=C, C_ci95=t975(None) * math.sqrt(scale / sbb), k=k, chi2_reduced=chi2r, n_points=n)

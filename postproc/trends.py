"""Trends across runs: does a quantity change with the flow rate?

The thesis' claims of this kind — "the shear band widens with flow rate", "fewer wall contacts
at higher flow rate", "mu_eff rises with flow rate" — are a slope of one per-run quantity
against another. Each run gives y_i with a 95 % half-width ci_i; the slope comes from the
weighted straight line

    y_i = a + b x_i,   weights 1 / sigma_i²,   sigma_i = ci_i / t_{0.975, dof_i}

(dof_i the run's interval dof where known, else CI_DOF). The covariance is scaled by
max(1, chi²_red): when the runs scatter more than their own intervals allow (a slow drift
the short window cannot see, or the straight line being only an approximation), the slope's
interval widens with the scatter instead of trusting the per-run intervals; it never narrows
below what the per-run intervals give. Half-width t_{0.975, n-2} sqrt(var b). A trend is
reported *distinguishable from zero* only when |b| exceeds that half-width, and the verdict
says "not distinguishable" otherwise: the noise of the points then can produce the slope.

x carries its own interval too (the flow rate is ±3–5 %); its effect is an attenuation of the
slope of order (ci_x / range of x)², a few per mille for a sweep spanning a factor of 4 in
W, and is not corrected.

Coverage of the slope interval, measured on 2000 synthetic six-run sweeps at the quick sweep's
flow rates (tests/test_postproc_trends.py): 99.6 % with correct per-run intervals (the rule is
conservative there: the scale never drops below 1 and t has n - 2 = 4 dof), 96.0 % when the
runs scatter twice their intervals, 97.9 % with errors AR(1)-correlated along the sweep
(rho = 0.5); a planted zero slope is called distinguishable in 0.4 % / 4.1 % of the sweeps.
The sharper rule max(1.96 sigma_b, t_4 sigma_b sqrt(chi²_red)) gave 93.1 % on the correlated
case and was not taken.
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Sequence

import numpy as np

from tubeflow.core.flowrate import CI_DOF
from tubeflow.core.stats import sigma_from_ci95, t975

#: per-run quantities whose trend with the flow rate the report gives: name -> (record path, unit)
TREND_QUANTITIES = {
    "shear_band_thickness_d": (("shear_band_thickness_d",), ("shear_band_thickness_d_ci95",), "d"),
    "janssen_mu_eff": (("janssen", "mu_eff"), ("janssen", "mu_eff_ci95"), "1"),
    "contacts_per_area": (("contacts", "contacts_per_area"), ("contacts", "contacts_per_area_ci95"), "m^-2"),
    "packing_fraction": (("packing_fraction",), ("packing_fraction_ci95",), "1"),
    "gaussian_r2": (("gaussian", "r2"), None, "1"),
}


def weighted_slope(x, y, y_ci95=None, y_dof=None) -> Dict[str, object]:
    """Slope b (and intercept a) of y = a + b x with the 95 % interval described in the module
    docstring. ``y_ci95`` None: unweighted, interval from the residual scatter alone.

    Returns slope, slope_ci95, intercept, intercept_ci95, n, dof, chi2_reduced, scale (the
    factor applied to the covariance, sqrt(max(1, chi2_red)) or the residual scale when
    unweighted), distinguishable (bool), verdict (text), x_min, x_max, change (b (x_max - x_min),
    the change across the sweep) and change_ci95.
    Raises ValueError for fewer than 3 finite points or all x equal.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"x and y differ in length ({x.size} vs {y.size})")
    good = np.isfinite(x) & np.isfinite(y)
    if y_ci95 is not None:
        ci = np.array(np.broadcast_to(np.asarray(y_ci95, dtype=float), x.shape))
        good &= np.isfinite(ci) & (ci > 0)
    n = int(good.sum())
    if n < 3:
        raise ValueError(f"a trend needs at least 3 runs with finite values, got {n}")
    xg, yg = x[good], y[good]
    if np.ptp(xg) <= 0:
        raise ValueError("a trend needs at least two different x values")
    if y_ci95 is not None:
        dof = None if y_dof is None else np.array(np.broadcast_to(np.asarray(y_dof, float), x.shape))[good]
        sig = np.array([sigma_from_ci95(c, CI_DOF if dof is None or not np.isfinite(dof[i]) else dof[i])
                        for i, c in enumerate(ci[good])])
        w = 1.0 / sig ** 2
    else:
        w = np.ones(n)
    A = np.column_stack([np.ones(n), xg])
    AtW = A.T * w
    cov = np.linalg.inv(AtW @ A)
    a, b = cov @ (AtW @ yg)
    resid = yg - (a + b * xg)
    dof_fit = n - 2
    chi2r = float(np.sum(w * resid ** 2) / dof_fit)
    scale2 = max(1.0, chi2r) if y_ci95 is not None else chi2r
    cov = cov * scale2
    t = t975(dof_fit)
    half_b = t * math.sqrt(cov[1, 1])
    half_a = t * math.sqrt(cov[0, 0])
    span = float(xg.max() - xg.min())
    dist = abs(b) > half_b
    verdict = ("rises" if b > 0 else "falls") if dist else "not distinguishable from zero"
    return dict(slope=float(b), slope_ci95=float(half_b), intercept=float(a), intercept_ci95=float(half_a), n=n,
                dof=dof_fit, chi2_reduced=chi2r if y_ci95 is not None else float("nan"), scale=math.sqrt(scale2),
                distinguishable=bool(dist), verdict=verdict, x_min=float(xg.min()), x_max=float(xg.max()),
                change=float(b * span), change_ci95=float(half_b * span))


def _get(rec: Dict, path: Optional[Sequence[str]]):
    if path is None:
        return None
    v = rec
    for k in path:
        if not isinstance(v, dict):
            return None
        v = v.get(k)
    return v if isinstance(v, (int, float)) and v is not None and math.isfinite(v) else None


def trends_vs_flow_rate(records: Sequence[Dict[str, object]], x_key: str = "mass_flow_rate") -> Dict[str, object]:
    """Slope of each :data:`TREND_QUANTITIES` entry against ``x_key`` over the run records
    (the report's per-run records, ok runs only), or the reason it was not computed."""
    out: Dict[str, object] = {}
    for name, (path, ci_path, unit) in TREND_QUANTITIES.items():
        rows = [(r.get(x_key), _get(r, path), _get(r, ci_path)) for r in records]
        rows = [(x, y, c) for x, y, c in rows if x is not None and y is not None and (ci_path is None or c is not None)]
        if len(rows) < 3:
            out[name] = dict(reason=f"{len(rows)} run(s) with {name} and its interval; a trend needs 3")
            continue
        x, y, c = (np.array(v, dtype=float) for v in zip(*rows))
        try:
            res = weighted_slope(x, y, None if ci_path is None else c)
        except ValueError as exc:
            out[name] = dict(reason=str(exc))
            continue
        res.update(unit=unit, x=x_key, per="kg/s" if x_key == "mass_flow_rate" else x_key)
        out[name] = res
    return out

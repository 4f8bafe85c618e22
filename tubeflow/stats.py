"""The one statistics module: what "95 %" means everywhere (core layer, no YADE).

Student-t quantiles, least-squares fits with 95 % intervals, R², uncertainty propagation,
batch means. The scenes (stopping rule, summaries), :mod:`postproc` (every fit and average),
the study and the calibration all take their intervals from here, so "the 95 % interval"
means one thing: a two-sided 95 % interval whose half-width is t_{0.975, dof} times the
standard error, with dof the degrees of freedom of that standard error (batches - 1 for batch
means, n - p for a fit). A half-width is turned back into a standard error only through
:func:`sigma_from_ci95` with the same dof. Fits go through :func:`fit_curve`: the half-width
t_{0.975, n-p} * sqrt(C_jj) from the parameter covariance C of the (weighted) nonlinear
least-squares fit, scaled by the reduced chi-square (``absolute_sigma=False``) unless the
caller says the weights are absolute.
"""
from __future__ import annotations

import math
import warnings
from typing import Callable, Dict, Optional, Sequence

import numpy as np

#: two-sided 95 % quantile of the standard normal (for dof -> infinity only)
Z975 = 1.959963984540054


def t975(dof) -> float:
    """Two-sided 95 % Student-t quantile t_{0.975, dof}; ``dof=None`` or inf gives the normal's."""
    if dof is None or dof == math.inf:
        return Z975
    if dof < 1:
        raise ValueError(f"t975: degrees of freedom {dof} must be >= 1")
    from scipy.stats import t as student_t
    return float(student_t.ppf(0.975, dof))


def sigma_from_ci95(ci95, dof=None):
    """Standard error behind a 95 % half-width made with ``dof`` degrees of freedom
    (the inverse of half-width = t_{0.975, dof} * sigma); works on arrays."""
    return np.asarray(ci95, dtype=float) / t975(dof) if np.ndim(ci95) else float(ci95) / t975(dof)


def r_squared(y: Sequence[float], y_fit: Sequence[float]) -> float:
    """Coefficient of determination R² = 1 - SS_res / SS_tot (unweighted)."""
    y = np.asarray(y, dtype=float)
    y_fit = np.asarray(y_fit, dtype=float)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    ss_res = float(np.sum((y - y_fit) ** 2))
    return 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")


def clean_sigma(sigma: Optional[Sequence[float]], n: int) -> Optional[np.ndarray]:
    """Usable 1-sigma weights: non-finite or non-positive entries get the median of the
    others; ``None`` if no entry is usable (unweighted fit)."""
    if sigma is None:
        return None
    s = np.array(np.broadcast_to(np.asarray(sigma, dtype=float), (n,)))
    good = np.isfinite(s) & (s > 0)
    if not good.any():
        return None
    s[~good] = float(np.median(s[good]))
    return s


def fit_curve(func: Callable, x, y, p0: Sequence[float], sigma=None, bounds=(-np.inf, np.inf),
              absolute_sigma: bool = False, names: Optional[Sequence[str]] = None,
              maxfev: int = 20000) -> Dict[str, object]:
    """Nonlinear least squares ``y ≈ func(x, *p)`` with 95 % parameter intervals.

    Returns ``params`` (dict name -> value), ``ci95`` (dict name -> half-width, NaN when the
    covariance is undefined, e.g. as many points as parameters), ``cov`` (array), ``dof``,
    ``r2`` (unweighted), ``chi2_reduced`` (with the weights, NaN if unweighted), ``popt``.
    Raises ValueError when the fit does not converge or there are fewer points than parameters.
    """
    from scipy.optimize import OptimizeWarning, curve_fit

    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n, p = y.size, len(p0)
    names = list(names or [f"p{i}" for i in range(p)])
    if n < p:
        raise ValueError(f"fit needs at least {p} points for {p} parameters, got {n}")
    s = clean_sigma(sigma, n)
    try:
        with warnings.catch_warnings():  # an undefined covariance is reported as NaN intervals
            warnings.simplefilter("ignore", OptimizeWarning)
            popt, pcov = curve_fit(func, x, y, p0=p0, sigma=s, absolute_sigma=absolute_sigma and s is not None,
                                   bounds=bounds, maxfev=maxfev)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"fit did not converge: {exc}") from None
    dof = n - p
    y_fit = func(x, *popt)
    resid = y - y_fit
    chi2r = float(np.sum((resid / s) ** 2) / dof) if (s is not None and dof > 0) else float("nan")
    if dof > 0 and np.all(np.isfinite(pcov)):
        half = t975(dof) * np.sqrt(np.clip(np.diag(pcov), 0, None))
    else:
        half = np.full(p, np.nan)
        pcov = np.full((p, p), np.nan)
    return dict(params=dict(zip(names, map(float, popt))), ci95=dict(zip(names, map(float, half))),
                cov=pcov, dof=dof, r2=r_squared(y, y_fit), chi2_reduced=chi2r, popt=popt,
                residuals=resid)


def linear_fit(x, y, sigma=None) -> Dict[str, object]:
    """Straight line y = intercept + slope x with 95 % intervals (see :func:`fit_curve`)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.size < 3:
        raise ValueError(f"linear fit needs at least 3 points, got {x.size}")
    slope0, icpt0 = np.polyfit(x, y, 1)
    return fit_curve(lambda xx, a, b: a + b * xx, x, y, p0=[icpt0, slope0], sigma=sigma,
                     names=["intercept", "slope"])


def propagate(func: Callable, popt: Sequence[float], cov, n_draws: int = 4000, seed: int = 12345):
    """Value and 95 % half-width of ``func(p)`` by Monte Carlo over the fit's normal
    parameter distribution N(popt, cov); half-width = (q97.5 - q2.5) / 2 of the draws.

    Returns (value at popt, half-width); the half-width is NaN if cov is undefined.
    """
    popt = np.asarray(popt, dtype=float)
    value = float(func(popt))
    cov = np.asarray(cov, dtype=float)
    if not np.all(np.isfinite(cov)):
        return value, float("nan")
    rng = np.random.default_rng(seed)
    draws = rng.multivariate_normal(popt, cov, size=n_draws, check_valid="ignore")
    vals = np.array([func(d) for d in draws], dtype=float)
    vals = vals[np.isfinite(vals)]
    if vals.size < n_draws // 2:
        return value, float("nan")
    lo, hi = np.percentile(vals, [2.5, 97.5])
    return value, float(0.5 * (hi - lo))


def mean_ci95(values: Sequence[float]) -> Dict[str, float]:
    """Mean, sample standard deviation and Student-t 95 % half-width of the mean of
    (assumed independent) values, e.g. batch means."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return dict(mean=float("nan"), std=float("nan"), ci95=float("nan"), n=0)
    if v.size == 1:
        return dict(mean=float(v[0]), std=float("nan"), ci95=float("nan"), n=1)
    sd = float(v.std(ddof=1))
    return dict(mean=float(v.mean()), std=sd, ci95=t975(v.size - 1) * sd / math.sqrt(v.size), n=int(v.size))


def batch_indices(n: int, n_batches: int):
    """Split ``range(n)`` into ``n_batches`` contiguous index blocks of near-equal length."""
    n_batches = max(1, min(int(n_batches), int(n)))
    return np.array_split(np.arange(n), n_batches)


def time_average(values, n_batches: int = 10) -> Dict[str, np.ndarray]:
    """Time average of a sampled series (first axis = time) with a batch-means 95 % interval.

    The samples are correlated in time, so the interval comes from the means of
    ``n_batches`` contiguous batches: t_{0.975, nb-1} * sd(batch means) / sqrt(nb).
    Returns arrays ``mean``, ``std`` (of the samples), ``ci95``, ``min``, ``max``.
    """
    a = np.asarray(values, dtype=float)
    if a.shape[0] == 0:
        raise ValueError("time_average: no samples")
    with warnings.catch_warnings():  # all-NaN columns give NaN, which is what we want
        warnings.simplefilter("ignore", RuntimeWarning)
        return _time_average(a, n_batches)


def _time_average(a: np.ndarray, n_batches: int) -> Dict[str, np.ndarray]:
    mean = np.nanmean(a, axis=0)
    blocks = [np.nanmean(a[idx], axis=0) for idx in batch_indices(a.shape[0], n_batches)]
    nb = len(blocks)
    if nb >= 2:
        ci = t975(nb - 1) * np.std(np.array(blocks), axis=0, ddof=1) / math.sqrt(nb)
    else:
        ci = np.full(np.shape(mean), np.nan)
    return dict(mean=mean, std=np.nanstd(a, axis=0, ddof=1) if a.shape[0] > 1 else np.full(np.shape(mean), np.nan),
                ci95=ci, min=np.nanmin(a, axis=0), max=np.nanmax(a, axis=0), n_samples=a.shape[0])

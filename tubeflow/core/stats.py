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

import functools
import math
import warnings
from typing import Callable, Dict, Iterable, Optional, Sequence

import numpy as np

#: two-sided 95 % quantile of the standard normal (for dof -> infinity only)
Z975 = 1.959963984540054


def t975(dof) -> float:
    """Two-sided 95 % Student-t quantile t_{0.975, dof}; ``dof=None`` or inf gives the normal's."""
    if dof is None or dof == math.inf:
        return Z975
    if dof < 1:
        raise ValueError(f"t975: degrees of freedom {dof} must be >= 1")
    return t_quantile(0.975, float(dof))


@functools.lru_cache(maxsize=4096)
def t_quantile(p: float, dof: float) -> float:
    """Student-t quantile t_{p, dof} (cached: the tests and the detector ask for few values).
    ``dof`` = inf gives the normal quantile."""
    from scipy.stats import norm, t as student_t
    if dof == math.inf:
        return float(norm.ppf(p))
    return float(student_t.ppf(p, dof))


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


def best_of_starts(fit_one: Callable[[object], Dict[str, object]], starts: Iterable[object],
                   sigma: Optional[np.ndarray] = None, what: str = "fit") -> Dict[str, object]:
    """The :func:`fit_curve` result with the least residual sum of squares over several starting
    points (a multi-start least-squares fit). ``fit_one(start)`` returns a fit or raises
    ValueError (that start is skipped); the cost is sum((residual / sigma)²) with ``sigma`` when
    every value is finite and positive, else the plain sum of squared residuals. Raises
    ValueError naming ``what`` when no start converges."""
    best = None
    w = 1.0 if sigma is None or not np.all(np.isfinite(sigma) & (np.asarray(sigma) > 0)) else sigma
    for start in starts:
        try:
            f = fit_one(start)
        except ValueError:
            continue
        cost = float(np.sum((f["residuals"] / w) ** 2))
        if best is None or cost < best[0]:
            best = (cost, f)
    if best is None:
        raise ValueError(f"{what} did not converge")
    return best[1]


def fit_curve(func: Callable, x, y, p0: Sequence[float], sigma=None, bounds=(-np.inf, np.inf),
              absolute_sigma: bool = False, names: Optional[Sequence[str]] = None,
              maxfev: int = 20000, jac: Optional[Callable] = None) -> Dict[str, object]:
    """Nonlinear least squares ``y ≈ func(x, *p)`` with 95 % parameter intervals.

    Returns ``params`` (dict name -> value), ``ci95`` (dict name -> half-width, NaN when the
    covariance is undefined, e.g. as many points as parameters), ``cov`` (array), ``dof``,
    ``r2`` (unweighted), ``chi2_reduced`` (with the weights, NaN if unweighted), ``popt``.
    ``jac(x, *p)`` (n, p): the model's Jacobian, if known (faster, same result).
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
            kw = dict(jac=jac) if jac is not None else {}
            popt, pcov = curve_fit(func, x, y, p0=p0, sigma=s, absolute_sigma=absolute_sigma and s is not None,
                                   bounds=bounds, maxfev=maxfev, **kw)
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


def paule_mandel_scatter(chi2_reduced_at: Callable[[float], float], rel_tol: float = 1e-4,
                         tau_max: float = 100.0) -> float:
    """The extra scatter tau >= 0 that makes a weighted fit's reduced chi-square 1 (Paule and
    Mandel's estimator of the between-point variance, as in random-effects meta-analysis).

    ``chi2_reduced_at(tau)``: the reduced chi-square of the fit refitted with each point's
    sigma_i² + (tau s_i)² (the caller chooses the scale s_i, e.g. the value itself for a relative
    scatter). It falls as tau grows (every sigma grows, so the minimum over the parameters does
    too), so bisection finds the root. Returns 0 when the fit is already consistent with its
    stated sigmas (chi2_red(0) <= 1); ``rel_tol`` is the relative precision of tau.
    """
    if not chi2_reduced_at(0.0) > 1.0:
        return 0.0
    hi = 1e-3
    while chi2_reduced_at(hi) > 1.0:
        hi *= 2.0
        if hi > tau_max:
            raise ValueError(f"paule_mandel_scatter: reduced chi-square still > 1 at tau = {tau_max:g}")
    lo = 0.0 if hi <= 1e-3 else hi / 2.0
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        if chi2_reduced_at(mid) > 1.0:
            lo = mid
        else:
            hi = mid
    return hi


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


# ------------------------------------------------------------------------------------------
# correlation time and the batch length of batch means
# ------------------------------------------------------------------------------------------
#: batch-means plan defaults: batch length >= BATCH_TAU_FACTOR x tau_int, between
#: MIN_BATCHES and MAX_BATCHES batches (so the half-width has 9..19 degrees of freedom)
BATCH_TAU_FACTOR = 5.0
MIN_BATCHES = 10
MAX_BATCHES = 20


def autocorrelation(x, max_lag: Optional[int] = None) -> np.ndarray:
    """Sample autocorrelation rho(k), k = 0..max_lag, of a 1-D series (FFT; the usual biased
    estimator gamma(k) = (1/n) sum_i (x_i - xbar)(x_{i+k} - xbar), rho = gamma / gamma(0)).
    A constant series gives rho = [1, 0, 0, ...]."""
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    n = a.size
    max_lag = n - 1 if max_lag is None else int(min(max_lag, n - 1))
    if n < 2:
        return np.ones(1)
    d = a - a.mean()
    nfft = 1 << int(math.ceil(math.log2(2 * n)))
    f = np.fft.rfft(d, nfft)
    acov = np.fft.irfft(f * np.conj(f), nfft)[: max_lag + 1] / n
    if not acov[0] > 0:
        out = np.zeros(max_lag + 1)
        out[0] = 1.0
        return out
    return acov / acov[0]


def integrated_autocorrelation_time(x, c: float = 5.0, min_window: int = 0,
                                    max_window: Optional[int] = None) -> Dict[str, float]:
    """Integrated autocorrelation time of a series, in samples (Sokal's automatic window).

        tau_int(M) = 1 + 2 sum_{k=1}^{M} rho(k),   M = the smallest lag with M >= c tau_int(M)

    (and M >= ``min_window``, M <= ``max_window``, default n/4). The variance of the mean of
    n samples is then gamma(0) tau_int / n: tau_int = 1 for independent samples, < 1 for
    anti-correlated (more regular than random) ones, > 1 for positively correlated ones.
    Returns ``tau_int`` (samples, >= 1/n), ``window`` M, ``n``.
    """
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    n = a.size
    if n < 4:
        return dict(tau_int=1.0, window=0, n=int(n))
    max_window = int(max(1, min(n // 4 if max_window is None else max_window, n - 1)))
    rho = autocorrelation(a, max_window)
    tau = 1.0 + 2.0 * np.cumsum(rho[1:])          # tau[M - 1] = tau_int(M)
    lags = np.arange(1, rho.size)
    ok = (lags >= c * tau) & (lags >= min_window)
    m = int(lags[np.argmax(ok)]) if ok.any() else int(lags[-1])
    return dict(tau_int=float(max(tau[m - 1], 1.0 / n)), window=m, n=int(n))


def batch_plan(n: int, tau_int: float, min_length: float = 1.0, factor: float = BATCH_TAU_FACTOR,
               min_batches: int = MIN_BATCHES, max_batches: int = MAX_BATCHES) -> Dict[str, object]:
    """Number and length of equal batches for batch means over ``n`` samples (or fine bins)
    whose integrated autocorrelation time is ``tau_int`` samples.

    Rule: the wanted batch length is b* = max(factor * max(tau_int, 1), min_length) samples
    (batch means of batches >= 5 tau_int long are nearly independent: the relative bias of
    the batch-means variance is of order tau/b); the number of batches is
    n_b = clip(floor(n / b*), min_batches, max_batches), and the batches are then
    n / n_b samples long (the whole series is used). With fewer than min_batches * b*
    samples the batches are shorter than wanted: ``short_batches`` is True and the interval
    is less trustworthy (it is still made, with n_b - 1 dof). Returns ``n_batches``,
    ``batch_length`` (samples, may be fractional), ``wanted_length``, ``short_batches``,
    ``dof`` (= n_batches - 1).
    """
    if n < 2:
        raise ValueError(f"batch_plan: {n} samples, need at least 2")
    t = float(tau_int) if np.isfinite(tau_int) else 1.0
    wanted = max(factor * max(t, 1.0), float(min_length), 1.0)
    nb = int(math.floor(n / wanted))
    short = nb < min_batches
    nb = int(min(max(nb, min_batches), max_batches, n))
    nb = max(nb, 2)
    return dict(n_batches=nb, batch_length=n / nb, wanted_length=wanted, short_batches=bool(short), dof=nb - 1)


def batch_means_ci95(values, n_batches: Optional[int] = None, tau_int: Optional[float] = None,
                     **plan_kwargs) -> Dict[str, object]:
    """Mean of a correlated series (first axis = time) with a batch-means 95 % half-width,
    the batch count from :func:`batch_plan` (tau_int measured by
    :func:`integrated_autocorrelation_time` unless given; for a 2-D series the largest over
    the columns) or fixed by ``n_batches``. Batches are contiguous and of near-equal length;
    half-width = t_{0.975, n_b - 1} sd(batch means) / sqrt(n_b).
    Returns ``mean``, ``ci95``, ``batch_means`` (n_b, ...), ``n_batches``, ``dof``, ``tau_int``."""
    a = np.asarray(values, dtype=float)
    if a.shape[0] < 2:
        raise ValueError("batch_means_ci95: need at least 2 samples")
    if tau_int is None:
        cols = a.reshape(a.shape[0], -1)
        taus = [integrated_autocorrelation_time(cols[:, j])["tau_int"] for j in range(cols.shape[1])
                if np.isfinite(cols[:, j]).sum() >= 4]
        tau_int = max(taus) if taus else 1.0
    if n_batches is None:
        plan = batch_plan(a.shape[0], tau_int, **plan_kwargs)
    else:
        nb = max(2, min(int(n_batches), a.shape[0]))
        plan = dict(n_batches=nb, batch_length=a.shape[0] / nb, dof=nb - 1, short_batches=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        blocks = np.array([np.nanmean(a[idx], axis=0) for idx in batch_indices(a.shape[0], plan["n_batches"])])
        nb = plan["n_batches"]
        ci = t975(nb - 1) * np.std(blocks, axis=0, ddof=1) / math.sqrt(nb)
        mean = np.nanmean(a, axis=0)
    return dict(mean=mean, ci95=ci, batch_means=blocks, n_batches=nb, dof=nb - 1, tau_int=float(tau_int),
                batch_length=plan["batch_length"], short_batches=plan["short_batches"])


def pooled_replicates(values: Sequence[float], ci95: Sequence[float], dofs: Optional[Sequence[float]] = None,
                      tau_bound_level: float = 0.8) -> Dict[str, float]:
    """Mean of replicate runs of one configuration (seeds), each with its own 95 % half-width,
    under the random-effects model v_i = mu + s_i + e_i (s_i: the seed's effect, variance
    tau^2; e_i: the run's own error, standard error se_i = half-width / t_{0.975, dof_i}).

    * consistency: Q = sum ((v_i - mean) / se_i)^2 against chi^2_{n-1} (``p_consistent``);
    * seed variance, method of moments: tau^2 = max(0, s^2 - mean(se_i^2)) (s: sample sd);
    * its upper bound at ``tau_bound_level`` (one-sided): tau_up^2 = max(0, (n-1) s^2 /
      chi^2_{1-level, n-1} - mean(se_i^2)): what a *single-seed* run carries beyond its own
      interval (:func:`relative_difference`'s ``extra_sd``). A plug-in of tau itself
      under-covers when a real seed effect is estimated from few seeds (3 seeds, tau = 2 se:
      91 %); the bound keeps the coverage >= 95 % for tau = 0 .. 3 se (tests/test_coverage_study.py);
    * interval of the (unweighted) mean: the larger of the runs' own errors,
      1.96 sqrt(sum se_i^2) / n, and the seed scatter, t_{0.975, n-1} s / sqrt(n).
    Returns mean, ci95, tau, tau_upper, q, p_consistent, n, se_run (rms of the se_i)."""
    from scipy.stats import chi2
    v = np.asarray(values, dtype=float)
    h = np.asarray(ci95, dtype=float)
    if v.size != h.size or v.size < 2:
        raise ValueError(f"pooled_replicates: need >= 2 values with one half-width each (got {v.size}, {h.size})")
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(h)) and np.all(h > 0)):
        raise ValueError(f"pooled_replicates: values {v.tolist()} / half-widths {h.tolist()} must be finite, widths > 0")
    if not 0 < tau_bound_level < 1:
        raise ValueError(f"pooled_replicates: tau_bound_level = {tau_bound_level!r}, allowed (0, 1)")
    se = np.array([sigma_from_ci95(hi, None if dofs is None else dofs[i]) for i, hi in enumerate(h)])
    n = v.size
    m = float(v.mean())
    s2 = float(v.var(ddof=1))
    mse = float(np.mean(se ** 2))
    q = float(np.sum(((v - m) / se) ** 2))
    tau2 = max(0.0, s2 - mse)
    tau2_up = max(0.0, (n - 1) * s2 / float(chi2.ppf(1.0 - tau_bound_level, n - 1)) - mse)
    half = max(Z975 * math.sqrt(float(np.sum(se ** 2))) / n, t975(n - 1) * math.sqrt(s2 / n))
    return dict(mean=m, ci95=float(half), tau=math.sqrt(tau2), tau_upper=math.sqrt(tau2_up), q=q,
                p_consistent=float(chi2.sf(q, n - 1)), n=int(n), se_run=float(math.sqrt(mse)))


def log_ratio_term(numerator: Sequence[Optional[float]], denominator: Sequence[Optional[float]],
                   extra_log_ses: Sequence[float] = (), missing_dof: Optional[float] = None
                   ) -> Optional[Dict[str, float]]:
    """One orifice's term of :func:`paired_log_ratio`: y = log(a / b) of two independent
    estimates, each given as (value, 95 % half-width, dof), with

        s_x = h_x / (t_{0.975, nu_x} x)        (relative standard error of x = a, b),
        s_y² = s_a² + s_b² + sum e_j²           (``extra_log_ses`` e_j: further independent terms
                                                 of y, e.g. packing fractions, with large dof),
        nu_y = s_y⁴ / (s_a⁴ / nu_a + s_b⁴ / nu_b)   (Welch-Satterthwaite; the extra terms count
                                                 as infinitely many dof).

    A dof that is missing or < 1 is ``missing_dof`` (None: the normal quantile and infinite dof).
    Returns dict(y, se, dof), or None when either value is not > 0 or either half-width is not
    finite and > 0 (nothing to pair)."""
    rel, inv = [], 0.0
    for value, ci95, dof in (tuple(numerator), tuple(denominator)):
        if value is None or ci95 is None or not (math.isfinite(value) and math.isfinite(ci95)) \
                or value <= 0 or ci95 <= 0:
            return None
        nu = dof if dof is not None and math.isfinite(dof) and dof >= 1 else missing_dof
        s = ci95 / t975(nu) / value
        rel.append(s)
        inv += s ** 4 / nu if nu is not None and math.isfinite(nu) else 0.0
    se = math.sqrt(sum(s * s for s in rel) + sum(e * e for e in extra_log_ses))
    return dict(y=math.log(numerator[0] / denominator[0]), se=se, dof=se ** 4 / inv if inv > 0 else math.inf)


def paired_log_ratio(log_ratios: Sequence[float], log_ses: Sequence[float],
                     single_dofs: Optional[Sequence[float]] = None, fill_sd_rel: Optional[float] = None,
                     fill_dof: int = 0) -> Dict[str, float]:
    """One ratio from paired per-orifice log ratios y_i = log(a_i / b_i), each with its standard
    error s_i (random-effects, modified Knapp-Hartung):

        y = sum w_i y_i / sum w_i,  w_i = 1 / s_i²,  Q = sum w_i (y_i - y)²,
        h_KH = t_{0.975, n-1} sqrt(max(1, Q / (n - 1)) / sum w_i)       (n >= 2)
        h_KH = t_{0.975, nu_1} s_1                                        (n = 1, nu_1 = ``single_dofs[0]``)

    It holds when the effect itself differs between orifices. Each group being one fill, a fill's
    offset shifts all of a group's orifices alike, which Q cannot see: with ``fill_sd_rel``
    (relative sd of one run between fills, ``fill_dof`` dof) the half-width of y is
    sqrt(h_KH² + (t_{0.975, fill_dof} sqrt(2) fill_sd_rel)²). Returns value = exp(y), ci95 =
    value x half-width (delta method), ci95_orifices, ci95_fills, heterogeneity_q, n
    (coverage: tests/test_thesis.py, planted equal and orifice-dependent ratios)."""
    y = np.asarray(log_ratios, dtype=float)
    se = np.asarray(log_ses, dtype=float)
    n = int(y.size)
    if n < 1 or se.size != n or not (np.all(np.isfinite(y)) and np.all(np.isfinite(se)) and np.all(se > 0)):
        raise ValueError(f"paired_log_ratio: need >= 1 finite log ratio with a standard error > 0 each "
                         f"(got {y.tolist()} / {se.tolist()})")
    w = 1.0 / se ** 2
    mean = float(np.sum(w * y) / np.sum(w))
    q = float(np.sum(w * (y - mean) ** 2))
    if n >= 2:
        half_kh = t975(n - 1) * math.sqrt(max(1.0, q / (n - 1)) / float(np.sum(w)))
    else:
        half_kh = t975(single_dofs[0] if single_dofs is not None else None) * float(se[0])
    half_fill = t975(fill_dof) * math.sqrt(2.0) * fill_sd_rel if fill_sd_rel and fill_dof >= 1 else 0.0
    value = math.exp(mean)
    return dict(value=value, ci95=value * math.hypot(half_kh, half_fill), ci95_orifices=value * half_kh,
                ci95_fills=value * half_fill, heterogeneity_q=q, n=n)


def relative_difference(value: float, ci95: float, reference: float, reference_ci95: float,
                        extra_sd: float = 0.0) -> Dict[str, float]:
    """Relative difference r = value / reference - 1 of two independent estimates with their 95 %
    half-widths, and its 95 % half-width by the delta method:
        half_r = 1.96 (value / reference) sqrt((se / value)^2 + (se_ref / reference)^2),
    se = sqrt((ci95 / 1.96)^2 + extra_sd^2) (``extra_sd``: a seed standard deviation that a
    single-seed value carries beyond its own interval, :func:`pooled_replicates`' tau_upper).
    ``distinguishable``: the interval excludes 0. Coverage tested in tests/test_coverage_study.py."""
    for name, x in (("value", value), ("ci95", ci95), ("reference", reference), ("reference_ci95", reference_ci95)):
        if x is None or not math.isfinite(float(x)):
            raise ValueError(f"relative_difference: {name} = {x!r} must be finite")
    if reference == 0:
        raise ValueError("relative_difference: reference = 0 has no relative difference")
    se = math.sqrt((ci95 / Z975) ** 2 + extra_sd ** 2)
    se_ref = reference_ci95 / Z975
    ratio = value / reference
    if value == 0:
        half = Z975 * abs(se / reference)
    else:
        half = Z975 * abs(ratio) * math.sqrt((se / value) ** 2 + (se_ref / reference) ** 2)
    r = ratio - 1.0
    return dict(difference=float(r), ci95=float(half), distinguishable=bool(abs(r) > half))


def one_way_pool(groups: Dict[object, Sequence[float]]) -> Dict[str, object]:
    """Seed replicates of several configurations (one-way random-effects layout): the pooled
    within-group variance s_p^2 = sum_g (n_g - 1) s_g^2 / sum_g (n_g - 1) over the groups with
    >= 2 values, dof = sum_g (n_g - 1). It holds the seed effect and each run's own error
    together, assuming both are alike across configurations (the usual one-way ANOVA
    assumption); a configuration's mean then has standard error s_p / sqrt(n_g), a single run
    s_p. Returns s2 (NaN without replicates), dof, means {g: mean}, counts {g: n}."""
    means, counts, ss, dof = {}, {}, 0.0, 0
    for g, vals in groups.items():
        v = np.asarray([x for x in vals if x is not None and math.isfinite(float(x))], dtype=float)
        if v.size == 0:
            continue
        means[g], counts[g] = float(v.mean()), int(v.size)
        if v.size >= 2:
            ss += float(np.sum((v - v.mean()) ** 2))
            dof += v.size - 1
    return dict(s2=ss / dof if dof else float("nan"), dof=int(dof), means=means, counts=counts)


def group_relative_difference(pool: Dict[str, object], group, reference) -> Dict[str, float]:
    """Relative difference mean_group / mean_reference - 1 of two configurations of a
    :func:`one_way_pool`, with the 95 % half-width t_{0.975, dof} (m_g / m_r)
    sqrt(s_p^2 / (n_g m_g^2) + s_p^2 / (n_r m_r^2)) (delta method); ``distinguishable`` when the
    interval excludes 0. Coverage tested in tests/test_coverage_study.py."""
    if pool["dof"] < 1 or not math.isfinite(pool["s2"]):
        raise ValueError("group_relative_difference: no replicated configuration to pool the seed variance from")
    for g in (group, reference):
        if g not in pool["means"]:
            raise ValueError(f"group_relative_difference: configuration {g!r} has no value")
    mg, mr = pool["means"][group], pool["means"][reference]
    ng, nr = pool["counts"][group], pool["counts"][reference]
    if mr == 0 or mg == 0:
        raise ValueError("group_relative_difference: a mean of 0 has no relative difference")
    ratio = mg / mr
    half = t975(pool["dof"]) * abs(ratio) * math.sqrt(pool["s2"] / (ng * mg * mg) + pool["s2"] / (nr * mr * mr))
    return dict(difference=float(ratio - 1.0), ci95=float(half), distinguishable=bool(abs(ratio - 1.0) > half),
                n_group=ng, n_reference=nr, dof=pool["dof"])

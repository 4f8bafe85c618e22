"""The steady mass flow rate of a discharge from its orifice crossings (core layer, no YADE).

The discharge scene (stopping rule, ``summary.json``) and :mod:`postproc` (report) both call
this module, so the scene and the report use one definition of "the flow rate".

Method
------
1. Discharged mass M(t) is the cumulative sum of crossing masses (orifice plane, downward).
2. Steady window [t0, t1] (:func:`detect_steady_window`, details in :func:`steady_window_bins`):
   the crossings are binned; only the outer thirds of the record may be trimmed (start-up
   transient, funnel running dry, late clog); a group of 1..3 adjacent bins is flagged when
   it deviates from the plateau beyond a Bonferroni/Student-t threshold whose spread is the
   measured Fano factor of the counts over that many bins (so bursty, correlated flows are
   not cut for their own fluctuations). False-cut rate on stationary records <= 5 %.
3. Rate and interval from one estimator, batch means (:func:`flow_rate_batches`): the window
   is cut into n_b equal batches, W = mass in the window / its duration = mean of the batch
   rates, half-width t_{0.975, n_b - 1} sd(batch rates) / sqrt(n_b). The batch length is
   >= 5 integrated autocorrelation times of the crossing counts, measured on every time scale
   (:func:`multilevel_correlation_time`), and >= 25 crossings, with 5 <= n_b <= 20, so the
   half-width has 4..19 dof (reported as ``dof``; use it with
   :func:`tubeflow.core.stats.sigma_from_ci95`). When even 5 batches are shorter than wanted,
   ``short_batches`` says so: the window is too short for the flow's correlation time. The
   least-squares slope of M(t) is kept as ``slope_rate`` for comparison only.
4. Stopping on a target precision (:class:`StoppingRule`): a stricter internal target and a
   widened reported interval keep the reported intervals honest although the stop depends
   on the data; the rule never stops on short batches.
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from tubeflow.core.stats import (BATCH_TAU_FACTOR, MAX_BATCHES, MIN_BATCHES, batch_plan, integrated_autocorrelation_time,
                    t_quantile)
from tubeflow.core.stats import t975 as _t975

#: the fixed batch count of :func:`batch_means` when asked for one (old default)
N_BATCHES = 10
#: dof of a flow-rate half-width whose dof was not recorded (e.g. a summary.json written
#: before ``mass_flow_rate_dof`` existed): the smallest the automatic rule uses
#: (MIN_BATCHES - 1); callers that know the dof (``mass_flow_rate_dof``) must use it
CI_DOF = MIN_BATCHES - 1
#: fine bins for the correlation time hold about this many crossings
FINE_BIN_CROSSINGS = 10.0
#: the flow rate's batch count may drop to this when the measured correlation time asks for long
#: batches: with a slow fluctuation (correlation time 1-4 % of the window) five long batches
#: cover better than ten short ones (synthetic, tests/test_coverage_flowrate.py)
FLOW_MIN_BATCHES = 5
#: coarse levels of the multi-level correlation time hold at least this many bins
LEVEL_MIN_BINS = 64
#: a coarse level counts only when its bins are clearly correlated (tau_int above this)
LEVEL_TAU_THRESHOLD = 1.5
#: a batch holds at least this many crossings on average
MIN_BATCH_CROSSINGS = 25.0


def cumulative_mass(times: Sequence[float], masses: Sequence[float]) -> Tuple[np.ndarray, np.ndarray]:
    """Sorted crossing times and the discharged mass M(t_i) after each crossing (kg)."""
    t = np.asarray(times, dtype=float)
    m = np.broadcast_to(np.asarray(masses, dtype=float), t.shape)
    order = np.argsort(t, kind="stable")
    return t[order], np.cumsum(m[order])


def _window_fano(t_sorted: np.ndarray, a: float, b: float, length: float, n_shift: int = 8):
    """Fano factor F = var/mean of the crossing counts in windows of ``length`` (s) inside [a, b),
    all window positions a step length / (k n_shift) apart (overlapping windows), and the
    effective degrees of freedom of that variance, 1.5 (n - 1) with n = (b - a) / length
    non-overlapping windows (the overlapping-batch variance). None if [a, b) is shorter than 2 windows."""
    if b - a < 2.0 * length:
        return None, 0.0
    step = length / n_shift
    starts = a + step * np.arange(int(math.floor((b - a - length) / step)) + 1)
    c = np.searchsorted(t_sorted, starts + length) - np.searchsorted(t_sorted, starts)
    mean = float(c.mean())
    fano = float(c.var() / mean) if mean > 0 else 1.0
    return fano, max(1.5 * ((b - a) / length - 1.0), 1.0)


def _long_run_fano(t_sorted: np.ndarray, a: float, b: float, fine_crossings: float = FINE_BIN_CROSSINGS) -> float:
    """Long-run Fano factor of the crossings in [a, b): var/mean of fine-bin counts times their
    integrated autocorrelation time (the variance of a long count is mean x this)."""
    n = int(np.searchsorted(t_sorted, b) - np.searchsorted(t_sorted, a))
    n_fine = int(min(4096, max(16, n // max(fine_crossings, 1.0))))
    if n < 32:
        return 1.0
    edges = a + (b - a) * np.arange(n_fine + 1) / n_fine
    c = np.diff(np.searchsorted(t_sorted, edges)).astype(float)
    return float(c.var(ddof=1) / max(c.mean(), 1e-12) * integrated_autocorrelation_time(c)["tau_int"])


def multilevel_correlation_time(counts: np.ndarray, delta: float, min_bins: int = LEVEL_MIN_BINS,
                                threshold: float = LEVEL_TAU_THRESHOLD) -> Dict[str, object]:
    """Correlation time (s) of a crossing-count series of bin width ``delta``, seen on every scale.

    Sokal's automatic window on the fine counts stops where the autocorrelation first looks
    small; a slow fluctuation (a weak correlation lasting hundreds of fine bins: measured in a
    recirculating discharge, ``drivers.window_study``) is then missed. So the counts are summed
    pairwise into coarser levels k (bins of 2^k delta) while a level keeps >= ``min_bins`` bins,
    Sokal's tau_int^(k) is measured on each, and

        correlation_time = max(tau_int^(0) delta, max_k {tau_int^(k) 2^k delta : tau_int^(k) > threshold})

    (a level whose bins are not clearly correlated adds nothing, so an uncorrelated stream keeps
    its fine-level value: tau_int^(k) must also exceed 1 by 3 of its standard deviations,
    sqrt(2 (2M + 1) / n_k) with M Sokal's window and n_k the level's bin count). Returns ``correlation_time``, ``tau_int_bins`` (= correlation_time /
    delta, in fine bins), ``level`` (the level that set it) and ``levels`` (tau_int per level).
    """
    c = np.asarray(counts, dtype=float)
    tau0 = integrated_autocorrelation_time(c)["tau_int"] if c.size else 1.0
    best, level, levels = tau0 * delta, 0, [float(tau0)]
    k, ck = 0, c
    while ck.size // 2 >= min_bins:
        k += 1
        ck = ck[: ck.size // 2 * 2].reshape(-1, 2).sum(axis=1)
        r = integrated_autocorrelation_time(ck)
        tk = r["tau_int"]
        levels.append(float(tk))
        # Sokal: var(tau_hat) ~ 2 (2M + 1) / n tau^2; a level counts when tau_int is 3 sd above 1
        significant = max(threshold, 1.0 + 3.0 * math.sqrt(2.0 * (2 * r["window"] + 1) / ck.size))
        if tk > significant and tk * delta * 2 ** k > best:
            best, level = tk * delta * 2 ** k, k
    return dict(correlation_time=float(best), tau_int_bins=float(best / delta), level=level, levels=levels)


def _crossing_bins(times, masses, t_start: float, t_end: Optional[float], min_per_bin: float):
    """The crossings sorted by time and their mass per bin in mean particle masses: n =
    clip(N / ``min_per_bin``, 8, 60) equal bins over [t_start, t_end] (:func:`steady_window_bins`).
    Returns (sorted times, counts x, n, bin width, mean particle mass)."""
    t_raw = np.asarray(times, dtype=float)
    order = np.argsort(t_raw, kind="stable")
    t = t_raw[order]
    m = np.asarray(np.broadcast_to(np.asarray(masses, dtype=float), t_raw.shape))[order]
    if t_end is None:
        t_end = float(t[-1]) if t.size else t_start
    span = t_end - t_start
    if t.size < 4 * min_per_bin / 2 or span <= 0:
        raise ValueError(f"too few crossings ({t.size}) to find a steady window")
    n_bins = int(min(60, max(8, t.size // min_per_bin)))
    width = span / n_bins
    inside = (t >= t_start) & (t < t_end)
    idx = np.clip(((t[inside] - t_start) / width).astype(int), 0, n_bins - 1)
    mean_mass = float(m.mean())
    x = np.bincount(idx, weights=m[inside], minlength=n_bins) / mean_mass
    return t, x, n_bins, width, mean_mass


def _trim_tails(x, plateau: float, fano_1: float, bad, i0: int, i1: int, lo_limit: int, hi_limit: int,
                tail_z: float):
    """Pass 3 of :func:`steady_window_bins`: once a transient was found at an end, trim its
    tail inward (not past ``lo_limit`` / ``hi_limit``) while single bins still deviate the same
    way by more than ``tail_z`` sigma, sigma = sqrt(F_1 p (1 + 1/n_w)). Returns (i0, i1,
    transient at the start, transient at the end)."""
    n_bins = len(x)
    s_1 = math.sqrt(fano_1 * max(plateau, 1.0) * (1.0 + 1.0 / (i1 - i0 + 1)))
    dev = x - plateau
    start_found, end_found = bool(bad[:max(i0, 1)].any()), bool(bad[i1 + 1:].any())
    if start_found:                               # the start-up transient's tail
        sgn = np.sign(dev[max(i0 - 1, 0)])
        while i0 < lo_limit and sgn * dev[i0] > tail_z * s_1:
            i0 += 1
    if end_found:                                 # the funnel running dry / a late clog
        sgn = np.sign(dev[min(i1 + 1, n_bins - 1)])
        while i1 > hi_limit and sgn * dev[i1] > tail_z * s_1:
            i1 -= 1
    return i0, i1, start_found, end_found


def steady_window_bins(times: Sequence[float], masses: Sequence[float], t_start: float = 0.0,
                       t_end: Optional[float] = None, rel_tol: float = 0.05, persist: int = 2,
                       min_per_bin: float = 30.0, false_alarm: float = 0.05, outer: float = 1.0 / 3.0,
                       gross_z: float = 5.0, tail_z: float = 0.5) -> Dict[str, object]:
    """The steady-window detector with its bins (:func:`detect_steady_window` returns only [t0, t1]).

    Bins: n = clip(N / ``min_per_bin``, 8, 60) equal bins over [t_start, t_end]; x_i the
    discharged mass of bin i in mean particle masses ("crossings"). Only the outer thirds may
    be trimmed (a transient sits at the start or at the end; an excursion in the middle of a
    discharge is a fluctuation, not a transient). Tests: every group of k = 1..``persist``+1
    adjacent bins inside an outer third (bin 0 included as evidence), statistic

        |mean(x_group) - p| / sqrt(F_k E (1/k + 1/n_w)),   E = p = plateau (crossings per bin),

    with F_k = max(F_1..F_k) the Fano factor of the counts in windows of k bins (so a positively
    correlated, bursty flow gets the wider spread it really has over k bins), in pass 2 at
    least the long-run Fano factor F_inf = Fano(fine-bin counts) x tau_int (the spread the
    plateau and slow excursions of a correlated flow have), and n_w the bins of the plateau
    window. A group is flagged beyond t_{q, nu_k}, q = 1 - false_alarm / (2 m)
    (Bonferroni over the m tests: family-wise ``false_alarm``), nu_k the degrees of freedom of
    F_k; the bins of a flagged group that deviate the same way are marked. The window is the
    run of unmarked bins grown from the middle (bin 0 always dropped).

    Passes: (0) gross end transients anywhere in the record (:func:`_gross_end_transients`, a
    level-shift-robust spread: a batch bed running out inside the middle third is cut, and its
    tail then followed inward past the outer third); (1) plateau = median of the middle half,
    F from the middle half, fixed threshold ``gross_z`` (cuts only gross transients, so they
    cannot inflate F); (2) plateau = mean and F
    from the window of pass 1, Student-t thresholds. (3) Tail: once a transient was found at
    an end, its tail is trimmed further inward while single bins still deviate the same way by
    more than ``tail_z`` sigma (a transient decays smoothly; the false-cut rate on stationary
    records is unchanged by this step because it only runs after a detection).
    Returns t0, t1, i0, i1 (first/last bin of the window), n_bins, width, edges, plateau
    (kg/s), fano (dict k -> F_k), transient_start, transient_end (bools).
    """
    t, x, n_bins, width, mean_mass = _crossing_bins(times, masses, t_start, t_end, min_per_bin)
    lo_i, hi_i = n_bins // 4, max(n_bins // 4 + 1, (3 * n_bins) // 4)
    n_out = max(1, int(math.floor(outer * n_bins)))
    n_lo, n_hi = n_out, n_bins - n_out           # bins 1..n_lo and n_hi..n-1 may be trimmed
    ks = list(range(1, max(1, int(persist)) + 2))
    segs = sorted({(j, j + k) for k in ks for j in list(range(0, n_lo - k + 2)) + list(range(n_hi, n_bins - k + 1))
                   if 0 <= j and j + k <= n_bins})
    i0_gross, i1_gross = _gross_end_transients(x, ks, gross_z)
    s0 = np.array([s[0] for s in segs])
    s1 = np.array([s[1] for s in segs])
    kk = s1 - s0
    q = 1.0 - false_alarm / (2.0 * max(len(segs), 1))
    cs = np.concatenate([[0.0], np.cumsum(x)])
    group_mean = (cs[s1] - cs[s0]) / kk
    i0, i1 = lo_i, hi_i - 1
    fano: Dict[int, float] = {}
    bad = np.zeros(n_bins, dtype=bool)
    plateau = float(np.median(x[lo_i:hi_i]))
    for p in range(2):
        a, b = t_start + i0 * width, t_start + (i1 + 1) * width
        nw = i1 - i0 + 1
        plateau = float(np.median(x[i0:i1 + 1])) if p == 0 else float(x[i0:i1 + 1].mean())
        E = max(plateau, 1.0)
        fano, dof, f_run = {}, {}, 0.25
        for k in ks:
            f_k, d_k = _window_fano(t, a, b, k * width)
            if f_k is None:
                break
            f_run = max(f_run, f_k)
            fano[k], dof[k] = f_run, d_k
        bad = np.zeros(n_bins, dtype=bool)
        kmax = max(fano) if fano else 1
        f_of = np.array([fano.get(int(k), fano.get(kmax, 1.0)) for k in kk])
        if p > 0:  # correlated flows: a group's spread is at most the long-run Fano factor's
            f_of = np.maximum(f_of, _long_run_fano(t, a, b))
        sig = np.maximum(np.sqrt(E * f_of * (1.0 / kk + 1.0 / nw)), rel_tol * plateau / np.sqrt(kk))
        if p == 0:
            thr = np.full(kk.size, gross_z)
        else:
            thr_k = {k: _t_quantile(q, dof.get(k, dof.get(kmax, 1.0))) for k in ks}
            thr = np.array([thr_k[int(k)] for k in kk])
        dev = group_mean - plateau
        for j in np.where(np.abs(dev) > thr * sig)[0]:
            sl = slice(s0[j], s1[j])
            bad[sl] |= np.sign(x[sl] - plateau) == np.sign(dev[j])
        mid = (lo_i + hi_i) // 2
        i0 = mid
        while i0 > 1 and not (bad[i0 - 1] and i0 - 1 <= n_lo):
            i0 -= 1
        i1 = mid
        while i1 < n_bins - 1 and not (bad[i1 + 1] and i1 + 1 >= n_hi):
            i1 += 1
        # gross transients reaching into the middle third (a bed running out early), every pass
        if i0_gross > i0:
            i0 = i0_gross
            bad[:i0] = True
        if i1_gross < i1:
            i1 = i1_gross
            bad[i1 + 1:] = True
    # a gross transient found inside the middle third (pass 0) may be followed further inward
    mid = (lo_i + hi_i) // 2
    i0, i1, start_found, end_found = _trim_tails(x, plateau, fano.get(1, 1.0), bad, i0, i1,
                                                 mid if i0_gross > n_lo else n_lo,
                                                 mid if i1_gross < n_hi else n_hi, tail_z)
    edges = t_start + width * np.arange(n_bins + 1)
    return dict(t0=float(edges[i0]), t1=float(edges[i1 + 1]), i0=int(i0), i1=int(i1), n_bins=n_bins, width=width,
                edges=edges, plateau=plateau * mean_mass / width, fano=fano, transient_start=start_found,
                transient_end=end_found)


def _gross_end_transients(x: np.ndarray, ks, gross_z: float) -> Tuple[int, int]:
    """First and last bin of the part of the record free of *gross* end transients, anywhere in
    the record (a batch bed that runs out at 60 % of the record decays inside the middle third,
    where the outer-thirds tests cannot reach). The spread is robust to the level shift itself:
    the per-bin standard deviation from the median absolute first difference,
    s = 1.4826 MAD(diff x) / sqrt(2), at least Poisson's sqrt(plateau); three adjacent bins at an
    end count as transient when all three deviate the same way and their mean deviates from the
    median of the bins by more than ``gross_z`` s / sqrt(3) (a decay persists; a burst of a
    correlated flow rarely does). The run grows from the
    middle bin outward and stops at the first such group."""
    n = x.size
    core = x[1:] if n > 3 else x
    med = float(np.median(core))
    d1 = np.diff(core)
    s = max(1.4826 * float(np.median(np.abs(d1 - np.median(d1)))) / math.sqrt(2.0), math.sqrt(max(med, 1.0)))
    cs = np.concatenate([[0.0], np.cumsum(x)])

    k = 3                     # a decay persists: three adjacent bins, all on the same side

    def off(j0: int, j1: int) -> bool:
        if j1 - j0 < k:
            return False
        dev = x[j0:j1] - med
        return bool(np.all(np.sign(dev) == np.sign(dev[0]))) and \
            abs((cs[j1] - cs[j0]) / k - med) > gross_z * s / math.sqrt(k)

    mid = n // 2
    i1 = mid
    while i1 < n - 1 and not off(i1 + 1, min(n, i1 + 1 + k)):
        i1 += 1
    i0 = mid
    while i0 > 1 and not off(max(1, i0 - k), i0):
        i0 -= 1
    return max(i0, 1), i1


def _t_quantile(q: float, dof: float) -> float:
    return t_quantile(q, round(max(dof, 1.0) * 4) / 4)   # quarter-dof grid: cached


def detect_steady_window(times: Sequence[float], masses: Sequence[float], t_start: float = 0.0,
                         t_end: Optional[float] = None, rel_tol: float = 0.05, persist: int = 2,
                         min_per_bin: float = 30.0, false_alarm: float = 0.05) -> Tuple[float, float]:
    """Steady discharge window [t0, t1] (s): excludes the start-up transient after the
    opening and the end when the funnel runs dry (or a late clog).

    The method is :func:`steady_window_bins` (bins, the tests, their thresholds). On a
    stationary record it trims more than one bin beyond the always-dropped opening bin in
    about ``false_alarm`` of the records or fewer (family-wise rate of the tests; measured
    in ``tests/test_coverage_flowrate.py`` on Poisson, clustered and correlated streams).
    ``t_start`` is the opening time, ``t_end`` the end of the record (default: last
    crossing). Raises ValueError if there are too few crossings to tell.
    """
    w = steady_window_bins(times, masses, t_start=t_start, t_end=t_end, rel_tol=rel_tol, persist=persist,
                           min_per_bin=min_per_bin, false_alarm=false_alarm)
    return w["t0"], w["t1"]


def flow_rate_batches(times: Sequence[float], masses: Sequence[float], t0: float, t1: float,
                      n_batches: Optional[int] = None, fine_crossings: float = FINE_BIN_CROSSINGS,
                      min_batch_crossings: float = MIN_BATCH_CROSSINGS, tau_factor: float = BATCH_TAU_FACTOR,
                      min_batches: int = FLOW_MIN_BATCHES, max_batches: int = MAX_BATCHES) -> Dict[str, object]:
    """Batch-means mass flow rate over [t0, t1] (kg/s), the batch length from the measured
    correlation time of the crossings.

    * Fine bins: the window is cut into n_f = clip(N / ``fine_crossings``, 16, 4096) bins of
      width delta (about ``fine_crossings`` crossings each); c_j their crossing counts.
    * Correlation time: tau_int = 1 + 2 sum_{k=1}^{M} rho_c(k) of the counts (Sokal's window,
      :func:`tubeflow.core.stats.integrated_autocorrelation_time`), on the fine bins and on every
      coarser level of pairwise-summed bins (:func:`multilevel_correlation_time`: a slow
      fluctuation the fine-level window misses is seen there); ``correlation_time`` =
      tau_int delta (s), tau_int in fine bins.
    * Batches (:func:`tubeflow.core.stats.batch_plan`): wanted length
      b* = max(``tau_factor`` max(tau_int, 1) delta, ``min_batch_crossings`` / crossing rate);
      n_b = clip(floor(T / b*), ``min_batches`` (5), ``max_batches`` (20)) equal batches of length
      b = T / n_b cover the window exactly (``n_batches`` given: that many, no measurement).
    * Estimate: W = (mass in [t0, t1)) / (t1 - t0) = mean of the batch rates W_b = m_b / b
      (the same number, since the batches are equal and cover the window).
    * 95 % half-width: t_{0.975, n_b - 1} sd(W_b) / sqrt(n_b), dof = n_b - 1.
    ``short_batches`` is True when the window holds fewer than ``min_batches`` wanted batches
    (the batches are then shorter than b* and the interval is less trustworthy).
    """
    if not t1 > t0:
        raise ValueError(f"batch_means: empty window [{t0}, {t1}]")
    t = np.asarray(times, dtype=float)
    m = np.broadcast_to(np.asarray(masses, dtype=float), t.shape)
    sel = (t >= t0) & (t < t1)
    ts, ms = t[sel], m[sel]
    T = t1 - t0
    n = int(ts.size)
    if n_batches is None:
        n_fine = int(min(4096, max(16, n // max(fine_crossings, 1.0))))
        delta = T / n_fine
        counts = np.bincount(np.clip(((ts - t0) / delta).astype(int), 0, n_fine - 1), minlength=n_fine)
        tau = multilevel_correlation_time(counts, delta)["tau_int_bins"] if n > 0 else 1.0
        per_bin = n / n_fine if n else 1.0
        plan = batch_plan(n_fine, tau, min_length=min_batch_crossings / max(per_bin, 1e-12), factor=tau_factor,
                          min_batches=min_batches, max_batches=max_batches)
        nb = plan["n_batches"]
        corr_time, short = tau * delta, plan["short_batches"]
    else:
        if n_batches < 2:
            raise ValueError(f"batch_means: n_batches={n_batches} must be >= 2")
        nb, tau, corr_time, short, delta = int(n_batches), float("nan"), float("nan"), False, float("nan")
    edges = t0 + T * np.arange(nb + 1) / nb
    b_idx = np.clip(((ts - t0) / (T / nb)).astype(int), 0, nb - 1)
    rates = np.bincount(b_idx, weights=ms, minlength=nb) / (T / nb)
    mean = float(ms.sum() / T)
    half = _t975(nb - 1) * float(rates.std(ddof=1)) / math.sqrt(nb)
    return dict(rate=mean, ci95=half, batch_rates=rates.tolist(), n_batches=nb, dof=nb - 1, batch_length=T / nb,
                correlation_time=float(corr_time), tau_int_bins=float(tau), fine_bin_width=float(delta),
                short_batches=bool(short), edges=edges, n_crossings=n)


def batch_means(times: Sequence[float], masses: Sequence[float], t0: float, t1: float,
                n_batches: Optional[int] = N_BATCHES) -> Dict[str, object]:
    """Batch-means mass flow rate over [t0, t1] (kg/s) with its 95 % half-width, ``n_batches``
    equal batches (None: the count from the measured correlation time, :func:`flow_rate_batches`)."""
    if n_batches is not None and n_batches < 2:
        raise ValueError(f"batch_means: n_batches={n_batches} must be >= 2")
    return flow_rate_batches(times, masses, t0, t1, n_batches=n_batches)


def steady_flow_rate(times: Sequence[float], masses: Sequence[float], t_start: float = 0.0,
                     t_end: Optional[float] = None, n_batches: Optional[int] = None,
                     window: Optional[Tuple[float, float]] = None) -> Dict[str, object]:
    """The mass flow rate of a discharge (kg/s) with its 95 % batch-means half-width; value and
    interval come from one estimator (:func:`flow_rate_batches`).

    The steady window is :func:`detect_steady_window` unless ``window`` is given; the batch
    count comes from the measured correlation time unless ``n_batches`` is given. Returns a
    dict with ``mass_flow_rate`` (batch-means estimate = mass in the window / its duration),
    ``mass_flow_rate_ci95`` (t_{0.975, dof} sd(batch rates) / sqrt(n_batches)), ``dof``
    (= n_batches - 1: use it to turn the half-width into a standard error),
    ``batch_mean_rate`` (the same value, kept for old callers), ``batch_rates``,
    ``n_batches``, ``batch_length`` (s), ``correlation_time`` (s), ``short_batches``,
    ``steady_window`` [t0, t1] (s), ``n_crossings_in_window``, and ``slope_rate`` (least-squares
    slope of M(t) over the window, for comparison only: its residuals are correlated, it has
    no interval). Raises ValueError when there is too little data.
    """
    t = np.asarray(times, dtype=float)
    m = np.broadcast_to(np.asarray(masses, dtype=float), t.shape)
    if window is None:
        window = detect_steady_window(t, m, t_start=t_start, t_end=t_end)
    t0, t1 = window
    sel = (t >= t0) & (t < t1)
    need = 2 * (n_batches or MIN_BATCHES)
    if sel.sum() < need:
        raise ValueError(f"only {int(sel.sum())} crossings in the steady window [{t0:.4g}, {t1:.4g}] s "
                         f"(need {need})")
    ts, cm = cumulative_mass(t[sel], m[sel])
    slope = float(np.polyfit(ts, cm, 1)[0])
    bm = flow_rate_batches(t, m, t0, t1, n_batches=n_batches)
    return dict(mass_flow_rate=float(bm["rate"]), mass_flow_rate_ci95=float(bm["ci95"]), dof=int(bm["dof"]),
                batch_mean_rate=float(bm["rate"]), batch_rates=bm["batch_rates"],
                steady_window=[float(t0), float(t1)], n_crossings_in_window=int(sel.sum()),
                n_batches=int(bm["n_batches"]), batch_length=float(bm["batch_length"]),
                correlation_time=bm["correlation_time"], short_batches=bm["short_batches"], slope_rate=slope)


def warmup_over(t: float, n_discharged: float, inventory: float, warmup_time: float, warmup_turnovers: float,
                recirculating: bool) -> bool:
    """A discharge's warm-up rule (the flow rate is measured from the first time it holds): at
    least ``warmup_time`` since the opening and, with the recirculating feed, ``warmup_turnovers``
    x the inventory discharged (the batch feed has no turnovers to wait for)."""
    return t >= warmup_time and (not recirculating or n_discharged >= warmup_turnovers * inventory)


class StoppingRule:
    """The interval-based stopping rule of a discharge: stop once the flow rate is known to
    ``target_fraction`` (95 % half-width / rate), with an interval that stays honest although
    the stop was chosen by looking at the data.

    Why a plain rule is biased: checking "half-width <= f W" repeatedly and stopping at the
    first success stops preferentially where the estimated half-width happens to be small,
    so the reported batch-means interval covers the true rate less often than 95 %.

    Remedy (stricter internal target + widened reported interval): the rule stops at the
    first check t >= ``min_time`` after ``t_open`` (the scene passes the warm-up's end: the
    estimate window is at least ``min_time`` long) with at least ``min_crossings``
    crossings in all and ``min_window_crossings`` in the window (after ``t_open``; the scene sets
    it to ``min_window_turnovers`` x the inventory: shorter windows miss the flow's slow
    fluctuation, docs/window_study.md) where the batch-means half-width h (dof = n_batches - 1) satisfies

        h <= kappa f W,   kappa = 1 / (1 + z / sqrt(2 dof))   (z = ``selection_z`` = 1;
                                                               kappa = 0.81..0.86 for 9..19 dof)

    (sd(h)/h ~ 1/sqrt(2 dof): the target is shrunk by z standard deviations of the estimated
    half-width; ``internal_factor`` fixes kappa instead), and it then *reports* the half-width
    max(h, f W) = f W, the interval the user asked for, which is >= h / kappa. The widening
    absorbs the selection: measured in ``tests/test_coverage_stopping.py`` on 200 runs each of
    Poisson and of bursty, correlated streams, the reported intervals cover the true rate in
    >= 94 % (raw batch-means intervals at the stop: about 90 %). The cost is a longer run:
    about 1/kappa² = 1.3-1.5 x the simulated time a (biased) plain rule would take. The raw
    half-width is kept as ``mass_flow_rate_ci95_batch_means``. ``target_fraction`` <= 0
    switches the rule off.

    Exception: a stop the interval did not choose. When the rule fires at the first check the
    minimum window time allows (:meth:`first_time_check`: the check before it was earlier than
    ``t_open + min_time``, so no earlier check could stop) and h was below the internal target
    by ``raw_margin_z`` = 2 of its own relative standard deviations,

        h (1 + raw_margin_z / sqrt(2 dof)) <= kappa f W,

    the stop time was set by ``min_time`` (fixed in advance), not by looking at h: the test at
    that one check passed with probability ~1, so the batch-means interval is reported as it is
    (e.g. a 300 um run with h = 0.4 % of W at the 0.5 s minimum: reported 0.4 %, not 3 %). The
    margin keeps the raw interval only where the passing was not in doubt; measured in
    ``tests/test_coverage_stopping.py`` with the minimum binding for all, some or none of the
    runs. A stop held by ``min_window_crossings`` is not exempted (the crossing count at the
    earlier check is not in a run's summary).

    The scene calls :meth:`check` every ``stop_check_interval`` with the crossing times
    relative to the opening (``t_open`` = 0) and the current time ``t_now``.
    """

    def __init__(self, target_fraction: float, min_time: float = 0.0, internal_factor: Optional[float] = None,
                 min_crossings: int = 60, selection_z: float = 1.0, min_window_crossings: int = 0,
                 raw_margin_z: float = 2.0):
        if internal_factor is not None and not 0 < internal_factor <= 1:
            raise ValueError(f"StoppingRule: internal_factor = {internal_factor!r} must be in (0, 1]")
        self.target_fraction = float(target_fraction)
        self.min_time = float(min_time)
        self.internal_factor = None if internal_factor is None else float(internal_factor)
        self.min_crossings = int(min_crossings)
        self.selection_z = float(selection_z)
        if min_window_crossings < 0:
            raise ValueError(f"StoppingRule: min_window_crossings = {min_window_crossings!r} must be >= 0")
        self.min_window_crossings = int(min_window_crossings)
        if not raw_margin_z >= 0:
            raise ValueError(f"StoppingRule: raw_margin_z = {raw_margin_z!r} must be >= 0")
        self.raw_margin_z = float(raw_margin_z)

    def factor(self, dof: int) -> float:
        """The internal factor kappa: fixed if given, else 1 / (1 + z / sqrt(2 dof)) (z =
        ``selection_z``), i.e. the target shrunk by z relative standard deviations of the
        half-width estimate (sd(h)/h ~ 1/sqrt(2 dof))."""
        if self.internal_factor is not None:
            return self.internal_factor
        return 1.0 / (1.0 + self.selection_z / math.sqrt(2.0 * max(int(dof), 1)))

    @property
    def active(self) -> bool:
        return self.target_fraction > 0

    def estimate(self, times: Sequence[float], masses, t_open: float, t_now: float) -> Optional[Dict[str, object]]:
        """:func:`steady_flow_rate` of the record so far (None if there is too little data)."""
        try:
            return steady_flow_rate(times, masses, t_start=t_open, t_end=t_now)
        except ValueError:
            return None

    def first_time_check(self, t_stop: float, t_open: float, check_interval: float, dt: float = 0.0) -> bool:
        """True if a check at ``t_stop`` is the first one ``min_time`` allows: the check before it
        (``check_interval`` earlier, less ``2 dt`` for the step-rounded spacing) came before
        ``t_open + min_time``, so no earlier check could have stopped the run."""
        if not check_interval > 0:
            raise ValueError(f"StoppingRule: check_interval = {check_interval!r} must be > 0")
        return t_stop - check_interval + 2.0 * dt < t_open + self.min_time

    def first_time_check_of(self, t_open: float, check_time: Optional[float], check_period: Optional[float],
                            t_end: float, nominal_interval: float, dt: float) -> bool:
        """:meth:`first_time_check` from what a run left: the scene's own stopping check
        (``check_time``, ``check_period``: exact) if it recorded them, else the run's end ``t_end``
        (a step or two after the check) with the ``nominal_interval`` and 2 ``dt`` of slack for
        the step-rounded spacing, which errs towards "the interval chose"."""
        if check_time is not None and check_period:
            return self.first_time_check(check_time, t_open, check_period)
        return self.first_time_check(t_end, t_open, nominal_interval, dt)

    def interval_chose_stop(self, est: Dict[str, object], first_time_check: bool) -> bool:
        """False only for a stop at the first check ``min_time`` allows with the half-width h
        clearly below the internal target: h (1 + raw_margin_z / sqrt(2 dof)) <= kappa f W."""
        if not first_time_check:
            return True
        dof = int(est["dof"])
        h, w = float(est["mass_flow_rate_ci95"]), float(est["mass_flow_rate"])
        return not h * (1.0 + self.raw_margin_z / math.sqrt(2.0 * max(dof, 1))) <= \
            self.factor(dof) * self.target_fraction * w

    def report(self, est: Dict[str, object], first_time_check: bool = False) -> Dict[str, object]:
        """The estimate of a run stopped by this rule: reported half-width max(h, f W), or h itself
        when the interval did not choose the stop (:meth:`interval_chose_stop`; ``first_time_check``
        from :meth:`first_time_check`)."""
        out = dict(est)
        f = self.target_fraction
        chose = self.interval_chose_stop(est, first_time_check)
        out["mass_flow_rate_ci95_batch_means"] = est["mass_flow_rate_ci95"]
        if chose:
            out["mass_flow_rate_ci95"] = max(float(est["mass_flow_rate_ci95"]), f * float(est["mass_flow_rate"]))
        out["stopping_rule"] = dict(
            target_fraction=f, internal_factor=self.factor(est["dof"]), min_time=self.min_time,
            min_window_crossings=self.min_window_crossings, interval_chose_stop=chose,
            reported="max(batch-means half-width, target_fraction * rate)" if chose else
            "batch-means half-width (the stop came at the first check min_time allows, h well below the target)")
        return out

    def check(self, times: Sequence[float], masses, t_open: float, t_now: float,
              check_interval: Optional[float] = None) -> Tuple[bool, Optional[Dict]]:
        """(stop, estimate): ``stop`` True when the rule is met; ``estimate`` is then the
        reported estimate (:meth:`report`; with ``check_interval`` it knows whether this is the
        first check ``min_time`` allows), otherwise the current raw estimate (or None)."""
        if not self.active or t_now - t_open < self.min_time or len(times) < self.min_crossings:
            return False, None
        if self.min_window_crossings and \
                np.count_nonzero(np.asarray(times, dtype=float) >= t_open) < self.min_window_crossings:
            return False, None
        est = self.estimate(times, masses, t_open, t_now)
        if est is None or not est["mass_flow_rate"] > 0 or est["short_batches"]:
            return False, est           # short batches: the window is too short for its correlation time
        if est["mass_flow_rate_ci95"] <= self.factor(est["dof"]) * self.target_fraction * est["mass_flow_rate"]:
            first = check_interval is not None and self.first_time_check(t_now, t_open, check_interval)
            return True, self.report(est, first)
        return False, est


def interval_statement(target_fraction: float, interval_chose_stop: bool) -> str:
    """How a run stopped by the interval rule reports its flow-rate half-width (a record's
    ``mass_flow_rate_interval``; :meth:`StoppingRule.report`)."""
    if interval_chose_stop:
        return (f"stopped by the interval rule (target {target_fraction}): reported half-width "
                "max(batch means, target x rate)")
    return (f"stopped by the interval rule (target {target_fraction}) at the first check the minimum window "
            "time allowed, its half-width well below the target: reported the batch-means half-width")


def run_stopping_rule(rule: StoppingRule, times: Sequence[float], masses, t_max: float, check_interval: float,
                      t_open: float = 0.0) -> Tuple[float, Optional[Dict[str, object]], bool]:
    """Apply ``rule`` to a recorded discharge as the scene would: checks at t_open + k
    ``check_interval`` on the crossings seen so far, up to ``t_max``. Returns (stop time,
    estimate, stopped_by_rule); if the rule never fires the estimate is the one at t_max
    (a run ended by its time limit)."""
    t = np.sort(np.asarray(times, dtype=float))
    m = np.broadcast_to(np.asarray(masses, dtype=float), t.shape) if np.ndim(masses) else masses
    k = max(1, int(math.ceil((rule.min_time) / check_interval - 1e-9)))
    while True:
        t_now = t_open + k * check_interval
        if t_now > t_max + 1e-12:
            break
        n = int(np.searchsorted(t, t_now, side="right"))
        stop, est = rule.check(t[:n], m[:n] if np.ndim(m) else m, t_open, t_now, check_interval)
        if stop:
            return t_now, est, True
        k += 1
    n = int(np.searchsorted(t, t_max, side="right"))
    return t_max, rule.estimate(t[:n], m[:n] if np.ndim(m) else m, t_open, t_max), False

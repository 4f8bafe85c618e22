"""The steady mass flow rate of a discharge from its orifice crossings (core layer, no YADE).

The discharge scene (stopping rule, ``summary.json``) and :mod:`postproc` (report) both call
this module, so the scene and the report use one definition of "the flow rate".

Method
------
1. Discharged mass M(t) is the cumulative sum of crossing masses (orifice plane, downward).
2. Steady window [t0, t1] (:func:`detect_steady_window`): the crossings are binned; the
   plateau is the median bin rate over the middle half of the record; the window is the
   contiguous run of bins around the middle with no significant deviation from the plateau
   (single bins beyond 3 sigma, or adjacent pairs beyond 2 sigma of their mean, sigma from the
   counts' Fano factor and at least ``rel_tol`` of the plateau). This cuts the start-up
   transient and the end when the funnel runs dry (or a late clog). Two passes refine it.
3. Rate = least-squares slope of M(t) over the window (the thesis: "particles crossing the
   orifice per time", eq. 1's left-hand side).
4. 95 % interval from *batch means*: the window is cut into ``n_batches`` equal batches, the
   rate of each is mass / duration, and the half-width is t_{0.975, n-1} s / sqrt(n). (The fit
   residuals of M(t) are strongly correlated and would understate the interval.)
"""
from __future__ import annotations

import math
from statistics import NormalDist
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from .stats import t975 as _t975

#: batches of the batch-means interval; a flow-rate half-width has N_BATCHES - 1 dof
N_BATCHES = 10
CI_DOF = N_BATCHES - 1


def cumulative_mass(times: Sequence[float], masses: Sequence[float]) -> Tuple[np.ndarray, np.ndarray]:
    """Sorted crossing times and the discharged mass M(t_i) after each crossing (kg)."""
    t = np.asarray(times, dtype=float)
    m = np.broadcast_to(np.asarray(masses, dtype=float), t.shape)
    order = np.argsort(t, kind="stable")
    return t[order], np.cumsum(m[order])


def batch_means(times: Sequence[float], masses: Sequence[float], t0: float, t1: float,
                n_batches: int = N_BATCHES) -> Dict[str, object]:
    """Batch-means mass flow rate over [t0, t1] (kg/s) with its 95 % half-width."""
    if not t1 > t0:
        raise ValueError(f"batch_means: empty window [{t0}, {t1}]")
    if n_batches < 2:
        raise ValueError(f"batch_means: n_batches={n_batches} must be >= 2")
    t = np.asarray(times, dtype=float)
    m = np.broadcast_to(np.asarray(masses, dtype=float), t.shape)
    edges = np.linspace(t0, t1, n_batches + 1)
    mass_in, _ = np.histogram(t, bins=edges, weights=m)
    rates = mass_in / np.diff(edges)
    mean = float(rates.mean())
    sd = float(rates.std(ddof=1))
    half = _t975(n_batches - 1) * sd / math.sqrt(n_batches)
    return dict(rate=mean, ci95=half, batch_rates=rates.tolist(), n_batches=n_batches)


def _fano(cnt: np.ndarray, core: slice) -> float:
    """Fano factor F = var/mean of the bin counts in the core bins (granular discharge is
    more regular than Poisson, F < 1), clipped to [0.25, 3]."""
    c = cnt[core].astype(float)
    fano = float(c.var(ddof=1) / c.mean()) if (c.size > 2 and c.mean() > 0) else 1.0
    return min(max(fano, 0.25), 3.0)


def detect_steady_window(times: Sequence[float], masses: Sequence[float], t_start: float = 0.0,
                         t_end: Optional[float] = None, rel_tol: float = 0.05, persist: int = 2,
                         min_per_bin: float = 30.0, false_alarm: float = 0.05) -> Tuple[float, float]:
    """Steady discharge window [t0, t1] (s): excludes the start-up transient after the
    opening and the end when the funnel runs dry (or a late clog).

    The crossings are binned (>= ``min_per_bin`` expected crossings per bin, 8..60 bins); the
    plateau rate is the median bin rate over the middle half of the record. The window is the
    contiguous run of bins around the middle in which no bin, and no group of 2..``persist``+1
    adjacent bins, deviates from the plateau by more than z sigma of its mean (sigma from the
    counts' Fano factor, floored at ``rel_tol`` of the plateau; z is the two-sided
    Bonferroni threshold for a family-wise ``false_alarm`` probability per test family over
    the bins); the bin right after the opening is always dropped. Two passes refine
    the plateau. ``t_start`` is the opening time, ``t_end`` the end of the record (default:
    last crossing). Raises ValueError if there are too few crossings to tell.
    """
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
    edges = t_start + width * np.arange(n_bins + 1)
    mass_in, _ = np.histogram(t, bins=edges, weights=m)
    cnt, _ = np.histogram(t, bins=edges)
    rate = mass_in / width
    mean_mass = float(m.mean())
    lo_i, hi_i = n_bins // 4, max(n_bins // 4 + 1, (3 * n_bins) // 4)
    core = slice(lo_i, hi_i)
    plateau = float(np.median(rate[core]))
    fano = _fano(cnt, core)
    z = NormalDist().inv_cdf(1.0 - false_alarm / (2.0 * n_bins))
    i0, i1 = 1, n_bins - 1
    mid = (lo_i + hi_i) // 2
    for _ in range(2):
        expected = max(plateau * width / mean_mass, 1.0)  # crossings per bin at the plateau
        sigma = max(math.sqrt(fano * expected) * mean_mass / width, rel_tol * plateau)
        dev = rate - plateau
        bad = np.abs(dev) > z * sigma
        for k in range(2, max(2, int(persist)) + 2):  # k adjacent bins off on average
            for j in range(n_bins - k + 1):
                sl = slice(j, j + k)
                if abs(dev[sl].mean()) > z * sigma / math.sqrt(k):
                    bad[sl] |= np.sign(dev[sl]) == np.sign(dev[sl].mean())
        i0 = mid
        while i0 > 0 and not bad[i0 - 1]:
            i0 -= 1
        i0 = max(i0, 1)  # always drop the opening bin (the free-fall arch is forming)
        i1 = mid
        while i1 < n_bins - 1 and not bad[i1 + 1]:
            i1 += 1
        if i1 - i0 + 1 < 3:
            i0, i1 = max(1, lo_i), max(hi_i - 1, lo_i + 1)
        plateau = float(rate[i0:i1 + 1].mean())
    return float(edges[i0]), float(edges[i1 + 1])


def steady_flow_rate(times: Sequence[float], masses: Sequence[float], t_start: float = 0.0,
                     t_end: Optional[float] = None, n_batches: int = N_BATCHES,
                     window: Optional[Tuple[float, float]] = None) -> Dict[str, object]:
    """The mass flow rate of a discharge (kg/s) with its 95 % batch-means half-width.

    Returns a dict with ``mass_flow_rate`` (least-squares slope of M(t) in the window),
    ``mass_flow_rate_ci95``, ``batch_mean_rate``, ``steady_window`` [t0, t1] (s),
    ``n_crossings_in_window``. Raises ValueError when there is too little data.
    """
    t = np.asarray(times, dtype=float)
    m = np.broadcast_to(np.asarray(masses, dtype=float), t.shape)
    if window is None:
        window = detect_steady_window(t, m, t_start=t_start, t_end=t_end)
    t0, t1 = window
    sel = (t >= t0) & (t < t1)
    if sel.sum() < 2 * n_batches:
        raise ValueError(f"only {int(sel.sum())} crossings in the steady window [{t0:.4g}, {t1:.4g}] s")
    ts, cm = cumulative_mass(t[sel], m[sel])
    slope = float(np.polyfit(ts, cm, 1)[0])
    bm = batch_means(t, m, t0, t1, n_batches=n_batches)
    return dict(mass_flow_rate=slope, mass_flow_rate_ci95=float(bm["ci95"]),
                batch_mean_rate=float(bm["rate"]), batch_rates=bm["batch_rates"],
                steady_window=[float(t0), float(t1)], n_crossings_in_window=int(sel.sum()),
                n_batches=n_batches)

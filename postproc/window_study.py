"""The slow-drift check: do short measuring windows give honest flow-rate intervals?

Do short measuring windows give honest flow-rate intervals? (The slow-drift check.)

A run stopped by the ±5 % rule measures over 0.3–0.7 s. Its batch-means interval only sees
fluctuations shorter than that window; a flow rate that wanders on a time scale of seconds
(a slowly rearranging bed, the free surface, the recirculation loop) is invisible to it, and
runs of the same scene then disagree by more than their intervals.

The check, on one long steady record (crossing times and masses of a run with no stopping
rule): cut [t_start, t_end) into consecutive, non-overlapping segments of length T; estimate
each segment with the package's own estimator (``tubeflow.core.flowrate.steady_flow_rate`` with the
segment as its window: batch means, batch length from the measured correlation time), giving
W_j ± h_j with dof_j. Then, for each T:

* dispersion ratio R = sd_j(W_j) / rms_j(sigma_j), sigma_j = h_j / t_{0.975, dof_j}: 1 when
  the intervals describe the segment-to-segment scatter; > 1 when a slower fluctuation is
  missing from them. Its 95 % interval from chi²_{n-1} (n segments): R sqrt((n-1) /
  chi²_{n-1, 0.975 / 0.025}); consecutive segments of a slowly drifting record are positively
  correlated, which makes R *smaller*, so an R whose interval lies above 1 is a real excess.
* coverage: the fraction of segments whose interval holds the mean of the *other* segments
  (leave-one-out, so the reference does not contain the segment itself), with the reference's
  own standard error added in quadrature.
* the 95 % half-width a segment of length T reports, relative to the rate.

The shortest T whose R is consistent with 1 (its interval holds 1) and at least ``min_ok``
longer ones too is the recommended minimum window; in turnovers of the inventory when the
inventory mass is given (T W / M).
"""
from __future__ import annotations

import math
from typing import Dict, List, Optional, Sequence

import numpy as np

from tubeflow.core.flowrate import steady_flow_rate
from tubeflow.core.stats import sigma_from_ci95


def _chi2_ppf(q: float, dof: int) -> float:
    from scipy.stats import chi2
    return float(chi2.ppf(q, dof))


def segment_estimates(times, masses, t_start: float, t_end: float, segment_length: float) -> List[Dict[str, float]]:
    """Flow rate ± 95 % half-width of each full segment of ``segment_length`` in [t_start, t_end)."""
    if not segment_length > 0:
        raise ValueError(f"segment_length = {segment_length!r} must be > 0")
    n = int(math.floor((t_end - t_start) / segment_length + 1e-9))
    out = []
    for j in range(n):
        a = t_start + j * segment_length
        try:
            e = steady_flow_rate(times, masses, window=(a, a + segment_length))
        except ValueError:
            continue
        out.append(dict(t0=a, t1=a + segment_length, rate=e["mass_flow_rate"], ci95=e["mass_flow_rate_ci95"],
                        dof=e["dof"], n_crossings=e["n_crossings_in_window"]))
    return out


def window_study(times, masses, t_start: float, t_end: float, segment_lengths: Sequence[float],
                 inventory_mass: Optional[float] = None, min_segments: int = 4) -> Dict[str, object]:
    """The dispersion ratio, leave-one-out coverage and relative half-width per segment length
    (module docstring). Segment lengths giving fewer than ``min_segments`` segments are skipped.
    Returns ``rows`` (one per T) and ``recommended_min_window`` (s, or None), with turnovers
    when ``inventory_mass`` (kg) is given."""
    t = np.asarray(times, dtype=float)
    m = np.broadcast_to(np.asarray(masses, dtype=float), t.shape)
    sel = (t >= t_start) & (t < t_end)
    long_rate = float(m[sel].sum() / (t_end - t_start))
    rows = []
    for T in sorted(float(x) for x in segment_lengths):
        seg = segment_estimates(t, m, t_start, t_end, T)
        if len(seg) < min_segments:
            continue
        W = np.array([s["rate"] for s in seg])
        sig = np.array([sigma_from_ci95(s["ci95"], s["dof"]) for s in seg])
        n = W.size
        R = float(W.std(ddof=1) / math.sqrt(np.mean(sig ** 2)))
        R_lo = R * math.sqrt((n - 1) / _chi2_ppf(0.975, n - 1))
        R_hi = R * math.sqrt((n - 1) / _chi2_ppf(0.025, n - 1))
        hits = 0
        for j in range(n):
            others = np.delete(W, j)
            ref_se = float(others.std(ddof=1) / math.sqrt(others.size))
            hits += abs(W[j] - others.mean()) <= math.sqrt(seg[j]["ci95"] ** 2 + (1.96 * ref_se) ** 2)
        row = dict(segment_length=T, n_segments=n, dispersion_ratio=R, dispersion_ratio_ci95=[R_lo, R_hi],
                   consistent=bool(R_lo <= 1.0 <= R_hi) or R_hi < 1.0, coverage=hits / n,
                   relative_half_width=float(np.mean([s["ci95"] / s["rate"] for s in seg])),
                   mean_crossings=float(np.mean([s["n_crossings"] for s in seg])),
                   segment_rates=W.tolist(), segment_ci95=[s["ci95"] for s in seg])
        if inventory_mass:
            row["turnovers"] = T * long_rate / inventory_mass
        rows.append(row)
    rec = None
    for i, r in enumerate(rows):
        if all(x["consistent"] for x in rows[i:]):
            rec = r["segment_length"]
            break
    out = dict(t_start=t_start, t_end=t_end, long_run_rate=long_rate, rows=rows, recommended_min_window=rec)
    if inventory_mass and rec is not None:
        out["recommended_min_turnovers"] = rec * long_rate / inventory_mass
    return out

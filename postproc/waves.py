"""Density waves (thesis Fig. 5.25–5.27): axial profiles of packing fraction and local flow
rate (mean, standard deviation, min/max over time), the space–time field, the wave speed and
the growth of the amplitude with height.

Fields, per tube slab and sample (``/slab_samples``):
    phi(t, z) = solid_volume / slab_volume,   q(t, z) = rho_p * downward_volume_flow_rate (kg/s).

Wave speed from the slope of the space–time correlation: the fluctuations of each slab are
standardised, and for slab separations Delta z = 1..m slabs the lag tau*(Delta z) of the
maximum of the cross-correlation C(Delta z, tau) = <f(z, t) f(z + Delta z, t + tau)> is found
(the peak nearest zero lag, located on the unbiased estimator with a parabolic
sub-sample refinement, tracked from one separation to the next). A
straight line through the origin tau* = Delta z / c gives the speed c (m/s), positive when the
waves travel upward (against the flow, as in the thesis), with a Student-t interval from the
line's residuals. Amplitude growth: ln std(z) = ln a_0 + gamma z, gamma (1/m) with its interval.
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Sequence

import numpy as np

from tubeflow.stats import linear_fit, t975


def slab_fields(samples, window: Optional[Sequence[float]] = None) -> Dict[str, np.ndarray]:
    """phi(t, z) and q(t, z) on the tube slabs within ``window``: time, z (mid-heights), phi, flow."""
    cols = ["time", "solid_volume", "downward_volume_flow_rate"]
    samples.require("slab_samples", cols, min_rows=1, analysis="waves")
    ss = samples.read("slab_samples", cols)
    zl, zu, vol = samples.geo_array("slab_z_lower"), samples.geo_array("slab_z_upper"), samples.geo_array("slab_volume")
    n = min(zl.size, ss["solid_volume"].shape[1])
    tube = zu[:n] <= samples.tube_length * (1 + 1e-9) + 1e-12
    t = ss["time"]
    sel = np.ones(t.size, bool) if window is None else (t >= window[0]) & (t <= window[1])
    return dict(time=t[sel], z=0.5 * (zl[:n] + zu[:n])[tube],
                phi=ss["solid_volume"][sel][:, :n][:, tube] / vol[:n][tube][None, :],
                flow=samples.density * ss["downward_volume_flow_rate"][sel][:, :n][:, tube])


def axial_statistics(field) -> Dict[str, np.ndarray]:
    """Per-slab mean, standard deviation, min and max over time of a [n_t, n_z] field, and the
    overall mean."""
    f = np.asarray(field, float)
    return dict(mean=np.nanmean(f, axis=0), std=np.nanstd(f, axis=0, ddof=1) if f.shape[0] > 1 else np.zeros(f.shape[1]),
                min=np.nanmin(f, axis=0), max=np.nanmax(f, axis=0), overall_mean=float(np.nanmean(f)))


def _xcorr(f: np.ndarray, sep: int, lags: np.ndarray):
    """Cross-correlation <f[t, j] f[t + lag, j + sep]> averaged over slabs j: (biased,
    unbiased). The biased one (divided by n_t) favours the peak nearest zero lag, the
    unbiased one (divided by n_t - |lag|) locates that peak without the taper's pull to 0."""
    n_t = f.shape[0]
    a, b = f[:, :-sep] if sep else f, f[:, sep:]
    sums = np.empty(lags.size)
    for i, lag in enumerate(lags):
        if lag >= 0:
            sums[i] = np.sum(a[: n_t - lag] * b[lag:])
        else:
            sums[i] = np.sum(a[-lag:] * b[: n_t + lag])
    m = a.shape[1]
    return sums / (n_t * m), sums / ((n_t - np.abs(lags)) * m)


def _peak(c: np.ndarray, lags: np.ndarray, lo: float, hi: float):
    """Maximum of c over lags in [lo, hi] with parabolic refinement: (lag, value)."""
    idx = np.where((lags >= lo) & (lags <= hi))[0]
    if idx.size == 0:
        return float("nan"), float("nan")
    i = int(idx[np.argmax(c[idx])])
    if 0 < i < c.size - 1:
        y0, y1, y2 = c[i - 1], c[i], c[i + 1]
        den = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / den if den < 0 else 0.0
        return float(lags[i] + np.clip(shift, -0.5, 0.5)), float(y1 - 0.25 * (y0 - y2) * shift)
    return float(lags[i]), float(c[i])


def wave_speed(time, z, field, max_separation: Optional[int] = None, max_lag: Optional[int] = None,
               min_correlation: float = 0.2, n_blocks: int = 4) -> Dict[str, object]:
    """Wave speed (m/s, + upward) from the slope of the space–time correlation ridge.

    time: [n_t] (s, uniform spacing assumed), z: [n_z] (m, uniform), field: [n_t, n_z].
    Returns speed, speed_ci95, direction, lags (s) and peak correlations per separation, or
    speed None with ``reason`` when no coherent travelling wave is found. The interval is the
    larger of the line's Student-t interval and a batch-means interval from the speeds of
    ``n_blocks`` consecutive time blocks (the lags of neighbouring separations are correlated,
    so the line's interval alone is optimistic).
    """
    res = _wave_speed(time, z, field, max_separation, max_lag, min_correlation)
    n_t = np.shape(field)[0]
    if res.get("speed") is None or n_blocks < 2 or n_t < 40 * n_blocks:
        return res
    speeds = []
    for idx in np.array_split(np.arange(n_t), n_blocks):
        b = _wave_speed(np.asarray(time)[idx], z, np.asarray(field)[idx], max_separation, max_lag, min_correlation)
        if b.get("speed") is not None:
            speeds.append(b["speed"])
    if len(speeds) >= 2:
        block_ci = t975(len(speeds) - 1) * float(np.std(speeds, ddof=1)) / math.sqrt(len(speeds))
        res["speed_ci95_line"] = res["speed_ci95"]
        res["speed_ci95_blocks"] = block_ci
        res["speed_ci95"] = max(res["speed_ci95"], block_ci)
    return res


def _wave_speed(time, z, field, max_separation, max_lag, min_correlation) -> Dict[str, object]:
    t = np.asarray(time, float)
    z = np.asarray(z, float)
    f = np.asarray(field, float)
    n_t, n_z = f.shape
    if n_t < 20 or n_z < 4:
        return dict(speed=None, speed_ci95=None, direction=None,
                    reason=f"too few samples/slabs ({n_t} x {n_z}; need >= 20 x 4)")
    dt = float(np.median(np.diff(t)))
    dz = float(np.median(np.diff(z)))
    sd = f.std(axis=0)
    keep = sd > 0
    if keep.sum() < 4:
        return dict(speed=None, speed_ci95=None, direction=None, reason="field does not fluctuate")
    f = (f[:, keep] - f[:, keep].mean(axis=0)) / sd[keep]
    n_z = f.shape[1]
    m = max_separation or max(3, min(n_z - 1, n_z // 3))
    K = max_lag or max(3, n_t // 4)
    lags = np.arange(-K, K + 1)
    taus, peaks, seps = [], [], []
    slope = None  # lag per slab (samples), tracked
    for sep in range(1, m + 1):
        c_biased, c = _xcorr(f, sep, lags)
        if slope is None:
            pred, _ = _peak(c_biased, lags, -K, K)
            w = 2.0
        else:
            pred = slope * sep
            w = max(2.0, 0.35 * abs(pred))
        lag, val = _peak(c, lags, pred - w, pred + w)
        if not (math.isfinite(val) and val >= min_correlation):
            break
        taus.append(lag * dt)
        peaks.append(val)
        seps.append(sep * dz)
        slope = np.sum(np.array(taus) / dt * np.array(seps) / dz) / np.sum((np.array(seps) / dz) ** 2)
    if len(taus) < 3:
        return dict(speed=None, speed_ci95=None, direction=None, lags=taus, correlations=peaks,
                    separations=seps, reason=f"no coherent travelling wave (correlation peak < {min_correlation} "
                                             f"beyond {len(taus)} slab separations)")
    x, y = np.array(seps), np.array(taus)
    s = float(np.sum(x * y) / np.sum(x * x))  # s/m: tau = s dz
    resid = y - s * x
    dof = x.size - 1
    s_se = math.sqrt(np.sum(resid ** 2) / dof / np.sum(x * x)) if dof > 0 else float("nan")
    s_ci = t975(dof) * s_se
    # lag resolution: a slope below a tenth of a sample per separation is unresolved
    floor = 0.1 * dt / (x.max())
    if abs(s) < max(s_ci, floor):
        return dict(speed=None, speed_ci95=None, direction=None, lags=y.tolist(), correlations=peaks,
                    separations=x.tolist(), reason=f"lag not resolved: slope {s:.3g} ± {s_ci:.3g} s/m "
                                                   f"(waves faster than ~{x.max() / (0.1 * dt):.3g} m/s or standing)")
    c_speed = 1.0 / s
    return dict(speed=float(c_speed), speed_ci95=float(abs(c_speed) ** 2 * s_ci), direction="upward" if s > 0 else "downward",
                lags=y.tolist(), correlations=peaks, separations=x.tolist(), slowness=s, slowness_ci95=s_ci)


def amplitude_growth(z, amplitude) -> Dict[str, object]:
    """Exponential growth of the fluctuation amplitude with height: ln A(z) = ln A_0 + gamma z.
    Returns growth_rate gamma (1/m), growth_rate_ci95, amplitude_ratio (top / bottom of the
    fitted range, from the fit), r2."""
    z = np.asarray(z, float)
    a = np.asarray(amplitude, float)
    good = np.isfinite(z) & np.isfinite(a) & (a > 0)
    if good.sum() < 3:
        return dict(growth_rate=None, growth_rate_ci95=None, reason=f"{int(good.sum())} slabs with fluctuations (need >= 3)")
    f = linear_fit(z[good], np.log(a[good]))
    g = f["params"]["slope"]
    span = float(z[good].max() - z[good].min())
    return dict(growth_rate=g, growth_rate_ci95=f["ci95"]["slope"], amplitude_ratio=float(math.exp(g * span)),
                amplitude_bottom=float(math.exp(f["params"]["intercept"] + g * z[good].min())), r2=f["r2"])


def analyse_waves(samples, window: Optional[Sequence[float]] = None, long_tube_ratio: float = 10.0) -> Dict[str, object]:
    """Axial profiles, space–time field, wave speed and amplitude growth of one file.
    ``long_tube`` tells whether L/D >= ``long_tube_ratio`` (the thesis saw waves grow over
    its 0.3 m tube, L/D = 39); short tubes are analysed too but flagged."""
    fld = slab_fields(samples, window)
    if fld["time"].size < 2:
        raise ValueError(f"{samples.path}: /slab_samples has {fld['time'].size} rows in the window (need >= 2)")
    phi_s, q_s = axial_statistics(fld["phi"]), axial_statistics(fld["flow"])
    out = dict(z=fld["z"], time=fld["time"], phi=fld["phi"], flow=fld["flow"], phi_stats=phi_s, flow_stats=q_s,
               long_tube=bool(samples.tube_length / samples.tube_diameter >= long_tube_ratio),
               aspect_ratio=samples.tube_length / samples.tube_diameter)
    out["speed"] = wave_speed(fld["time"], fld["z"], fld["phi"])
    out["phi_growth"] = amplitude_growth(fld["z"], phi_s["std"])
    out["flow_growth"] = amplitude_growth(fld["z"], q_s["std"])
    mean_q = q_s["overall_mean"]
    out["phi_variation"] = float(np.nanmax(phi_s["max"] - phi_s["min"]) / phi_s["overall_mean"]) if phi_s["overall_mean"] else None
    out["flow_max_over_mean"] = float(np.nanmax(q_s["max"]) / mean_q) if mean_q else None
    out["flow_min"] = float(np.nanmin(q_s["min"]))
    return out

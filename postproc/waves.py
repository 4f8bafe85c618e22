"""Density waves (thesis Fig. 5.25-5.27): axial profiles, space-time field, speed and growth.

Density waves (thesis Fig. 5.25–5.27): axial profiles of packing fraction and local flow
rate (mean, standard deviation, min/max over time), the space–time field, the wave speed and
the growth of the amplitude with height.

Fields, per tube slab and sample (``/slab_samples``):
    phi(t, z) = solid_volume / slab_volume,   q(t, z) = rho_p * downward_volume_flow_rate (kg/s).

Local flow rate from the particles themselves (schema >= 3): the cumulative crossings of
each slab's lower boundary, q(t, z_b) = m (Delta N_down - Delta N_up) / tau over consecutive
intervals tau = ``flow_average_time`` (the thesis' "number of particles crossing a
cross-section"); older files fall back to the volume flux of the slab above.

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
import warnings
from typing import Dict, Optional, Sequence

import numpy as np

from tubeflow.core.domain import free_surface_height
from tubeflow.core.stats import batch_means_ci95, linear_fit, t975


def slab_fields(samples, window: Optional[Sequence[float]] = None) -> Dict[str, np.ndarray]:
    """phi(t, z) and q(t, z) on the tube slabs within ``window``: time, z (mid-heights), phi, flow,
    and the axial velocities (m/s, + upward): ``axial_velocity`` = the slab's volume-weighted
    mean, -(volume flux x slab height) / solid volume, and (schema >= 3) ``centreline_velocity``,
    the mean of the centres within one d of the axis (NaN where the file has none)."""
    cols = ["time", "solid_volume", "downward_volume_flow_rate"]
    samples.require("slab_samples", cols, min_rows=1, analysis="waves")
    has_cl = True
    try:
        samples.require("slab_samples", cols + ["centreline_axial_velocity"], min_rows=1, analysis="waves")
        cols = cols + ["centreline_axial_velocity"]
    except Exception:
        has_cl = False
    ss = samples.read("slab_samples", cols)
    zl, zu, vol = samples.geo_array("slab_z_lower"), samples.geo_array("slab_z_upper"), samples.geo_array("slab_volume")
    n = min(zl.size, ss["solid_volume"].shape[1])
    tube = zu[:n] <= samples.tube_length * (1 + 1e-9) + 1e-12
    t = ss["time"]
    sel = np.ones(t.size, bool) if window is None else (t >= window[0]) & (t <= window[1])
    solid = ss["solid_volume"][sel][:, :n][:, tube]
    flux = ss["downward_volume_flow_rate"][sel][:, :n][:, tube]
    h = (zu[:n] - zl[:n])[tube][None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        v_axial = np.where(solid > 0, -flux * h / solid, np.nan)
    v_cl = ss["centreline_axial_velocity"][sel][:, :n][:, tube] if has_cl else np.full(solid.shape, np.nan)
    return dict(time=t[sel], z=0.5 * (zl[:n] + zu[:n])[tube], phi=solid / vol[:n][tube][None, :],
                flow=samples.density * flux, axial_velocity=v_axial, centreline_velocity=v_cl)


def free_surface(samples, window: Optional[Sequence[float]] = None) -> Dict[str, object]:
    """The bed's free surface (tubeflow.core.domain.free_surface_height, half the median tube
    packing fraction) at every slab sample of the window: min, max and whether it stayed at or
    above the tube top (``tube_full``: the feed kept the whole tube filled)."""
    cols = ["time", "solid_volume"]
    samples.require("slab_samples", cols, min_rows=1, analysis="waves")
    ss = samples.read("slab_samples", cols)
    zl, zu, vol = samples.geo_array("slab_z_lower"), samples.geo_array("slab_z_upper"), samples.geo_array("slab_volume")
    n = min(zl.size, ss["solid_volume"].shape[1])
    t = ss["time"]
    sel = np.ones(t.size, bool) if window is None else (t >= window[0]) & (t <= window[1])
    sv = ss["solid_volume"][sel][:, :n]
    tube = zu[:n] <= samples.tube_length * (1 + 1e-9)
    phi_ref = float(np.median(sv[:, tube] / vol[:n][tube][None, :])) if sv.size and tube.any() else float("nan")
    h = np.array([free_surface_height(zl[:n], zu[:n], row, vol[:n], phi_ref) for row in sv])
    if not h.size or not np.isfinite(h).any():
        return dict(min=None, max=None, tube_full=None)
    return dict(min=float(np.nanmin(h)), max=float(np.nanmax(h)), mean=float(np.nanmean(h)),
                tube_full=bool(np.nanmin(h) >= samples.tube_length - 0.5 * samples.particle_diameter))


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


def boundary_flux(samples, window: Optional[Sequence[float]] = None, average_time: float = 0.01) -> Optional[Dict[str, np.ndarray]]:
    """Local mass flow rate (kg/s, + downward) through every slab's lower boundary inside the
    tube, from the cumulative crossing counts, on consecutive intervals of ``average_time``
    (a whole number k >= 1 of sample intervals). Returns time (interval mid-points), z
    (boundary heights), counts [n_int, n_z] (net downward crossings per interval), flow,
    interval (s), mass (kg); None when the file has no crossing counts (schema < 3, or all
    zero)."""
    rec = _crossing_record(samples, window)
    return None if rec is None else _flux_from(rec, average_time)


def _crossing_record(samples, window: Optional[Sequence[float]]) -> Optional[Dict[str, object]]:
    """The cumulative net (down - up) crossings of the tube's slab boundaries in ``window``,
    read once: time, z, net [n_t, n_z], mass; None without crossing counts."""
    cols = ["time", "down_crossings", "up_crossings"]
    if not samples.has("slab_samples", 2):
        return None
    try:
        samples.require("slab_samples", cols, min_rows=2, analysis="waves")
    except Exception:
        return None
    ss = samples.read("slab_samples", cols)
    zl = samples.geo_array("slab_z_lower")
    n = min(zl.size, ss["down_crossings"].shape[1])
    tube = zl[:n] < samples.tube_length * (1 - 1e-9)
    t = ss["time"]
    sel = np.ones(t.size, bool) if window is None else (t >= window[0] - 1e-12) & (t <= window[1] + 1e-12)
    net = (ss["down_crossings"].astype(np.int64) - ss["up_crossings"].astype(np.int64))[sel][:, :n][:, tube]
    t = t[sel]
    if t.size < 2 or not np.any(net[-1] - net[0]):
        return None
    mass = samples.density * math.pi * samples.particle_diameter ** 3 / 6.0
    return dict(time=t, z=zl[:n][tube], net=net, mass=mass)


def _flux_from(rec: Dict[str, object], average_time: float) -> Dict[str, np.ndarray]:
    """:func:`boundary_flux` of a :func:`_crossing_record` on intervals of ``average_time``."""
    t, net, mass = rec["time"], rec["net"], rec["mass"]
    dt_s = float(np.median(np.diff(t)))
    k = max(1, int(round(average_time / dt_s)))
    idx = np.arange(0, t.size, k)
    counts = np.diff(net[idx], axis=0)
    tau = np.diff(t[idx])
    return dict(time=0.5 * (t[idx][1:] + t[idx][:-1]), z=rec["z"], counts=counts,
                flow=mass * counts / tau[:, None], interval=float(k * dt_s), mass=mass)


#: quantile of the block-jackknife interval of the count statistics, calibrated on planted
#: correlated streams (tests/test_coverage_waves.py): with t_{0.975} the log-jackknife covered only
#: 0.87 at a 50 ms correlation time in a 1 s window; t_{0.99, n-1} covers >= 0.955 up to 20 ms and
#: ~0.94 at 50 ms (the long tube's waves: 10-25 Hz)
COUNT_INTERVAL_QUANTILE = 0.99


def count_block_statistics(counts, interval: float, mass: float, n_blocks: int = 4) -> Dict[str, Optional[float]]:
    """Fano factor low and high in the tube (mean over the lowest / highest fifth of the heights)
    and the absolute fluctuation of q high in the tube (std of q, kg/s: the thesis' "intensity of
    the amplitudes"): fano_bottom, fano_top, flow_std_top, each the full-window value with a
    95 % interval [_ci95_low, _ci95_high] and _ci95 = half its width.

    The interval: delete-one-block jackknife over ``n_blocks`` consecutive time blocks on the log
    of the statistic (a variance is skewed and its spread grows with it; per-block values miss
    the variance between blocks: a t-interval over per-block Fano factors covered only 0.75-0.84
    at 20-50 ms correlation times), pseudo-values p_i = n ln(theta) - (n-1) ln(theta_(-i)),
    ln-interval mean(p) +- t_{q, n-1} sd(p)/sqrt(n), q = :data:`COUNT_INTERVAL_QUANTILE`
    (calibrated), back-transformed."""
    from tubeflow.core.stats import t_quantile
    c = np.asarray(counts, float)
    nz = c.shape[1]
    fifth = max(1, nz // 5)
    parts = [idx for idx in np.array_split(np.arange(c.shape[0]), n_blocks) if idx.size >= 2]
    out: Dict[str, Optional[float]] = {}
    n = len(parts)
    # the count statistics of the full window and of each leave-one-block-out subset, once each
    subsets = [np.arange(c.shape[0])] + [np.concatenate([parts[j] for j in range(n) if j != i]) for i in range(n)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        stats = [count_statistics(c[rows], interval, mass) for rows in subsets]
    for name, key, cols in (("fano_bottom", "fano", slice(0, fifth)), ("fano_top", "fano", slice(nz - fifth, nz)),
                            ("flow_std_top", "flow_std", slice(nz - fifth, nz))):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            values = [float(np.nanmean(st[key][cols])) for st in stats]
        full, loo = values[0], values[1:]
        out[name] = full
        out[name + "_ci95"] = out[name + "_ci95_low"] = out[name + "_ci95_high"] = None
        if n < 2 or not (math.isfinite(full) and full > 0):
            continue
        if not all(math.isfinite(x) and x > 0 for x in loo):
            continue
        ps = n * math.log(full) - (n - 1) * np.log(loo)
        half = t_quantile(COUNT_INTERVAL_QUANTILE, n - 1) * float(np.std(ps, ddof=1)) / math.sqrt(n)
        lo, hi = math.exp(float(ps.mean()) - half), math.exp(float(ps.mean()) + half)
        out[name + "_ci95_low"], out[name + "_ci95_high"], out[name + "_ci95"] = lo, hi, 0.5 * (hi - lo)
    return out


def count_statistics(counts, interval: float, mass: float) -> Dict[str, np.ndarray]:
    """Per height, from net crossings per interval n_j(z): the flow statistics (kg/s) and what
    counting noise alone would give. Fano factor F = var(n) / mean(n) (1 for a Poisson stream,
    < 1 for a more regular one, > 1 when crossings bunch: waves); the Poisson baselines of
    max/mean (the median of the largest of n_int Poisson(lambda) counts) and of the fraction
    of empty intervals (exp(-lambda)) tell whether a large max/mean or a stagnant interval is
    more than counting noise."""
    from scipy.stats import poisson
    c = np.asarray(counts, float)
    n_int = c.shape[0]
    lam = c.mean(axis=0)
    var = c.var(axis=0, ddof=1) if n_int > 1 else np.zeros(c.shape[1])
    with np.errstate(invalid="ignore", divide="ignore"):
        fano = np.where(lam > 0, var / lam, np.nan)
        max_over_mean = np.where(lam > 0, c.max(axis=0) / lam, np.nan)
    base = np.full(c.shape[1], np.nan)
    for j, l in enumerate(lam):
        if l > 0:   # median of the max of n_int iid Poisson(l): smallest k with F(k)^n >= 1/2
            base[j] = poisson.ppf(0.5 ** (1.0 / n_int), l) / l
    return dict(mean_count=lam, fano=fano, max_over_mean=max_over_mean, max_over_mean_poisson=base,
                zero_fraction=(c <= 0).mean(axis=0), zero_fraction_poisson=np.exp(-np.maximum(lam, 0.0)),
                flow_mean=mass * lam / interval, flow_std=mass * np.sqrt(var) / interval,
                flow_min=mass * c.min(axis=0) / interval, flow_max=mass * c.max(axis=0) / interval)


def mass_balance(flux: Dict[str, np.ndarray], reference_flow_rate: Optional[float] = None,
                 reference_ci95: Optional[float] = None) -> Dict[str, object]:
    """Time-averaged local flux at every height against the flux through the lowest boundary
    (the orifice plate) over the same intervals: the paired difference series
    d_j(z) = q_j(z) - q_j(0) has a batch-means 95 % interval (tubeflow.core.stats, batches from its
    correlation time), so ``balanced`` says whether the difference is distinguishable from zero
    at that height. Steady flow conserves mass: the difference is only the change of the
    inventory below z over the window, divided by its length. With the orifice flow rate from
    the crossing estimator (``reference_flow_rate``) the lowest boundary's mean is compared too."""
    q = np.asarray(flux["flow"], float)
    if q.shape[0] < 4:
        return dict(balanced=None, reason=f"{q.shape[0]} flux intervals (need >= 4)")
    mean = q.mean(axis=0)
    ci = np.array([batch_means_ci95(q[:, j])["ci95"] for j in range(q.shape[1])], float)
    diff = q - q[:, :1]
    dci = np.array([batch_means_ci95(diff[:, j])["ci95"] if j else 0.0 for j in range(q.shape[1])], float)
    dmean = diff.mean(axis=0)
    ok = np.abs(dmean) <= dci + 1e-300
    ok[0] = True
    out = dict(z=flux["z"], flow_mean=mean, flow_mean_ci95=ci, difference=dmean, difference_ci95=dci,
               within=ok, fraction_within=float(ok[1:].mean()) if ok.size > 1 else 1.0,
               max_abs_relative_difference=float(np.max(np.abs(dmean)) / mean[0]) if mean[0] > 0 else None)
    # with exact 95 % intervals about 1 height in 20 falls outside by chance: balanced means
    # no more than that (and never by more than the interval's own size twice over)
    out["balanced"] = bool(out["fraction_within"] >= 0.9 and np.all(np.abs(dmean) <= 2.0 * dci + 1e-300))
    if reference_flow_rate is not None:
        out["orifice_flow_rate"] = float(reference_flow_rate)
        out["orifice_flow_rate_ci95"] = None if reference_ci95 is None else float(reference_ci95)
        out["plate_minus_orifice"] = float(mean[0] - reference_flow_rate)
    return out


def dominant_frequency(time, field, n_blocks: int = 4, min_periods: float = 3.0) -> Dict[str, object]:
    """Dominant frequency (Hz) of the fluctuations of a [n_t, n_z] field: the peak of the
    periodogram averaged over heights (each height standardised, Hann window), above the
    lowest frequency that fits ``min_periods`` periods in a block. The interval: Student-t over
    the peak frequencies of ``n_blocks`` time blocks. ``peak_to_median`` (peak power / median
    power of the averaged spectrum) says how far the peak stands above a flat (noise) spectrum;
    a peak with peak_to_median < 2 or blocks that disagree (interval > half the frequency) is
    reported as no dominant frequency."""
    t = np.asarray(time, float)
    f = np.asarray(field, float)
    if t.size < 32:
        return dict(frequency=None, frequency_ci95=None, reason=f"{t.size} samples (need >= 32)")
    dt = float(np.median(np.diff(t)))

    def spectrum(block):
        sd = block.std(axis=0)
        keep = sd > 0
        if not keep.any():
            return None, None
        x = (block[:, keep] - block[:, keep].mean(axis=0)) / sd[keep]
        w = np.hanning(x.shape[0])[:, None]
        p = (np.abs(np.fft.rfft(x * w, axis=0)) ** 2).mean(axis=1)
        fr = np.fft.rfftfreq(x.shape[0], dt)
        return fr, p

    def peak(block):
        fr, p = spectrum(block)
        if fr is None:
            return None, None
        lo = min_periods / (block.shape[0] * dt)
        m = fr >= lo
        if m.sum() < 3:
            return None, None
        j = int(np.argmax(p[m]))
        med = float(np.median(p[m]))
        return float(fr[m][j]), (float(p[m][j] / med) if med > 0 else float("inf"))

    f_all, ratio = peak(f)
    if f_all is None:
        return dict(frequency=None, frequency_ci95=None, reason="field does not fluctuate")
    split = np.array_split(np.arange(t.size), n_blocks)
    blocks = [peak(f[idx])[0] for idx in split]
    blocks = [b for b in blocks if b is not None]
    ci = t975(len(blocks) - 1) * float(np.std(blocks, ddof=1)) / math.sqrt(len(blocks)) if len(blocks) >= 2 else float("nan")
    # blocks that agree to the bin cannot give an interval narrower than the bin: floor at half
    # the block spectrum's frequency spacing
    ci = max(ci, 0.5 / (min(len(i) for i in split) * dt))
    out = dict(frequency=f_all, frequency_ci95=ci, block_frequencies=blocks, peak_to_median=ratio,
               resolution=1.0 / (t.size * dt))
    if ratio < 2.0 or not (ci <= 0.5 * f_all):
        out.update(frequency=None, reason=f"no dominant frequency: peak {f_all:.3g} Hz, {ratio:.2g}x the median power, "
                                          f"blocks {', '.join(f'{b:.3g}' for b in blocks)} Hz")
        out["peak_frequency"] = f_all
    return out


def block_growth(z, field_time_blocks) -> Dict[str, object]:
    """Growth rate of the fluctuation amplitude (std over time) with height, with an interval
    that holds when neighbouring heights are correlated: the rate is fitted on each time block
    and the larger of the full fit's interval and the blocks' Student-t interval is reported."""
    z = np.asarray(z, float)
    full = amplitude_growth(z, np.nanstd(np.concatenate(field_time_blocks), axis=0))
    if full.get("growth_rate") is None:
        return full
    rates = [amplitude_growth(z, np.nanstd(b, axis=0)).get("growth_rate") for b in field_time_blocks]
    rates = [r for r in rates if r is not None]
    if len(rates) >= 2:
        bci = t975(len(rates) - 1) * float(np.std(rates, ddof=1)) / math.sqrt(len(rates))
        full["growth_rate_ci95_line"] = full["growth_rate_ci95"]
        full["growth_rate_ci95_blocks"] = bci
        full["growth_rate_ci95"] = max(full["growth_rate_ci95"], bci)
    full["distinguishable_from_zero"] = bool(abs(full["growth_rate"]) > full["growth_rate_ci95"])
    return full


def analyse_waves(samples, window: Optional[Sequence[float]] = None, long_tube_ratio: float = 10.0,
                  flow_average_time: float = 0.01, n_blocks: int = 4,
                  orifice_flow_rate: Optional[float] = None, orifice_flow_rate_ci95: Optional[float] = None) -> Dict[str, object]:
    """Axial profiles, space–time field, wave speed and direction, amplitude growth, dominant
    frequency, flow statistics against counting noise and the mass balance of one file.
    ``long_tube`` tells whether L/D >= ``long_tube_ratio`` (the thesis saw waves grow over
    its 0.3 m tube, L/D = 39); short tubes are analysed too but flagged. The local flow rate
    is the boundary-crossing flux (:func:`boundary_flux`) when the file has it (``flow_source``
    'crossings'), else the slabs' volume flux ('volume_flux')."""
    fld = slab_fields(samples, window)
    if fld["time"].size < 2:
        raise ValueError(f"{samples.path}: /slab_samples has {fld['time'].size} rows in the window (need >= 2)")
    crossings = _crossing_record(samples, window)
    flux = None if crossings is None else _flux_from(crossings, flow_average_time)
    phi_s = axial_statistics(fld["phi"])
    out = dict(z=fld["z"], time=fld["time"], phi=fld["phi"], phi_stats=phi_s,
               long_tube=bool(samples.tube_length / samples.tube_diameter >= long_tube_ratio),
               aspect_ratio=samples.tube_length / samples.tube_diameter)
    if flux is not None:
        cs = count_statistics(flux["counts"], flux["interval"], flux["mass"])
        q_s = dict(mean=cs["flow_mean"], std=cs["flow_std"], min=cs["flow_min"], max=cs["flow_max"],
                   overall_mean=float(np.mean(cs["flow_mean"])))
        out.update(flow_source="crossings", flow_z=flux["z"], flow_time=flux["time"], flow=flux["flow"],
                   flow_interval=flux["interval"], counts=cs)
        out.update(count_block_statistics(flux["counts"], flux["interval"], flux["mass"], n_blocks))
        out["mass_balance"] = mass_balance(flux, orifice_flow_rate, orifice_flow_rate_ci95)
        # speed, spectrum and growth from the finest flux (one sample interval): averaging over
        # flow_average_time would blur waves whose period is shorter
        fine = _flux_from(crossings, 0.0)
        q_field, q_t, q_z = fine["flow"], fine["time"], fine["z"]
        out["flow_fine_interval"] = fine["interval"]
    else:
        q_field = fld["flow"]
        q_s = axial_statistics(q_field)
        out.update(flow_source="volume_flux", flow_z=fld["z"], flow_time=fld["time"], flow=q_field,
                   flow_interval=float(np.median(np.diff(fld["time"]))) if fld["time"].size > 1 else None)
        q_t, q_z = fld["time"], fld["z"]
    out["flow_stats"] = q_s
    with warnings.catch_warnings():        # all-NaN centre-line columns (old files) give NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        out["axial_velocity_stats"] = axial_statistics(fld["axial_velocity"])
        out["centreline_velocity_stats"] = axial_statistics(fld["centreline_velocity"])
    out["free_surface"] = free_surface(samples, window)
    out["speed"] = wave_speed(fld["time"], fld["z"], fld["phi"])
    out["flow_speed"] = wave_speed(q_t, q_z, q_field) if np.shape(q_field)[0] >= 20 else \
        dict(speed=None, speed_ci95=None, direction=None, reason="too few flux intervals")
    out["phi_growth"] = block_growth(fld["z"], [fld["phi"][i] for i in np.array_split(np.arange(fld["time"].size), n_blocks)])
    out["flow_growth"] = block_growth(q_z, [q_field[i] for i in np.array_split(np.arange(np.shape(q_field)[0]), n_blocks)])
    out["frequency"] = dominant_frequency(q_t, q_field, n_blocks=n_blocks)
    out["phi_frequency"] = dominant_frequency(fld["time"], fld["phi"], n_blocks=n_blocks)
    mean_q = q_s["overall_mean"]
    # phi spread per height, (max - min) / mean over time: the median height (the slab at the plate
    # and the one at the free surface are extremes of their own) and the largest
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = (phi_s["max"] - phi_s["min"]) / phi_s["mean"]
        rel_std = phi_s["std"] / phi_s["mean"]
    out["phi_variation"] = float(np.nanmedian(spread)) if np.isfinite(spread).any() else None
    out["phi_variation_max"] = float(np.nanmax(spread)) if np.isfinite(spread).any() else None
    out["phi_std_relative"] = float(np.nanmedian(rel_std)) if np.isfinite(rel_std).any() else None
    out["flow_max_over_mean"] = float(np.nanmax(q_s["max"]) / mean_q) if mean_q else None
    out["flow_min"] = float(np.nanmin(q_s["min"]))
    return out


def wave_record(w: Dict[str, object]) -> Dict[str, object]:
    """The compact (JSON) summary of :func:`analyse_waves`: the wave-table row of one run."""
    sp, fsp, fr = w["speed"], w["flow_speed"], w["frequency"]
    rec = dict(long_tube=w["long_tube"], aspect_ratio=w["aspect_ratio"], flow_source=w["flow_source"],
               flow_interval=w.get("flow_interval"), n_samples=int(np.size(w["time"])),
               speed=sp.get("speed"), speed_ci95=sp.get("speed_ci95"), direction=sp.get("direction"),
               speed_note=sp.get("reason"),
               flow_speed=fsp.get("speed"), flow_speed_ci95=fsp.get("speed_ci95"), flow_direction=fsp.get("direction"),
               flow_speed_note=fsp.get("reason"),
               frequency=fr.get("frequency"), frequency_ci95=fr.get("frequency_ci95"),
               frequency_peak_to_median=fr.get("peak_to_median"), frequency_note=fr.get("reason"),
               frequency_resolution=fr.get("resolution"),
               phi_frequency=w["phi_frequency"].get("frequency"), phi_frequency_ci95=w["phi_frequency"].get("frequency_ci95"),
               phi_growth_rate=w["phi_growth"].get("growth_rate"), phi_growth_rate_ci95=w["phi_growth"].get("growth_rate_ci95"),
               phi_amplitude_ratio=w["phi_growth"].get("amplitude_ratio"),
               phi_growth_distinguishable=w["phi_growth"].get("distinguishable_from_zero"),
               flow_growth_rate=w["flow_growth"].get("growth_rate"), flow_growth_rate_ci95=w["flow_growth"].get("growth_rate_ci95"),
               flow_amplitude_ratio=w["flow_growth"].get("amplitude_ratio"),
               flow_growth_distinguishable=w["flow_growth"].get("distinguishable_from_zero"),
               phi_mean=w["phi_stats"]["overall_mean"], phi_variation=w["phi_variation"],
               phi_variation_max=w["phi_variation_max"],
               free_surface_min=w["free_surface"].get("min"), free_surface_max=w["free_surface"].get("max"),
               tube_full=w["free_surface"].get("tube_full"),
               phi_std_relative=w["phi_std_relative"], flow_max_over_mean=w["flow_max_over_mean"], flow_min=w["flow_min"])
    if "counts" in w:
        c = w["counts"]
        j = int(np.nanargmax(c["max_over_mean"]))
        rec.update(flow_max_over_mean_poisson=float(c["max_over_mean_poisson"][j]),
                   fano_bottom=w["fano_bottom"], fano_bottom_ci95=w["fano_bottom_ci95"],
                   fano_top=w["fano_top"], fano_top_ci95=w["fano_top_ci95"],
                   flow_std_top=w["flow_std_top"], flow_std_top_ci95=w["flow_std_top_ci95"],
                   zero_fraction_max=float(np.nanmax(c["zero_fraction"])),
                   zero_fraction_poisson_at_max=float(c["zero_fraction_poisson"][int(np.nanargmax(c["zero_fraction"]))]))
    if "mass_balance" in w:
        mb = w["mass_balance"]
        rec.update(mass_balance=mb.get("balanced"), mass_balance_fraction_within=mb.get("fraction_within"),
                   mass_balance_max_relative_difference=mb.get("max_abs_relative_difference"),
                   plate_flow_rate=float(mb["flow_mean"][0]) if "flow_mean" in mb else None,
                   plate_flow_rate_ci95=float(mb["flow_mean_ci95"][0]) if "flow_mean_ci95" in mb else None,
                   plate_minus_orifice=mb.get("plate_minus_orifice"))
    return rec

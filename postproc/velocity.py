"""Radial profile of the axial velocity and its Gaussian fit (thesis eq. 22).

* :func:`ring_edges` — annular rings, thinner near the wall (configurable).
* :func:`ring_velocity_profile` — ensemble average per ring over the steady window. The
  crossings are flux-weighted (a fast particle crosses more often), so the default average is
  the number-density-weighted one, v = sum(-sign(v_z,i)) / sum(1/|v_z,i|) (net downward
  crossings over the summed inverse speeds; for downward-only crossings the harmonic mean).
  ``average="arithmetic"`` gives the thesis' plain mean of the crossing velocities.
  Intervals from batch means over time.
* :func:`gaussian_profile`, :func:`fit_gaussian_profile` — eq. 22 and its fit with R².
* :func:`ring_kernel`, :func:`kernel_gaussian` — what the solid-volume-weighted rings of
  ``/ring_samples`` measure of a centre field (the caps of the wall spheres spill beyond
  R - d/2), and eq. 22 seen through them: the model fitted to ring profiles.
* :func:`shear_band` — the shear band read off a measured ring profile (no fit, no level):
  twice the gradient-weighted mean distance from the wall, with its interval.
* :func:`profile_characteristics` — slip and centre velocity, mean velocity from the flow
  rate, eq. 22's shear-band thickness (the distance to ``band_level`` of v_c - v_slip on the
  fit) and wall shear rate, with intervals.

Velocities are *downward* speeds (m/s, positive down, v = -v_z), the thesis' profile
"inverted about the x-axis".
"""
from __future__ import annotations

import math
import warnings
from typing import Dict, Optional, Sequence

import numpy as np

from tubeflow.core.coarse import ring_edges, sphere_annulus_volumes  # noqa: F401  (one definition of the rings)
from tubeflow.core.domain import polygon_area_fraction
from tubeflow.core.stats import Z975, batch_indices, best_of_starts, fit_curve, propagate, t975


def ring_velocity_profile(r, vz, time, edges, window: Optional[Sequence[float]] = None,
                          n_batches: int = 10, average: str = "harmonic", min_crossings: int = 5,
                          min_speed: float = 1e-4) -> Dict[str, np.ndarray]:
    """Ensemble-averaged downward speed per ring.

    r, vz, time: crossing radius (m), axial velocity (m/s), time (s); edges: ring edges (m);
    window: [t0, t1] (s) to use (default all). Returns r (the crossings' number-weighted mean
    radius per ring), r_lower, r_upper, velocity, velocity_ci95 (batch means), count. Rings
    with fewer than ``min_crossings`` crossings get NaN. ``min_speed`` (m/s) bounds 1/|v_z|.
    """
    if average not in ("harmonic", "arithmetic"):
        raise ValueError(f"ring_velocity_profile: average = {average!r}, allowed 'harmonic' or 'arithmetic'")
    r = np.asarray(r, dtype=float)
    vz = np.asarray(vz, dtype=float)
    time = np.asarray(time, dtype=float)
    if window is not None:
        sel = (time >= window[0]) & (time < window[1])
        r, vz, time = r[sel], vz[sel], time[sel]
    edges = np.asarray(edges, dtype=float)
    n_r = edges.size - 1
    ring = np.clip(np.searchsorted(edges, r, side="right") - 1, 0, n_r - 1)
    inside = (r >= edges[0]) & (r <= edges[-1])
    inv = 1.0 / np.maximum(np.abs(vz), min_speed)
    down = -np.sign(vz)

    def estimate(mask):
        num = np.bincount(ring[mask], weights=down[mask] if average == "harmonic" else -vz[mask], minlength=n_r)
        den = np.bincount(ring[mask], weights=inv[mask] if average == "harmonic" else np.ones(mask.sum()), minlength=n_r)
        rr = np.bincount(ring[mask], weights=(inv[mask] if average == "harmonic" else 1.0) * r[mask], minlength=n_r)
        with np.errstate(invalid="ignore", divide="ignore"):
            return num / den, rr / den

    v, r_mean = estimate(inside)
    count = np.bincount(ring[inside], minlength=n_r)
    order = np.argsort(time)
    blocks = []
    for idx in batch_indices(order.size, n_batches):
        m = np.zeros(r.size, dtype=bool)
        m[order[idx]] = True
        blocks.append(estimate(m & inside)[0])
    blocks = np.array(blocks)
    nb = np.sum(np.isfinite(blocks), axis=0)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # rings empty in some batches
        sd = np.nanstd(blocks, axis=0, ddof=1)
    ci = np.array([t975(k - 1) * s / math.sqrt(k) if k >= 2 else np.nan for k, s in zip(nb, sd)])
    few = count < min_crossings
    v[few] = np.nan
    ci[few] = np.nan
    mid = 0.5 * (edges[:-1] + edges[1:])
    r_mean = np.where(np.isfinite(r_mean), r_mean, mid)
    return dict(r=r_mean, r_lower=edges[:-1], r_upper=edges[1:], velocity=v, velocity_ci95=ci,
                count=count, average=average)


def gaussian_profile(r, A: float, B: float, Y: float, Z: float):
    """Eq. 22: v(r) = A exp(-((r - B) / Y)²) + Z (m/s); A, Z in m/s, B, Y in m."""
    return A * np.exp(-((np.asarray(r, dtype=float) - B) / Y) ** 2) + Z


_GL8_X, _GL8_W = np.polynomial.legendre.leggauss(8)


def ring_mean_radius(r_lower, r_upper) -> np.ndarray:
    """Area-weighted mean radius of annuli r_lower <= r < r_upper: (2/3)(r2³ - r1³)/(r2² - r1²)."""
    r1, r2 = np.asarray(r_lower, dtype=float), np.asarray(r_upper, dtype=float)
    return 2.0 / 3.0 * (r2 ** 3 - r1 ** 3) / (r2 ** 2 - r1 ** 2)


def ring_averaged_gaussian(r_lower, r_upper, A: float, B: float, Y: float, Z: float) -> np.ndarray:
    """Eq. 22 averaged over each annulus with the area weight r (what a ring average of a
    uniformly filled ring measures): int v(r) r dr / int r dr, 8-point Gauss-Legendre per ring."""
    r1, r2 = np.asarray(r_lower, dtype=float), np.asarray(r_upper, dtype=float)
    h = 0.5 * (r2 - r1)
    rr = (0.5 * (r1 + r2))[:, None] + h[:, None] * _GL8_X[None, :]
    w = _GL8_W[None, :] * rr
    return np.sum(w * gaussian_profile(rr, A, B, Y, Z), axis=1) / np.sum(w, axis=1)


def ring_kernel(r_lower, r_upper, particle_radius: float, slip_radius: float, n_nodes: int = 801):
    """What a solid-volume-weighted ring measures (``/ring_samples``, :mod:`postproc.profiles`).

    Ring j of the measuring zone holds the part V_j(s) of every sphere (radius a) whose centre
    lies at distance s from the axis, so with the centres spread uniformly over the
    cross-section 0 <= s <= r_s = R - a its velocity is the kernel average of the centre field
    v(s):  v_j = int K_j(s) v(s) ds / int K_j(s) ds,  K_j(s) = s V_j(s)
    (V_j: :func:`tubeflow.core.coarse.sphere_annulus_volumes`, exact sphere-shell volumes). The caps
    of the wall-touching spheres spill into the rings beyond r_s; the innermost ring averages
    the spheres within a of the axis. Returns (s nodes (n,), K (n_rings, n) with rows summing
    to 1: trapezoid weights included), so that ``K @ v(s)`` is the ring profile of a field."""
    edges = np.append(np.asarray(r_lower, dtype=float), float(np.asarray(r_upper, dtype=float)[-1]))
    s = np.linspace(0.0, float(slip_radius), int(n_nodes))
    w = np.full(s.size, s[1] - s[0])
    w[[0, -1]] *= 0.5
    K = ((s * w)[:, None] * sphere_annulus_volumes(s, particle_radius, edges)).T
    tot = K.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return s, np.where(tot > 0, K / tot, np.nan)


def kernel_gaussian(kernel, A: float, B: float, Y: float, Z: float) -> np.ndarray:
    """Eq. 22 of the centre radius, v(s) = A exp(-((s - B)/Y)²) + Z, as the volume-weighted
    rings measure it: K @ v(s) with ``kernel`` = :func:`ring_kernel`'s (s, K)."""
    s, K = kernel
    return K @ gaussian_profile(s, A, B, Y, Z)


def _kernel_gaussian_jacobian(kernel, A, B, Y, Z):
    s, K = kernel
    return K @ _gaussian_jacobian(s, A, B, Y, Z)


def _gaussian_jacobian(r, A, B, Y, Z):
    """d eq.22 / d(A, B, Y, Z) at r, shape r.shape + (4,)."""
    r = np.asarray(r, dtype=float)
    u = (r - B) / Y
    e = np.exp(-u * u)
    return np.stack([e, A * e * 2 * u / Y, A * e * 2 * u * u / Y, np.ones_like(r)], axis=-1)


def _ring_gaussian_jacobian(r_lower, r_upper, A, B, Y, Z):
    """Jacobian of :func:`ring_averaged_gaussian`, shape (n_rings, 4)."""
    r1, r2 = np.asarray(r_lower, dtype=float), np.asarray(r_upper, dtype=float)
    h = 0.5 * (r2 - r1)
    rr = (0.5 * (r1 + r2))[:, None] + h[:, None] * _GL8_X[None, :]
    w = _GL8_W[None, :] * rr
    return np.sum(w[:, :, None] * _gaussian_jacobian(rr, A, B, Y, Z), axis=1) / np.sum(w, axis=1)[:, None]


def fit_gaussian_profile(r, velocity, velocity_ci95=None, tube_radius: Optional[float] = None,
                         ring_bounds: Optional[Sequence[Sequence[float]]] = None,
                         batch_velocities=None, kernel=None) -> Dict[str, object]:
    """Fit eq. 22 to a ring profile (NaN rings dropped), weighted by the rings' intervals
    when given. Several starts (B at the axis, mid-radius, the profile maximum); the best
    is kept. Returns A, B, Y, Z, their ``ci95`` dict, ``cov``, ``r2``, ``n_points``.

    ``ring_bounds`` = (r_lower, r_upper): the data are ring averages, and the model is eq. 22
    averaged over each ring (:func:`ring_averaged_gaussian`) instead of its value at r.

    ``kernel`` = (s, K) of :func:`ring_kernel`: the data are solid-volume-weighted rings, and
    the model is eq. 22 of the centre radius seen through the rings (:func:`kernel_gaussian`);
    it takes precedence over ``ring_bounds``. ``at_bound`` lists the parameters the fit left on
    a bound (Y = 20 R: the "Gaussian" is a parabola over the tube), whose values and intervals
    describe the bound, not the profile.

    ``batch_velocities`` (n_batches, n_rings): the same profile from each of n_b contiguous
    time batches (long enough to be nearly independent). The parameter intervals are then
    batch means of the fit: every batch profile is fitted the same way (started from the
    full fit), and ci95 = t_{0.975, n_ok - 1} sd(p_b) / sqrt(n_ok) over the n_ok batch fits
    that converged; ``cov`` = cov(p_b) / n_ok. This stays honest when the rings fluctuate
    together (e.g. the whole profile scales with the flow rate), which the covariance of the
    one fit, scaled by the scatter of the rings about the curve, cannot see; that interval is
    kept as ``ci95_fit``. ``interval`` says which one ``ci95`` is. With batches the fits are
    unweighted (``velocity_ci95`` is ignored): ring intervals estimated from the same few
    batches are noisy, and weights that follow the noise of the data make the batch fits
    scatter less than the full fit errs (measured: coverage 92 % weighted, 95-97 % unweighted).
    """
    r = np.asarray(r, dtype=float)
    v = np.asarray(velocity, dtype=float)
    good = np.isfinite(r) & np.isfinite(v)
    sig = None
    if velocity_ci95 is not None and batch_velocities is None:
        sig = np.asarray(velocity_ci95, dtype=float)[good]
    if kernel is not None:
        sub = (kernel[0], np.asarray(kernel[1], dtype=float)[good])
        model = lambda idx, A, B, Y, Z: kernel_gaussian((sub[0], sub[1][idx.astype(int)]), A, B, Y, Z)
        jac = lambda idx, A, B, Y, Z: _kernel_gaussian_jacobian((sub[0], sub[1][idx.astype(int)]), A, B, Y, Z)
    elif ring_bounds is not None:
        lo = np.asarray(ring_bounds[0], dtype=float)[good]
        hi = np.asarray(ring_bounds[1], dtype=float)[good]
        model = lambda idx, A, B, Y, Z: ring_averaged_gaussian(lo[idx.astype(int)], hi[idx.astype(int)], A, B, Y, Z)
        jac = lambda idx, A, B, Y, Z: _ring_gaussian_jacobian(lo[idx.astype(int)], hi[idx.astype(int)], A, B, Y, Z)
    else:
        model = None
        jac = _gaussian_jacobian
    r, v = r[good], v[good]
    if r.size < 5:
        raise ValueError(f"Gaussian fit (eq. 22) needs at least 5 rings with data, got {r.size}")
    x = np.arange(r.size, dtype=float) if model is not None else r
    func = model if model is not None else gaussian_profile
    R = tube_radius if tube_radius else float(r.max())
    bounds = ([-np.inf, -2 * R, 1e-3 * R, -np.inf], [np.inf, 2 * R, 20 * R, np.inf])
    vmin, vmax = float(v.min()), float(v.max())
    starts = [(B0, Y0) for B0 in (0.0, 0.5 * R, float(r[np.argmax(v)])) for Y0 in (0.3 * R, 0.7 * R, 1.5 * R)]
    f = best_of_starts(lambda s0: fit_curve(func, x, v, p0=[vmax - vmin + 1e-9, s0[0], s0[1], vmin], sigma=sig,
                                            bounds=bounds, names=["A", "B", "Y", "Z"], jac=jac),
                       starts, sigma=sig, what="Gaussian fit (eq. 22)")
    out = dict(f["params"])
    out.update(r2=f["r2"], ci95=f["ci95"], ci95_fit=dict(f["ci95"]), cov=f["cov"].tolist(), n_points=int(r.size),
               popt=f["popt"].tolist(), interval="fit covariance scaled by the scatter of the rings (t, n - 4 dof)",
               at_bound=_at_bound(f["popt"], bounds, ["A", "B", "Y", "Z"]))
    if batch_velocities is not None:
        out.update(_batch_fit_intervals(func, x, np.asarray(batch_velocities, dtype=float)[:, good], sig, f["popt"],
                                        bounds, ["A", "B", "Y", "Z"], jac=jac))
    return out


def _at_bound(p, bounds, names, rel: float = 1e-6):
    """Names of the parameters within ``rel`` (relative to the bound) of a finite bound."""
    out = []
    for x, lo, hi, n in zip(p, bounds[0], bounds[1], names):
        for b in (lo, hi):
            if math.isfinite(b) and abs(x - b) <= rel * max(abs(b), 1e-300):
                out.append(n)
    return out


def _batch_fit_intervals(func, x, batches, sig, p_full, bounds, names, jac=None) -> Dict[str, object]:
    """Batch means of a fit's parameters: fit each batch's profile (from the full fit's
    parameters), ci95 = t_{0.975, n-1} sd / sqrt(n), cov = cov / n over the converged fits."""
    ps = []
    for vb in batches:
        ok = np.isfinite(vb)
        if ok.sum() < len(names) + 1:
            continue
        try:
            fb = fit_curve(func, x[ok], vb[ok], p0=list(p_full), sigma=None if sig is None else sig[ok], bounds=bounds,
                           names=names, jac=jac)
        except ValueError:
            continue
        ps.append(fb["popt"])
    n_ok = len(ps)
    if n_ok < 3:
        return dict(n_batch_fits=n_ok, interval="fit covariance (too few batch fits converged)")
    P = np.array(ps)
    cov = np.cov(P, rowvar=False) / n_ok
    half = t975(n_ok - 1) * np.sqrt(np.diag(cov))
    return dict(ci95=dict(zip(names, map(float, half))), cov=cov.tolist(), n_batch_fits=n_ok, ci95_dof=n_ok - 1,
                batch_params={k: P[:, i].tolist() for i, k in enumerate(names)},
                cov_propagation=(cov * (t975(n_ok - 1) / Z975) ** 2).tolist(),
                interval=f"batch means of the fit over {n_ok} time batches (t, {n_ok - 1} dof)")


_GRID = np.linspace(0.0, 1.0, 2001)


def _max_velocity(p, r_slip: float) -> float:
    """Maximum of the fitted profile over 0 <= r <= r_slip."""
    return float(np.max(gaussian_profile(_GRID * r_slip, *p)))


def _band_thickness(p, r_slip: float, level: float) -> float:
    """Distance (m) from r_slip inward until (v - v_slip)/(v_max - v_slip) first reaches ``level``."""
    grid = _GRID * r_slip
    v = gaussian_profile(grid, *p)
    vs, vmax = v[-1], float(v.max())
    if not abs(vmax - vs) > 0:
        return float("nan")
    norm = (v - vs) / (vmax - vs)
    above = np.where(norm >= level)[0]      # the outermost radius at or above the level
    i = int(above[-1])
    if i == grid.size - 1:
        return 0.0
    # linear interpolation between grid[i] (>= level) and grid[i+1] (< level)
    x0, x1, y0, y1 = grid[i], grid[i + 1], norm[i], norm[i + 1]
    r_level = x0 + (level - y0) * (x1 - x0) / (y1 - y0) if y1 != y0 else x0
    return float(r_slip - r_level)


def profile_characteristics(fit: Dict[str, object], tube_radius: float, particle_diameter: float,
                            mass_flow_rate: Optional[float] = None, bulk_density: Optional[float] = None,
                            band_level: float = 0.9, polygon_sides: int = 0) -> Dict[str, object]:
    """Slip velocity, centre velocity, shear band and wall shear rate from an eq. 22 fit.

    * v_slip = v(r_s), r_s = R - d/2: speed of the particles touching the wall;
    * v_c = max of v over [0, r_s]: the centre (maximum) speed, thesis Fig. 5.9 — equal to the
      axis speed v(0) (also reported, ``axis_velocity``) when the fitted peak sits on the axis
      (B <= 0), and robust when a noisy fit puts it slightly off-axis;
    * shear-band thickness delta: the distance from r_s inward over which the normalised
      profile (v - v_slip)/(v_c - v_slip) rises from 0 to ``band_level``; reported in m and
      in particle diameters;
    * wall shear rate gamma_w = |dv/dr| at r_s = |2 A (r_s - B) / Y² exp(-((r_s - B)/Y)²)| (1/s);
    * mean velocity from the flow rate v_mean = W / (rho_b A) if W and rho_b are given, A the
      cross-section actually built (pi R² for ``polygon_sides`` = 0, else the n-gon's).
    Intervals by Monte Carlo over the fit covariance.
    """
    p = np.asarray(fit["popt"] if "popt" in fit else [fit[k] for k in "ABYZ"], dtype=float)
    # batch-fit intervals carry a t-scaled covariance for the (normal) Monte Carlo propagation
    cov = np.asarray(fit.get("cov_propagation", fit.get("cov", np.full((4, 4), np.nan))), dtype=float)
    rs = tube_radius - 0.5 * particle_diameter

    def shear_rate(q):
        A, B, Y, Z = q
        return abs(2 * A * (rs - B) / Y ** 2 * math.exp(-((rs - B) / Y) ** 2))

    out = {}
    for name, func in (("slip_velocity", lambda q: float(gaussian_profile(rs, *q))),
                       ("centre_velocity", lambda q: _max_velocity(q, rs)),
                       ("axis_velocity", lambda q: float(gaussian_profile(0.0, *q))),
                       ("shear_band_thickness", lambda q: _band_thickness(q, rs, band_level)),
                       ("wall_shear_rate", shear_rate)):
        val, half = propagate(func, p, cov, n_draws=1000)
        out[name], out[name + "_ci95"] = val, half
    out["shear_band_thickness_d"] = out["shear_band_thickness"] / particle_diameter
    out["shear_band_thickness_d_ci95"] = out["shear_band_thickness_ci95"] / particle_diameter
    out["band_level"] = band_level
    out["slip_radius"] = rs
    if mass_flow_rate is not None and bulk_density:
        area = math.pi * tube_radius ** 2 * polygon_area_fraction(polygon_sides)
        out["mean_velocity_from_flow_rate"] = mass_flow_rate / (bulk_density * area)
    else:
        out["mean_velocity_from_flow_rate"] = None
    return out


def _band_of(v, dr, gap: float) -> float:
    """Band width (m) of one ring profile ``v`` (rings from the axis to the wall, widths ``dr``):
    2 [sum_j (v_c - v_j) dr_j - gap (v_c - v_s)] / (v_c - v_s), v_c = v[0], v_s = v[-1]."""
    vc, vs = v[0], v[-1]
    if not abs(vc - vs) > 0:
        return float("nan")
    return float(2.0 * (np.sum((vc - v) * dr) - gap * (vc - vs)) / (vc - vs))


def _band_gradient(v, dr, gap: float) -> np.ndarray:
    """d band / d v_j of :func:`_band_of` (the band is a ratio of two linear forms of v)."""
    vc, vs = v[0], v[-1]
    den = vc - vs
    num = np.sum((vc - v) * dr) - gap * den
    dnum = -dr.copy()
    dnum[0] += dr.sum() - gap
    dnum[-1] += gap
    dden = np.zeros(v.size)
    dden[0], dden[-1] = 1.0, -1.0
    return 2.0 * (dnum * den - num * dden) / den ** 2


def shear_band(velocity, r_lower, r_upper, tube_radius: float, particle_diameter: float, velocity_ci95=None,
               batch_velocities=None, dof: int = 9, centre_based: bool = False) -> Dict[str, object]:
    """Shear-band width from the measured ring profile itself (thesis section 5.1: "the shear
    region ... had significant magnitudes of velocity gradient ... roughly 1-2 particle diameters
    from the wall"), with no fit and no level.

    The band is the layer that holds the velocity gradient: twice the gradient-weighted mean
    distance from the wall,  delta = 2 int (r_s - r) |dv/dr| dr / (v_c - v_s)
    = 2 int_0^{r_s} (v_c - v(r)) dr / (v_c - v_s)  (integration by parts), so a plug with a
    linear wall layer of width w gives delta = w exactly, an exponential layer of length l
    gives 2 l. v_c is the innermost (axis) ring, v_s the outermost ring (the caps of the
    wall-touching particles: the slip velocity as the rings measure it), r_s = R - d/2. On
    the rings (piecewise constant, widths dr_j, from the axis to R) the integral runs to R and
    the strip R - r_s beyond the centres is taken off at v_s:
        delta = 2 [sum_j (v_c - v_j) dr_j - (R - r_s)(v_c - v_s)] / (v_c - v_s).
    The band is invariant under v -> a v + b, so a fluctuation shared by the whole profile
    (it breathes with the flow rate) does not enter it. For a wall layer of the centre field
    seen through solid-volume-weighted rings (:func:`ring_kernel`) it returns the field's
    band within 0.1 d for bands of 1-4 d; a layer of 0.5 d (thinner than a particle radius) is
    smeared by the caps and reads 0.38-0.47 d (tests/test_shear_band.py).

    Interval (95 %):
    * ``batch_velocities`` (n_b, n_rings): batch means of the band of each batch's profile,
      t_{0.975, n_b-1} sd / sqrt(n_b) (``interval`` = "batch means");
    * else from ``velocity_ci95`` (each ring's batch-means half-width on ``dof`` dof, which
      holds the shared fluctuation as well): the part of the ring intervals proportional to
      the velocity, c = min_j ci_j / |v_j| (the largest multiplicative common part they allow),
      is taken off, s_j² = ci_j² - (c v_j)², and the rest propagated as independent
      (linearised), half-width t_{0.975, dof} sqrt(sum_j (d delta/d v_j s_j / t)²).
    ``centre_based``: the rings hold particle centres (the plane-crossing profile, rings by the
    crossing radius): the rings beyond r_s are empty and dropped, the last one ends at r_s, and
    no strip is taken off (v_s: the outermost ring with centres). That ring (0.25 d wide by
    default) averages the wall layer over its width, so a linear layer reads 0.13-0.17 d wider
    than the field's band (tests/test_shear_band.py).

    Returns shear_band_thickness (m) and _ci95, the same in particle diameters (``_d``),
    centre_velocity, slip_velocity (ring values), interval, definition.
    """
    v = np.asarray(velocity, dtype=float)
    lo, hi = np.asarray(r_lower, dtype=float), np.asarray(r_upper, dtype=float)
    d = float(particle_diameter)
    gap = 0.5 * d                      # R - r_s: the strip beyond the outermost centres
    if centre_based:
        rs = float(tube_radius) - 0.5 * d
        keep = lo < rs
        n = int(np.argmin(np.isfinite(v[keep]))) if not np.all(np.isfinite(v[keep])) else int(keep.sum())
        v, lo, hi, gap = v[:n], lo[:n], np.minimum(hi[:n], rs), 0.0
        velocity_ci95 = None if velocity_ci95 is None else np.asarray(velocity_ci95, dtype=float)[:n]
        batch_velocities = None if batch_velocities is None else np.asarray(batch_velocities, dtype=float)[:, :n]
    out = dict(definition="2 int (v_c - v) dr / (v_c - v_s) over the ring profile (v_c: axis ring, v_s: wall ring)",
               centre_velocity=float(v[0]) if v.size else float("nan"),
               slip_velocity=float(v[-1]) if v.size else float("nan"))
    nan = dict(shear_band_thickness=float("nan"), shear_band_thickness_ci95=float("nan"),
               shear_band_thickness_d=float("nan"), shear_band_thickness_d_ci95=float("nan"))
    if v.size < 3 or not np.all(np.isfinite(v)):
        return dict(out, **nan, interval="no band: a ring without velocity")
    dr = hi - lo
    band = _band_of(v, dr, gap)
    half = float("nan")
    if batch_velocities is not None:
        bv = np.asarray(batch_velocities, dtype=float)
        bands = np.array([_band_of(b, dr, gap) for b in bv if np.all(np.isfinite(b))])
        bands = bands[np.isfinite(bands)]
        if bands.size >= 3:
            half = t975(bands.size - 1) * float(np.std(bands, ddof=1)) / math.sqrt(bands.size)
            out["interval"] = f"batch means of the band over {bands.size} time batches (t, {bands.size - 1} dof)"
    if not math.isfinite(half) and velocity_ci95 is not None:
        ci = np.asarray(velocity_ci95, dtype=float)
        if np.all(np.isfinite(ci)):
            with np.errstate(invalid="ignore", divide="ignore"):
                c = float(np.nanmin(ci / np.abs(v)))
            s = np.sqrt(np.clip(ci ** 2 - (c * v) ** 2, 0.0, None)) / t975(dof)
            half = t975(dof) * float(np.sqrt(np.sum((_band_gradient(v, dr, gap) * s) ** 2)))
            out["interval"] = (f"ring intervals less their common multiplicative part ({100 * c:.3g} % of v), "
                               f"independent, linearised (t, {dof} dof)")
    out.update(shear_band_thickness=band, shear_band_thickness_ci95=half, shear_band_thickness_d=band / d,
               shear_band_thickness_d_ci95=half / d)
    return out


def normalised_profile(velocity, slip_velocity: float, centre_velocity: float):
    """(v - v_slip) / (v_c - v_slip), the ordinate of thesis Fig. 5.10 (v_c: centre/maximum speed)."""
    return (np.asarray(velocity, dtype=float) - slip_velocity) / (centre_velocity - slip_velocity)


def analyse_velocity_profile(samples, window: Optional[Sequence[float]] = None, plane: Optional[int] = None,
                             edges: Optional[Sequence[float]] = None, average: str = "harmonic",
                             mass_flow_rate: Optional[float] = None, bulk_density: Optional[float] = None,
                             ring_options: Optional[Dict[str, float]] = None, n_batches: int = 10) -> Dict[str, object]:
    """Ring profile + eq. 22 fit + characteristics for one sample file. ``plane`` selects a
    measuring plane (default: all planes pooled — fully developed flow is the same at each).
    The shear band is read off the ring profile (:func:`shear_band`, rings by centre); eq. 22's
    band is kept as ``gaussian_shear_band_thickness_d``."""
    cols = ["time", "plane", "r", "vz"]
    samples.require("plane_crossings", cols, min_rows=1, analysis="velocity profile")
    pc = samples.read("plane_crossings", cols)
    sel = np.ones(pc["time"].size, dtype=bool) if plane is None else pc["plane"] == plane
    R, d = samples.tube_radius, samples.particle_diameter
    edges = np.asarray(edges, dtype=float) if edges is not None else ring_edges(R, d, **(ring_options or {}))
    prof = ring_velocity_profile(pc["r"][sel], pc["vz"][sel], pc["time"][sel], edges, window=window, average=average,
                                 n_batches=n_batches)
    n_used = int(np.sum(prof["count"]))
    fit = fit_gaussian_profile(prof["r"], prof["velocity"], prof["velocity_ci95"], tube_radius=R)
    ch = profile_characteristics(fit, R, d, mass_flow_rate, bulk_density, polygon_sides=samples.polygon_sides)
    band = shear_band(prof["velocity"], prof["r_lower"], prof["r_upper"], R, d, velocity_ci95=prof["velocity_ci95"],
                      dof=n_batches - 1, centre_based=True)
    ch["gaussian_shear_band_thickness_d"] = ch["shear_band_thickness_d"]
    ch["gaussian_shear_band_thickness_d_ci95"] = ch["shear_band_thickness_d_ci95"]
    ch.update({k: band[k] for k in ("shear_band_thickness", "shear_band_thickness_ci95", "shear_band_thickness_d",
                                    "shear_band_thickness_d_ci95")})
    ch["shear_band_definition"] = band["definition"] + " (rings by centre, to r_s)"
    ch["shear_band_interval"] = band.get("interval")
    ch["band_level"] = None
    prof["normalised"] = normalised_profile(prof["velocity"], ch["slip_velocity"], ch["centre_velocity"])
    return dict(profile=prof, gaussian=fit, characteristics=ch, n_crossings=n_used, plane=plane,
                edges=edges.tolist())

"""Wall stresses against depth, the Janssen fit (eq. 24) and the effective wall friction (eq. 23).

Wall stresses vs depth, Janssen fit (thesis eq. 24) and the effective wall friction from
the Mohr–Coulomb relation (eq. 23) in the saturated zone.

Depth is measured down from the tube inlet (the funnel neck), depth = tube_length - z, as in
the thesis' Fig. 5.13–5.14. Wall normal stress sigma_w = normal_force / segment area, shear
stress tau_w = shear_force / area (positive: the wall holds the bed up).

Eq. 24 (static bed, Janssen):  P(z) = (rho_b g R_t / (2 mu_eff)) (1 - exp(-2 mu_eff z / R_t)).

The fit here keeps eq. 24's saturation stress P_sat = rho_b g R_t / (2 mu_eff), which is the
axial force balance of the saturated zone (wall shear carries the weight: tau_w = rho_b g R_t / 2,
and eq. 23 tau_w = mu_eff sigma_w), but lets the e-folding length lambda be free, since
Janssen's stress ratio K enters it, lambda = R_t / (2 K mu_eff) (K = 1 gives eq. 24 exactly),
and adds the stress sigma_0 the funnel above imposes at the inlet:

    sigma_w(depth) = P_sat (1 - exp(-depth / lambda)) + sigma_0 exp(-depth / lambda).

``saturation_length`` is lambda (m); the depth where 95 % of saturation is reached is
3 lambda. Segments within ``exclude_bottom`` of the orifice plate (default: one orifice
diameter, where the converging flow disturbs the stress) are left out of the fit; the fit is
repeated with 1, 2 and 3 tube diameters cut (``saturation_length_exclude_{n}D`` and its
``_ci95``) so that a report can say whether this choice moves lambda by more than its interval.

Where the bed's free surface sinks into the tube (a recirculating feed whose inventory is
partly airborne), the tube-top datum leaves an empty top that sigma_0 < 0 must absorb; eq. 24
as written, with zero stress at the free surface and depth measured from it, is then fitted as
well (``free_surface_*``; see :func:`analyse_walls`).
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Sequence

import numpy as np

from tubeflow.core.stats import (batch_indices, batch_plan, best_of_starts, fit_curve, integrated_autocorrelation_time,
                                  t975, time_average)


def janssen_wall_stress(depth, mu_eff: float, saturation_length: float, bulk_density: float, g: float,
                        tube_radius: float, top_stress: float = 0.0):
    """Eq. 24 generalised (module docstring): sigma_w(depth) (Pa)."""
    p_sat = bulk_density * g * tube_radius / (2.0 * mu_eff)
    e = np.exp(-np.asarray(depth, float) / saturation_length)
    return p_sat * (1.0 - e) + top_stress * e


def mohr_coulomb_friction(shear_stress, normal_stress):
    """Eq. 23: mu_eff = tau_w / sigma_w."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(shear_stress, float) / np.asarray(normal_stress, float)


def fit_janssen(depth, normal_stress, bulk_density: float, g: float, tube_radius: float,
                normal_stress_ci95=None, fit_top_stress: bool = True, batch_stresses=None) -> Dict[str, object]:
    """Fit the generalised eq. 24 to a wall normal-stress profile.

    Returns mu_eff, saturation_length (lambda, m), top_stress (Pa), their ci95, the
    saturation stress P_sat = rho_b g R / (2 mu_eff) with ci95, janssen_K = R / (2 mu_eff lambda),
    saturation_depth_95 = 3 lambda, r2, n_points.

    ``batch_stresses`` (n_batches, n_points): the profile of each of n_b contiguous time
    batches. The intervals are then batch means of the fit: each batch profile is fitted the
    same way (started from the full fit), ci95 = t_{0.975, n_ok-1} sd(p_b) / sqrt(n_ok).
    Wall stresses fluctuate together along the tube (the whole column loads and unloads), so
    the scatter of the time-averaged segments about the curve, which scales the one fit's
    covariance, understates the uncertainty; that interval is kept as ``<name>_ci95_fit``.
    ``interval`` says which one ``<name>_ci95`` is. With batches the fits are unweighted
    (``normal_stress_ci95`` is ignored): per-segment intervals estimated from the same few
    batches are noisy, and weights that follow the noise of the data make the batch fits
    scatter less than the full fit errs (measured: 0.78 x the true standard error).
    """
    z = np.asarray(depth, float)
    s = np.asarray(normal_stress, float)
    good = np.isfinite(z) & np.isfinite(s)
    sig = None if (normal_stress_ci95 is None or batch_stresses is not None) else np.asarray(normal_stress_ci95, float)[good]
    z, s = z[good], s[good]
    n_par = 3 if fit_top_stress else 2
    if z.size < n_par + 1:
        raise ValueError(f"Janssen fit (eq. 24) needs at least {n_par + 1} wall segments, got {z.size}")
    pref = bulk_density * g * tube_radius / 2.0
    s_max = float(np.max(s))
    mu0 = pref / s_max if s_max > 0 else 0.5
    lam0 = max(float(np.ptp(z)) / 3.0, 1e-6)
    span = max(float(z.max()), 1e-6)
    if fit_top_stress:
        func = lambda x, mu, lam, top: janssen_wall_stress(x, mu, lam, bulk_density, g, tube_radius, top)
        p0, names = [mu0, lam0, max(float(s[np.argmin(z)]), 0.0)], ["mu_eff", "saturation_length", "top_stress"]
        bounds = ([1e-4, 1e-6 * span, -np.inf], [100.0, 1e3 * span, np.inf])
    else:
        func = lambda x, mu, lam: janssen_wall_stress(x, mu, lam, bulk_density, g, tube_radius)
        p0, names = [mu0, lam0], ["mu_eff", "saturation_length"]
        bounds = ([1e-4, 1e-6 * span], [100.0, 1e3 * span])
    # the starts' cost is the plain sum of squares (as the segments' sigmas may be missing)
    f = best_of_starts(lambda lam: fit_curve(func, z, s, p0=[p0[0], lam] + p0[2:], sigma=sig, bounds=bounds,
                                             names=names),
                       (lam0, 0.3 * lam0, 3 * lam0), sigma=None, what="Janssen fit (eq. 24)")
    out = dict(f["params"])
    out.update({k + "_ci95": v for k, v in f["ci95"].items()})
    out.update({k + "_ci95_fit": v for k, v in f["ci95"].items()})
    out["interval"] = "fit covariance scaled by the scatter of the segments (t, n - p dof)"
    if batch_stresses is not None:
        bs = np.asarray(batch_stresses, float)[:, good]
        ps = []
        for sb in bs:
            ok = np.isfinite(sb)
            if ok.sum() < n_par + 1:
                continue
            try:
                fb = fit_curve(func, z[ok], sb[ok], p0=list(f["popt"]), sigma=None if sig is None else sig[ok],
                               bounds=bounds, names=names)
            except ValueError:
                continue
            ps.append(fb["popt"])
        if len(ps) >= 3:
            P = np.array(ps)
            half = t975(len(ps) - 1) * P.std(axis=0, ddof=1) / math.sqrt(len(ps))
            out.update({k + "_ci95": float(h) for k, h in zip(names, half)})
            out["interval"] = f"batch means of the fit over {len(ps)} time batches (t, {len(ps) - 1} dof)"
            out["n_batch_fits"] = len(ps)
    if not fit_top_stress:
        out.update(top_stress=0.0, top_stress_ci95=0.0)
    mu, lam = out["mu_eff"], out["saturation_length"]
    out["saturation_stress"] = pref / mu
    out["saturation_stress_ci95"] = pref / mu ** 2 * out["mu_eff_ci95"]
    out["janssen_K"] = tube_radius / (2.0 * mu * lam)
    out["saturation_depth_95"] = 3.0 * lam
    out.update(r2=f["r2"], n_points=int(z.size), chi2_reduced=f["chi2_reduced"])
    # saturation far below the deepest segment: only P_sat / lambda is constrained (a nearly
    # linear profile), so mu_eff and lambda are extrapolations
    out["saturation_reached"] = bool(lam <= float(z.max()))
    out["identifiable"] = bool(3.0 * lam <= 2.0 * float(z.max()))
    if not out["identifiable"]:
        out["note"] = (f"saturation not reached: 3 lambda = {3 * lam:.3g} m > 2 x the deepest fitted depth "
                       f"{float(z.max()):.3g} m; mu_eff and lambda are extrapolated (see their intervals)")
    return out


def wall_stress_series(samples, window: Optional[Sequence[float]] = None, last_fraction: Optional[float] = None):
    """Per-sample wall stresses: (time, z_mid, depth, sigma_w[n_t, n_seg], tau_w[n_t, n_seg])."""
    cols = ["time", "normal_force", "shear_force"]
    samples.require("wall_samples", cols, min_rows=1, analysis="walls")
    ws = samples.read("wall_samples", cols)
    area = samples.geo_array("wall_segment_area")
    zm = 0.5 * (samples.geo_array("wall_segment_z_lower") + samples.geo_array("wall_segment_z_upper"))
    t = ws["time"]
    if window is not None:
        sel = (t >= window[0]) & (t <= window[1])
    elif last_fraction is not None and t.size:
        sel = t >= t.max() - last_fraction * (t.max() - t.min())
    else:
        sel = np.ones(t.size, dtype=bool)
    if not sel.any():
        raise ValueError(f"{samples.path}: /wall_samples has no rows in the window {window}")
    return t[sel], zm, samples.tube_length - zm, ws["normal_force"][sel] / area, ws["shear_force"][sel] / area


def wall_batches(stress_series, n_batches: Optional[int] = None) -> int:
    """Number of time batches for wall-stress batch means: ``n_batches`` if given (at most the
    sample count), else :func:`tubeflow.core.stats.batch_plan` with the largest integrated
    autocorrelation time over the segments' stress series."""
    a = np.asarray(stress_series, float)
    n = a.shape[0]
    if n_batches is not None:
        return int(max(1, min(n_batches, n)))
    if n < 4:
        return int(n)
    taus = [integrated_autocorrelation_time(a[:, j])["tau_int"] for j in range(a.shape[1])
            if np.isfinite(a[:, j]).sum() >= 8 and np.nanstd(a[:, j]) > 0]
    return int(batch_plan(n, max(taus) if taus else 1.0)["n_batches"])


def janssen_from_series(depth, normal_stress_series, bulk_density: float, g: float, tube_radius: float,
                        n_batches: Optional[int] = None, fit_top_stress: Optional[bool] = None) -> Dict[str, object]:
    """Time-averaged wall normal-stress profile (n_t, n_segments samples at ``depth``) and its
    Janssen fit (eq. 24) with batch-fit intervals: the batches from :func:`wall_batches`, the
    profile's intervals batch means, the fit's intervals batch means of the fit
    (:func:`fit_janssen`). ``fit_top_stress`` None: free sigma_0 with >= 4 segments.
    Returns ``janssen`` (None with ``janssen_error`` if the fit fails), ``mean``, ``ci95``,
    ``n_batches``, ``batch_means``."""
    sig = np.asarray(normal_stress_series, float)
    z = np.asarray(depth, float)
    nb = wall_batches(sig, n_batches)
    ts = time_average(sig, nb)
    batch_sig = np.array([np.nanmean(sig[i], axis=0) for i in batch_indices(sig.shape[0], nb)]) if nb >= 3 else None
    out = dict(mean=ts["mean"], ci95=ts["ci95"], n_batches=nb, batch_means=batch_sig, janssen=None)
    try:
        out["janssen"] = fit_janssen(z, ts["mean"], bulk_density, g, tube_radius, ts["ci95"],
                                     fit_top_stress=(z.size >= 4) if fit_top_stress is None else fit_top_stress,
                                     batch_stresses=batch_sig)
    except ValueError as exc:
        out["janssen_error"] = str(exc)
    return out


def _janssen_with_cuts(zm, depth, sig, keep, exclude_bottom: float, bulk_density: float, g: float,
                       tube_radius: float, n_batches: int, fit_top_stress: Optional[bool] = None):
    """Janssen fit (eq. 24, :func:`janssen_from_series`) of the segments ``keep`` at least
    ``exclude_bottom`` above the plate, and the same with the orifice zone cut at 1, 2 and 3 tube
    diameters instead (``saturation_length_exclude_{n}D`` and ``_ci95``; the converging flow lowers
    the stress well above one orifice diameter, so where lambda moves by more than its interval
    the choice, not the noise, limits the answer). Returns (fit dict or None, error)."""
    use = keep & (zm >= exclude_bottom)
    jr = janssen_from_series(depth[use], sig[:, use], bulk_density, g, tube_radius, n_batches=n_batches,
                             fit_top_stress=fit_top_stress)
    jf = jr["janssen"]
    if jf is None:
        return None, jr.get("janssen_error")
    for n_d in (1, 2, 3):
        cut = n_d * 2.0 * tube_radius
        alt = keep & (zm >= cut)
        if alt.sum() < 4 or cut <= exclude_bottom:
            continue
        ja = janssen_from_series(depth[alt], sig[:, alt], bulk_density, g, tube_radius, n_batches=n_batches,
                                 fit_top_stress=fit_top_stress)["janssen"]
        if ja is not None:
            jf[f"saturation_length_exclude_{n_d}D"] = ja["saturation_length"]
            jf[f"saturation_length_exclude_{n_d}D_ci95"] = ja.get("saturation_length_ci95")
    return jf, None


def analyse_walls(samples, bulk_density: float, window: Optional[Sequence[float]] = None,
                  last_fraction: Optional[float] = None, exclude_bottom: Optional[float] = None,
                  saturated_lengths: float = 3.0, n_batches: Optional[int] = None,
                  surface_height: Optional[float] = None) -> Dict[str, object]:
    """Wall stress profiles, Janssen fit and eq. 23 in the saturated zone for one file.

    ``window``: time window (discharge: the steady window); ``last_fraction``: use the end of
    the record instead (static fill bed). The saturated zone is depth >= ``saturated_lengths``
    lambda among the fitted segments; if the tube is shorter than that, the deepest third of
    the fitted segments is used and ``saturated`` is False. mu_eff (eq. 23) = mean tau_w /
    mean sigma_w over the zone, with a batch-means interval over time; ``saturated_pressure``
    is the zone's mean sigma_w (the P of the inertial number). Batches: ``n_batches``, or
    (None) from the measured correlation time of the stresses (:func:`wall_batches`); the
    Janssen intervals are batch means of the fit (:func:`fit_janssen`).

    ``surface_height`` (m, the bed's mean free surface over the window): where it lies below
    the tube top (the tube not full), eq. 24 as written (zero stress at the free surface, lambda
    free) is also fitted with depth measured from the surface, over the segments wholly below
    it: ``free_surface_saturation_length`` (+ ``_ci95``, the orifice-zone cuts), ``free_surface_mu_eff``,
    ``free_surface_saturation_depth_95``; the tube-top fit's sigma_0 then stands in for the
    empty top of the tube.
    """
    t, zm, depth, sig, tau = wall_stress_series(samples, window, last_fraction)
    g = samples.g_axial
    R = samples.tube_radius
    if exclude_bottom is None:
        do = samples.orifice_diameter
        exclude_bottom = do if math.isfinite(do) else 0.0
    use = zm >= exclude_bottom
    nb = wall_batches(sig[:, use] if use.any() else sig, n_batches)
    ts, tt = time_average(sig, nb), time_average(tau, nb)
    profile = dict(z=zm, depth=depth, normal_stress=ts["mean"], normal_stress_ci95=ts["ci95"],
                   normal_stress_std=ts["std"], shear_stress=tt["mean"], shear_stress_ci95=tt["ci95"],
                   shear_stress_std=tt["std"], used_in_fit=use, n_samples=int(t.size))
    out = dict(profile=profile, exclude_bottom=float(exclude_bottom), bulk_density=bulk_density, g=g, n_batches=nb)
    everywhere = np.ones(zm.size, dtype=bool)
    jf, err = _janssen_with_cuts(zm, depth, sig, everywhere, exclude_bottom, bulk_density, g, R, nb)
    if jf is None:
        out["janssen_error"] = err or "no wall segment to fit"
    elif (surface_height is not None and math.isfinite(surface_height)
          and surface_height < samples.tube_length - 0.5 * samples.particle_diameter):
        # the bed's free surface sank into the tube: eq. 24 itself (zero stress at the surface)
        # with depth from the surface, over the segments wholly below it
        below = samples.geo_array("wall_segment_z_upper") <= surface_height
        jfs, err_s = _janssen_with_cuts(zm, surface_height - zm, sig, below, exclude_bottom, bulk_density, g, R, nb,
                                        fit_top_stress=False)
        jf["free_surface_height"] = float(surface_height)
        if jfs is None:
            jf["free_surface_error"] = err_s
        else:
            jf.update({"free_surface_" + k: v for k, v in jfs.items()
                       if k.startswith(("saturation_length", "mu_eff", "saturation_depth_95", "r2", "n_points"))})
    out["janssen"] = jf
    fitted = np.where(use)[0]
    if jf is not None and math.isfinite(jf["saturation_length"]):
        zone = fitted[depth[fitted] >= saturated_lengths * jf["saturation_length"]]
    else:
        zone = np.array([], dtype=int)
    saturated = zone.size > 0
    if not saturated and fitted.size:
        zone = fitted[np.argsort(depth[fitted])[-max(1, fitted.size // 3):]]
    if zone.size:
        ratio = tau[:, zone].sum(axis=1) / sig[:, zone].sum(axis=1)
        mu_series = time_average(ratio, nb)
        p_series = time_average(sig[:, zone].mean(axis=1), nb)
        tau_series = time_average(tau[:, zone].mean(axis=1), nb)
        out.update(mu_eff=float(tt["mean"][zone].sum() / ts["mean"][zone].sum()), mu_eff_ci95=float(mu_series["ci95"]),
                   saturated_pressure=float(p_series["mean"]), saturated_pressure_ci95=float(p_series["ci95"]),
                   saturated_shear_stress=float(tau_series["mean"]), saturated_shear_stress_ci95=float(tau_series["ci95"]),
                   saturated=bool(saturated),
                   saturated_zone_depth=[float(depth[zone].min()), float(depth[zone].max())])
    else:
        out.update(mu_eff=None, mu_eff_ci95=None, saturated_pressure=None, saturated_pressure_ci95=None,
                   saturated=False, saturated_zone_depth=None)
    return out

"""Time-averaged radial profiles of packing and velocity from the ring samples.

Per ring of ``/ring_samples`` (schema version 2) the packing fraction and the volume-weighted
axial velocity over the steady window, each with a batch-means 95 % interval, and the
Gaussian fit of the velocity profile (thesis eq. 22).

``/ring_samples`` holds, at every sample time t and for every radial ring j of the axial
measuring zone (``/geometry`` ``ring_r_inner``, ``ring_r_outer``, ``ring_volume``,
``ring_zone_z_lower/upper``), the exact solid volume S_j(t) = sum_i V_ij of the spheres in the
ring-zone annulus and the axial momentum density Q_j(t) = sum_i V_ij v_z,i (m^4/s).

Over the n samples of the window:

* packing fraction (eq. 26's phi_p per ring):  phi_j = sum_t S_j(t) / (n V_j);
* downward velocity (positive down, v = -v_z, as in :mod:`postproc.velocity`):
  v_j = -sum_t Q_j(t) / sum_t S_j(t), the solid-volume-weighted mean speed of the ring.

Intervals: the samples are correlated in time, so the window is cut into n_b equal
contiguous batches (:func:`tubeflow.core.stats.batch_plan`: batch length >= 5 integrated
autocorrelation times tau_int of the sample series — the largest tau_int over the rings and
over both series — and 10 <= n_b <= 20; the same rule as the flow rate). Then

* phi_j: half-width t_{0.975, n_b-1} sd_b(phi_jb) / sqrt(n_b) (batch means of phi);
* v_j (a ratio of means): linearised, d_jb = -Qbar_jb - v_j Sbar_jb = Sbar_jb (v_jb - v_j),
  half-width t_{0.975, n_b-1} sd_b(d_jb) / (sqrt(n_b) Sbar_j).

The rings are solid-volume weighted: a sphere adds the part of its volume inside each ring, so
the caps of the wall-touching spheres spill into the rings beyond the outermost centres
(r > R - d/2) and every ring averages the centre field over about one particle diameter.
The Gaussian (eq. 22, a function of the particle-centre radius) is therefore fitted as the
rings measure it, through the exact sphere-ring kernel (:func:`postproc.velocity.ring_kernel`,
:func:`postproc.velocity.kernel_gaussian`), unweighted, and its parameter intervals are batch
means of the fit (the profile of each batch fitted the same way), which stays honest when all
rings fluctuate together (:func:`postproc.velocity.fit_gaussian_profile`).

The shear band is read off the ring profile itself, with no fit
(:func:`postproc.velocity.shear_band`: twice the gradient-weighted mean distance from the
wall), its interval from batch means of the band.
"""
from __future__ import annotations

import math
import warnings
from typing import Dict, Optional, Sequence

import numpy as np

from tubeflow.core.stats import batch_indices, batch_plan, integrated_autocorrelation_time, t975

from .velocity import (fit_gaussian_profile, kernel_gaussian, normalised_profile, profile_characteristics,
                       ring_kernel, ring_mean_radius, shear_band)


def has_ring_samples(samples, min_rows: int = 4) -> bool:
    """True if the file has a ``/ring_samples`` table with rows and the ring geometry."""
    return (samples.has("ring_samples", min_rows) and all(k in samples.geometry_arrays for k in
                                                          ("ring_r_inner", "ring_r_outer", "ring_volume")))


def ring_series(samples, window: Optional[Sequence[float]] = None) -> Dict[str, np.ndarray]:
    """``/ring_samples`` rows in ``window`` [t0, t1] (all if None) and the ring geometry:
    time (n_t,), solid_volume, axial_volume_velocity, count (n_t, n_rings), r_inner, r_outer,
    ring_volume (n_rings,)."""
    cols = ["time", "count", "solid_volume", "axial_volume_velocity"]
    samples.require("ring_samples", cols, min_rows=1, analysis="ring profiles")
    rs = samples.read("ring_samples", cols)
    r_in, r_out, vol = (samples.geo_array(k) for k in ("ring_r_inner", "ring_r_outer", "ring_volume"))
    t = rs["time"]
    sel = np.ones(t.size, dtype=bool) if window is None else (t >= window[0]) & (t <= window[1])
    n = min(r_in.size, rs["solid_volume"].shape[1])
    return dict(time=t[sel], solid_volume=np.asarray(rs["solid_volume"][sel][:, :n], float),
                axial_volume_velocity=np.asarray(rs["axial_volume_velocity"][sel][:, :n], float),
                count=np.asarray(rs["count"][sel][:, :n]), r_inner=r_in[:n], r_outer=r_out[:n], ring_volume=vol[:n])


def _max_tau(series: np.ndarray) -> float:
    taus = []
    for j in range(series.shape[1]):
        col = series[:, j]
        if np.isfinite(col).sum() >= 8 and np.nanstd(col) > 0:
            taus.append(integrated_autocorrelation_time(col)["tau_int"])
    return max(taus) if taus else 1.0


def ring_profiles(solid_volume, axial_volume_velocity, ring_volume, n_batches: Optional[int] = None,
                  min_solid_fraction: float = 1e-6) -> Dict[str, object]:
    """Per-ring packing fraction and downward velocity with batch-means intervals (module
    docstring) from the (n_t, n_rings) sample arrays. Rings whose mean packing fraction is
    below ``min_solid_fraction`` get NaN velocity.

    Returns phi, phi_ci95, velocity, velocity_ci95, the batch values phi_batches and
    velocity_batches (n_b, n_rings), n_batches, dof, tau_int (samples), n_samples, short_batches.
    """
    S = np.asarray(solid_volume, dtype=float)
    Q = np.asarray(axial_volume_velocity, dtype=float)
    V = np.asarray(ring_volume, dtype=float)
    n = S.shape[0]
    if n < 4:
        raise ValueError(f"ring profiles need at least 4 samples in the window, got {n}")
    phi_t = S / V[None, :]
    S_tot = S.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.where(S_tot > min_solid_fraction * n * V, -Q.sum(axis=0) / S_tot, np.nan)
    d_t = -Q - np.nan_to_num(v)[None, :] * S          # influence series of the ratio v_j
    if n_batches is None:
        tau = max(_max_tau(phi_t), _max_tau(d_t / np.maximum(V, 1e-300)[None, :]))
        plan = batch_plan(n, tau)
    else:
        tau = float("nan")
        nb = max(2, min(int(n_batches), n))
        plan = dict(n_batches=nb, dof=nb - 1, short_batches=False)
    nb = plan["n_batches"]
    idx = batch_indices(n, nb)
    phi_b = np.array([phi_t[i].mean(axis=0) for i in idx])
    S_b = np.array([S[i].mean(axis=0) for i in idx])
    Q_b = np.array([Q[i].mean(axis=0) for i in idx])
    d_b = np.array([d_t[i].mean(axis=0) for i in idx])
    t = t975(nb - 1)
    phi = phi_t.mean(axis=0)
    phi_ci = t * phi_b.std(axis=0, ddof=1) / math.sqrt(nb)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        v_ci = t * d_b.std(axis=0, ddof=1) / (math.sqrt(nb) * S.mean(axis=0))
        v_b = np.where(S_b > 0, -Q_b / S_b, np.nan)
    v_ci = np.where(np.isfinite(v), v_ci, np.nan)
    return dict(phi=phi, phi_ci95=phi_ci, velocity=v, velocity_ci95=v_ci, phi_batches=phi_b, velocity_batches=v_b,
                n_batches=nb, dof=nb - 1, tau_int=float(tau), n_samples=int(n), short_batches=plan["short_batches"])


def analyse_ring_profiles(samples, window: Optional[Sequence[float]] = None, mass_flow_rate: Optional[float] = None,
                          bulk_density: Optional[float] = None, n_batches: Optional[int] = None) -> Dict[str, object]:
    """Radial packing-fraction and velocity profiles from ``/ring_samples`` over ``window``,
    the Gaussian fit (eq. 22) with R² and batch-fit parameter intervals, and the profile
    characteristics (slip/centre velocity, shear band, wall shear rate; see
    :func:`postproc.velocity.profile_characteristics`).

    Returns ``profile`` (r = area-weighted ring radius, r_lower, r_upper, velocity,
    velocity_ci95, phi, phi_ci95, count = mean particle centres per ring, normalised),
    ``gaussian``, ``characteristics``, ``packing`` (area-averaged phi with its interval),
    n_samples, n_batches, dof, tau_int, ring_zone [z_lower, z_upper], source = "ring_samples".
    """
    rs = ring_series(samples, window)
    if rs["time"].size < 4:
        raise ValueError(f"{samples.path}: /ring_samples has {rs['time'].size} rows in the window {window}")
    prof = ring_profiles(rs["solid_volume"], rs["axial_volume_velocity"], rs["ring_volume"], n_batches=n_batches)
    r_lo, r_hi = rs["r_inner"], rs["r_outer"]
    r_mid = ring_mean_radius(r_lo, r_hi)
    R, d = samples.tube_radius, samples.particle_diameter
    kernel = ring_kernel(r_lo, r_hi, 0.5 * d, R - 0.5 * d)
    fit = fit_gaussian_profile(r_mid, prof["velocity"], prof["velocity_ci95"], tube_radius=R, kernel=kernel,
                               batch_velocities=prof["velocity_batches"])
    ch = profile_characteristics(fit, R, d, mass_flow_rate, bulk_density, polygon_sides=samples.polygon_sides)
    band = shear_band(prof["velocity"], r_lo, r_hi, R, d, velocity_ci95=prof["velocity_ci95"],
                      batch_velocities=prof["velocity_batches"], dof=prof["dof"])
    ch["gaussian_shear_band_thickness_d"] = ch["shear_band_thickness_d"]
    ch["gaussian_shear_band_thickness_d_ci95"] = ch["shear_band_thickness_d_ci95"]
    ch.update({k: band[k] for k in ("shear_band_thickness", "shear_band_thickness_ci95", "shear_band_thickness_d",
                                    "shear_band_thickness_d_ci95")})
    ch["shear_band_definition"] = band["definition"]
    ch["shear_band_interval"] = band.get("interval")
    ch["band_level"] = None
    area = np.asarray(rs["ring_volume"], dtype=float)     # the container rings (polygon-cut at the wall)
    aa_b = prof["phi_batches"] @ area / area.sum()
    nb = prof["n_batches"]
    packing = dict(area_averaged=float(prof["phi"] @ area / area.sum()),
                   area_averaged_ci95=float(t975(nb - 1) * aa_b.std(ddof=1) / math.sqrt(nb)))
    profile = dict(r=r_mid, r_lower=r_lo, r_upper=r_hi, velocity=prof["velocity"], velocity_ci95=prof["velocity_ci95"],
                   phi=prof["phi"], phi_ci95=prof["phi_ci95"], count=rs["count"].mean(axis=0),
                   normalised=normalised_profile(prof["velocity"], ch["slip_velocity"], ch["centre_velocity"]),
                   fitted=kernel_gaussian(kernel, fit["A"], fit["B"], fit["Y"], fit["Z"]),
                   average="solid-volume weighted (ring_samples)")
    zone = [samples.geometry.get("ring_zone_z_lower"), samples.geometry.get("ring_zone_z_upper")]
    return dict(profile=profile, gaussian=fit, characteristics=ch, packing=packing, n_samples=prof["n_samples"],
                n_batches=nb, dof=prof["dof"], tau_int=prof["tau_int"], short_batches=prof["short_batches"],
                ring_zone=zone, source="ring_samples", n_crossings=None)

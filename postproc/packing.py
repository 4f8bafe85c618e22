"""Packing fraction: the radial profile, the tube's value and the bulk density (eq. 26).

Radial profile: the thesis counted particle *centroids* per annulus, which puts a wall
particle's whole volume into the ring holding its centre and produces the near-wall
oscillation it calls an artefact. Here each sphere contributes the exact part of its volume
that lies inside each cylindrical shell r_1 <= r < r_2 (axially the spheres are selected by
centre in a window [z_lo, z_hi], whose edge effects cancel on average). What remains near
the wall is the real layering of the particles.

The exact sphere ∩ cylinder volumes (and their quadrature) live in :mod:`tubeflow.core.coarse`,
shared with the scene's per-sample ring table.
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Sequence

import numpy as np

from tubeflow.core.coarse import (lens_area, ring_volumes, sphere_annulus_volumes,  # noqa: F401
                             sphere_cylinder_volume)
from tubeflow.core.stats import time_average

def centroid_annulus_volumes(centre_distance, sphere_radius, edges) -> np.ndarray:
    """The thesis' centroid method: each sphere's whole volume goes to the ring holding its
    centre (for comparison with :func:`sphere_annulus_volumes`)."""
    s = np.asarray(centre_distance, float).ravel()
    a = np.broadcast_to(np.asarray(sphere_radius, float), s.shape).ravel()
    e = np.asarray(edges, float)
    out = np.zeros((s.size, e.size - 1))
    ring = np.searchsorted(e, s, side="right") - 1
    ok = (ring >= 0) & (ring < e.size - 1)
    out[np.where(ok)[0], ring[ok]] = 4.0 / 3.0 * np.pi * a[ok] ** 3
    return out


def packing_fraction_profile(frames: Sequence[Dict[str, np.ndarray]], edges, z_range: Sequence[float],
                             method: str = "exact", polygon_sides: int = 0,
                             wall_radius: Optional[float] = None) -> Dict[str, np.ndarray]:
    """Radial packing-fraction profile averaged over particle snapshots.

    Ring volumes are those of the container the scene built: with ``polygon_sides`` = n > 0 the
    outermost rings are cut by the regular n-gon with vertices on ``wall_radius`` (default: the
    last edge), :func:`tubeflow.core.coarse.ring_volumes`.

    frames: dicts with x, y, z, radius (m); edges: ring edges (m); z_range: [z_lo, z_hi] (m),
    spheres selected by centre. ``method`` "exact" (sphere–shell volumes) or "centroid".
    Returns r_lower, r_upper, r_mid, phi (mean over frames), phi_std, phi_ci95, n_frames,
    area_averaged (= sum phi_i A_i / sum A_i) and its ci95.
    """
    if method not in ("exact", "centroid"):
        raise ValueError(f"packing_fraction_profile: method = {method!r}, allowed 'exact' or 'centroid'")
    z_lo, z_hi = float(z_range[0]), float(z_range[1])
    if not z_hi > z_lo:
        raise ValueError(f"packing_fraction_profile: empty z_range [{z_lo}, {z_hi}]")
    edges = np.asarray(edges, float)
    vol_rings = ring_volumes(edges, z_hi - z_lo, polygon_sides, float(edges[-1]) if wall_radius is None else wall_radius)
    func = sphere_annulus_volumes if method == "exact" else centroid_annulus_volumes
    phis = []
    for fr in frames:
        z = np.asarray(fr["z"], float)
        sel = (z >= z_lo) & (z < z_hi)
        s = np.hypot(np.asarray(fr["x"], float)[sel], np.asarray(fr["y"], float)[sel])
        v = func(s, np.asarray(fr["radius"], float)[sel], edges).sum(axis=0)
        phis.append(v / vol_rings)
    if not phis:
        raise ValueError("packing_fraction_profile: no snapshots")
    phis = np.array(phis)
    ta = time_average(phis, n_batches=min(10, len(phis)))
    area = vol_rings / (z_hi - z_lo)
    aa = phis @ area / area.sum()
    taa = time_average(aa, n_batches=min(10, len(phis)))
    return dict(r_lower=edges[:-1], r_upper=edges[1:], r_mid=0.5 * (edges[1:] + edges[:-1]), phi=ta["mean"],
                phi_std=ta["std"], phi_ci95=ta["ci95"], n_frames=len(phis), area_averaged=float(taa["mean"]),
                area_averaged_ci95=float(taa["ci95"]), method=method, z_range=[z_lo, z_hi])


def bulk_density(packing_fraction, particle_density: float, gas_density: float = 0.0):
    """Eq. 26: rho_bulk = phi_p rho_p + phi_a rho_a with phi_a = 1 - phi_p (kg/m³); the
    interstitial gas is ignored by default (rho_a = 0), as in the simulations."""
    phi = np.asarray(packing_fraction, float)
    return phi * particle_density + (1.0 - phi) * gas_density


def slab_packing_series(samples, window: Optional[Sequence[float]] = None, tube_only: bool = True):
    """Time series of slab packing fractions phi(t, z) = solid_volume / slab_volume.
    Returns (time, z_mid, phi[n_t, n_slabs], slab mask used)."""
    cols = ["time", "solid_volume"]
    samples.require("slab_samples", cols, min_rows=1, analysis="packing fraction")
    ss = samples.read("slab_samples", cols)
    zl, zu = samples.geo_array("slab_z_lower"), samples.geo_array("slab_z_upper")
    vol = samples.geo_array("slab_volume")
    n = min(zl.size, ss["solid_volume"].shape[1])
    mask = np.ones(n, dtype=bool)
    if tube_only:
        mask &= zu[:n] <= samples.tube_length * (1 + 1e-9) + 1e-12
    t = ss["time"]
    sel = np.ones(t.size, dtype=bool) if window is None else (t >= window[0]) & (t <= window[1])
    phi = ss["solid_volume"][sel][:, :n][:, mask] / vol[:n][mask][None, :]
    return t[sel], 0.5 * (zl[:n] + zu[:n])[mask], phi, mask


def tube_packing_fraction(samples, window: Optional[Sequence[float]] = None,
                          z_range: Optional[Sequence[float]] = None, n_batches: int = 10) -> Dict[str, object]:
    """Mean packing fraction of the tube from the slabs (exact sphere–slab volumes) over the
    window, volume-weighted over the slabs whose mid-height lies in ``z_range`` (default:
    from max(orifice diameter, 2 d) above the plate — clear of the free-fall arch — to the
    tube top). Interval from batch means over time."""
    t, zm, phi, mask = slab_packing_series(samples, window)
    if t.size == 0:
        raise ValueError(f"{samples.path}: no slab samples in the window {window}")
    if z_range is None:
        do = samples.orifice_diameter
        z_lo = max(do if math.isfinite(do) else 0.0, 2 * samples.particle_diameter)
        z_range = (z_lo, samples.tube_length)
    sel = (zm >= z_range[0]) & (zm <= z_range[1])
    if not sel.any():
        sel = np.ones(zm.size, dtype=bool)
    vol = samples.geo_array("slab_volume")[: mask.size][mask][sel]
    series = phi[:, sel] @ vol / vol.sum()
    ta = time_average(series, n_batches=min(n_batches, series.size))
    return dict(packing_fraction=float(ta["mean"]), packing_fraction_ci95=float(ta["ci95"]),
                packing_fraction_std=float(ta["std"]) if series.size > 1 else float("nan"),
                z_range=[float(z_range[0]), float(z_range[1])], n_samples=int(series.size))


def snapshot_frames(samples, window: Optional[Sequence[float]] = None, max_frames: int = 40,
                    last_fraction: Optional[float] = None):
    """Snapshots to use (dicts with x, y, z, radius): those in ``window``, or the last
    ``last_fraction`` of the record (at least one), evenly thinned to ``max_frames``."""
    samples.require("snapshot_index", ["time", "start", "count"], min_rows=1, analysis="packing profile")
    idx = samples.snapshot_index()
    t = idx["time"]
    if t.size == 0:
        raise ValueError(f"{samples.path}: /snapshots holds no complete snapshot")
    if window is not None:
        sel = np.where((t >= window[0]) & (t <= window[1]))[0]
    elif last_fraction is not None:
        sel = np.where(t >= t.max() - last_fraction * (t.max() - t.min()))[0]
    else:
        sel = np.arange(t.size)
    if sel.size == 0:
        sel = np.array([t.size - 1])
    if sel.size > max_frames:
        sel = sel[np.linspace(0, sel.size - 1, max_frames).round().astype(int)]
    frames = [samples.snapshot(idx["start"][i], idx["count"][i], ("x", "y", "z", "radius")) for i in sel]
    return frames, t[sel]


def analyse_packing_profile(samples, edges, window: Optional[Sequence[float]] = None,
                            z_range: Optional[Sequence[float]] = None, max_frames: int = 40) -> Dict[str, object]:
    """Exact-volume and centroid radial profiles from one file's snapshots (static fill:
    the last 20 % of the record; discharge: the steady window)."""
    frames, times = snapshot_frames(samples, window=window, max_frames=max_frames,
                                    last_fraction=0.2 if window is None else None)
    if z_range is None:
        L = samples.tube_length
        z_range = (0.2 * L, 0.9 * L)
    poly = dict(polygon_sides=samples.polygon_sides, wall_radius=samples.tube_radius)
    exact = packing_fraction_profile(frames, edges, z_range, method="exact", **poly)
    centroid = packing_fraction_profile(frames, edges, z_range, method="centroid", **poly)
    return dict(exact=exact, centroid=centroid, snapshot_times=[float(x) for x in times])

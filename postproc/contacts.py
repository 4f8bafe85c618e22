"""Particle-wall contacts (thesis Fig. 5.20-5.21): contacts and contact area per wall area.

Particle–wall contacts (thesis Fig. 5.20–5.21): contacts per wall area, area per contact
and total contact area per wall area, time-averaged over a window and over the tube wall.

From ``/wall_samples``: contact_count (particles touching each segment) and contact_area
(sum of Hertz contact areas pi a², a = sqrt(R delta)) per segment; the segment areas are
pi D dz. With sums over the used segments and sample means over time:

    n_A = <sum count> / sum area            (contacts per m² of wall)
    a_c = <sum contact_area> / <sum count>  (m² per contact)
    f_A = <sum contact_area> / sum area     (m² of contact per m² of wall) = n_A a_c

Intervals from batch means over time. Segments within ``exclude_bottom`` (default one orifice
diameter) of the plate are left out, as for the wall stresses.
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Sequence

import numpy as np

from tubeflow.core.stats import time_average


def contact_statistics(contact_count, contact_area, segment_area, n_batches: int = 10) -> Dict[str, float]:
    """n_A, a_c, f_A (module docstring) from per-sample, per-segment arrays [n_t, n_seg]."""
    cc = np.asarray(contact_count, float)
    ca = np.asarray(contact_area, float)
    area = float(np.sum(segment_area))
    if cc.shape[0] == 0 or area <= 0:
        raise ValueError("contact_statistics: no samples or zero wall area")
    n_tot, a_tot = cc.sum(axis=1), ca.sum(axis=1)
    nb = min(n_batches, n_tot.size)
    tn, ta = time_average(n_tot, nb), time_average(a_tot, nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        per = time_average(np.where(n_tot > 0, a_tot / np.maximum(n_tot, 1), np.nan), nb)
    mean_n, mean_a = float(tn["mean"]), float(ta["mean"])
    return dict(contacts_per_area=mean_n / area, contacts_per_area_ci95=float(tn["ci95"]) / area,
                area_per_contact=mean_a / mean_n if mean_n > 0 else float("nan"),
                area_per_contact_ci95=float(per["ci95"]),
                contact_area_fraction=mean_a / area, contact_area_fraction_ci95=float(ta["ci95"]) / area,
                wall_area=area, n_samples=int(n_tot.size))


def analyse_contacts(samples, window: Optional[Sequence[float]] = None,
                     exclude_bottom: Optional[float] = None) -> Dict[str, object]:
    """Contact statistics of one file over ``window`` (the whole record if None)."""
    cols = ["time", "contact_count", "contact_area"]
    samples.require("wall_samples", cols, min_rows=1, analysis="contacts")
    ws = samples.read("wall_samples", cols)
    t = ws["time"]
    sel = np.ones(t.size, bool) if window is None else (t >= window[0]) & (t <= window[1])
    if not sel.any():
        raise ValueError(f"{samples.path}: /wall_samples has no rows in the window {window}")
    zm = 0.5 * (samples.geo_array("wall_segment_z_lower") + samples.geo_array("wall_segment_z_upper"))
    if exclude_bottom is None:
        do = samples.orifice_diameter
        exclude_bottom = do if math.isfinite(do) else 0.0
    seg = zm >= exclude_bottom
    if not seg.any():
        seg = np.ones(zm.size, bool)
    out = contact_statistics(ws["contact_count"][sel][:, seg], ws["contact_area"][sel][:, seg],
                             samples.geo_array("wall_segment_area")[seg])
    out["exclude_bottom"] = float(exclude_bottom)
    out["particle_diameter"] = samples.particle_diameter
    return out

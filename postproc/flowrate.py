"""Flow-rate analysis of a sample file: the core estimator applied to its crossings.

Flow-rate analysis of a sample file: the core estimator (:mod:`tubeflow.core.flowrate`) applied
to the crossings stored in ``samples.h5``, plus the mass flux and the M(t) series."""
from __future__ import annotations

import math
from typing import Dict, Optional

import numpy as np

from tubeflow.core.stats import t975
from tubeflow.core.flowrate import (N_BATCHES, StoppingRule, batch_means, cumulative_mass,  # noqa: F401
                               detect_steady_window, steady_flow_rate)


def analyse_flow_rate(samples, n_batches: Optional[int] = None,
                      stopped_by_target: Optional[float] = None, first_time_check: bool = False) -> Dict[str, object]:
    """Flow rate of one discharge sample file (a :class:`postproc.io.SampleFile`).

    The opening time is the first ``/system_samples`` time (else the first crossing), the
    record ends at the last sample or crossing flushed to the file (a running or killed run
    is analysed up to there). Adds to :func:`steady_flow_rate`'s result the mass flux per
    tube cross-section G = W / (pi D_t^2 / 4) (kg m^-2 s^-1) and its interval, the series
    t, M(t) for the figure, ``record`` = [t_open, t_end], and ``mass_flow_rate_dof`` (the dof
    of the half-width, for converting it to a standard error). ``n_batches`` None: the batch
    count from the measured correlation time. ``stopped_by_target`` = f: the run was stopped
    by the interval rule with target fraction f (:class:`tubeflow.core.flowrate.StoppingRule`), so
    the reported half-width is widened the same way, max(h, f W) (the raw one is kept as
    ``mass_flow_rate_ci95_batch_means``), unless ``first_time_check`` (the stop came at the
    first check the minimum window time allowed) and h was well below the target: then h
    (:meth:`tubeflow.core.flowrate.StoppingRule.report`).
    """
    samples.require("orifice_crossings", ["time", "mass"], min_rows=1, analysis="flowrate")
    oc = samples.read("orifice_crossings", ["time", "mass"])
    t, m = oc["time"], oc["mass"]
    t_open, t_end = float(t.min()), float(t.max())
    if samples.has("system_samples"):
        ts = samples.read("system_samples", ["time"])["time"]
        if ts.size:
            t_open, t_end = min(t_open, float(ts.min())), max(t_end, float(ts.max()))
    # a recirculating run's warm-up (the filled bed relaxing) is not part of the steady flow
    warm = samples.provenance.get("estimate_start_time") if hasattr(samples, "provenance") else None
    if isinstance(warm, (int, float)) and math.isfinite(warm) and warm > t_open:
        t_open = float(warm)
    res = steady_flow_rate(t, m, t_start=t_open, t_end=t_end, n_batches=n_batches)
    if stopped_by_target:
        res = StoppingRule(stopped_by_target).report(res, first_time_check)
    res["mass_flow_rate_dof"] = res["dof"]
    area = math.pi * samples.tube_diameter ** 2 / 4.0
    res["mass_flux"] = res["mass_flow_rate"] / area
    res["mass_flux_ci95"] = res["mass_flow_rate_ci95"] / area
    res["record"] = [t_open, t_end]
    res["n_crossings"] = int(t.size)
    ts_sorted, cm = cumulative_mass(t, m)
    res["series"] = dict(time=ts_sorted, cumulative_mass=cm)
    return res


def flow_rate_against_level(times, masses, window, n_batches: int, level_times, levels) -> Dict[str, object]:
    """Does the flow rate change while the reservoir empties? (thesis section 3.1: "the particle
    bed in the funnel was decreasing with time, the flow rates remained constant".)

    The steady window [t0, t1] is cut into ``n_batches`` equal batches (the flow-rate estimate's
    own batches, each at least five correlation times long, so their rates are close to
    independent); per batch b the rate W_b = crossing mass / batch length and the reservoir's
    inventory N_b = mean of ``levels`` (particles above the tube, at ``level_times``) over the
    batch. Ordinary least squares W_b = a + s N_b gives the slope s (kg/s per particle) with the
    half-width t_{0.975, n-2} se(s). Reported as the relative change of W over the inventory the
    window drained, ``relative_change`` = s (N_first - N_last) / W (0: constant), with its
    half-width, and per unit relative fill, ``fill_elasticity`` = s N_mean / W. Coverage on
    planted constant and level-dependent flows, Poisson and correlated:
    tests/test_postproc_flowrate.py.
    """
    t = np.asarray(times, dtype=float)
    m = np.asarray(np.broadcast_to(np.asarray(masses, dtype=float), t.shape))
    lt, lv = np.asarray(level_times, dtype=float), np.asarray(levels, dtype=float)
    t0, t1 = float(window[0]), float(window[1])
    n = int(n_batches)
    if n < 4:
        return dict(available=False, reason=f"{n} batches: a slope with an interval needs at least 4")
    edges = t0 + (t1 - t0) * np.arange(n + 1) / n
    w = np.histogram(t, bins=edges, weights=m)[0] / np.diff(edges)
    lev = np.array([lv[(lt >= a) & (lt < b)].mean() if np.any((lt >= a) & (lt < b)) else np.nan
                    for a, b in zip(edges[:-1], edges[1:])])
    ok = np.isfinite(lev)
    if ok.sum() < 4 or np.ptp(lev[ok]) <= 0:
        return dict(available=False, reason="the reservoir's inventory was not sampled in at least 4 batches, "
                                            "or did not change over the window")
    x, y = lev[ok], w[ok]
    X = np.column_stack([np.ones_like(x), x])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    resid = y - X @ coef
    dof = x.size - 2
    s2 = float(resid @ resid) / dof
    se = math.sqrt(s2 / float(((x - x.mean()) ** 2).sum()))
    h = t975(dof) * se
    W = float(y.mean())
    drop = float(x[0] - x[-1])
    return dict(available=True, slope=float(coef[1]), slope_ci95=h, dof=dof, n_batches=int(x.size),
                mass_flow_rate=W, inventory_first=float(x[0]), inventory_last=float(x[-1]),
                relative_change=float(coef[1]) * drop / W, relative_change_ci95=h * abs(drop) / W,
                fill_elasticity=float(coef[1]) * float(x.mean()) / W, fill_elasticity_ci95=h * float(x.mean()) / W)


def analyse_flow_rate_vs_level(samples, flow: Dict[str, object]) -> Dict[str, object]:
    """:func:`flow_rate_against_level` of one batch discharge: the crossings of its steady
    window, batched as ``flow`` (the :func:`analyse_flow_rate` result), against the particles
    counted above the tube top (the funnel's or the head's inventory) in ``/slab_samples``."""
    if not samples.has("slab_samples"):
        return dict(available=False, reason="no /slab_samples")
    oc = samples.read("orifice_crossings", ["time", "mass"])
    ss = samples.read("slab_samples", ["time", "count"])
    above = samples.geo_array("slab_z_lower") >= samples.tube_length - 1e-12
    inventory = np.asarray(ss["count"])[:, above].sum(axis=1) if above.any() else np.zeros(len(ss["time"]))
    return flow_rate_against_level(oc["time"], oc["mass"], flow["steady_window"], int(flow["n_batches"]),
                                   ss["time"], inventory)

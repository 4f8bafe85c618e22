"""Flow-rate analysis of a sample file: the core estimator (:mod:`tubeflow.flowrate`) applied
to the crossings stored in ``samples.h5``, plus the mass flux and the M(t) series."""
from __future__ import annotations

import math
from typing import Dict, Optional

from tubeflow.flowrate import (N_BATCHES, StoppingRule, batch_means, cumulative_mass,  # noqa: F401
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
    by the interval rule with target fraction f (:class:`tubeflow.flowrate.StoppingRule`), so
    the reported half-width is widened the same way, max(h, f W) (the raw one is kept as
    ``mass_flow_rate_ci95_batch_means``), unless ``first_time_check`` (the stop came at the
    first check the minimum window time allowed) and h was well below the target: then h
    (:meth:`tubeflow.flowrate.StoppingRule.report`).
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

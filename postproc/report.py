"""The report runs every analysis over runs and sweeps and writes figures, tables, report.json.

The report: runs every analysis over a run, a sweep or a folder of sweeps and writes PNG
figures, CSV tables and ``report.json`` (every fitted number with its 95 % interval).

:func:`build_report` is the Python entry point (the CLI's ``report`` and the single-analysis
sub-commands call it with ``analyses``). Per-run analyses run on every run that has data,
whatever its status (a running or killed run is analysed up to its last flush and says so);
only runs with status ``ok`` enter the cross-run fits (Beverloo, mu(I)). Every analysis that
cannot run is listed under ``skipped`` with the reason (the file and the group it lacks).

Stable ``report.json`` names read by other tools: ``beverloo.C``, ``beverloo.k``,
``beverloo.C_ci95``, ``beverloo.k_ci95``, ``beverloo.unchoked_orifice_diameter``,
``packing_fraction_mean`` and, per entry of ``runs``: ``orifice_diameter``,
``mass_flow_rate``, ``gaussian`` (A, B, Y, Z, r2), ``shear_band_thickness_d``, ``janssen``
(mu_eff, saturation_length), ``inertial_number``, ``mu_eff``; ``trends`` (per quantity: slope vs the
flow rate with its 95 % interval and verdict, postproc.trends).
"""
from __future__ import annotations

import csv
import datetime
import json
import math
import os
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from tubeflow.core.flowrate import CI_DOF, StoppingRule, interval_statement
from tubeflow.core.params import GRAVITY

from . import __version__, plots
from .beverloo import beverloo_analysis
from .contacts import analyse_contacts
from .flowrate import analyse_flow_rate
from .io import Collection, Run, SampleFileError, discover
from .packing import analyse_packing_profile, bulk_density, tube_packing_fraction
from .profiles import analyse_ring_profiles, has_ring_samples
from .rheology import rheology_summary, run_rheology
from .trends import trends_vs_flow_rate
from .velocity import analyse_velocity_profile, ring_edges
from .walls import analyse_walls
from .waves import analyse_waves, free_surface, wave_record

ANALYSES = ("flowrate", "beverloo", "profiles", "walls", "rheology", "contacts", "waves")
# per-run steps each analysis needs
NEEDS = {
    "flowrate": {"flowrate"},
    "beverloo": {"flowrate", "tube_packing"},
    "profiles": {"flowrate", "tube_packing", "velocity", "packing_profile"},
    "walls": {"flowrate", "tube_packing", "walls"},
    "rheology": {"flowrate", "tube_packing", "velocity", "walls"},
    "contacts": {"flowrate", "contacts"},
    "waves": {"flowrate", "waves"},
}
_EXPECTED = (SampleFileError, ValueError, np.linalg.LinAlgError, OSError, KeyError)


@dataclass
class Options:
    """Analysis settings (SI; ring widths in particle diameters)."""
    ring_core_width: float = 0.5
    ring_wall_width: float = 0.25
    ring_wall_zone: float = 2.0
    velocity_average: str = "harmonic"
    fallback_packing_fraction: float = 0.6
    unchoke_sigma: float = 4.0
    unchoke_dilute_drop: float = 0.05
    static_fraction: float = 0.2      # fill stage: use the last 20 % of the record
    max_frames: int = 40
    n_batches: int = 10               # time averages of wall/slab samples
    flow_rate_batches: Optional[int] = None   # None: batch count from the measured correlation time
    wall_batches: Optional[int] = None        # None: batch count from the measured correlation time
    k_fixed: float = 1.5              # Beverloo fit with k held (beside the free fit)
    exclude_bottom: Optional[float] = None


@dataclass
class RunResult:
    run: Run
    record: Dict[str, object]
    raw: Dict[str, object] = field(default_factory=dict)


def _num(v):
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _attempt(rec: Dict, name: str, func):
    try:
        return func()
    except _EXPECTED as exc:
        rec["skipped"][name] = str(exc) if str(exc) else type(exc).__name__
        return None


def _blank_record(run: Run) -> Dict[str, object]:
    s = run.samples
    rec = dict(name=run.name, folder=run.folder, sweep=run.sweep, stage=run.stage, status=run.status,
               in_fits=run.ok, orifice_diameter=_num(run.orifice_diameter),
               tube_diameter=s.tube_diameter if s else None, tube_length=s.tube_length if s else None,
               particle_diameter=s.particle_diameter if s else None, density=s.density if s else None,
               mass_flow_rate=None, mass_flow_rate_ci95=None, mass_flux=None, steady_window=None,
               packing_fraction=None, gaussian=None, shear_band_thickness_d=None,
               janssen=dict(mu_eff=None, saturation_length=None), mu_eff=None, inertial_number=None,
               skipped={})
    if run.error:
        rec["skipped"]["all"] = run.error
    return rec


def _stop_rule(run: Run) -> Optional[Tuple[float, bool]]:
    """(target fraction, first_time_check) if the run was stopped by the interval rule
    (``stop_reason`` "ci_target" in summary.json or the file's provenance), else None.
    ``first_time_check``: the stop came at the first check the minimum window time allowed
    (:meth:`tubeflow.core.flowrate.StoppingRule.first_time_check`, from the summary's
    ``stop_check_time`` / ``stop_check_period`` and warm-up end and the run's
    ``min_discharge_time``)."""
    reason = run.summary.get("stop_reason") or (run.samples.provenance.get("stop_reason") if run.samples else None)
    if reason != "ci_target":
        return None
    params = dict(run.samples.parameters) if run.samples is not None else {}
    params.update(run.summary.get("parameters") or {})
    f = _num(run.summary.get("target_ci95_fraction"))
    if f is None:
        f = _num(params.get("target_ci95_fraction"))
    if not (f and f > 0):
        return None
    t_open, min_time = _num(run.summary.get("estimate_start_time")), _num(params.get("min_discharge_time"))
    t_end, nominal = _num(run.summary.get("t_simulated")), _num(params.get("stop_check_interval"))
    first = None not in (t_open, min_time, t_end, nominal) and nominal > 0 and \
        StoppingRule(f, min_time=min_time).first_time_check_of(
            t_open, _num(run.summary.get("stop_check_time")), _num(run.summary.get("stop_check_period")),
            t_end, nominal, _num(run.summary.get("dt")) or 0.0)
    return f, bool(first)


def _window_for(rec: Dict, run: Run):
    if rec.get("steady_window"):
        return rec["steady_window"]
    w = run.summary.get("steady_window")
    if isinstance(w, (list, tuple)) and len(w) == 2 and all(_num(x) is not None for x in w):
        rec["window_source"] = "summary.json"
        return [float(w[0]), float(w[1])]
    rec["window_source"] = "whole record (no steady window)"
    return None


def _open_result(run: Run):
    """A run's blank result, its record and its samples (None without samples.h5), with the
    data-completeness check already recorded."""
    rec = _blank_record(run)
    res = RunResult(run, rec)
    s = run.samples
    if s is not None:
        rec["data"] = _attempt(rec, "data", s.completeness)
    return res, rec, s


def analyse_run(run: Run, steps: set, opts: Options, fill_phi: Optional[float] = None) -> RunResult:
    """Per-run analyses of a discharge run (``steps`` from :data:`NEEDS`)."""
    res, rec, s = _open_result(run)
    if s is None:
        return res
    if "flowrate" in steps:
        rule = _stop_rule(run)
        target = rule[0] if rule else None
        fr = _attempt(rec, "flowrate", lambda: analyse_flow_rate(s, n_batches=opts.flow_rate_batches,
                                                                 stopped_by_target=target,
                                                                 first_time_check=bool(rule and rule[1])))
        if fr is not None:
            res.raw["flowrate"] = fr
            rec.update(mass_flow_rate=fr["mass_flow_rate"], mass_flow_rate_ci95=fr["mass_flow_rate_ci95"],
                       mass_flow_rate_dof=fr["mass_flow_rate_dof"], mass_flow_rate_n_batches=fr["n_batches"],
                       mass_flow_rate_correlation_time=fr["correlation_time"],
                       mass_flow_rate_batch_length=fr["batch_length"], mass_flow_rate_slope=fr["slope_rate"],
                       mass_flux=fr["mass_flux"], mass_flux_ci95=fr["mass_flux_ci95"], steady_window=fr["steady_window"],
                       n_crossings=fr["n_crossings"], n_crossings_in_window=fr["n_crossings_in_window"],
                       record=fr["record"], flow_rate_source="orifice crossings")
            if target:
                rec["mass_flow_rate_ci95_batch_means"] = fr["mass_flow_rate_ci95_batch_means"]
                rec["mass_flow_rate_interval"] = interval_statement(target, fr["stopping_rule"]["interval_chose_stop"])
        elif _num(run.summary.get("mass_flow_rate")) is not None:
            area = math.pi * s.tube_diameter ** 2 / 4
            w = float(run.summary["mass_flow_rate"])
            ci = _num(run.summary.get("mass_flow_rate_ci95"))
            dof = _num(run.summary.get("mass_flow_rate_dof"))
            rec.update(mass_flow_rate=w, mass_flow_rate_ci95=ci, mass_flux=w / area,
                       mass_flow_rate_dof=int(dof) if dof is not None else CI_DOF,
                       mass_flux_ci95=ci / area if ci is not None else None, flow_rate_source="summary.json")
        rec["summary_mass_flow_rate"] = _num(run.summary.get("mass_flow_rate"))
    window = _window_for(rec, run)
    if "tube_packing" in steps:
        _tube_packing_step(rec, res, s, opts, window)
    phi = rec["packing_fraction"] or fill_phi
    rec["bulk_density"] = float(bulk_density(phi or opts.fallback_packing_fraction, s.density))
    rec["bulk_density_source"] = ("this run's tube packing fraction" if rec["packing_fraction"] else
                                  "the fill's packing fraction" if fill_phi else
                                  f"fallback packing fraction {opts.fallback_packing_fraction}")
    edges = ring_edges(s.tube_radius, s.particle_diameter, opts.ring_core_width, opts.ring_wall_width, opts.ring_wall_zone)
    rings = has_ring_samples(s)
    if "velocity" in steps:
        # primary profile: /ring_samples (schema v2) when the file has it; the plane-crossing
        # profile is kept as a second, independent estimate ("..._plane_crossings")
        ring = None
        if rings:
            ring = _attempt(rec, "ring_profiles", lambda: analyse_ring_profiles(
                s, window=window, mass_flow_rate=rec["mass_flow_rate"], bulk_density=rec["bulk_density"]))
        v = _attempt(rec, "velocity_profile" + ("_plane_crossings" if rings else ""), lambda: analyse_velocity_profile(
            s, window=window, edges=edges, average=opts.velocity_average, mass_flow_rate=rec["mass_flow_rate"],
            bulk_density=rec["bulk_density"]))
        if ring is not None:
            res.raw["velocity"] = ring
            _velocity_into(rec, ring, "solid-volume weighted (ring_samples)", "")
            _ring_zone_packing_into(rec, ring)
            rec["profile_source"] = "ring_samples"
            if v is not None:
                res.raw["velocity_plane_crossings"] = v
                _velocity_into(rec, v, opts.velocity_average, "_plane_crossings")
        elif v is not None:
            res.raw["velocity"] = v
            _velocity_into(rec, v, opts.velocity_average, "")
            rec["profile_source"] = "plane_crossings"
    if "packing_profile" in steps:
        pp = _attempt(rec, "packing_profile", lambda: analyse_packing_profile(s, edges, window=window or _record_tail(s, opts),
                                                                              max_frames=opts.max_frames))
        ring = res.raw.get("velocity") if res.raw.get("velocity", {}).get("source") == "ring_samples" else None
        if ring is None and rings:
            ring = _attempt(rec, "ring_profiles", lambda: analyse_ring_profiles(s, window=window))
        if ring is not None:
            res.raw["packing_rings"] = ring
            p = ring["profile"]
            rec["packing_profile"] = dict(area_averaged=ring["packing"]["area_averaged"],
                                          area_averaged_ci95=ring["packing"]["area_averaged_ci95"],
                                          phi=p["phi"], phi_ci95=p["phi_ci95"], r_lower=p["r_lower"], r_upper=p["r_upper"],
                                          n_samples=ring["n_samples"], n_batches=ring["n_batches"],
                                          ring_zone=ring["ring_zone"], source="ring_samples")
        if pp is not None:
            res.raw["packing"] = pp
            snap = dict(area_averaged=pp["exact"]["area_averaged"], area_averaged_ci95=pp["exact"]["area_averaged_ci95"],
                        centroid_area_averaged=pp["centroid"]["area_averaged"], n_frames=pp["exact"]["n_frames"],
                        z_range=pp["exact"]["z_range"])
            if ring is not None:
                rec["packing_profile_snapshots"] = dict(snap, source="snapshots (exact sphere-annulus volumes)")
            else:
                rec["packing_profile"] = snap
    if "walls" in steps:
        _walls_step(rec, res, s, opts, window)
    if "velocity" in steps and "walls" in steps and rec.get("velocity") is not None:
        rh = run_rheology(rec["velocity"]["wall_shear_rate"], rec["velocity"]["wall_shear_rate_ci95"],
                          rec.get("saturated_pressure"), rec.get("saturated_pressure_ci95"), s.particle_diameter,
                          s.density, rec["gaussian"]["r2"])
        rec.update({k: v for k, v in rh.items() if k != "reason"})
        if rh.get("reason"):
            rec["skipped"]["rheology"] = rh["reason"]
    if "contacts" in steps:
        c = _attempt(rec, "contacts", lambda: analyse_contacts(s, window, exclude_bottom=opts.exclude_bottom))
        if c is not None:
            rec["contacts"] = c
    if "waves" in steps:
        wv = _attempt(rec, "waves", lambda: analyse_waves(s, window, orifice_flow_rate=rec["mass_flow_rate"],
                                                          orifice_flow_rate_ci95=rec["mass_flow_rate_ci95"]))
        if wv is not None:
            res.raw["waves"] = wv
            rec["waves"] = wave_record(wv)
    return res


def _tube_packing_step(rec: Dict, res: RunResult, s, opts: Options, window) -> None:
    """Tube packing fraction (the bulk density's, eq. 26) over the column the bed fills: the
    slabs up to the measured mean free surface when the bed sank into the tube (an empty top
    would dilute it), else to the tube top; the whole-tube mean beside it."""
    whole = _attempt(rec, "tube_packing", lambda: tube_packing_fraction(s, window, n_batches=opts.n_batches))
    if whole is None:
        return
    rec.update(packing_fraction=whole["packing_fraction"], packing_fraction_ci95=whole["packing_fraction_ci95"],
               packing_fraction_whole_tube=whole["packing_fraction"],
               packing_fraction_whole_tube_ci95=whole["packing_fraction_ci95"],
               packing_fraction_z_range=whole["z_range"], packing_fraction_column="tube (bed fills it)")
    h = _mean_surface(res, s, window)
    fs = res.raw.get("free_surface") or {}
    if h is None or fs.get("tube_full") is not False or not h > whole["z_range"][0]:
        return
    clip = _attempt(rec, "tube_packing_clipped", lambda: tube_packing_fraction(
        s, window, z_range=(whole["z_range"][0], h), n_batches=opts.n_batches))
    if clip is not None:
        rec.update(packing_fraction=clip["packing_fraction"], packing_fraction_ci95=clip["packing_fraction_ci95"],
                   packing_fraction_z_range=clip["z_range"],
                   packing_fraction_column=f"below the mean free surface {h * 1e3:.2f} mm")


def _ring_zone_packing_into(rec: Dict, ring: Dict) -> None:
    """The packing fraction where the thesis read it: area-averaged over the rings of the
    profile zone (developed flow, clear of the orifice's converging zone), batch-means interval."""
    rec["packing_fraction_ring_zone"] = ring["packing"]["area_averaged"]
    rec["packing_fraction_ring_zone_ci95"] = ring["packing"]["area_averaged_ci95"]
    rec["ring_zone"] = ring.get("ring_zone")


def _velocity_into(rec: Dict, v: Dict, average: str, suffix: str) -> None:
    """The report fields of a velocity-profile analysis; ``suffix`` "" for the primary one."""
    g, ch = v["gaussian"], v["characteristics"]
    rec["gaussian" + suffix] = dict(A=g["A"], B=g["B"], Y=g["Y"], Z=g["Z"], r2=g["r2"],
                                    ci95={k: _num(x) for k, x in g["ci95"].items()}, n_rings=g["n_points"],
                                    interval=g.get("interval"), at_bound=g.get("at_bound"))
    if "ci95_fit" in g and g.get("n_batch_fits"):
        rec["gaussian" + suffix]["ci95_fit_covariance"] = {k: _num(x) for k, x in g["ci95_fit"].items()}
    vel = {k: ch[k] for k in ("slip_velocity", "slip_velocity_ci95", "centre_velocity", "centre_velocity_ci95",
                              "axis_velocity", "mean_velocity_from_flow_rate", "wall_shear_rate", "wall_shear_rate_ci95",
                              "shear_band_thickness", "band_level", "slip_radius")}
    vel["n_crossings"] = v.get("n_crossings")
    vel["average"] = average
    vel["source"] = v.get("source", "plane_crossings")
    rec["velocity" + suffix] = vel
    rec["shear_band_thickness_d" + suffix] = ch["shear_band_thickness_d"]
    rec["shear_band_thickness_d" + suffix + "_ci95"] = ch["shear_band_thickness_d_ci95"]
    if "shear_band_definition" in ch:      # the band read off the ring profile; eq. 22's beside it
        vel.update(shear_band_definition=ch["shear_band_definition"], shear_band_interval=ch.get("shear_band_interval"),
                   gaussian_shear_band_thickness_d=ch.get("gaussian_shear_band_thickness_d"),
                   gaussian_shear_band_thickness_d_ci95=ch.get("gaussian_shear_band_thickness_d_ci95"))
    else:
        vel["shear_band_definition"] = f"eq. 22 fit: distance from r_s to {ch['band_level']:g} of (v_c - v_slip)"


def run_record(run_dir: str, steps=("flowrate", "tube_packing"), opts: Optional[Options] = None) -> Dict[str, object]:
    """The report's per-run record of one run folder (the numbers ``report.json`` shows), for
    drivers that need them without a whole report (study, calibration, reservoir study)."""
    from .io import load_run
    return analyse_run(load_run(run_dir), set(steps), opts or Options()).record


def _record_tail(s, opts: Options):
    span = s.time_span("wall_samples") or s.time_span("slab_samples") or s.time_span("snapshot_index")
    if not span:
        return None
    return [span[1] - opts.static_fraction * (span[1] - span[0]), span[1]]


def _mean_surface(res: RunResult, samples, window) -> Optional[float]:
    """The bed's mean free surface over ``window`` (postproc.waves.free_surface, kept in
    ``res.raw["free_surface"]`` for callers), None for a file without slab samples: the Janssen
    fit's depth datum when the tube is not full."""
    try:
        res.raw["free_surface"] = free_surface(samples, window)
    except SampleFileError:
        return None
    return res.raw["free_surface"].get("mean")


def _walls_into(rec: Dict, res: RunResult, w: Dict) -> None:
    res.raw["walls"] = w
    j = w.get("janssen")
    if j:
        rec["janssen"] = {k: (v if isinstance(v, (bool, str)) else _num(v)) for k, v in j.items()}
        if j.get("note"):
            rec["skipped"]["janssen (interpretation)"] = j["note"]
    else:
        rec["janssen"] = dict(mu_eff=None, saturation_length=None)
        rec["skipped"]["janssen"] = w.get("janssen_error", "fit failed")
    for k in ("mu_eff", "mu_eff_ci95", "saturated_pressure", "saturated_pressure_ci95", "saturated_shear_stress",
              "saturated_shear_stress_ci95", "saturated", "saturated_zone_depth", "exclude_bottom"):
        rec[k] = w.get(k)


def _walls_step(rec: Dict, res: RunResult, s, opts: Options, window) -> None:
    """The wall analysis over ``window`` (the steady window of a run, the tail of a fill) into the record."""
    w = _attempt(rec, "walls", lambda: analyse_walls(s, rec["bulk_density"], window=window,
                                                     exclude_bottom=opts.exclude_bottom, n_batches=opts.wall_batches,
                                                     surface_height=_mean_surface(res, s, window)))
    if w is not None:
        _walls_into(rec, res, w)


def analyse_fill(run: Run, steps: set, opts: Options) -> RunResult:
    """The static bed (stage "fill"): packing, the static Janssen profile, contacts, all from
    the last ``opts.static_fraction`` of the record."""
    res, rec, s = _open_result(run)
    if s is None:
        return res
    tail = _record_tail(s, opts)
    tp = _attempt(rec, "tube_packing", lambda: tube_packing_fraction(s, tail, n_batches=opts.n_batches))
    if tp is not None:
        rec.update(packing_fraction=tp["packing_fraction"], packing_fraction_ci95=tp["packing_fraction_ci95"])
    rec["bulk_density"] = float(bulk_density(rec["packing_fraction"] or opts.fallback_packing_fraction, s.density))
    edges = ring_edges(s.tube_radius, s.particle_diameter, opts.ring_core_width, opts.ring_wall_width, opts.ring_wall_zone)
    if "packing_profile" in steps:
        pp = _attempt(rec, "packing_profile", lambda: analyse_packing_profile(s, edges, window=tail, max_frames=opts.max_frames))
        if pp is not None:
            res.raw["packing"] = pp
            rec["packing_profile"] = dict(area_averaged=pp["exact"]["area_averaged"],
                                          area_averaged_ci95=pp["exact"]["area_averaged_ci95"],
                                          centroid_area_averaged=pp["centroid"]["area_averaged"],
                                          n_frames=pp["exact"]["n_frames"])
    if "walls" in steps:
        _walls_step(rec, res, s, opts, tail)
    if "contacts" in steps:
        c = _attempt(rec, "contacts", lambda: analyse_contacts(s, tail, exclude_bottom=opts.exclude_bottom))
        if c is not None:
            rec["contacts"] = c
    return res


# ------------------------------------------------------------------------------------------
# output functions
# ------------------------------------------------------------------------------------------
def to_jsonable(obj):
    """numpy -> lists/floats, NaN/inf -> None (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def write_csv(path: str, columns: Dict[str, Sequence]) -> str:
    names = list(columns)
    n = max((len(v) for v in columns.values()), default=0)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for i in range(n):
            row = []
            for k in names:
                v = columns[k][i] if i < len(columns[k]) else ""
                v = to_jsonable(v)
                row.append("" if v is None else (f"{v:.9g}" if isinstance(v, float) else v))
            w.writerow(row)
    return path


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in name)


def _run_label(r: RunResult) -> str:
    sweep = os.path.basename(r.run.sweep)
    return f"{sweep}/{r.run.name}" if sweep else r.run.name


# ------------------------------------------------------------------------------------------
# the report
# ------------------------------------------------------------------------------------------
@dataclass
class _Outputs:
    """Where a report's files go, and the lists of what it wrote and skipped."""
    out_dir: str
    figures: List[str] = field(default_factory=list)
    tables: List[str] = field(default_factory=list)
    skipped: List[Dict[str, object]] = field(default_factory=list)

    def path(self, name: str) -> str:
        return os.path.join(self.out_dir, name)


def build_report(paths: Sequence[str], out_dir: str, analyses: Sequence[str] = ANALYSES,
                 opts: Optional[Options] = None, json_name: str = "report.json") -> Dict[str, object]:
    """Analyse every run under ``paths`` and write figures, CSV tables and ``json_name`` into
    ``out_dir``. Returns the report dict. Raises SampleFileError if no run is found. Each
    analysis asked for (``NEEDS``) adds its cross-run results, figures and tables in turn."""
    opts = opts or Options()
    for a in analyses:
        if a not in ANALYSES:
            raise ValueError(f"unknown analysis {a!r}; allowed: {', '.join(ANALYSES)}")
    steps = set().union(*(NEEDS[a] for a in analyses))
    coll: Collection = discover(paths)
    os.makedirs(out_dir, exist_ok=True)
    out = _Outputs(out_dir)
    fills, results = _analyse_runs(coll, steps, opts, out)
    ok = [r for r in results if r.run.ok]
    report: Dict[str, object] = dict(
        tool="postproc", version=__version__, created_utc=datetime.datetime.utcnow().isoformat(timespec="seconds") + "Z",
        inputs=[os.path.abspath(p) for p in paths], analyses=list(analyses), options=opts.__dict__,
        runs=[r.record for r in results], fill={os.path.basename(k): v.record for k, v in fills.items()})
    _report_beverloo(report, ok, analyses, opts, out)
    _report_packing_mean(report, ok, fills)
    _report_runs(results, analyses, out)
    if "profiles" in analyses:
        _report_profiles(results, fills, out)
    if "walls" in analyses or "rheology" in analyses:
        _report_walls(results, fills, out)
    if "rheology" in analyses:
        _report_rheology(report, ok, out)
    report["trends"] = trends_vs_flow_rate([r.record for r in ok])
    if "contacts" in analyses:
        _report_contacts(report, results, fills, out)
    if "waves" in analyses:
        _report_waves(results, out)
    report["skipped"] = out.skipped
    report["figures"] = [os.path.relpath(f, out_dir) for f in out.figures]
    report["tables"] = [os.path.relpath(t, out_dir) for t in out.tables]
    report["thesis_reference"] = dict(C=0.75, k=1.5, packing_fraction=0.60, shear_band_thickness_d=[1, 2])
    with open(os.path.join(out_dir, json_name), "w") as fh:
        json.dump(to_jsonable(report), fh, indent=1, allow_nan=False)
    return report


def _analyse_runs(coll: Collection, steps, opts: Options, out: _Outputs):
    """Every fill and discharge analysed (:func:`analyse_fill`, :func:`analyse_run`); what each
    skipped, and the runs a sweep lists without a folder, go to ``out.skipped``."""
    fills = {sweep: analyse_fill(run, steps, opts) for sweep, run in coll.fill.items()}
    results: List[RunResult] = []
    for run in coll.discharge:
        fr = fills.get(run.sweep)
        results.append(analyse_run(run, steps, opts, fill_phi=fr.record.get("packing_fraction") if fr else None))
    for r in list(fills.values()) + results:
        if not r.run.ok:
            out.skipped.append(dict(run=_run_label(r), analysis="cross-run fits",
                                    reason=f"status {r.run.status!r}" + (f": {r.run.error}" if r.run.error else "")))
        for a, reason in r.record["skipped"].items():
            out.skipped.append(dict(run=_run_label(r), analysis=a, reason=reason))
    for m in coll.missing:
        out.skipped.append(dict(run=f"{os.path.basename(m['sweep'])}/orifice {m['orifice_diameter']}", analysis="all",
                                reason=f"listed in the sweep summary with status {m['status']!r} but has no run folder"))
    return fills, results


def _report_beverloo(report, ok, analyses, opts: Options, out: _Outputs) -> None:
    """Eq. 1 over the ok runs (:func:`postproc.beverloo.beverloo_analysis`), its figure and table."""
    report["beverloo"] = dict(C=None, k=None, C_ci95=None, k_ci95=None, unchoked_orifice_diameter=None,
                              C_k_correlation=None, C_k_fixed=None, C_k_fixed_ci95=None, k_fixed=opts.k_fixed)
    if "beverloo" not in analyses:
        return
    pts = [dict(run=_run_label(r), orifice_diameter=r.record["orifice_diameter"], mass_flow_rate=r.record["mass_flow_rate"],
                mass_flow_rate_ci95=r.record["mass_flow_rate_ci95"] if r.record["mass_flow_rate_ci95"] is not None else float("nan"),
                mass_flow_rate_dof=r.record.get("mass_flow_rate_dof"),
                particle_diameter=r.record["particle_diameter"], tube_diameter=r.record["tube_diameter"],
                density=r.record["density"],
                packing_fraction=r.record["packing_fraction"] if r.record["packing_fraction"] is not None else float("nan"))
           for r in ok if r.record["mass_flow_rate"] is not None and r.record["orifice_diameter"] is not None]
    g = ok[0].run.samples.g if ok else GRAVITY
    try:
        bev = beverloo_analysis(pts, g=g, fallback_packing_fraction=opts.fallback_packing_fraction,
                                n_sigma=opts.unchoke_sigma, dilute_drop=opts.unchoke_dilute_drop,
                                k_fixed=opts.k_fixed)
        report["beverloo"] = bev
        out.figures.append(plots.beverloo(bev, out.path("beverloo.png")))
        out.tables.append(write_csv(out.path("beverloo_points.csv"), {
            k: [p.get(k) for p in bev["points"]] for k in
            ("run", "orifice_diameter", "mass_flow_rate", "mass_flow_rate_ci95", "mass_flow_rate_dof",
             "beverloo_prediction", "beverloo_prediction_k_fixed",
             "packing_fraction", "bulk_density", "included", "tube_diameter", "particle_diameter")}))
    except ValueError as exc:
        report["beverloo"]["skipped"] = str(exc)
        out.skipped.append(dict(run="(sweep)", analysis="beverloo", reason=str(exc)))


def _report_packing_mean(report, ok, fills) -> None:
    """The sweep's packing fraction (the choked runs' mean where eq. 1 measured it) and bulk density."""
    bev = report["beverloo"]
    if bev.get("packing_fraction") is not None and "measured" in str(bev.get("packing_fraction_source")):
        report["packing_fraction_mean"] = bev["packing_fraction"]
        report["packing_fraction_source"] = "mean tube packing fraction of the choked (Beverloo) runs"
    else:
        phis = [r.record["packing_fraction"] for r in ok if r.record["packing_fraction"] is not None]
        fill_phis = [f.record["packing_fraction"] for f in fills.values() if f.record["packing_fraction"] is not None]
        if phis:
            report["packing_fraction_mean"], report["packing_fraction_source"] = float(np.mean(phis)), "mean over ok discharge runs"
        elif fill_phis:
            report["packing_fraction_mean"], report["packing_fraction_source"] = float(np.mean(fill_phis)), "static fill"
        else:
            report["packing_fraction_mean"], report["packing_fraction_source"] = None, "no packing data"
    if report["packing_fraction_mean"] is not None and ok:
        report["bulk_density"] = float(bulk_density(report["packing_fraction_mean"], ok[0].record["density"]))


def _report_runs(results, analyses, out: _Outputs) -> None:
    """The flow-rate figure and the one-row-per-run table ``runs.csv``."""
    with_fr = [r for r in results if "flowrate" in r.raw]
    if "flowrate" in analyses and with_fr:
        out.figures.append(plots.flowrate([dict(r.record, flowrate=r.raw["flowrate"]) for r in with_fr],
                                          out.path("flowrate.png")))
    rows = {k: [r.record.get(k) for r in results] for k in
            ("name", "status", "in_fits", "orifice_diameter", "tube_diameter", "particle_diameter", "mass_flow_rate",
             "mass_flow_rate_ci95", "mass_flux", "packing_fraction", "shear_band_thickness_d", "mu_eff",
             "inertial_number", "quasi_static")}
    rows["steady_t0"] = [(r.record.get("steady_window") or [None, None])[0] for r in results]
    rows["steady_t1"] = [(r.record.get("steady_window") or [None, None])[1] for r in results]
    for k in ("A", "B", "Y", "Z", "r2"):
        rows["gaussian_" + k] = [(r.record.get("gaussian") or {}).get(k) for r in results]
    for k in ("mu_eff", "saturation_length", "top_stress", "janssen_K"):
        rows["janssen_" + k] = [(r.record.get("janssen") or {}).get(k) for r in results]
    out.tables.append(write_csv(out.path("runs.csv"), rows))


def _report_profiles(results, fills, out: _Outputs) -> None:
    """Velocity and packing profiles: figures and one table per run and source."""
    vel = [dict(r.record, velocity=r.raw["velocity"], tube_radius=r.run.samples.tube_radius)
           for r in results if "velocity" in r.raw]
    if vel:
        out.figures.append(plots.velocity_profiles(vel, out.path("velocity_profiles.png")))
        out.figures.append(plots.normalised_profiles(vel, out.path("velocity_profiles_normalised.png")))
        for r in results:
            for key, tag in (("velocity", ""), ("velocity_plane_crossings", "_plane_crossings")):
                if key not in r.raw:
                    continue
                p = r.raw[key]["profile"]
                cols = {"r_lower": p["r_lower"], "r_upper": p["r_upper"], "r_mean": p["r"], "velocity": p["velocity"],
                        "velocity_ci95": p["velocity_ci95"], "normalised": p["normalised"], "count": p["count"]}
                if "phi" in p:
                    cols.update(phi=p["phi"], phi_ci95=p["phi_ci95"])
                out.tables.append(write_csv(out.path(f"velocity_profile{tag}_{_safe(_run_label(r))}.csv"), cols))
    pk = [r for r in list(fills.values()) + results if "packing" in r.raw or "packing_rings" in r.raw]
    if pk:
        out.figures.append(plots.packing_profiles(
            [dict(label=_run_label(r), packing=r.raw.get("packing"), rings=r.raw.get("packing_rings"),
                  particle_diameter=r.record["particle_diameter"]) for r in pk],
            out.path("packing_profiles.png")))
        for r in pk:
            if "packing" in r.raw:
                ex, ce = r.raw["packing"]["exact"], r.raw["packing"]["centroid"]
                out.tables.append(write_csv(out.path(f"packing_profile_{_safe(_run_label(r))}.csv"), {
                    "r_lower": ex["r_lower"], "r_upper": ex["r_upper"], "phi_exact": ex["phi"],
                    "phi_exact_ci95": ex["phi_ci95"], "phi_centroid": ce["phi"]}))
            if "packing_rings" in r.raw:
                p = r.raw["packing_rings"]["profile"]
                out.tables.append(write_csv(out.path(f"packing_profile_rings_{_safe(_run_label(r))}.csv"), {
                    "r_lower": p["r_lower"], "r_upper": p["r_upper"], "phi": p["phi"], "phi_ci95": p["phi_ci95"]}))


def _report_walls(results, fills, out: _Outputs) -> None:
    """Wall stresses against depth: the figure and one table per run."""
    wl = [r for r in list(fills.values()) + results if "walls" in r.raw]
    if wl:
        out.figures.append(plots.wall_stress([dict(label=_run_label(r) + (" (static)" if r.run.stage == "fill" else ""),
                                               walls=r.raw["walls"], tube_radius=r.run.samples.tube_radius) for r in wl],
                                         out.path("wall_stress.png")))
        for r in wl:
            p = r.raw["walls"]["profile"]
            out.tables.append(write_csv(out.path(f"wall_stress_{_safe(_run_label(r))}.csv"), {
                k: p[k] for k in ("z", "depth", "normal_stress", "normal_stress_ci95", "shear_stress",
                                  "shear_stress_ci95", "used_in_fit")}))


def _report_rheology(report, ok, out: _Outputs) -> None:
    """mu_eff against the inertial number over the ok runs, and its figure."""
    rs = rheology_summary([r.record for r in ok])
    report["rheology"] = rs
    if any(r.record.get("inertial_number") is not None and r.record.get("mu_eff") is not None for r in ok):
        out.figures.append(plots.rheology([r.record for r in ok], rs["fit"], out.path("rheology.png")))
    else:
        out.skipped.append(dict(run="(sweep)", analysis="rheology figure", reason="no ok run has both I and mu_eff"))
    if rs["fit"].get("model") is None:
        out.skipped.append(dict(run="(sweep)", analysis="mu(I) fit", reason=rs["fit"].get("reason")))


def _report_contacts(report, results, fills, out: _Outputs) -> None:
    """Particle-wall contacts of every run: the figure and ``contacts.csv``."""
    crow = []
    for r in list(fills.values()) + results:
        c = r.record.get("contacts")
        if c:
            crow.append(dict(c, run=_run_label(r), mass_flux=r.record.get("mass_flux") or 0.0,
                             particle_diameter=r.record["particle_diameter"]))
    if crow:
        report["contacts"] = crow
        out.figures.append(plots.contacts(crow, out.path("contacts.png")))
        out.tables.append(write_csv(out.path("contacts.csv"), {k: [c.get(k) for c in crow] for k in
                                ("run", "particle_diameter", "mass_flux", "contacts_per_area", "contacts_per_area_ci95",
                                 "area_per_contact", "area_per_contact_ci95", "contact_area_fraction",
                                 "contact_area_fraction_ci95")}))


def _report_waves(results, out: _Outputs) -> None:
    """Density waves: the axial profiles, space-time and noise figures and a table per run."""
    for r in results:
        if "waves" in r.raw:
            w, lab = r.raw["waves"], _run_label(r)
            out.figures.append(plots.waves_axial(w, lab, out.path(f"waves_axial_{_safe(lab)}.png")))
            out.figures.append(plots.spacetime(w, lab, out.path(f"spacetime_{_safe(lab)}.png")))
            if w.get("flow_source") == "crossings":
                out.figures.append(plots.wave_noise_profiles(w, lab, out.path(f"waves_noise_{_safe(lab)}.png")))
            cols = {"z": w["z"]}
            for key in ("phi", "flow"):
                for stat in ("mean", "std", "min", "max"):
                    cols[f"{key}_{stat}"] = w[f"{key}_stats"][stat]
            out.tables.append(write_csv(out.path(f"axial_profiles_{_safe(lab)}.csv"), cols))
            if not w["long_tube"]:
                out.skipped.append(dict(run=lab, analysis="waves (interpretation)",
                                    reason=f"short tube (L/D = {w['aspect_ratio']:.1f} < 10): profiles and "
                                           "space-time shown, but density waves need a long tube to develop"))

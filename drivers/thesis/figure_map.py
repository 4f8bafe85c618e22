"""The figure map: every thesis result beside the package's number, interval and verdict.

The figure map of the thesis campaign: every thesis result beside the package's
number with its 95 % interval and a verdict, built from the stored case records alone.

    /usr/bin/python3 -m drivers.thesis map        (docs/thesis/README.md, results.json, figures)

Inputs: ``docs/thesis/cases/GROUP/orifice_X.json`` (written by :mod:`drivers.thesis`). Every
number in the table is computed here from those records with postproc's pure functions
(:func:`postproc.beverloo.beverloo_analysis`, :func:`postproc.beverloo.fit_beverloo_k_fixed`,
:func:`postproc.trends.weighted_slope`, :func:`tubeflow.core.stats.one_way_pool`) and stored in
``results.json`` with the record files it came from; the test suite recomputes it.

Verdicts. A thesis number is quoted to its last digit (C = 0.75 means 0.745 - 0.755): its
*tolerance* is half that digit. ``reproduced``: the package's 95 % interval overlaps the thesis
value +- tolerance; ``not reproduced``: it does not (the difference is given); for a trend
("widens with flow rate"): ``reproduced`` when the slope is distinguishable from 0 with the
thesis' sign, ``not reproduced`` when distinguishable with the other sign, ``not resolved`` when
the interval holds 0 (the noise can produce either sign); ``not run`` when a group's records are
missing (the command and the CPU estimate say what would fill the row); ``not comparable`` when
the package's setup cannot measure the quantity (the reason is given). An interval that holds
the thesis value but is wider than the row's resolution (25 % of the thesis value unless the
row says otherwise) is ``not resolved`` too: it would hold very different values as well. The
package's own stiffness check says ``converged`` / ``not converged`` / ``not resolved``
(interval wider than :data:`STIFFNESS_RESOLUTION`); a set-up factor's effect on W (the thesis'
set-up against the short tube, which the thesis never compared) says ``distinguishable`` /
``not distinguishable`` from no effect.
"""
from __future__ import annotations

import glob
import math
import os
from typing import Dict, List, Optional, Sequence

import numpy as np

from drivers.thesis.cases import (FIGURES, FRICTION_SWEEPS, FUNNEL_SHORT_BASE, GROUPS, STIFFNESS_GROUPS,
                                  THESIS_SETUP_BASE, THESIS_SETUP_FACTOR_ORIFICE, THESIS_SETUP_ORIFICES,
                                  THESIS_YOUNG_MODULUS, plan_table, record_ok, sweep_suffix)
from drivers.thesis.cost import carried_cases, cost_section
from drivers.thesis.figures import write_figures
from tubeflow.core.flowrate import CI_DOF
from tubeflow.core.hertz_theory import effective_modulus
from tubeflow.core.params import GRAVITY
from drivers.thesis.causes import SETUP_FIGURE, assign_causes  # noqa: E402
from tubeflow.core.runfiles import read_json, write_json
from tubeflow.core.stats import log_ratio_term, mean_ci95, one_way_pool, paired_log_ratio, t975

VERDICTS = ("reproduced", "not reproduced", "not resolved", "not run", "not comparable")
#: the verdicts of the package's own checks (stiffness convergence, set-up factors)
CHECK_VERDICTS = ("converged", "not converged", "distinguishable", "not distinguishable")


# ------------------------------------------------------------------------------ loading
def load_records(records: Optional[str]) -> Dict[str, List[Dict[str, object]]]:
    """group -> its records (sorted by orifice), each with ``_file`` (path relative to ``records``)."""
    out: Dict[str, List[Dict[str, object]]] = {}
    if not records or not os.path.isdir(records):
        return out
    for path in sorted(glob.glob(os.path.join(records, "*", "orifice_*.json"))):
        rec = read_json(path, fix=f"restore it (git checkout -- {path}) or delete it to run the case again")
        rec["_file"] = os.path.relpath(path, records)
        out.setdefault(rec["group"], []).append(rec)
    for g in out.values():
        g.sort(key=lambda r: r["orifice_diameter"])
    return out


def _num(x) -> Optional[float]:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


# ------------------------------------------------------------------------------ per group
def group_beverloo(recs: Sequence[Dict[str, object]], k_fixed: float = 1.5,
                   dilute_drop: float = 0.05) -> Dict[str, object]:
    """Eq. 1 fitted to one group's runs (free C, k; C at k = ``k_fixed``; un-choking: a run is
    un-choked when its tube packing lies more than ``dilute_drop`` below the dense value)."""
    from postproc.beverloo import beverloo_analysis
    ok = [r for r in recs if record_ok(r)]
    failed = [dict(orifice_diameter=r["orifice_diameter"], status=r.get("status"), message=r.get("message", ""))
              for r in recs if not record_ok(r)]
    pts = [dict(orifice_diameter=r["orifice_diameter"], mass_flow_rate=r["run"]["mass_flow_rate"],
                mass_flow_rate_ci95=r["run"].get("mass_flow_rate_ci95") or float("nan"),
                mass_flow_rate_dof=r["run"].get("mass_flow_rate_dof"),
                particle_diameter=r["run"]["particle_diameter"], tube_diameter=r["run"]["tube_diameter"],
                density=r["run"]["density"],
                packing_fraction=_num(r["run"].get("packing_fraction")) or float("nan")) for r in ok]
    files = [r["_file"] for r in ok]
    if len(pts) < 3:
        return dict(available=False, reason=f"{len(pts)} ok run(s); the fit needs 3", files=files, failed=failed)
    try:
        bev = beverloo_analysis(pts, k_fixed=k_fixed, dilute_drop=dilute_drop)
    except ValueError as exc:
        return dict(available=False, reason=str(exc), files=files, failed=failed)
    inc = [p["orifice_diameter"] for p in bev["points"] if p["included"]]
    exc_ = [p["orifice_diameter"] for p in bev["points"] if not p["included"]]
    keep = ("C", "C_ci95", "k", "k_ci95", "C_k_correlation", "C_k_fixed", "C_k_fixed_ci95", "k_fixed",
            "chi2_reduced", "dof", "r2", "n_points", "bulk_density", "packing_fraction", "unchoked_orifice_diameter",
            "extra_scatter_rel")
    out = {k: bev.get(k) for k in keep}
    out["extra_scatter_rel_k_fixed"] = (bev.get("k_fixed_fit") or {}).get("extra_scatter_rel")
    out.update(available=True, files=files, failed=failed, included_orifices=inc, excluded_orifices=exc_,
               excluded=bev.get("excluded"), departures=bev.get("departures"),
               dense_packing_fraction=next(iter(bev["dense_packing_fraction_per_tube_diameter"].values()), None),
               unchoking_bracket=[max(inc) if inc else None, min(exc_) if exc_ else None],
               points=[{k: p.get(k) for k in ("orifice_diameter", "mass_flow_rate", "mass_flow_rate_ci95",
                                               "included", "beverloo_prediction", "beverloo_prediction_k_fixed")}
                       for p in bev["points"]])
    return out


def c_at_k(recs: Sequence[Dict[str, object]], k: float, bulk_density: Optional[float] = None,
           dense_packing_fraction: Optional[float] = None, dilute_drop: float = 0.05,
           min_points: int = 2) -> Dict[str, object]:
    """C of eq. 1 with k held (the friction sweeps: k at the base group's free-fit value). Runs
    whose tube packing fraction lies more than ``dilute_drop`` below ``dense_packing_fraction``
    (the base group's choked value) are un-choked and left out, as in the Beverloo analysis.
    The points weigh by their intervals widened by the scatter about eq. 1 estimated from
    themselves (``extra_scatter='auto'``, :func:`postproc.beverloo.fit_beverloo_k_fixed`).
    With ``min_points=1`` a single run gives C = W / (rho_b sqrt(g) (D_o - k d)^(5/2)) (eq. 1),
    its half-width from the run's own W and phi intervals in quadrature (no scatter about eq. 1
    can be seen from one orifice, nor the fill's offset)."""
    from postproc.beverloo import fit_beverloo_k_fixed
    ok = [r for r in recs if record_ok(r)]
    if dense_packing_fraction is not None:
        ok = [r for r in ok if (_num(r["run"].get("packing_fraction")) or 0.0) >= dense_packing_fraction - dilute_drop]
    if len(ok) < max(1, min_points):
        return dict(available=False, reason=f"{len(ok)} ok run(s); C at fixed k needs {max(1, min_points)}")
    phi = [_num(r["run"].get("packing_fraction")) for r in ok]
    rho_p = ok[0]["run"]["density"]
    rho_b = bulk_density or (float(np.mean([x for x in phi if x is not None])) * rho_p if any(phi) else 0.6 * rho_p)
    if len(ok) == 1:
        return _c_one_run(ok[0], k, rho_b, bulk_density is None)
    try:
        f = fit_beverloo_k_fixed([r["orifice_diameter"] for r in ok], [r["run"]["mass_flow_rate"] for r in ok],
                                 [r["run"].get("mass_flow_rate_ci95") or float("nan") for r in ok],
                                 [r["run"]["particle_diameter"] for r in ok], rho_b, k_fixed=k,
                                 mass_flow_rate_dof=[r["run"].get("mass_flow_rate_dof") for r in ok],
                                 extra_scatter="auto")
    except ValueError as exc:
        return dict(available=False, reason=str(exc))
    return dict(available=True, C=f["C"], C_ci95=f["C_ci95"], k=k, n_points=f["n_points"], bulk_density=rho_b,
                extra_scatter_rel=f["extra_scatter_rel"], files=[r["_file"] for r in ok])


def _c_one_run(rec: Dict[str, object], k: float, rho_b: float, phi_counts: bool) -> Dict[str, object]:
    """C of eq. 1 at k from one run (:func:`c_at_k` with one orifice)."""
    from postproc.beverloo import beverloo_mass_flow_rate
    run = rec["run"]
    B = float(beverloo_mass_flow_rate(rec["orifice_diameter"], 1.0, k, rho_b, run["particle_diameter"], GRAVITY))
    W, hW = run["mass_flow_rate"], _num(run.get("mass_flow_rate_ci95"))
    if B <= 0 or not W or hW is None:
        return dict(available=False, reason="one run without a flow-rate interval or with D_o <= k d")
    phi, hphi = _num(run.get("packing_fraction")), _num(run.get("packing_fraction_ci95"))
    rel = math.hypot(hW / W, (hphi / phi) if (phi_counts and phi and hphi) else 0.0)
    C = W / B
    return dict(available=True, C=C, C_ci95=C * rel, k=k, n_points=1, bulk_density=rho_b, extra_scatter_rel=None,
                files=[rec["_file"]])


def scatter_note(tau: Optional[float]) -> str:
    """How the fit weighed its points: the scatter about eq. 1 beyond the runs' own intervals."""
    tau = _num(tau)
    if not tau:
        return "weights: the runs' own intervals (no scatter beyond them)"
    return f"weights: the runs' intervals and the points' scatter about eq. 1, {100 * tau:.3g} % of W (chi2_red = 1)"


def _at(run: Dict[str, object], path: Sequence[str], suffix: str = "") -> Optional[float]:
    """The finite number at ``path`` (+ ``suffix`` on its last key) of a run record, else None."""
    v = run
    for k in path[:-1]:
        v = (v or {}).get(k)
    return _num((v or {}).get(path[-1] + suffix))


def janssen_datum(recs: Sequence[Dict[str, object]]):
    """Which Janssen fit of a group's records to compare (postproc.walls.analyse_walls): where
    every ok run's bed surface sank into the tube (``free_surface_*`` present), eq. 24 as
    written, zero stress at the free surface and depth from it; else the tube-top fit with its
    inlet stress sigma_0 (the thesis' datum, a full tube under a funnel). Returns (key prefix,
    words for the note)."""
    js = [(r["run"].get("janssen") or {}) for r in recs if record_ok(r)]
    if js and all(j.get("free_surface_saturation_length") is not None for j in js):
        below = [r["run"]["tube_length"] - r["run"]["janssen"]["free_surface_height"] for r in recs if record_ok(r)]
        span = f"{min(below) * 1e3:.1f}" + (f"-{max(below) * 1e3:.1f}" if max(below) - min(below) >= 5e-5 else "")
        return "free_surface_", (f"the bed's free surface ({span} mm below the tube top: eq. 24 as written, "
                                 f"zero stress there)")
    return "", "the tube top (eq. 24 with the inlet stress sigma_0 free)"


# ------------------------------------------------------------------------------ measures re-derived from the records
#: the scene's default profile zone (tubeflow.core.params profile_zone_lower/upper_fraction), for
#: records that do not store their ring zone
PROFILE_ZONE_FRACTIONS = (1.0 / 3.0, 2.0 / 3.0)
#: degrees of freedom of a record's ring intervals: the ring batch plan has >= 10 batches
RING_DOF = 9


def rederive(recs: Dict[str, List[Dict[str, object]]]) -> None:
    """Bring every record's measures to their current definitions from what the record holds
    (in memory; the stored files are not changed): the tube packing fraction clipped at the
    measured free surface (:func:`clip_packing`), the shear band read off the stored ring
    profile (:func:`profile_band`) and where it was measured against the wall stress's
    saturation (:func:`band_zone`)."""
    for rs in recs.values():
        for rec in rs:
            if isinstance(rec.get("run"), dict):
                clip_packing(rec)
                profile_band(rec)


def clip_packing(rec: Dict[str, object]) -> None:
    """The tube packing fraction over the column the bed fills (postproc.report clips the slabs
    at the measured mean free surface h for new runs). A record written before that holds the
    whole-tube mean over the slabs z_lo <= z <= L (z_lo = max(D_o, 2 d), postproc.packing); with
    the top above h empty it is phi_col (h - z_lo) / (L - z_lo), so
    phi_col = phi (L - z_lo) / (h - z_lo), interval phi's scaled, plus phi_col dh / (h - z_lo) in
    quadrature, dh = half the free surface's range over the window (a record holds its range, not an
    interval: a conservative term, tests/test_postproc_packing.py). The bulk density (eq. 26) and
    eq. 24's mu_eff (the fit holds P_sat = rho_b g R / (2 mu_eff): mu_eff is proportional to
    rho_b) follow. The whole-tube mean is kept as ``packing_fraction_whole_tube``."""
    run, fs = rec["run"], rec.get("free_surface") or {}
    if "packing_fraction_whole_tube" in run or _num(run.get("packing_fraction")) is None:
        return
    phi, ci = run["packing_fraction"], _num(run.get("packing_fraction_ci95"))
    run["packing_fraction_whole_tube"], run["packing_fraction_whole_tube_ci95"] = phi, ci
    L, h = _num(run.get("tube_length")), _num(fs.get("mean"))
    d, do = _num(run.get("particle_diameter")) or 0.0, _num(rec.get("orifice_diameter")) or 0.0
    z_lo = max(do, 2 * d)
    if fs.get("tube_full") is not False or not (L and h and h > z_lo):
        run["packing_fraction_column"] = "tube (bed fills it)"
        return
    f = (L - z_lo) / (h - z_lo)
    dh = 0.5 * ((_num(fs.get("max")) or h) - (_num(fs.get("min")) or h))
    run["packing_fraction"] = phi * f
    if ci is not None:
        run["packing_fraction_ci95"] = math.hypot(ci * f, phi * f * dh / (h - z_lo))
    run["packing_fraction_column"] = f"below the mean free surface {h * 1e3:.2f} mm (re-derived from the tube mean)"
    if _num(run.get("bulk_density")) is not None:
        run["bulk_density"] *= f
    j = run.get("janssen") or {}
    for key in ("mu_eff", "mu_eff_ci95", "mu_eff_ci95_fit", "free_surface_mu_eff", "free_surface_mu_eff_ci95",
                "free_surface_mu_eff_ci95_fit"):
        if _num(j.get(key)) is not None:
            j[key] *= f
    if _num(j.get("janssen_K")) is not None:
        j["janssen_K"] /= f


def ring_zone_packing(rec: Dict[str, object]) -> Optional[Dict[str, float]]:
    """Area-averaged packing fraction of the stored ring profile (the profile zone: developed
    flow, clear of the orifice), sum phi_j A_j / sum A_j (annulus areas); interval the weighted
    sum of the ring intervals (their correlation is not stored: the fully correlated bound)."""
    p = (rec.get("profiles") or {}).get("velocity") or {}
    if not p.get("phi") or not p.get("r_lower"):
        return None
    phi, ci = np.asarray(p["phi"], float), np.asarray(p.get("phi_ci95") or [np.nan] * len(p["phi"]), float)
    a = np.pi * (np.asarray(p["r_upper"], float) ** 2 - np.asarray(p["r_lower"], float) ** 2)
    if not np.all(np.isfinite(phi)):
        return None
    w = a / a.sum()
    return dict(value=float(phi @ w), ci95=float(ci @ w) if np.all(np.isfinite(ci)) else None)


def band_zone(rec: Dict[str, object]) -> Optional[Dict[str, object]]:
    """Where the ring profile was measured against where the wall normal stress saturates (the
    thesis measured its profiles "at a location where the wall-pressure saturates"): the ring
    zone's depth below the tube top ([L/3, 2L/3] of the scene's default when the record does not
    store it) and the first saturated depth of the wall analysis (``saturated_zone_depth``).
    ``saturated``: most of the zone (its mid-depth) lies at or below the first saturated
    depth; ``fraction_saturated`` says how much of it does. None when the record holds neither."""
    run = rec["run"]
    L, sat = _num(run.get("tube_length")), run.get("saturated_zone_depth")
    if not L or not sat or _num(sat[0]) is None:
        return None
    zone = run.get("ring_zone") or [PROFILE_ZONE_FRACTIONS[0] * L, PROFILE_ZONE_FRACTIONS[1] * L]
    depth = sorted((L - zone[1], L - zone[0]))
    frac = float(np.clip((depth[1] - sat[0]) / (depth[1] - depth[0]), 0.0, 1.0))
    return dict(zone_depth=depth, saturation_depth=float(sat[0]), fraction_saturated=frac, saturated=frac >= 0.5)


def profile_band(rec: Dict[str, object]) -> None:
    """The shear band read off the record's ring profile (postproc.velocity.shear_band: twice
    the gradient-weighted mean distance from the wall, no fit, no level), replacing the stored
    eq. 22 band (kept as ``shear_band_thickness_d_gaussian``). The interval: the ring intervals
    less their common multiplicative part (the records hold no batch profiles). Records
    without a ring profile keep their stored band."""
    from postproc.velocity import shear_band
    run = rec["run"]
    p = (rec.get("profiles") or {}).get("velocity") or {}
    R, d = _num(run.get("tube_diameter")), _num(run.get("particle_diameter"))
    if "shear_band_definition" in run or not (p.get("velocity") and p.get("r_lower") and R and d):
        return
    b = shear_band(p["velocity"], p["r_lower"], p["r_upper"], 0.5 * R, d, velocity_ci95=p.get("velocity_ci95"),
                   dof=RING_DOF)
    if not math.isfinite(b["shear_band_thickness_d"]):
        return
    run["shear_band_thickness_d_gaussian"] = run.get("shear_band_thickness_d")
    run["shear_band_thickness_d_gaussian_ci95"] = run.get("shear_band_thickness_d_ci95")
    run["shear_band_thickness_d"] = b["shear_band_thickness_d"]
    run["shear_band_thickness_d_ci95"] = b["shear_band_thickness_d_ci95"]
    run["shear_band_definition"] = b["definition"]
    zone = band_zone(rec)
    if zone is not None:
        run["band_zone"] = zone


def kernel_fit_note(recs: Sequence[Dict[str, object]], only: Optional[Sequence[float]] = None) -> str:
    """Eq. 22 of the centre radius fitted through the ring kernel to each stored ring profile
    (postproc.velocity.fit_gaussian_profile with ``kernel``, weighted by the ring intervals):
    its band (the distance from r_s to 90 % of v_c - v_slip) is stated only for the runs whose
    fit is not at a bound; the runs at the bound are counted."""
    from postproc.velocity import fit_gaussian_profile, profile_characteristics, ring_kernel
    free, bound = [], 0
    for r in recs:
        if not record_ok(r) or (only is not None and r["orifice_diameter"] not in only):
            continue
        p, run = (r.get("profiles") or {}).get("velocity") or {}, r["run"]
        R, d = 0.5 * (_num(run.get("tube_diameter")) or 0.0), _num(run.get("particle_diameter"))
        if not (p.get("velocity") and p.get("r_lower") and R and d):
            continue
        try:
            k = ring_kernel(p["r_lower"], p["r_upper"], 0.5 * d, R - 0.5 * d)
            fit = fit_gaussian_profile(p.get("r") or p["r_lower"], p["velocity"], p.get("velocity_ci95"), tube_radius=R,
                                       kernel=k)
        except ValueError:
            bound += 1
            continue
        if fit["at_bound"]:
            bound += 1
            continue
        ch = profile_characteristics(fit, R, d)
        free.append(f"{r['orifice_diameter'] * 1e3:g} mm: {ch['shear_band_thickness_d']:.2f} d (Y = {fit['Y'] / R:.2f} R)")
    if not free and not bound:
        return ""
    return ("eq. 22 through the ring kernel: " + ("; ".join(free) if free else "no fit off its bounds") +
            (f"; {bound} run(s) with the fit at a bound (Y = 20 R: a parabola), not stated" if bound else ""))


def run_means(recs: Sequence[Dict[str, object]], path: Sequence[str], only: Optional[Sequence[float]] = None) -> Dict[str, object]:
    """Mean over a group's ok runs of one per-run quantity, 95 % interval from their scatter
    (t_{0.975, n-1} s / sqrt(n)); with one run, that run's own interval."""
    vals, cis, files = [], [], []
    for r in recs:
        if not record_ok(r) or (only is not None and r["orifice_diameter"] not in only):
            continue
        x = _at(r["run"], path)
        if x is None:
            continue
        vals.append(x)
        cis.append(_at(r["run"], path, "_ci95"))
        files.append(r["_file"])
    if not vals:
        return dict(available=False, reason="no run with this quantity")
    n = len(vals)
    if n == 1:
        return dict(available=cis[0] is not None, value=vals[0], ci95=cis[0], n=1, files=files,
                    reason=None if cis[0] is not None else "one run, no interval")
    m = mean_ci95(vals)
    return dict(available=True, value=m["mean"], ci95=m["ci95"], n=n, files=files, min=float(min(vals)), max=float(max(vals)))


def _points(recs: Sequence[Dict[str, object]], y_path: Sequence[str], x_path: Sequence[str],
            only: Optional[Sequence[float]] = None):
    """(x, y, y's ci95 or NaN, file) of a group's ok runs (those at ``only`` orifices) that have both."""
    xs, ys, cis, files = [], [], [], []
    for r in recs:
        if not record_ok(r) or (only is not None and r["orifice_diameter"] not in only):
            continue
        x, y, ci = _at(r["run"], x_path), _at(r["run"], y_path), _at(r["run"], y_path, "_ci95")
        if x is None or y is None:
            continue
        xs.append(x)
        ys.append(y)
        cis.append(ci if ci is not None else float("nan"))
        files.append(r["_file"])
    return xs, ys, cis, files


def trend(recs: Sequence[Dict[str, object]], y_path: Sequence[str], x_path: Sequence[str] = ("mass_flow_rate",),
          only: Optional[Sequence[float]] = None) -> Dict[str, object]:
    """Weighted slope of a per-run quantity against another (postproc.trends.weighted_slope)."""
    from postproc.trends import weighted_slope
    xs, ys, cis, files = _points(recs, y_path, x_path, only)
    if len(xs) < 3:
        return dict(available=False, reason=f"{len(xs)} run(s) with the quantity; a slope needs 3")
    s = weighted_slope(xs, ys, cis if all(math.isfinite(c) for c in cis) else None)
    return dict(available=True, slope=s["slope"], slope_ci95=s["slope_ci95"], n=len(xs), files=files)


def at_common_flow_rate(recs_a: Sequence[Dict[str, object]], recs_b: Sequence[Dict[str, object]], y_path: Sequence[str],
                        only_a: Optional[Sequence[float]] = None, only_b: Optional[Sequence[float]] = None) -> Dict[str, object]:
    """Two groups' per-run quantity compared at one flow rate, as the thesis compared particle
    sizes ("the orifice size in each case was adjusted in such a manner they all had equal mass
    flow rates", Fig. 5.20): each group's weighted line y = a + b (W - W0) (postproc.trends.
    weighted_slope, its interval widened by max(1, chi2_red)) gives y(W0) with the interval of its
    intercept. W0 is the geometric middle of the overlap of the two groups' flow-rate ranges; with
    no overlap, of the gap between them (``overlap`` False: an extrapolation)."""
    from postproc.trends import weighted_slope
    pts = []
    for recs, only in ((recs_a, only_a), (recs_b, only_b)):
        xs, ys, cis, files = _points(recs, y_path, ("mass_flow_rate",), only)
        if len(xs) < 3:
            return dict(available=False, reason=f"{len(xs)} run(s) with the quantity in a group; a line needs 3")
        pts.append((np.array(xs), np.array(ys), np.array(cis), files))
    lo = max(p[0].min() for p in pts)
    hi = min(p[0].max() for p in pts)
    overlap = lo <= hi
    w0 = math.sqrt(lo * hi)
    out = dict(available=True, flow_rate=w0, overlap=bool(overlap), files=pts[0][3] + pts[1][3])
    for key, (xs, ys, cis, _f) in zip(("a", "b"), pts):
        fit = weighted_slope(xs - w0, ys, cis if np.all(np.isfinite(cis)) else None)
        out[key] = dict(value=fit["intercept"], ci95=fit["intercept_ci95"], n=int(xs.size),
                        w_min=float(xs.min()), w_max=float(xs.max()))
    return out


# ------------------------------------------------------------------------------ combining intervals
def difference_ci95(a: float, ha: float, b: float, hb: float):
    """a - b of two independent estimates, 95 % half-widths combined in quadrature (coverage:
    tests/test_thesis.py, conservative for t half-widths)."""
    return a - b, math.hypot(ha, hb)


def ratio_ci95(a: float, ha: float, b: float, hb: float):
    """a / b of two independent estimates, delta-method half-width |a/b| sqrt((ha/a)² + (hb/b)²)
    (coverage: tests/test_thesis.py)."""
    ratio = a / b
    return ratio, abs(ratio) * math.hypot(ha / a, hb / b)


def add_note(row: Dict[str, object], text: str) -> None:
    """Append ``text`` to a map row's note ("; "-separated)."""
    row["note"] = (row["note"] + "; " if row.get("note") else "") + text


def _log_se(value: float, ci95: Optional[float], dof) -> Optional[float]:
    """Standard error of log(value) from a 95 % half-width with ``dof`` degrees of freedom."""
    if ci95 is None or not math.isfinite(ci95) or value <= 0:
        return None
    q = t975(int(dof)) if dof else 1.96
    return ci95 / q / value


def _flow_per_phi(run: Dict[str, object], phi: float):
    """(W / phi, its 95 % half-width, dof) of one run: the flow rate per bulk density (eq. 1)."""
    ci = _num(run.get("mass_flow_rate_ci95"))
    return run["mass_flow_rate"] / phi, (ci / phi if ci is not None else None), run.get("mass_flow_rate_dof")


def fill_scatter(recs: Dict[str, List[Dict[str, object]]]) -> Dict[str, object]:
    """The fill-to-fill scatter of one run's flow rate at this scale: the pooled seed variance of
    log W over the stiffness groups (same case, one fill per seed, per Young's modulus;
    :func:`tubeflow.core.stats.one_way_pool`). It holds each run's own error too. Returns the relative
    sd ``sd_rel``, its ``dof`` (0: no replicated configuration)."""
    pool = one_way_pool({E: [math.log(r["run"]["mass_flow_rate"]) for n, rs in recs.items() if n in STIFFNESS_GROUPS
                             for r in rs if record_ok(r) and r["young_modulus"] == E] for E in (2e6, 2e7)})
    if pool["dof"] < 1:
        return dict(available=False, sd_rel=None, dof=0)
    return dict(available=True, sd_rel=math.sqrt(pool["s2"]), dof=pool["dof"], counts=pool["counts"])


def paired_c_ratio(recs_a: Sequence[Dict[str, object]], recs_b: Sequence[Dict[str, object]],
                   orifices: Optional[Sequence[float]] = None, dense_packing_fraction: Optional[float] = None,
                   dilute_drop: float = 0.05, fill_sd_rel: Optional[float] = None,
                   fill_dof: int = 0, by_packing: bool = True, min_orifices: int = 2) -> Dict[str, object]:
    """C(a) / C(b) of eq. 1 with k held, paired at each orifice both groups ran.

    With k the same for both groups, eq. 1 at one orifice gives C_a / C_b =
    (W_a / phi_a) / (W_b / phi_b) exactly (rho_b = phi rho_p, same rho_p and (D_o - k d)): the
    orifice-to-orifice departures from eq. 1 cancel, so the ratio does not inherit the scatter of
    C between orifices. Per orifice i (:func:`tubeflow.core.stats.log_ratio_term`): y_i = log r_i with
    s_i² the sum of the four runs' relative variances (each half-width over its t quantile) and
    nu_i the Welch-Satterthwaite dof of the flow-rate terms. Combined by
    :func:`tubeflow.core.stats.paired_log_ratio` (random-effects, modified Knapp-Hartung): y = sum w_i y_i / sum w_i, w_i = 1 / s_i², half-width
    t_{0.975, n-1} sqrt(max(1, Q / (n - 1)) / sum w_i), Q = sum w_i (y_i - y)²; it holds when
    the friction effect itself differs between orifices (coverage: tests/test_thesis.py, planted
    equal and orifice-dependent ratios). Returns exp(y) and the delta-method half-width
    exp(y) x (half-width of y); ``per_orifice`` lists each orifice's ratio.

    Each group is one fill, and the steady flow remembers its fill (:func:`fill_scatter`): a
    fill's offset would shift all of a group's orifices alike, which the spread between orifices
    cannot see. With ``fill_sd_rel`` (relative sd of one run between fills, ``fill_dof`` dof) the
    half-width of y is sqrt(h_KH² + (t_{0.975, fill_dof} sqrt(2) fill_sd_rel)²): conservative
    (the fill sd holds each run's own error, counted in h_KH already). An orifice is left out
    when either run is dilute (packing fraction more than ``dilute_drop`` below
    ``dense_packing_fraction``), as :func:`c_at_k` leaves it out of C.

    ``by_packing=False`` pairs the flow rates themselves (W_a / W_b: e.g. the tube-length
    check); with ``min_orifices=1`` a single orifice gives its own ratio, half-width
    t_{0.975, nu_i} s_i (no between-orifice term), with the fill term as above.
    """
    def dense(r):
        return dense_packing_fraction is None or \
            (_num(r["run"].get("packing_fraction")) or 0.0) >= dense_packing_fraction - dilute_drop
    by_a = {r["orifice_diameter"]: r for r in recs_a if record_ok(r) and dense(r)}
    by_b = {r["orifice_diameter"]: r for r in recs_b if record_ok(r) and dense(r)}
    common = sorted(o for o in by_a if o in by_b and (orifices is None or o in orifices))
    ys, ses, per, files, ws_dofs = [], [], [], [], []
    for o in common:
        ra, rb = by_a[o]["run"], by_b[o]["run"]
        phis = [(_num(run.get("packing_fraction")) if by_packing else 1.0) for run in (ra, rb)]
        if not all(phis):
            continue
        extra = [_log_se(phi, _num(run.get("packing_fraction_ci95")), None) for run, phi in zip((ra, rb), phis)] \
            if by_packing else []
        term = log_ratio_term(*[_flow_per_phi(run, phi) for run, phi in zip((ra, rb), phis)],
                              extra_log_ses=[e for e in extra if e is not None], missing_dof=CI_DOF)
        if term is None:
            continue
        y = term["y"]
        ys.append(y)
        ses.append(term["se"])
        ws_dofs.append(term["dof"])
        per.append(dict(orifice_diameter=o, ratio=math.exp(y), ratio_ci95=math.exp(y) * t975(term["dof"]) * ses[-1],
                        log_se=term["se"], dof=term["dof"]))
        files += [by_a[o]["_file"], by_b[o]["_file"]]
    n = len(ys)
    if n < max(1, min_orifices):
        return dict(available=False, reason=f"{n} orifice(s) run by both groups; the paired ratio needs {min_orifices}")
    pooled = paired_log_ratio(ys, ses, ws_dofs, fill_sd_rel, fill_dof)
    return dict(available=True, **pooled, per_orifice=per, files=files)


# ------------------------------------------------------------------------------ verdicts
#: the half-width above which a value comparison cannot decide (as a fraction of the thesis value)
RESOLUTION_FRACTION = 0.25
#: the stiffness check is 'converged' only when its interval is this tight (relative difference)
STIFFNESS_RESOLUTION = {"mass_flow_rate": 0.05, "packing_fraction": 0.01}


def value_verdict(value, ci95, thesis, tolerance, resolution: Optional[float] = None,
                  null: Optional[float] = None) -> Dict[str, object]:
    """Package value +- ci95 against thesis +- tolerance (module docstring). An interval that
    holds the thesis value but is wider than ``resolution`` (default RESOLUTION_FRACTION x
    |thesis|) is ``not resolved``: it would hold very different values too. For an effect
    (``null``: its value without the effect, e.g. a ratio of 1), an interval that holds both the
    thesis value and the null is ``not resolved`` too: it cannot tell the thesis' effect from none."""
    diff = value - thesis
    overlap = abs(diff) <= ci95 + tolerance
    res = resolution if resolution is not None else RESOLUTION_FRACTION * abs(thesis)
    verdict = ("not reproduced" if not overlap else "reproduced" if ci95 <= res else "not resolved")
    if verdict == "reproduced" and null is not None and abs(value - null) <= ci95:
        verdict = "not resolved"
    return dict(verdict=verdict, difference=diff, difference_ci95=ci95, resolution=res)


def range_verdict(value, ci95, lo, hi, resolution: Optional[float] = None) -> Dict[str, object]:
    """Package value +- ci95 against a quoted range [lo, hi] (resolution default: the range's width)."""
    overlap = value + ci95 >= lo and value - ci95 <= hi
    diff = 0.0 if overlap else (value - hi if value > hi else value - lo)
    res = resolution if resolution is not None else (hi - lo)
    verdict = "not reproduced" if not overlap else "reproduced" if ci95 <= res else "not resolved"
    return dict(verdict=verdict, difference=diff, difference_ci95=ci95, resolution=res)


def sign_verdict(slope, ci95, thesis_sign: int) -> Dict[str, object]:
    if abs(slope) <= ci95:
        return dict(verdict="not resolved")
    return dict(verdict="reproduced" if np.sign(slope) == thesis_sign else "not reproduced")


def beverloo_fit_note(b: Dict[str, object]) -> str:
    """The free fit's caveats: C-k correlation, points, misfit of eq. 1, dense departures kept."""
    note = f"C-k correlation {b['C_k_correlation']:+.2f}; {b['n_points']} choked orifices"
    chi2 = _num(b.get("chi2_reduced"))
    if chi2 is not None and chi2 > 3.0:
        note += f"; chi2_red {chi2:.3g}: eq. 1 does not describe these points within their intervals"
    note += "; " + scatter_note(b.get("extra_scatter_rel"))
    deps = b.get("departures") or []
    if deps:
        note += "; flow rate off the smaller orifices' curve with the tube dense (kept, not un-choked): " + ", ".join(
            f"{dp['orifice_diameter'] * 1e3:g} mm ({dp['z']:+.1f} sigma, phi {dp['packing_fraction']:.3f})" for dp in deps)
    return note


def eq1_shape_test(recs: Sequence[Dict[str, object]], orifices: Sequence[float], bulk_density: float,
                   fill_sd_rel: Optional[float] = None) -> Dict[str, object]:
    """Does eq. 1 describe a group's choked runs? The free fit of C and k with each run's sigma
    widened by the fill-to-fill scatter, sigma_i² = (ci95_i / t_{0.975, dof_i})² + (s_fill W_i)²
    (:func:`fill_scatter`; conservative: s_fill holds each run's own error too), and the
    chi-square of the residuals on n - 2 dof: ``p`` = P(chi2 >= observed | eq. 1 holds).
    p < 0.05 rejects eq. 1 for these points (5 % of true eq. 1 data are rejected: coverage in
    tests/test_thesis.py)."""
    from scipy.stats import chi2 as chi2_dist
    from postproc.beverloo import fit_beverloo, flow_rate_sigma
    ok = [r for r in recs if record_ok(r) and r["orifice_diameter"] in set(orifices)]
    if len(ok) < 4:
        return dict(available=False, reason=f"{len(ok)} choked run(s); the test needs 4 (2 dof)")
    W = np.array([r["run"]["mass_flow_rate"] for r in ok])
    sig = flow_rate_sigma([r["run"].get("mass_flow_rate_ci95") or float("nan") for r in ok],
                          [r["run"].get("mass_flow_rate_dof") for r in ok])
    tot = np.sqrt(sig ** 2 + ((fill_sd_rel or 0.0) * W) ** 2)
    big = 1e9  # the widened sigma is used as it is (no further t conversion)
    f = fit_beverloo([r["orifice_diameter"] for r in ok], W, tot * t975(big), [r["run"]["particle_diameter"] for r in ok],
                     bulk_density, mass_flow_rate_dof=np.full(len(ok), big))
    chi2 = f["chi2_reduced"] * f["dof"]
    return dict(available=True, chi2_reduced=f["chi2_reduced"], dof=f["dof"], p=float(chi2_dist.sf(chi2, f["dof"])),
                C=f["C"], k=f["k"], fill_sd_rel=fill_sd_rel, n_points=len(ok), files=[r["_file"] for r in ok])


def unchoking_packing_note(b: Dict[str, object], recs: Sequence[Dict[str, object]], dilute_drop: float = 0.05) -> str:
    """The tube packing fractions that decide the bracket (the dilute criterion of postproc.beverloo)."""
    dense = _num(b.get("dense_packing_fraction"))
    if dense is None:
        return ""
    by = {r["orifice_diameter"]: r["run"] for r in recs if record_ok(r)}
    parts = []
    for Do in b["unchoking_bracket"]:
        run = by.get(Do)
        phi = _num(run.get("packing_fraction")) if run else None
        if phi is not None:
            ci = _num(run.get("packing_fraction_ci95"))
            parts.append(f"phi {phi:.3f}" + (f" +- {ci:.3f}" if ci is not None else "") + f" at {Do * 1e3:g} mm")
    return (f"un-choked = tube packing more than {dilute_drop} below the dense {dense:.3f} of the smallest orifices "
            f"(threshold {dense - dilute_drop:.3f}): " + ", ".join(parts)) if parts else ""


def bracket_verdict(bracket: Sequence[Optional[float]], thesis: float, tolerance: float) -> Dict[str, object]:
    """Un-choking lies between the largest choked and the smallest un-choked orifice."""
    lo, hi = bracket
    if hi is None:
        return dict(verdict="not reproduced" if lo is not None and lo > thesis + tolerance else "not resolved",
                    note="no orifice's tube went dilute")
    lo = lo if lo is not None else 0.0
    ok = lo - tolerance <= thesis <= hi + tolerance
    return dict(verdict="reproduced" if ok else "not reproduced",
                difference=0.0 if ok else (thesis - hi if thesis > hi else thesis - lo))


# ------------------------------------------------------------------------------ the rows
def _missing_note(groups: Sequence[str], plans: Dict[str, float]) -> str:
    groups = list(dict.fromkeys(groups))
    est = sum(plans.get(g, 0.0) for g in groups)
    return f"needs group(s) {', '.join(groups)} (~{est:.1f} CPU-h estimated)"


def build_rows(recs: Dict[str, List[Dict[str, object]]], plans: Dict[str, float]) -> Dict[str, object]:
    """Every group's analysis and one row per thesis result."""
    groups: Dict[str, Dict[str, object]] = {}
    for name, rs in recs.items():
        groups[name] = dict(beverloo=group_beverloo(rs), n_records=len(rs), n_ok=sum(1 for r in rs if record_ok(r)),
                            cpu_seconds=sum((r.get("cost") or {}).get("cpu_seconds") or 0.0 for r in rs),
                            thesis_stiffness_cpu_seconds=sum((r.get("cost") or {}).get("thesis_stiffness_cpu_seconds") or 0.0
                                                             for r in rs))
    rows: List[Dict[str, object]] = []

    def row(rid, figure, quantity, thesis_text, unit="", **kw):
        r = dict(id=rid, figure=figure, command=f"./run_all.sh thesis {figure}", quantity=quantity,
                 thesis=thesis_text, unit=unit)
        r.update(kw)
        rows.append(r)
        return r

    fills = fill_scatter(recs)
    for section in ROW_SECTIONS:
        section(row, recs, groups, plans, fills)
    mark_partial_groups(rows, recs)
    return dict(groups=groups, rows=rows)


def _rows_beverloo(row, recs, groups, plans, fills) -> None:
    """The map's rows: Beverloo C and k per system."""
    for fig, names in (("beverloo_tube_diameter", FIGURES["beverloo_tube_diameter"]),
                       ("beverloo_particle_size", ["D7747_d475", "D7747_d300"])):
        for g in names:
            lab = GROUPS[g].label
            b = groups.get(g, {}).get("beverloo", {})
            for key, thesis, tol in (("C", 0.75, 0.005), ("k", 1.5, 0.05)):
                if b.get("available"):
                    row(f"beverloo_{key}_{g}", fig, f"Beverloo {key} (free fit), {lab}", f"{thesis}",
                        value=b[key], ci95=b[f"{key}_ci95"], files=b["files"],
                        **value_verdict(b[key], b[f"{key}_ci95"], thesis, tol),
                        note=beverloo_fit_note(b))
                else:
                    row(f"beverloo_{key}_{g}", fig, f"Beverloo {key} (free fit), {lab}", f"{thesis}", verdict="not run",
                        note=b.get("reason") or _missing_note([g], plans))
            if b.get("available"):
                row(f"beverloo_Ck15_{g}", fig, f"Beverloo C at k = 1.5, {lab}", "0.75", value=b["C_k_fixed"],
                    ci95=b["C_k_fixed_ci95"], files=b["files"], note=scatter_note(b.get("extra_scatter_rel_k_fixed")),
                    **value_verdict(b["C_k_fixed"], b["C_k_fixed_ci95"], 0.75, 0.005))
            else:
                row(f"beverloo_Ck15_{g}", fig, f"Beverloo C at k = 1.5, {lab}", "0.75", verdict="not run",
                    note=b.get("reason") or _missing_note([g], plans))


def _rows_one_curve(row, recs, groups, plans, fills) -> None:
    """The map's rows: One curve for all tube diameters / sizes: C(k=1.5) differences."""
    for rid, fig, a, b_, what in (
            ("one_curve_beverloo_tube_diameter", "beverloo_tube_diameter", "D5000_d600", "D10922_d600",
             "tube diameters 5 vs 10.922 mm"),
            ("one_curve_beverloo_particle_size", "beverloo_particle_size", "D7747_d300", "D7747_d600",
             "particle sizes 300 vs 600 um"),
            ("one_curve_beverloo_particle_size_475", "beverloo_particle_size", "D7747_d475", "D7747_d600",
             "particle sizes 475 vs 600 um")):
        ba, bb = groups.get(a, {}).get("beverloo", {}), groups.get(b_, {}).get("beverloo", {})
        if ba.get("available") and bb.get("available"):
            d, h = difference_ci95(ba["C_k_fixed"], ba["C_k_fixed_ci95"], bb["C_k_fixed"], bb["C_k_fixed_ci95"])
            row(rid, fig, f"one Beverloo curve: C(k = 1.5) difference, {what}", "0 (one curve)", value=d, ci95=h,
                files=ba["files"] + bb["files"], **value_verdict(d, h, 0.0, 0.0, resolution=0.1))
        else:
            row(rid, fig, f"one Beverloo curve: C(k = 1.5) difference, {what}", "0 (one curve)", verdict="not run",
                note=_missing_note([g for g in (a, b_) if not groups.get(g, {}).get("beverloo", {}).get("available")], plans))


def _rows_eq1(row, recs, groups, plans, fills) -> None:
    """The map's rows: Eq. 1 describes the choked points ("perfectly agreed", section 5.4)."""
    # (the thesis says it of the tube diameters; of the particle sizes, that C and k "remain the
    # same", which presumes eq. 1 holds for each)
    for fig, g in [("beverloo_tube_diameter", g) for g in FIGURES["beverloo_tube_diameter"]] + \
            [("beverloo_particle_size", g) for g in ("D7747_d475", "D7747_d300")]:
        b = groups.get(g, {}).get("beverloo", {})
        q = f"eq. 1 describes the choked runs, {GROUPS[g].label}: reduced chi-square of the free fit (p)"
        if not b.get("available"):
            row(f"eq1_fit_{g}", fig, q, "perfect agreement up to un-choking", verdict="not run",
                note=b.get("reason") or _missing_note([g], plans))
            continue
        t = eq1_shape_test(recs.get(g, []), b["included_orifices"], b["bulk_density"], fills.get("sd_rel"))
        if not t["available"]:
            row(f"eq1_fit_{g}", fig, q, "perfect agreement up to un-choking",
                verdict="not resolved", note=t["reason"], files=b["files"])
            continue
        row(f"eq1_fit_{g}", fig, q, "perfect agreement up to un-choking", value=t["chi2_reduced"],
            files=t["files"], verdict="reproduced" if t["p"] >= 0.05 else "not reproduced",
            note=f"p = {t['p']:.2g} on {t['dof']} dof; each run's sigma widened by the fill scatter "
                 f"{(t['fill_sd_rel'] or 0) * 100:.1f} %; p < 0.05 rejects eq. 1 for these points")


def _rows_unchoking(row, recs, groups, plans, fills) -> None:
    """The map's rows: Un-choking."""
    # the thesis' 7 mm is the 7.747 mm tube's, not split by particle size ("the particle size has
    # minimal influence on the dense flow regimes"): the smaller particles are held to it too
    for fig, g, thesis in (("beverloo_tube_diameter", "D7747_d600", 0.007),
                           ("beverloo_tube_diameter", "D10922_d600", 0.010),
                           ("beverloo_tube_diameter", "D5000_d600", None),
                           ("beverloo_particle_size", "D7747_d475", 0.007),
                           ("beverloo_particle_size", "D7747_d300", 0.007)):
        b = groups.get(g, {}).get("beverloo", {})
        q = f"un-choking orifice, {GROUPS[g].label} (between the largest choked and the smallest un-choked orifice)"
        ttext = f"{thesis * 1e3:g} mm" if thesis else "(not reported)"
        if fig == "beverloo_particle_size":
            ttext += " (the 7.747 mm tube's, any particle size)"
        if not b.get("available"):
            row(f"unchoking_{g}", fig, q, ttext, unit="m", verdict="not run",
                note=b.get("reason") or _missing_note([g], plans))
            continue
        br = b["unchoking_bracket"]
        r = row(f"unchoking_{g}", fig, q, ttext, unit="m", bracket=br, files=b["files"],
                value=br[1], ci95=None)
        pnote = unchoking_packing_note(b, recs.get(g, []))
        # the threshold is a convention: where does the bracket move with it?
        moved = []
        for drop in (0.03, 0.07):
            alt = group_beverloo(recs.get(g, []), dilute_drop=drop)
            if alt.get("available"):
                lo, hi = alt["unchoking_bracket"]
                moved.append(f"{drop}: " + (f"{lo * 1e3:g}-{hi * 1e3:g} mm" if hi is not None else
                                             f"none up to {lo * 1e3:g} mm" if lo is not None else "-"))
        if pnote and moved:
            pnote += "; bracket with the threshold at " + ", ".join(moved)
        if pnote:
            add_note(r, pnote)
        fails = "; ".join(f"{f['orifice_diameter'] * 1e3:g} mm {f['status']}" for f in b.get("failed", []))
        if thesis:
            bv = bracket_verdict(br, thesis, 0.0005)
            extra = bv.pop("note", None)
            r.update(bv)
            if extra:
                r["note"] = extra + ("; " + r["note"] if r.get("note") else "")
        else:
            r.update(verdict="not comparable", note="the thesis gives no un-choking orifice for this tube" +
                     ("; " + r["note"] if r.get("note") else ""))
        # the excluded (un-choked) runs: did the bed stay above the tube top? If it sank into the
        # tube (the constant inventory partly airborne), their low tube packing is not a dilute tube
        sunk = [f"{rr['orifice_diameter'] * 1e3:g} mm (surface down to {fs['min'] * 1e3:.1f} mm, tube top "
                f"{rr['run']['tube_length'] * 1e3:g} mm)"
                for rr in recs.get(g, []) if record_ok(rr) and rr["orifice_diameter"] in (b.get("excluded_orifices") or [])
                for fs in [rr.get("free_surface") or {}] if fs.get("tube_full") is False and rr["run"].get("tube_length")]
        if sunk:
            add_note(r, "bed sank into the tube in " + ", ".join(sunk) + ": its packing fraction is the column's below the "
                     "free surface (the whole-tube mean, with the empty top, is lower)")
        if fails:
            add_note(r, f"runs without a result: {fails}")
            if br[1] is None:
                r["verdict"] = "not resolved" if thesis else r["verdict"]


def _rows_friction(row, recs, groups, plans, fills) -> None:
    """The map's rows: C vs friction (each tube of FRICTION_SWEEPS: its base group and the sweep's orifices)."""
    for tube, (base_name, sweep_orifices) in FRICTION_SWEEPS.items():
        _friction_rows(row, groups, recs, plans, fills, tube, base_name, sweep_orifices)


def _rows_profiles(row, recs, groups, plans, fills) -> None:
    """The map's rows: Packing, profiles."""
    # the 600 um tube is the profiles figure's; Figs. 5.11-5.12 say the same of 475 and 300 um
    # ("the shear band thickness for all the flowrates is always between 1-2 particle
    # diameters", "increasing shear band thickness ... very much similar"): their rows come with
    # the particle-size figure's runs
    for g, fig, sfx in (("D7747_d600", "profiles", ""), ("D7747_d475", "beverloo_particle_size", "_D7747_d475"),
                        ("D7747_d300", "beverloo_particle_size", "_D7747_d300")):
        lab = GROUPS[g].label
        choked = _choked(groups, g)
        m = run_means(recs.get(g, []), ("packing_fraction",), only=choked)
        r = _mean_row(row, f"phi_mean{sfx}", fig, f"mean tube packing fraction of the choked runs, {lab}",
                      "0.60", m, lambda v, h: value_verdict(v, h, 0.60, 0.005), [g], plans)
        _packing_note(r, recs.get(g, []), choked)
        m = run_means(recs.get(g, []), ("shear_band_thickness_d",), only=choked)
        r = _mean_row(row, f"band_width{sfx}", fig, f"shear band thickness (d), mean of the choked runs, {lab}",
                      "1-2 d", m, lambda v, h: range_verdict(v, h, 1.0, 2.0), [g], plans)
        _band_note(r, recs.get(g, []), choked, fit_note=True)
        t = trend(recs.get(g, []), ("shear_band_thickness_d",), only=choked)
        r = _trend_row(row, f"band_vs_W{sfx}", fig, f"slope of the shear band thickness with the flow rate, {lab}",
                       "widens (> 0)", t, +1, [g], plans, unit="d s/kg")
        _band_note(r, recs.get(g, []), choked)
    _developed_rows(row, recs, plans)
    g = "D7747_d600"
    choked = _choked(groups, g)
    # "plug core + shear band ...; slip at the wall": the velocity extrapolated to the wall
    # (postproc.velocity: slip_velocity) over the centre velocity, per choked run
    centre, slip, _ci, slip_files = _points(recs.get(g, []), ("velocity", "slip_velocity"), ("velocity", "centre_velocity"), choked)
    slips = [(sv / cv, f) for cv, sv, f in zip(centre, slip, slip_files) if cv > 0]
    q = "wall slip: velocity at the wall over the centre velocity, mean of the choked runs, D = 7.747 mm"
    if len(slips) >= 2:
        v = np.array([a for a, _ in slips])
        m = mean_ci95(v)   # over the orifices of one fill: a plain t interval (coverage: tests/test_thesis.py)
        mean, half = m["mean"], m["ci95"]
        row("wall_slip", "profiles", q, "slip at the wall (> 0)", value=mean, ci95=half, files=[f for _, f in slips],
            **sign_verdict(mean, half, +1), note=f"{v.size} runs, {v.min():.2f}-{v.max():.2f}; interval from their scatter")
    else:
        row("wall_slip", "profiles", q, "slip at the wall (> 0)", verdict="not run", note=_missing_note([g], plans))
    # "mu_eff vs inertial number: constant at low I (quasi-static), rising with I (dense)": eq. 23
    # in the saturated zone against I = gamma_w d / sqrt(P / rho_p) of the same run
    t = trend(recs.get(g, []), ("mu_eff",), x_path=("inertial_number",), only=choked)
    r = _trend_row(row, "mu_eff_vs_I", "profiles", "slope of mu_eff (eq. 23, wall zone) with the inertial number, "
                   "D = 7.747 mm", "rises with I (> 0)", t, +1, [g], plans)
    if t.get("available"):
        i_val, _y, i_ci, _f = _points(recs.get(g, []), ("inertial_number",), ("inertial_number",), choked)
        ci_rel = [(c if math.isfinite(c) else 0.0) / i for i, c in zip(i_val, i_ci) if i]
        if ci_rel:
            r["note"] += (f"; I's own interval ({min(ci_rel):.0%}-{max(ci_rel):.0%} of I, widest at the smallest "
                          f"orifices) is not in the fit: the slope's interval covers mu_eff's noise only; independent errors in I "
                          f"attenuate the slope towards zero, so they cannot make a rise")
    bands = {x: run_means(recs.get(x, []), ("shear_band_thickness_d",),
                          only=_choked(groups, x)) for x in ("D5000_d600", "D10922_d600")}
    if all(b.get("available") and b.get("ci95") is not None for b in bands.values()):
        a, b = bands["D5000_d600"], bands["D10922_d600"]
        d, h = difference_ci95(a["value"], a["ci95"], b["value"], b["ci95"])
        r = row("band_vs_D", "profiles", "shear band thickness difference (d), D = 5 vs 10.922 mm", "0 (independent of D)",
                value=d, ci95=h, files=a["files"] + b["files"], **value_verdict(d, h, 0.0, 0.0, resolution=0.5),
                note=f"{a['value']:.2f} +- {a['ci95']:.2f} d (5 mm) - {b['value']:.2f} +- {b['ci95']:.2f} d (10.922 mm)")
        for x in ("D5000_d600", "D10922_d600"):
            _band_note(r, recs.get(x, []), _choked(groups, x), label=f"{GROUPS[x].label}: ")
    else:
        row("band_vs_D", "profiles", "shear band thickness difference (d), D = 5 vs 10.922 mm", "0 (independent of D)",
            verdict="not run", note=_missing_note(["D5000_d600", "D10922_d600"], plans))
    m = run_means(recs.get(g, []), ("gaussian", "r2"), only=choked)
    if m.get("value") is not None:
        row("gaussian_r2", "profiles", "Gaussian fit (eq. 22) R², lowest of the choked runs, D = 7.747 mm", "0.999",
            value=m.get("min", m["value"]), ci95=None, files=m["files"], verdict="not comparable",
            note="the thesis fitted ensemble-averaged boundary samples; R² depends on the number of rings and the "
                 "noise of each, so it is reported, not judged")
    else:
        row("gaussian_r2", "profiles", "Gaussian fit (eq. 22) R², D = 7.747 mm", "0.999", verdict="not run",
            note=_missing_note([g], plans))


def _rows_contacts(row, recs, groups, plans, fills) -> None:
    """The map's rows: Contacts."""
    g = "D7747_d600"
    choked = _choked(groups, g)
    t = trend(recs.get(g, []), ("contacts", "contacts_per_area"), only=choked)
    _trend_row(row, "contacts_vs_W", "contacts", "slope of the wall contacts per area with the flow rate, D = 7.747 mm",
               "fewer at higher flow (< 0)", t, -1, [g], plans, unit="m^-2 s/kg")
    # Fig. 5.21: "an increase in the individual particle-wall contact area with flow rates ... the
    # overall particle-wall contact area still decreases with increasing flow rates"
    t = trend(recs.get(g, []), ("contacts", "area_per_contact"), only=choked)
    _trend_row(row, "area_per_contact_vs_W", "contacts", "slope of the area per wall contact with the flow rate, "
               "D = 7.747 mm (measured at E = 2 MPa)", "larger at higher flow (> 0)", t, +1, [g], plans, unit="m^2 s/kg")
    t = trend(recs.get(g, []), ("contacts", "contact_area_fraction"), only=choked)
    _trend_row(row, "contact_area_vs_W", "contacts", "slope of the total contact area per wall area with the flow "
               "rate, D = 7.747 mm", "less at higher flow (< 0)", t, -1, [g], plans, unit="s/kg")
    # the thesis compared particle sizes at equal flow rates (Fig. 5.20): each group's line in W,
    # evaluated at one W inside both groups' ranges
    # Fig. 5.20 has three sizes; each smaller one is compared with 600 um. The area per contact
    # "increased almost linearly from 1.10E-08 m2 to 2.01E-08 m2 for particle diameters varying
    # from 300microns to 600microns": read at 475 um on that line
    area_thesis = {"D7747_d300": 1.10e-8, "D7747_d600": 2.01e-8}
    area_thesis["D7747_d475"] = 1.10e-8 + (2.01e-8 - 1.10e-8) * (_um("D7747_d475") - 300.0) / (600.0 - 300.0)
    sizes = [(small, _um(small), "" if small == "D7747_d300" else f"_{_um(small)}") for small in ("D7747_d300", "D7747_d475")]
    for small, um, sfx in sizes:
        _size_row(row, f"contacts_vs_d{sfx}", f"wall contacts per area, d = 600 minus {um} um (m^-2)",
                  "fewer for larger particles (< 0)", recs, groups, plans, ("contacts", "contacts_per_area"),
                  lambda a, b: difference_ci95(a["value"], a["ci95"], b["value"], b["ci95"]),
                  lambda v, h: sign_verdict(v, h, -1), small=small)
        # "the overall particle-wall contact area per unit tube wall area still decreases with
        # increasing particle diameter" (secondary axis of Fig. 5.20)
        _size_row(row, f"contact_area_vs_d{sfx}", f"total contact area per wall area, d = 600 minus {um} um",
                  "less for larger particles (< 0)", recs, groups, plans, ("contacts", "contact_area_fraction"),
                  lambda a, b: difference_ci95(a["value"], a["ci95"], b["value"], b["ci95"]),
                  lambda v, h: sign_verdict(v, h, -1), small=small,
                  note=lambda a, b: "; Hertz at one wall stress and a similar packing expects no difference "
                                    "(contacts per area ~ d^-2, force per contact ~ d^2, area ~ (F d)^(2/3) ~ d^2)")
    for x in ("D7747_d300", "D7747_d475", "D7747_d600"):
        thesis = area_thesis[x]
        m = run_means(recs.get(x, []), ("contacts", "area_per_contact"))
        q = f"area per particle-wall contact, {GROUPS[x].label}, rescaled to E = 75.8 GPa at the same force (Hertz)"
        ttext = f"{thesis:.3g}" + (" (read at 475 um on the thesis' line 300 -> 600 um)" if x == "D7747_d475" else "")
        if m.get("available") and m.get("ci95") is not None:
            E = recs[x][0]["young_modulus"]
            f = (E / THESIS_YOUNG_MODULUS) ** (2.0 / 3.0)
            row(f"area_per_contact_{x}", "contacts", q, ttext, unit="m^2", value=m["value"] * f, ci95=m["ci95"] * f,
                measured=m["value"], measured_ci95=m["ci95"], files=m["files"],
                **value_verdict(m["value"] * f, m["ci95"] * f, thesis, 0.005e-8),
                note=f"measured at E = {E / 1e6:g} MPa: {m['value']:.3g} m²; Hertz a ~ (F R / E*)^(1/3), area x (E / 75.8 GPa)^(2/3)"
                     + hertz_area_note(recs[x], thesis))
        else:
            row(f"area_per_contact_{x}", "contacts", q, ttext, unit="m^2", verdict="not run",
                note=_missing_note([x], plans))
    # "the packing fraction decreased with increasing particle diameter (~3% reduction)" (section 5.5)
    q = "tube packing fraction at equal flow rate, d = 600 relative to 300 um, phi_600 / phi_300 - 1"
    _size_row(row, "packing_vs_d", q, "-0.03 (~3 % lower)", recs, groups, plans, ("packing_fraction",),
              lambda a, b: _minus_one(ratio_ci95(a["value"], a["ci95"], b["value"], b["ci95"])),
              lambda v, h: value_verdict(v, h, -0.03, 0.005),
              lambda a, b: f"; phi {a['value']:.3f} +- {a['ci95']:.3f} (600 um), {b['value']:.3f} +- {b['ci95']:.3f} "
                           f"(300 um); the thesis' ~3 % read as +-0.5 %")
    q = "tube packing fraction at equal flow rate, d = 600 relative to 475 um, phi_600 / phi_475 - 1"
    _size_row(row, "packing_vs_d_475", q, "lower for larger particles (< 0)", recs, groups, plans, ("packing_fraction",),
              lambda a, b: _minus_one(ratio_ci95(a["value"], a["ci95"], b["value"], b["ci95"])),
              lambda v, h: sign_verdict(v, h, -1),
              lambda a, b: f"; phi {a['value']:.3f} +- {a['ci95']:.3f} (600 um), {b['value']:.3f} +- {b['ci95']:.3f} (475 um)",
              small="D7747_d475")
    for small, um, sfx in sizes:
        r_th = area_thesis["D7747_d600"] / area_thesis[small]
        _size_row(row, f"area_ratio{sfx}", f"area per contact, d = 600 / {um} um (the stiffness cancels)",
                  f"{r_th:.3g} (2.01e-8 / {area_thesis[small]:.3g})", recs, groups, plans, ("contacts", "area_per_contact"),
                  lambda a, b: ratio_ci95(a["value"], a["ci95"], b["value"], b["ci95"]),
                  lambda v, h, r_th=r_th: value_verdict(v, h, r_th, 0.005), small=small,
                  note=lambda a, b, um=um: f"; Hertz at one wall stress and a similar packing: (600 / {um})^2 = "
                                           f"{(600.0 / um) ** 2:.3g} (force per contact ~ d^2, area ~ (F d)^(2/3))")


def _rows_janssen(row, recs, groups, plans, fills) -> None:
    """The map's rows: Janssen."""
    g = "D7747_d600_L75"
    # the thesis: the wall stress "saturates to a constant value at ~0.03 m from the tube inlet":
    # a depth, compared with the depth where eq. 24 reaches 95 % of saturation, 3 lambda
    # (postproc.walls: saturation_depth_95); lambda = R_t / (2 mu_eff) itself is stated beside it
    q = ("depth where the wall normal stress saturates (95 % of eq. 24's plateau, 3 lambda), "
         "D = 7.747 mm, L = 75 mm")
    # one row per run: lambda is expected to move with the flow rate (mu_eff does), so the runs
    # are judged one by one rather than averaged over flow rates
    pre, datum = janssen_datum(recs.get(g, []))
    runs = sorted([x for x in recs.get(g, []) if record_ok(x) and (x["run"].get("janssen") or {}).get(pre + "saturation_length")
                   is not None and (x["run"]["janssen"].get(pre + "saturation_length_ci95") is not None)],
                  key=lambda x: x["run"]["mass_flow_rate"])
    for x in runs:
        j, run = x["run"]["janssen"], x["run"]
        lam, lam_h = j[pre + "saturation_length"], j[pre + "saturation_length_ci95"]
        depth, depth_h = 3.0 * lam, 3.0 * lam_h
        r = row(f"janssen_saturation_{x['orifice_diameter'] * 1e3:g}mm", "janssen",
                q + f", D_o = {x['orifice_diameter'] * 1e3:g} mm (W = {run['mass_flow_rate'] * 1e3:.3g} g/s)",
                "~0.03 m", unit="m", value=depth, ci95=depth_h, files=[x["_file"]], per_run=True,
                **value_verdict(depth, depth_h, 0.03, 0.005))
        _inlet_row(row, x, pre, depth, depth_h)
        mu, mu_h = j.get(pre + "mu_eff"), j.get(pre + "mu_eff_ci95")
        r["note"] = (f"lambda = {lam:.3g} +- {lam_h:.2g} m" + (f", mu_eff = {mu:.3g} +- {mu_h:.2g}" if mu and mu_h else "") +
                     f"; depth from {datum}; the thesis' ~0.03 m is read off its figure (+-0.005 m)" + _rho_note(run))
        if mu and run.get("tube_diameter"):
            # lambda = R / (2 K mu_eff) (postproc.walls): the stress ratio the fit implies, and the
            # K mu_eff the thesis' depth would need
            radius = 0.5 * run["tube_diameter"]
            r["note"] += (f"; K = R / (2 mu_eff lambda) = {radius / (2 * mu * lam):.2f} (K mu_eff {radius / (2 * lam):.2f}; "
                          f"the thesis' depth needs K mu_eff = {radius / (2 * 0.03 / 3):.2f})")
        # the axial force balance of the saturated zone: the wall carries the weight, tau_w = rho_b g R / 2
        if run.get("saturated_shear_stress") is not None and run.get("bulk_density") and run.get("tube_diameter"):
            r["note"] += (f"; force balance of the saturated zone: tau_w {run['saturated_shear_stress']:.3g} +- "
                          f"{run.get('saturated_shear_stress_ci95') or float('nan'):.2g} Pa against rho_b g R / 2 = "
                          f"{run['bulk_density'] * GRAVITY * run['tube_diameter'] / 4.0:.3g} Pa")
        # the orifice zone's cut is an analysis choice (postproc.walls): if it changes the verdict,
        # the answer is limited by the choice, not by the noise
        alts = [(n_d, 3.0 * j[f"{pre}saturation_length_exclude_{n_d}D"], 3.0 * j[f"{pre}saturation_length_exclude_{n_d}D_ci95"])
                for n_d in (1, 2, 3) if j.get(f"{pre}saturation_length_exclude_{n_d}D") is not None
                and j.get(f"{pre}saturation_length_exclude_{n_d}D_ci95") is not None]
        if alts:
            r["note"] += "; with the orifice zone cut at " + ", ".join(
                f"{n_d} D: {v:.3g} +- {h:.2g} m" for n_d, v, h in alts)
            verdicts = {value_verdict(v, h, 0.03, 0.005)["verdict"] for _, v, h in alts} | {r["verdict"]}
            if len(verdicts) > 1:
                r["verdict"] = "not resolved"
                r.pop("difference", None)
                r["note"] += " (the cut moves the depth across the thesis' band: not resolved by this run)"
    if not runs:
        row("janssen_saturation", "janssen", q, "~0.03 m", unit="m", verdict="not run",
            note="no run with a Janssen fit" if recs.get(g) else _missing_note([g], plans))
    # thesis section 3.2: "the tube length has no effect on the mass flow rate when in the choked regime"
    tl = paired_c_ratio(recs.get(g, []), recs.get("D7747_d600", []), by_packing=False, min_orifices=1,
                        fill_sd_rel=fills.get("sd_rel"), fill_dof=fills.get("dof", 0))
    q = "flow rate, L = 75 mm relative to the short tube (same orifices, D = 7.747 mm), W_75 / W_short - 1"
    if tl.get("available"):
        row("tube_length_W", "janssen", q, "0 (no effect when choked)", value=tl["value"] - 1.0, ci95=tl["ci95"],
            files=tl["files"], **value_verdict(tl["value"] - 1.0, tl["ci95"], 0.0, 0.0, resolution=0.05),
            note=f"{tl['n']} orifice(s): " + ", ".join(f"{p['orifice_diameter'] * 1e3:g} mm {p['ratio'] - 1:+.3f} "
                                                        f"+- {p['ratio_ci95']:.3f} (its runs' intervals)"
                                                        for p in tl["per_orifice"]) +
                 (f"; between orifices: random effects on {tl['n'] - 1} dof (the effect may differ by orifice)"
                  if tl["n"] >= 2 else "") +
                 f"; fill-to-fill term {fills.get('sd_rel') or 0:.3f} per run included")
    else:
        row("tube_length_W", "janssen", q, "0 (no effect when choked)", verdict="not run",
            note=tl.get("reason") if recs.get(g) else _missing_note([g], plans))
    rs = [r for r in recs.get(g, []) if record_ok(r) and (r["run"].get("janssen") or {}).get(pre + "mu_eff") is not None]
    if len(rs) >= 2:
        a, b = sorted(rs, key=lambda r: r["run"]["mass_flow_rate"])[::len(rs) - 1]
        ja, jb = a["run"]["janssen"], b["run"]["janssen"]
        d, h = difference_ci95(jb[pre + "mu_eff"], jb.get(pre + "mu_eff_ci95") or float("nan"),
                               ja[pre + "mu_eff"], ja.get(pre + "mu_eff_ci95") or float("nan"))
        row("mu_eff_vs_W", "janssen", "mu_eff (Janssen fit), highest minus lowest flow rate, L = 75 mm", "rises (> 0)",
            value=d, ci95=h, files=[a["_file"], b["_file"]], **sign_verdict(d, h, +1),
            note=f"W {a['run']['mass_flow_rate'] * 1e3:.3g} -> {b['run']['mass_flow_rate'] * 1e3:.3g} g/s: mu_eff "
                 f"{ja[pre + 'mu_eff']:.3g} -> {jb[pre + 'mu_eff']:.3g}; depth from {datum}" + _rho_note(b["run"]))
    else:
        row("mu_eff_vs_W", "janssen", "mu_eff (Janssen fit), highest minus lowest flow rate, L = 75 mm", "rises (> 0)",
            verdict="not run", note=_missing_note([g], plans))
    # "wall shear stress: saturates, little flow-rate dependence": the saturated zone's mean shear
    # stress at the highest over the lowest flow rate (in the saturated zone the wall carries the
    # weight, tau_w = rho_b g R / 2, so only the bulk density can move it)
    q = "saturated wall shear stress, highest over lowest flow rate, L = 75 mm, tau_hi / tau_lo - 1"
    rs = [r for r in recs.get(g, []) if record_ok(r) and r["run"].get("saturated_shear_stress") is not None
          and r["run"].get("saturated_shear_stress_ci95") is not None]
    if len(rs) >= 2:
        a, b = sorted(rs, key=lambda r: r["run"]["mass_flow_rate"])[::len(rs) - 1]
        ratio, h = ratio_ci95(b["run"]["saturated_shear_stress"], b["run"]["saturated_shear_stress_ci95"],
                              a["run"]["saturated_shear_stress"], a["run"]["saturated_shear_stress_ci95"])
        row("wall_shear_vs_W", "janssen", q, "little dependence (0 +- 0.1)", value=ratio - 1.0, ci95=h,
            files=[a["_file"], b["_file"]], **value_verdict(ratio - 1.0, h, 0.0, 0.1, resolution=0.1),
            note=f"W {a['run']['mass_flow_rate'] * 1e3:.3g} -> {b['run']['mass_flow_rate'] * 1e3:.3g} g/s: "
                 f"{a['run']['saturated_shear_stress']:.3g} -> {b['run']['saturated_shear_stress']:.3g} Pa; "
                 f"'little' read as within +-10 %")
    else:
        row("wall_shear_vs_W", "janssen", q, "little dependence (0 +- 0.1)", verdict="not run",
            note=_missing_note([g], plans))


def _rows_stiffness(row, recs, groups, plans, fills) -> None:
    """The map's rows: The package's own check: stiffness at this scale."""
    from tubeflow.core.stats import group_relative_difference
    stiff = [r for n, rs in recs.items() if n in STIFFNESS_GROUPS for r in rs if record_ok(r)]
    files = [r["_file"] for r in stiff]
    for key, label in (("mass_flow_rate", "flow rate"), ("packing_fraction", "tube packing fraction")):
        pool = one_way_pool({E: [r["run"][key] for r in stiff if r["young_modulus"] == E and _num(r["run"].get(key)) is not None]
                             for E in (2e6, 2e7)})
        q = (f"{label} at E = 2 MPa relative to 20 MPa, D = 5 mm, d = 600 um, D_o = 3.4 mm "
             "(seed means, pooled seed variance)")
        if pool["dof"] >= 1 and 2e6 in pool["means"] and 2e7 in pool["means"]:
            d = group_relative_difference(pool, 2e6, 2e7)
            row(f"stiffness_{key}", "stiffness", q, "(package check: 0 = converged)", value=d["difference"], ci95=d["ci95"],
                files=files, verdict=("not converged" if d["distinguishable"] else
                                      "converged" if d["ci95"] <= STIFFNESS_RESOLUTION[key] else "not resolved"),
                note=f"{d['n_group']} + {d['n_reference']} fills, {d['dof']} dof; resolution needed "
                     f"±{STIFFNESS_RESOLUTION[key]:.0%}")
        else:
            row(f"stiffness_{key}", "stiffness", q, "(package check)", verdict="not run",
                note=_missing_note(FIGURES["stiffness"], plans))


def pooled_change(values: Sequence[float], ses: Sequence[float], dofs: Sequence[float]):
    """One change from independent runs that all claim none ("constant"): the inverse-variance
    mean sum(w y) / sum(w), w = 1 / se², half-width t_{0.975, min dof} / sqrt(sum w) (the smallest
    run dof: conservative). Coverage: tests/test_thesis.py (planted zero change, t errors)."""
    w = 1.0 / np.asarray(ses, dtype=float) ** 2
    v = float(np.sum(w * np.asarray(values, dtype=float)) / np.sum(w))
    return v, t975(min(dofs)) / math.sqrt(float(np.sum(w)))


#: the change of W over a batch window that "constant" allows (thesis section 3.1 gives no figure):
#: 10 % of W, the smallest effect the set-up's +-5 % cases resolve
BATCH_CONSTANT_RESOLUTION = 0.10


def _rows_by_construction(row, recs, groups, plans, fills) -> None:
    """The map's rows: the flow rate while the funnel empties, from the thesis' set-up (the only
    batch-funnel groups): the relative change of W over the inventory each window drained
    (:func:`postproc.flowrate.flow_rate_against_level`), combined over the runs by inverse
    variance (independent fills and orifices)."""
    q = "flow rate constant while the funnel empties: relative change of W over the inventory the window drained"
    runs = [r for g in FIGURES[SETUP_FIGURE] + FIGURES["setup_factors"] for r in recs.get(g, []) if record_ok(r)
            and ((r["run"].get("flow_rate_vs_level") or {}).get("available"))]
    if not runs:
        row("batch_constant", SETUP_FIGURE, q, "constant", verdict="not run",
            note=_missing_note(FIGURES[SETUP_FIGURE], plans) + "; the short-tube groups are recirculating "
                 "(constant head by construction)")
        return
    lv = [r["run"]["flow_rate_vs_level"] for r in runs]
    ys = [x["relative_change"] for x in lv]
    ses = [x["relative_change_ci95"] / t975(x["dof"]) for x in lv]
    v, h = pooled_change(ys, ses, [x["dof"] for x in lv])
    # a question each run answers by itself (its own window against its own funnel): a group's
    # missing orifices do not make it partial (per_run)
    row("batch_constant", SETUP_FIGURE, q, "constant", value=v, ci95=h, files=[r["_file"] for r in runs], per_run=True,
        **value_verdict(v, h, 0.0, BATCH_CONSTANT_RESOLUTION, resolution=BATCH_CONSTANT_RESOLUTION),
        note=f"{len(runs)} run(s): " + ", ".join(
            f"{r['group']} {r['orifice_diameter'] * 1e3:.1f} mm {x['relative_change']:+.3f} ± {x['relative_change_ci95']:.2g}"
            for r, x in zip(runs, lv)) + f"; 'constant' read as |change| < {BATCH_CONSTANT_RESOLUTION:.0%} of W; the "
             f"change is {'distinguishable' if abs(v) > h else 'not distinguishable'} from zero")





def _rho_note(run: Dict[str, object]) -> str:
    """What bulk density eq. 24's mu_eff and the force balance use, when it was re-derived."""
    if "free surface" not in str(run.get("packing_fraction_column")) or not run.get("packing_fraction_whole_tube"):
        return ""
    return (f"; mu_eff and rho_b with the packing fraction of the column below the free surface "
            f"({run['packing_fraction']:.3f}, the whole tube's {run['packing_fraction_whole_tube']:.3f}: x "
            f"{run['packing_fraction'] / run['packing_fraction_whole_tube']:.3f})")


def _inlet_row(row, x: Dict[str, object], pre: str, depth: float, depth_h: float) -> Dict[str, object]:
    """The thesis' saturation depth: "saturates to a constant value at ~0.03 m from the tube
    inlet" (the funnel exit, z = L). With the free-surface datum (the bed sank h_in = L - h below
    the inlet) the depth from the inlet is h_in + 3 lambda, interval 3 lambda's and half the
    free surface's range in quadrature; with the tube-top datum 3 lambda is already from the
    inlet. The depth from the bed's free surface is the row beside it (janssen_saturation_*)."""
    run, j, fs = x["run"], x["run"]["janssen"], x.get("free_surface") or {}
    Do = f"{x['orifice_diameter'] * 1e3:g}"
    q = ("depth below the tube inlet (funnel exit) where the wall normal stress saturates (95 % of eq. 24's plateau), "
         f"D = 7.747 mm, L = 75 mm, D_o = {Do} mm (W = {run['mass_flow_rate'] * 1e3:.3g} g/s)")
    if pre == "free_surface_" and _num(j.get("free_surface_height")) is not None and run.get("tube_length"):
        h_in = run["tube_length"] - j["free_surface_height"]
        dh = 0.5 * ((_num(fs.get("max")) or 0.0) - (_num(fs.get("min")) or 0.0))
        value, half = h_in + depth, math.hypot(depth_h, dh)
        note = (f"the bed's surface {h_in * 1e3:.1f} mm below the inlet + 3 lambda = {depth:.3g} +- {depth_h:.2g} m "
                f"from the surface (the row beside it)")
    else:
        value, half = depth, depth_h
        note = "eq. 24 fitted from the tube top with the inlet stress free: 3 lambda is the depth from the inlet"
    top = (_num(j.get("saturation_length")), _num(j.get("saturation_length_ci95")))
    if pre and None not in top:
        note += f"; the tube-top fit (inlet stress free) gives 3 lambda = {3 * top[0]:.3g} +- {3 * top[1]:.2g} m"
    r = row(f"janssen_inlet_depth_{Do}mm", "janssen", q, "~0.03 m (from the tube inlet)", unit="m", value=value,
            ci95=half, files=[x["_file"]], per_run=True, **value_verdict(value, half, 0.03, 0.005),
            note=note + "; the thesis' ~0.03 m is read off its figure (+-0.005 m)")
    # the orifice zone's cut (postproc.walls), as for the depth from the surface
    off = value - depth
    alts = [(n_d, off + 3.0 * j[f"{pre}saturation_length_exclude_{n_d}D"], 3.0 * j[f"{pre}saturation_length_exclude_{n_d}D_ci95"])
            for n_d in (1, 2, 3) if _num(j.get(f"{pre}saturation_length_exclude_{n_d}D")) is not None
            and _num(j.get(f"{pre}saturation_length_exclude_{n_d}D_ci95")) is not None]
    if alts:
        r["note"] += "; with the orifice zone cut at " + ", ".join(f"{n_d} D: {v:.3g} +- {h:.2g} m" for n_d, v, h in alts)
        if len({value_verdict(v, h, 0.03, 0.005)["verdict"] for _, v, h in alts} | {r["verdict"]}) > 1:
            r["verdict"] = "not resolved"
            r.pop("difference", None)
            r["note"] += " (the cut moves the depth across the thesis' band: not resolved by this run)"
    return r


def mark_partial_groups(rows: List[Dict[str, object]], recs: Dict[str, List[Dict[str, object]]]) -> None:
    """A row whose numbers come from a group with only part of its orifices run compares a
    subset with the thesis' whole range (e.g. large orifices only: the dense reference of the
    un-choking test and the fit's span both shift): its verdict is at most 'not resolved', and
    the note says which orifices are missing. A clogged case is finished (no steady flow is that
    orifice's outcome, not a missing run): it does not make its group partial, and the note of a
    row drawing on the group says which orifices clogged (they hold no flow rate to fit)."""
    partial, clogged = {}, {}
    for g, rs in recs.items():
        if g not in GROUPS:
            continue
        done = {round(r["orifice_diameter"], 7) for r in rs if record_ok(r) or r.get("status") == "clogged"}
        missing = [o for o in GROUPS[g].orifices if round(o, 7) not in done]
        if missing:
            partial[g] = (len(GROUPS[g].orifices) - len(missing), len(GROUPS[g].orifices), missing)
        jam = sorted(r["orifice_diameter"] for r in rs if r.get("status") == "clogged")
        if jam:
            clogged[g] = jam
    for r in rows:
        groups = {f.split("/")[0] for f in r.get("files") or []}
        if r.get("per_run"):                 # a row about one run does not need the others
            continue
        for g in sorted(groups & set(clogged)):
            add_note(r, f"{g}: {', '.join(f'{o * 1e3:g}' for o in clogged[g])} mm clogged (no steady flow, not in the fits)")
        gs = sorted(groups & set(partial))
        if not gs:
            continue
        add_note(r, "partial: " + "; ".join(
            f"{g} has {partial[g][0]} of {partial[g][1]} orifices (missing "
            f"{', '.join(f'{o * 1e3:g}' for o in partial[g][2])} mm)" for g in gs))
        if r.get("verdict") in ("reproduced", "not reproduced"):
            r["verdict"] = "not resolved"
            r.pop("difference", None)


def _choked(groups: Dict[str, Dict[str, object]], name: str) -> Optional[List[float]]:
    """The orifices of group ``name`` that its Beverloo analysis counts as choked (None: no fit)."""
    return groups.get(name, {}).get("beverloo", {}).get("included_orifices")


def _um(name: str) -> int:
    """A group's particle diameter in um."""
    return int(round(GROUPS[name].overrides["particle_diameter"] * 1e6))


def _minus_one(pair):
    return pair[0] - 1.0, pair[1]


def _size_row(row, rid, q, thesis_text, recs, groups, plans, y_path, combine, judge, note=None, small="D7747_d300"):
    """A row comparing d = 600 um with the smaller particles of group ``small`` in the 7.747 mm
    tube at one flow rate (:func:`at_common_flow_rate` over each group's choked runs):
    ``combine(a, b)`` gives the value and its half-width from the two groups' y(W0) (a: 600 um,
    b: ``small``), ``judge(value, half)`` the verdict, ``note(a, b)`` extra words."""
    c = at_common_flow_rate(recs.get("D7747_d600", []), recs.get(small, []), y_path,
                            _choked(groups, "D7747_d600"), _choked(groups, small))
    if not c.get("available"):
        return row(rid, "contacts", q, thesis_text, verdict="not run", note=_missing_note([small, "D7747_d600"], plans))
    a, b = c["a"], c["b"]
    value, half = combine(a, b)
    um = _um(small)
    r = row(rid, "contacts", q, thesis_text, value=value, ci95=half, files=c["files"], **judge(value, half),
            note=f"at W = {c['flow_rate'] * 1e3:.3g} g/s from each group's line in W (choked runs: {a['n']} at 600 um, "
                 f"{b['n']} at {um} um)" + (note(a, b) if note else ""))
    if not c["overlap"]:
        r.update(verdict="not resolved")
        r.pop("difference", None)
        r["note"] += "; the groups' flow rates do not overlap: an extrapolation"
    return r


def _mean_row(row, rid, fig, q, thesis_text, m, judge, names, plans, unit=""):
    if m.get("available") and m.get("ci95") is not None:
        return row(rid, fig, q, thesis_text, unit=unit, value=m["value"], ci95=m["ci95"], files=m["files"],
                   **judge(m["value"], m["ci95"]), note=f"{m['n']} run(s)")
    return row(rid, fig, q, thesis_text, unit=unit, verdict="not run", note=m.get("reason") if m.get("files") else
               _missing_note(names, plans))


BAND_WORDS = ("band = twice the gradient-weighted mean distance from the wall, 2 int (v_c - v) dr / (v_c - v_s), "
              "read off the stored ring profile (v_c: axis ring, v_s: wall ring; no fit, no level; a linear wall "
              "layer of width w gives w); interval: the ring intervals less their common multiplicative part "
              "(the records hold no batch profiles)")


def _pct(fraction: float) -> int:
    """A fraction in whole per cent, rounded down (stable for the exact fractions of a zone's
    depths, which halve-rounding would split by their last bit)."""
    return int(math.floor(100.0 * fraction + 1e-6))


def _band_note(r, recs: Sequence[Dict[str, object]], only, fit_note: bool = False, label: str = "") -> None:
    """What a band row's measure is, and whether its runs measured the band where the wall
    stress has saturated (the thesis' condition): a row whose runs' ring zone lies above the
    saturation depth is 'not comparable' (the value stays, with the depths)."""
    used = [x for x in recs if record_ok(x) and (only is None or x["orifice_diameter"] in only)
            and x["run"].get("shear_band_definition")]
    if not used:
        return
    if BAND_WORDS not in (r.get("note") or ""):
        add_note(r, BAND_WORDS)
    old = [x["run"].get("shear_band_thickness_d_gaussian") for x in used]
    old = [v for v in old if v is not None]
    if old:
        span = f"{min(old):.2f}" + (f"-{max(old):.2f}" if max(old) - min(old) >= 0.01 else "")
        add_note(r, f"{label}the former measure (the distance from r_s to 90 % of v_c - v_slip on eq. 22's fit) gave {span} d")
    if fit_note:
        k = kernel_fit_note(used)
        if k:
            add_note(r, k)
    zones = [x["run"].get("band_zone") for x in used if x["run"].get("band_zone")]
    above = [z for z in zones if not z["saturated"]]
    if zones and not above:
        add_note(r, "the ring zone lies below the saturation depth (" + ", ".join(
            f"{_pct(z['fraction_saturated'])} %" for z in zones) + " of it, the thesis' condition: most of it)")
    if above and r.get("verdict") not in ("not run",):
        z = above[0]
        r["verdict"] = "not comparable"
        r.pop("difference", None)
        add_note(r, f"{label}measured above the saturation length: the ring zone lies {z['zone_depth'][0] * 1e3:.1f}-"
                    f"{z['zone_depth'][1] * 1e3:.1f} mm below the tube top, the wall stress saturates from "
                    f"{z['saturation_depth'] * 1e3:.1f} mm ({len(above)} of {len(zones)} runs, at most "
                    f"{_pct(max(x['fraction_saturated'] for x in above))} % of the zone below it); the thesis "
                    f"measured below it (the 75 mm tube's rows do)")


def _packing_note(r, recs: Sequence[Dict[str, object]], only) -> None:
    """The whole-tube mean and the profile zone's packing fraction beside the column's."""
    used = [x for x in recs if record_ok(x) and (only is None or x["orifice_diameter"] in only)]
    clipped = [x for x in used if "free surface" in str(x["run"].get("packing_fraction_column"))]
    whole = [x["run"].get("packing_fraction_whole_tube") for x in used if x["run"].get("packing_fraction_whole_tube")]
    zone = [z["value"] for z in (ring_zone_packing(x) for x in used) if z]
    add_note(r, "phi = the tube's column below the measured free surface (the slabs from max(D_o, 2 d) up; "
                f"{len(clipped)} run(s) clipped)" + (f"; whole-tube mean {np.mean(whole):.3f}" if whole else "") +
             (f"; profile zone (rings, area-averaged) {np.mean(zone):.3f}" if zone else ""))


def _developed_rows(row, recs: Dict[str, List[Dict[str, object]]], plans) -> None:
    """The thesis' condition for the profiles: measured where the wall stress has saturated.
    Only the 75 mm tube's profile zone lies there: its band (mean of the runs, and the change
    from the lowest to the highest flow rate) and its packing fraction in the developed flow
    (the profile zone, below the saturation length and clear of the orifice's converging zone)."""
    g = "D7747_d600_L75"
    rs = sorted([x for x in recs.get(g, []) if record_ok(x)], key=lambda x: x["run"].get("mass_flow_rate") or 0.0)
    # one row per run: the band is expected to move with the flow rate (the thesis: it widens)
    pts = [x for x in rs if _num(x["run"].get("shear_band_thickness_d_ci95")) is not None]
    for x in pts:
        q = (f"shear band thickness (d) below the saturation length, D = 7.747 mm, L = 75 mm, "
             f"D_o = {x['orifice_diameter'] * 1e3:g} mm (W = {x['run']['mass_flow_rate'] * 1e3:.3g} g/s)")
        v, h = x["run"]["shear_band_thickness_d"], x["run"]["shear_band_thickness_d_ci95"]
        r = row(f"band_width_saturated_{x['orifice_diameter'] * 1e3:g}mm", "profiles", q, "1-2 d", unit="d", value=v,
                ci95=h, files=[x["_file"]], per_run=True, **range_verdict(v, h, 1.0, 2.0))
        _band_note(r, [x], None, fit_note=True)
    if not pts:
        row("band_width_saturated", "profiles", "shear band thickness (d) below the saturation length, D = 7.747 mm, "
            "L = 75 mm", "1-2 d", unit="d", verdict="not run", note=_missing_note([g], plans))
    q = "shear band below the saturation length, highest minus lowest flow rate (d), D = 7.747 mm, L = 75 mm"
    if len(pts) >= 2:
        a, b = pts[0], pts[-1]
        d, h = difference_ci95(b["run"]["shear_band_thickness_d"], b["run"]["shear_band_thickness_d_ci95"],
                               a["run"]["shear_band_thickness_d"], a["run"]["shear_band_thickness_d_ci95"])
        r = row("band_vs_W_saturated", "profiles", q, "widens (> 0)", unit="d", value=d, ci95=h,
                files=[a["_file"], b["_file"]], **sign_verdict(d, h, +1),
                note=f"W {a['run']['mass_flow_rate'] * 1e3:.3g} -> {b['run']['mass_flow_rate'] * 1e3:.3g} g/s")
        _band_note(r, pts, None)
    else:
        row("band_vs_W_saturated", "profiles", q, "widens (> 0)", unit="d", verdict="not run",
            note=_missing_note([g], plans))
    q = ("packing fraction of the developed flow (profile zone below the saturation length, area-averaged rings), "
         "mean of the runs, D = 7.747 mm, L = 75 mm")
    zs = [(x, ring_zone_packing(x)) for x in rs]
    zs = [(x, z) for x, z in zs if z and z["ci95"] is not None]
    if zs:
        vals = [z["value"] for _x, z in zs]
        mean = mean_ci95(vals) if len(vals) >= 2 else dict(mean=vals[0], ci95=zs[0][1]["ci95"])
        r = row("phi_developed", "profiles", q, "0.60", value=mean["mean"], ci95=mean["ci95"],
                files=[x["_file"] for x, _z in zs], **value_verdict(mean["mean"], mean["ci95"], 0.60, 0.005),
                note="; ".join(f"{x['orifice_diameter'] * 1e3:g} mm: {z['value']:.3f} +- {z['ci95']:.3f} (rings' "
                               f"intervals, fully correlated bound); column below the free surface "
                               f"{x['run']['packing_fraction']:.3f}, whole tube "
                               f"{x['run'].get('packing_fraction_whole_tube') or float('nan'):.3f}" for x, z in zs) +
                     ("; interval from the runs' scatter" if len(vals) >= 2 else ""))
        zone = [x["run"].get("band_zone") for x, _z in zs if x["run"].get("band_zone")]
        if zone and not all(z["saturated"] for z in zone):
            r["verdict"] = "not comparable"
            add_note(r, "the profile zone lies above the saturation length")
    else:
        row("phi_developed", "profiles", q, "0.60", verdict="not run", note=_missing_note([g], plans))


def _trend_row(row, rid, fig, q, thesis_text, t, sign, names, plans, unit=""):
    if t.get("available"):
        return row(rid, fig, q, thesis_text, unit=unit, value=t["slope"], ci95=t["slope_ci95"], files=t["files"],
                   **sign_verdict(t["slope"], t["slope_ci95"], sign), note=f"{t['n']} runs")
    have = t.get("reason") and not t["reason"].startswith("0 ")
    return row(rid, fig, q, thesis_text, unit=unit, verdict="not run", note=t["reason"] if have else _missing_note(names, plans))


# ------------------------------------------------------------------------------ output
def _fmt(v, h=None) -> str:
    if v is None:
        return "-"
    return f"{v:.3g}" + (f" ± {h:.3g}" if h is not None and math.isfinite(h) else "")


def disagreement_summary(causes: List[Dict[str, object]], rows: List[Dict[str, object]]) -> List[str]:
    """The map's opening list: the disagreements by kind (genuine, open, a definition), each with
    the results it holds (:func:`drivers.thesis.causes.assign_causes`)."""
    if not causes:
        return []
    out = ["## Where the package and the thesis disagree", ""]
    for c in causes:
        out.append(f"- **{c['meaning']}**: " + "; ".join(f"{theme} ({len(ids)} rows)" for theme, ids in c["themes"].items())
                   + ".")
    out += ["", "Each row's cause (the factors tested, with their measured effects) is in its note.", ""]
    return out


def markdown(result: Dict[str, object], plans_rows: List[Dict[str, object]]) -> str:
    rows = result["rows"]
    lines = ["# The thesis' results at scaled cost: the figure map", "",
             "Generated by `/usr/bin/python3 -m drivers.thesis map` from the case records in `cases/` "
             "(every number below is in `results.json` with the record files it came from). "
             "System: Table 4.1's material with E = 2 MPa (the `stiffness` row checks it at this scale), "
             "recirculating short tubes (L = 2 D under a 0.5 D head) for the flow rate and the profiles, the "
             "thesis' 75 mm tube for the wall stress. Intervals are 95 %. Verdicts: see `drivers/thesis/figure_map.py`; "
             "every disagreement's cause: `drivers/thesis/causes.py`.", ""]
    lines += disagreement_summary(result.get("causes") or [], rows)
    lines += ["| result | command | package (95 %) | thesis | verdict | note |", "|---|---|---|---|---|---|"]
    for r in rows:
        val = _fmt(r.get("value"), r.get("ci95"))
        if r.get("bracket"):
            b = r["bracket"]
            val = f"between {_fmt(b[0])} and {_fmt(b[1])}"
        if r.get("difference") is not None and r.get("verdict") == "not reproduced":
            note = f"difference {_fmt(r['difference'], r.get('difference_ci95'))}" + (f"; {r['note']}" if r.get("note") else "")
        else:
            note = r.get("note", "")
        if r.get("cause"):
            note = f"**cause ({r['cause_kind']})**: {r['cause']}" + (f"; {note}" if note else "")
        unit = f" {r['unit']}" if r.get("unit") and val != "-" else ""
        lines.append(f"| {r['quantity']} | `{r['command']}` | {val}{unit} | {r['thesis']} | {r['verdict']} | {note} |")
    lines += cost_section(result, plans_rows)
    lines.append("")
    return "\n".join(lines) + "\n"


def hertz_area_check(rec: Dict[str, object], thesis_area: Optional[float] = None) -> Optional[Dict[str, float]]:
    """One run's particle-wall contact area against Hertz (eqs. 5-6) at its mean force per wall
    contact: F = mean wall normal stress over the segments the contacts count (those fitted,
    above the orifice zone) / contacts per wall area; a = (3 F R / (4 E*))^(1/3), area pi a^2,
    E* of particle and wall (eq. 5), R* = R on a flat wall (eq. 6). Returns F (N), the Hertz area
    at the run's stiffness and at Table 4.1's, measured / Hertz, and, for ``thesis_area``, the
    force per contact that area needs at Table 4.1's stiffness (F = 4 E* a^3 / (3 R))."""
    run, walls = rec.get("run") or {}, (rec.get("profiles") or {}).get("walls") or {}
    c = run.get("contacts") or {}
    sig = [x for x, u in zip(walls.get("normal_stress") or [], walls.get("used_in_fit") or []) if u and x is not None]
    if not sig or not c.get("contacts_per_area") or not c.get("area_per_contact"):
        return None
    p = GROUPS[rec["group"]].params(rec["orifice_diameter"]) if rec.get("group") in GROUPS else {}
    e_p = rec.get("young_modulus") or p["young_modulus"]
    e_w = p.get("wall_young_modulus") or e_p
    nu = p.get("poisson_ratio", 0.235)
    R = 0.5 * (run.get("particle_diameter") or p["particle_diameter"])
    force = float(np.mean(sig)) / c["contacts_per_area"]
    area = lambda e_star: math.pi * (3.0 * force * R / (4.0 * e_star)) ** (2.0 / 3.0)
    e_run = effective_modulus(e_p, nu, e_w, nu)
    e_thesis = effective_modulus(THESIS_YOUNG_MODULUS, nu)
    out = dict(force=force, wall_stress=float(np.mean(sig)), hertz_area=area(e_run), hertz_area_thesis=area(e_thesis),
               measured_over_hertz=c["area_per_contact"] / area(e_run))
    if thesis_area:
        a = math.sqrt(thesis_area / math.pi)
        out["thesis_area_force"] = 4.0 * e_thesis * a ** 3 / (3.0 * R)
        out["thesis_area_modulus"] = 3.0 * force * R / (4.0 * a ** 3)      # E* that area needs at this force
    return out


def hertz_area_note(recs: Sequence[Dict[str, object]], thesis_area: float) -> str:
    """The note's Hertz check over a group's runs (:func:`hertz_area_check`): the range of the
    mean force per contact, measured / Hertz, and the force the thesis' area needs."""
    ck = [h for h in (hertz_area_check(r, thesis_area) for r in recs if record_ok(r)) if h]
    if not ck:
        return ""
    f = [h["force"] for h in ck]
    q = [h["measured_over_hertz"] for h in ck]
    return (f"; Hertz check over {len(ck)} runs: mean force per wall contact {min(f):.2g}-{max(f):.2g} N "
            f"(wall stress / contacts per area), measured area / Hertz area at that force {min(q):.2f}-{max(q):.2f}; "
            f"at 75.8 GPa the thesis' {thesis_area:.3g} m² needs {ck[0]['thesis_area_force']:.2g} N per contact, "
            f"{ck[0]['thesis_area_force'] / np.mean(f):.2g} x this bed's, and at this bed's force it needs "
            f"E* = {min(h['thesis_area_modulus'] for h in ck):.2g}-{max(h['thesis_area_modulus'] for h in ck):.2g} Pa: "
            f"not a Hertz contact area under these stresses at any stiffness a DEM run would use; the thesis' "
            f"area must be defined otherwise (not stated in its text)")


#: each sweep of the thesis' friction figures: (map figure, group key, frictions run, the thesis'
#: C at the sweep's ends, the friction held)
FRICTION_FIGURES = (("friction_pw", "fpw", (0.1, 0.3, 0.5, 0.7, 0.9), (1.15, 0.69), "mu_pp = 0.8"),
                    ("friction_pp", "fpp", (0.3, 0.55, 0.8), (0.95, 0.77), "mu_pw = 0.5"))


def _rows_thesis_setup(row, recs, groups, plans, fills) -> None:
    """The map's rows: C vs friction in the thesis' own set-up (batch funnel on the 75 mm tube),
    k held at 1.5 as the thesis did (three orifices over 4.2-5.4 mm do not separate C from k), the fall paired per orifice
    (one orifice decides it, with the fill-to-fill term), and the set-up's effect on W against the
    short tube at the same friction and orifice."""
    sweeps = tuple((SETUP_FIGURE, key, tuple(v for v in values if v in (0.1, 0.5, 0.9, 0.3, 0.8)), ends, fixed)
                   for _f, key, values, ends, fixed in FRICTION_FIGURES)
    _friction_rows(row, groups, recs, plans, fills, "7.747 mm (funnel + 75 mm tube)", THESIS_SETUP_BASE,
                   list(THESIS_SETUP_ORIFICES), k_fixed=1.5, sweeps=sweeps, min_orifices=1)
    short = FRICTION_SWEEPS["7.747 mm"][0]
    pairs = [(THESIS_SETUP_BASE + sfx, short + sfx, f"W_setup_over_short_tube{sfx}",
              "W(funnel + 75 mm tube, batch) / W(short tube: 2 D under a 0.5 D head, recirculating) at the same "
              f"orifice, {_friction_label(sfx)}") for sfx in ("", "_fpw0.1", "_fpw0.9", "_fpp0.3")]
    pairs.append((f"{THESIS_SETUP_BASE}_fpw0.9", f"{THESIS_SETUP_BASE}_fpw0.9_E2e6", "W_setup_E4_over_E2_fpw0.9",
                  "W(E = 4 MPa) / W(E = 2 MPa) in the thesis' set-up, mu_pw 0.9, at the same orifice (the stiffness check)"))
    pairs.append((f"{THESIS_SETUP_BASE}_fpw0.1_E8e6", f"{THESIS_SETUP_BASE}_fpw0.1", "W_setup_E8_over_E4_fpw0.1",
                  "W(E = 8 MPa) / W(E = 4 MPa) in the thesis' set-up, mu_pw 0.1, at the same orifice (the stiffness "
                  "check where the orifice carries most of the column)"))
    for a, b, rid, q in pairs:
        _factor_row(row, rid, SETUP_FIGURE, q, recs, a, b, THESIS_SETUP_ORIFICES, fills, plans)


def _friction_label(sfx: str) -> str:
    """'mu_pw 0.5, mu_pp 0.8' for the base group's suffix '', else the suffix's friction ('_fpw0.1' -> 'mu_pw 0.1')."""
    return "mu_pw 0.5, mu_pp 0.8" if not sfx else sfx[1:].replace("fpw", "mu_pw ").replace("fpp", "mu_pp ")


def _factor_row(row, rid: str, figure: str, q: str, recs, a: str, b: str, orifices: Sequence[float], fills, plans,
                by_packing: bool = False) -> None:
    """One set-up factor's row: W(a) / W(b) (or C(a) / C(b) with ``by_packing``) paired at the
    orifices both groups ran (:func:`paired_c_ratio`, one orifice allowed, the fill-to-fill term
    counted), judged against no effect (ratio 1)."""
    fill_kw = dict(fill_sd_rel=fills["sd_rel"], fill_dof=fills["dof"])
    pr = paired_c_ratio(recs[a], recs[b], list(orifices), by_packing=by_packing, min_orifices=1,
                        **fill_kw) if a in recs and b in recs else dict(available=False)
    per = (lambda: ", ".join(f"{p['orifice_diameter'] * 1e3:.1f} mm {p['ratio']:.3f} ± {p['ratio_ci95']:.2g}"
                             for p in pr["per_orifice"]))
    _one_factor(row, rid, figure, q, pr, pr.get("reason") or _missing_note([g for g in (a, b) if g not in recs], plans),
                lambda: (f"the factor changes {'C' if by_packing else 'W'} by {pr['value'] - 1.0:+.1%} ± {pr['ci95']:.1%}"
                         f"{'' if fills['available'] else ' (no fill replicates yet: fill term not counted)'}; per "
                         f"orifice: {per()}"))


def _one_factor(row, rid: str, figure: str, q: str, res: Dict[str, object], missing: str, note) -> None:
    """A factor's row from its ratio ``res`` (value, ci95, files): 'distinguishable' from no effect
    (ratio 1) when the interval excludes 1; 'not run' with ``missing`` when unavailable; ``note()``
    writes the note of a measured row."""
    thesis = "(no thesis value: a factor of the set-up)"
    if not res.get("available"):
        row(rid, figure, q, thesis, verdict="not run", note=missing)
        return
    effect = abs(res["value"] - 1.0) > res["ci95"]
    row(rid, figure, q, thesis, value=res["value"], ci95=res["ci95"], files=res["files"],
        verdict="distinguishable" if effect else "not distinguishable", note=note())


def fall_change(recs, hi_a: str, lo_a: str, hi_b: str, lo_b: str, orifice: float, fills) -> Dict[str, object]:
    """How a factor changes the wall friction's fall at one orifice: [C(hi_a) / C(lo_a)] /
    [C(hi_b) / C(lo_b)], k held (each C ratio is (W / phi) / (W / phi), :func:`paired_c_ratio`).
    y = y_a - y_b of the two paired log ratios, s² = s_a² + s_b², Welch-Satterthwaite dof; the
    four groups are four fills, so the fill-to-fill term is t sqrt(4) sd (passed to
    :func:`tubeflow.core.stats.paired_log_ratio` as sqrt(2) sd, which it doubles again)."""
    names = (hi_a, lo_a, hi_b, lo_b)
    if any(n not in recs for n in names):
        return dict(available=False, missing=[n for n in names if n not in recs])
    ra, rb = (paired_c_ratio(recs[h], recs[lo], [orifice], min_orifices=1) for h, lo in ((hi_a, lo_a), (hi_b, lo_b)))
    if not (ra.get("available") and rb.get("available")):
        return dict(available=False, missing=[], reason=ra.get("reason") or rb.get("reason"))
    (ya, sa, na), (yb, sb, nb) = ((math.log(r["value"]), r["per_orifice"][0]["log_se"], r["per_orifice"][0]["dof"])
                                  for r in (ra, rb))
    se = math.hypot(sa, sb)
    inv = sum(s ** 4 / n for s, n in ((sa, na), (sb, nb)) if math.isfinite(n))
    dof = se ** 4 / inv if inv > 0 else math.inf
    sd = fills["sd_rel"] * math.sqrt(2.0) if fills.get("available") else None
    pooled = paired_log_ratio([ya - yb], [se], [dof], sd, fills.get("dof") or 0)
    return dict(available=True, **pooled, fall_a=ra["value"], fall_a_ci95=ra["ci95"], fall_b=rb["value"],
                fall_b_ci95=rb["ci95"], files=ra["files"] + rb["files"])


def _rows_setup_factors(row, recs, groups, plans, fills) -> None:
    """The map's rows: the thesis' set-up taken apart, one factor at a time, at D_o = 5.4 mm:
    the same funnel on the 2 D tube against the short tube's straight head (the funnel), the
    75 mm tube against the 2 D tube under the same funnel (the tube length), the funnel on the
    75 mm tube against the straight head on it (``D7747_d600_L75``), each on W, and the wall
    friction's fall C(mu_pw 0.9) / C(mu_pw 0.1) with each factor (:func:`fall_change`)."""
    fig, o = "setup_factors", THESIS_SETUP_FACTOR_ORIFICE
    short, f15, f75 = FRICTION_SWEEPS["7.747 mm"][0], FUNNEL_SHORT_BASE, THESIS_SETUP_BASE
    for sfx in ("_fpw0.1", "_fpw0.9"):
        _factor_row(row, f"W_funnel_over_head{sfx}", fig, (
            f"the funnel: W(funnel + 2 D tube, batch, E 4 MPa) / W(0.5 D straight head on the 2 D tube, recirculating, "
            f"E 2 MPa), {_friction_label(sfx)}"), recs, f15 + sfx, short + sfx, [o], fills, plans)
        _factor_row(row, f"W_tube_length_under_funnel{sfx}", fig, (
            f"the tube length under the funnel: W(funnel + 75 mm tube) / W(funnel + 2 D tube), {_friction_label(sfx)}"),
            recs, f75 + sfx, f15 + sfx, [o], fills, plans)
    _factor_row(row, "W_funnel_over_head_L75", fig, (
        "the funnel on the 75 mm tube: W(funnel, batch, E 4 MPa) / W(0.5 D straight head, recirculating, E 2 MPa), "
        "mu_pw 0.5, mu_pp 0.8"), recs, f75, "D7747_d600_L75", [o], fills, plans)
    _factor_row(row, "C_ratio_fpw_D7747_d600_F15", fig,
                "fall of C over mu_pw: C(0.9) / C(0.1), funnel + 2 D tube (k held: (W / phi) paired)",
                recs, f15 + "_fpw0.9", f15 + "_fpw0.1", [o], fills, plans, by_packing=True)
    for rid, q, a, b in (
            ("fall_change_funnel", "the funnel's effect on the fall of C over mu_pw: fall(funnel + 2 D tube) / "
                                   "fall(straight head on the 2 D tube)", f15, short),
            ("fall_change_tube_length", "the tube length's effect on the fall of C over mu_pw under the funnel: "
                                        "fall(funnel + 75 mm tube) / fall(funnel + 2 D tube)", f75, f15)):
        fc = fall_change(recs, a + "_fpw0.9", a + "_fpw0.1", b + "_fpw0.9", b + "_fpw0.1", o, fills)
        _one_factor(row, rid, fig, q, fc, fc.get("reason") or _missing_note(fc.get("missing") or [], plans),
                    lambda: (f"at {o * 1e3:.1f} mm: fall {fc['fall_a']:.3f} ± {fc['fall_a_ci95']:.2g} against "
                             f"{fc['fall_b']:.3f} ± {fc['fall_b_ci95']:.2g}; the factor changes the fall by "
                             f"{fc['value'] - 1.0:+.1%} ± {fc['ci95']:.1%} (four fills: fill term counted 4 x)"))


def _friction_rows(row, groups: Dict[str, object], recs: Dict[str, List[Dict[str, object]]], plans, fills,
                   tube: str, base_name: str, sweep_orifices: Sequence[float], k_fixed: Optional[float] = None,
                   sweeps=FRICTION_FIGURES, min_orifices: int = 2) -> None:
    """The rows of one tube's friction sweeps: C with k held at each end of a sweep
    and the fall of C over it, paired per orifice. Row ids carry the base group (none for the
    5 mm tube, whose ids predate the second tube); ``groups['C_vs_friction_pw' + suffix]`` keeps
    the curve for the figure. k is held at ``k_fixed`` when given, else at the base group's
    free-fit k where that fit resolves k (+-0.5), else at 1.5."""
    sfx = sweep_suffix(base_name)
    base = groups.get(base_name, {}).get("beverloo", {})
    fill_kw = dict(fill_sd_rel=fills["sd_rel"], fill_dof=fills["dof"], min_orifices=min_orifices)
    k_ref = k_fixed
    if k_ref is None and base.get("available"):
        k_ref = base["k"] if (base.get("k_ci95") or math.inf) <= 0.5 else 1.5
    for fig, key, values, thesis_ends, fixed in sweeps:
        curve = []
        # like for like: the base group at the sweep's orifices only
        for mu in values:
            g = base_name if mu == (0.5 if key == "fpw" else 0.8) else f"{base_name}_{key}{mu:g}"
            if k_ref is None or g not in recs:
                curve.append(dict(mu=mu, group=g, available=False))
                continue
            c = c_at_k([r for r in recs[g] if r["orifice_diameter"] in sweep_orifices], k_ref,
                       dense_packing_fraction=base.get("packing_fraction"), min_points=min_orifices)
            curve.append(dict(c, mu=mu, group=g))
        groups[f"C_vs_{fig}{sfx}"] = dict(k_ref=k_ref, curve=curve, tube=tube)
        lo, hi = curve[0], curve[-1]
        label = "mu_pw" if key == "fpw" else "mu_pp"
        for end, thesis in ((lo, thesis_ends[0]), (hi, thesis_ends[1])):
            rid = f"C_{key}{end['mu']:g}{sfx}"
            q = (f"C (k held at the {tube} tube's free-fit k if resolved, else 1.5) at {label} = {end['mu']:g} ({fixed}), "
                 f"D = {tube}, d = 600 um")
            if end.get("available"):
                row(rid, fig, q, f"{thesis}", value=end["C"], ci95=end["C_ci95"], files=end["files"],
                    **value_verdict(end["C"], end["C_ci95"], thesis, 0.005),
                    note=f"k = {end['k']:.3g}; {end['n_points']} orifices; {scatter_note(end.get('extra_scatter_rel'))}")
            else:
                row(rid, fig, q, f"{thesis}", verdict="not run",
                    note=end.get("reason") or _missing_note([end["group"], base_name], plans))
        rid = f"C_ratio_{key}{sfx}"
        q = f"fall of C over the sweep: C({label} = {hi['mu']:g}) / C({label} = {lo['mu']:g}), D = {tube}"
        ratio_t = thesis_ends[1] / thesis_ends[0]
        phi_dense = base.get("packing_fraction")
        # paired at each orifice (k held: C ratio = (W / phi) ratio), not the ratio of the two
        # fitted C's, which would carry the orifice-to-orifice scatter of C twice
        for c in curve:
            if c is lo:          # the reference itself: 1 by definition, no interval
                c["paired_ratio_to_lowest"] = dict(available=c["group"] in recs, value=1.0, ci95=0.0, reference=True)
                continue
            c["paired_ratio_to_lowest"] = (paired_c_ratio(recs[c["group"]], recs[lo["group"]], sweep_orifices, phi_dense, **fill_kw)
                                           if c["group"] in recs and lo["group"] in recs else dict(available=False))
        pr = hi["paired_ratio_to_lowest"]
        if pr.get("available"):
            row(rid, fig, q, f"{ratio_t:.2f} ({thesis_ends[1]} / {thesis_ends[0]})", value=pr["value"], ci95=pr["ci95"],
                files=pr["files"], **value_verdict(pr["value"], pr["ci95"], ratio_t, 0.005, null=1.0),
                note=("no friction effect (ratio 1) " + ("excluded" if abs(pr["value"] - 1.0) > pr["ci95"] else "not excluded")
                      + f" (1 - ratio = {1.0 - pr['value']:+.3g} ± {pr['ci95']:.3g}); paired at {pr['n']} orifices: ") + ", ".join(
                    f"{p['orifice_diameter'] * 1e3:.1f} mm {p['ratio']:.3f}" for p in pr["per_orifice"])
                     + f"; ± {pr['ci95_orifices']:.3g} between orifices, ± {pr['ci95_fills']:.3g} fill to fill"
                     + (f" (sd {fills['sd_rel']:.1%} of one run, {fills['dof']} dof, stiffness fills)"
                        if fills["available"] else " (no fill replicates yet: not counted)"))
        else:
            row(rid, fig, q, f"{ratio_t:.2f}", verdict="not run",
                note=pr.get("reason") or _missing_note([c["group"] for c in (lo, hi) if c["group"] not in recs], plans))


#: the map's sections, in the order their rows appear
ROW_SECTIONS = (_rows_beverloo, _rows_one_curve, _rows_eq1, _rows_unchoking, _rows_friction, _rows_profiles,
                _rows_contacts, _rows_janssen, _rows_stiffness, _rows_thesis_setup, _rows_setup_factors,
                _rows_by_construction)


def compute(records: Optional[str], scale: str = "thesis", carry_root: Optional[str] = None) -> Dict[str, object]:
    """The figure map's numbers from the stored records (no YADE, no HDF5); with ``carry_root``
    also the part-runs carried there (:func:`carried_cases`, for the cost estimate)."""
    plans_rows = plan_table(list(FIGURES), scale, records)
    plans: Dict[str, float] = {}
    for p in plans_rows:
        if not p["stored"]:
            plans[p["group"]] = plans.get(p["group"], 0.0) + p["cpu_hours_estimate"]
    recs = load_records(records)
    rederive(recs)
    result = build_rows(recs, plans)
    result["causes"] = assign_causes(result["rows"])
    result["plans"] = plans_rows
    result["planned_hours"] = plans
    result["records"] = recs
    result["carried"] = carried_cases(plans_rows, carry_root) if scale == "thesis" else []
    return result


def write_map(records: Optional[str], docs: Optional[str], scale: str = "thesis",
              carry_root: Optional[str] = None) -> Dict[str, object]:
    """results.json, README.md and the figures into ``docs``."""
    result = compute(records, scale, carry_root)
    if docs:
        os.makedirs(docs, exist_ok=True)
        write_json(os.path.join(docs, "results.json"), dict(rows=result["rows"], groups=result["groups"]))
        with open(os.path.join(docs, "README.md"), "w") as fh:
            fh.write(markdown(result, result["plans"]))
        made = write_figures(result, docs)
        result["figures"] = [os.path.basename(f) for f in made if f]
        with open(os.path.join(docs, "README.md"), "a") as fh:
            if result["figures"]:
                fh.write("## Figures\n\n" + "\n".join(f"![{f}]({f})" for f in result["figures"]) + "\n")
    n = {v: sum(1 for r in result["rows"] if r["verdict"] == v) for v in sorted({r["verdict"] for r in result["rows"]})}
    print(f"[thesis] figure map: {len(result['rows'])} rows, " + ", ".join(f"{k} {v}" for k, v in n.items()), flush=True)
    return result

"""Density waves in long tubes (thesis section 5.6): wave table, profiles, diagrams, frames.

A driver, plain Python.

    /usr/bin/python3 -m drivers.waves [--runs runs/long_tube] [--docs docs/waves] [--frames 60]
        [--campaign campaigns/long_tube.table --jobs 2]

With ``--campaign`` the table is run first through :mod:`drivers.campaign` (one fill, one
resumable case per orifice, finished cases skipped); then every finished run under ``--runs``
is analysed with the report's own per-run analysis (:func:`postproc.report.analyse_run`:
flow rate from the orifice crossings over the steady window after ``warmup_time``, then
:func:`postproc.waves.analyse_waves` on the same window) and the compact results go to
``--docs``: ``wave_table.md`` / ``.json`` / ``.csv`` (one row per flow rate: wave speed with
its interval and direction, amplitude growth with height, dominant frequency, max/mean local
flow rate beside the counting-noise baseline, the Fano factor low and high in the tube, the phi
spread, the mass balance along the tube; the thesis' observations beside them), the figures
per run (axial profiles, space–time diagrams, fluctuations against counting noise) and, for
the highest flow rate, ``--frames`` PNG frames under ``RUNS/frames/`` (one of them copied to
the docs). Cost per case (CPU seconds, particles, bytes per simulated second) is read from
each run's ``summary.json`` and file size.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
from typing import Dict, List, Optional

import numpy as np

from postproc import plots
from postproc.io import discover
from postproc.report import Options, analyse_run, to_jsonable, write_csv

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: thesis section 5.6 / Fig. 5.22-5.27 (0.3 m tube, D = 7.747 mm, d = 300 um, 2.6-7.8 g/s)
THESIS = dict(
    direction="upward (waves start at the orifice and travel up the tube)",
    growth="fluctuation intensity grows with height (small near the orifice)",
    flow_max_over_mean="up to ~6x the mean; minimum 0 (stagnant) high in the tube",
    phi_variation="~10 % variation of phi",
    mean_profiles="time averages uniform along the tube",
    flow_rate_trend="fluctuation intensity grows with flow rate",
)


def _f(v, fmt="{:.3g}"):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v)


def _pm(v, ci, fmt="{:.3g}"):
    if v is None:
        return "-"
    return f"{fmt.format(v)} ± {fmt.format(ci)}" if ci is not None and math.isfinite(ci) else fmt.format(v)


def analyse(runs_dir: str) -> List[Dict]:
    """One entry per finished discharge run under ``runs_dir``: its report record and the raw
    wave analysis."""
    coll = discover([runs_dir])
    out = []
    for run in coll.discharge:
        if not run.ok:
            print(f"[waves] skipping {run.folder}: status {run.status!r} {run.error or ''}", file=sys.stderr)
            continue
        res = analyse_run(run, {"flowrate", "waves"}, Options())
        if "waves" not in res.raw:
            print(f"[waves] {run.folder}: wave analysis failed: {res.record.get('errors')}", file=sys.stderr)
            continue
        s = res.record
        h5 = os.path.join(run.folder, "samples.h5")
        t_sim = float(run.summary.get("t_simulated") or float("nan"))
        cost = dict(cpu_seconds=run.summary.get("cpu_seconds"), wall_seconds=run.summary.get("wall_seconds"),
                    n_particles=run.summary.get("n_inserted"), t_simulated=t_sim,
                    particle_steps_per_second=run.summary.get("particle_steps_per_second"),
                    bytes_per_simulated_second=os.path.getsize(h5) / t_sim if os.path.isfile(h5) and t_sim > 0 else None,
                    status=run.summary.get("status"), max_overlap_fraction=run.summary.get("max_overlap_fraction"),
                    max_pending=run.summary.get("max_pending"))
        out.append(dict(folder=run.folder, orifice_diameter=float(run.summary["orifice_diameter"]),
                        mass_flow_rate=s.get("mass_flow_rate"), mass_flow_rate_ci95=s.get("mass_flow_rate_ci95"),
                        steady_window=s.get("steady_window"), waves=s.get("waves"), cost=cost, raw=res.raw["waves"],
                        tube_diameter=float(run.summary.get("tube_diameter", float("nan"))),
                        tube_length=float(run.summary["parameters"]["tube_length"]),
                        particle_diameter=float(run.summary.get("particle_diameter", float("nan")))))
    out.sort(key=lambda r: r["orifice_diameter"])
    return out


def table_rows(entries: List[Dict]) -> List[Dict]:
    rows = []
    for e in entries:
        w = e["waves"]
        rows.append(dict(
            orifice_diameter_mm=e["orifice_diameter"] * 1e3,
            mass_flow_rate_g_s=e["mass_flow_rate"] * 1e3 if e["mass_flow_rate"] else None,
            mass_flow_rate_ci95_g_s=e["mass_flow_rate_ci95"] * 1e3 if e["mass_flow_rate_ci95"] else None,
            window_s=e["steady_window"],
            flow_std_top_g_s=e["waves"]["flow_std_top"] * 1e3 if e["waves"].get("flow_std_top") is not None else None,
            flow_std_top_ci95_g_s=e["waves"]["flow_std_top_ci95"] * 1e3 if e["waves"].get("flow_std_top_ci95") is not None else None,
            **{k: w.get(k) for k in (
                "speed", "speed_ci95", "direction", "speed_note", "flow_speed", "flow_speed_ci95", "flow_direction",
                "flow_speed_note", "frequency", "frequency_ci95", "frequency_peak_to_median", "frequency_note",
                "frequency_resolution", "phi_frequency", "phi_frequency_ci95",
                "phi_growth_rate", "phi_growth_rate_ci95", "phi_growth_distinguishable", "phi_amplitude_ratio",
                "flow_growth_rate", "flow_growth_rate_ci95", "flow_growth_distinguishable", "flow_amplitude_ratio",
                "flow_interval", "flow_max_over_mean", "flow_max_over_mean_poisson", "flow_min", "fano_bottom", "fano_bottom_ci95", "fano_top", "fano_top_ci95",
                "flow_std_top", "flow_std_top_ci95",
                "zero_fraction_max", "zero_fraction_poisson_at_max", "phi_mean", "phi_variation", "phi_variation_max",
                "phi_std_relative", "free_surface_min", "free_surface_max", "tube_full",
                "mass_balance", "mass_balance_fraction_within", "mass_balance_max_relative_difference",
                "plate_flow_rate", "plate_flow_rate_ci95", "plate_minus_orifice")},
            **{f"cost_{k}": v for k, v in e["cost"].items()}))
    return rows


#: wave quantities whose change with the flow rate the table tests (value key, interval key, what)
TREND_KEYS = (("fano_top", "fano_top_ci95", "Fano factor high in the tube"),
              ("flow_std_top_g_s", "flow_std_top_ci95_g_s", "std of q high in the tube [g/s] (absolute amplitude)"),
              ("speed", "speed_ci95", "wave speed (phi) [m/s]"),
              ("frequency", "frequency_ci95", "dominant frequency [Hz]"),
              ("flow_growth_rate", "flow_growth_rate_ci95", "growth rate of std(q) [1/m]"))


def trends(rows: List[Dict]) -> List[Dict]:
    """Slope of each wave quantity against the flow rate (postproc.trends.weighted_slope: each
    point weighted by its interval, 4-block intervals = 3 dof), with whether it is
    distinguishable from zero; fewer than 3 flow rates with a value give no trend."""
    from postproc.trends import weighted_slope
    out = []
    for key, ci_key, what in TREND_KEYS:
        x = [r["mass_flow_rate_g_s"] for r in rows]
        y = [r[key] if r[key] is not None else float("nan") for r in rows]
        ci = [r[ci_key] if r[ci_key] is not None else float("nan") for r in rows]
        try:
            t = weighted_slope(x, y, ci, y_dof=3)
        except ValueError as exc:
            out.append(dict(quantity=what, key=key, slope=None, reason=str(exc)))
            continue
        out.append(dict(quantity=what, key=key, slope=t["slope"], slope_ci95=t["slope_ci95"],
                        distinguishable=t["distinguishable"], n=t["n"], verdict=t["verdict"]))
    return out


def markdown(rows: List[Dict], entries: List[Dict], trend_rows: Optional[List[Dict]] = None) -> str:
    if not entries:
        return "# Density waves\n\nNo finished long-tube run found.\n"
    e0 = entries[0]
    D, L, d = e0["tube_diameter"], e0["tube_length"], e0["particle_diameter"]
    lines = [
        "# Density waves in a long tube (generated by `python3 -m drivers.waves`)", "",
        f"Tube D = {D * 1e3:.3g} mm, L = {L * 1e3:.0f} mm (L/D = {L / D:.0f}), d = {d * 1e3:.3g} mm (D/d = {D / d:.3g}), "
        "recirculating feed (tube kept full); analysis window = the flow-rate window "
        "(after `warmup_time`). Intervals are 95 %. Local flow rate q = net boundary crossings of each slab's "
        f"lower edge per {rows[0]['flow_interval'] * 1e3:.3g} ms interval.", "",
        "| D_o [mm] | W [g/s] | wave speed (phi) [m/s] | wave speed (q) [m/s] | dominant frequency (q) [Hz] | "
        "growth of std(q) with z [1/m] | growth of std(phi) [1/m] | std q top [g/s] | max/mean q (Poisson) | Fano bottom → top | "
        "phi mean, spread (max-min)/mean (median height; largest) | stagnant intervals (Poisson) | mass balance |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        sp = _pm(r["speed"], r["speed_ci95"]) + (f" {r['direction']}" if r["direction"] else f" ({r['speed_note']})")
        fsp = _pm(r["flow_speed"], r["flow_speed_ci95"]) + (f" {r['flow_direction']}" if r["flow_direction"]
                                                             else f" ({r['flow_speed_note']})")
        fr = _pm(r["frequency"], r["frequency_ci95"]) if r["frequency"] is not None else f"none ({r['frequency_note']})"
        g = _pm(r["flow_growth_rate"], r["flow_growth_rate_ci95"]) + ("" if r["flow_growth_distinguishable"] else " (n.s.)")
        gp = _pm(r["phi_growth_rate"], r["phi_growth_rate_ci95"]) + ("" if r["phi_growth_distinguishable"] else " (n.s.)")
        mb = ("-" if r["mass_balance"] is None else
              f"{'holds' if r['mass_balance'] else 'VIOLATED'} ({100 * r['mass_balance_fraction_within']:.0f} % of heights "
              f"within their interval; max |Δq|/q = {100 * r['mass_balance_max_relative_difference']:.1f} %)")
        lines.append(f"| {r['orifice_diameter_mm']:.2f} | {_pm(r['mass_flow_rate_g_s'], r['mass_flow_rate_ci95_g_s'])} | "
                     f"{sp} | {fsp} | {fr} | {g} | {gp} | {_pm(r['flow_std_top_g_s'], r['flow_std_top_ci95_g_s'])} | {_f(r['flow_max_over_mean'])} ({_f(r['flow_max_over_mean_poisson'])}) | "
                     f"{_pm(r['fano_bottom'], r['fano_bottom_ci95'])} → {_pm(r['fano_top'], r['fano_top_ci95'])} | {_f(r['phi_mean'], '{:.3f}')}, "
                     f"{_f(100 * r['phi_variation'] if r['phi_variation'] is not None else None, '{:.0f}')} %; "
                     f"{_f(100 * r['phi_variation_max'] if r['phi_variation_max'] is not None else None, '{:.0f}')} % | "
                     f"{_f(100 * r['zero_fraction_max'] if r['zero_fraction_max'] is not None else None, '{:.0f}')} % "
                     f"({_f(100 * r['zero_fraction_poisson_at_max'] if r['zero_fraction_poisson_at_max'] is not None else None, '{:.2g}')} %) | {mb} |")
    if trend_rows:
        lines += ["", "Against the flow rate (slope per g/s, 95 %; 'n.s.' = not distinguishable from zero):", ""]
        for t in trend_rows:
            lines.append(f"- {t['quantity']}: " + (f"{_pm(t['slope'], t['slope_ci95'])} per g/s"
                                                   f"{'' if t['distinguishable'] else ' (n.s.)'} over {t['n']} flow rates"
                                                   if t.get("slope") is not None else f"no trend ({t['reason']})"))
    lines += ["", "Cost per case (one core each, two cases at a time):", "",
              "| D_o [mm] | particles | simulated [s] | CPU [s] | particle-steps/s | bytes per simulated s | max overlap / d | free surface min–max [mm] (tube top) | largest wait for re-insertion |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['orifice_diameter_mm']:.2f} | {r['cost_n_particles']} | {_f(r['cost_t_simulated'])} | "
                     f"{_f(r['cost_cpu_seconds'], '{:.0f}')} | {_f(r['cost_particle_steps_per_second'])} | "
                     f"{_f(r['cost_bytes_per_simulated_second'])} | {_f(r['cost_max_overlap_fraction'])} | "
                     f"{_f(r['free_surface_min'] * 1e3 if r['free_surface_min'] is not None else None, '{:.1f}')}–"
                     f"{_f(r['free_surface_max'] * 1e3 if r['free_surface_max'] is not None else None, '{:.1f}')} "
                     f"({L * 1e3:.0f}; {'full' if r['tube_full'] else 'NOT full'}) | {r['cost_max_pending']} particles |")
    lines += ["", "Thesis (section 5.6, Fig. 5.22-5.27; 0.3 m tube, D = 7.747 mm, d = 300 um, 2.6-7.8 g/s):", ""]
    lines += [f"- {k.replace('_', ' ')}: {v}" for k, v in THESIS.items()]
    lines += ["", "Reading the columns: 'n.s.' = the interval includes zero (no trend claimed). max/mean q in brackets: "
              "the median of the largest of as many Poisson counts with the same mean (what counting noise alone "
              "gives at this interval). Fano factor var(n)/mean(n) of the crossing counts: 1 = Poisson, > 1 = "
              "crossings bunch (waves). Mass balance: the paired difference q(z) - q(plate) per height with its "
              "batch-means interval; 'holds' when >= 90 % of heights are within their interval and none is beyond "
              "twice it.", ""]
    return "\n".join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m drivers.waves", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", default=os.path.join(ROOT, "runs", "long_tube"), help="campaign output folder")
    ap.add_argument("--docs", default=os.path.join(ROOT, "docs", "waves"), help="where the compact results go")
    ap.add_argument("--frames", type=int, default=60, help="frames of the movie sequence (0 = none)")
    ap.add_argument("--campaign", default=None, help="run this campaign table first (drivers.campaign run)")
    ap.add_argument("--jobs", type=int, default=2, help="parallel jobs for --campaign")
    a = ap.parse_args(argv)
    if a.frames < 0:
        ap.error(f"--frames: value {a.frames} is negative (allowed: 0 or more)")
    if a.campaign:
        rc = subprocess.call([sys.executable, "-m", "drivers.campaign", "run", a.campaign, "--jobs", str(a.jobs)], cwd=ROOT)
        if rc != 0:
            print(f"[waves] campaign {a.campaign} exited {rc}; analysing what finished", file=sys.stderr)
    if not os.path.isdir(a.runs):
        print(f"[waves] --runs {a.runs!r} is not a folder", file=sys.stderr)
        return 2
    entries = analyse(a.runs)
    if not entries:
        print(f"[waves] no finished run under {a.runs}", file=sys.stderr)
        return 1
    os.makedirs(a.docs, exist_ok=True)
    rows = table_rows(entries)
    for e in entries:
        lab = f"D_o = {e['orifice_diameter'] * 1e3:.2f} mm, W = {e['mass_flow_rate'] * 1e3:.3g} g/s"
        tag = f"do{e['orifice_diameter'] * 1e4:.0f}"
        plots.waves_axial(e["raw"], lab, os.path.join(a.docs, f"axial_{tag}.png"))
        plots.spacetime(e["raw"], lab, os.path.join(a.docs, f"spacetime_{tag}.png"))
        if e["raw"].get("flow_source") == "crossings":
            plots.wave_noise_profiles(e["raw"], lab, os.path.join(a.docs, f"noise_{tag}.png"))
            r = e["raw"]
            cols = dict(z=r["flow_z"], q_mean=r["flow_stats"]["mean"], q_std=r["flow_stats"]["std"],
                        q_min=r["flow_stats"]["min"], q_max=r["flow_stats"]["max"], fano=r["counts"]["fano"],
                        max_over_mean=r["counts"]["max_over_mean"], max_over_mean_poisson=r["counts"]["max_over_mean_poisson"],
                        balance_difference=r["mass_balance"]["difference"],
                        balance_difference_ci95=r["mass_balance"]["difference_ci95"])
            write_csv(os.path.join(a.docs, f"axial_flow_{tag}.csv"), cols)
        p = e["raw"]["phi_stats"]
        va, vc = e["raw"]["axial_velocity_stats"], e["raw"]["centreline_velocity_stats"]
        write_csv(os.path.join(a.docs, f"axial_phi_{tag}.csv"), dict(z=e["raw"]["z"], phi_mean=p["mean"], phi_std=p["std"],
                                                                    phi_min=p["min"], phi_max=p["max"],
                                                                    axial_velocity_mean=va["mean"], axial_velocity_std=va["std"],
                                                                    centreline_velocity_mean=vc["mean"],
                                                                    centreline_velocity_std=vc["std"]))
    if a.frames and entries[-1]["raw"].get("flow_source") == "crossings":
        e = entries[-1]
        folder = os.path.join(a.runs, "frames")
        shutil.rmtree(folder, ignore_errors=True)
        paths = plots.wave_frames(e["raw"], f"D_o = {e['orifice_diameter'] * 1e3:.2f} mm", folder, a.frames)
        shutil.copy(paths[len(paths) // 2], os.path.join(a.docs, "frame_example.png"))
        print(f"[waves] {len(paths)} frames in {folder} (ffmpeg -framerate 15 -i {folder}/frame_%04d.png "
              f"-pix_fmt yuv420p waves.mp4)")
    trend_rows = trends(rows)
    with open(os.path.join(a.docs, "wave_table.json"), "w") as fh:
        json.dump(to_jsonable(dict(rows=rows, trends=trend_rows, thesis=THESIS)), fh, indent=1, allow_nan=False)
    write_csv(os.path.join(a.docs, "wave_table.csv"),
              {k: [r[k] if not isinstance(r[k], (list, dict)) else json.dumps(r[k]) for r in rows] for k in rows[0]})
    md = markdown(rows, entries, trend_rows)
    with open(os.path.join(a.docs, "wave_table.md"), "w") as fh:
        fh.write(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())

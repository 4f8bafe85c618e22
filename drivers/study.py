"""Speed against accuracy: one-factor-at-a-time study of the discharge scene.

    /usr/bin/python3 -m drivers.study [--out runs/study] [--jobs 2] [--analyse-only] [--docs docs]

Takes the ``study`` preset as the converged reference (run with three seeds to measure the
seed-to-seed noise), varies one factor at a time (Young's modulus, time-step safety factor,
particle scale D/d with the orifice scaled alike, tube length vs the Janssen length, facet
resolution, rolling friction and restitution on/off, the contact law, the collider's Verlet
distance and the thread count), runs every case through ``yade-batch`` (2 jobs in parallel)
and measures for each case

* cost: CPU seconds per simulated second, and CPU seconds to reach a flow-rate 95 %
  half-width of 3 % (from the measured interval, which shrinks as 1/sqrt(time));
* accuracy against the reference: mass flow rate, packing fraction, slip and centre velocity
  at the measuring plane, saturated wall normal stress, maximum overlap;
* the run's status from the scene's guards (a failing run must say so, never give garbage).

It writes ``study.csv`` (one row per case), ``study.json`` (reference, noise, stability
limits, conclusions) and the Pareto chart ``study_pareto.png`` (error vs cost, one marker per
factor, failed cases drawn distinctly), and copies them to ``--docs``.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
from typing import Dict, List, Optional

import numpy as np

from drivers.batch import publish, run_batch
from tubeflow import params as P
from tubeflow.runfiles import orifice_run_name, write_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "yade_scripts", "tube_discharge.py")
OK_STATUSES = ("ok",)


def cases() -> List[Dict[str, object]]:
    """The case list: (factor, value, overrides). The reference is the ``study`` preset."""
    ref = P.resolve("study")
    out: List[Dict[str, object]] = []

    def add(factor, value, threads=1, **over):
        out.append(dict(factor=factor, value=value, overrides=over, threads=threads))

    # the numerical choices first (issue 10 section 2), the costliest first so that two
    # yade-batch jobs finish together
    add("young_modulus", 2e7, young_modulus=2e7)
    for seed in (1, 2, 3):
        add("reference", seed, seed=seed)
    add("dt_safety", 0.125, dt_safety=0.125)
    add("young_modulus", 6e6, young_modulus=6e6)
    for n in (96, 48, 12):
        add("facets_per_circle", n, facets_per_circle=n)
    for e in (6e5, 2e5):
        add("young_modulus", e, young_modulus=e)
    for f in (0.5, 1.0):
        add("dt_safety", f, dt_safety=f)
    for seed in (4, 5):      # five seeds: the seed effect's upper bound (stats.pooled_replicates) tightens
        add("reference", seed, seed=seed)
    D, do = ref["tube_diameter"], ref["orifice_diameters"][0]
    for ratio in (4.0, 6.0, 10.0):
        d = D / ratio
        # D and D_o stay fixed, so D_o/d scales with D/d ("the orifice scaled the same way")
        # D_o/d < 3 (ratio 4) is expected to clog: allowed explicitly (issue 13's input checks)
        small = dict(allow_small_orifice=True) if do < 3 * d else {}
        add("tube_to_particle_ratio", ratio, particle_diameter=d, orifice_diameters=[do], **small)
    for lrel in (1.0, 3.0, 5.0):       # the reference is 2 D
        add("tube_length_over_diameter", lrel, tube_length=lrel * D, wall_segments=max(2, int(round(3 * lrel))))
    add("rolling_friction", 0.0, rolling_friction_pp=0.0, rolling_friction_pw=0.0)
    add("restitution", 0.9, restitution_pp=0.9, restitution_pw=0.9, tangential_restitution_pp=0.9,
        tangential_restitution_pw=0.9)
    add("restitution", 0.3, restitution_pp=0.3, restitution_pw=0.3, tangential_restitution_pp=0.3,
        tangential_restitution_pw=0.3)
    add("contact_law", "linear", contact_law="linear")
    for v in (0.03, 0.3):
        add("verlet_distance_fraction", v, verlet_distance_fraction=v)
    # the thread count is measured by the benchmark (./run_all.sh bench): a 2-thread job next to
    # other jobs on a 2-core machine only measures contention
    for k, c in enumerate(out):
        c["name"] = f"c{k:02d}_{c['factor']}_{c['value']}"
    return out


# ---------------------------------------------------------------------------------------------
def write_table(case_list: List[Dict[str, object]], out_dir: str, path: str) -> None:
    """A yade-batch table: every case a line; columns a case does not vary carry the preset's
    value (yade-batch's '*' would hand strings to eval unquoted)."""
    ref = P.resolve("study")
    keys = sorted({k for c in case_list for k in c["overrides"]})
    cols = ["description", "!THREADS", "preset", "out", "stage"] + keys
    with open(path, "w") as fh:
        fh.write(" ".join(cols) + "\n")
        for c in case_list:
            row = [c["name"], str(c["threads"]), "'study'",
                   repr(os.path.join(out_dir, c["name"])), "'all'"]
            for k in keys:
                v = c["overrides"].get(k, ref[k])
                row.append(repr(v).replace(" ", ""))
            fh.write(" ".join(row) + "\n")


# ---------------------------------------------------------------------------------------------
def measure(run_dir: str) -> Dict[str, float]:
    """Accuracy metrics of one discharge run folder, computed by :mod:`postproc` (the same
    functions, window and estimators the report uses): flow rate, tube packing fraction, the
    Gaussian profile's centre and slip velocities, the saturated wall normal stress, each with
    its 95 % interval, plus the run's cost from its summary."""
    from postproc.report import run_record
    s = json.load(open(os.path.join(run_dir, "summary.json")))
    m: Dict[str, float] = dict(mass_flow_rate=s.get("mass_flow_rate"), mass_flow_rate_ci95=s.get("mass_flow_rate_ci95"),
                               max_overlap_fraction=s.get("max_overlap_fraction"),
                               cpu_seconds_per_simulated_second=s.get("cpu_seconds_per_simulated_second"),
                               particle_steps_per_second=s.get("particle_steps_per_second"), dt=s.get("dt"),
                               n_particles=s.get("n_inserted"), status=s["status"], stop_reason=s.get("stop_reason"),
                               t_simulated=s.get("t_simulated"), message=s.get("message", ""))
    if s["status"] != "ok" or not s.get("steady_window"):
        return m
    rec = run_record(run_dir, ("flowrate", "tube_packing", "velocity", "walls"))
    vel = rec.get("velocity") or {}
    m.update(mass_flow_rate=rec.get("mass_flow_rate"), mass_flow_rate_ci95=rec.get("mass_flow_rate_ci95"),
             packing_fraction=rec.get("packing_fraction"), packing_fraction_ci95=rec.get("packing_fraction_ci95"),
             centre_velocity=vel.get("centre_velocity"), centre_velocity_ci95=vel.get("centre_velocity_ci95"),
             slip_velocity=vel.get("slip_velocity"), slip_velocity_ci95=vel.get("slip_velocity_ci95"),
             wall_normal_stress=rec.get("saturated_pressure"),
             wall_normal_stress_ci95=rec.get("saturated_pressure_ci95"))
    return m


METRICS = ("mass_flow_rate", "packing_fraction", "centre_velocity", "slip_velocity", "wall_normal_stress")


def analyse(out_dir: str, case_list: List[Dict[str, object]]) -> Dict[str, object]:
    rows = []
    for c in case_list:
        run = os.path.join(out_dir, c["name"], orifice_run_name(P.resolve("study", c["overrides"])["orifice_diameters"][0]))
        fill_s = os.path.join(out_dir, c["name"], "fill", "summary.json")
        row = dict(name=c["name"], factor=c["factor"], value=c["value"])
        if os.path.exists(os.path.join(run, "summary.json")):
            row.update(measure(run))
        elif os.path.exists(fill_s):
            fs = json.load(open(fill_s))
            row.update(status=fs["status"] if fs["status"] != "ok" else "no_discharge", message=fs.get("message", ""),
                       max_overlap_fraction=fs.get("max_overlap_fraction"), dt=fs.get("dt"), n_particles=fs.get("n_inserted"))
        else:
            row.update(status="no_output", message="the job wrote nothing (see its log)")
        if os.path.exists(fill_s):
            fs = json.load(open(fill_s))
            row["fill_cpu_seconds"] = fs.get("wall_seconds")
        rows.append(row)
    refs = [r for r in rows if r["factor"] == "reference" and r.get("status") == "ok"]
    reference, noise = {}, {}
    for k in METRICS:
        vals = [r[k] for r in refs if r.get(k) is not None and not (isinstance(r[k], float) and math.isnan(r[k]))]
        if vals:
            reference[k] = float(np.mean(vals))
            noise[k] = float(np.std(vals, ddof=1)) / abs(reference[k]) if len(vals) > 1 and reference[k] else float("nan")
    for r in rows:
        worst = 0.0
        for k in METRICS:
            if r.get(k) is not None and k in reference and not (isinstance(r[k], float) and math.isnan(r[k])):
                r[f"error_{k}"] = (r[k] - reference[k]) / reference[k]
                worst = max(worst, abs(r[f"error_{k}"]))
        r["max_relative_error"] = worst if r.get("status") == "ok" else None
        ci, w = r.get("mass_flow_rate_ci95"), r.get("mass_flow_rate")
        cps = r.get("cpu_seconds_per_simulated_second")
        if r.get("status") == "ok" and ci and w and cps:
            window = r.get("t_simulated") or 0.0
            r["cpu_seconds_to_3pct"] = cps * window * (ci / (0.03 * w)) ** 2
        within = [abs(r.get(f"error_{k}", 0.0)) <= max(2.0 * noise.get(k, 0.0), 0.03) for k in ("mass_flow_rate",)]
        r["flow_rate_within_3pct_or_noise"] = bool(all(within)) if r.get("status") == "ok" else False
    limits = stability_limits(rows, reference)
    return dict(rows=rows, reference=reference, noise=noise, limits=limits)


def stability_limits(rows: List[Dict[str, object]], reference: Dict[str, float]) -> Dict[str, object]:
    def of(factor):
        return sorted([r for r in rows if r["factor"] == factor], key=lambda r: float(r["value"]))
    out: Dict[str, object] = {}
    dts = of("dt_safety")
    bad = [r for r in dts if r.get("status") != "ok" or not r.get("flow_rate_within_3pct_or_noise")]
    out["dt_safety_first_failure"] = (dict(value=bad[0]["value"], status=bad[0].get("status"),
                                           message=bad[0].get("message")) if bad else None)
    es = of("young_modulus")
    soft_bad = [r for r in es if r.get("status") != "ok" or (r.get("max_overlap_fraction") or 0) > 0.01
                or not r.get("flow_rate_within_3pct_or_noise")]
    out["young_modulus_failures"] = [dict(value=r["value"], status=r.get("status"),
                                          max_overlap_fraction=r.get("max_overlap_fraction"),
                                          error_mass_flow_rate=r.get("error_mass_flow_rate")) for r in soft_bad]
    sc = of("tube_to_particle_ratio")
    out["scale_clogged"] = [dict(value=r["value"], status=r.get("status")) for r in sc if r.get("status") == "clogged"]
    # a run that reports ok but is far off the reference would be silent garbage
    out["silent_garbage"] = [r["name"] for r in rows if r.get("status") == "ok" and r["factor"] in ("dt_safety",)
                             and abs(r.get("error_mass_flow_rate", 0.0)) > 0.25]
    return out


def cost_only(out_dir: str) -> List[Dict[str, object]]:
    """Stiff particles (1 GPa and the thesis' 75.8 GPa) are too costly to run here: measure
    their cost from the scene's --dry-run (dt from eq. 18-20 and a timed sample of a dense bed)."""
    rows = []
    for e in (1e9, 75.8e9):
        path = os.path.join(out_dir, f"cost_only_E{e:.3g}.json")
        if not os.path.exists(path):
            cmd = [shutil.which("yade") or "/usr/bin/yade", "-n", "-x", SCENE, "--preset", "study", "--dry-run",
                   "--set", f"young_modulus={e!r}"]
            proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
            if proc.returncode != 0:
                rows.append(dict(name=f"cost_only_E{e:.3g}", factor="young_modulus_cost_only", value=e,
                                 status="error", message=proc.stderr[-300:]))
                continue
            text = proc.stdout[proc.stdout.index("{"):proc.stdout.rindex("}") + 1]
            with open(path, "w") as fh:
                fh.write(text)
        info = json.load(open(path))
        n = info["n_particles_estimate"]
        cps = n / info["particle_steps_per_second"] / info["dt"]
        rows.append(dict(name=f"cost_only_E{e:.3g}", factor="young_modulus_cost_only", value=e, status="cost_only",
                         dt=info["dt"], n_particles=n, particle_steps_per_second=info["particle_steps_per_second"],
                         cpu_seconds_per_simulated_second=cps,
                         message="dry-run timing only (dense lattice sample); no accuracy measured"))
    return rows


def write_outputs(result: Dict[str, object], out_dir: str, docs: Optional[str]) -> None:
    rows = result["rows"]
    cols = ["name", "factor", "value", "status", "stop_reason", "n_particles", "dt", "t_simulated",
            "particle_steps_per_second", "cpu_seconds_per_simulated_second", "cpu_seconds_to_3pct",
            "fill_cpu_seconds", "mass_flow_rate", "mass_flow_rate_ci95", "packing_fraction", "centre_velocity",
            "slip_velocity", "wall_normal_stress", "max_overlap_fraction"] + \
        [f"{k}_ci95" for k in METRICS if k != "mass_flow_rate"] + \
        [f"error_{k}" for k in METRICS] + ["max_relative_error", "flow_rate_within_3pct_or_noise", "message"]
    csv_path = os.path.join(out_dir, "study.csv")
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r.get(k), float) else r.get(k, "")) for k in cols})
    write_json(os.path.join(out_dir, "study.json"), {k: v for k, v in result.items()})
    pareto(rows, os.path.join(out_dir, "study_pareto.png"))
    publish(out_dir, docs, ("study.csv", "study.json", "study_pareto.png"))


def pareto(rows: List[Dict[str, object]], path: str) -> None:
    """Error vs cost, one marker per factor; failed cases listed beside the chart with their status."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    factors = sorted({r["factor"] for r in rows if r.get("status") == "ok"})
    markers = "osD^v<>ph*XP"
    fig, (ax, side) = plt.subplots(1, 2, figsize=(12, 5.5), gridspec_kw=dict(width_ratios=[2.4, 1.6]))
    for k, fac in enumerate(factors):
        ok = [r for r in rows if r["factor"] == fac and r.get("status") == "ok" and r.get("cpu_seconds_to_3pct")]
        if not ok:
            continue
        x = [r["cpu_seconds_to_3pct"] for r in ok]
        y = [100 * abs(r.get("error_mass_flow_rate", 0.0)) for r in ok]
        ax.scatter(x, y, marker=markers[k % len(markers)], label=fac, s=45)
        for r, xi, yi in zip(ok, x, y):
            ax.annotate(f"{r['value']:g}" if isinstance(r["value"], (int, float)) else str(r["value"]), (xi, yi),
                        fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.axhline(3.0, color="grey", ls="--", lw=0.8, label="3 %")
    ax.set_xscale("log")
    ax.set_xlabel("CPU seconds to a ±3 % flow-rate interval (one core)")
    ax.set_ylabel("|flow-rate error| vs the 3-seed reference (%)")
    ax.set_title("speed vs accuracy, one factor at a time")
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    side.axis("off")
    failed = [r for r in rows if r.get("status") not in ("ok", "cost_only")]
    lines = ["failed runs (status from the guards):"] + \
        [f"  x {r['factor']} = {r['value']:g}: {r.get('status')}" if isinstance(r["value"], (int, float))
         else f"  x {r['factor']} = {r['value']}: {r.get('status')}" for r in failed]
    costly = [r for r in rows if r.get("status") == "cost_only"]
    if costly:
        lines += ["", "cost only (dry run, CPU s per simulated s):"] + \
            [f"  E = {r['value']:.3g} Pa: {r['cpu_seconds_per_simulated_second']:.3g}" for r in costly]
    side.text(0.0, 1.0, "\n".join(lines), va="top", ha="left", fontsize=7.5, color="darkred", family="monospace",
              transform=side.transAxes)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m drivers.study", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "study"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--analyse-only", action="store_true", help="only analyse existing case folders")
    ap.add_argument("--docs", default=os.path.join(ROOT, "docs"), help="copy study.csv/json/png here ('' = no)")
    ap.add_argument("--only", default="", help="comma-separated factors to run (default: all)")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    out = os.path.abspath(args.out)
    case_list = cases()
    if args.only:
        keep = set(args.only.split(",")) | {"reference"}
        case_list = [c for c in case_list if c["factor"] in keep]
    if not args.analyse_only:
        todo = [c for c in case_list if not os.path.exists(os.path.join(out, c["name"], "summary.json"))
                and not os.path.exists(os.path.join(out, c["name"], "fill", "summary.json"))]
        if todo:
            table = os.path.join(out, "study.table")
            write_table(todo, out, table)
            print(f"[study] running {len(todo)} case(s) with yade-batch -j {args.jobs} (logs in {out})", flush=True)
            run_batch(table, out, args.jobs)
    result = analyse(out, case_list)
    result["rows"].extend(cost_only(out))
    write_outputs(result, out, args.docs or None)
    for r in result["rows"]:
        err = r.get("error_mass_flow_rate")
        print(f"[study] {r['name']:<40s} {r.get('status', ''):<18s} "
              f"W err {100 * err:+6.1f} %  " if err is not None else f"[study] {r['name']:<40s} {r.get('status', ''):<18s} ", end="")
        print(f"cost {r.get('cpu_seconds_per_simulated_second') or float('nan'):8.1f} CPU s/s  "
              f"to3% {r.get('cpu_seconds_to_3pct') or float('nan'):8.1f} s  overlap {r.get('max_overlap_fraction') or float('nan'):.4f}")
    print(f"[study] limits: {json.dumps(result['limits'])}")
    print(f"[study] wrote {out}/study.csv, study.json, study_pareto.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())

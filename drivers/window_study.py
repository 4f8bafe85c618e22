"""How long a recirculating run must measure for an honest flow-rate interval.

How long must a recirculating run measure for its flow-rate interval to be honest? One long
run per orifice, no stopping rule, cut into segments (a driver, plain Python).

    /usr/bin/python3 -m drivers.window_study [--preset quick] [--orifices 0.0055] [--time 12]
        [--segments 0.25,0.5,1,2,3] [--out runs/window_study] [--jobs 2] [--docs docs] [--analyse-only]

Each orifice is one fill + one recirculating discharge of ``--time`` simulated seconds with
``target_ci95_fraction = 0`` (no interval stop; warm-up as the preset sets it). The record
after the warm-up is cut into segments of each ``--segments`` length, each estimated with the
package's flow-rate estimator; :func:`postproc.window_study.window_study` gives, per length, the
dispersion ratio R = sd(segment rates) / rms(segment sigmas) with its 95 % interval, the
leave-one-out coverage and the relative half-width, and the shortest honest window (R
consistent with 1 there and at every longer length), also in turnovers of the inventory.
Writes ``window_study.json`` / ``.md`` (copied to ``--docs``). Finished runs are reused.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Dict, List

from drivers.batch import publish, run_batch
from tubeflow.core import cli, params as P
from tubeflow.core import runlock  # noqa: E402
from tubeflow.core.runfiles import orifice_run_name, write_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def case_dir(out: str, orifice: float) -> str:
    return os.path.join(out, f"do_{orifice * 1e3:g}mm")


def write_table(path: str, out: str, preset: str, orifices: List[float], time_max: float) -> None:
    cols = ["description", "preset", "out", "stage", "orifice_diameters", "target_ci95_fraction",
            "discharge_time_max", "snapshot_interval"]
    with open(path, "w") as fh:
        fh.write(" ".join(cols) + "\n")
        for do in orifices:
            fh.write(" ".join([f"do_{do * 1e3:g}mm", repr(preset), repr(case_dir(out, do)), "'all'", f"[{do!r}]",
                               "0.0", repr(time_max), "0.5"]) + "\n")


def analyse(out: str, orifices: List[float], segments: List[float]) -> Dict[str, object]:
    from postproc.io import load_run
    from postproc.window_study import window_study
    rows = []
    for do in orifices:
        run_dir = os.path.join(case_dir(out, do), orifice_run_name(do))
        row: Dict[str, object] = dict(orifice_diameter=do, run_dir=run_dir)
        spath = os.path.join(run_dir, "summary.json")
        if not os.path.exists(spath):
            rows.append(dict(row, status="no_output"))
            continue
        s = json.load(open(spath))
        row.update(status=s["status"], t_simulated=s["t_simulated"], cpu_seconds=s.get("cpu_seconds"),
                   n_particles=s["n_inserted"])
        if s["status"] != "ok":
            rows.append(row)
            continue
        run = load_run(run_dir)
        smp = run.samples
        oc = smp.read("orifice_crossings", ["time", "mass"])
        ts = smp.read("system_samples", ["time"])["time"]
        t0 = smp.provenance.get("estimate_start_time") or float(ts.min())
        t1 = float(ts.max())
        inventory = s["n_inserted"] * smp.density * 3.141592653589793 * smp.particle_diameter ** 3 / 6.0
        res = window_study(oc["time"], oc["mass"], float(t0), t1, segments, inventory_mass=inventory)
        row.update(res, measured_from=float(t0), inventory_mass=inventory)
        rows.append(row)
    return dict(rows=rows, segments=segments)


def markdown(res: Dict[str, object]) -> str:
    lines = ["# Minimum honest measuring window (long recirculating runs, no stopping rule)", "",
             "R = sd(segment rates) / rms(segment sigmas): 1 when the segments' intervals describe their "
             "scatter; > 1 when a slower fluctuation is missing from them (postproc.window_study).", ""]
    for r in res["rows"]:
        lines.append(f"## D_o = {r['orifice_diameter'] * 1e3:g} mm: {r.get('status')}")
        if "rows" not in r:
            lines.append("")
            continue
        lines += [f"Record {r['measured_from']:.2f}–{r['t_end']:.2f} s after the warm-up, long-run W = "
                  f"{r['long_run_rate'] * 1e3:.4g} g/s, {r['n_particles']} particles, CPU "
                  f"{'–' if r.get('cpu_seconds') is None else format(r['cpu_seconds'], '.0f')} s.", "",
                  "| segment (s) | turnovers | segments | R | R 95 % | consistent | leave-one-out coverage | "
                  "half-width / W |", "|---|---|---|---|---|---|---|---|"]
        for q in r["rows"]:
            lo, hi = q["dispersion_ratio_ci95"]
            lines.append(f"| {q['segment_length']:g} | {q.get('turnovers', float('nan')):.2f} | {q['n_segments']} | "
                         f"{q['dispersion_ratio']:.2f} | {lo:.2f}–{hi:.2f} | {'yes' if q['consistent'] else 'no'} | "
                         f"{q['coverage']:.2f} | {q['relative_half_width'] * 100:.1f} % |")
        rec = r.get("recommended_min_window")
        lines += ["", "Shortest honest window: " + (f"**{rec:g} s** ({r.get('recommended_min_turnovers', 0):.2f} turnovers)"
                                                  if rec is not None else "none of the tested lengths") + ".", ""]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m drivers.window_study", description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--orifices", default="0.0055", help="comma-separated orifice diameters (m)")
    ap.add_argument("--time", type=float, default=12.0, help="simulated discharge time per run (s)")
    ap.add_argument("--segments", default="0.25,0.5,1,2,3", help="segment lengths (s)")
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "window_study"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--docs", default=os.path.join(ROOT, "docs"))
    ap.add_argument("--analyse-only", action="store_true")
    a = ap.parse_args(argv)
    # one run per output folder (tubeflow.core.runlock): a second window_study on it refuses at once
    return runlock.run_holding(a.out, "drivers.window_study", lambda: _run(a), "window_study")


def _run(a) -> int:
    """The window study with its arguments parsed (under the output folder's lock)."""
    try:
        orifices = cli.number_list(a.orifices, "--orifices", positive=True)
        segments = sorted(cli.number_list(a.segments, "--segments"))
    except P.ParameterError as exc:
        print(f"window_study: error: {exc}", file=sys.stderr)
        return 2
    if min(segments) <= 0 or not a.time > 0:
        print(f"window_study: error: --segments and --time must be > 0 (got {a.segments!r}, {a.time!r})",
              file=sys.stderr)
        return 2
    P.resolve(a.preset, dict(orifice_diameters=orifices))          # bad preset / orifice: ParameterError before any run
    out = os.path.abspath(a.out)
    os.makedirs(out, exist_ok=True)
    todo = [d for d in orifices if not os.path.exists(os.path.join(case_dir(out, d), orifice_run_name(d), "summary.json"))]
    if todo and not a.analyse_only:
        table = os.path.join(out, "window_study.table")
        write_table(table, out, a.preset, todo, a.time)
        run_batch(table, out, a.jobs)      # yade-batch exits 0 even when jobs fail: checked below
    res = analyse(out, orifices, segments)
    write_json(os.path.join(out, "window_study.json"), res)
    with open(os.path.join(out, "window_study.md"), "w") as fh:
        fh.write(markdown(res))
    publish(out, a.docs, ("window_study.json", "window_study.md"))
    print(markdown(res))
    failed = [r for r in res["rows"] if r.get("status") != "ok"]
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

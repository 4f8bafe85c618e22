"""Flow rate of an inclined tube against the vertical tube's, at one orifice.

A driver, plain Python.

    /usr/bin/python3 -m drivers.inclination [--preset quick] [--orifice 0.005] [--angles 0,30,45]
        [--out runs/inclination] [--docs docs] [--set key=value ...]

The quick preset is the thesis' inclined-tube experiment as the scene can build it: a straight
tube fed at its top (``reservoir='tube'``, recirculating feed, no funnel); the scene rotates
gravity by ``tube_inclination`` about x and keeps the walls along z, so the tube axis is z and
the orifice plate stays perpendicular to it (a funnel would tilt with the tube: refused by
:func:`tubeflow.core.params.validate_cross`). ``tube_inclination`` is a fill parameter (the bed
settles under the rotated gravity), so every angle is its own fill + one recirculating
discharge (stopping on the preset's interval target), run one after the other, one thread
each (``yade -n -j1``). Finished angles are reused (their ``summary.json`` exists with status
``ok``).

The flow rate and its 95 % interval come from :func:`postproc.report.run_record` (the report's
numbers). For each angle the difference to the vertical tube, W(a) - W(0), is reported with
the 95 % half-width sqrt(ci_a^2 + ci_0^2) (independent runs), the ratio W(a)/W(0) with its
interval by the delta method, and beside it sqrt(cos a), what a flow rate set by the axial
component of gravity alone (Beverloo's sqrt(g)) would give. Writes ``inclination.json`` and
``inclination.md`` into ``--out`` and copies them to ``--docs``.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import shlex
import shutil
import sys
import time
from typing import Dict, List

from tubeflow.core import launch  # noqa: E402
from tubeflow.core import runlock  # noqa: E402
from tubeflow.core import cli, params as P
from tubeflow.core.runfiles import orifice_run_name, write_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "yade_scripts", "tube_discharge.py")


def case_name(angle: float) -> str:
    return f"incl_{angle:g}deg"


def _summary(path: str):
    try:
        with open(path) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


def run_angle(out: str, preset: str, orifice: float, angle: float, sets: List[str], log_dir: str) -> Dict:
    """One fill + one discharge at ``angle``; returns the discharge's summary (reused if done)."""
    case = os.path.join(out, case_name(angle))
    summ = os.path.join(case, orifice_run_name(orifice), "summary.json")
    s = _summary(summ)
    if s and s.get("status") == "ok":
        print(f"{case_name(angle)}: reused {summ}", flush=True)
        return s
    cmd = launch.scene_command(SCENE, ["--preset", preset, "--set", f"orifice_diameters=[{orifice!r}]",
                                       "--set", f"tube_inclination={angle!r}", *[x for kv in sets for x in ("--set", kv)],
                                       "--out", case, "--overwrite"])
    log = os.path.join(log_dir, case_name(angle) + ".log")
    t = time.time()
    rc = launch.run(cmd, log=log).returncode
    s = _summary(summ)
    print(f"{case_name(angle)}: exit {rc}, status {s.get('status') if s else None}, {time.time() - t:.0f} s wall "
          f"(log {log})", flush=True)
    return s or dict(status=f"failed (exit {rc})", message=f"see {log}")


def slab_packing(run_dir: str, window, tube_length: float) -> Dict[str, object]:
    """Solid fraction per axial slab over the steady window: is the tube still full at its top
    when the free surface tilts (inclined gravity, walls along z)?"""
    import h5py
    import numpy as np
    with h5py.File(os.path.join(run_dir, "samples.h5"), "r", swmr=True) as f:
        g = f["geometry"]
        lo, hi, vol = g["slab_z_lower"][:], g["slab_z_upper"][:], g["slab_volume"][:]
        t = f["slab_samples/time"][:]
        sv = f["slab_samples/solid_volume"][:]
    sel = (t >= window[0]) & (t <= window[1])
    phi = sv[sel].mean(axis=0) / vol
    tube = hi <= tube_length + 1e-12
    return dict(slab_z_lower=lo.tolist(), slab_z_upper=hi.tolist(), slab_solid_fraction=phi.tolist(),
                tube_top_slab_solid_fraction=float(phi[tube][-1]),
                tube_solid_fraction_min=float(phi[tube].min()), tube_solid_fraction_max=float(phi[tube].max()))


def analyse(out: str, orifice: float, angles: List[float]) -> Dict[str, object]:
    from postproc.report import run_record
    rows = []
    for a in angles:
        run_dir = os.path.join(out, case_name(a), orifice_run_name(orifice))
        s = _summary(os.path.join(run_dir, "summary.json")) or {}
        row: Dict[str, object] = dict(inclination_deg=a, run_dir=os.path.relpath(run_dir, ROOT),
                                      status=s.get("status", "missing"))
        if s.get("status") == "ok":
            rec = run_record(run_dir, ("flowrate", "tube_packing"))
            row.update(mass_flow_rate=rec["mass_flow_rate"], mass_flow_rate_ci95=rec["mass_flow_rate_ci95"],
                       mass_flow_rate_dof=rec["mass_flow_rate_dof"], steady_window=rec["steady_window"],
                       n_crossings_in_window=rec["n_crossings_in_window"], packing_fraction=rec["packing_fraction"],
                       t_simulated=s["t_simulated"], stop_reason=s["stop_reason"], n_inserted=s["n_inserted"],
                       n_reinserted=s.get("n_reinserted"), max_pending=s.get("max_pending"),
                       reinsertion_height=s.get("reinsertion_height"), wall_seconds=s["wall_seconds"],
                       conservation_exact=(s["n_remaining"] - s.get("n_pending", 0) + s["n_discharged"]
                                           - s.get("n_reinserted", 0) == s["n_inserted"]),
                       sqrt_cos=math.sqrt(math.cos(math.radians(a))))
            row.update(slab_packing(run_dir, rec["steady_window"], s["parameters"]["tube_length"]))
        rows.append(row)
    ref = next((r for r in rows if r["inclination_deg"] == 0.0 and r.get("mass_flow_rate")), None)
    for r in rows:
        if ref is None or not r.get("mass_flow_rate"):
            continue
        w0, c0, w, c = ref["mass_flow_rate"], ref["mass_flow_rate_ci95"], r["mass_flow_rate"], r["mass_flow_rate_ci95"]
        diff_ci = math.hypot(c, c0)
        ratio = w / w0
        r.update(difference_to_vertical=w - w0, difference_to_vertical_ci95=diff_ci,
                 difference_distinguishable=abs(w - w0) > diff_ci,
                 ratio_to_vertical=ratio, ratio_to_vertical_ci95=ratio * math.hypot(c / w, c0 / w0))
    return dict(rows=rows, reference_inclination_deg=0.0 if ref else None)


def write_outputs(res: Dict[str, object], out: str, docs: str) -> None:
    write_json(os.path.join(out, "inclination.json"), res)
    lines = [
        "# Flow rate of an inclined tube",
        "",
        f"Generated by `{res['command']}` on {res['generated']} (git {res['git_commit']}).",
        "",
        f"Preset `{res['preset']}` (straight tube D = {res['tube_diameter'] * 1e3:g} mm, L = "
        f"{res['tube_length'] * 1e3:g} mm under a {res['reservoir_height'] * 1e3:g} mm straight head, "
        f"d = {res['particle_diameter'] * 1e3:g} mm, recirculating feed), orifice D_o = "
        f"{res['orifice_diameter'] * 1e3:g} mm, one fill + one discharge per inclination (gravity rotated "
        "about x, walls along z: the orifice plate stays perpendicular to the tube axis), each run stopping on "
        f"the preset's interval target ({res['target_ci95_fraction']:.0%}) after "
        f"{res['warmup_turnovers']:g} turnover(s) of warm-up. W from the report (`postproc.report.run_record`), "
        "± = two-sided 95 % interval; the difference to the vertical tube has the half-width "
        "sqrt(ci_a² + ci_0²) (independent runs).",
        "",
        "| inclination | status | W (g/s) | W − W(0°) (g/s) | W / W(0°) | √cos a | crossings in window | t (s) | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        if r.get("mass_flow_rate") is None:
            lines.append(f"| {r['inclination_deg']:g}° | {r['status']} | – | – | – | – | – | – | – |")
            continue
        diff = (f"{r['difference_to_vertical'] * 1e3:+.3f} ± {r['difference_to_vertical_ci95'] * 1e3:.3f}"
                + (" (distinguishable)" if r["difference_distinguishable"] else " (not distinguishable)")
                if "difference_to_vertical" in r and r["inclination_deg"] != 0 else "–")
        ratio = (f"{r['ratio_to_vertical']:.3f} ± {r['ratio_to_vertical_ci95']:.3f}"
                 if "ratio_to_vertical" in r and r["inclination_deg"] != 0 else "1")
        lines.append(f"| {r['inclination_deg']:g}° | {r['status']} ({r['stop_reason']}) | "
                     f"{r['mass_flow_rate'] * 1e3:.3f} ± {r['mass_flow_rate_ci95'] * 1e3:.3f} | {diff} | {ratio} | "
                     f"{r['sqrt_cos']:.3f} | {r['n_crossings_in_window']} | {r['t_simulated']:.2f} | "
                     f"{r['wall_seconds']:.0f} |")
    lines += ["", "Solid fraction of the axial slabs over the steady window (the tube stays full at its top when "
              "the free surface tilts?): " + "; ".join(
                  f"{r['inclination_deg']:g}°: tube slabs {r['tube_solid_fraction_min']:.3f}–"
                  f"{r['tube_solid_fraction_max']:.3f}, top tube slab {r['tube_top_slab_solid_fraction']:.3f}"
                  for r in res["rows"] if "tube_solid_fraction_min" in r) + "."]
    lines += ["", "Conservation was exact in every run listed ok: "
              + ", ".join(f"{r['inclination_deg']:g}°: {r.get('conservation_exact')}" for r in res["rows"]) + ".",
              "", "√cos a is what a flow rate set by the axial component of gravity alone would give (Beverloo's "
              "√g with g cos a); the lateral component g sin a also pushes the bed against the lower wall, so it "
              "is a comparison, not a prediction.", ""]
    if res.get("notes"):
        lines += ["Notes:", ""] + [f"- {n}" for n in res["notes"]] + [""]
    with open(os.path.join(out, "inclination.md"), "w") as fh:
        fh.write("\n".join(lines))
    if docs:
        os.makedirs(docs, exist_ok=True)
        for name in ("inclination.json", "inclination.md"):
            shutil.copyfile(os.path.join(out, name), os.path.join(docs, name))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--orifice", type=float, default=0.005, help="orifice diameter (m)")
    ap.add_argument("--angles", default="0,30,45", help="inclinations in degrees (0 first: the reference)")
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "inclination"))
    ap.add_argument("--docs", default=os.path.join(ROOT, "docs"), help="copy inclination.json/.md here ('' = no)")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="extra key=value for every run")
    ap.add_argument("--analyse-only", action="store_true", help="no runs: analyse what --out holds")
    ap.add_argument("--note", dest="notes", action="append", default=[], help="a note for the .md (repeatable)")
    a = ap.parse_args(argv)
    # one run per output folder (tubeflow.core.runlock): a second inclination on it refuses at once
    return runlock.run_holding(a.out, "drivers.inclination", lambda: _run(a), "inclination")


def _run(a) -> int:
    """The inclination with its arguments parsed (under the output folder's lock)."""
    try:
        angles = cli.number_list(a.angles, "--angles")
        over = P.parse_assignments(a.sets)
        for ang in angles:       # every case is checked before anything runs (exit 2)
            P.resolve(a.preset, dict(over, tube_inclination=ang, orifice_diameters=[a.orifice]))
    except P.ParameterError as exc:
        sys.stderr.write(f"{exc}\n")
        return 2
    os.makedirs(a.out, exist_ok=True)
    if not a.analyse_only:
        for ang in angles:
            run_angle(a.out, a.preset, a.orifice, ang, a.sets, os.path.join(a.out, "logs"))
    p = P.resolve(a.preset, dict(over, orifice_diameters=[a.orifice]))
    res = analyse(a.out, a.orifice, angles)
    from tubeflow.core.provenance import git_commit
    args = list(argv if argv is not None else sys.argv[1:])
    shown = [x for i, x in enumerate(args) if x != "--note" and (i == 0 or args[i - 1] != "--note")]
    res.update(command="python3 -m drivers.inclination " + shlex.join(shown) + (" --note ..." if a.notes else ""),
               generated=datetime.datetime.utcnow().strftime("%Y-%m-%dT%H:%M:%SZ"), git_commit=git_commit(ROOT),
               preset=a.preset, orifice_diameter=a.orifice, angles_deg=angles, extra_parameters=over,
               tube_diameter=p["tube_diameter"], tube_length=p["tube_length"],
               reservoir_height=p["reservoir_height"] or p["tube_diameter"], particle_diameter=p["particle_diameter"],
               target_ci95_fraction=p["target_ci95_fraction"], warmup_turnovers=p["warmup_turnovers"], notes=list(a.notes))
    write_outputs(res, a.out, a.docs)
    for r in res["rows"]:
        w = r.get("mass_flow_rate")
        print(f"{r['inclination_deg']:g} deg: {r['status']}" + (
            f", W = {w * 1e3:.3f} +- {r['mass_flow_rate_ci95'] * 1e3:.3f} g/s" if w else "") + (
            f", W - W(0) = {r['difference_to_vertical'] * 1e3:+.3f} +- {r['difference_to_vertical_ci95'] * 1e3:.3f} g/s"
            if "difference_to_vertical" in r and r["inclination_deg"] else ""))
    return 0 if all(r["status"] == "ok" for r in res["rows"]) else 1


if __name__ == "__main__":
    sys.exit(main())

"""Command line: ``python3 -m postproc SUBCOMMAND PATH [PATH ...] [--out DIR]``.

Sub-commands: ``report`` (everything), one per analysis (``flowrate``, ``beverloo``,
``profiles``, ``walls``, ``rheology``, ``contacts``, ``waves``) and ``info`` (what a file or
folder holds and how complete it is). PATH is a run folder, a sweep folder (with ``fill/`` and
``orifice_*/``), a folder of sweeps, or a ``samples.h5``. Output goes to ``--out`` (default
``PATH/report``): PNG figures, CSV tables and ``report.json`` (``<analysis>.json`` for a
single analysis). Errors are printed as one line and exit with status 2.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

from .io import SampleFileError, discover
from .report import ANALYSES, Options, build_report, to_jsonable


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python3 -m postproc", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    helps = dict(report="every analysis: figures, CSV tables and report.json",
                 flowrate="steady window, mass flow rate and 95 % batch-means interval per run",
                 beverloo="Beverloo (eq. 1) fit of C and k, un-choking detection",
                 profiles="radial velocity profile + Gaussian fit (eq. 22), exact-volume packing profile",
                 walls="wall stresses vs depth, Janssen fit (eq. 24), mu_eff (eq. 23)",
                 rheology="inertial number and mu_eff(I) across runs",
                 contacts="particle-wall contacts per wall area, area per contact",
                 waves="axial profiles, space-time diagrams, wave speed, growth, frequency, counting-noise baselines, mass balance",
                 info="what a sample file / folder holds and how complete it is")
    for name in ("report",) + ANALYSES + ("info",):
        sp = sub.add_parser(name, help=helps[name].replace("%", "%%"), description=helps[name])
        sp.add_argument("paths", nargs="+", metavar="RUN_OR_SWEEP_DIR")
        if name == "info":
            continue
        sp.add_argument("--out", help="output folder (default: FIRST_PATH/report)")
        sp.add_argument("--ring-core-width", type=float, default=0.5, help="core ring width in d (default 0.5)")
        sp.add_argument("--ring-wall-width", type=float, default=0.25, help="wall ring width in d (default 0.25)")
        sp.add_argument("--ring-wall-zone", type=float, default=2.0, help="thin rings within this many d of the wall (default 2)")
        sp.add_argument("--velocity-average", choices=("harmonic", "arithmetic"), default="harmonic",
                        help="ring average of crossing velocities (default: number-density weighted, harmonic)")
        sp.add_argument("--unchoke-sigma", type=float, default=4.0, help="residual threshold for un-choking (sigma)")
        sp.add_argument("--exclude-bottom", type=float, default=None,
                        help="leave wall segments below this height (m) out (default: one orifice diameter)")
    return p


def _default_out(path: str) -> str:
    path = os.path.abspath(path)
    if os.path.isfile(path):
        path = os.path.dirname(path)
    return os.path.join(path, "report")


def _fmt(v, unit="", scale=1.0, digits=4):
    return "n/a" if v is None else f"{v * scale:.{digits}g}{unit}"


def _print_summary(rep: dict, out: str) -> None:
    runs = rep["runs"]
    print(f"postproc: {len(runs)} discharge run(s), {len(rep['fill'])} fill run(s) -> {out}")
    for r in runs:
        j = r.get("janssen") or {}
        print(f"  {r['name']}: status {r['status']}, W = {_fmt(r.get('mass_flow_rate'), ' g/s', 1e3)}"
              f" ± {_fmt(r.get('mass_flow_rate_ci95'), '', 1e3, 2)}, phi = {_fmt(r.get('packing_fraction'))},"
              f" band = {_fmt(r.get('shear_band_thickness_d'), ' d', 1, 3)}, mu_eff(eq.23) = {_fmt(r.get('mu_eff'), '', 1, 3)},"
              f" Janssen mu_eff = {_fmt(j.get('mu_eff'), '', 1, 3)}, I = {_fmt(r.get('inertial_number'), '', 1, 3)}")
        wv = r.get("waves")
        if wv:
            sp = (f"{wv['speed']:+.3g} ± {wv['speed_ci95']:.2g} m/s ({wv['direction']})" if wv.get("speed") is not None
                  else f"none ({wv.get('speed_note')})")
            fr = (f"{wv['frequency']:.3g} ± {wv['frequency_ci95']:.2g} Hz" if wv.get("frequency") is not None else "none")
            print(f"    waves: speed {sp}, frequency {fr}, Fano bottom/top {_fmt(wv.get('fano_bottom'), '', 1, 3)}/"
                  f"{_fmt(wv.get('fano_top'), '', 1, 3)}, max/mean q {_fmt(wv.get('flow_max_over_mean'), '', 1, 3)}, "
                  f"mass balance {wv.get('mass_balance')}, tube full {wv.get('tube_full')}")
        note = (r.get("data") or {}).get("note")
        if note:
            print(f"    note: {note}")
    b = rep.get("beverloo") or {}
    if b.get("C") is not None:
        print(f"  Beverloo: C = {b['C']:.4g} ± {b['C_ci95']:.2g}, k = {b['k']:.4g} ± {b['k_ci95']:.2g}, "
              f"un-choked from D_o = {_fmt(b.get('unchoked_orifice_diameter'), ' mm', 1e3)} "
              f"(thesis: C = 0.75, k = 1.5)")
    for name, t in (rep.get("trends") or {}).items():
        if "slope" in t:
            print(f"  trend {name} vs W: slope {t['slope'] * 1e-3:+.3g} ± {t['slope_ci95'] * 1e-3:.2g} {t['unit']} per g/s "
                  f"over {t['x_min'] * 1e3:.3g}-{t['x_max'] * 1e3:.3g} g/s ({t['n']} runs): {t['verdict']}")
    if rep.get("packing_fraction_mean") is not None:
        print(f"  packing fraction mean = {rep['packing_fraction_mean']:.4f} ({rep.get('packing_fraction_source')})")
    print(f"  figures: {', '.join(rep['figures']) or 'none'}")
    for s in rep["skipped"]:
        print(f"  skipped: {s['run']}: {s['analysis']}: {s['reason']}")


def _run_info(run) -> dict:
    info = dict(name=run.name, orifice_diameter=run.orifice_diameter)
    info.update(run.samples.completeness() if run.samples else dict(error=run.error))
    info["status"] = run.status  # summary.json first, else the file's provenance
    return info


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "info":
            coll = discover(args.paths)
            info = dict(fill={k: (r.samples.completeness() if r.samples else dict(error=r.error)) for k, r in coll.fill.items()},
                                    runs=[_run_info(r) for r in coll.discharge], missing=coll.missing)
            print(json.dumps(to_jsonable(info), indent=1))
            return 0
        opts = Options(ring_core_width=args.ring_core_width, ring_wall_width=args.ring_wall_width,
                       ring_wall_zone=args.ring_wall_zone, velocity_average=args.velocity_average,
                       unchoke_sigma=args.unchoke_sigma, exclude_bottom=args.exclude_bottom)
        out = args.out or _default_out(args.paths[0])
        analyses = list(ANALYSES) if args.command == "report" else [args.command]
        rep = build_report(args.paths, out, analyses=analyses, opts=opts,
                           json_name="report.json" if args.command == "report" else f"{args.command}.json")
        _print_summary(rep, out)
        return 0
    except (SampleFileError, ValueError, OSError) as exc:
        print(f"postproc: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

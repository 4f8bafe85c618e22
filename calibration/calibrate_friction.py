"""Particle-particle friction from the angle of repose (plain /usr/bin/python3).

    /usr/bin/python3 calibration/calibrate_friction.py --target-angle 26 --out DIR
        [--preset quick] [--material FILE] [--set key=value ...] [--seeds 2]
        [--initial 0.25,0.5,1.0] [--bounds 0.05,2.0] [--max-runs 12] [--tolerance 0.05]
        [--window 0.7] [--material-out FILE] [--yade yade]

Runs heaps (calibration/angle_of_repose.py) at several friction_pp values and seeds and finds
the friction whose seed-averaged angle is the target (calibration/search.py:
local_root_search: monotone means, a local straight-line fit of angle vs ln(friction), its
root and its 95 % inverse-regression interval; new points at the estimate until the
interval's half-width is below --tolerance or --max-runs heaps have run).

Every heap is kept in DIR/runs/<settings hash>/fpp_<friction>_seed_<seed>/ and reused: an
interrupted calibration resumes where it stopped, a finished one costs nothing to rerun.
Writes DIR/calibration.json, DIR/calibration.h5 (tables calibration_runs and
calibration_estimates), DIR/angle_vs_friction.png and the material file (default
DIR/material.json: the input material with the calibrated friction_pp) for
``tube_discharge.py --material``.
Exit status: 0 an estimate with an interval, or 'plateau' / a budget stop with an unbounded
interval (the target is never reached but
lies within noise of the largest seed-mean angle: friction_pp is not identifiable from it and
the starting value is kept, flagged 'identified': false); 2 bad input (nothing written); 3 the
target lies clearly outside the reachable range or no heap settled (material file still
written, flagged); 1 error.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from calibration import common as C  # noqa: E402
from calibration import heap_params as HP  # noqa: E402
from calibration.search import Evaluation, local_root_search  # noqa: E402
from tubeflow.core import cli, params as P  # noqa: E402

SEARCHED = ("friction_pp", "seed")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="calibrate_friction.py", description=__doc__.splitlines()[0])
    ap.add_argument("--target-angle", type=float, required=True, help="measured angle of repose (deg)")
    ap.add_argument("--out", required=True, help="calibration folder")
    ap.add_argument("--preset", default="quick", help=f"heap preset: {', '.join(HP.HEAP_PRESETS)}")
    ap.add_argument("--material", default=None, help="starting material file (friction_pp is replaced)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="heap parameter override (not friction_pp or seed: the search sets those)")
    ap.add_argument("--seeds", type=int, default=2, help="heaps (seeds) per friction value")
    ap.add_argument("--initial", default="0.25,0.5,1.0", help="first friction values")
    ap.add_argument("--bounds", default="0.05,2.0", help="search range of friction_pp")
    ap.add_argument("--max-runs", type=int, default=12, help="heap budget")
    ap.add_argument("--tolerance", type=float, default=0.05, help="stop when the 95 %% half-width <= this")
    ap.add_argument("--window", type=float, default=0.7, help="half-width in ln(friction) of the local fit "
                    "(0.7: a factor 2 either side)")
    ap.add_argument("--material-out", default=None, help="material file to write (default OUT/material.json)")
    ap.add_argument("--yade", default=None, help="YADE executable")
    return ap


def validate(a) -> dict:
    """Everything checked before anything is written; returns the base parameter set."""
    overrides = P.parse_assignments(a.sets)
    for k in SEARCHED:
        if k in overrides:
            raise P.ParameterError(f"parameter {k!r}: set by the search, not with --set")
    base = HP.resolve_heap(a.preset, overrides, a.material)
    lo, hi = C.csv_floats(a.bounds, "--bounds")
    spec = HP.HEAP_SPEC_BY_NAME["friction_pp"]
    for v in (lo, hi, *C.csv_floats(a.initial, "--initial")):
        HP.P.coerce("friction_pp", v, HP.HEAP_SPEC_BY_NAME)
        if v <= 0:
            raise P.ParameterError(f"friction_pp value {v!r} must be > 0 for the ln(friction) fit "
                                   f"(allowed range (0, {spec.hi}])")
    if not lo < hi:
        raise P.ParameterError(f"option --bounds: {a.bounds!r} must be 'low,high' with low < high")
    if not 0 < a.target_angle < 90:
        raise P.ParameterError(f"option --target-angle: {a.target_angle!r} deg is outside (0, 90)")
    if a.seeds < 1 or a.max_runs < 2 * a.seeds:
        raise P.ParameterError(f"options --seeds {a.seeds} / --max-runs {a.max_runs}: need seeds >= 1 and "
                               f"max-runs >= 2 * seeds")
    if a.tolerance <= 0:
        raise P.ParameterError(f"option --tolerance: {a.tolerance!r} must be > 0")
    return dict(overrides=overrides, base=base, bounds=(lo, hi))


def make_evaluator(a, overrides, base, out, log):
    group = os.path.join(out, "runs", "h" + C.params_hash(base, SEARCHED))
    cost = dict(wall=0.0, ran=0, reused=0)

    def evaluate(x: float, seed: int) -> Evaluation:
        p = HP.resolve_heap(a.preset, dict(overrides, friction_pp=x, seed=seed), a.material)
        rel = os.path.join(os.path.relpath(group, out), f"fpp_{x:.3f}_seed_{seed}")
        run_dir = os.path.join(out, rel)
        s = C.read_json(os.path.join(run_dir, "summary.json"))
        reused = s is not None and s.get("run_hash") == HP.run_hash(p)
        if not reused:
            args = ["--preset", a.preset] + (["--material", a.material] if a.material else []) + \
                C.set_args(dict(overrides, friction_pp=x, seed=seed)) + ["--out", run_dir, "--overwrite"]
            t0 = time.time()
            rc = C.run_scene("calibration/angle_of_repose.py", args, os.path.join(run_dir, "run.log"), a.yade)
            cost["wall"] += time.time() - t0
            s = C.read_json(os.path.join(run_dir, "summary.json"))
            if rc not in (0, 3) or s is None:
                raise C.RunFailed(f"angle_of_repose.py exited {rc} in {run_dir}:\n"
                                  f"{C.log_tail(os.path.join(run_dir, 'run.log'))}")
            cost["ran"] += 1
        else:
            cost["reused"] += 1
        ok = s["status"] == "settled"
        y = s["angle_deg"] if ok else float("nan")
        log(f"[calibrate] friction_pp = {x:.3f} seed {seed}: {s['status']}"
            + (f", angle {y:.2f} +- {s['angle_ci95_deg']:.2f} deg (COM {s['angle_com_deg']:.2f})" if ok else
               f" ({s.get('message', '')})") + (" [reused]" if reused else f" [{s['wall_seconds']:.0f} s]"))
        return Evaluation(x, seed, y, ok, dict(run_dir=rel, status=s["status"], ci95=s.get("angle_ci95_deg"),
                                               com=s.get("angle_com_deg"), wall_seconds=s["wall_seconds"],
                                               n_particles=s.get("n_particles"), reused=reused))
    return evaluate, cost


def _txt(v) -> str:
    return "unbounded" if v is None else f"{v:.3f}"


def plot(path: str, res: dict, target: float, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    ev = [e for e in res["evaluations"] if e["ok"]]
    bad = [e for e in res["evaluations"] if not e["ok"]]
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    if ev:
        ax.plot([e["x"] for e in ev], [e["y"] for e in ev], "o", ms=5, color="C0", alpha=0.7,
                label="heap (one seed): surface fit")
        ax.plot([e["x"] for e in ev], [e["info"]["com"] for e in ev], "x", ms=5, color="C2", alpha=0.7,
                label="heap: centre-of-mass estimate")
    last = res["rounds"][-1]
    if last["levels"] and last["means"]:
        ax.plot(last["levels"], last["means"], "s", mfc="none", color="C0", ms=8, label="seed mean")
        ax.plot(last["levels"], last["means"], "-", color="C0", lw=1, alpha=0.5, label="seed means joined")
    if math.isfinite(last.get("slope", float("nan"))) and math.isfinite(last.get("window_lo", float("nan"))):
        xs = np.exp(np.linspace(math.log(last["window_lo"]) - 0.2, math.log(last["window_hi"]) + 0.2, 50))
        ax.plot(xs, last["intercept"] + last["slope"] * np.log(xs), "--", color="C3", label="local fit a + b ln(mu)")
    for e in bad:
        ax.axvline(e["x"], color="0.8", lw=0.8)
    ax.axhline(target, color="k", lw=0.8, ls=":", label=f"target {target:g} deg")
    if res.get("kept_start"):
        ax.axvline(res["root"], color="0.4", lw=1, ls="--", label="starting value kept (not identified)")
    elif math.isfinite(res["root"]):
        ax.axvline(res["root"], color="C3", lw=1, label="estimate")
        lo = res["lo"] if math.isfinite(res["lo"]) else ax.get_xlim()[0]
        hi = res["hi"] if math.isfinite(res["hi"]) else ax.get_xlim()[1]
        ax.axvspan(lo, hi, color="C3", alpha=0.12, label="friction 95 % interval")
    ax.set_xscale("log")
    ax.set_xlabel("particle-particle friction coefficient")
    ax.set_ylabel("angle of repose (deg)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def identification(res: dict):
    """(identified, why not) of a root search's result: identified only for a converged or budget
    stop with a finite root and a bounded 95 % interval; a plateau, or a budget stop whose Fieller
    interval is unbounded (the angle levels off near the target), says why not (the caller keeps
    the starting value); not_bracketed is not identified either (the bound is used, no reason text)."""
    if res["status"] == "plateau":
        last = res["rounds"][-1] if res.get("rounds") else {}
        return False, ("not identifiable: the angle levels off within noise of the target "
                       f"(largest seed mean {last.get('max_mean', float('nan')):.2f} deg at friction_pp "
                       f"= {last.get('x_at_max_mean', float('nan')):.3f}); the starting value is kept")
    if res["status"] in ("converged", "budget") and math.isfinite(res["root"]):
        if math.isfinite(res.get("ci95", float("inf"))):
            return True, None
        last = res["rounds"][-1] if res.get("rounds") else {}
        return False, (f"not identifiable: the search's budget ran out with an unbounded 95 % interval about its "
                       f"root {res['root']:.3f} (largest seed mean {last.get('max_mean', float('nan')):.2f} deg); "
                       "the starting value is kept")
    return False, None


def write_outputs(a, out, base, res, cost, wall, log) -> int:
    ok_status = (res["status"] in ("converged", "budget") and math.isfinite(res["root"])) or res["status"] == "plateau"
    identified, not_identified_why = identification(res)
    if not_identified_why:
        # not identifiable: the starting (input material / preset) value is kept, flagged
        res = dict(res, root_estimate=res["root"], root=base["friction_pp"], ci95=float("inf"), lo=float("nan"),
                   hi=float("nan"), kept_start=True)
    mu = round(res["root"], 3) if math.isfinite(res["root"]) else None
    # JSON has no infinity: an unbounded interval (side) is None
    fin = lambda v: v if (v is not None and math.isfinite(v)) else None  # noqa: E731
    ci, lo, hi = fin(res["ci95"]), fin(res["lo"]), fin(res["hi"])
    rows = []
    fit_x = set(res["rounds"][-1].get("fit_x", []))
    for e in res["evaluations"]:
        rows.append(dict(parameter="friction_pp", value=e["x"], seed=e["seed"], response=C.finite_or_nan(e["y"]),
                         response_ci95=C.finite_or_nan(e["info"].get("ci95")),
                         response_alt=C.finite_or_nan(e["info"].get("com")), status=e["info"]["status"],
                         run_dir=e["info"]["run_dir"], wall_seconds=e["info"]["wall_seconds"],
                         used=int(e["ok"] and e["x"] in fit_x)))
    est = [dict(round=r["round"], n_evaluations=r["n_evaluations"], estimate=C.finite_or_nan(r["root"]),
                estimate_ci95=C.finite_or_nan(r["ci95"]) if math.isfinite(r["ci95"]) else float("inf"),
                window_lo=C.finite_or_nan(r["window_lo"]), window_hi=C.finite_or_nan(r["window_hi"]),
                intercept=C.finite_or_nan(r["intercept"]), slope=C.finite_or_nan(r["slope"]),
                residual_sd=C.finite_or_nan(r["residual_sd"]),
                status=r.get("status", "not_bracketed" if not r["bracketed"] else "searching"))
           for r in res["rounds"]]
    last = res["rounds"][-1]
    summary = dict(target_angle_deg=a.target_angle, friction_pp=mu, friction_pp_ci95=ci,
                   friction_pp_interval=[lo, hi], status=res["status"], identified=identified,
                   target_near_max=bool(last.get("target_near_max")), max_mean_angle_deg=last.get("max_mean"),
                   friction_at_max_mean=last.get("x_at_max_mean"), preset=a.preset,
                   material_in=a.material, overrides=P.parse_assignments(a.sets), seeds_per_point=a.seeds,
                   n_runs=len(res["evaluations"]), n_settled=sum(1 for e in res["evaluations"] if e["ok"]),
                   runs_this_call=cost["ran"], reused_this_call=cost["reused"],
                   heap_wall_seconds_this_call=cost["wall"], wall_seconds=wall,
                   method="local_root_search (calibration/search.py): seed means, pool-adjacent-violators, local "
                          "straight-line fit of angle vs ln(friction_pp) around the first crossing of the seed means, "
                          "Fieller (inverse-regression) 95 % interval",
                   search=res)
    C.write_json(os.path.join(out, "calibration.json"), summary)
    C.write_records(os.path.join(out, "calibration.h5"), "calibration_friction_pp",
                    dict(calibration_runs=rows, calibration_estimates=est),
                    dict(parameters_json=json.dumps(base, sort_keys=True), target=a.target_angle,
                         result_json=json.dumps({k: v for k, v in summary.items() if k != "search"})))
    plot(os.path.join(out, "angle_vs_friction.png"), res, a.target_angle,
         f"angle of repose vs friction_pp ({a.preset} heaps, {a.seeds} seeds per point, {len(res['evaluations'])} heaps)\n"
         + ("the angle levels off near the target: friction_pp not identified "
            f"({res['status']}), the starting value kept" if res.get("kept_start") else
            f"friction_pp = {mu:.3f}, 95 % interval {_txt(lo)} - {_txt(hi)} ({res['status']})" if mu is not None
            else res["status"]))
    # the material file: the input material with friction_pp replaced (the bound if not bracketed)
    mat_p = dict(base)
    if mu is not None:
        mat_p["friction_pp"] = mu
    calib = dict(friction_pp=dict(value=mat_p["friction_pp"], ci95=ci, interval=[lo, hi],
                                  status=res["status"], identified=identified, target_angle_deg=a.target_angle,
                                  how=not_identified_why or "root of the local fit",
                                  method="angle of repose, calibration/calibrate_friction.py",
                                  n_heaps=len(res["evaluations"]), record=os.path.abspath(out)))
    prev = C.read_json(a.material) if a.material else None
    if prev and isinstance(prev.get("calibration"), dict):
        calib = dict(prev["calibration"], **calib)
    valid_for = {k: base[k] for k in ("particle_diameter", "young_modulus", "poisson_ratio", "density",
                                     "rolling_friction_pp")}
    valid_for["heap_preset"] = a.preset
    path = a.material_out or os.path.join(out, "material.json")
    C.material_file(path, mat_p, HP.MATERIAL_NAMES, calib, valid_for)
    log(f"[calibrate] {res['status']}: friction_pp = "
        + (f"{mu:.3f} (95 % interval {_txt(lo)} - {_txt(hi)}, half-width {_txt(ci)})" if mu is not None else "-")
        + (" NOT IDENTIFIED (the starting value; the angle levels off at the target)" if res.get("kept_start")
           else "") + f" from {summary['n_settled']} settled heaps; material file {path}")
    return cli.EXIT_OK if ok_status else cli.EXIT_UNSTABLE


def main(argv=None) -> int:
    a, v, out, log, t0 = C.start_driver(build_parser, validate, argv)
    evaluate, cost = make_evaluator(a, v["overrides"], v["base"], out, log)
    res = local_root_search(evaluate, a.target_angle, v["bounds"], C.csv_floats(a.initial, "--initial"),
                            seeds_per_level=a.seeds, max_evaluations=a.max_runs, x_tol=a.tolerance,
                            window=a.window, transform="log", increasing=True, decimals=3,
                            log=lambda s: log("[calibrate] " + s.replace("[search] ", "")))
    return write_outputs(a, out, v["base"], res, cost, time.time() - t0, log)


if __name__ == "__main__":
    C.run_main(main)

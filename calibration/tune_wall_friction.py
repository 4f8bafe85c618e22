"""Tune particle-wall friction until simulated flow rates match target ones (plain /usr/bin/python3).

    /usr/bin/python3 calibration/tune_wall_friction.py --targets FILE.csv --out DIR
        [--preset quick] [--material FILE] [--set key=value ...] [--initial 0.5]
        [--prior-slope -0.6] [--bounds 0.02,1.5] [--tolerance 0.05] [--max-iterations 4]
        [--max-step 0.3] [--material-out FILE] [--yade yade]

Each iteration takes one friction_pw value: the discharge scene (yade_scripts/tube_discharge.py)
fills the domain once for it (one saved filled state per friction value) and discharges every
target orifice of FILE.csv (calibration/targets.py). The misfit is the mean relative flow-rate
residual m = mean_i (W_sim,i - W_target,i) / W_target,i (a clogged orifice counts as W = 0);
the cost is mean_i of the squared residual. The next friction is a root-finding step on m
(calibration/search.py: regression_secant; the first step uses --prior-slope dm/dmu_pw,
default -0.64 from the thesis' C falling from 1.15 to 0.69 over mu_pw 0.1 -> 0.9). Stop at
|m| <= --tolerance, at |m| within its own 95 % interval, when the flow rate proves not to
respond to the friction ('insensitive': the starting friction is kept, flagged as not
identified), or after --max-iterations. A friction at which the scene's physics guards stop a
run (overlap, energy, leak: the stiffness and time step are not sound there) is taken back:
the next friction is halfway to the best sound one, and no later step goes past it (twice at
most; listed as ``unsound_friction_pw`` in tuning.json).

Every iteration's runs stay in DIR/runs/<settings hash>/fpw_<friction>/ and are reused, so an
interrupted tuning resumes and a finished one costs nothing to rerun. Writes
DIR/tuning.json, DIR/tuning.h5 (tables tuning_history, tuning_runs), DIR/tuning_history.png
and the material file (default DIR/material.json: the input material with the tuned
friction_pw). Exit status: 0 tuned (an estimate with an interval) or insensitive, 2 bad input
(nothing written), 3 a run failed or the target lies outside --bounds, 1 error.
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
from tubeflow.core.flowrate import CI_DOF  # noqa: E402
from tubeflow.core.stats import Z975, sigma_from_ci95  # noqa: E402
from calibration import heap_params as HP  # noqa: E402
from calibration.search import MisfitPoint, regression_secant  # noqa: E402
from calibration.targets import check_against_scene, read_targets  # noqa: E402
from tubeflow.core import cli, params as P  # noqa: E402
from tubeflow.core.runfiles import orifice_run_name  # noqa: E402
from tubeflow.core.schema import GUARD_STATUSES  # noqa: E402

#: d misfit / d friction_pw from the thesis' sweep: ln(0.69 / 1.15) / (0.9 - 0.1)
THESIS_PRIOR_SLOPE = math.log(0.69 / 1.15) / 0.8


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tune_wall_friction.py", description=__doc__.splitlines()[0])
    ap.add_argument("--targets", required=True, help="CSV of orifice_diameter, mass_flow_rate[, ...]")
    ap.add_argument("--out", required=True, help="tuning folder")
    ap.add_argument("--preset", default="quick_batch", help=f"discharge preset: {', '.join(P.PRESETS)}")
    ap.add_argument("--material", default=None, help="material file (e.g. from calibrate_friction.py)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="discharge-scene override (not friction_pw or orifice_diameters)")
    ap.add_argument("--initial", type=float, default=None, help="first friction_pw (default: the material's)")
    ap.add_argument("--prior-slope", type=float, default=round(THESIS_PRIOR_SLOPE, 3),
                    help="d misfit / d friction_pw for the first step (negative)")
    ap.add_argument("--bounds", default="0.02,1.5", help="allowed friction_pw range")
    ap.add_argument("--tolerance", type=float, default=0.05, help="stop when |misfit| <= this")
    ap.add_argument("--max-iterations", type=int, default=4)
    ap.add_argument("--max-step", type=float, default=0.3, help="largest change of friction_pw per iteration")
    ap.add_argument("--material-out", default=None, help="material file to write (default OUT/material.json)")
    ap.add_argument("--yade", default=None, help="YADE executable")
    return ap


def validate(a) -> dict:
    overrides = P.parse_assignments(a.sets)
    for k in ("friction_pw", "orifice_diameters"):
        if k in overrides:
            raise P.ParameterError(f"parameter {k!r}: set by the tuning loop (targets file), not with --set")
    targets = read_targets(a.targets)
    orifices = [r["orifice_diameter"] for r in targets["rows"]]
    base = P.resolve(a.preset, dict(overrides, orifice_diameters=orifices), a.material)
    check_against_scene(targets, base)
    lo, hi = C.csv_floats(a.bounds, "--bounds")
    x0 = base["friction_pw"] if a.initial is None else a.initial
    for v in (lo, hi, x0):
        P.coerce("friction_pw", v)
    if not lo < hi or not lo <= x0 <= hi:
        raise P.ParameterError(f"options --bounds {a.bounds!r} / --initial {x0!r}: need low < high and the "
                               f"initial friction_pw inside [low, high]")
    if a.prior_slope >= 0:
        raise P.ParameterError(f"option --prior-slope: {a.prior_slope!r} must be < 0 (more wall friction, less flow)")
    if a.tolerance <= 0 or a.max_iterations < 1 or a.max_step <= 0:
        raise P.ParameterError("options --tolerance and --max-step must be > 0, --max-iterations >= 1")
    return dict(overrides=overrides, targets=targets, orifices=orifices, base=base, bounds=(lo, hi), x0=x0)


def misfit_of(runs: dict, targets: list) -> dict:
    """Relative residuals, misfit (mean), its 95 % half-width, cost (mean square)."""
    res, var, rows, failed = [], 0.0, [], []
    for t in targets:
        do = t["orifice_diameter"]
        s = runs[do]
        status = s["status"]
        W, ci = s.get("mass_flow_rate"), s.get("mass_flow_rate_ci95")
        if status == "clogged":
            W, ci = 0.0, 0.0
        elif status != "ok" or W is None:
            failed.append(f"D_o = {do}: {status} {s.get('message', '')}")
            W, ci = float("nan"), float("nan")
        T, Tci = t["mass_flow_rate"], t.get("mass_flow_rate_ci95", 0.0) or 0.0
        r = (W - T) / T
        res.append(r)
        if math.isfinite(W):
            dof = s.get("mass_flow_rate_dof") or CI_DOF   # the run's batch-means dof when recorded
            var += (sigma_from_ci95(ci, dof) / T) ** 2 + (sigma_from_ci95(Tci) * W / T ** 2) ** 2
        rows.append(dict(orifice_diameter=do, mass_flow_rate=W, mass_flow_rate_ci95=ci if ci is not None else
                         float("nan"), target_mass_flow_rate=T, target_ci95=Tci, relative_residual=r, status=status))
    n = len(res)
    m = sum(res) / n
    return dict(misfit=m, ci95=Z975 * math.sqrt(var) / n, cost=sum(r * r for r in res) / n, rows=rows,
                failed=failed)


def make_evaluator(a, v, out, log):
    group = os.path.join(out, "runs", "h" + C.params_hash(v["base"], ("friction_pw", "orifice_diameters")))
    cost = dict(wall=0.0, ran=0, reused=0)

    def evaluate(x: float) -> MisfitPoint:
        rel = os.path.join(os.path.relpath(group, out), f"fpw_{x:.3f}")
        t0 = time.time()
        r = C.discharge_point(os.path.join(out, rel), a.preset, a.material, dict(v["overrides"], friction_pw=x),
                              v["orifices"], a.yade, log)
        cost["wall"] += time.time() - t0
        wall = r["run_wall_seconds"]
        cost["reused" if r["reused"] else "ran"] += 1
        mf = misfit_of(r["runs"], v["targets"]["rows"])
        for row in mf["rows"]:
            row["run_dir"] = os.path.join(rel, orifice_run_name(row["orifice_diameter"]))
        ok = not mf["failed"]
        bad = [row["status"] for row in mf["rows"] if row["status"] not in ("ok", "clogged")]
        unsound = bool(bad) and all(st.removeprefix("fill_") in GUARD_STATUSES for st in bad)
        rates = ", ".join(f"{row['orifice_diameter'] * 1e3:.2f} mm: {row['mass_flow_rate'] * 1e3:.3g} g/s "
                          f"(target {row['target_mass_flow_rate'] * 1e3:.3g})" for row in mf["rows"])
        log(f"[tune] friction_pw = {x:.3f}: {rates}; misfit {mf['misfit']:+.4f} +- {mf['ci95']:.4f}"
            + (" [reused]" if r["reused"] else f" [{time.time() - t0:.0f} s]") + ("" if ok else f"; FAILED: {mf['failed']}"))
        return MisfitPoint(x, mf["misfit"] if ok else float("nan"), mf["ci95"], ok,
                           dict(rows=mf["rows"], cost=mf["cost"], wall_seconds=wall, reused=r["reused"], run_dir=rel,
                                failed=mf["failed"]), unsound=unsound)
    return evaluate, cost


def choose(res: dict, bounds, prior_slope: float, x0: float) -> dict:
    """The tuned friction: the root of the weighted line through all iterations if it lies inside
    the bounds, else the best point; with a single point, its interval from the prior slope.
    If the flow rate proved insensitive to the friction, the starting value is kept (not
    identifiable: no interval)."""
    best = res["best"]
    lo, hi = bounds
    if res["status"] == "insensitive":
        return dict(value=round(x0, 3), ci95=None, interval=None, identified=False,
                    how=(f"not identifiable: the misfit does not respond to friction_pw (slope "
                         f"{res['slope']:+.3f} +- {res['slope_ci95']:.3f} per unit friction, prior {prior_slope:+.3f}); "
                         f"the starting value is kept"))
    if math.isfinite(res["root"]) and lo <= res["root"] <= hi:
        v, ci, how = res["root"], res["ci95"], "root of the weighted line misfit(friction_pw) through all iterations"
    elif best is not None:
        v = best["x"]
        ci = abs(best["ci95"] / prior_slope) if math.isfinite(best["ci95"]) else float("inf")
        how = "the iteration with the smallest |misfit| (interval from its misfit interval and the prior slope)"
        if math.isfinite(res["root"]) and math.isfinite(res["ci95"]):
            ci = max(ci, res["ci95"])
    else:
        return dict(value=None, ci95=None, how="no successful iteration")
    return dict(value=round(v, 3), ci95=ci if math.isfinite(ci) else None,
                interval=[v - ci, v + ci] if math.isfinite(ci) else None, how=how,
                identified=res["status"] not in ("not_bracketed", "failed"))


def _pick_text(pick: dict) -> str:
    if pick["value"] is None:
        return "-"
    return f"{pick['value']:.3f}" + (f" +- {pick['ci95']:.3f}" if pick["ci95"] is not None else " (not identified)")


def plot(path: str, res: dict, targets: list, title: str, tol: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    hist = [h for h in res["history"]]
    it = [h["iteration"] for h in hist]
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.8))
    axs[0].plot(it, [h["x"] for h in hist], "o-")
    bad = [h for h in hist if not h["ok"]]
    if bad:
        axs[0].plot([h["iteration"] for h in bad], [h["x"] for h in bad], "rx", ms=10,
                    label="failed (unsound: taken back)" if res.get("unsound") else "failed")
        axs[0].legend(fontsize=7)
    axs[0].set_xlabel("iteration")
    axs[0].set_ylabel("particle-wall friction")
    ok = [h for h in hist if h["ok"]]
    axs[1].errorbar([h["iteration"] for h in ok], [h["misfit"] for h in ok], yerr=[h["ci95"] for h in ok], fmt="o-",
                    capsize=3)
    axs[1].axhspan(-tol, tol, color="C2", alpha=0.15, label=f"tolerance +-{tol:g}")
    axs[1].axhline(0, color="k", lw=0.6)
    axs[1].set_xlabel("iteration")
    axs[1].set_ylabel("misfit: mean (W_sim - W_target) / W_target")
    axs[1].legend(fontsize=7)
    for j, t in enumerate(targets):
        xs = [h["x"] for h in ok]
        ys = [h["info"]["rows"][j]["mass_flow_rate"] * 1e3 for h in ok]
        es = [h["info"]["rows"][j]["mass_flow_rate_ci95"] * 1e3 for h in ok]
        axs[2].errorbar(xs, ys, yerr=es, fmt="o", color=f"C{j}", capsize=3,
                        label=f"D_o = {t['orifice_diameter'] * 1e3:.2f} mm")
        axs[2].axhline(t["mass_flow_rate"] * 1e3, color=f"C{j}", ls=":", lw=1)
    axs[2].set_xlabel("particle-wall friction")
    axs[2].set_ylabel("mass flow rate (g/s); dotted: target")
    axs[2].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_outputs(a, v, out, res, cost, wall, log) -> int:
    pick = choose(res, v["bounds"], a.prior_slope, v["x0"])
    hist_rows, run_rows, total = [], [], 0.0
    for h in res["history"]:
        info = h["info"]
        total += info.get("wall_seconds", 0.0)
        hist_rows.append(dict(iteration=h["iteration"], friction_pw=h["x"], misfit=C.finite_or_nan(h["misfit"]),
                              misfit_ci95=C.finite_or_nan(h["ci95"]), cost=C.finite_or_nan(info.get("cost")),
                              wall_seconds=info.get("wall_seconds", 0.0), wall_seconds_total=total,
                              n_orifices_ok=sum(1 for r in info.get("rows", []) if r["status"] in ("ok", "clogged")),
                              status="ok" if h["ok"] else ("unsound" if h.get("unsound") else "failed"),
                              next_friction_pw=C.finite_or_nan(h["next_x"])))
        for r in info.get("rows", []):
            run_rows.append(dict(iteration=h["iteration"], friction_pw=h["x"], orifice_diameter=r["orifice_diameter"],
                                 mass_flow_rate=C.finite_or_nan(r["mass_flow_rate"]),
                                 mass_flow_rate_ci95=C.finite_or_nan(r["mass_flow_rate_ci95"]),
                                 target_mass_flow_rate=r["target_mass_flow_rate"], target_ci95=r["target_ci95"],
                                 relative_residual=C.finite_or_nan(r["relative_residual"]), status=r["status"],
                                 run_dir=r["run_dir"]))
    fin = lambda v: v if (v is not None and math.isfinite(v)) else None  # noqa: E731
    summary = dict(status=res["status"], friction_pw=pick["value"], friction_pw_ci95=pick["ci95"],
                   friction_pw_interval=pick.get("interval"), identified=pick.get("identified"), how=pick["how"],
                   regression_root=fin(res["root"]), regression_ci95=fin(res["ci95"]),
                   regression_slope=fin(res["slope"]), regression_slope_ci95=fin(res["slope_ci95"]), best=res["best"],
                   iterations=len(res["history"]), unsound_friction_pw=res.get("unsound", []), targets=v["targets"], preset=a.preset, material_in=a.material,
                   overrides=v["overrides"], prior_slope=a.prior_slope, tolerance=a.tolerance,
                   runs_this_call=cost["ran"], reused_this_call=cost["reused"], wall_seconds=wall,
                   history=hist_rows)
    C.write_json(os.path.join(out, "tuning.json"), summary)
    C.write_records(os.path.join(out, "tuning.h5"), "tuning_friction_pw",
                    dict(tuning_history=hist_rows, tuning_runs=run_rows),
                    dict(parameters_json=json.dumps(v["base"], sort_keys=True), targets_file=v["targets"]["path"],
                         result_json=json.dumps({k: val for k, val in summary.items() if k not in ("history", "targets")})))
    plot(os.path.join(out, "tuning_history.png"), res, v["targets"]["rows"],
         f"wall-friction tuning ({a.preset}): {res['status']}, friction_pw = " + _pick_text(pick), a.tolerance)
    code = cli.EXIT_OK if res["status"] in ("converged", "converged_within_noise", "max_iterations", "stalled",
                                            "insensitive") and pick["value"] is not None else cli.EXIT_UNSTABLE
    if pick["value"] is not None:
        mat = dict(v["base"], friction_pw=pick["value"])
        prev = C.read_json(a.material) if a.material else None
        calib = dict(prev.get("calibration", {})) if prev else {}
        calib["friction_pw"] = dict(value=pick["value"], ci95=pick["ci95"], interval=pick.get("interval"),
                                    identified=pick.get("identified"), status=res["status"], how=pick["how"],
                                    iterations=len(res["history"]),
                                    targets=v["targets"]["path"], method="flow-rate tuning, "
                                    "calibration/tune_wall_friction.py", record=os.path.abspath(out))
        valid_for = dict(prev.get("valid_for", {})) if prev else {}
        valid_for.update({k: v["base"][k] for k in ("particle_diameter", "young_modulus", "tube_diameter")})
        valid_for["discharge_preset"] = a.preset
        path = a.material_out or os.path.join(out, "material.json")
        C.material_file(path, mat, HP.MATERIAL_NAMES, calib, valid_for)
        log(f"[tune] {res['status']}: friction_pw = {_pick_text(pick)} ({pick['how']}); material file {path}")
    else:
        log(f"[tune] {res['status']}: no tuned value")
    return code


def main(argv=None) -> int:
    a, v, out, log, t0 = C.start_driver(build_parser, validate, argv)
    evaluate, cost = make_evaluator(a, v, out, log)
    res = regression_secant(evaluate, v["x0"], a.prior_slope, v["bounds"], a.tolerance, a.max_iterations,
                            a.max_step, decimals=3, log=log)
    return write_outputs(a, v, out, res, cost, time.time() - t0, log)


if __name__ == "__main__":
    C.run_main(main)

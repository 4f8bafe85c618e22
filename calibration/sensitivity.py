"""Beverloo C vs friction: the thesis' two sensitivity sweeps (plain /usr/bin/python3).

    /usr/bin/python3 calibration/sensitivity.py --out DIR [--preset tiny] [--material FILE]
        [--set key=value ...] [--pw 0.1,0.3,0.5,0.7,0.9] [--pp-fixed 0.8]
        [--pp 0.3,0.425,0.55,0.675,0.8] [--pw-fixed 0.5] [--orifices 0.004,0.005,0.006]
        [--k 1.5] [--phi 0.6] [--fill-sd-rel 0.025] [--fill-dof 10] [--yade yade]

Sweep 1 varies particle-wall friction at fixed particle-particle friction (thesis: p-w 0.1 ->
0.9 at p-p 0.8, C 1.15 -> 0.69), sweep 2 particle-particle friction at fixed particle-wall
friction (thesis: p-p 0.3 -> 0.8 at p-w 0.5, C 0.95 -> 0.77); k stayed 1.5 in the thesis.
Each friction pair is one fill + one discharge per orifice of the discharge scene
(reused when already run: DIR/runs/<settings hash>/fpp_<pp>_fpw_<pw>/). For each pair eq. 1
is fitted with k held (calibration/beverloo_fit.py: fit_C_k_held) and, with 3 or more orifices,
with C and k both free (postproc.beverloo.fit_beverloo), both weighing the points as the thesis
map does (runs' intervals plus their scatter about eq. 1); the fall C(last) / C(first) of each
sweep is paired at the orifices both frictions ran (W ratios: eq. 1's misfit cancels) with its
95 % interval (tubeflow.core.stats.paired_log_ratio, a fill term from --fill-sd-rel);
rho_b = phi rho_p with phi = --phi (0.6, as for the thesis' targets).

Writes DIR/sensitivity.json, DIR/sensitivity.h5 (tables sensitivity_runs, sensitivity_fits),
DIR/C_vs_friction_pw.png, DIR/C_vs_friction_pp.png and DIR/sensitivity.md (the C table
next to the thesis' numbers). Exit status: 0 every pair gave a C, 2 bad input, 3 some
pair failed, 1 error.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402

from calibration import common as C  # noqa: E402
from calibration.beverloo_fit import fit_beverloo, fit_C_k_held  # noqa: E402
from calibration.search import weighted_line, t975  # noqa: E402
from tubeflow.core.flowrate import CI_DOF  # noqa: E402
from tubeflow.core.stats import log_ratio_term, paired_log_ratio, sigma_from_ci95  # noqa: E402
from tubeflow.core import cli, params as P  # noqa: E402
from tubeflow.core.runfiles import orifice_run_name  # noqa: E402

THESIS = {
    "friction_pw": dict(fixed="friction_pp", fixed_value=0.8, x=(0.1, 0.9), C=(1.15, 0.69)),
    "friction_pp": dict(fixed="friction_pw", fixed_value=0.5, x=(0.3, 0.8), C=(0.95, 0.77)),
}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="sensitivity.py", description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--preset", default="tiny", help=f"discharge preset: {', '.join(P.PRESETS)}")
    ap.add_argument("--material", default=None)
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--pw", default="0.1,0.3,0.5,0.7,0.9", help="friction_pw values of sweep 1")
    ap.add_argument("--pp-fixed", type=float, default=0.8, help="friction_pp held in sweep 1")
    ap.add_argument("--pp", default="0.3,0.425,0.55,0.675,0.8", help="friction_pp values of sweep 2")
    ap.add_argument("--pw-fixed", type=float, default=0.5, help="friction_pw held in sweep 2")
    ap.add_argument("--orifices", default=None, help="orifice diameters (m); default: the preset's")
    ap.add_argument("--k", type=float, default=1.5, help="k held in the C fit")
    ap.add_argument("--phi", type=float, default=0.6, help="packing fraction for rho_b = phi rho_p")
    ap.add_argument("--fill-sd-rel", type=float, default=0.025,
                    help="relative sd of one run's flow rate between fills, for the falls' fill term (default: "
                         "2.5 %%, pooled over 12 fills at the thesis scale, docs/thesis stiffness groups; 0: none)")
    ap.add_argument("--fill-dof", type=int, default=10, help="dof of --fill-sd-rel (default 10)")
    ap.add_argument("--yade", default=None)
    return ap


def validate(a) -> dict:
    overrides = P.parse_assignments(a.sets)
    for k in ("friction_pp", "friction_pw", "orifice_diameters"):
        if k in overrides:
            raise P.ParameterError(f"parameter {k!r}: set by the sweeps (--pw/--pp/--orifices), not with --set")
    base0 = P.resolve(a.preset, overrides, a.material)
    orifices = C.csv_floats(a.orifices, "--orifices") if a.orifices else list(base0["orifice_diameters"])
    base = P.resolve(a.preset, dict(overrides, orifice_diameters=orifices), a.material)
    pw = C.csv_floats(a.pw, "--pw")
    pp = C.csv_floats(a.pp, "--pp")
    for v in pw + [a.pw_fixed]:
        P.coerce("friction_pw", v)
    for v in pp + [a.pp_fixed]:
        P.coerce("friction_pp", v)
    if not 0 < a.phi < 1:
        raise P.ParameterError(f"option --phi: {a.phi!r} is outside (0, 1)")
    if not (math.isfinite(a.fill_sd_rel) and 0 <= a.fill_sd_rel < 1):
        raise P.ParameterError(f"option --fill-sd-rel: {a.fill_sd_rel!r} is outside [0, 1)")
    if a.fill_dof < 1 and a.fill_sd_rel > 0:
        raise P.ParameterError(f"option --fill-dof: {a.fill_dof!r} must be >= 1 with --fill-sd-rel > 0")
    if a.k < 0 or min(orifices) <= a.k * base["particle_diameter"]:
        raise P.ParameterError(f"option --k: {a.k!r} must be >= 0 with every orifice wider than k d "
                               f"(allowed range [0, {min(orifices) / base['particle_diameter']:.3g}))")
    points = []
    for x in pw:
        points.append(("friction_pw", a.pp_fixed, x))
    for x in pp:
        points.append(("friction_pp", x, a.pw_fixed))
    return dict(overrides=overrides, base=base, orifices=orifices, points=points)


def fit_point(runs: dict, orifices, base, a) -> dict:
    """Eq. 1 fits of one friction pair's orifices (calibration.beverloo_fit: the thesis map's weights)."""
    d, rho_b = base["particle_diameter"], a.phi * base["density"]
    Do, W, ci, dof = [], [], [], []
    for do in orifices:
        s = runs[do]
        if s["status"] == "ok" and s.get("mass_flow_rate"):
            Do.append(do)
            W.append(s["mass_flow_rate"])
            ci.append(s["mass_flow_rate_ci95"])
            dof.append(C.finite_or_nan(s.get("mass_flow_rate_dof")))
    out = dict(C_k_held=float("nan"), C_k_held_ci95=float("nan"), k_held=a.k, C_k_fitted=float("nan"),
               C_k_fitted_ci95=float("nan"), k_fitted=float("nan"), k_fitted_ci95=float("nan"), n_orifices=len(Do),
               bulk_density=rho_b, extra_scatter_rel=float("nan"))
    if Do:
        f = fit_C_k_held(Do, W, ci, d, rho_b, a.k, mass_flow_rate_dof=dof)
        out.update(C_k_held=f["C"], C_k_held_ci95=f["C_ci95"], extra_scatter_rel=f["extra_scatter_rel"])
    if len(Do) >= 3:
        try:
            g = fit_beverloo(Do, W, ci, d, rho_b, mass_flow_rate_dof=dof, extra_scatter="auto")
            out.update(C_k_fitted=g["C"], C_k_fitted_ci95=g["C_ci95"], k_fitted=g["k"], k_fitted_ci95=g["k_ci95"])
        except ValueError:
            pass
    return out


def fall(runs_first: dict, runs_last: dict, orifices, thesis_ratio: float, fill_sd_rel: float = 0.0,
         fill_dof: int = 0) -> dict:
    """C(last) / C(first) of one sweep, paired at each orifice both frictions ran: with k and
    rho_b the same, eq. 1 gives C_last / C_first = W_last / W_first at every orifice, so the
    orifices' departures from eq. 1 (which make the k-held C of one friction wide) cancel.
    Per orifice y_i = log(W_last / W_first), s_i² the two runs' relative variances (half-width
    over t_{0.975, dof}); pooled by :func:`tubeflow.core.stats.paired_log_ratio` (Knapp-Hartung over the
    orifices, plus the fill term t_{0.975, fill_dof} sqrt(2) fill_sd_rel: each friction is one
    fill). Returns ratio, ratio_ci95, ratio_ci95_fills, n_orifices, effect_distinguishable
    (1 outside the interval), thesis_ratio, thesis_inside; NaN / False with no common orifice."""
    ys, ses, dofs = [], [], []
    for do in orifices:
        pair = [runs.get(do) or {} for runs in (runs_last, runs_first)]
        if not all(r.get("status") == "ok" for r in pair):
            continue
        term = log_ratio_term(*[(C.finite_or_nan(r.get("mass_flow_rate")), C.finite_or_nan(r.get("mass_flow_rate_ci95")),
                                 r.get("mass_flow_rate_dof")) for r in pair], missing_dof=CI_DOF)
        if term is not None:
            ys.append(term["y"])
            ses.append(term["se"])
            dofs.append(term["dof"])
    if not ys:
        return dict(ratio=float("nan"), ratio_ci95=float("nan"), ratio_ci95_fills=float("nan"), n_orifices=0,
                    effect_distinguishable=False, thesis_ratio=thesis_ratio, thesis_inside=False)
    r = paired_log_ratio(ys, ses, dofs, fill_sd_rel, fill_dof)
    return dict(ratio=r["value"], ratio_ci95=r["ci95"], ratio_ci95_fills=r["ci95_fills"], n_orifices=r["n"],
                effect_distinguishable=bool(abs(r["value"] - 1.0) > r["ci95"]), thesis_ratio=thesis_ratio,
                thesis_inside=bool(abs(r["value"] - thesis_ratio) <= r["ci95"]))


def trend(xs, Cs, cis) -> dict:
    """Weighted straight line C = c0 + s mu, and C at the sweep's ends."""
    xs, Cs, cis = map(lambda v: np.asarray(v, dtype=float), (xs, Cs, cis))
    good = np.isfinite(Cs)
    if good.sum() < 2:
        return dict(slope=float("nan"), slope_ci95=float("nan"))
    sig = np.where(np.isfinite(cis[good]) & (cis[good] > 0), sigma_from_ci95(cis[good]), sigma_from_ci95(np.nanmedian(cis[good])))
    a, b, cov, dof, _ = weighted_line(xs[good], Cs[good], 1.0 / sig ** 2)
    h = t975(dof) * math.sqrt(cov[1, 1]) if dof > 0 and np.all(np.isfinite(cov)) else float("nan")
    return dict(slope=b, slope_ci95=h, intercept=a)


def plot(path: str, sweep: str, pts: list, th: dict, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    xs = [q[sweep] for q in pts]
    ax.errorbar(xs, [q["C_k_held"] for q in pts], yerr=[q["C_k_held_ci95"] for q in pts], fmt="o-", capsize=3,
                label=f"this package, k held at {pts[0]['k_held'] if pts else 1.5:g}")
    if any(math.isfinite(q["C_k_fitted"]) for q in pts):
        ax.errorbar(xs, [q["C_k_fitted"] for q in pts], yerr=[q["C_k_fitted_ci95"] for q in pts], fmt="s--",
                    mfc="none", capsize=3, alpha=0.6, label="this package, C and k fitted")
    ax.plot(th["x"], th["C"], "k^:", ms=8, label="thesis (sweep end points)")
    ax.set_xlabel(("particle-wall" if sweep == "friction_pw" else "particle-particle") + " friction coefficient")
    ax.set_ylabel("Beverloo C")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    a, v, out, log, t0 = C.start_driver(build_parser, validate, argv)
    group = os.path.join(out, "runs", "h" + C.params_hash(v["base"], ("friction_pp", "friction_pw",
                                                                       "orifice_diameters")))
    done, run_rows, fits, bad, cost = {}, [], [], 0, 0.0
    for sweep, pp, pw in v["points"]:
        key = (pp, pw)
        rel = os.path.join(os.path.relpath(group, out), f"fpp_{pp:.3f}_fpw_{pw:.3f}")
        if key not in done:
            r = C.discharge_point(os.path.join(out, rel), a.preset, a.material,
                                  dict(v["overrides"], friction_pp=pp, friction_pw=pw), v["orifices"], a.yade, log)
            cost += r["run_wall_seconds"]
            done[key] = dict(r, fit=fit_point(r["runs"], v["orifices"], v["base"], a))
            f = done[key]["fit"]
            rates = ", ".join(f"{do * 1e3:.2f} mm: " + (f"{r['runs'][do]['mass_flow_rate'] * 1e3:.3g} g/s"
                              if r["runs"][do].get("mass_flow_rate") else r["runs"][do]["status"]) for do in v["orifices"])
            log(f"[sensitivity] friction_pp = {pp:.3f}, friction_pw = {pw:.3f}: {rates}; C (k = {a.k:g}) = "
                f"{f['C_k_held']:.3f} +- {f['C_k_held_ci95']:.3f}" + (" [reused]" if r["reused"] else
                                                                      f" [{r['wall_seconds']:.0f} s]"))
            if not math.isfinite(f["C_k_held"]):
                bad += 1
        r = done[key]
        for do in v["orifices"]:
            s = r["runs"][do]
            run_rows.append(dict(sweep=sweep, friction_pp=pp, friction_pw=pw, orifice_diameter=do,
                                 mass_flow_rate=C.finite_or_nan(s.get("mass_flow_rate")),
                                 mass_flow_rate_ci95=C.finite_or_nan(s.get("mass_flow_rate_ci95")),
                                 status=s["status"], run_dir=os.path.join(rel, orifice_run_name(do))))
        fits.append(dict(sweep=sweep, friction_pp=pp, friction_pw=pw, **r["fit"]))
    result = {}
    for sweep, th in THESIS.items():
        pts = [f for f in fits if f["sweep"] == sweep]
        if not pts:
            continue
        tr = trend([q[sweep] for q in pts], [q["C_k_held"] for q in pts], [q["C_k_held_ci95"] for q in pts])
        first, last = pts[0], pts[-1]
        result[sweep] = dict(
            points=[{k: q[k] for k in ("friction_pp", "friction_pw", "C_k_held", "C_k_held_ci95", "C_k_fitted",
                                       "k_fitted", "n_orifices")} for q in pts],
            C_first=first["C_k_held"], C_last=last["C_k_held"], x_first=first[sweep], x_last=last[sweep],
            ratio_last_first=last["C_k_held"] / first["C_k_held"] if first["C_k_held"] else float("nan"),
            fall=fall(done[(first["friction_pp"], first["friction_pw"])]["runs"],
                      done[(last["friction_pp"], last["friction_pw"])]["runs"], v["orifices"],
                      th["C"][1] / th["C"][0], a.fill_sd_rel, a.fill_dof),
            slope=tr["slope"], slope_ci95=tr["slope_ci95"],
            thesis=dict(th, ratio_last_first=th["C"][1] / th["C"][0],
                        slope=(th["C"][1] - th["C"][0]) / (th["x"][1] - th["x"][0])))
        plot(os.path.join(out, f"C_vs_{sweep}.png"), sweep, pts, th,
             f"Beverloo C vs {sweep} ({a.preset} scale, {th['fixed']} = "
             f"{pts[0][th['fixed']]:g}); thesis: {th['C'][0]} -> {th['C'][1]}")
    md = ["| sweep | friction | C (k = %g) | 95 %% | C, k fitted | k fitted |" % a.k, "|---|---|---|---|---|---|"]
    for f in fits:
        md.append(f"| {f['sweep']} | {f[f['sweep']]:.3f} | {f['C_k_held']:.3f} | {f['C_k_held_ci95']:.3f} | "
                  f"{f['C_k_fitted']:.3f} | {f['k_fitted']:.2f} |")
    md.append("")
    md.append("| sweep | this package: C first -> last | ratio last / first (95 %) | friction effect | "
              "slope dC/dmu | thesis: C first -> last (ratio) | thesis ratio inside | thesis slope |")
    md.append("|---|---|---|---|---|---|---|---|")
    for sweep, r in result.items():
        th, fl = r["thesis"], r["fall"]
        md.append(f"| {sweep} {r['x_first']:g} -> {r['x_last']:g} | {r['C_first']:.3f} -> {r['C_last']:.3f} | "
                  f"{fl['ratio']:.3f} +- {fl['ratio_ci95']:.3f} ({fl['n_orifices']} orifices) | "
                  f"{'excluded 0' if fl['effect_distinguishable'] else 'not distinguishable from none'} | "
                  f"{r['slope']:+.3f} +- {r['slope_ci95']:.3f} | {th['C'][0]} -> {th['C'][1]} "
                  f"({th['ratio_last_first']:.2f}) | {'yes' if fl['thesis_inside'] else 'no'} | {th['slope']:+.3f} |")
    with open(os.path.join(out, "sensitivity.md"), "w") as fh:
        fh.write("\n".join(md) + "\n")
    summary = dict(preset=a.preset, material_in=a.material, overrides=v["overrides"], orifices=v["orifices"],
                   k_held=a.k, phi=a.phi, fits=fits, sweeps=result, n_failed=bad, wall_seconds=time.time() - t0,
                   run_wall_seconds=cost,
                   beverloo_fit="k held: calibration.beverloo_fit.fit_C_k_held; C and k: postproc.beverloo.fit_beverloo; both with extra_scatter=auto")
    C.write_json(os.path.join(out, "sensitivity.json"), summary)
    C.write_records(os.path.join(out, "sensitivity.h5"), "sensitivity",
                    dict(sensitivity_runs=run_rows, sensitivity_fits=fits),
                    dict(parameters_json=json.dumps(v["base"], sort_keys=True),
                         result_json=json.dumps({k: val for k, val in summary.items() if k != "fits"})))
    print("\n".join(md))
    return cli.EXIT_OK if bad == 0 else cli.EXIT_UNSTABLE


if __name__ == "__main__":
    C.run_main(main)

"""The closing note of a calibration folder (plain /usr/bin/python3).

    /usr/bin/python3 calibration/report.py OUT_DIR

Reads OUT_DIR/aor/calibration.json, OUT_DIR/tuning/tuning.json and
OUT_DIR/sensitivity/sensitivity.json (whichever exist) and writes OUT_DIR/calibration_report.md
(and prints it): the calibrated particle-particle and particle-wall friction with their
intervals, the angle-vs-friction points, the tuning history, and Beverloo C vs friction next
to the thesis' numbers.
"""
from __future__ import annotations

import math
import os
import sys
from collections import defaultdict

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from calibration.common import read_json  # noqa: E402


def _f(v, fmt=".3f"):
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def _interval(lo, hi) -> str:
    txt = lambda v: "unbounded" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.3f}"  # noqa: E731
    return f"[{txt(lo)}, {txt(hi)}]"


def aor_section(c: dict) -> list:
    s = c["search"]
    lines = ["## Particle-particle friction from the angle of repose", "",
             f"- target angle {c['target_angle_deg']:g} deg, heap preset `{c['preset']}`, {c['seeds_per_point']} seeds "
             f"per friction value, {c['n_settled']} of {c['n_runs']} heaps settled",
             f"- **friction_pp = {_f(c['friction_pp'])}**, 95 % interval "
             f"{_interval(*c['friction_pp_interval'])}, status `{c['status']}`"
             + ("" if c.get("identified", True) else " — **not identified**: the angle levels off within noise of "
                "the target, the starting value is kept"),
             "", "| friction_pp | heaps | angle, mean (deg) | sd over seeds | centre-of-mass angle (deg) |",
             "|---|---|---|---|---|"]
    by = defaultdict(list)
    for e in s["evaluations"]:
        if e["ok"]:
            by[e["x"]].append(e)
    for x in sorted(by):
        ys = [e["y"] for e in by[x]]
        com = [e["info"]["com"] for e in by[x]]
        sd = (sum((y - sum(ys) / len(ys)) ** 2 for y in ys) / (len(ys) - 1)) ** 0.5 if len(ys) > 1 else float("nan")
        lines.append(f"| {x:.3f} | {len(ys)} | {sum(ys) / len(ys):.2f} | {_f(sd, '.2f')} | {sum(com) / len(com):.2f} |")
    last = s["rounds"][-1]
    if math.isfinite(last.get("max_mean", float("nan"))):
        lines += ["", f"Largest seed-mean angle: {last['max_mean']:.2f} deg at friction_pp = {last['x_at_max_mean']:.3f}."
                  + ((" The target lies within noise of it (`target_near_max`): the angle of these spheres levels "
                      "off near the target, so frictions above the root give hardly distinguishable heaps; the "
                      "interval is that of the rising part.") if last.get("target_near_max") and c["status"] != "plateau"
                     else (" The target is never reached on average but lies within the seed-to-seed noise of this "
                           "maximum: the angle levels off at the target and cannot identify friction_pp."
                           if c["status"] == "plateau" else ""))]
    return lines + [""]


def tuning_section(t: dict) -> list:
    lines = ["## Particle-wall friction from the flow rates", "",
             f"- discharge preset `{t['preset']}`, targets `{os.path.basename(t['targets']['path'])}` "
             f"({len(t['targets']['rows'])} orifices), overrides {t['overrides']}",
             f"- **friction_pw = {_f(t['friction_pw'])}"
             + (f" +- {_f(t['friction_pw_ci95'])}**" if t.get("friction_pw_ci95") is not None else "** (not identified)")
             + f", status `{t['status']}` after {t['iterations']} iterations ({t['how']})",
             f"- slope of the misfit: {_f(t.get('regression_slope'), '+.3f')} +- {_f(t.get('regression_slope_ci95'))} "
             f"per unit friction_pw (prior from the thesis {t['prior_slope']:+.3f})", "",
             "| iteration | friction_pw | misfit | 95 % | cost | wall s |", "|---|---|---|---|---|---|"]
    for h in t["history"]:
        lines.append(f"| {h['iteration']} | {h['friction_pw']:.3f} | {_f(h['misfit'], '+.4f')} | "
                     f"{_f(h['misfit_ci95'], '.4f')} | {_f(h['cost'], '.4f')} | {h['wall_seconds']:.0f} |")
    return lines + [""]


def sensitivity_section(s: dict, folder: str) -> list:
    lines = ["## Beverloo C vs friction (sensitivity)", "",
             f"- discharge preset `{s['preset']}`, orifices {[round(d * 1e3, 2) for d in s['orifices']]} mm, "
             f"k held at {s['k_held']}, rho_b = {s['phi']} rho_p; fits: {s['beverloo_fit']}", ""]
    md = os.path.join(folder, "sensitivity.md")
    if os.path.exists(md):
        lines += open(md).read().splitlines()
    return lines + [""]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: report.py OUT_DIR", file=sys.stderr)
        return 2
    out = argv[0]
    lines = ["# Calibration report", ""]
    c = read_json(os.path.join(out, "aor", "calibration.json"))
    t = read_json(os.path.join(out, "tuning", "tuning.json"))
    s = read_json(os.path.join(out, "sensitivity", "sensitivity.json"))
    m = read_json(os.path.join(out, "material.json"))
    if m:
        lines += [f"Material file: `{os.path.join(out, 'material.json')}` "
                  f"(friction_pp = {m['parameters']['friction_pp']}, friction_pw = {m['parameters']['friction_pw']}; "
                  f"valid for {m.get('valid_for')})", ""]
    if c:
        lines += aor_section(c)
    if t:
        lines += tuning_section(t)
    if s:
        lines += sensitivity_section(s, os.path.join(out, "sensitivity"))
    lines += ["Plots: `aor/angle_vs_friction.png`, `tuning/tuning_history.png`, `sensitivity/C_vs_friction_pw.png`, "
              "`sensitivity/C_vs_friction_pp.png`; records: `aor/calibration.h5`, `tuning/tuning.h5`, "
              "`sensitivity/sensitivity.h5` (tables in docs/hdf5-schema.md)."]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out, "calibration_report.md"), "w") as fh:
        fh.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

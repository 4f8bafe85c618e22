"""How tall a head the recirculating feed needs: flow rates below heads of several heights.

How tall a reservoir the recirculating feed needs: one orifice discharged below straight heads
of several heights, each flow rate compared with the tallest head's (a driver, plain Python).

    /usr/bin/python3 -m drivers.reservoir_study [--preset quick] [--orifice 0.006]
        [--heads 0.25,0.5,1,2] [--target 0.03] [--out runs/reservoir] [--jobs 2] [--docs docs]

Every head (in tube diameters) is its own fill (``reservoir='tube'``,
``reservoir_height = head * D``) and one recirculating discharge that stops on the interval
target; the flow rates and their intervals come from :mod:`postproc` (the report's numbers).
For each head the difference to the tallest head's flow rate is reported with its 95 %
interval, half-width sqrt(ci_a^2 + ci_b^2) (independent runs), and whether it is
distinguishable from zero; the *needed head* is the smallest head from which every taller head
is indistinguishable from the tallest. Writes ``reservoir_study.json`` and ``.md`` (copied to
``--docs``). Finished cases are reused (their summaries exist); yade-batch's exit status is not
trusted: every case's own summary is checked.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Dict, List

from drivers.batch import publish, run_batch
from tubeflow.core import cli, params as P
from tubeflow.core import runlock  # noqa: E402
from tubeflow.core.runfiles import orifice_run_name, write_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def case_name(head: float) -> str:
    return f"head_{head:g}D"


def write_table(path: str, out: str, preset: str, orifice: float, heads: List[float], target: float,
                time_max: float) -> None:
    base = P.resolve(preset)
    D = base["tube_diameter"]
    # the tube itself is pinned in the table (the preset is resolved again when each job starts)
    cols = ["description", "preset", "out", "stage", "orifice_diameters", "reservoir", "reservoir_height", "feed",
            "target_ci95_fraction", "discharge_time_max", "fill_collapse_time", "tube_length", "tube_diameter"]
    with open(path, "w") as fh:
        fh.write(" ".join(cols) + "\n")
        for h in heads:
            fh.write(" ".join([case_name(h), repr(preset), repr(os.path.join(out, case_name(h))), "'all'",
                               f"[{orifice!r}]", "'tube'", repr(h * D), "'recirculate'", repr(target),
                               repr(time_max), "0.1", repr(base["tube_length"]), repr(D)]) + "\n")


def analyse(out: str, orifice: float, heads: List[float]) -> Dict[str, object]:
    from postproc.report import run_record
    rows = []
    for h in heads:
        run_dir = os.path.join(out, case_name(h), orifice_run_name(orifice))
        row: Dict[str, object] = dict(head_over_diameter=h, run_dir=run_dir)
        path = os.path.join(run_dir, "summary.json")
        if not os.path.exists(path):
            row.update(status="no_output")
            rows.append(row)
            continue
        s = json.load(open(path))
        row.update(tube_length=s["parameters"]["tube_length"], tube_diameter=s["parameters"]["tube_diameter"])
        row.update(status=s["status"], n_particles=s["n_inserted"], t_simulated=s["t_simulated"],
                   cpu_seconds=s.get("cpu_seconds"), n_crossings=s.get("n_orifice_crossings"),
                   stop_reason=s.get("stop_reason"))
        if s["status"] == "ok":
            rec = run_record(run_dir)
            row.update(mass_flow_rate=rec["mass_flow_rate"], mass_flow_rate_ci95=rec["mass_flow_rate_ci95"],
                       packing_fraction=rec.get("packing_fraction"))
        rows.append(row)
    ok = [r for r in rows if r.get("mass_flow_rate") is not None]
    tubes = {(r["tube_length"], r["tube_diameter"]) for r in ok}
    if len(tubes) > 1:
        raise ValueError(f"reservoir study: the cases were run with different tubes (tube_length, tube_diameter) "
                         f"{sorted(tubes)}; rerun the odd ones (delete their folders)")
    needed = None
    if ok:
        ref = max(ok, key=lambda r: r["head_over_diameter"])
        for r in ok:
            diff = r["mass_flow_rate"] - ref["mass_flow_rate"]
            ci = math.hypot(r["mass_flow_rate_ci95"], ref["mass_flow_rate_ci95"]) if r is not ref else 0.0
            r.update(difference_to_tallest=diff, difference_ci95=ci,
                     relative_difference=diff / ref["mass_flow_rate"],
                     distinguishable=bool(abs(diff) > ci) if r is not ref else False)
        for r in sorted(ok, key=lambda r: r["head_over_diameter"]):
            taller = [q for q in ok if q["head_over_diameter"] >= r["head_over_diameter"]]
            if not any(q["distinguishable"] for q in taller):
                needed = r["head_over_diameter"]
                break
    return dict(orifice_diameter=orifice, rows=rows, needed_head_over_diameter=needed,
                rule="smallest head from which every taller head's flow rate is within the 95 % interval "
                     "of its difference to the tallest head's")


def markdown(res: Dict[str, object]) -> str:
    lines = [f"# Reservoir head needed by the recirculating feed (D_o = {res['orifice_diameter'] * 1e3:g} mm)", "",
             "| head / D | particles | status | W (g/s) | 95 % | W − W_tallest (g/s) | 95 % | distinguishable | "
             "simulated (s) | CPU (s) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["rows"]:
        def g(k, scale=1e3, fmt=".4g"):
            v = r.get(k)
            return "–" if v is None else format(v * scale, fmt)
        lines.append(f"| {r['head_over_diameter']:g} | {r.get('n_particles', '–')} | {r.get('status')} | "
                     f"{g('mass_flow_rate')} | {g('mass_flow_rate_ci95', fmt='.2g')} | "
                     f"{g('difference_to_tallest', fmt='+.3g')} | {g('difference_ci95', fmt='.2g')} | "
                     f"{'yes' if r.get('distinguishable') else 'no'} | {g('t_simulated', 1, '.2f')} | "
                     f"{g('cpu_seconds', 1, '.0f')} |")
    lines += ["", f"Needed head: **{res['needed_head_over_diameter']} D** ({res['rule']})."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m drivers.reservoir_study", description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--orifice", type=float, default=0.006)
    ap.add_argument("--heads", default="0.25,0.5,1,2", help="head heights in tube diameters")
    ap.add_argument("--target", type=float, default=0.03)
    ap.add_argument("--time-max", type=float, default=4.0)
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "reservoir"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--docs", default=os.path.join(ROOT, "docs"))
    ap.add_argument("--analyse-only", action="store_true")
    a = ap.parse_args(argv)
    # one run per output folder (tubeflow.core.runlock): a second reservoir_study on it refuses at once
    return runlock.run_holding(a.out, "drivers.reservoir_study", lambda: _run(a), "reservoir_study")


def _run(a) -> int:
    """The reservoir study with its arguments parsed (under the output folder's lock)."""
    try:
        heads = sorted(cli.number_list(a.heads, "--heads", positive=True))
    except P.ParameterError as exc:
        print(f"reservoir_study: error: {exc} (head heights in tube diameters)", file=sys.stderr)
        return 2
    out = os.path.abspath(a.out)
    os.makedirs(out, exist_ok=True)
    todo = [h for h in heads if not os.path.exists(os.path.join(out, case_name(h), orifice_run_name(a.orifice),
                                                                "summary.json"))]
    if todo and not a.analyse_only:
        table = os.path.join(out, "reservoir.table")
        write_table(table, out, a.preset, a.orifice, todo, a.target, a.time_max)
        run_batch(table, out, a.jobs)      # yade-batch exits 0 even when jobs fail: checked below
    res = analyse(out, a.orifice, heads)
    write_json(os.path.join(out, "reservoir_study.json"), res)
    with open(os.path.join(out, "reservoir_study.md"), "w") as fh:
        fh.write(markdown(res))
    publish(out, a.docs, ("reservoir_study.json", "reservoir_study.md"))
    print(markdown(res))
    failed = [r for r in res["rows"] if r.get("status") != "ok"]
    for r in failed:
        print(f"[reservoir] head {r['head_over_diameter']:g} D: {r.get('status')} (log {out}/{case_name(r['head_over_diameter'])}.log)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

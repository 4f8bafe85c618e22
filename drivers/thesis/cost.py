"""What the thesis campaign cost and what is still to run (the figure map's cost section).

A driver, plain Python: the measured-to-planned CPU ratio of the stored records, the part-runs
carried to another machine (:mod:`drivers.thesis.carry`) at their own rate, and the figure map's cost
section (:func:`cost_section`, used by :func:`drivers.thesis.figure_map.markdown`).
"""
from __future__ import annotations

import json
import os
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from drivers.thesis.cases import FIGURES, GROUPS
from tubeflow.core.runfiles import orifice_run_name


def cost_calibration(recs: Dict[str, List[Dict[str, object]]],
                     replan: Optional[Callable[[str, float], Optional[float]]] = None) -> Optional[Dict[str, object]]:
    """Measured CPU seconds over the plan's estimate, over the records that have both: median and
    quartiles (the plan assumes drivers.thesis.cases.SPEED_PARTICLE_STEPS; runs stop early on their
    interval target, and the speed depends on how many jobs share the cores), and the records
    costed by wall time (drivers.thesis.resumed_without_cpu). With ``replan`` (group, orifice ->
    CPU seconds, e.g. :func:`plan_lookup` of the current plan table) the ratio is taken against the planner that
    estimates the missing cases, so that the calibrated estimate does not mix two planners (a
    record keeps the plan it was made with; the record's own plan is the fallback)."""
    wall, by_group = [], {}
    for rs in recs.values():
        for r in rs:
            c, pl = r.get("cost") or {}, r.get("plan") or {}
            est = pl.get("cpu_seconds_estimate")
            if replan is not None and r.get("group") is not None and r.get("orifice_diameter") is not None:
                est = replan(r["group"], r["orifice_diameter"]) or est
            if c.get("cpu_seconds") and est:
                by_group.setdefault(r.get("group"), []).append(c["cpu_seconds"] / est)
            if str(c.get("cpu_seconds_source", "")).startswith(("wall", "estimated")):
                wall.append(f"{r['group']} {r['orifice_diameter'] * 1e3:g} mm")
    ratios = [x for v in by_group.values() for x in v]
    if not ratios:
        return None
    q25, med, q75 = (float(x) for x in np.percentile(ratios, [25, 50, 75]))
    return dict(n=len(ratios), median=med, q25=q25, q75=q75, wall_costed=len(wall), wall_costed_files=wall,
                group_median={g: float(np.median(v)) for g, v in by_group.items()})


def carried_cases(plans_rows: Sequence[Dict[str, object]], carry_root: Optional[str]) -> List[Dict[str, object]]:
    """The missing cases that a stop carried part-run (``carry_root``/GROUP/orifice_X/checkpoint.json,
    drivers.thesis.carry): simulated time and CPU seconds so far, and what is left at the case's own
    rate, cpu / t x (t_expected - t) (the opening's transient is in that rate: a slight overestimate)."""
    out: List[Dict[str, object]] = []
    if not carry_root:
        return out
    for p in plans_rows:
        if p["stored"]:
            continue
        path = os.path.join(carry_root, p["group"], orifice_run_name(p["orifice_diameter"]), "checkpoint.json")
        if not os.path.isfile(path):
            continue
        with open(path) as fh:
            ck = json.load(fh)
        t, cpu = float(ck.get("time") or 0.0), float(ck.get("cpu_seconds") or 0.0)
        if t <= 0 or cpu <= 0:
            continue
        t_exp = float(p.get("t_expected") or p["t_max"])
        out.append(dict(group=p["group"], orifice_diameter=p["orifice_diameter"], time=t, cpu_seconds=cpu,
                        t_expected=t_exp, cpu_per_simulated_second=cpu / t,
                        left_cpu_hours=cpu / t * max(0.0, t_exp - t) / 3600.0, planned_cpu_hours=p["cpu_hours_estimate"]))
    return out


def carried_estimate(plans_rows: Sequence[Dict[str, object]], carried: Sequence[Dict[str, object]],
                     planned_hours: Dict[str, float], cal: Dict[str, object]) -> Dict[str, object]:
    """What is still to run with the carried part-runs at their own rate (:func:`carried_cases`):
    ``total`` = their hours left + the other missing cases at :func:`calibrated_estimate`;
    ``total_at_part_run_rate`` costs a group's other missing cases at the mean CPU per simulated
    second of its part-runs x their expected simulated time (same particles and step: closer to
    their cost than a ratio taken from the group's larger, faster orifices)."""
    carried_keys = {(c["group"], c["orifice_diameter"]) for c in carried}
    rest = dict(planned_hours)
    for c in carried:
        rest[c["group"]] = rest.get(c["group"], 0.0) - c["planned_cpu_hours"]
    left = sum(c["left_cpu_hours"] for c in carried)
    rest_total, _ = calibrated_estimate({k: max(0.0, v) for k, v in rest.items()}, cal)
    group_rate = {g: float(np.mean([c["cpu_per_simulated_second"] for c in carried if c["group"] == g]))
                  for g in dict.fromkeys(c["group"] for c in carried)}
    others = [p for p in plans_rows if not p["stored"] and (p["group"], p["orifice_diameter"]) not in carried_keys]
    at_rate = {g: sum(float(p.get("t_expected") or p["t_max"]) for p in others if p["group"] == g) * r / 3600.0
               for g, r in group_rate.items()}
    rest_other, _ = calibrated_estimate({k: max(0.0, v) for k, v in rest.items() if k not in group_rate}, cal)
    return dict(total=left + rest_total, total_at_part_run_rate=left + sum(at_rate.values()) + rest_other,
                group_rate=group_rate)


def plan_lookup(plans_rows: Sequence[Dict[str, object]]) -> Callable[[str, float], Optional[float]]:
    """(group, orifice) -> the plan table's CPU-second estimate of that case (None if not planned)."""
    table = {(p["group"], p["orifice_diameter"]): p["cpu_hours_estimate"] * 3600.0 for p in plans_rows}
    return lambda group, orifice: table.get((group, orifice))


def calibrated_estimate(planned_hours: Dict[str, float], cal: Dict[str, object]) -> Tuple[float, Dict[str, float]]:
    """What is still to run (CPU-h): each group's planned hours times its own records' median
    measured / planned ratio where it has records (a group's particle count and step set its
    speed, e.g. 34 320 particles ran slower per particle-step than the plan's speed), else all
    records' median. Returns the total and the ratio used per group with planned hours."""
    used = {g: cal["group_median"].get(g, cal["median"]) for g, h in planned_hours.items() if h > 0}
    return sum(planned_hours[g] * r for g, r in used.items()), used


def cost_section(result: Dict[str, object], plans_rows: Sequence[Dict[str, object]]) -> List[str]:
    """The figure map's "Groups and their cost" section (markdown lines): per group and per figure
    the CPU-h measured, like for like at 75.8 GPa, and what is still to run (planned, calibrated,
    with the carried part-runs at their own rate)."""
    lines: List[str] = []
    g = result["groups"]
    lines += ["", "## Groups and their cost", "",
              "CPU seconds of the discharges as measured (CPU s per simulated s × simulated s; fills not included), "
              "and the same particles and simulated time at Table 4.1's E = 75.8 GPa (Rayleigh step √(E_T/E) "
              "shorter): like for like.", "",
              "| group | records (ok) | CPU-h measured | CPU-h at 75.8 GPa | estimate of the missing cases (CPU-h) |", "|---|---|---|---|---|"]
    est: Dict[str, float] = result["planned_hours"]
    for name in GROUPS:
        e = g.get(name)
        lines.append(f"| {name} | {e['n_records'] if e else 0} ({e['n_ok'] if e else 0}) | "
                     f"{(e['cpu_seconds'] / 3600) if e else 0:.2f} | {(e['thesis_stiffness_cpu_seconds'] / 3600) if e else 0:.1f} | "
                     f"{est.get(name, 0.0):.2f} |")
    lines += ["", "Per figure (a group shared by several figures counts in each):", "",
              "| figure | groups | CPU-h measured | CPU-h at 75.8 GPa | still to run (CPU-h, estimate) |", "|---|---|---|---|---|"]
    for fig, names in FIGURES.items():
        meas = sum(g[n]["cpu_seconds"] for n in names if n in g) / 3600
        thes = sum(g[n]["thesis_stiffness_cpu_seconds"] for n in names if n in g) / 3600
        lines.append(f"| `{fig}` | {len(names)} | {meas:.2f} | {thes:.1f} | {sum(est.get(n, 0.0) for n in names):.2f} |")
    costed = [e for e in g.values() if isinstance(e, dict) and "cpu_seconds" in e]
    tot = sum(e["cpu_seconds"] for e in costed) / 3600
    tot_thesis = sum(e.get("thesis_stiffness_cpu_seconds", 0.0) for e in costed) / 3600
    left = sum(est.values())
    carried = result.get("carried") or []
    pending = left > 0 or bool(carried)          # a planned case still lacks its record
    like_for_like = (f"the same runs at 75.8 GPa: {tot_thesis:.0f} CPU-h ({tot_thesis / tot:.0f} x)" if tot > 0
                     else "nothing measured yet")
    if pending:
        lines += ["", f"Total measured: {tot:.2f} CPU-h ({like_for_like}); still to run: {left:.1f} CPU-h "
                      f"(estimate at the planning speed)."]
    else:
        lines += ["", f"Total measured: {tot:.2f} CPU-h ({like_for_like}); every planned case has a record: "
                      f"nothing is left to run."]
    cal = cost_calibration(result.get("records") or {}, replan=plan_lookup(plans_rows))
    if cal:
        lines[-1] += (f" The {cal['n']} records cost a median {cal['median']:.2f} (quartiles {cal['q25']:.2f}-"
                      f"{cal['q75']:.2f}) of the CPU time the planner estimates for them")
        lines[-1] += (f", which puts what is still to run at ≈ {cal['median'] * left:.1f} CPU-h "
                      f"({cal['q25'] * left:.1f}-{cal['q75'] * left:.1f})." if pending else ".")
        total, used = calibrated_estimate(est, cal)
        own = {g: r for g, r in used.items() if g in cal["group_median"]}
        if own and pending:
            lines[-1] += (f" At each group's own median ratio where it has records ("
                          + ", ".join(f"{g} {r:.2f}" for g, r in own.items())
                          + f"), else all records' median: ≈ {total:.1f} CPU-h.")
        if carried:
            ce = carried_estimate(plans_rows, carried, est, cal)
            lines[-1] += (" Part-runs carried to the next machine (`campaigns/carry`): "
                          + ", ".join(f"{c['group']} {c['orifice_diameter'] * 1e3:g} mm at t = {c['time']:.3f} of "
                                      f"{c['t_expected']:.3f} s ({c['cpu_seconds']:.0f} CPU s, "
                                      f"{c['cpu_per_simulated_second']:.0f} per simulated s: ≈ {c['left_cpu_hours']:.1f} CPU-h left)"
                                      for c in carried)
                          + f"; counting them at their own rate and the rest as above: ≈ {ce['total']:.1f} CPU-h; "
                            f"with the same groups' other missing cases at their part-runs' mean rate ("
                          + ", ".join(f"{g} {r:.0f} CPU s per simulated s" for g, r in ce["group_rate"].items())
                          + f"): ≈ {ce['total_at_part_run_rate']:.1f} CPU-h.")
        if cal["wall_costed"]:
            lines[-1] += (f" {cal['wall_costed']} case(s) resumed before CPU seconds were checkpointed are costed "
                          f"from their last process's CPU per simulated second (or, without a logged resume time, "
                          f"by their wall time, an upper bound): {', '.join(cal['wall_costed_files'])}.")
    return lines

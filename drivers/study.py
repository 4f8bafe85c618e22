"""Speed against accuracy: the one-factor-at-a-time study of the discharge scene.

    /usr/bin/python3 -m drivers.study [--out runs/study] [--jobs 2] [--analyse-only] [--docs docs]
                                      [--only FACTOR,...]

Takes the ``study`` preset (D = 8 mm, L = 2 D under a 0.5 D head, d = 1 mm, D_o = 5 mm,
recirculating feed, each run stopped when its flow-rate interval reaches +-3 %) as the
reference, run with five seeds, and varies one factor at a time: the numerical choices first
(facets per circle 12 / 48 / 96, time-step factor 0.125 / 0.5 / 1, Young's modulus 0.2 - 20 MPa),
then the model choices (D/d with the orifice fixed, tube length, rolling friction, restitution,
the contact law, the Verlet distance). Every case runs through ``yade-batch`` (resumable: finished
cases are skipped) and is measured with :mod:`postproc`'s own functions and windows (flow rate,
tube packing fraction, the profile's centre and slip velocities, the wall normal stress of the
deepest/saturated segments), each with its 95 % interval. Then

* the reference seeds are tested against their own intervals (:func:`tubeflow.core.stats.pooled_replicates`):
  they scatter more (the steady flow remembers its fill), so each configuration is the mean
  over its seeds and each difference takes its interval from the seed-to-seed variance pooled
  over all replicated configurations (:func:`tubeflow.core.stats.one_way_pool`,
  :func:`tubeflow.core.stats.group_relative_difference`), and says whether it is distinguishable from 0;
* each numerical choice is compared with its most resolved value (:func:`convergence`): the
  cheapest value at which no quantity is distinguishable is the converged choice;
* cost: CPU seconds per simulated second, and CPU seconds to a +-3 % flow-rate interval.

It writes ``study.csv`` (one row per case, every error with its interval), ``study.json``,
``study.md`` (the tables) and the Pareto chart ``study_pareto.png`` (errors with error bars vs
cost), and copies them to ``--docs``. The batch-feed study before the recirculating feed is kept as
``docs/study_batch.*``.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
from typing import Dict, List, Optional

import numpy as np

from drivers.batch import publish, run_batch
from tubeflow.core import launch  # noqa: E402
from tubeflow.core import params as P
from tubeflow.core import runlock
from tubeflow.core.provenance import git_commit
from tubeflow.core.stats import group_relative_difference, one_way_pool, pooled_replicates
from tubeflow.core.runfiles import EXIT_STATE, StateError, orifice_run_name, write_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "yade_scripts", "tube_discharge.py")
OK_STATUSES = ("ok",)


def cases() -> List[Dict[str, object]]:
    """The case list: (factor, value, overrides). The reference is the ``study`` preset."""
    ref = P.resolve("study")
    out: List[Dict[str, object]] = []

    def add(factor, value, threads=1, **over):
        out.append(dict(factor=factor, value=value, overrides=over, threads=threads))

    # the numerical choices first, the costliest first so that two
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
        # D_o/d < 3 (ratio 4) is expected to clog: allowed explicitly (the input checks)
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
    # seeds 2 and 3 of the numerical choices: the steady flow remembers its fill (the seed-to-seed
    # spread of the reference exceeds the runs' own intervals), so a value's effect is resolved
    # only against the scatter of several fills (:func:`convergence`: one-way random-effects pool)
    for seed in (2, 3):
        for factor, values in (("facets_per_circle", (96, 48, 12)), ("dt_safety", (0.125,)),
                               ("young_modulus", (2e7, 6e6, 6e5))):
            for v in values:
                add(factor, v, seed=seed, **{factor: v})
    # the thread count is measured by the benchmark (./run_all.sh bench): a 2-thread job next to
    # other jobs on a 2-core machine only measures contention
    for k, c in enumerate(out):
        seed = c["overrides"].get("seed") if c["factor"] != "reference" else None
        c["name"] = f"c{k:02d}_{c['factor']}_{c['value']}" + (f"_s{seed}" if seed else "")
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
                               t_simulated=s.get("t_simulated"), message=s.get("message", ""),
                               mass_flow_rate_dof=s.get("mass_flow_rate_dof"))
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
#: the quantities a numerical choice must not move: flow rate, phi, wall stress
CONVERGENCE_METRICS = ("mass_flow_rate", "packing_fraction", "wall_normal_stress")
#: the numerical choices and their most resolved value (the one the others are compared with)
NUMERICAL_FACTORS = {"facets_per_circle": 96, "dt_safety": 0.125, "young_modulus": 2e7}
#: which way a numerical choice is more resolved: +1 larger values, -1 smaller values
FINER = {"facets_per_circle": +1, "dt_safety": -1, "young_modulus": +1}


def _finite(x) -> bool:
    return x is not None and not isinstance(x, str) and math.isfinite(float(x))


def _has(r: Dict[str, object], k: str) -> bool:
    return r.get("status") == "ok" and _finite(r.get(k)) and _finite(r.get(f"{k}_ci95")) and float(r[f"{k}_ci95"]) > 0


RECORDS = os.path.join(ROOT, "docs", "study_cases")


def case_params_hash(case: Dict[str, object]) -> str:
    """Hash of every parameter of a case (the ``study`` preset with its overrides): a stored
    record is reused only for exactly these parameters."""
    return P.digest(P.resolve("study", case["overrides"]))


def _case_finished(out_dir: str, case: Dict[str, object]) -> bool:
    """The case's folder holds a final answer: its sweep summary, or a fill that failed."""
    d = os.path.join(out_dir, case["name"])
    if os.path.exists(os.path.join(d, "summary.json")):
        return True
    fs = os.path.join(d, "fill", "summary.json")
    return os.path.exists(fs) and json.load(open(fs)).get("status") != "ok"


def load_record(records: Optional[str], case: Dict[str, object]) -> Optional[Dict[str, object]]:
    """The committed compact result of a case (``docs/study_cases/NAME.json``) if it was made with
    the same parameters, else None."""
    if not records:
        return None
    path = os.path.join(records, f"{case['name']}.json")
    if not os.path.exists(path):
        return None
    rec = json.load(open(path))
    return rec.get("row") if rec.get("params_hash") == case_params_hash(case) else None


def save_record(records: Optional[str], case: Dict[str, object], row: Dict[str, object]) -> None:
    if not records or row.get("status") in ("not_run", None):
        return
    os.makedirs(records, exist_ok=True)
    write_json(os.path.join(records, f"{case['name']}.json"),
               dict(name=case["name"], factor=case["factor"], value=case["value"], overrides=case["overrides"],
                    params_hash=case_params_hash(case), git_commit=git_commit(), row=row))


def analyse(out_dir: str, case_list: List[Dict[str, object]], records: Optional[str] = None) -> Dict[str, object]:
    """Every case's metrics (postproc's numbers), the reference seeds' consistency with their
    own intervals, every configuration's relative error (mean over its seeds) with its 95 %
    interval from the pooled seed variance, and the convergence of each numerical choice."""
    rows = []
    for c in case_list:
        run = os.path.join(out_dir, c["name"], orifice_run_name(P.resolve("study", c["overrides"])["orifice_diameters"][0]))
        fill_s = os.path.join(out_dir, c["name"], "fill", "summary.json")
        row = dict(name=c["name"], factor=c["factor"], value=c["value"])
        stored = None if _case_finished(out_dir, c) else load_record(records, c)
        if stored is not None:
            row.update(stored, source="stored record")
            rows.append(row)
            continue
        if os.path.exists(os.path.join(run, "summary.json")):
            row.update(measure(run))
        elif os.path.exists(fill_s):
            fs = json.load(open(fill_s))
            row.update(status=fs["status"] if fs["status"] != "ok" else "incomplete", message=fs.get("message", "") or
                       ("" if fs["status"] != "ok" else "the fill is done, the discharge has not finished (running or killed)"),
                       max_overlap_fraction=fs.get("max_overlap_fraction"), dt=fs.get("dt"), n_particles=fs.get("n_inserted"))
        else:
            row.update(status="not_run", message="no output (not run, or the job wrote nothing: see its log)")
        if os.path.exists(fill_s):
            row["fill_cpu_seconds"] = json.load(open(fill_s)).get("wall_seconds")
        if _case_finished(out_dir, c):
            save_record(records, c, row)
        rows.append(row)
    refs = [r for r in rows if r["factor"] == "reference" and r.get("status") == "ok"]
    reference: Dict[str, Dict[str, float]] = {}
    for k in METRICS:      # the seeds against their own intervals: is there a seed effect?
        ok = [r for r in refs if _has(r, k)]
        if len(ok) >= 2:
            dofs = [r.get("mass_flow_rate_dof") if k == "mass_flow_rate" else None for r in ok]
            reference[k] = pooled_replicates([r[k] for r in ok], [r[f"{k}_ci95"] for r in ok],
                                             dofs=[d if _finite(d) and d >= 1 else None for d in dofs])
    pools = group_pools(rows)
    groups = group_table(rows, pools)
    by_group = {(e["factor"], e["value"]): e for e in groups}
    for r in rows:
        if r["factor"] == "reference" or r.get("status") != "ok":
            continue
        e = by_group[group_key(r)]          # a run carries its configuration's error
        for k in METRICS:
            if f"error_{k}" in e:
                for suffix in ("", "_ci95", "_distinguishable"):
                    r[f"error_{k}{suffix}"] = e[f"error_{k}{suffix}"]
                r["n_seeds"] = e["n_ok"]
        errs = [abs(r[f"error_{k}"]) for k in METRICS if f"error_{k}" in r]
        r["max_relative_error"] = max(errs) if errs else None
    for r in rows:
        ci, w = r.get("mass_flow_rate_ci95"), r.get("mass_flow_rate")
        cps = r.get("cpu_seconds_per_simulated_second")
        if r.get("status") == "ok" and ci and w and cps:
            window = r.get("t_simulated") or 0.0
            r["cpu_seconds_to_3pct"] = cps * window * (ci / (0.03 * w)) ** 2
    seeds = sorted(r["value"] for r in refs)
    return dict(rows=rows, reference=reference, reference_seeds=seeds,
                seed_variance={k: dict(sd=math.sqrt(p["s2"]) if p["dof"] else None, dof=p["dof"],
                                       sd_relative=(math.sqrt(p["s2"]) / abs(p["means"][REFERENCE_GROUP])
                                                    if p["dof"] and p["means"].get(REFERENCE_GROUP) else None))
                               for k, p in pools.items()},
                groups=groups, convergence=convergence(rows, pools), limits=stability_limits(rows))


REFERENCE_GROUP = ("reference", None)


def group_key(r: Dict[str, object]):
    """A configuration: (factor, value) for a case, :data:`REFERENCE_GROUP` for the preset's seeds."""
    return REFERENCE_GROUP if r["factor"] == "reference" else (r["factor"], r["value"])


def group_pools(rows: List[Dict[str, object]]) -> Dict[str, Dict[str, object]]:
    """Per metric, :func:`tubeflow.core.stats.one_way_pool` over every configuration's ok seeds: the
    seed-to-seed variance pooled over all replicated configurations (it holds the fill's memory
    and the runs' own errors)."""
    out = {}
    for k in METRICS:
        groups: Dict[object, List[float]] = {}
        for r in rows:
            if r.get("status") == "ok" and _finite(r.get(k)):
                groups.setdefault(group_key(r), []).append(float(r[k]))
        out[k] = one_way_pool(groups)
    return out


def _members(rows: List[Dict[str, object]], g) -> Dict[str, object]:
    """The runs of one configuration: all, the ok ones, their statuses, mean cost, largest overlap."""
    members = [r for r in rows if group_key(r) == g]
    ok = [r for r in members if r.get("status") == "ok"]
    cps = [r.get("cpu_seconds_per_simulated_second") for r in ok]
    return dict(members=members, ok=ok, statuses=sorted({str(r.get("status")) for r in members}),
                cpu_seconds_per_simulated_second=float(np.mean(cps)) if cps and all(_finite(x) for x in cps) else None,
                max_overlap_fraction=max([r["max_overlap_fraction"] for r in members if _finite(r.get("max_overlap_fraction"))],
                                         default=None))


def group_table(rows: List[Dict[str, object]], pools: Dict[str, Dict[str, object]]) -> List[Dict[str, object]]:
    """One entry per configuration: seeds, mean of every metric, error vs the reference with its interval."""
    out = []
    keys = []
    for r in rows:
        g = group_key(r)
        if g not in keys:
            keys.append(g)
    for g in keys:
        m = _members(rows, g)
        e = dict(factor=g[0], value=g[1], n_runs=len(m["members"]), n_ok=len(m["ok"]), statuses=m["statuses"],
                 cpu_seconds_per_simulated_second=m["cpu_seconds_per_simulated_second"],
                 max_overlap_fraction=m["max_overlap_fraction"])
        for k, pool in pools.items():
            if g in pool["means"]:
                e[k] = pool["means"][g]
                if g != REFERENCE_GROUP and pool["dof"] >= 1 and REFERENCE_GROUP in pool["means"]:
                    d = group_relative_difference(pool, g, REFERENCE_GROUP)
                    e[f"error_{k}"], e[f"error_{k}_ci95"], e[f"error_{k}_distinguishable"] = \
                        d["difference"], d["ci95"], d["distinguishable"]
        out.append(e)
    return out


def convergence(rows: List[Dict[str, object]], pools: Dict[str, Dict[str, object]]) -> Dict[str, object]:
    """Per numerical factor (:data:`NUMERICAL_FACTORS`): every value's relative difference to the
    most resolved value (flow rate, phi, wall stress; means over the value's seeds, intervals
    from the pooled seed variance, :func:`tubeflow.core.stats.group_relative_difference`); a value is
    converged when it ran ok and no quantity is distinguishable from any finer value that ran ok
    (:data:`FINER`); the cheapest converged value is the converged choice. The preset's own value
    is the reference seeds."""
    preset = P.resolve("study")
    out: Dict[str, object] = {}
    for factor, finest_value in NUMERICAL_FACTORS.items():
        values = sorted({float(r["value"]) for r in rows if r["factor"] == factor} | {float(preset[factor])})
        finest_g = (factor, finest_value)
        finest_ok = all(finest_g in pools[k]["means"] for k in CONVERGENCE_METRICS)
        if not finest_ok:
            out[factor] = dict(finest_value=finest_value, preset_value=preset[factor], values=[],
                               note="the most resolved case did not finish ok")
            continue
        table = []
        for v in values:
            is_preset = v == float(preset[factor])
            g = REFERENCE_GROUP if is_preset else next((group_key(r) for r in rows if r["factor"] == factor
                                                         and float(r["value"]) == v), (factor, v))
            m = _members(rows, g)
            ok = m["ok"]
            e = dict(value=g[1] if not is_preset else preset[factor], pooled=is_preset, n_seeds=len(ok),
                     statuses=m["statuses"] or ["not_run"],
                     cpu_seconds_per_simulated_second=m["cpu_seconds_per_simulated_second"],
                     max_overlap_fraction=m["max_overlap_fraction"])
            moved = []
            if g != finest_g:
                failed = [s for s in e["statuses"] if s not in ("ok", "not_run", "incomplete")]
                if failed:
                    moved.append(f"a run failed ({', '.join(failed)})")
                elif not ok:
                    moved.append("not run")
                for k in CONVERGENCE_METRICS:
                    pool = pools[k]
                    if ok and g in pool["means"] and pool["dof"] >= 1:
                        d = group_relative_difference(pool, g, finest_g)
                        e[f"difference_{k}"], e[f"difference_{k}_ci95"] = d["difference"], d["ci95"]
                        if d["distinguishable"]:
                            moved.append(k)
                    elif ok:
                        moved.append(f"{k} (not measured)")
            e["distinguishable"] = moved
            e["_group"], e["_ok"] = g, bool(ok) and not any(m.startswith(("a run failed", "not run")) for m in moved)
            table.append(e)
        # converged = the answer has stopped moving: no quantity distinguishable from any finer
        # value that ran ok (not only from the finest: a coarse value can sit inside the finest
        # one's wide interval and still differ from a better-resolved intermediate value)
        sign = FINER[factor]
        for e in table:
            against = []
            for f in table:
                if f is e or not f["_ok"] or sign * (float(f["value"]) - float(e["value"])) <= 0:
                    continue
                for k in CONVERGENCE_METRICS:
                    pool = pools[k]
                    if e["_ok"] and e["_group"] in pool["means"] and f["_group"] in pool["means"] and pool["dof"] >= 1:
                        if group_relative_difference(pool, e["_group"], f["_group"])["distinguishable"]:
                            against.append(f"{k} vs {f['value']}")
            e["distinguishable_from_finer"] = against
            e["converged"] = e["_ok"] and not against and not [m for m in e["distinguishable"] if m not in CONVERGENCE_METRICS]
        for e in table:
            e.pop("_group")
            e.pop("_ok")
        conv = [e for e in table if e["converged"] and _finite(e.get("cpu_seconds_per_simulated_second"))]
        cheapest = min(conv, key=lambda e: e["cpu_seconds_per_simulated_second"]) if conv else None
        out[factor] = dict(finest_value=finest_value, preset_value=preset[factor], values=table,
                           cheapest_converged=None if cheapest is None else cheapest["value"],
                           preset_converged=any(e["converged"] for e in table if e["pooled"]),
                           resolution={k: max([e.get(f"difference_{k}_ci95") or 0.0 for e in table], default=None)
                                       for k in CONVERGENCE_METRICS})
    return out


def stability_limits(rows: List[Dict[str, object]]) -> Dict[str, object]:
    """Where each method fails: the guards' statuses per factor, and 'ok but far off' runs."""
    def of(factor):
        return sorted([r for r in rows if r["factor"] == factor], key=lambda r: float(r["value"]))
    out: Dict[str, object] = {}
    bad = [r for r in of("dt_safety") if r.get("status") not in ("ok", "not_run", "incomplete")]
    out["dt_safety_failures"] = [dict(value=r["value"], status=r.get("status"), message=r.get("message")) for r in bad]
    out["young_modulus_failures"] = [dict(value=r["value"], status=r.get("status"),
                                          max_overlap_fraction=r.get("max_overlap_fraction"))
                                     for r in of("young_modulus") if r.get("status") not in ("ok", "not_run", "incomplete")]
    out["scale_clogged"] = [dict(value=r["value"], status=r.get("status")) for r in of("tube_to_particle_ratio")
                            if r.get("status") == "clogged"]
    # a run that reports ok but is far off the reference would be silent garbage
    out["silent_garbage"] = [r["name"] for r in rows if r.get("status") == "ok" and r["factor"] in ("dt_safety",)
                             and abs(r.get("error_mass_flow_rate", 0.0)) > 0.25]
    out["not_run"] = [r["name"] for r in rows if r.get("status") in ("not_run", "incomplete")]
    return out


def cost_only(out_dir: str) -> List[Dict[str, object]]:
    """Stiff particles (1 GPa and the thesis' 75.8 GPa) are too costly to run here: measure
    their cost from the scene's --dry-run (dt from eq. 18-20 and a timed sample of a dense bed)."""
    rows = []
    for e in (1e9, 75.8e9):
        path = os.path.join(out_dir, f"cost_only_E{e:.3g}.json")
        if not os.path.exists(path):
            cmd = launch.scene_command(SCENE, ["--preset", "study", "--dry-run", "--set", f"young_modulus={e!r}"])
            proc = launch.run(cmd)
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
            "fill_cpu_seconds", "max_overlap_fraction"]
    for k in METRICS:
        cols += [k, f"{k}_ci95"]
    for k in METRICS:
        cols += [f"error_{k}", f"error_{k}_ci95", f"error_{k}_distinguishable"]
    cols += ["max_relative_error", "message"]
    csv_path = os.path.join(out_dir, "study.csv")
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{r[k]:.6g}" if isinstance(r.get(k), float) else r.get(k, "")) for k in cols})
    write_json(os.path.join(out_dir, "study.json"), {k: v for k, v in result.items()})
    pareto(rows, result.get("reference", {}), os.path.join(out_dir, "study_pareto.png"))
    write_markdown(result, os.path.join(out_dir, "study.md"))
    publish(out_dir, docs, ("study.csv", "study.json", "study_pareto.png", "study.md"))


def _pct(x, h=None, dist=None) -> str:
    if not _finite(x):
        return "–"
    s = f"{100 * x:+.1f}"
    if _finite(h):
        s += f" ± {100 * h:.1f}"
    s += " %"
    return f"**{s}**" if dist else s


def write_markdown(result: Dict[str, object], path: str) -> None:
    """docs/study.md: the seed effect, every configuration's errors with intervals, the
    convergence tables, the failures."""
    ref = result.get("reference", {})
    sv = result.get("seed_variance", {})
    L = ["# Speed against accuracy (generated by `python3 -m drivers.study`)", "",
         "Reference: the `study` preset (D = 8 mm, L = 2 D under a 0.5 D head, d = 1 mm, D_o = 5 mm, recirculating "
         "feed, every run stopped at a ±3 % flow-rate interval), seeds "
         f"{', '.join(str(s) for s in result.get('reference_seeds', []))}. Every ± is a 95 % interval; **bold** = "
         "distinguishable from zero.", "",
         "**The steady flow remembers its fill.** The reference seeds scatter more than their own intervals allow "
         "(Q against χ²_{n−1}, `tubeflow.core.stats.pooled_replicates`), so a configuration is the mean over its seeds "
         "and every difference takes its interval from the seed-to-seed variance pooled over all replicated "
         "configurations (`tubeflow.core.stats.one_way_pool`, `group_relative_difference`; coverage: "
         "tests/test_coverage_study.py).", "",
         "| quantity | reference mean (seeds) | seeds vs own intervals: Q (p) | seed-to-seed sd, pooled (dof) |",
         "|---|---|---|---|"]
    for k, r in ref.items():
        v = sv.get(k, {})
        sd = f"{100 * v['sd_relative']:.1f} % ({v['dof']})" if v.get("sd_relative") is not None else "–"
        L.append(f"| {k} | {r['mean']:.5g} | {r['q']:.1f} ({r['p_consistent']:.3f}) | {sd} |")
    L += ["", "## Every configuration against the reference (mean over its seeds)", "",
          "| factor | value | seeds ok / run | W error | φ error | wall σ error | centre v error | CPU s / sim s | max overlap (d) |",
          "|---|---|---|---|---|---|---|---|---|"]
    for e in result.get("groups", []):
        if e["factor"] == "reference":
            L.append(f"| reference | preset | {e['n_ok']} / {e['n_runs']} | W = {1e3 * (e.get('mass_flow_rate') or float('nan')):.3f} g/s "
                     f"| φ = {e.get('packing_fraction') or float('nan'):.4f} | σ_w = {e.get('wall_normal_stress') or float('nan'):.1f} Pa | | "
                     f"{e.get('cpu_seconds_per_simulated_second') or float('nan'):.0f} | {e.get('max_overlap_fraction') or float('nan'):.3f} |")
            continue
        cells = [_pct(e.get(f"error_{k}"), e.get(f"error_{k}_ci95"), e.get(f"error_{k}_distinguishable"))
                 for k in ("mass_flow_rate", "packing_fraction", "wall_normal_stress", "centre_velocity")]
        cps, ov = e.get("cpu_seconds_per_simulated_second"), e.get("max_overlap_fraction")
        status = "" if e["statuses"] == ["ok"] else f" ({', '.join(e['statuses'])})"
        L.append(f"| {e['factor']} | {e['value']} | {e['n_ok']} / {e['n_runs']}{status} | " + " | ".join(cells) +
                 f" | {cps:.0f} |" if _finite(cps) else f"| {e['factor']} | {e['value']} | {e['n_ok']} / {e['n_runs']}{status} | " + " | ".join(cells) + " | – |")
        L[-1] += f" {ov:.3f} |" if _finite(ov) else " – |"
    L += ["", "## Convergence of the numerical choices (difference to the most resolved value)", ""]
    for factor, c in result.get("convergence", {}).items():
        L += [f"### {factor} (most resolved: {c.get('finest_value')}; preset: {c.get('preset_value')})", ""]
        if not c.get("values"):
            L += [c.get("note", "no data"), ""]
            continue
        L += ["| value | seeds | ΔW | Δφ | Δσ_w | CPU s / sim s | max overlap (d) | converged |", "|---|---|---|---|---|---|---|---|"]
        for e in c["values"]:
            tag = " (preset)" if e["pooled"] else ""
            cps, ov = e.get("cpu_seconds_per_simulated_second"), e.get("max_overlap_fraction")
            L.append(f"| {e['value']}{tag} | {e['n_seeds']} ({', '.join(e['statuses'])}) | " +
                     " | ".join(_pct(e.get(f"difference_{k}"), e.get(f"difference_{k}_ci95"),
                                     k in e.get("distinguishable", [])) for k in CONVERGENCE_METRICS) +
                     f" | {cps:.0f} |" if _finite(cps) else f"| {e['value']}{tag} | {e['n_seeds']} ({', '.join(e['statuses'])}) | – | – | – | – |")
            L[-1] += (f" {ov:.3f} |" if _finite(ov) else " – |") + \
                (" yes |" if e["converged"] else f" no: {', '.join(e['distinguishable'] + e.get('distinguishable_from_finer', []))} |")
        res = c.get("resolution") or {}
        L += ["", f"Cheapest converged value: **{c.get('cheapest_converged')}**; the preset's value converged: "
              f"{'yes' if c.get('preset_converged') else 'no'}; resolution (largest half-width): " +
              ", ".join(f"{k} ±{100 * v:.1f} %" for k, v in res.items() if v) + ".", ""]
    lim = result.get("limits", {})
    L += ["## Failures (the guards' statuses) and cases not run", "", "```", json.dumps(lim, indent=1), "```", ""]
    with open(path, "w") as fh:
        fh.write("\n".join(L))


def pareto(rows: List[Dict[str, object]], reference: Dict[str, object], path: str) -> None:
    """Error vs cost with 95 % error bars, one marker per factor (filled: distinguishable from
    zero); failed cases listed beside the chart with their status."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    factors = sorted({r["factor"] for r in rows if r.get("status") == "ok" and r["factor"] != "reference"})
    markers = "osD^v<>ph*XP"
    fig, (ax, ax2, side) = plt.subplots(1, 3, figsize=(15, 5.5), gridspec_kw=dict(width_ratios=[2.2, 2.2, 1.4]))
    for k, fac in enumerate(factors):
        ok = [r for r in rows if r["factor"] == fac and r.get("status") == "ok" and r.get("cpu_seconds_per_simulated_second")]
        for a, key in ((ax, "mass_flow_rate"), (ax2, "packing_fraction")):
            pts = [r for r in ok if _finite(r.get(f"error_{key}"))]
            if not pts:
                continue
            x = [r["cpu_seconds_per_simulated_second"] for r in pts]
            y = [100 * r[f"error_{key}"] for r in pts]
            e = [100 * r[f"error_{key}_ci95"] for r in pts]
            col = f"C{k % 10}"
            a.errorbar(x, y, yerr=e, fmt="none", ecolor=col, elinewidth=1, capsize=2)
            for r, xi, yi in zip(pts, x, y):
                a.scatter([xi], [yi], marker=markers[k % len(markers)], s=45, edgecolors=col,
                          facecolors=col if r.get(f"error_{key}_distinguishable") else "none",
                          label=fac if r is pts[0] else None)
                a.annotate(f"{r['value']:g}" if isinstance(r["value"], (int, float)) else str(r["value"]), (xi, yi),
                           fontsize=7, xytext=(3, 3), textcoords="offset points")
    for a, key, name in ((ax, "mass_flow_rate", "flow rate"), (ax2, "packing_fraction", "packing fraction")):
        ref = reference.get(key)
        if ref:
            band = 100 * ref["ci95"] / abs(ref["mean"])
            a.axhspan(-band, band, color="grey", alpha=0.2, label="reference ±95 %")
        a.axhline(0.0, color="grey", lw=0.8)
        a.set_xscale("log")
        a.set_xlabel("CPU seconds per simulated second (one core)")
        a.set_ylabel(f"{name} error vs the pooled reference (%)")
    ax.set_title("flow rate (filled: distinguishable from 0)")
    ax2.set_title("packing fraction")
    ax.legend(fontsize=7, loc="best", ncol=2)
    side.axis("off")
    failed = [r for r in rows if r.get("status") not in ("ok", "cost_only", "not_run", "incomplete")]
    lines = ["failed runs (status from the guards):"] + \
        [f"  x {r['factor']} = {r['value']:g}: {r.get('status')}" if isinstance(r["value"], (int, float))
         else f"  x {r['factor']} = {r['value']}: {r.get('status')}" for r in failed]
    notrun = [r for r in rows if r.get("status") in ("not_run", "incomplete")]
    if notrun:
        lines += ["", f"not run at this resolution: {len(notrun)} case(s)"]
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
    ap.add_argument("--records", default=RECORDS,
                    help="compact per-case results, committed: finished cases are not re-run ('' = off)")
    args = ap.parse_args(argv)
    try:
        # one run per output folder (tubeflow.core.runlock): a second study on it refuses at once
        with runlock.hold(args.out, "drivers.study"):
            return _run(args)
    except StateError as exc:
        print(f"[study] error: {exc}", file=sys.stderr, flush=True)
        return EXIT_STATE


def _run(args) -> int:
    """:func:`main` under the output folder's lock."""
    out = os.path.abspath(args.out)
    case_list = cases()
    if args.only:
        keep = set(args.only.split(",")) | {"reference"}
        case_list = [c for c in case_list if c["factor"] in keep]
    if not args.analyse_only:
        todo = [c for c in case_list if not _case_finished(out, c) and load_record(args.records or None, c) is None]
        if todo:
            table = os.path.join(out, "study.table")
            write_table(todo, out, table)
            print(f"[study] running {len(todo)} case(s) with yade-batch -j {args.jobs} (logs in {out})", flush=True)
            run_batch(table, out, args.jobs)
    result = analyse(out, cases() if args.only else case_list, records=args.records or None)
    result["rows"].extend(cost_only(out))
    write_outputs(result, out, args.docs or None)
    for r in result["rows"]:
        err = r.get("error_mass_flow_rate")
        print(f"[study] {r['name']:<40s} {r.get('status', ''):<18s} "
              f"W err {100 * err:+6.1f} %  " if err is not None else f"[study] {r['name']:<40s} {r.get('status', ''):<18s} ", end="")
        print(f"cost {r.get('cpu_seconds_per_simulated_second') or float('nan'):8.1f} CPU s/s  "
              f"to3% {r.get('cpu_seconds_to_3pct') or float('nan'):8.1f} s  overlap {r.get('max_overlap_fraction') or float('nan'):.4f}")
    print(f"[study] limits: {json.dumps(result['limits'])}")
    for factor, c in result["convergence"].items():
        print(f"[study] {factor}: cheapest converged {c.get('cheapest_converged')} "
              f"(most resolved {c.get('finest_value')}, preset {c.get('preset_value')})")
    print(f"[study] wrote {out}/study.csv, study.json, study_pareto.png, study.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())

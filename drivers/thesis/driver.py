"""Runs the thesis' run cases at scaled cost as resumable groups and records each case.

The thesis' own regime at scaled cost: its run cases as resumable groups, each
thesis figure one command, compact results committed under ``docs/thesis/``.

    /usr/bin/python3 -m drivers.thesis run [FIGURE ...] [--jobs 2] [--out runs/thesis]
                                           [--docs docs/thesis] [--scale thesis|tiny] [--groups G,...]
                                           [--orifices MM,...] [--carry campaigns/carry]
    /usr/bin/python3 -m drivers.thesis plan [FIGURE ...]     (cases, budgets, cost estimates; runs nothing)
    /usr/bin/python3 -m drivers.thesis map                   (the figure map from the stored records only)
    /usr/bin/python3 -m drivers.thesis records [FIGURE ...]  (rewrite the records of finished run folders)
    /usr/bin/python3 -m drivers.thesis restate               (stored records' flow-rate intervals by the current rule)
    (./run_all.sh thesis [FIGURE] calls ``run``)

The system is the thesis' (section 4.2.3): d = 600 / 475 / 300 um in the 7.747 mm tube, tubes of
5 / 7.747 / 10.922 mm at d = 600 um, Table 4.1's material with E softened (the ``thesis_scaled``
preset), the recirculating short tube for the flow rate and the profiles, the thesis' 75 mm tube
for the wall stress. A *group* is one filled state and its orifices (one table for
:mod:`drivers.campaign`, which fills once, skips finished cases and resumes killed ones); a
*case* is one orifice's discharge, given a time budget of ``case_cpu_hours`` (default 1) at the
measured speed (:data:`SPEED_PARTICLE_STEPS`): the budget sets ``discharge_time_max``, and the
warm-up and minimum window are one and two inventory turnovers where the budget holds them,
less where it does not (the record says how many turnovers its window held).

Each finished case leaves a compact record ``docs/thesis/cases/GROUP/orifice_X.json``: postproc's
per-run record (:func:`postproc.report.run_record`: flow rate, packing, profile fit, shear band,
wall stress / Janssen, contacts), the run's cost, and the hash of its parameters; a record is
reused (the case not re-run) only for the same parameters, so the campaign can be completed
piecewise on fresh machines. The groups, budgets and the record store are
:mod:`drivers.thesis.cases`; :mod:`drivers.thesis.figure_map` builds the figure map
(``docs/thesis/README.md``) from the records alone.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import sys
from typing import Dict, List, Optional, Sequence

os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")   # as drivers.campaign: SWMR readers need no locks

from drivers import campaign  # noqa: E402

from drivers.thesis import carry  # noqa: E402
from tubeflow.core import cli, params as P  # noqa: E402
from tubeflow.core.flowrate import StoppingRule, interval_statement  # noqa: E402
from tubeflow.core.provenance import git_commit  # noqa: E402
from tubeflow.core import runlock  # noqa: E402
from tubeflow.core.runfiles import EXIT_STATE, StateError, orifice_run_name, read_json  # noqa: E402
from drivers.thesis.cases import (DOCS, FIGURE_ORDER, GROUPS, PRESET, ROOT, SCALES, THESIS_YOUNG_MODULUS,  # noqa: E402
                                  TINY_ORIFICES, ThesisError, figure_groups, load_record, params_hash, plan_case,
                                  plan_table, save_record)
from drivers.thesis.figure_map import write_map  # noqa: E402


#: every run's per-run analyses (postproc.report.run_record steps)
RECORD_STEPS = ("flowrate", "tube_packing", "velocity", "walls", "contacts")


def _compact(record: Dict[str, object]) -> Dict[str, object]:
    """postproc's run record without machine paths and raw data tables."""
    return {k: v for k, v in record.items() if k not in ("folder", "sweep", "data")}


#: the profile arrays kept in a record (for the figure map's figures): ring velocity / packing, wall stress
PROFILE_COLUMNS = {"velocity": ("r", "r_lower", "r_upper", "velocity", "velocity_ci95", "phi", "phi_ci95", "fitted"),
                   "walls": ("z", "depth", "normal_stress", "normal_stress_ci95", "shear_stress", "shear_stress_ci95",
                             "used_in_fit")}


def _profiles(raw: Dict[str, object]) -> Dict[str, Dict[str, list]]:
    out: Dict[str, Dict[str, list]] = {}
    for key, cols in PROFILE_COLUMNS.items():
        prof = (raw.get(key) or {}).get("profile")
        if prof:
            out[key] = {c: [None if (isinstance(x, float) and not math.isfinite(x)) else x
                            for x in (v.tolist() if hasattr(v, "tolist") else list(v))]
                        for c, v in ((c, prof[c]) for c in cols if c in prof)}
    return out


def resume_time(run_dir: str, group: str) -> Optional[float]:
    """The simulated time the last process of a case resumed from (its campaign log's
    "resume D_o = ... at t = X s" line), None if the last process started from the fill."""
    log = os.path.join(os.path.dirname(run_dir), "campaign", "logs", f"{group}_{os.path.basename(run_dir)}.log")
    if not os.path.exists(log):
        return None
    found = None
    with open(log, errors="replace") as fh:
        for line in fh:
            m = re.search(r"resume D_o = [0-9.]+ mm at t = ([0-9.eE+-]+) s", line)
            if m:
                found = float(m.group(1))
    return found


def resumed_without_cpu(summary: Dict[str, object], resumed_at: Optional[float] = None) -> bool:
    """Whether a discharge summary's CPU seconds cover only the last process of a resumed run:
    said so by the scene (``cpu_seconds_complete`` False), or, in summaries written before the
    scene said it, a resume in the case's log (``resumed_at``), or CPU below 30 % of the wall
    time on one thread (no share of a core on this two-core machine was ever that small:
    0.45-1.0 with up to four jobs)."""
    if "cpu_seconds_complete" in summary:
        return not summary["cpu_seconds_complete"]
    if resumed_at is not None:
        return True
    cpu, wall = summary.get("cpu_seconds"), summary.get("wall_seconds")
    return bool(cpu is not None and wall and summary.get("threads", 1) == 1 and cpu < 0.3 * wall)


def make_record(run_dir: str, plan: Dict[str, object]) -> Dict[str, object]:
    """The compact record of one finished run folder: summary, postproc's run record, cost."""
    from postproc.io import load_run
    from postproc.report import Options, analyse_run
    s = read_json(os.path.join(run_dir, "summary.json"))
    rec: Dict[str, object] = dict(group=plan["group"], orifice_diameter=plan["orifice_diameter"],
                                  params_hash=params_hash(plan["params"]), git_commit=git_commit(),
                                  status=s["status"], stop_reason=s.get("stop_reason"), message=s.get("message", ""))
    if s.get("stop_check_time") is not None:
        rec["stop_check"] = dict(time=s["stop_check_time"], period=s.get("stop_check_period"))
    cost = {k: s.get(k) for k in ("n_inserted", "dt", "t_simulated", "cpu_seconds_per_simulated_second",
                                  "particle_steps_per_second", "max_overlap_fraction", "wall_seconds")}
    rec["feed"] = dict(placement=plan["params"].get("reinsertion_placement"),
                       reinsertion_velocity=plan["params"].get("reinsertion_velocity"),
                       max_pending_fraction=plan["params"].get("max_pending_fraction"),
                       feed_max_pending=s.get("max_pending"), n_reinserted=s.get("n_reinserted"))
    cps, t = cost.get("cpu_seconds_per_simulated_second"), cost.get("t_simulated")
    cost["cpu_seconds"] = cps * t if cps is not None and t is not None else None
    cost["cpu_seconds_source"] = "process CPU time"
    resumed_at = resume_time(run_dir, plan["group"])
    if cost["cpu_seconds"] is not None and resumed_without_cpu(s, resumed_at):
        # a run resumed from a checkpoint that did not carry its CPU seconds counted its last
        # process only: scaled to the whole simulated time at that process's CPU per simulated
        # second where the resume time is known, else bounded by the wall time (one thread cannot
        # use more CPU than wall time)
        if resumed_at is not None and t and t > resumed_at:
            cost["cpu_seconds"] = cost["cpu_seconds"] * t / (t - resumed_at)
            cost["cpu_seconds_source"] = (f"estimated: the last process's CPU per simulated second over the whole "
                                          f"run (resumed at t = {resumed_at:g} s before CPU seconds were checkpointed)")
        else:
            cost["cpu_seconds"] = s["wall_seconds"]
            cost["cpu_seconds_source"] = ("wall time: resumed before CPU seconds were checkpointed "
                                          "(an upper bound; the process counted its own run only)")
        cost["cpu_seconds_per_simulated_second"] = cost["cpu_seconds"] / t if t else None
    if cost["cpu_seconds"] is not None:
        # like for like: the same particles and simulated time at Table 4.1's stiffness, where the
        # Rayleigh step (eq. 18) is sqrt(E_thesis / E) shorter
        cost["thesis_stiffness_cpu_seconds"] = cost["cpu_seconds"] * math.sqrt(THESIS_YOUNG_MODULUS /
                                                                              plan["params"]["young_modulus"])
    fill = os.path.join(os.path.dirname(run_dir), "fill", "summary.json")
    if os.path.exists(fill):
        cost["fill_wall_seconds"] = read_json(fill).get("wall_seconds")
    rec["cost"] = cost
    rec["plan"] = {k: plan[k] for k in ("particles", "dt", "t_max", "t_expected", "expected_turnover",
                                        "cpu_seconds_estimate")}
    rec["young_modulus"] = plan["params"]["young_modulus"]
    rec["friction_pp"], rec["friction_pw"] = plan["params"]["friction_pp"], plan["params"]["friction_pw"]
    rec["seed"] = plan["params"]["seed"]
    if s["status"] == "ok" and s.get("steady_window"):
        res = analyse_run(load_run(run_dir), set(RECORD_STEPS), Options())
        rec["run"] = _compact(res.record)
        rec["profiles"] = _profiles(res.raw)
        if plan["params"].get("feed") == "batch" and res.raw.get("flowrate"):
            # the thesis' "flow rate constant while the funnel empties": W against the inventory
            from postproc.flowrate import analyse_flow_rate_vs_level
            rec["run"]["flow_rate_vs_level"] = analyse_flow_rate_vs_level(load_run(run_dir).samples, res.raw["flowrate"])
        win = rec["run"].get("steady_window") or [0.0, 0.0]
        w = rec["run"].get("mass_flow_rate")
        inventory = (s.get("n_inserted") or 0) * plan["params"]["density"] * math.pi * plan["params"]["particle_diameter"] ** 3 / 6
        rec["window_turnovers"] = (w * (win[1] - win[0]) / inventory) if w and inventory else None
        # the bed's free surface over the window: at large orifices the constant inventory is
        # partly airborne (the feed's rain, the stream below the plate) and the bed may sink into
        # the tube, so a low tube packing fraction is then not a dilute tube flow
        if "free_surface" in res.raw:        # read once, by the walls analysis over the same window
            rec["free_surface"] = res.raw["free_surface"]
        else:
            from postproc.waves import free_surface
            try:
                rec["free_surface"] = free_surface(load_run(run_dir).samples, win if win[1] > win[0] else None)
            except Exception as exc:        # a run without slab samples: say so, keep the record
                rec["free_surface"] = dict(error=str(exc))
    return rec


def restate_interval(rec: Dict[str, object], params: Dict[str, object]) -> bool:
    """Re-derive a stored record's reported flow-rate interval from its stored batch-means
    half-width by the current stopping rule (:meth:`tubeflow.core.flowrate.StoppingRule.report`):
    a record made before the rule reported h itself for a stop at the first check the minimum
    window time allowed (h well below the target) carries max(h, f W) instead. The stop time is
    the record's ``stop_check`` (the scene's check) or else its simulated time (a step or two
    later, with 2 dt of slack: errs towards "the interval chose"), the warm-up end its window's
    start ``run.record[0]``; ``params``
    are the case's (hash-checked by the caller). Returns True if the record changed; a second
    call changes nothing."""
    run = rec.get("run") or {}
    h, w, dof = (run.get(k) for k in ("mass_flow_rate_ci95_batch_means", "mass_flow_rate", "mass_flow_rate_dof"))
    cost = rec.get("cost") or {}
    target = params.get("target_ci95_fraction")
    if rec.get("stop_reason") != "ci_target" or None in (h, w, dof, target) or not run.get("record"):
        return False
    rule = StoppingRule(float(target), min_time=float(params["min_discharge_time"]))
    check = rec.get("stop_check") or {}
    first = rule.first_time_check_of(float(run["record"][0]), check.get("time"), check.get("period"),
                                     float(cost["t_simulated"]), float(params["stop_check_interval"]),
                                     float(cost.get("dt") or 0.0))
    rep = rule.report(dict(mass_flow_rate=w, mass_flow_rate_ci95=h, dof=dof), first)
    chose = rep["stopping_rule"]["interval_chose_stop"]
    new = dict(mass_flow_rate_ci95=rep["mass_flow_rate_ci95"], mass_flow_rate_interval=interval_statement(target, chose))
    if all(run.get(k) == v for k, v in new.items()):
        return False
    if run.get("mass_flux") is not None and run.get("mass_flow_rate_ci95") != new["mass_flow_rate_ci95"]:
        new["mass_flux_ci95"] = run["mass_flux"] * new["mass_flow_rate_ci95"] / w
    run.update(new)
    return True


def restate(records: str, scale: str = "thesis") -> int:
    """:func:`restate_interval` on every stored record whose parameters are its case's current
    ones (others are left as they are: the map does not use them); prints what changed."""
    from drivers.thesis.figure_map import load_records
    n = 0
    for group, recs in load_records(records).items():
        for rec in recs:
            if group not in GROUPS:
                continue
            pl = plan_case(GROUPS[group], rec["orifice_diameter"], scale)
            if rec.get("params_hash") != params_hash(pl["params"]):
                continue
            old = rec["run"].get("mass_flow_rate_ci95") if rec.get("run") else None
            if restate_interval(rec, pl["params"]):
                path = rec.pop("_file")
                save_record(records, rec)
                print(f"[thesis] {path}: W half-width {old * 1e3:.4g} -> {rec['run']['mass_flow_rate_ci95'] * 1e3:.4g} g/s "
                      f"({rec['run']['mass_flow_rate_interval']})", flush=True)
                n += 1
    print(f"[thesis] {n} record(s) restated", flush=True)
    return 0


# ---------------------------------------------------------------------------------- running
def write_group_table(plans: List[Dict[str, object]], out: str, path: str) -> None:
    """A campaign table (yade-batch format) with one line per case of one group."""
    keys = sorted({k for pl in plans for k in pl["explicit"]})
    with open(path, "w") as fh:
        fh.write("# generated by drivers.thesis: one group, one fill, one line per orifice\n")
        fh.write(" ".join(["description", "preset", "out", "stage"] + keys) + "\n")
        for pl in plans:
            row = [f"{pl['group']}_{orifice_run_name(pl['orifice_diameter'])}", repr(PRESET), repr(out), "'discharge'"]
            for k in keys:
                v = pl["explicit"].get(k, pl["params"][k])
                row.append(repr(v).replace(" ", ""))
            fh.write(" ".join(row) + "\n")


def run(figures: Sequence[str], out_root: str, jobs: int = 2, records: Optional[str] = DOCS + "/cases",
        scale: str = "thesis", only_groups: Optional[Sequence[str]] = None,
        only_orifices: Optional[Sequence[float]] = None, carry_root: Optional[str] = None) -> int:
    """Run the groups of ``figures`` (skipping cases with a stored record), record each case as
    its job ends (not only when the whole campaign does); ``only_orifices`` (m) restricts every
    group to those of its orifices (each must belong to at least one of the groups); the state carried in ``carry_root`` (:mod:`drivers.thesis.carry`)
    for the cases to run is unpacked first (thesis scale only: the carried state is the campaign's).
    Returns 0 when every case has a record, 1 otherwise."""
    names = figure_groups(figures)
    if only_groups:
        unknown = [g for g in only_groups if g not in GROUPS]
        if unknown:
            raise ThesisError(f"unknown group(s) {unknown}; allowed: {', '.join(GROUPS)}")
        names = [g for g in names if g in only_groups] or list(only_groups)

    def orifices_of(grp):
        return TINY_ORIFICES if scale == "tiny" else grp.orifices
    if only_orifices:
        known = {round(o, 7) for n in names for o in orifices_of(GROUPS[n])}
        bad = [o for o in only_orifices if round(o, 7) not in known]
        if bad:
            raise ThesisError(f"--orifices {', '.join(f'{o * 1e3:g}' for o in bad)} mm: not an orifice of "
                              f"{', '.join(names)}; allowed: {', '.join(f'{o * 1e3:g}' for o in sorted(known))} mm")
    missing = 0
    for name in names:
        grp = GROUPS[name]
        plans = [plan_case(grp, o, scale) for o in orifices_of(grp)
                 if not only_orifices or round(o, 7) in {round(x, 7) for x in only_orifices}]
        if not plans:
            continue
        out = os.path.join(out_root, name)
        todo = [pl for pl in plans if load_record(records, pl) is None]
        if not todo:
            print(f"[thesis] {name}: every case has a stored record", flush=True)
            continue
        os.makedirs(out, exist_ok=True)
        if carry_root and scale == "thesis" and os.path.isdir(carry_root):
            # a fresh machine: the fill and checkpoints an earlier machine packed (drivers.thesis.carry)
            wanted = {name: [orifice_run_name(pl["orifice_diameter"]) for pl in todo]}
            for line in carry.unpack(carry_root, out_root, only=wanted):
                print(f"[thesis] carry: {line}", flush=True)
        table = os.path.join(out, "cases.table")
        write_group_table(todo, out, table)
        est = sum(pl["cpu_seconds_estimate"] for pl in todo)
        print(f"[thesis] {name}: {len(todo)} case(s), ~{len(todo) and todo[0]['particles']:.0f} particles, "
              f"estimate {est / 3600:.2f} CPU-h", flush=True)
        run_dirs = {os.path.realpath(os.path.join(out, orifice_run_name(pl["orifice_diameter"]))): pl for pl in todo}
        recorded = set()

        def record_now(case, _status):
            # each case's record as its job ends (called within campaign.run, in this iteration):
            # a driver stopped later loses none
            rd = os.path.realpath(case.run_dir)
            if rd in run_dirs and _record_case(name, run_dirs[rd], out_root, records):
                recorded.add(rd)
        campaign.run(table, jobs=jobs, state=os.path.join(out, "campaign"), on_case_end=record_now)
        for rd, pl in run_dirs.items():
            if rd not in recorded and not _record_case(name, pl, out_root, records):
                missing += 1
    return 1 if missing else 0


def _record_case(name: str, pl: Dict[str, object], out_root: str, records: Optional[str]) -> bool:
    """Store the record of one finished case of group ``name`` (False, and a message, when its run
    left no summary)."""
    run_dir = os.path.join(out_root, name, orifice_run_name(pl["orifice_diameter"]))
    if not os.path.exists(os.path.join(run_dir, "summary.json")):
        print(f"[thesis] {name} {orifice_run_name(pl['orifice_diameter'])}: no summary (see the campaign logs)",
              flush=True)
        return False
    rec = make_record(run_dir, pl)
    if records:
        save_record(records, rec)
    print(f"[thesis] {name} {orifice_run_name(pl['orifice_diameter'])}: {rec['status']}"
          + (f", W = {rec['run']['mass_flow_rate'] * 1e3:.4g} +- {rec['run']['mass_flow_rate_ci95'] * 1e3:.2g} g/s"
             if rec.get("run") and rec["run"].get("mass_flow_rate") else ""), flush=True)
    return True


def rerecord(figures: Sequence[str], out_root: str, records: str, scale: str = "thesis",
             only_groups: Optional[Sequence[str]] = None, only_orifices: Optional[Sequence[float]] = None) -> int:
    """(Re)write the record of every finished case of ``figures`` found under ``out_root`` (after a
    driver was killed once its runs had finished, or to add what a newer record holds);
    ``only_groups`` / ``only_orifices`` (m) restrict it as for :func:`run`."""
    unknown = [g for g in (only_groups or ()) if g not in GROUPS]
    if unknown:
        raise ThesisError(f"unknown group(s) {unknown}; allowed: {', '.join(GROUPS)}")
    n = 0
    for name in figure_groups(figures):
        if only_groups and name not in only_groups:
            continue
        grp = GROUPS[name]
        for o in (TINY_ORIFICES if scale == "tiny" else grp.orifices):
            if only_orifices and round(o, 7) not in {round(x, 7) for x in only_orifices}:
                continue
            pl = plan_case(grp, o, scale)
            run_dir = os.path.join(out_root, name, orifice_run_name(o))
            if not os.path.exists(os.path.join(run_dir, "summary.json")):
                continue
            meta = os.path.join(out_root, name, "fill", "fill_meta.json")
            if os.path.exists(meta) and read_json(meta).get("fill_hash") != P.fill_hash(pl["params"]):
                print(f"[thesis] {name} {orifice_run_name(o)}: made with other fill parameters, skipped", flush=True)
                continue
            save_record(records, make_record(run_dir, pl))
            n += 1
    print(f"[thesis] {n} record(s) written", flush=True)
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m drivers.thesis", description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=("run", "plan", "map", "records", "restate"),
                    help="run: run and record; plan: list the cases; map: the figure map from the records; "
                         "records: (re)write the records of finished run folders; restate: re-derive the stored "
                         "records' reported flow-rate intervals by the current stopping rule")
    ap.add_argument("figures", nargs="*", help=f"figures (default: all): {', '.join(FIGURE_ORDER)}")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "thesis"))
    ap.add_argument("--docs", default=None, help="where records, the figure map and figures go "
                    "(default docs/thesis; with --scale tiny OUT/docs, so test-size records never mix with the campaign's)")
    ap.add_argument("--scale", default="thesis", choices=SCALES, help="'tiny': every group at test size (seconds)")
    ap.add_argument("--groups", default="", help="comma-separated groups to run or re-record (default: the figures' groups)")
    ap.add_argument("--orifices", default="", help="comma-separated orifice diameters in mm: run only these "
                    "of each group (default: all)")
    ap.add_argument("--carry", default=carry.CARRY, help="state carried from another machine (drivers.thesis.carry), "
                    "unpacked before the cases run ('' for none; never at --scale tiny)")
    args = ap.parse_args(argv)
    figures = args.figures or list(FIGURE_ORDER)
    if args.docs is None:
        args.docs = DOCS if args.scale == "thesis" else os.path.join(args.out, "docs")
    if args.jobs < 1:
        print(f"[thesis] --jobs {args.jobs}: allowed range [1, +inf)", file=sys.stderr)
        return 2
    if args.carry and args.carry != carry.CARRY and not os.path.isdir(args.carry):
        # the default folder may be absent (nothing carried, or pruned); a folder asked for must exist
        print(f"[thesis] --carry {args.carry!r}: no such folder (allowed: an existing folder, or '' for none)",
              file=sys.stderr)
        return 2
    records = os.path.join(args.docs, "cases") if args.docs else None
    try:
        if args.command == "plan":
            rows = plan_table(figures, args.scale, records)
            for r in rows:
                print(f"{r['group']:<24s} D_o {r['orifice_diameter'] * 1e3:5.2f} mm  N {r['particles']:6d}  "
                      f"t_max {r['t_max']:5.2f} s  turnover {r['expected_turnover']:5.2f} s  "
                      f"warm-up {r['warmup_turnovers']:.2f}  window >= {r['min_window_turnovers']:.2f} turnovers  "
                      f"{r['cpu_hours_estimate']:5.2f} CPU-h (E 75.8 GPa: {r['thesis_stiffness_cpu_hours_estimate']:7.1f})"
                      f"  {'stored' if r['stored'] else ''}")
            todo = [r for r in rows if not r["stored"]]
            print(f"[thesis] {len(rows)} case(s), {len(todo)} to run, estimate "
                  f"{sum(r['cpu_hours_estimate'] for r in todo):.1f} CPU-h")
            return 0
        status = 0
        try:
            orifices = [x * 1e-3 for x in cli.number_list(args.orifices, "--orifices", positive=True)] \
                if args.orifices.strip() else []
        except P.ParameterError as exc:
            raise ThesisError(f"{exc} (diameters in mm)")
        if args.command == "records":
            status = rerecord(figures, args.out, records, args.scale,
                              [g for g in args.groups.split(",") if g] or None, orifices or None)
        if args.command == "restate":
            status = restate(records, args.scale)
        if args.command == "run":
            # one run per output folder (tubeflow.core.runlock): a second driver on it refuses at once
            with runlock.hold(args.out, f"drivers.thesis run {' '.join(args.figures) or 'all'}"):
                status = run(figures, args.out, args.jobs, records, args.scale,
                             [g for g in args.groups.split(",") if g] or None, orifices or None,
                             carry_root=args.carry or None)
        write_map(records, args.docs, scale=args.scale, carry_root=args.carry or None)
        return status
    except ThesisError as exc:
        print(f"[thesis] {exc}", file=sys.stderr)
        return 2
    except StateError as exc:
        print(f"[thesis] error: {exc}", file=sys.stderr)
        return EXIT_STATE


if __name__ == "__main__":
    sys.exit(main())

"""The thesis' own regime at scaled cost (issue 11): its run cases as resumable groups, each
thesis figure one command, compact results committed under ``docs/thesis/``.

    /usr/bin/python3 -m drivers.thesis run [FIGURE ...] [--jobs 2] [--out runs/thesis]
                                           [--docs docs/thesis] [--scale thesis|tiny] [--groups G,...]
                                           [--orifices MM,...]
    /usr/bin/python3 -m drivers.thesis plan [FIGURE ...]     (cases, budgets, cost estimates; runs nothing)
    /usr/bin/python3 -m drivers.thesis map                   (the figure map from the stored records only)
    /usr/bin/python3 -m drivers.thesis records [FIGURE ...]  (rewrite the records of finished run folders)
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
piecewise on fresh machines. :mod:`drivers.thesis_map` builds the figure map
(``docs/thesis/README.md``) from the records alone.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import re
import sys
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")   # as drivers.campaign: SWMR readers need no locks

from drivers import campaign  # noqa: E402
from tubeflow import params as P  # noqa: E402
from tubeflow.provenance import git_commit  # noqa: E402
from tubeflow.runfiles import orifice_run_name, write_json  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = os.path.join(ROOT, "docs", "thesis")
PRESET = "thesis_scaled"
#: particle-steps per CPU second of one job of the discharge scene on this machine (the study's
#: reference runs, 864 particles, 2.17e5 beside other jobs on 2026-12-17): sets the time budgets
SPEED_PARTICLE_STEPS = 2.0e5
#: every run's per-run analyses (postproc.report.run_record steps)
RECORD_STEPS = ("flowrate", "tube_packing", "velocity", "walls", "contacts")
#: Table 4.1's Young's modulus: the thesis-faithful cost comparison
THESIS_YOUNG_MODULUS = 75.8e9
#: Beverloo estimate for planning only (C, k of the quick sweep): the expected flow rate of a case
PLAN_C, PLAN_K = 0.6, 1.5
SCALES = ("thesis", "tiny")
#: the recirculating feed's capacity at reinsertion_velocity 0.3 m/s per unit area of the
#: insertion zone (pi r_w², r_w = R cos(pi / n) - 0.55 d), measured in the 5 mm tube at d = 600 um
#: (r_w = 2.158 mm): random placement saturated at D_o = 3.7 mm (W about 2.6 g/s: stopped
#: 'feed_saturated'); lattice placement held the un-choked 4.7 mm case (W = 6.24 g/s, at most 8
#: particles pending, runs/feedtest2 of 2026-12-18) -- a lower bound of its capacity
FEED_CAPACITY_PER_AREA = {"random": 2.6e-3 / 1.463e-5, "lattice": 6.24e-3 / 1.463e-5}
FEED_SPEED = 0.3           # m/s, the parameter's default
#: largest re-insertion speed: at 0.6 m/s the rain's impacts reached 0.043 d of overlap (guard
#: 0.05 d), at 1.0 m/s 0.059 d (stopped 'unstable_overlap'); at 0.45 m/s about 0.036 d
FEED_SPEED_MAX = 0.45
#: the flow rate the feed must carry, eq. 1 with this C (the largest measured in the 5 mm tube,
#: the un-choked 4.7 mm case: 6.24 g/s) and k = 1.5 -- above the choked cases' C of 0.7-0.8
FEED_C = 0.95
#: pending re-insertions tolerated by the lattice-fed cases (the default 0.05 stops a run): the
#: insertion zone sits 1.5 d above the bed's top at the opening, and the flowing bed dilates
#: towards it; at D_o = 3.7 mm (W = 2.9 g/s, lattice feed) a 53-particle queue built up after
#: 4.9 s although the feed held 6.2 g/s at 4.7 mm. A queue lowers the bed (15 % of the inventory:
#: 0.4 D of a bed 2.5 D tall), which clears the zone again; the orifice flow does not depend on
#: the head above ~1 D (eq. 1), and the record keeps the largest queue (``feed_max_pending``)
FEED_PENDING_FRACTION = 0.15


class ThesisError(ValueError):
    """Bad input to the thesis driver (unknown figure or group, bad budget)."""


def facets_for(tube_diameter: float, particle_diameter: float, max_sagitta: float = 0.035) -> int:
    """Facets per circle so that a facet's flat lies at most ``max_sagitta`` d inside the circle:
    R (1 - cos(pi / n)) <= max_sagitta d, rounded up to a multiple of 8. The study converged at
    24 facets for D/d = 8 (sagitta 0.034 d) and not at 12 (0.136 d: wall stress -17 %); the
    thesis' smaller particles need more facets for the same wall smoothness."""
    R = 0.5 * tube_diameter
    n = math.pi / math.acos(1.0 - max_sagitta * particle_diameter / R)
    return int(8 * math.ceil(n / 8.0 - 1e-9))


def orifice_set(tube_diameter: float, particle_diameter: float, n: int, lo_d: float = 4.0,
                hi_fraction: float = 0.93) -> List[float]:
    """``n`` orifices from D_o = lo_d d up to hi_fraction D (past un-choking: the thesis saw it at
    D_o / D = 0.90 and 0.92), rounded to 0.1 mm."""
    lo, hi = lo_d * particle_diameter, hi_fraction * tube_diameter
    return [round((lo + (hi - lo) * k / (n - 1)) * 1e4) / 1e4 for k in range(n)]


def short_tube(D: float, d: float) -> Dict[str, object]:
    """The short recirculating tube of a flow-rate group: L = 2 D under a 0.5 D head."""
    return dict(tube_diameter=D, tube_length=2.0 * D, reservoir_height=0.5 * D, particle_diameter=d,
                facets_per_circle=facets_for(D, d))


@dataclass
class Group:
    """One filled state (overrides on the ``thesis_scaled`` preset) and its orifices."""
    name: str
    label: str
    overrides: Dict[str, object]
    orifices: List[float]
    case_cpu_hours: float = 1.0
    long_tube: bool = False          # Janssen tube: warm-up by time (a turnover is longer than the run)
    notes: str = ""

    def params(self, orifice: float, scale: str = "thesis") -> Dict[str, object]:
        """The case's parameters before its time budget (:func:`plan_case` adds that)."""
        return P.resolve(PRESET, dict(self.overrides, **(TINY if scale == "tiny" else {}), orifice_diameters=[orifice]))


#: the tiny scale of every group (tests): d = 1 mm in a 6 mm tube, seconds per case
TINY = dict(particle_diameter=0.001, tube_diameter=0.006, tube_length=0.008, reservoir_height=0.003,
            facets_per_circle=12, wall_segments=2, young_modulus=5e6, fill_rounds=2, settle_time_max=0.3,
            warmup_turnovers=0.0, warmup_time=0.05, min_window_turnovers=0.0, min_discharge_time=0.1,
            target_ci95_fraction=0.0, sample_interval=0.01, snapshot_interval=0.0, checkpoint_interval=0.0,
            clog_time=0.15, rolling_friction_pp=0.0, rolling_friction_pw=0.0)
TINY_ORIFICES = [0.0032, 0.0038, 0.0044]
TINY_DISCHARGE_TIME = 0.25


def _groups() -> Dict[str, Group]:
    g: Dict[str, Group] = {}

    def add(grp: Group) -> None:
        g[grp.name] = grp

    # Beverloo curves: three tubes at d = 600 um, three particle sizes in the 7.747 mm tube
    for D, n in ((0.005, 8), (0.007747, 9), (0.010922, 10)):
        add(Group(f"D{D * 1e6:.0f}_d600", f"D = {D * 1e3:g} mm, d = 600 um", short_tube(D, 0.0006),
                  orifice_set(D, 0.0006, n)))
    # the smaller particles cost (600/d)^4: within 1 CPU-h a d = 300 um case holds 0.17 s (less than
    # the opening transient), so these two groups take 2 and 4 CPU-h per case (checkpointed every
    # 0.25 s: a killed case resumes on the same machine) and d = 300 um six orifices
    for d, n, hours in ((0.000475, 9, 2.0), (0.0003, 6, 4.0)):
        add(Group(f"D7747_d{d * 1e6:.0f}", f"D = 7.747 mm, d = {d * 1e6:.0f} um", short_tube(0.007747, d),
                  orifice_set(0.007747, d, n), case_cpu_hours=hours,
                  notes=f"{hours:g} CPU-h per case: 1 CPU-h would hold too short a window"))
    # friction sweeps at the cheapest system (d = 600 um in the 5 mm tube, D/d = 8.3): three
    # choked orifices each, C with k held at the base group's free-fit k
    base = short_tube(0.005, 0.0006)
    # three of the base group's choked orifices (measured: the 5 mm tube un-chokes between 3.4 and
    # 3.7 mm, W 1.52 -> 3.3 g/s; 2.4 mm flows intermittently, +-10 % after 6 s)
    fr_orifices = [0.0027, 0.003, 0.0034]
    for mu in (0.1, 0.3, 0.7, 0.9):
        add(Group(f"D5000_d600_fpw{mu:g}", f"mu_pw = {mu:g} (mu_pp 0.8)", dict(base, friction_pw=mu), fr_orifices))
    for mu in (0.3, 0.55):
        add(Group(f"D5000_d600_fpp{mu:g}", f"mu_pp = {mu:g} (mu_pw 0.5)", dict(base, friction_pp=mu), fr_orifices))
    # the stiffness check at this scale: 2 vs 20 MPa, one orifice, six fills each (three gave W
    # +2.4 +- 7.4 %: the fill-to-fill sd of 3.2 % needs six for the +-5 % resolution)
    for E in (2e6, 2e7):
        for seed in (1, 2, 3, 4, 5, 6):
            add(Group(f"D5000_d600_E{E:.0e}_s{seed}".replace("+0", ""), f"E = {E / 1e6:g} MPa, seed {seed}",
                      dict(base, young_modulus=E, seed=seed), [0.0034]))
    # the wall stress along the thesis' 75 mm tube (Janssen), d = 600 um, two flow rates
    jan = dict(short_tube(0.007747, 0.0006), tube_length=0.075, wall_segments=25)
    add(Group("D7747_d600_L75", "D = 7.747 mm, L = 75 mm, d = 600 um", jan, [0.0036, 0.0054], long_tube=True,
              case_cpu_hours=2.0, notes="2 CPU-h per case (checkpointed every 0.25 s, so a killed case resumes): "
                                        "1 CPU-h holds 0.37 s, too short a window after the 0.25 s warm-up"))
    return g


GROUPS: Dict[str, Group] = _groups()

#: thesis figure -> the groups it needs (``./run_all.sh thesis FIGURE``)
FIGURES: Dict[str, List[str]] = {
    "stiffness": [n for n in GROUPS if "_E" in n],
    "beverloo_tube_diameter": ["D5000_d600", "D7747_d600", "D10922_d600"],
    "beverloo_particle_size": ["D7747_d600", "D7747_d475", "D7747_d300"],
    "friction_pw": ["D5000_d600"] + [n for n in GROUPS if "_fpw" in n],
    "friction_pp": ["D5000_d600"] + [n for n in GROUPS if "_fpp" in n],
    "janssen": ["D7747_d600_L75"],
    "profiles": ["D5000_d600", "D7747_d600", "D10922_d600"],
    "contacts": ["D7747_d600", "D7747_d475", "D7747_d300"],
}
#: the order ``./run_all.sh thesis`` runs the figures in (cheapest first)
FIGURE_ORDER = ("stiffness", "friction_pp", "friction_pw", "beverloo_tube_diameter", "profiles",
                "beverloo_particle_size", "contacts", "janssen")


def figure_groups(figures: Sequence[str]) -> List[str]:
    """The groups of ``figures`` (in order, each once); raises ThesisError for an unknown figure."""
    out: List[str] = []
    for f in figures:
        if f not in FIGURES:
            raise ThesisError(f"unknown figure {f!r}; allowed: {', '.join(FIGURES)}")
        out += [g for g in FIGURES[f] if g not in out]
    return out


# ---------------------------------------------------------------------------------- budgets
def planned_flow_rate(p: Dict[str, object], orifice: float, C: float) -> float:
    """Eq. 1 for planning: C 0.6 rho_p sqrt(g) (D_o - 1.5 d)^2.5 (D_o - k d at least d / 2)."""
    d = p["particle_diameter"]
    return C * 0.6 * p["density"] * math.sqrt(9.81) * max(orifice - PLAN_K * d, 0.5 * d) ** 2.5


def insertion_area(p: Dict[str, object]) -> float:
    """Cross-section pi r_w² of the feed's insertion zone, r_w = R cos(pi / n) - 0.55 d."""
    r_w = 0.5 * p["tube_diameter"] * math.cos(math.pi / p["facets_per_circle"]) - 0.55 * p["particle_diameter"]
    return math.pi * r_w ** 2


def feed_settings(p: Dict[str, object], orifice: float) -> Dict[str, object]:
    """The feed's placement and speed for a case: the default (random points, 0.3 m/s: no
    override, so the records made before the option stay valid) while its capacity
    :data:`FEED_CAPACITY_PER_AREA` x area holds the flow rate eq. 1 gives with C = FEED_C; else
    the lattice placement, at a speed raised in proportion to the shortfall (capacity taken
    proportional to the speed) up to FEED_SPEED_MAX. A case the feed still cannot carry stops
    'feed_saturated' (the scene's check), it is not reported as a flow rate."""
    w_need = planned_flow_rate(p, min(orifice, p["tube_diameter"]), FEED_C)
    area = insertion_area(p)
    if w_need <= FEED_CAPACITY_PER_AREA["random"] * area:
        return {}
    speed = FEED_SPEED * max(1.0, w_need / (FEED_CAPACITY_PER_AREA["lattice"] * area))
    speed = min(FEED_SPEED_MAX, math.ceil(speed / 0.05 - 1e-9) * 0.05)
    return dict(reinsertion_placement="lattice", reinsertion_velocity=round(speed, 3),
                max_pending_fraction=FEED_PENDING_FRACTION)


def plan_case(group: Group, orifice: float, scale: str = "thesis") -> Dict[str, object]:
    """The case's parameters with its time budget, and its cost estimate.

    Budget: t_max = case_cpu_hours * 3600 s * SPEED / (N / dt) simulated seconds. The expected
    turnover T = M / W (inventory M = N m, W from Beverloo with C = 0.6, k = 1.5) sets the
    warm-up (one turnover, at most 30 % of t_max) and the minimum window (two turnovers, at most
    60 % of t_max); the long tube warms up for a fixed 0.25 s instead (its turnover is longer
    than any affordable run; the opening's dilation front has crossed 75 mm by then).
    """
    p = group.params(orifice, scale)
    est = campaign.particles_and_time_step(p)
    n, dt = est["particles"], est["dt"]
    d = p["particle_diameter"]
    m = p["density"] * math.pi * d ** 3 / 6.0
    w_plan = planned_flow_rate(p, orifice, PLAN_C)
    turnover = n * m / w_plan
    over = dict(feed_settings(p, orifice)) if scale != "tiny" else {}
    if scale == "tiny":
        over.update(discharge_time_max=TINY_DISCHARGE_TIME)
        t_max = TINY_DISCHARGE_TIME
    else:
        t_max = group.case_cpu_hours * 3600.0 * SPEED_PARTICLE_STEPS * dt / n
        t_max = float(min(t_max, 12.0))
        if group.long_tube:
            over.update(warmup_turnovers=0.0, warmup_time=0.25, min_window_turnovers=0.0, target_ci95_fraction=0.0,
                        min_discharge_time=0.0)
        else:
            over.update(warmup_turnovers=round(min(1.0, 0.3 * t_max / turnover), 3),
                        min_window_turnovers=round(min(2.0, 0.6 * t_max / turnover), 3))
        over["discharge_time_max"] = round(t_max, 3)
    explicit = dict(group.overrides, **(TINY if scale == "tiny" else {}), orifice_diameters=[orifice], **over)
    params = P.resolve(PRESET, explicit)
    # expected simulated time: the warm-up and the minimum window (the +-3 % target is usually met by
    # then), at least min_discharge_time, at most the budget
    if scale == "tiny" or group.long_tube:
        t_expected = t_max
    else:
        t_expected = min(t_max, max(p["min_discharge_time"],
                                    (over["warmup_turnovers"] + over["min_window_turnovers"]) * turnover))
    cpu = n * (t_expected / dt) / SPEED_PARTICLE_STEPS
    return dict(group=group.name, orifice_diameter=orifice, params=params, explicit=explicit,
                particles=n, dt=dt, t_max=t_max, t_expected=t_expected, expected_turnover=turnover, cpu_seconds_estimate=cpu,
                thesis_stiffness_cpu_seconds_estimate=cpu * math.sqrt(THESIS_YOUNG_MODULUS / p["young_modulus"]))


#: parameters added after the first records, with the value that reproduces the code the records
#: were made with: they enter the hash only when set to something else, so adding an option that
#: a case does not use leaves its record valid (tests/test_thesis.py checks the values are the
#: parameters' defaults)
ADDED_AFTER_RECORDS: Dict[str, object] = {"reinsertion_placement": "random"}


def params_hash(params: Dict[str, object]) -> str:
    """Hash of every parameter of a case (those of :data:`ADDED_AFTER_RECORDS` only when set away
    from their old behaviour): a stored record is reused only for exactly these."""
    keyed = {k: v for k, v in params.items() if not (k in ADDED_AFTER_RECORDS and v == ADDED_AFTER_RECORDS[k])}
    return hashlib.sha256(json.dumps(keyed, sort_keys=True, default=str).encode()).hexdigest()[:16]


# ---------------------------------------------------------------------------------- records
def record_path(records: str, group: str, orifice: float) -> str:
    return os.path.join(records, group, orifice_run_name(orifice) + ".json")


def load_record(records: Optional[str], plan: Dict[str, object]) -> Optional[Dict[str, object]]:
    """The committed record of a case if it was made with the same parameters, else None."""
    if not records:
        return None
    path = record_path(records, plan["group"], plan["orifice_diameter"])
    if not os.path.exists(path):
        return None
    with open(path) as fh:
        rec = json.load(fh)
    return rec if rec.get("params_hash") == params_hash(plan["params"]) else None


def save_record(records: str, rec: Dict[str, object]) -> str:
    """Write one case record to its place under ``records`` (atomically)."""
    path = record_path(records, rec["group"], rec["orifice_diameter"])
    os.makedirs(os.path.dirname(path), exist_ok=True)
    write_json(path, rec)
    return path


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
    """The simulated time the last session of a case resumed from (its campaign log's
    "resume D_o = ... at t = X s" line), None if the last session started from the fill."""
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
    """Whether a discharge summary's CPU seconds cover only the last session of a resumed run:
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
    with open(os.path.join(run_dir, "summary.json")) as fh:
        s = json.load(fh)
    rec: Dict[str, object] = dict(group=plan["group"], orifice_diameter=plan["orifice_diameter"],
                                  params_hash=params_hash(plan["params"]), git_commit=git_commit(),
                                  status=s["status"], stop_reason=s.get("stop_reason"), message=s.get("message", ""))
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
        # session only: scaled to the whole simulated time at that session's CPU per simulated
        # second where the resume time is known, else bounded by the wall time (one thread cannot
        # use more CPU than wall time)
        if resumed_at is not None and t and t > resumed_at:
            cost["cpu_seconds"] = cost["cpu_seconds"] * t / (t - resumed_at)
            cost["cpu_seconds_source"] = (f"estimated: the last session's CPU per simulated second over the whole "
                                          f"run (resumed at t = {resumed_at:g} s before CPU seconds were checkpointed)")
        else:
            cost["cpu_seconds"] = s["wall_seconds"]
            cost["cpu_seconds_source"] = ("wall time: resumed before CPU seconds were checkpointed "
                                          "(an upper bound; the process counted its last session only)")
        cost["cpu_seconds_per_simulated_second"] = cost["cpu_seconds"] / t if t else None
    if cost["cpu_seconds"] is not None:
        # like for like: the same particles and simulated time at Table 4.1's stiffness, where the
        # Rayleigh step (eq. 18) is sqrt(E_thesis / E) shorter
        cost["thesis_stiffness_cpu_seconds"] = cost["cpu_seconds"] * math.sqrt(THESIS_YOUNG_MODULUS /
                                                                              plan["params"]["young_modulus"])
    fill = os.path.join(os.path.dirname(run_dir), "fill", "summary.json")
    if os.path.exists(fill):
        with open(fill) as fh:
            cost["fill_wall_seconds"] = json.load(fh).get("wall_seconds")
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
        only_orifices: Optional[Sequence[float]] = None) -> int:
    """Run the groups of ``figures`` (skipping cases with a stored record), record every finished
    case; ``only_orifices`` (m) restricts every group to those of its orifices (each must belong
    to at least one of the groups). Returns 0 when every case has a record, 1 otherwise."""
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
        table = os.path.join(out, "cases.table")
        write_group_table(todo, out, table)
        est = sum(pl["cpu_seconds_estimate"] for pl in todo)
        print(f"[thesis] {name}: {len(todo)} case(s), ~{len(todo) and todo[0]['particles']:.0f} particles, "
              f"estimate {est / 3600:.2f} CPU-h", flush=True)
        campaign.run(table, jobs=jobs, state=os.path.join(out, "campaign"))
        for pl in todo:
            run_dir = os.path.join(out, orifice_run_name(pl["orifice_diameter"]))
            if not os.path.exists(os.path.join(run_dir, "summary.json")):
                missing += 1
                print(f"[thesis] {name} {orifice_run_name(pl['orifice_diameter'])}: no summary (see the campaign logs)",
                      flush=True)
                continue
            rec = make_record(run_dir, pl)
            if records:
                save_record(records, rec)
            print(f"[thesis] {name} {orifice_run_name(pl['orifice_diameter'])}: {rec['status']}"
                  + (f", W = {rec['run']['mass_flow_rate'] * 1e3:.4g} +- {rec['run']['mass_flow_rate_ci95'] * 1e3:.2g} g/s"
                     if rec.get("run") and rec["run"].get("mass_flow_rate") else ""), flush=True)
    return 1 if missing else 0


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
            if os.path.exists(meta):
                with open(meta) as fh:
                    if json.load(fh).get("fill_hash") != P.fill_hash(pl["params"]):
                        print(f"[thesis] {name} {orifice_run_name(o)}: made with other fill parameters, skipped", flush=True)
                        continue
            save_record(records, make_record(run_dir, pl))
            n += 1
    print(f"[thesis] {n} record(s) written", flush=True)
    return 0


def plan_table(figures: Sequence[str], scale: str = "thesis", records: Optional[str] = DOCS + "/cases") -> List[Dict[str, object]]:
    """One row per case of ``figures``: budget, estimate, and whether a record is stored."""
    rows = []
    for name in figure_groups(figures):
        grp = GROUPS[name]
        for o in (TINY_ORIFICES if scale == "tiny" else grp.orifices):
            pl = plan_case(grp, o, scale)
            rows.append(dict(group=name, orifice_diameter=o, particles=round(pl["particles"]), dt=pl["dt"],
                             t_max=pl["t_max"], expected_turnover=pl["expected_turnover"],
                             warmup_turnovers=pl["params"]["warmup_turnovers"],
                             min_window_turnovers=pl["params"]["min_window_turnovers"],
                             cpu_hours_estimate=pl["cpu_seconds_estimate"] / 3600,
                             thesis_stiffness_cpu_hours_estimate=pl["thesis_stiffness_cpu_seconds_estimate"] / 3600,
                             stored=load_record(records, pl) is not None))
    return rows


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m drivers.thesis", description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=("run", "plan", "map", "records"),
                    help="run: run and record; plan: list the cases; map: the figure map from the records; "
                         "records: (re)write the records of finished run folders")
    ap.add_argument("figures", nargs="*", help=f"figures (default: all): {', '.join(FIGURE_ORDER)}")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "thesis"))
    ap.add_argument("--docs", default=None, help="where records, the figure map and figures go "
                    "(default docs/thesis; with --scale tiny OUT/docs, so test-size records never mix with the campaign's)")
    ap.add_argument("--scale", default="thesis", choices=SCALES, help="'tiny': every group at test size (seconds)")
    ap.add_argument("--groups", default="", help="comma-separated groups to run or re-record (default: the figures' groups)")
    ap.add_argument("--orifices", default="", help="comma-separated orifice diameters in mm: run only these "
                    "of each group (default: all)")
    args = ap.parse_args(argv)
    figures = args.figures or list(FIGURE_ORDER)
    if args.docs is None:
        args.docs = DOCS if args.scale == "thesis" else os.path.join(args.out, "docs")
    if args.jobs < 1:
        print(f"[thesis] --jobs {args.jobs}: allowed range [1, +inf)", file=sys.stderr)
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
            orifices = [float(x) * 1e-3 for x in args.orifices.split(",") if x.strip()]
        except ValueError:
            raise ThesisError(f"--orifices {args.orifices!r}: allowed: comma-separated numbers (mm)")
        if args.command == "records":
            status = rerecord(figures, args.out, records, args.scale,
                              [g for g in args.groups.split(",") if g] or None, orifices or None)
        if args.command == "run":
            status = run(figures, args.out, args.jobs, records, args.scale,
                         [g for g in args.groups.split(",") if g] or None, orifices or None)
        from drivers.thesis_map import write_map
        write_map(records, args.docs, scale=args.scale)
        return status
    except ThesisError as exc:
        print(f"[thesis] {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

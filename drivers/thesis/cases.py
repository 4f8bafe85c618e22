"""The thesis campaign's groups, cases, time budgets, cost estimates and record store.

The thesis campaign's cases: its groups (one filled state and its orifices each),
the figures they serve, each case's parameters, time budget and cost estimate, and the store of
the compact case records (``docs/thesis/cases/GROUP/orifice_X.json``, reused only for the same
parameters). No YADE, no running: :mod:`drivers.thesis` runs the cases and writes the records,
:mod:`drivers.thesis.figure_map` reads them into the figure map; both import this module.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

from drivers import campaign
from tubeflow.core import params as P
from tubeflow.core.runfiles import orifice_run_name, read_json, write_json

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DOCS = os.path.join(ROOT, "docs", "thesis")
PRESET = "thesis_scaled"
#: the planning speed: particle-steps per CPU second assumed for one job of the discharge scene
#: (the study's reference runs, 864 particles, measured 2.17e5 on a 2-core x86-64 machine beside
#: other jobs). It sets every case's time budget, so it is part of the cases' parameters (their
#: hashes) and stays fixed; ``./run_all.sh bench`` measures a machine's actual speed
SPEED_PARTICLE_STEPS = 2.0e5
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


#: the thesis' own set-up (section 4.2: "a batch funnel on the top of the tube", the short tubes
#: L = 0.05 / 0.075 / 0.1 m = 10 D): the funnel's rim is 3 D across at 60 deg from the horizontal
#: (the ``thesis`` preset), the funnel empties (batch feed). impact_velocity 0.45 m/s sets eq. 20's
#: travel limit (as the long tubes): the fastest particles fall below the orifice to the drop
#: depth (3 d), about 0.35 m/s; eq. 20 at the default sqrt(2 g 0.35 h) = 0.78 m/s would halve dt
#: for speeds no particle reaches (the overlap guard checks every run)
FUNNEL_WARMUP_TIME = 0.1
FUNNEL_TARGET = 0.05


#: the funnel bed's settle criterion (kinetic energy per particle, in m g d): the lattice in the
#: funnel collapses slowly (1.29 -> 0.094 m g d over 0.14 s at settle_damping 0.5), so 1e-4 would
#: cost about 1.3 s of fill, more than both discharges. At 1e-3 the particles' rms speed is
#: sqrt(2e-3 g d) = 3.4 mm/s against about 0.1 m/s in the tube once the orifice opens, and the
#: measurement starts 0.1 s after the opening; the intermediate rounds top up at 100x that (0.1).
FUNNEL_SETTLE_KINETIC_ENERGY = 1e-3
#: Young's modulus of the set-up's groups: at 2 MPa the 10 D column with mu_pw 0.1 (Janssen
#: length R / (2 K mu_pw) ~ 40 mm, so the bottom carries most of the column) overlapped 3.8 % d
#: (median) and broke the 5 % d guard at 0.265 s of discharge (mu_pw 0.9: median 2.4 %, largest
#: 4.2 %); Hertz overlaps fall as E^(-2/5..-2/3), so 4 MPa keeps them near 3.3-4 % d for 1.3x the
#: cost (dt at eq. 20's Rayleigh limit). The group ``_fpw0.9_E2e6`` keeps the 2 MPa run: the
#: stiffness's effect on W in this set-up.
FUNNEL_YOUNG_MODULUS = 4.0e6


def funnel_tube(D: float, d: float, L: float) -> Dict[str, object]:
    """The thesis' set-up: batch funnel (rim 3 D, 60 deg) on a tube of length L, batch feed."""
    return dict(tube_diameter=D, tube_length=L, particle_diameter=d, facets_per_circle=facets_for(D, d),
                reservoir="funnel", feed="batch", funnel_diameter=3.0 * D, funnel_wall_angle=60.0,
                wall_segments=int(round(L / D * 2.5)), impact_velocity=0.45,
                settle_kinetic_energy=FUNNEL_SETTLE_KINETIC_ENERGY, young_modulus=FUNNEL_YOUNG_MODULUS)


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
    batch_funnel: bool = False       # the thesis' set-up: batch funnel on the 75 mm tube (warm-up by time, +-5 %)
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


#: the friction sweeps (tube label -> base group, its choked orifices the sweep runs). The 5 mm
#: tube (D/d 8.3, the cheapest) un-chokes between 3.4 and 3.7 mm (W 1.52 -> 3.3 g/s) and flows
#: intermittently near its small orifices (2.4 mm +-10 % after 6 s; measured W 0.90 g/s at 2.7 mm
#: above 0.84 g/s at 3.0 mm), so its sweep's C scatters between orifices; the thesis' own
#: 7.747 mm tube (D/d 12.9) has a smooth choked curve (2.4-6.6 mm) and is swept at 4.2, 4.8 and
#: 5.4 mm (D_o/D 0.54-0.70, well below its un-choking at 6.6-7.2 mm; 0.5 CPU-h per friction at
#: the Intel speed of the base group's records)
FRICTION_SWEEPS: Dict[str, Tuple[str, List[float]]] = {
    "5 mm": ("D5000_d600", [0.0027, 0.003, 0.0034]),
    "7.747 mm": ("D7747_d600", [0.0042, 0.0048, 0.0054]),
}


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
    # 0.25 s: a killed case resumes on the same machine) and d = 300 um six orifices. A 300 um case
    # (2.5-3.5 h of one core beside another job) outlasts a three-hour allocation, so it could be carried to the next
    # machine (drivers.thesis.carry): it checkpoints every 0.05 s of simulated time (a 40 MB state, about
    # 25 min of CPU apart on the slower machine, ~1.5 % of the run spent writing), so a pack at a
    # allocation's end loses at most that much
    for d, n, hours, extra in ((0.000475, 9, 2.0, {}), (0.0003, 6, 4.0, dict(checkpoint_interval=0.05))):
        add(Group(f"D7747_d{d * 1e6:.0f}", f"D = 7.747 mm, d = {d * 1e6:.0f} um", dict(short_tube(0.007747, d), **extra),
                  orifice_set(0.007747, d, n), case_cpu_hours=hours,
                  notes=f"{hours:g} CPU-h per case: 1 CPU-h would hold too short a window"))
    # friction sweeps at the cheapest particle size (d = 600 um), in two tubes (FRICTION_SWEEPS):
    # three choked orifices each, C with k held at the base group's free-fit k
    for tube, (base_name, orifices) in FRICTION_SWEEPS.items():
        sweep_base = g[base_name].overrides
        for mu in (0.1, 0.3, 0.7, 0.9):
            add(Group(f"{base_name}_fpw{mu:g}", f"mu_pw = {mu:g} (mu_pp 0.8), D = {tube}", dict(sweep_base, friction_pw=mu),
                      orifices))
        for mu in (0.3, 0.55):
            add(Group(f"{base_name}_fpp{mu:g}", f"mu_pp = {mu:g} (mu_pw 0.5), D = {tube}", dict(sweep_base, friction_pp=mu),
                      orifices))
    base = short_tube(0.005, 0.0006)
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
    # the thesis' own set-up for the friction results: batch funnel on the 75 mm tube (10 D),
    # d = 600 um, the three choked orifices of the short tube's sweep (4.2, 4.8 and 5.4 mm: three
    # give the k-fixed C a between-orifice interval at 2 dof, two only at 1)
    fun = funnel_tube(0.007747, 0.0006, 0.075)
    add(Group(THESIS_SETUP_BASE, "funnel + 75 mm tube, D = 7.747 mm, d = 600 um, batch", fun, list(THESIS_SETUP_ORIFICES),
              batch_funnel=True))
    for mu in (0.1, 0.9):
        add(Group(f"{THESIS_SETUP_BASE}_fpw{mu:g}", f"mu_pw = {mu:g} (mu_pp 0.8), funnel + 75 mm tube",
                  dict(fun, friction_pw=mu), list(THESIS_SETUP_ORIFICES), batch_funnel=True))
    add(Group(f"{THESIS_SETUP_BASE}_fpp0.3", "mu_pp = 0.3 (mu_pw 0.5), funnel + 75 mm tube",
              dict(fun, friction_pp=0.3), list(THESIS_SETUP_ORIFICES), batch_funnel=True))
    # one factor of the set-up at a time: the same funnel on the short tube (2 D), so the funnel's
    # effect (against the short tube's straight head) and the tube length's (against the 75 mm tube
    # under the same funnel) each come from one pair; one orifice, the two ends of the mu_pw sweep
    fun_short = funnel_tube(0.007747, 0.0006, 2.0 * 0.007747)
    for mu in (0.1, 0.9):
        add(Group(f"{FUNNEL_SHORT_BASE}_fpw{mu:g}", f"mu_pw = {mu:g} (mu_pp 0.8), funnel + 2 D tube (the set-up's factors)",
                  dict(fun_short, friction_pw=mu), [THESIS_SETUP_FACTOR_ORIFICE], batch_funnel=True))
    # the stiffness where the orifice carries most of the column (mu_pw 0.1: 2 MPa broke the overlap
    # guard there, so the check goes up: 8 MPa, dt / sqrt(2), 1.5 CPU-h for the same 0.3 s)
    add(Group(f"{THESIS_SETUP_BASE}_fpw0.1_E8e6", "mu_pw = 0.1, E = 8 MPa (the stiffness check at low wall friction), "
              "funnel + 75 mm tube", dict(fun, friction_pw=0.1, young_modulus=8.0e6), [THESIS_SETUP_FACTOR_ORIFICE],
              batch_funnel=True, case_cpu_hours=1.5))
    add(Group(f"{THESIS_SETUP_BASE}_fpw0.9_E2e6", "mu_pw = 0.9, E = 2 MPa (the stiffness check), funnel + 75 mm tube",
              dict(fun, friction_pw=0.9, young_modulus=2.0e6), [THESIS_SETUP_ORIFICES[0]], batch_funnel=True))
    return g


#: the thesis' set-up group (funnel + 75 mm tube, batch) and its orifices
THESIS_SETUP_BASE = "D7747_d600_F75"
THESIS_SETUP_ORIFICES = (0.0042, 0.0048, 0.0054)
#: the orifice the set-up's factors are measured at (one orifice each: the larger, the cheaper turnover)
THESIS_SETUP_FACTOR_ORIFICE = 0.0054
#: the same batch funnel on the short tube (L = 2 D): the set-up's factors one at a time
FUNNEL_SHORT_BASE = "D7747_d600_F15"
GROUPS: Dict[str, Group] = _groups()
#: the stiffness check at the cheapest scale (six fills per modulus, D = 5 mm): the fill-to-fill scatter's source too
STIFFNESS_GROUPS: List[str] = [n for n in GROUPS if n.startswith("D5000_d600_E")]

#: thesis figure -> the groups it needs (``./run_all.sh thesis FIGURE``)
FIGURES: Dict[str, List[str]] = {
    "stiffness": STIFFNESS_GROUPS,
    "beverloo_tube_diameter": ["D5000_d600", "D7747_d600", "D10922_d600"],
    "beverloo_particle_size": ["D7747_d600", "D7747_d475", "D7747_d300"],
    "friction_pw": [b for b, _o in FRICTION_SWEEPS.values()] + [n for n in GROUPS if "_fpw" in n and not
                                                                 n.startswith((THESIS_SETUP_BASE, FUNNEL_SHORT_BASE))],
    "friction_pp": [b for b, _o in FRICTION_SWEEPS.values()] + [n for n in GROUPS if "_fpp" in n and not
                                                                 n.startswith((THESIS_SETUP_BASE, FUNNEL_SHORT_BASE))],
    "janssen": ["D7747_d600_L75"],
    "thesis_setup_friction": [n for n in GROUPS if n.startswith(THESIS_SETUP_BASE)],
    "setup_factors": [n for n in GROUPS if n.startswith(FUNNEL_SHORT_BASE)],
    "profiles": ["D5000_d600", "D7747_d600", "D10922_d600"],
    "contacts": ["D7747_d600", "D7747_d475", "D7747_d300"],
}
#: the order ``./run_all.sh thesis`` runs the figures in (cheapest first)
FIGURE_ORDER = ("stiffness", "friction_pp", "friction_pw", "beverloo_tube_diameter", "profiles",
                "beverloo_particle_size", "contacts", "janssen",
                "thesis_setup_friction", "setup_factors")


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
    return C * 0.6 * p["density"] * math.sqrt(P.GRAVITY) * max(orifice - PLAN_K * d, 0.5 * d) ** 2.5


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


def expected_discharge_time(params: Dict[str, object], turnover: float, t_max: float) -> float:
    """Simulated time a recirculating case is expected to run: the warm-up ends at
    t_w = max(warmup_time, warmup_turnovers T) (T: the expected turnover), the window then lasts
    max(min_discharge_time, min_window_turnovers T) -- the scene's stopping rule counts
    ``min_discharge_time`` from the warm-up's end, not from the opening -- and the budget t_max
    caps it: t = min(t_max, t_w + max(min_discharge_time, min_window_turnovers T))."""
    t_warm = max(float(params.get("warmup_time") or 0.0), float(params["warmup_turnovers"]) * turnover)
    window = max(float(params.get("min_discharge_time") or 0.0), float(params["min_window_turnovers"]) * turnover)
    return min(t_max, t_warm + window)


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
    over = dict(feed_settings(p, orifice)) if scale != "tiny" and p["feed"] == "recirculate" else {}
    if scale == "tiny":
        over.update(discharge_time_max=TINY_DISCHARGE_TIME)
        t_max = TINY_DISCHARGE_TIME
    else:
        t_max = group.case_cpu_hours * 3600.0 * SPEED_PARTICLE_STEPS * dt / n
        t_max = float(min(t_max, 12.0))
        if group.batch_funnel:
            # the funnel empties: no turnovers; the flow is measured from FUNNEL_WARMUP_TIME on
            # (the record's steady window and the slope of W with the funnel's level test it)
            over.update(warmup_turnovers=0.0, warmup_time=FUNNEL_WARMUP_TIME, min_window_turnovers=0.0,
                        target_ci95_fraction=FUNNEL_TARGET, min_discharge_time=0.2)
        elif group.long_tube:
            over.update(warmup_turnovers=0.0, warmup_time=0.25, min_window_turnovers=0.0, target_ci95_fraction=0.0,
                        min_discharge_time=0.0)
        else:
            over.update(warmup_turnovers=round(min(1.0, 0.3 * t_max / turnover), 3),
                        min_window_turnovers=round(min(2.0, 0.6 * t_max / turnover), 3))
        over["discharge_time_max"] = round(t_max, 3)
    explicit = dict(group.overrides, **(TINY if scale == "tiny" else {}), orifice_diameters=[orifice], **over)
    params = P.resolve(PRESET, explicit)
    # expected simulated time: the warm-up, then the minimum window (the +-3 % target is usually met
    # by then) -- at least min_discharge_time long, since the scene counts that time from the
    # warm-up's end (tubeflow.scenes.scene: StoppingRule's t_open is the estimate's start) -- at most the budget
    if scale == "tiny" or group.long_tube or group.batch_funnel:
        t_expected = t_max
    else:
        t_expected = expected_discharge_time(params, turnover, t_max)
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
    return P.digest({k: v for k, v in params.items() if not (k in ADDED_AFTER_RECORDS and v == ADDED_AFTER_RECORDS[k])})


# ---------------------------------------------------------------------------------- records
def record_path(records: str, group: str, orifice: float) -> str:
    return os.path.join(records, group, orifice_run_name(orifice) + ".json")


def load_record(records: Optional[str], plan: Dict[str, object]) -> Optional[Dict[str, object]]:
    """The committed record of a case if it was made with the same parameters, else None."""
    if not records:
        return None
    path = record_path(records, plan["group"], plan["orifice_diameter"])
    rec = read_json(path, missing_ok=True, fix=f"restore it (git checkout -- {path}) or delete it to run the case again")
    if rec is None:
        return None
    return rec if rec.get("params_hash") == params_hash(plan["params"]) else None


def save_record(records: str, rec: Dict[str, object]) -> str:
    """Write one case record to its place under ``records`` (atomically)."""
    path = record_path(records, rec["group"], rec["orifice_diameter"])
    os.makedirs(os.path.dirname(path), exist_ok=True)
    write_json(path, rec)
    return path

def plan_table(figures: Sequence[str], scale: str = "thesis", records: Optional[str] = DOCS + "/cases") -> List[Dict[str, object]]:
    """One row per case of ``figures``: budget, estimate, and whether a record is stored."""
    rows = []
    for name in figure_groups(figures):
        grp = GROUPS[name]
        for o in (TINY_ORIFICES if scale == "tiny" else grp.orifices):
            pl = plan_case(grp, o, scale)
            rows.append(dict(group=name, orifice_diameter=o, particles=round(pl["particles"]), dt=pl["dt"],
                             t_max=pl["t_max"], t_expected=pl["t_expected"], expected_turnover=pl["expected_turnover"],
                             warmup_turnovers=pl["params"]["warmup_turnovers"],
                             min_window_turnovers=pl["params"]["min_window_turnovers"],
                             cpu_hours_estimate=pl["cpu_seconds_estimate"] / 3600,
                             thesis_stiffness_cpu_hours_estimate=pl["thesis_stiffness_cpu_seconds_estimate"] / 3600,
                             stored=load_record(records, pl) is not None))
    return rows


def record_ok(rec: Dict[str, object]) -> bool:
    """A stored case record that holds a flow rate (status ok)."""
    return rec.get("status") == "ok" and bool(rec.get("run")) and rec["run"].get("mass_flow_rate") is not None


def sweep_suffix(base_name: str) -> str:
    """Row-id / curve-key suffix of a friction sweep's tube: none for the 5 mm tube (its ids
    predate the second tube), else ``_<base group>``."""
    return "" if base_name == "D5000_d600" else f"_{base_name}"

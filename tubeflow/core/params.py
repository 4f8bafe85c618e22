"""Scene parameters: one table of names, SI units, defaults, allowed ranges, presets.

Pure Python (no YADE): the discharge scene, the calibration scenes, the batch driver and
the tests all read parameters through this module, so a name, its unit and its allowed
range are written down exactly once.

A parameter set is built as

    defaults  <-  preset overrides  <-  material file  <-  user overrides (--set / table line)

and then validated as a whole (cross-checks such as "orifice narrower than the tube").
Bad input raises :class:`ParameterError` naming the parameter, the value and the allowed
range; nothing is written before validation passes.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, Iterable, List, Optional


class ParameterError(ValueError):
    """A parameter is unknown, has the wrong type, or lies outside its allowed range."""


@dataclass(frozen=True)
class Spec:
    name: str
    default: Any
    unit: str
    doc: str
    kind: str = "float"          # float | int | bool | str | floatlist | optfloat
    lo: Optional[float] = None   # allowed range (inclusive unless open_lo / open_hi)
    hi: Optional[float] = None
    open_lo: bool = False
    open_hi: bool = False
    choices: Optional[tuple] = None
    fill: bool = False           # True: changes the filled state (part of the fill hash)

    def range_text(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        lo = "-inf" if self.lo is None else repr(self.lo)
        hi = "+inf" if self.hi is None else repr(self.hi)
        return ("(" if self.open_lo else "[") + lo + ", " + hi + (")" if self.open_hi else "]")


def _s(*a, **k) -> Spec:
    return Spec(*a, **k)


#: Every scene parameter. Names are what the quantity is; units are SI.
SPECS: List[Spec] = [
    # --- geometry (tube frame: z along the tube axis, orifice plate at z = 0) ---
    _s("tube_diameter", 0.010, "m", "inner diameter of the tube", lo=0, open_lo=True, fill=True),
    _s("tube_length", 0.030, "m", "tube length from the orifice plate to the funnel neck", lo=0, open_lo=True, fill=True),
    _s("tube_inclination", 0.0, "deg", "angle of the tube axis from the vertical (gravity is rotated)", lo=0, hi=80, fill=True),
    _s("funnel_diameter", 0.020, "m", "diameter of the funnel's top rim", lo=0, open_lo=True, fill=True),
    _s("funnel_wall_angle", 60.0, "deg", "funnel wall angle from the horizontal (steeper than the angle of repose)", lo=30, hi=89, fill=True),
    _s("funnel_fill_fraction", 0.9, "1", "fill level of the funnel as a fraction of its height", lo=0, hi=1, open_lo=True, fill=True),
    _s("orifice_diameters", [0.004, 0.005, 0.006, 0.007], "m", "orifice diameters discharged from the one filled state", kind="floatlist"),
    _s("facets_per_circle", 24, "1", "facet resolution of tube, funnel and plate (segments per circle)", kind="int", lo=8, hi=512, fill=True),
    _s("wall_segments", 10, "1", "number of axial tube-wall segments (force/contact sampling bands)", kind="int", lo=1, hi=1000, fill=True),
    _s("slab_height", 0.0, "m", "height of the axial sampling slabs; 0 = two particle diameters", lo=0),
    _s("measuring_plane_heights", [], "m", "heights of the velocity measuring planes above the orifice; empty = [tube_length/2]", kind="floatlist"),
    _s("reservoir", "funnel", "-", "what feeds the tube: 'funnel' (the thesis' conical batch funnel) or 'tube' (the tube continues straight up by reservoir_height: a short head, for the recirculating feed)", kind="str", choices=("funnel", "tube"), fill=True),
    _s("reservoir_height", 0.0, "m", "height of the straight reservoir above the tube (reservoir='tube'); 0 = one tube diameter", lo=0, fill=True),
    _s("drop_depth", 0.0, "m", "particles this far below the plate are counted as discharged and removed; 0 = 3 particle diameters", lo=0),
    # --- particles and contacts (Table 4.1 names) ---
    _s("particle_diameter", 0.001, "m", "particle diameter (monodisperse)", lo=0, open_lo=True, fill=True),
    _s("density", 3934.06, "kg/m^3", "particle material density", lo=0, open_lo=True, fill=True),
    _s("young_modulus", 2.0e6, "Pa", "Young's modulus of particles (and walls unless wall_young_modulus is set)", lo=0, open_lo=True, fill=True),
    _s("wall_young_modulus", 0.0, "Pa", "Young's modulus of the walls; 0 = same as the particles", lo=0, fill=True),
    _s("poisson_ratio", 0.235, "1", "Poisson's ratio", lo=0, hi=0.5, open_hi=True, fill=True),
    _s("friction_pp", 0.8, "1", "particle-particle static friction coefficient", lo=0, hi=10, fill=True),
    _s("friction_pw", 0.5, "1", "particle-wall static friction coefficient", lo=0, hi=10, fill=True),
    _s("restitution_pp", 0.6, "1", "particle-particle normal restitution coefficient", lo=0, hi=1, open_lo=True, fill=True),
    _s("restitution_pw", 0.5, "1", "particle-wall normal restitution coefficient", lo=0, hi=1, open_lo=True, fill=True),
    _s("tangential_restitution_pp", 0.8, "1", "particle-particle tangential restitution coefficient", lo=0, hi=1, open_lo=True, fill=True),
    _s("tangential_restitution_pw", 0.5, "1", "particle-wall tangential restitution coefficient", lo=0, hi=1, open_lo=True, fill=True),
    _s("rolling_friction_pp", 0.0, "1", "particle-particle rolling friction coefficient (YADE: one value for all pairs)", lo=0, hi=1, fill=True),
    _s("rolling_friction_pw", 0.0, "1", "particle-wall rolling friction coefficient (must equal rolling_friction_pp in YADE)", lo=0, hi=1, fill=True),
    _s("rolling_stiffness_factor", 2.25, "1", "k_r = factor * mu_r^2 * R^2 * k_n,ref (Ai et al. 2011)", lo=0, fill=True),
    _s("contact_law", "hertz_mindlin", "-", "contact law: Hertz-Mindlin, or linear visco-elastic at matched stiffness (cost study)", kind="str", choices=("hertz_mindlin", "linear"), fill=True),
    # --- numerics ---
    _s("dt_safety", 0.25, "1", "time step = dt_safety * min(Rayleigh, Hertz, travel) limits (eq. 18-20)", lo=0, hi=10, open_lo=True, fill=True),
    _s("impact_velocity", 0.0, "m/s", "impact/particle velocity for eq. 19-20; 0 = sqrt(2 g h), h = max(0.35 fill height, drop depth + largest orifice)", lo=0, fill=True),
    _s("seed", 1, "1", "random seed (lattice jitter)", kind="int", lo=0, fill=True),
    _s("verlet_distance_fraction", 0.1, "1", "collider Verlet distance as a fraction of the particle radius", lo=0, hi=2, open_lo=True),
    _s("lattice_spacing_factor", 1.04, "1", "insertion lattice spacing in particle diameters", lo=1.0, hi=3.0, fill=True),
    _s("lattice_jitter", 0.015, "1", "random jitter of lattice points in particle diameters", lo=0, hi=0.2, fill=True),
    _s("fill_rounds", 3, "1", "insertion rounds (top up the free space after each settle)", kind="int", lo=1, hi=20, fill=True),
    _s("settle_damping", 0.5, "1", "Newton numerical damping during fill/settle only (0 during discharge)", lo=0, hi=0.9, fill=True),
    _s("settle_kinetic_energy", 1e-4, "1", "settled when kinetic energy per particle < this * m g d", lo=0, open_lo=True, fill=True),
    _s("settle_time_max", 1.0, "s", "longest settle per insertion round", lo=0, open_lo=True, fill=True),
    _s("fill_collapse_time", 0.02, "s", "shortest time an intermediate insertion round waits for its lattice to collapse before the next top-up", lo=0, fill=True),
    # --- feed during the discharge ---
    _s("feed", "batch", "-", "'batch': the reservoir empties (the thesis); 'recirculate': every particle removed below the orifice is put back at a free position at the top of the reservoir (constant inventory and free surface)", kind="str", choices=("batch", "recirculate")),
    _s("reinsertion_velocity", 0.3, "m/s", "downward speed given to a re-inserted particle (feed='recirculate'); it clears the insertion zone for the next ones", lo=0, hi=10),
    _s("warmup_turnovers", 0.0, "1", "feed='recirculate': the flow rate, its stopping rule and the report ignore the first warmup_turnovers x inventory discharged particles (the filled bed relaxing to the recirculated steady state)", lo=0, hi=20),
    _s("warmup_time", 0.0, "s", "the flow rate, its stopping rule and the report ignore the first warmup_time seconds after the opening (with warmup_turnovers: whichever ends later); for long tubes, where a turnover takes longer than the run and the flow is set up once the opening's dilation has crossed the tube", lo=0),
    _s("max_pending_fraction", 0.05, "1", "feed='recirculate': abort (status feed_saturated) when more than this fraction of the inventory waits below the plate for a free insertion point", lo=0, hi=1, open_lo=True),
    _s("reuse_fill_material", False, "-", "feed='recirculate' only: discharge a filled state made with other friction, restitution, stiffness or rolling friction (the steady state forgets the fill); materials are reassigned and every contact is re-created at the opening", kind="bool"),
    _s("reinsertion_clearance", 0.05, "1", "smallest gap to any particle or wall at re-insertion, in particle diameters", lo=0, hi=2, open_lo=True),
    _s("reinsertion_placement", "random", "-", "feed='recirculate': where re-inserted particles go in the insertion zone: 'random' (uniform random free points; the stream reaches a packing fraction of about 0.15, which caps the feed near 0.15 rho_p v A) or 'lattice' (hexagonal-layer sites first, then random points: a stream of up to about 0.5, about 3x the flow rate at the same reinsertion_velocity)", kind="str", choices=("random", "lattice")),
    # --- stopping rule of each discharge (whichever comes first) ---
    _s("discharge_time_max", 0.6, "s", "longest simulated discharge time", lo=0, open_lo=True),
    _s("funnel_low_fraction", 0.1, "1", "stop when particles above the tube fall below this fraction of those there at opening", lo=0, hi=1),
    _s("target_ci95_fraction", 0.03, "1", "stop when the flow rate's 95% half-width / rate <= this; 0 = off", lo=0, hi=1),
    _s("min_discharge_time", 0.25, "s", "no interval-based stop before the estimate window (from the warm-up's end) is this long", lo=0),
    _s("min_window_turnovers", 0.0, "1", "no interval-based stop before the measuring window (after the warm-up) holds this many inventory turnovers of crossings (docs/window_study.md: shorter windows under-cover)", lo=0, hi=100),
    _s("clog_time", 0.2, "s", "no orifice crossing for this long after opening = clogged", lo=0, open_lo=True),
    _s("stop_check_interval", 0.02, "s", "how often the stopping rule is evaluated", lo=0, open_lo=True),
    # --- sampling ---
    _s("record", True, "-", "record samples and run the sampling guards (off only for overhead benchmarks)", kind="bool"),
    _s("engine_timing", False, "-", "measure the time spent per engine (O.timingEnabled) into summary.json", kind="bool"),
    _s("sample_interval", 0.005, "s", "interval of wall/slab/system samples", lo=0, open_lo=True),
    _s("snapshot_interval", 0.05, "s", "interval of full particle snapshots (positions, velocities); 0 = off", lo=0),
    _s("vtk_interval", 0.0, "s", "discharge: interval of ParaView particle files (RUN/vtk/, YADE's VTKRecorder: spheres with velocity and id; walls once); 0 = off", lo=0),
    _s("crossing_travel_fraction", 0.5, "1", "crossing checks every n steps with n*dt*v_impact <= this * d", lo=0, hi=5, open_lo=True),
    _s("profile_zone_lower_fraction", 1.0 / 3.0, "1", "axial measuring zone of the radial profiles (/ring_samples): lower edge as a fraction of tube_length", lo=0, hi=1),
    _s("profile_zone_upper_fraction", 2.0 / 3.0, "1", "upper edge of the profile measuring zone as a fraction of tube_length", lo=0, hi=1, open_lo=True),
    _s("checkpoint_interval", 0.25, "s", "interval of restart checkpoints during discharge; 0 = off", lo=0),
    # --- guards ---
    _s("max_overlap_fraction", 0.05, "1", "abort when an overlap exceeds this fraction of d", lo=0, hi=1, open_lo=True),
    _s("energy_blowup_factor", 5.0, "1", "abort when kinetic energy > factor * N m g H", lo=0, open_lo=True),
    _s("leak_tolerance", 0.5, "1", "a centre beyond the wall by more than this * particle radius is a leak", lo=0, hi=2, open_lo=True),
    # --- input checks ---
    _s("allow_small_orifice", False, "-", "allow orifices narrower than 3 particle diameters (they clog: a deliberate choice)", kind="bool"),
    _s("angle_of_repose", 26.0, "deg", "angle of repose of the material; the funnel wall must be steeper (thesis: 26 deg)", lo=0, hi=90, open_lo=True, open_hi=True),
]

SPEC_BY_NAME: Dict[str, Spec] = {s.name: s for s in SPECS}

#: Table 4.1 of the thesis (particle properties) as a parameter override set.
#: standard gravity (m/s²), the one value the scenes and the analysis use
GRAVITY = 9.81

THESIS_MATERIAL = dict(
    particle_diameter=0.0003, density=3934.06, young_modulus=75.8e9, poisson_ratio=0.235,
    friction_pp=0.8, friction_pw=0.5, rolling_friction_pp=0.001, rolling_friction_pw=0.001,
    restitution_pp=0.6, restitution_pw=0.5,
    tangential_restitution_pp=0.8, tangential_restitution_pw=0.5,
)

PRESETS: Dict[str, Dict[str, Any]] = {
    # The precision presets (recirculating feed, stop on the interval target): the scaled-down
    # system d = 1 mm, D = 10 mm (D/d = 10), E = 2 MPa, no rolling friction, a 2.5 D tube under a
    # straight head (docs/reservoir_study.md: the head needed). quick: 6 orifices D_o/d = 4.5 .. 7
    # (un-choking sets in between 6.5 and 7.5 mm); standard: D_o/d = 4 .. 8.5, past un-choking.
    # Both measure for at least 2 s and 2 inventory turnovers after the warm-up: shorter windows
    # miss the flow's slow fluctuation and their intervals under-cover (docs/window_study.md: at
    # 5.5 mm, 1 s segments scatter 1.77x their own intervals, 2 s = 2.1 turnovers 1.29x,
    # consistent with 1; at 7 mm the scatter settles at about 2 turnovers too). At 4.5 mm two
    # turnovers take 4.3 s (+ 2.2 s warm-up): quick's time limit is 7 s.
    "quick": dict(
        tube_length=0.025, reservoir="tube", reservoir_height=0.005, feed="recirculate", fill_collapse_time=0.1,
        warmup_turnovers=1.0, orifice_diameters=[0.0045, 0.005, 0.0055, 0.006, 0.0065, 0.007], target_ci95_fraction=0.05,
        discharge_time_max=7.0, min_discharge_time=2.0, min_window_turnovers=2.0, checkpoint_interval=0.5,
        snapshot_interval=0.1,
    ),
    "standard": dict(
        tube_length=0.025, reservoir="tube", reservoir_height=0.005, feed="recirculate", fill_collapse_time=0.1,
        warmup_turnovers=1.0, orifice_diameters=[0.004, 0.0045, 0.005, 0.0055, 0.006, 0.0065, 0.007, 0.0075, 0.0085],
        target_ci95_fraction=0.03, discharge_time_max=16.0, min_discharge_time=2.0, min_window_turnovers=2.0,
        checkpoint_interval=0.5, snapshot_interval=0.2,
    ),
    # Long tubes (density waves, thesis section 5.6): D/d = 7 inside the 6 < D/d < 30 range where
    # waves are reported (Raafat et al.), L = 30 D, a recirculating feed under a head of 3 D, so
    # the tube stays full and the inflow steady for the whole run (a first run under a 1 D head:
    # the flowing bed compacted ~5 % and its free surface sank 6 mm into the tube) (a turnover of the 0.21 m tube
    # takes ~8 s, longer than the run: the window starts after warmup_time, once the opening's
    # dilation front has crossed the tube). Four orifices, D_o/D = 0.57 / 0.64 / 0.71 / 0.79.
    # Axial sampling (docs/waves.md derives it): slabs 2 d = 2 mm; expected wave speed
    # c ~ 4 sqrt(g D) ~ 1 m/s (the thesis' short-tube waves crossed 0.06 m in ~0.06 s at D = 7.7 mm),
    # so a sample every 2 ms lets a wave move at most one slab between samples.
    # impact_velocity 0.45 m/s: the fastest particles fall ~8 mm (below the orifice, inside a wave's
    # low-density "bubble", the insertion lattice's accumulated gaps); the default 0.35 x fill height
    # (0.076 m -> 1.2 m/s) would cut dt 2.7x for speeds no particle reaches (the overlap guard checks).
    "long_tube": dict(
        tube_diameter=0.007, tube_length=0.21, reservoir="tube", reservoir_height=0.021, feed="recirculate",
        particle_diameter=0.001, orifice_diameters=[0.004, 0.0045, 0.005, 0.0055], wall_segments=30,
        impact_velocity=0.45, fill_rounds=6, fill_collapse_time=0.1, settle_time_max=1.0,
        warmup_time=0.3, discharge_time_max=1.3, target_ci95_fraction=0.0, min_discharge_time=0.0,
        sample_interval=0.002, snapshot_interval=0.25, checkpoint_interval=0.25, clog_time=0.2,
    ),
    # The thesis' long tube (0.3 m, D = 7.747 mm, d = 300 um, Table 4.1 material but E as the
    # quick scale): ~6e5 particles -- listed for its cost estimate (--dry-run), not run here.
    "long_tube_thesis": dict(
        THESIS_MATERIAL, young_modulus=2.0e6, rolling_friction_pp=0.0, rolling_friction_pw=0.0,
        tube_diameter=0.007747, tube_length=0.3, reservoir="tube", reservoir_height=0.007747, feed="recirculate",
        orifice_diameters=[0.0030, 0.0035, 0.0045, 0.0055], wall_segments=40, facets_per_circle=48, impact_velocity=0.45,
        warmup_time=0.3, discharge_time_max=1.6, target_ci95_fraction=0.0, min_discharge_time=0.0,
        sample_interval=0.001, snapshot_interval=0.1, checkpoint_interval=0.1,
    ),
    # A tiny long tube for the tests: L/D = 10 at D/d = 5, a few hundred particles.
    "tiny_long_tube": dict(
        tube_diameter=0.005, tube_length=0.05, reservoir="tube", reservoir_height=0.005, feed="recirculate",
        particle_diameter=0.001, orifice_diameters=[0.004], wall_segments=5, facets_per_circle=16,
        impact_velocity=0.45, fill_rounds=4, fill_collapse_time=0.1, settle_time_max=0.4,
        warmup_time=0.1, discharge_time_max=0.5, target_ci95_fraction=0.0, min_discharge_time=0.0,
        sample_interval=0.004, snapshot_interval=0.0, checkpoint_interval=0.0, clog_time=0.15,
    ),
    # The first quick sweep (batch feed, the funnel empties): d = 1 mm (D/d = 10), E = 2 MPa, no
    # rolling friction, a 3 D long tube under a 60-degree funnel, 4 orifices. These are the
    # parameters' base values.
    "quick_batch": dict(),
    # Table 4.1 + the thesis' short 7.747 mm tube (section 4.2.3). Far too big to run here.
    "thesis": dict(
        THESIS_MATERIAL,
        tube_diameter=0.007747, tube_length=0.075, funnel_diameter=0.02324, funnel_wall_angle=60.0,
        orifice_diameters=[0.0030, 0.0035, 0.0040, 0.0045, 0.0050, 0.0055, 0.0060, 0.0065, 0.0070, 0.0075],
        wall_segments=25, facets_per_circle=48, sample_interval=0.002, snapshot_interval=0.02,
        discharge_time_max=5.0, settle_time_max=2.0,
    ),
    # The thesis' run cases at scaled cost (drivers/thesis/cases.py): Table 4.1's material
    # (rolling friction 0.001) with E softened to 2 MPa (docs/study.md: the flow rate converged
    # at 2 MPa at D/d = 8; the campaign's 'stiffness' figure checks it at d = 600 um), the
    # study's recirculating short tube (L = 2 D under a 0.5 D head: the flow rate needs L >= 2 D).
    # Base: d = 600 um (the thesis' largest and cheapest size) in the 7.747 mm tube; the groups
    # of drivers.thesis.cases set d, D, L, the facets, the friction and the orifice, and each case's
    # time budget (discharge_time_max, warm-up and window turnovers from the CPU-hour budget).
    # One turnover of warm-up, >= 2 turnovers of window where the budget allows, +-3 %.
    "thesis_scaled": dict(
        THESIS_MATERIAL, particle_diameter=0.0006, young_modulus=2.0e6,
        tube_diameter=0.007747, tube_length=0.015494, reservoir="tube", reservoir_height=0.0038735,
        feed="recirculate", fill_collapse_time=0.1, facets_per_circle=32, wall_segments=4,
        orifice_diameters=[0.0036], warmup_turnovers=1.0, target_ci95_fraction=0.03, min_discharge_time=0.5,
        min_window_turnovers=2.0, discharge_time_max=3.0, snapshot_interval=0.1, checkpoint_interval=0.25,
    ),
    # The speed/accuracy study's reference (drivers.study): D/d = 8, one orifice D_o/d = 5, the
    # precision machinery (recirculating feed under a 0.5 D straight head, one-turnover warm-up,
    # >= 2 s and >= 2 turnovers of window, stop at +-3 %), so that every case's effect is resolved.
    # L = 2 D: the flow rate needs L >= 2 D (the batch study: 1 D +10.5 %); rolling friction 0.001
    # (Table 4.1) so that "rolling friction off" is a case.
    "study": dict(
        tube_diameter=0.008, tube_length=0.016, reservoir="tube", reservoir_height=0.004, feed="recirculate",
        particle_diameter=0.001, orifice_diameters=[0.005], wall_segments=4, fill_collapse_time=0.1,
        warmup_turnovers=1.0, target_ci95_fraction=0.03, min_discharge_time=2.0, min_window_turnovers=2.0,
        discharge_time_max=14.0, snapshot_interval=0.1, checkpoint_interval=0.5,
        rolling_friction_pp=0.001, rolling_friction_pw=0.001,
    ),
    # A recirculating short tube (no funnel): a straight head of one diameter keeps the tube
    # full; particles leaving the orifice are put back on top. Small enough for a test: ~440
    # particles, 0.75 s = about 2.2 turnovers of the inventory at D_o = 5 mm (fill + discharge
    # 33 s in the idle test suite; the 12 mm tube with four fill rounds took 198 s for its two).
    "tiny_recirculating": dict(
        tube_diameter=0.008, tube_length=0.008, reservoir="tube", reservoir_height=0.004, funnel_diameter=0.012,
        particle_diameter=0.001, orifice_diameters=[0.005], wall_segments=3, facets_per_circle=16,
        feed="recirculate", fill_rounds=2, fill_collapse_time=0.1, settle_time_max=0.4,
        dt_safety=0.25, discharge_time_max=0.75,
        target_ci95_fraction=0.0, sample_interval=0.01, snapshot_interval=0.0, checkpoint_interval=0.0,
        young_modulus=5e6, clog_time=0.15, funnel_low_fraction=0.0,
    ),
    # A few hundred particles: for tests (seconds per run). dt_safety 0.25 (the default; 0.5 is
    # in the range the study calls non-settling); fill + 2 discharges 37 s here (25 s at 0.5).
    "tiny": dict(
        tube_diameter=0.008, tube_length=0.016, funnel_diameter=0.012, funnel_wall_angle=60.0,
        particle_diameter=0.001, orifice_diameters=[0.004, 0.006], wall_segments=4,
        facets_per_circle=16, fill_rounds=3, settle_time_max=0.4, dt_safety=0.25, discharge_time_max=0.3,
        min_discharge_time=0.1, sample_interval=0.005, snapshot_interval=0.05,
        checkpoint_interval=0.0, young_modulus=5e6, clog_time=0.15, funnel_low_fraction=0.0,
    ),
}

#: Names that are not scene parameters but may appear on a yade-batch table line.
RUN_CONTROL_KEYS = ("preset", "out", "stage", "filled_state", "material", "description")


def _check_number(spec: Spec, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"parameter {spec.name!r}: value {value!r} is not a number "
                             f"(allowed range {spec.range_text()} {spec.unit})")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"parameter {spec.name!r}: value {value!r} is not finite "
                             f"(allowed range {spec.range_text()} {spec.unit})")
    bad = False
    if spec.lo is not None and (v < spec.lo or (spec.open_lo and v == spec.lo)):
        bad = True
    if spec.hi is not None and (v > spec.hi or (spec.open_hi and v == spec.hi)):
        bad = True
    if bad:
        raise ParameterError(f"parameter {spec.name!r}: value {value!r} is outside the allowed "
                             f"range {spec.range_text()} {spec.unit}")
    return v


def coerce(name: str, value: Any, spec_by_name: Optional[Dict[str, Spec]] = None) -> Any:
    """Check one value against its spec and return it in canonical type."""
    spec_by_name = SPEC_BY_NAME if spec_by_name is None else spec_by_name
    if name not in spec_by_name:
        raise ParameterError(f"unknown parameter {name!r}; known parameters: "
                             + ", ".join(sorted(spec_by_name)))
    spec = spec_by_name[name]
    if spec.kind == "float":
        return _check_number(spec, value)
    if spec.kind == "int":
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"parameter {name!r}: value {value!r} is not an integer "
                                 f"(allowed range {spec.range_text()})")
        _check_number(spec, value)
        return int(value)
    if spec.kind == "bool":
        if isinstance(value, bool):
            return value
        if value in (0, 1):
            return bool(value)
        raise ParameterError(f"parameter {name!r}: value {value!r} is not a boolean (True/False)")
    if spec.kind == "str":
        if not isinstance(value, str) or (spec.choices and value not in spec.choices):
            raise ParameterError(f"parameter {name!r}: value {value!r} is not allowed; "
                                 f"allowed: {spec.range_text()}")
        return value
    if spec.kind == "floatlist":
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, (list, tuple)):
            raise ParameterError(f"parameter {name!r}: value {value!r} is not a list of numbers ({spec.unit})")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ParameterError(f"parameter {name!r}: element {v!r} of {list(value)!r} must be a "
                                     f"positive number in {spec.unit} (allowed range (0, +inf))")
            out.append(float(v))
        return out
    raise AssertionError(spec.kind)  # pragma: no cover - programming error


def parse_value(text: str, key: str = "") -> Any:
    """Parse a ``--set key=value`` value with the one literal reader
    (:func:`tubeflow.core.literal.parse_literal`: numbers, quoted strings, True/False/None, lists and
    tuples of these; an unquoted word is that word as a string). Anything else -- a name, a
    call, an operator, a comprehension -- raises :class:`ParameterError`; nothing is evaluated."""
    from tubeflow.core.literal import LiteralError, parse_literal
    try:
        return parse_literal(text, bare_words=True)
    except LiteralError as exc:
        raise ParameterError(f"--set {key or '?'}: {exc}") from None


def parse_assignments(items: Iterable[str]) -> Dict[str, Any]:
    out: Dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ParameterError(f"--set expects key=value, got {item!r}")
        key, text = item.split("=", 1)
        out[key.strip()] = parse_value(text.strip(), key.strip())
    return out


def load_material_file(path: str, spec_by_name: Optional[Dict[str, Spec]] = None) -> Dict[str, Any]:
    """A calibrated material file: JSON with a ``parameters`` object (see calibration/)."""
    try:
        with open(path) as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"material file {path!r} does not exist")
    except json.JSONDecodeError as exc:
        raise ParameterError(f"material file {path!r} is not valid JSON: {exc}")
    params = data.get("parameters") if isinstance(data, dict) else None
    if not isinstance(params, dict):
        raise ParameterError(f"material file {path!r} has no 'parameters' object")
    spec_by_name = SPEC_BY_NAME if spec_by_name is None else spec_by_name
    for k in params:
        if k not in spec_by_name or not spec_by_name[k].fill:
            raise ParameterError(f"material file {path!r}: {k!r} is not a material/contact parameter")
    return params


def resolve(preset: str = "quick", overrides: Optional[Dict[str, Any]] = None,
            material_file: Optional[str] = None, specs: Optional[List[Spec]] = None,
            presets: Optional[Dict[str, Dict[str, Any]]] = None,
            cross: Optional[Callable[[Dict[str, Any]], None]] = None) -> Dict[str, Any]:
    """Build and validate a full parameter set (defaults <- preset <- material <- overrides).

    ``specs``/``presets``/``cross`` default to the discharge scene's; other scenes (the
    angle-of-repose heap) pass their own lists built from the same :class:`Spec`.
    """
    specs = SPECS if specs is None else specs
    presets = PRESETS if presets is None else presets
    cross = validate_cross if cross is None else cross
    by_name = {s.name: s for s in specs}
    if preset not in presets:
        raise ParameterError(f"unknown preset {preset!r}; allowed: {', '.join(presets)}")
    values = {s.name: (list(s.default) if isinstance(s.default, list) else s.default) for s in specs}
    values.update(presets[preset])
    if material_file:
        values.update(load_material_file(material_file, by_name))
    for k, v in (overrides or {}).items():
        if k not in by_name:
            coerce(k, v, by_name)  # raises "unknown parameter"
        values[k] = v
    values = {k: coerce(k, v, by_name) for k, v in values.items()}
    cross(values)
    return values


def validate_cross(p: Dict[str, Any]) -> None:
    """Checks that involve several parameters."""
    d, D = p["particle_diameter"], p["tube_diameter"]
    if not p["orifice_diameters"]:
        raise ParameterError("parameter 'orifice_diameters': the list is empty; give at least one diameter in m")
    for do in p["orifice_diameters"]:
        if do >= D:
            raise ParameterError(f"parameter 'orifice_diameters': value {do!r} m is not narrower than "
                                 f"tube_diameter={D!r} m (allowed range (particle_diameter, tube_diameter) "
                                 f"= ({d!r}, {D!r}) m)")
        if do <= d:
            raise ParameterError(f"parameter 'orifice_diameters': value {do!r} m is not wider than "
                                 f"particle_diameter={d!r} m (allowed range ({d!r}, {D!r}) m)")
    if D < 3 * d:
        raise ParameterError(f"parameter 'tube_diameter': value {D!r} m is less than 3 particle "
                             f"diameters ({3*d!r} m); allowed range [3 d, +inf)")
    if p["funnel_diameter"] <= D:
        raise ParameterError(f"parameter 'funnel_diameter': value {p['funnel_diameter']!r} m must exceed "
                             f"tube_diameter={D!r} m (allowed range ({D!r}, +inf) m)")
    if p["tube_length"] < 2 * d:
        raise ParameterError(f"parameter 'tube_length': value {p['tube_length']!r} m is shorter than "
                             f"two particle diameters (allowed range [{2*d!r}, +inf) m)")
    for h in p["measuring_plane_heights"]:
        if h >= p["tube_length"]:
            raise ParameterError(f"parameter 'measuring_plane_heights': value {h!r} m is not inside the "
                                 f"tube (allowed range (0, {p['tube_length']!r}) m)")
    check_rolling_friction(p)
    if p["lattice_jitter"] >= 0.5 * (p["lattice_spacing_factor"] - 1.0):
        raise ParameterError(f"parameter 'lattice_jitter': value {p['lattice_jitter']!r} must be below half the "
                             f"lattice gap, (lattice_spacing_factor - 1) / 2 = "
                             f"{0.5 * (p['lattice_spacing_factor'] - 1.0):.4g} (else inserted particles overlap)")
    if p["profile_zone_upper_fraction"] <= p["profile_zone_lower_fraction"]:
        raise ParameterError(f"parameter 'profile_zone_upper_fraction': value {p['profile_zone_upper_fraction']!r} must "
                             f"exceed profile_zone_lower_fraction={p['profile_zone_lower_fraction']!r} (allowed range "
                             f"({p['profile_zone_lower_fraction']!r}, 1])")
    if p["feed"] == "recirculate" and p["reservoir"] == "funnel" and \
            (1.0 - p["funnel_fill_fraction"]) * derived(p)["funnel_height"] < 2.0 * d:
        raise ParameterError(f"parameter 'funnel_fill_fraction': value {p['funnel_fill_fraction']!r} leaves less than two "
                             f"particle diameters above the bed for re-insertion (feed='recirculate'); allowed range "
                             f"(0, {1.0 - 2.0 * d / derived(p)['funnel_height']:.3g}]")
    if p["tube_inclination"] > 0 and p["reservoir"] == "funnel":
        # the scene tilts gravity, not the walls: with a funnel the whole funnel would tilt with the tube
        raise ParameterError(f"parameter 'tube_inclination': value {p['tube_inclination']!r} deg is not allowed with "
                             f"reservoir='funnel' (gravity is rotated for the whole scene, so the funnel would tilt "
                             f"with the tube); allowed: tube_inclination=0 with reservoir='funnel', or "
                             f"tube_inclination in [0, 80] deg with reservoir='tube' (an inclined tube fed at its top: "
                             f"feed='recirculate', as the quick preset)")
    if p["reuse_fill_material"] and p["feed"] != "recirculate":
        raise ParameterError("parameter 'reuse_fill_material': value True needs feed='recirculate' (a batch "
                             "discharge keeps the memory of its fill); allowed: False, or feed='recirculate'")
    if 0 < p["slab_height"] < d:
        raise ParameterError(f"parameter 'slab_height': value {p['slab_height']!r} m is below one particle "
                             f"diameter (allowed: 0 or [{d!r}, tube_length] m)")
    # --- input checks ---
    if not p["allow_small_orifice"]:
        for do in p["orifice_diameters"]:
            if do < 3 * d:
                raise ParameterError(f"parameter 'orifice_diameters': value {do!r} m is below 3 particle diameters "
                                     f"(D_o/d = {do / d:.3g}; allowed range [{3 * d!r}, {D!r}) m; such orifices clog: "
                                     f"set allow_small_orifice=True to run them anyway)")
    if p["reservoir"] == "funnel" and p["funnel_wall_angle"] <= p["angle_of_repose"]:
        raise ParameterError(f"parameter 'funnel_wall_angle': value {p['funnel_wall_angle']!r} deg is not steeper than "
                             f"angle_of_repose={p['angle_of_repose']!r} deg (allowed range ({p['angle_of_repose']!r}, 89] "
                             f"deg; a flatter funnel does not empty)")
    if p["tube_length"] < 3 * d:
        raise ParameterError(f"parameter 'tube_length': value {p['tube_length']!r} m is too short for the sampling "
                             f"zone: its middle third (the profile zone) must span one particle diameter "
                             f"(allowed range [{3 * d!r}, +inf) m)")
    for h in p["measuring_plane_heights"]:
        if not d <= h <= p["tube_length"] - d:
            raise ParameterError(f"parameter 'measuring_plane_heights': value {h!r} m leaves no particle diameter to "
                                 f"the plate or the funnel neck (allowed range [{d!r}, {p['tube_length'] - d!r}] m)")


def check_rolling_friction(p: Dict[str, Any]) -> None:
    """YADE's Hertz-Mindlin rolling resistance (Ip2 eta/krot) takes one value for all pairs."""
    if p["rolling_friction_pp"] != p["rolling_friction_pw"]:
        raise ParameterError(
            "parameters 'rolling_friction_pp'/'rolling_friction_pw': values "
            f"{p['rolling_friction_pp']!r} and {p['rolling_friction_pw']!r} differ, but YADE's "
            "Hertz-Mindlin rolling resistance (Ip2 eta/krot) takes one value for all pairs; "
            "allowed: equal values in [0, 1]")


def derived(p: Dict[str, Any]) -> Dict[str, Any]:
    """Quantities that follow from the parameters (heights, defaults that depend on d)."""
    d = p["particle_diameter"]
    rt, rf = p["tube_diameter"] / 2, p["funnel_diameter"] / 2
    if p.get("reservoir", "funnel") == "tube":
        # a straight head above the tube, filled to its top, with room above it to re-insert
        head = p["reservoir_height"] or p["tube_diameter"]
        rf, funnel_height = rt, 0.0
        fill_top, domain_top = p["tube_length"] + head, p["tube_length"] + head + 3 * d
        head += 3 * d
    else:
        head = 0.0
        funnel_height = (rf - rt) * math.tan(math.radians(p["funnel_wall_angle"]))
        fill_top = p["tube_length"] + p["funnel_fill_fraction"] * funnel_height
        domain_top = p["tube_length"] + funnel_height
    out = dict(
        tube_radius=rt,
        funnel_radius=rf,
        funnel_height=funnel_height,
        head_height=head,
        fill_top=fill_top,
        domain_top=domain_top,
        slab_height=p["slab_height"] if p["slab_height"] > 0 else 2 * d,
        # fastest particles: the collapsing insertion lattice (a fall of ~35 % of the bed height)
        # or a particle leaving the largest orifice and falling to the removal depth
        characteristic_fall_height=max(0.35 * fill_top,
                                       (p["drop_depth"] if p["drop_depth"] > 0 else 3 * d)
                                       + max(p["orifice_diameters"])),
        drop_depth=p["drop_depth"] if p["drop_depth"] > 0 else 3 * d,
        measuring_plane_heights=p["measuring_plane_heights"] or [0.5 * p["tube_length"]],
        particle_mass=p["density"] * math.pi * d ** 3 / 6,
        wall_young_modulus=p["wall_young_modulus"] or p["young_modulus"],
    )
    return out


_TYPED_CLASSES: Dict[tuple, type] = {}


def typed(p: Dict[str, Any], specs: Optional[List[Spec]] = None):
    """A frozen, typed view of a resolved parameter set (``p.tube_diameter`` or
    ``p["tube_diameter"]``): an unknown or misspelt name raises :class:`ParameterError` at the
    first access, and nothing can be changed during a run. ``as_dict()`` gives the plain dict
    (for JSON and summaries). Built from the one table, :data:`SPECS` (or ``specs``)."""
    specs = SPECS if specs is None else specs
    names = tuple(s.name for s in specs)
    cls = _TYPED_CLASSES.get(names)
    if cls is None:
        import dataclasses
        types = {"float": float, "int": int, "bool": bool, "str": str, "floatlist": tuple}
        cls = dataclasses.make_dataclass(
            "Parameters", [(s.name, types.get(s.kind, object)) for s in specs], frozen=True,
            namespace=dict(__getitem__=_typed_getitem, get=_typed_get, as_dict=_typed_as_dict,
                           keys=lambda self: list(names), __contains__=lambda self, k: k in names,
                           __getattr__=_typed_getattr))
        _TYPED_CLASSES[names] = cls
    missing = [n for n in names if n not in p]
    extra = [n for n in p if n not in names]
    if missing or extra:
        raise ParameterError(f"parameter set does not match the table: missing {missing}, unknown {extra}")
    return cls(**{n: (tuple(p[n]) if isinstance(p[n], list) else p[n]) for n in names})


def _typed_getattr(self, name):
    if name.startswith("__"):
        raise AttributeError(name)
    raise ParameterError(f"unknown parameter {name!r} (not in the parameter table)")


def _typed_getitem(self, name):
    if name not in self.keys():
        raise ParameterError(f"unknown parameter {name!r} (not in the parameter table)")
    return getattr(self, name)


def _typed_get(self, name, default=None):
    return getattr(self, name) if name in self.keys() else default


def _typed_as_dict(self):
    return {n: (list(v) if isinstance(v, tuple) else v) for n, v in ((n, getattr(self, n)) for n in self.keys())}


#: fill parameters a recirculating discharge may change on a reused filled state
#: (``reuse_fill_material``): material and contact properties, not the geometry, the particle
#: size or density (the inventory's mass) or the contact law
MATERIAL_REUSABLE = ("young_modulus", "wall_young_modulus", "poisson_ratio", "friction_pp", "friction_pw",
                     "restitution_pp", "restitution_pw", "tangential_restitution_pp", "tangential_restitution_pw",
                     "rolling_friction_pp", "rolling_friction_pw", "rolling_stiffness_factor", "dt_safety")


def digest(values: Dict[str, Any], length: int = 16) -> str:
    """The one answer to "same parameters?": the first ``length`` hex digits of the SHA-256 of
    ``values`` as JSON with sorted keys (a value JSON cannot write is written as its ``str``).
    Every reuse check of the package (filled states, case records, study cases, heaps, the
    calibration's runs) is this digest of its own parameter set."""
    return hashlib.sha256(json.dumps(values, sort_keys=True, default=str).encode()).hexdigest()[:length]


def fill_hash(p: Dict[str, Any]) -> str:
    """Digest of the parameters that determine the filled state (reuse check)."""
    return digest({s.name: p[s.name] for s in SPECS if s.fill})


def describe_markdown() -> str:
    """The parameter table of docs/parameters.md (name, default, unit, range, meaning)."""
    rows = ["| name | default (base values = `quick_batch`) | unit | allowed | meaning |", "|---|---|---|---|---|"]
    for s in SPECS:
        rows.append(f"| `{s.name}` | `{s.default!r}` | {s.unit} | {s.range_text()} | {s.doc} |")
    return "\n".join(rows)


README_BEGIN = "<!-- params:begin (generated by python3 -m tubeflow.core.params --update docs/parameters.md) -->"
README_END = "<!-- params:end -->"


def update_readme(path: str) -> None:
    """Replace the generated parameter table in ``path`` (docs/parameters.md)."""
    from tubeflow.core.runfiles import replace_generated_section
    replace_generated_section(path, README_BEGIN, README_END, describe_markdown())


if __name__ == "__main__":  # python3 -m tubeflow.core.params [--update docs/parameters.md]
    import sys
    if len(sys.argv) == 3 and sys.argv[1] == "--update":
        update_readme(sys.argv[2])
    else:
        print(describe_markdown())

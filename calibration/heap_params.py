"""Parameters of the angle-of-repose heap scene. Pure Python.

The material, contact and numerics parameters are the discharge scene's own
:class:`tubeflow.core.params.Spec` objects, taken from :data:`tubeflow.core.params.SPECS` by name (one
definition of each name, unit and range); the heap geometry, the wall removal and the
measurement have their own specs below. Defaults are the discharge scene's ``quick`` scale
(d = 1 mm, E = 2 MPa), so a friction calibrated here applies to the quick preset.

Parameter set = defaults <- preset <- material file <- ``--set`` overrides, validated by
:func:`validate_heap` (via :func:`tubeflow.core.params.resolve`).
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Optional

from tubeflow.core import params as P
from tubeflow.core.params import ParameterError, Spec

#: Parameters shared with the discharge scene (same Spec objects, same defaults).
SHARED_NAMES = (
    "particle_diameter", "density", "young_modulus", "wall_young_modulus", "poisson_ratio",
    "friction_pp", "friction_pw", "restitution_pp", "restitution_pw",
    "tangential_restitution_pp", "tangential_restitution_pw", "rolling_friction_pp",
    "rolling_friction_pw", "rolling_stiffness_factor", "contact_law",
    "dt_safety", "impact_velocity", "seed", "verlet_distance_fraction", "lattice_spacing_factor",
    "lattice_jitter", "fill_rounds", "settle_damping", "settle_kinetic_energy", "settle_time_max",
    "facets_per_circle", "max_overlap_fraction", "energy_blowup_factor", "leak_tolerance",
    "sample_interval",
)

#: The material/contact parameters a calibrated material file carries (not the scale: the
#: particle size and the softened Young's modulus belong to the preset).
MATERIAL_NAMES = (
    "density", "poisson_ratio", "friction_pp", "friction_pw", "restitution_pp", "restitution_pw",
    "tangential_restitution_pp", "tangential_restitution_pw", "rolling_friction_pp",
    "rolling_friction_pw", "rolling_stiffness_factor",
)


def _s(*a, **k) -> Spec:
    return Spec(*a, **k)


HEAP_ONLY: List[Spec] = [
    # --- container on the base plate (z = 0 is the plate, z the vertical axis) ---
    _s("container", "cone", "-", "confining wall: 'cone' (apex up, removed at once or lifted; thesis Fig. 4.5) "
       "or 'cylinder' (lifted-cylinder bench test)", kind="str", choices=("cone", "cylinder")),
    _s("container_radius", 0.010, "m", "inner radius of the container at the plate", lo=0, open_lo=True),
    _s("cone_wall_angle", 40.0, "deg", "cone wall angle from the horizontal (must exceed the angle of repose)",
       lo=15, hi=75),
    _s("fill_height", 0.0, "m", "fill height; 0 = the whole cone, or 2 container radii for the cylinder", lo=0),
    _s("lift_speed", 0.0, "m/s", "speed at which the container is lifted; 0 = removed at once", lo=0, hi=5),
    _s("lift_clearance", 0.0, "m", "the lifted container is removed once its rim is this far above the "
       "highest particle; 0 = one particle diameter", lo=0),
    _s("plate_radius", 0.0, "m", "radius of the base plate (particles rolling beyond it are removed); "
       "0 = 2 container radii", lo=0),
    _s("base", "random", "-", "base plate: 'random' (a disordered layer of fixed particles of the particle "
       "material, random sequential addition), 'hex' (a jittered hexagonal layer: an ordered packing grows on it "
       "and traps even frictionless spheres at ~20 deg) or 'smooth' (the bare plate, wall material: spheres "
       "without rolling resistance roll away on it and the heap spreads out)", kind="str",
       choices=("random", "hex", "smooth")),
    _s("base_coverage", 0.5, "1", "area fraction covered by the random base layer (jamming limit 0.547)",
       lo=0.1, hi=0.54),
    _s("base_spacing", 1.25, "1", "centre spacing of the hex base layer, in particle diameters", lo=1.02, hi=1.9),
    _s("base_jitter", 0.08, "1", "random jitter of the hex base's particles, in particle diameters", lo=0, hi=0.4),
    _s("heap_damping", 0.0, "1", "Newton numerical damping while the heap forms (0 = physical; the fill/settle "
       "stages use settle_damping)", lo=0, hi=0.9),
    # --- rest criterion and guards ---
    _s("rest_kinetic_energy", 1e-5, "1", "at rest when the translational kinetic energy per particle, without "
       "the fastest rest_ignore_fraction of them, is < this * m g d ...", lo=0, open_lo=True),
    _s("rest_ignore_fraction", 0.01, "1", "fraction of the fastest particles left out of the rest criterion "
       "(stragglers rolling away over the base at the toe)", lo=0, hi=0.2),
    _s("rest_hold_time", 0.03, "s", "... for this long without interruption", lo=0),
    _s("rest_time_min", 0.05, "s", "no rest check before this time after the wall is gone", lo=0),
    _s("rest_time_max", 1.0, "s", "longest heap formation after the wall is gone; then 'not_settled'", lo=0,
       open_lo=True),
    _s("check_interval", 0.005, "s", "how often the rest criterion and the guards are evaluated", lo=0,
       open_lo=True),
    _s("max_escaped_fraction", 0.25, "1", "particles rolling over the plate edge are removed; more than this "
       "fraction of them = 'escaped' (the heap spread over the plate)", lo=0, hi=1),
    # --- measurement of the angle (calibration/slope.py) ---
    _s("n_sectors", 12, "1", "azimuthal sectors: one flank fit each", kind="int", lo=3, hi=72),
    _s("apex_exclusion", 0.25, "1", "surface points above (1 - this) * heap height are the apex: excluded",
       lo=0, hi=0.9),
    _s("toe_exclusion", 0.15, "1", "surface points below this * heap height are the toe: excluded", lo=0, hi=0.9),
    _s("surface_bin_width", 0.0, "m", "radial bin width of the surface search; 0 = one particle diameter", lo=0),
    _s("min_points_per_sector", 3, "1", "a sector needs this many surface points in the window to be fitted",
       kind="int", lo=2, hi=1000),
]

HEAP_SPECS: List[Spec] = [P.SPEC_BY_NAME[n] for n in SHARED_NAMES] + HEAP_ONLY
HEAP_SPEC_BY_NAME: Dict[str, Spec] = {s.name: s for s in HEAP_SPECS}

HEAP_PRESETS: Dict[str, Dict[str, Any]] = {
    # quick-scale particles (d = 1 mm, E = 2 MPa): a 40 deg cone of radius 12 d, ~850 particles,
    # removed at once; ~20-30 s per heap on one core.
    "quick": dict(container_radius=0.012, dt_safety=0.5, fill_rounds=2, settle_time_max=0.5),
    # the lifted-cylinder bench test at the same scale
    "cylinder": dict(container="cylinder", container_radius=0.008, fill_height=0.016, lift_speed=0.05,
                     dt_safety=0.5, fill_rounds=2, settle_time_max=0.5),
    # a few hundred particles: for the tests (seconds)
    "tiny": dict(container_radius=0.0085, dt_safety=0.5, fill_rounds=2, settle_time_max=0.3,
                 rest_time_max=0.6, n_sectors=8, min_points_per_sector=2),
    # Table 4.1 particles (d = 0.3 mm, E = 75.8 GPa): a cone of ~20 d radius. Far more steps
    # (dt ~ 5e-7 s): hours on one core.
    "thesis": dict(P.THESIS_MATERIAL, container_radius=0.006, dt_safety=0.5, settle_time_max=0.5),
}


def validate_heap(p: Dict[str, Any]) -> None:
    """Checks that involve several heap parameters."""
    d = p["particle_diameter"]
    R = p["container_radius"]
    if R < 4 * d:
        raise ParameterError(f"parameter 'container_radius': value {R!r} m is less than 4 particle diameters "
                             f"({4 * d!r} m); allowed range [4 d, +inf) m")
    if 0 < p["plate_radius"] < 1.5 * R:
        raise ParameterError(f"parameter 'plate_radius': value {p['plate_radius']!r} m must be 0 or at least "
                             f"1.5 container radii (allowed: 0 or [{1.5 * R!r}, +inf) m)")
    if 0 < p["fill_height"] < 2 * d:
        raise ParameterError(f"parameter 'fill_height': value {p['fill_height']!r} m is below two particle "
                             f"diameters (allowed: 0 or [{2 * d!r}, +inf) m)")
    if p["container"] == "cone" and p["fill_height"] > cone_height(p) + 1e-12:
        raise ParameterError(f"parameter 'fill_height': value {p['fill_height']!r} m exceeds the cone height "
                             f"{cone_height(p):.4g} m (allowed: 0 or [2 d, cone height] m)")
    if p["apex_exclusion"] + p["toe_exclusion"] >= 0.8:
        raise ParameterError(f"parameters 'apex_exclusion' + 'toe_exclusion' = "
                             f"{p['apex_exclusion'] + p['toe_exclusion']!r} leave less than 20 % of the heap "
                             f"height for the slope fit (allowed: sum < 0.8)")
    if 0 < p["surface_bin_width"] < 0.5 * d:
        raise ParameterError(f"parameter 'surface_bin_width': value {p['surface_bin_width']!r} m is below half a "
                             f"particle diameter (allowed: 0 or [{0.5 * d!r}, +inf) m)")
    P.check_rolling_friction(p)
    if p["base"] == "hex" and p["base_jitter"] >= 0.5 * (p["base_spacing"] - 1.0):
        raise ParameterError(f"parameter 'base_jitter': value {p['base_jitter']!r} must be below half the base "
                             f"layer's gap, (base_spacing - 1) / 2 = {0.5 * (p['base_spacing'] - 1.0):.4g}")
    if p["lattice_jitter"] >= 0.5 * (p["lattice_spacing_factor"] - 1.0):
        raise ParameterError(f"parameter 'lattice_jitter': value {p['lattice_jitter']!r} must be below half the "
                             f"lattice gap, (lattice_spacing_factor - 1) / 2 = "
                             f"{0.5 * (p['lattice_spacing_factor'] - 1.0):.4g}")


def resolve_heap(preset: str = "quick", overrides: Optional[Dict[str, Any]] = None,
                 material_file: Optional[str] = None) -> Dict[str, Any]:
    """The validated heap parameter set (raises ParameterError naming the bad parameter)."""
    return P.resolve(preset, overrides, material_file, specs=HEAP_SPECS, presets=HEAP_PRESETS, cross=validate_heap)


def cone_height(p: Dict[str, Any]) -> float:
    return p["container_radius"] * math.tan(math.radians(p["cone_wall_angle"]))


def derived_heap(p: Dict[str, Any]) -> Dict[str, Any]:
    d = p["particle_diameter"]
    R = p["container_radius"]
    if p["container"] == "cone":
        height = cone_height(p)
        fill = p["fill_height"] or height
    else:
        height = p["fill_height"] or 2 * R
        fill = height
        height = fill + 2 * d          # the cylinder reaches a little above the fill
    return dict(
        container_height=height, fill_height=fill,
        plate_radius=p["plate_radius"] or 2 * R,
        # heights are measured from the top of the base (the rough layer's particles' tops)
        base_top=d if p["base"] != "smooth" else 0.0,
        lift_clearance=p["lift_clearance"] or d,
        surface_bin_width=p["surface_bin_width"] or d,
        particle_mass=p["density"] * math.pi * d ** 3 / 6,
        wall_young_modulus=p["wall_young_modulus"] or p["young_modulus"],
    )


def run_hash(p: Dict[str, Any]) -> str:
    """Digest of every heap parameter (reuse check of a finished run): :func:`tubeflow.core.params.digest`."""
    return P.digest({k: p[k] for k in sorted(p)})


def describe_markdown() -> str:
    rows = ["| name | default (`quick`) | unit | allowed | meaning |", "|---|---|---|---|---|"]
    base = resolve_heap("quick")
    for s in HEAP_SPECS:
        rows.append(f"| `{s.name}` | `{base[s.name]!r}` | {s.unit} | {s.range_text()} | {s.doc} |")
    return "\n".join(rows)

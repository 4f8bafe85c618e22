"""Materials and the contact model (runs inside YADE).

Hertz-Mindlin no-slip contacts (thesis eq. 2-13) via ``Ip2_FrictMat_FrictMat_MindlinPhys`` +
``Law2_ScGeom_MindlinPhys_Mindlin``, with particle-particle and particle-wall friction,
normal restitution and tangential restitution set separately through ``MatchMaker`` (keyed
by material id). Walls are ``hertzian=True`` facets: the facet acts as an infinite-radius
body, so R_eq = R_particle as in the thesis (section 4.1.1).

Rolling friction (eq. 17): YADE's Mindlin law has an elastic-plastic rolling spring, moment
increment = k_r * relative rotation, capped at |M| <= eta * R * |F_n|. With eta = mu_r the cap
is the thesis' constant resisting torque mu_r |r_c| |F|; below the cap YADE's moment is
elastic, and there is one (k_r, eta) for all pairs. On hertzian facets the reference radius
is huge, so the cap does not bind on walls (particle-wall rolling friction is effectively
elastic only). See the README's "Where YADE differs from the thesis".

"""
from __future__ import annotations

import math
from typing import Dict

from yade import O, utils  # noqa: F401  (inside YADE)
from yade.wrapper import (FrictMat, Ig2_Facet_Sphere_ScGeom, Ig2_Sphere_Sphere_ScGeom,
                          Ip2_FrictMat_FrictMat_MindlinPhys, InteractionLoop,
                          Law2_ScGeom_MindlinPhys_Mindlin, MatchMaker)

REFERENCE_OVERLAP = 1e-3  # fraction of d used to define "the" Hertz stiffness for k_r and linear k_n


def effective_modulus(p: Dict) -> float:
    """Eq. 5: E_eq for two identical particles, E / (2 (1 - nu^2))."""
    return p["young_modulus"] / (2.0 * (1.0 - p["poisson_ratio"] ** 2))


def hertz_normal_stiffness(p: Dict, overlap: float) -> float:
    """Eq. 4: K_N = 4/3 E_eq sqrt(O_N R_eq), particle-particle pair (R_eq = R/2)."""
    r_eq = p["particle_diameter"] / 4.0
    return 4.0 / 3.0 * effective_modulus(p) * math.sqrt(overlap * r_eq)


def add_materials(p: Dict, wall_young_modulus: float):
    """Create the particle and wall materials; return (particle_material_id, wall_material_id)."""
    mat_p = O.materials.append(FrictMat(young=p["young_modulus"], poisson=p["poisson_ratio"],
                                        density=p["density"], frictionAngle=math.atan(p["friction_pp"]),
                                        label="particles"))
    mat_w = O.materials.append(FrictMat(young=wall_young_modulus, poisson=p["poisson_ratio"],
                                        density=p["density"], frictionAngle=math.atan(p["friction_pw"]),
                                        label="walls"))
    return mat_p, mat_w


def _pairs(mat_p: int, mat_w: int, pp: float, pw: float) -> MatchMaker:
    return MatchMaker(matches=((mat_p, mat_p, pp), (mat_p, mat_w, pw), (mat_w, mat_p, pw)))


def interaction_loop(p: Dict, mat_p: int, mat_w: int) -> InteractionLoop:
    """The labelled ``InteractionLoop`` for the chosen contact law."""
    fric = _pairs(mat_p, mat_w, math.atan(p["friction_pp"]), math.atan(p["friction_pw"]))
    rolling = p["rolling_friction_pp"] > 0
    ip2 = Ip2_FrictMat_FrictMat_MindlinPhys(
        en=_pairs(mat_p, mat_w, p["restitution_pp"], p["restitution_pw"]),
        es=_pairs(mat_p, mat_w, p["tangential_restitution_pp"], p["tangential_restitution_pw"]),
        frictAngle=fric)
    if rolling:
        r = p["particle_diameter"] / 2
        kn_ref = hertz_normal_stiffness(p, REFERENCE_OVERLAP * p["particle_diameter"])
        ip2.krot = p["rolling_stiffness_factor"] * p["rolling_friction_pp"] ** 2 * r ** 2 * kn_ref
        ip2.eta = p["rolling_friction_pp"]
    return InteractionLoop(
        [Ig2_Sphere_Sphere_ScGeom(), Ig2_Facet_Sphere_ScGeom(hertzian=True)],
        [ip2],
        [Law2_ScGeom_MindlinPhys_Mindlin(includeMoment=rolling)], label="interactions")


"""Materials and the contact model (runs inside YADE).

Hertz-Mindlin no-slip contacts (thesis eq. 2-13) via ``Ip2_FrictMat_FrictMat_MindlinPhys`` +
``Law2_ScGeom_MindlinPhys_Mindlin``, with particle-particle and particle-wall friction,
normal restitution and tangential restitution set separately through ``MatchMaker`` (keyed
by material id). Walls are ``hertzian=True`` facets: the facet acts as an infinite-radius
body, so R_eq = R_particle as in the thesis (section 4.1.1).

Alternative for the cost study (``contact_law="linear"``): YADE's linear visco-elastic law
(``ViscElMat`` + ``Ip2_ViscElMat_ViscElMat_ViscElPhys`` + ``Law2_ScGeom_ViscElPhys_Basic``) with
the same friction and restitution per pair and a constant contact duration t_c chosen equal to
the Hertz impact duration (eq. 19 without its safety meaning) at the reference velocity
``LINEAR_REFERENCE_VELOCITY``: the linear spring then has the Hertz stiffness of a typical
dense-flow collision ("matched stiffness"). No rolling resistance in that law.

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
                          Ip2_FrictMat_FrictMat_MindlinPhys, Ip2_ViscElMat_ViscElMat_ViscElPhys,
                          InteractionLoop, Law2_ScGeom_MindlinPhys_Mindlin, Law2_ScGeom_ViscElPhys_Basic,
                          MatchMaker, ViscElMat)

from tubeflow.core.timestep import hertz_impact_time

REFERENCE_OVERLAP = 1e-3  # fraction of d used to define "the" Hertz stiffness for k_r
LINEAR_REFERENCE_VELOCITY = 0.1  # m/s: typical collision speed in the dense flow (linear law's t_c)


def effective_modulus(p: Dict) -> float:
    """Eq. 5: E_eq for two identical particles, E / (2 (1 - nu^2))."""
    return p["young_modulus"] / (2.0 * (1.0 - p["poisson_ratio"] ** 2))


def hertz_normal_stiffness(p: Dict, overlap: float) -> float:
    """Eq. 4: K_N = 4/3 E_eq sqrt(O_N R_eq), particle-particle pair (R_eq = R/2)."""
    r_eq = p["particle_diameter"] / 4.0
    return 4.0 / 3.0 * effective_modulus(p) * math.sqrt(overlap * r_eq)


def add_materials(p: Dict, wall_young_modulus: float):
    """Create the particle and wall materials; return (particle_material_id, wall_material_id)."""
    if p["contact_law"] == "linear":
        mats = []
        for label, mu in (("particles", p["friction_pp"]), ("walls", p["friction_pw"])):
            mats.append(O.materials.append(ViscElMat(density=p["density"], frictionAngle=math.atan(mu),
                                                     young=p["young_modulus"], poisson=p["poisson_ratio"],
                                                     label=label)))
        return mats[0], mats[1]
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
    if p["contact_law"] == "linear":
        tc = linear_contact_time(p)
        ip2 = Ip2_ViscElMat_ViscElMat_ViscElPhys(
            en=_pairs(mat_p, mat_w, p["restitution_pp"], p["restitution_pw"]),
            et=_pairs(mat_p, mat_w, p["tangential_restitution_pp"], p["tangential_restitution_pw"]),
            tc=_pairs(mat_p, mat_w, tc, tc), frictAngle=fric)
        return InteractionLoop([Ig2_Sphere_Sphere_ScGeom(), Ig2_Facet_Sphere_ScGeom()], [ip2],
                               [Law2_ScGeom_ViscElPhys_Basic()], label="interactions")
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



def linear_contact_time(p: Dict) -> float:
    """Contact duration of the linear law: the Hertz impact time (eq. 19, coefficient 2.94) of
    two particles at LINEAR_REFERENCE_VELOCITY."""
    return hertz_impact_time(0.5 * p["particle_diameter"], p["young_modulus"], p["poisson_ratio"],
                             p["density"], LINEAR_REFERENCE_VELOCITY)

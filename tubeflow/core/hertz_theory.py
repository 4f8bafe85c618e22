"""Analytic answers for single-contact tests of the Hertz-Mindlin law (pure Python, no YADE).

The verification scene (``yade_scripts/verify_contacts.py``) compares YADE's contact law, set up
by :mod:`tubeflow.scenes.materials`, with the formulas here; nothing here re-implements YADE's law.

Notation: effective radius R* (eq. 6; R* = R for a sphere on a flat wall, R_wall = inf),
effective modulus E* (eq. 5), effective mass m* (eq. 8; m* = m on a fixed wall), impact (relative
normal approach) velocity v, normal restitution e, friction coefficient mu, rolling friction
coefficient mu_r.

* Elastic Hertz impact: maximum overlap delta_max = (15 m* v^2 / (16 E* sqrt(R*)))^(2/5) and
  duration t_c = C delta_max / v with C = 2 sqrt(pi) Gamma(7/5) / Gamma(9/10) = 2.9432; for two
  identical spheres this is the thesis' eq. 19 (which rounds C to 2.94), and it equals the
  classical t_c = 2.868 (m*^2 / (R* E*^2 v))^(1/5).
* Damped Hertz impact, YADE's Mindlin damping: viscous normal force c_n v_n with
  c_n = 2 beta sqrt(m* k_n), k_n = (3/2) k_no sqrt(delta) the tangent stiffness, k_no = (4/3) E* sqrt(R*)
  (eq. 4, 7 up to the constant). In the scaled variables X = delta / delta_0, tau = t v / delta_0,
  delta_0 = (m* v^2 / k_no)^(2/5), the motion is X'' = -max(0, X^(3/2) + 2 beta sqrt(3/2) X^(1/4) X')
  with X(0) = 0, X'(0) = 1, independent of v: e and t_c v^(1/5) do not depend on the speed.
  The contact force vanishes before the overlap does (the total force is never attractive); the
  contact (overlap > 0) lasts until X returns to 0. :func:`damped_impact` integrates it (RK4);
  :func:`damping_ratio` inverts e(beta).
* Static Hertz overlap under a load F: delta = (9 F^2 / (16 R* E*^2))^(1/3).
* Oblique impact in gross sliding (Coulomb force mu F_n during the whole contact): the centre's
  tangential velocity changes by mu (1 + e) v_n, the spin by (5/2) mu (1 + e) v_n / R, so the
  contact point's tangential velocity changes by (7/2) mu (1 + e) v_n (solid sphere,
  I = 2/5 m R^2; the same for two identical spheres with the relative velocities). Gross sliding
  holds while the contact point does not stop: tan(theta) >= (7/2) mu (1 + e), theta the impact
  angle from the normal.
* Coulomb friction with blocked rotation: a block on a plane tilted by alpha sticks if
  tan(alpha) <= mu, else accelerates at g (sin alpha - mu cos alpha); on a flat plane a sliding
  block decelerates at mu g.
* Rolling resistance (thesis eq. 17: torque mu_r |r_c| |F|): YADE's Mindlin moment law is an
  elastic spring k_r times the relative rotation, capped at |M| <= eta R_mean |F_n| with
  R_mean = (R_1 + R_2) / 2 of the two reference radii (a hertzian facet's reference radius is
  1e8 times the sphere's, so on walls the cap does not bind).
"""
from __future__ import annotations

import math
from typing import Dict, Optional

from tubeflow.core.params import GRAVITY

#: t_c = C delta_max / v for an elastic Hertz impact: C = 2 int_0^1 (1 - x^(5/2))^(-1/2) dx
HERTZ_TIME_COEFFICIENT = 2.0 * math.sqrt(math.pi) * math.gamma(1.4) / math.gamma(0.9)
#: the thesis' rounded value of that coefficient (eq. 19)
EQ19_COEFFICIENT = 2.94


# ----------------------------------------------------------------------------- effective values
def effective_radius(r1: float, r2: Optional[float] = None) -> float:
    """Eq. 6: R* = R1 R2 / (R1 + R2); ``r2=None`` is a flat wall (R_wall = inf, R* = R1)."""
    return r1 if r2 is None else r1 * r2 / (r1 + r2)


def effective_modulus(e1: float, nu1: float, e2: Optional[float] = None, nu2: Optional[float] = None) -> float:
    """Eq. 5: 1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2 (second body = first if not given)."""
    e2 = e1 if e2 is None else e2
    nu2 = nu1 if nu2 is None else nu2
    return 1.0 / ((1.0 - nu1 ** 2) / e1 + (1.0 - nu2 ** 2) / e2)


def effective_shear_modulus(e1: float, nu1: float, e2: Optional[float] = None, nu2: Optional[float] = None) -> float:
    """Eq. 13: 1/G* = 2 (2 - nu1)(1 + nu1)/E1 + 2 (2 - nu2)(1 + nu2)/E2."""
    e2 = e1 if e2 is None else e2
    nu2 = nu1 if nu2 is None else nu2
    return 1.0 / (2.0 * (2.0 - nu1) * (1.0 + nu1) / e1 + 2.0 * (2.0 - nu2) * (1.0 + nu2) / e2)


def effective_mass(m1: float, m2: Optional[float] = None) -> float:
    """Eq. 8: m* = m1 m2 / (m1 + m2); ``m2=None`` is a fixed wall (m* = m1)."""
    return m1 if m2 is None else m1 * m2 / (m1 + m2)


def sphere_mass(radius: float, density: float) -> float:
    return 4.0 / 3.0 * math.pi * radius ** 3 * density


def hertz_coefficient(e_star: float, r_star: float) -> float:
    """k_no of F_n = k_no delta^(3/2): (4/3) E* sqrt(R*) (eq. 4 times delta)."""
    return 4.0 / 3.0 * e_star * math.sqrt(r_star)


def hertz_force(delta: float, e_star: float, r_star: float) -> float:
    """Elastic Hertz normal force (4/3) E* sqrt(R*) delta^(3/2) (eq. 3-4 without damping)."""
    return hertz_coefficient(e_star, r_star) * max(delta, 0.0) ** 1.5


# ----------------------------------------------------------------------------- elastic impact
def hertz_max_overlap(m_star: float, r_star: float, e_star: float, v: float) -> float:
    """Largest overlap of an elastic Hertz impact: (15 m* v^2 / (16 E* sqrt(R*)))^(2/5)."""
    return (15.0 * m_star * v ** 2 / (16.0 * e_star * math.sqrt(r_star))) ** 0.4


def hertz_contact_time(m_star: float, r_star: float, e_star: float, v: float,
                       coefficient: float = HERTZ_TIME_COEFFICIENT) -> float:
    """Duration of an elastic Hertz impact, C delta_max / v (eq. 19 for two identical spheres
    with C = 2.94; C = 2.9432 exactly)."""
    return coefficient * hertz_max_overlap(m_star, r_star, e_star, v) / v


def hertz_contact_time_classical(m_star: float, r_star: float, e_star: float, v: float) -> float:
    """The textbook form 2.868 (m*^2 / (R* E*^2 v))^(1/5) (same law, C (15/16)^(2/5) = 2.868)."""
    return HERTZ_TIME_COEFFICIENT * (15.0 / 16.0) ** 0.4 * (m_star ** 2 / (r_star * e_star ** 2 * v)) ** 0.2


def eq19_impact_time(radius: float, young_modulus: float, poisson_ratio: float, density: float, v: float) -> float:
    """Thesis eq. 19 as written (two identical spheres of radius R, relative velocity v):
    2.94 (5 sqrt(2) pi rho (1 - nu^2) / (4 E))^(2/5) R / v^(1/5)."""
    base = 5.0 * math.sqrt(2.0) * math.pi * density * (1.0 - poisson_ratio ** 2) / (4.0 * young_modulus)
    return EQ19_COEFFICIENT * base ** 0.4 * radius / v ** 0.2


# ----------------------------------------------------------------------------- damped impact
_IMPACT_CACHE: Dict[tuple, Dict[str, float]] = {}


def damped_impact(beta: float, step: float = 2.5e-4) -> Dict[str, float]:
    """The scaled damped Hertz impact X'' = -max(0, X^1.5 + 2 beta sqrt(1.5) X^0.25 X'),
    X(0) = 0, X'(0) = 1 (see the module docstring), integrated with RK4 (``step`` in scaled
    time). Returns ``e`` (rebound speed / impact speed), ``tau_overlap`` (scaled time until the
    overlap is 0 again: the contact's life), ``tau_force`` (until the force first vanishes) and
    ``x_max`` (scaled largest overlap). Elastic (beta = 0): e = 1, tau = 2.9432 (5/4)^(2/5)."""
    key = (round(beta, 12), step)
    if key in _IMPACT_CACHE:
        return dict(_IMPACT_CACHE[key])
    c = 2.0 * beta * math.sqrt(1.5)

    def acc(x: float, v: float) -> float:
        if x <= 0.0:
            return 0.0
        return -max(0.0, x ** 1.5 + c * x ** 0.25 * v)

    x, v, t = 0.0, 1.0, 0.0
    h = step
    tau_force, x_max = None, 0.0
    while True:
        k1x, k1v = v, acc(x, v)
        k2x, k2v = v + 0.5 * h * k1v, acc(x + 0.5 * h * k1x, v + 0.5 * h * k1v)
        k3x, k3v = v + 0.5 * h * k2v, acc(x + 0.5 * h * k2x, v + 0.5 * h * k2v)
        k4x, k4v = v + h * k3v, acc(x + h * k3x, v + h * k3v)
        xn = x + h / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        vn = v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if tau_force is None and t > h and acc(xn, vn) == 0.0 and vn < 0.0:
            tau_force = t + h
        x_max = max(x_max, xn)
        if xn <= 0.0:
            # crossing inside this step: linear interpolation (the motion is force-free there)
            frac = x / (x - xn) if x > xn else 1.0
            t += frac * h
            v = vn
            break
        x, v, t = xn, vn, t + h
        if t > 100.0:  # pragma: no cover - cannot happen for beta >= 0
            raise RuntimeError("damped_impact did not end")
    out = dict(e=-v, tau_overlap=t, tau_force=tau_force if tau_force is not None else t, x_max=x_max)
    _IMPACT_CACHE[key] = dict(out)
    return out


def damping_ratio(restitution: float, tol: float = 1e-7) -> float:
    """The damping ratio beta of YADE's Mindlin damping that gives the normal restitution ``e``
    in the scaled impact :func:`damped_impact` (bisection; e decreases with beta)."""
    if not 0.0 < restitution <= 1.0:
        raise ValueError(f"restitution must be in (0, 1], got {restitution!r}")
    if restitution == 1.0:
        return 0.0
    lo, hi = 0.0, 0.1
    while damped_impact(hi)["e"] > restitution:
        lo, hi = hi, 2.0 * hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if damped_impact(mid)["e"] > restitution:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def damped_contact_time(m_star: float, r_star: float, e_star: float, v: float, restitution: float) -> float:
    """Duration (overlap > 0) of a damped Hertz impact with restitution ``e``:
    tau_overlap(beta(e)) delta_0 / v, delta_0 = (m* v^2 / k_no)^(2/5)."""
    delta0 = (m_star * v ** 2 / hertz_coefficient(e_star, r_star)) ** 0.4
    return damped_impact(damping_ratio(restitution))["tau_overlap"] * delta0 / v


def damped_to_elastic_time_ratio(restitution: float) -> float:
    """t_c(damped, restitution e) / t_c(elastic) (independent of the speed and the material)."""
    return damped_impact(damping_ratio(restitution))["tau_overlap"] / damped_impact(0.0)["tau_overlap"]


# ----------------------------------------------------------------------------- static load
def static_overlap(force: float, r_star: float, e_star: float) -> float:
    """Hertz overlap under a static load F: (9 F^2 / (16 R* E*^2))^(1/3)."""
    return (9.0 * force ** 2 / (16.0 * r_star * e_star ** 2)) ** (1.0 / 3.0)


# ----------------------------------------------------------------------------- oblique impact
def gross_sliding_min_tan(mu: float, restitution: float) -> float:
    """Smallest tan(impact angle from the normal) for sliding during the whole impact of a solid
    sphere: (7/2) mu (1 + e)."""
    return 3.5 * mu * (1.0 + restitution)


def sliding_impact(v_normal: float, v_tangential: float, mu: float, restitution: float, radius: float) -> Dict[str, float]:
    """Rebound of a solid sphere (no initial spin) hitting a wall in gross sliding.
    Returns the centre's tangential velocity change ``dvt`` = mu (1 + e) v_n, the spin after
    ``omega`` = (5/2) mu (1 + e) v_n / R, the contact point's tangential velocity after
    ``vt_contact``, the rebound velocities and angle from the normal (degrees)."""
    if v_tangential / v_normal < gross_sliding_min_tan(mu, restitution):
        raise ValueError("not in the gross-sliding regime: tan(theta) < (7/2) mu (1 + e)")
    dvt = mu * (1.0 + restitution) * v_normal
    vt_after = v_tangential - dvt
    vn_after = restitution * v_normal
    omega = 2.5 * dvt / radius
    return dict(dvt=dvt, vt_after=vt_after, vn_after=vn_after, omega=omega,
                vt_contact=vt_after - omega * radius,
                rebound_angle_deg=math.degrees(math.atan2(vt_after, vn_after)),
                tangential_restitution=(vt_after - omega * radius) / v_tangential)


# ----------------------------------------------------------------------------- friction
def incline_sticks(tilt_deg: float, mu: float) -> bool:
    """A block (no rolling) stays on a plane tilted by ``tilt_deg`` iff tan(tilt) <= mu."""
    return math.tan(math.radians(tilt_deg)) <= mu


def incline_acceleration(tilt_deg: float, mu: float, g: float = GRAVITY) -> float:
    """Down-slope acceleration of a sliding block: g (sin a - mu cos a), 0 when it sticks."""
    a = math.radians(tilt_deg)
    return max(0.0, g * (math.sin(a) - mu * math.cos(a)))


def sliding_deceleration(mu: float, g: float = GRAVITY) -> float:
    """Deceleration of a block sliding on a flat plane: mu g."""
    return mu * g


# ----------------------------------------------------------------------------- rolling
def rolling_moment_limit(eta: float, r1: float, r2: float, normal_force: float) -> float:
    """YADE's plastic rolling moment, eta R_mean |F_n| with R_mean = (R1 + R2)/2 of the reference
    radii (Ip2_FrictMat_FrictMat_MindlinPhys: maxBendPl = eta R_mean). For two equal spheres with
    eta = mu_r it is the thesis' eq. 17 torque mu_r |r_c| |F| (|r_c| = R, F the normal force)."""
    return eta * 0.5 * (r1 + r2) * abs(normal_force)

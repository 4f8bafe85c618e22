"""Contact-law verification: tiny YADE scenes of one or two bodies with an analytic answer each.

    yade -n -j1 -x yade_scripts/verify_contacts.py [--preset quick] [--case NAME ...] --json OUT.json

Every scene uses the package's own contact setup and engine list (``tubeflow.scenes.materials`` through
``tubeflow.scenes.scenecore.SceneCore``: materials, Hertz-Mindlin ``InteractionLoop``, hertzian facets,
``NewtonIntegrator(damping=0)``) and the package's time step (``tubeflow.core.timestep``, eq. 18-20)
for the chosen preset's materials; the answers come from ``tubeflow.core.hertz_theory``.

Cases (``--case``, repeatable; default all):
  normal_pp, normal_pw   head-on impacts at 3 speeds (no gravity): restitution and contact time at a
                         converged time step (dt_safety / 10) and at the package's own; YADE's beta_n;
                         one undamped impact against the elastic duration (eq. 19)
  oblique                impacts in gross sliding (p-w, p-p): the analytic answers, the Coulomb bound
                         on the impulse, the answers without shear damping; one in the sticking regime
  friction               blocked-rotation sphere: tilted plane just below / above atan(mu), sliding
                         deceleration on a flat facet (mu_pw) and on a huge fixed sphere (mu_pp)
  rolling                rolling moment: elastic slope and plastic cap (p-p), no cap on facets (p-w)
  static                 Hertz overlap under the particle's weight (p-w, p-p)

Writes a JSON with one row per compared quantity: case, quantity, formula, theory, measured,
tolerance (relative unless stated in ``tolerance_kind``), pass, note. Exit status: 0 every
comparison passed, 4 some failed (the JSON is written), 2 bad input, 1 any other error.
"""
import argparse
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(sys.argv[0]))))

from yade import O, utils  # noqa: E402
from yade.minieigenHP import Vector3  # noqa: E402

from tubeflow.core import hertz_theory as H, params as P  # noqa: E402
from tubeflow.scenes.scenecore import GRAVITY, SceneCore  # noqa: E402

EXIT_FAILED = 4
IMPACT_SPEEDS = (0.05, 0.2, 0.5)       # m/s: dense-flow collisions .. free fall of a few cm
CONVERGED_DT_FACTOR = 0.1             # impacts: dt_safety / 10 (> 130 steps per contact)
PRODUCTION_TOL = 0.05                  # impacts at the package's own dt: discretisation-error bound
BIG_RADIUS = 10.0                      # m: the "flat" fixed sphere of the p-p friction/oblique cases
CASES = ("normal_pp", "normal_pw", "oblique", "friction", "rolling", "static")
#: thesis Table 4.1 rolling friction, used when the preset has none (the quick preset)
TABLE41_ROLLING_FRICTION = 0.001
FACET_HALF_SIZE = 0.05                 # m: one big triangle; every contact stays far from its edges


class Rows:
    """The result table."""

    def __init__(self):
        self.rows = []

    def add(self, case, quantity, formula, theory, measured, tolerance, kind="relative", note=""):
        if kind == "relative":
            ok = abs(measured - theory) <= tolerance * abs(theory)
        elif kind == "absolute":
            ok = abs(measured - theory) <= tolerance
        elif kind == "upper_bound":          # measured <= theory * (1 + tolerance)
            ok = measured <= theory * (1.0 + tolerance)
        elif kind == "lower_bound":          # measured >= theory
            ok = measured >= theory
        else:
            raise ValueError(kind)
        row = dict(case=case, quantity=quantity, formula=formula, theory=float(theory), measured=float(measured),
                   tolerance=float(tolerance), tolerance_kind=kind, error=_rel(measured, theory),
                   **{"pass": bool(ok)}, note=note)
        self.rows.append(row)
        flag = "ok  " if ok else "FAIL"
        print(f"[verify] {flag} {case:24s} {quantity:42s} theory {theory:.6g} measured {measured:.6g} "
              f"({kind} tol {tolerance:g})", flush=True)


def _rel(measured, theory):
    return float((measured - theory) / theory) if theory else float("nan")


# ------------------------------------------------------------------------------- set-up
class Setup:
    """One parameter set: the package's materials, engines and time step; effective values."""

    def __init__(self, p):
        self.p = p
        self.d = P.derived(p)
        self.R = 0.5 * p["particle_diameter"]
        self.m = H.sphere_mass(self.R, p["density"])
        self.E_pp = H.effective_modulus(p["young_modulus"], p["poisson_ratio"])
        self.E_pw = H.effective_modulus(p["young_modulus"], p["poisson_ratio"], self.d["wall_young_modulus"],
                                        p["poisson_ratio"])
        # a hertzian facet is a sphere of 1e8 R (Ig2_Facet_Sphere_ScGeom.hertzian docs); R* = R(1 - 1e-8)
        self.Rs_pp = H.effective_radius(self.R, self.R)
        self.Rs_pw = H.effective_radius(self.R, None)
        self.core = None

    def world(self, gravity=(0.0, 0.0, 0.0), impact_velocity=0.0, dt_factor=1.0):
        """A fresh scene with the package's materials, engine list (Newton damping 0) and time step
        (tubeflow.core.timestep via SceneCore, for the preset's characteristic velocity or
        ``impact_velocity`` if larger; ``dt_factor`` scales dt_safety)."""
        p = dict(self.p)
        v_char = p["impact_velocity"] or math.sqrt(2.0 * GRAVITY * self.d["characteristic_fall_height"])
        p["impact_velocity"] = max(v_char, impact_velocity)
        p["dt_safety"] = p["dt_safety"] * dt_factor
        self.core = SceneCore(p, ".", self.d["characteristic_fall_height"], gravity=gravity, log=lambda m: None)
        self.core.new_world(self.d["wall_young_modulus"])
        self.core.set_engines(damping=0.0)
        return self.core

    def sphere(self, pos, radius=None, fixed=False, vel=(0, 0, 0), blocked=""):
        b = utils.sphere(tuple(pos), radius or self.R, material=self.core.mat_p, fixed=fixed)
        i = O.bodies.append(b)
        b.state.vel = tuple(vel)
        if blocked:
            b.state.blockedDOFs = blocked
        return i

    def facet(self):
        """One big horizontal triangle at z = 0 (hertzian wall, wall material), centred on the origin."""
        L = FACET_HALF_SIZE
        f = utils.facet([(-L, -L, 0.0), (2 * L, -L, 0.0), (-L, 2 * L, 0.0)], material=self.core.mat_w, fixed=True)
        return O.bodies.append(f)

    def time_step_info(self):
        return {k: v for k, v in self.core.dtinfo.items()}


def _contact(i, j):
    I = O.interactions[i, j] if O.interactions.has(i, j) else None
    return I if (I is not None and I.isReal) else None


def _track_impact(gap_fn, max_steps=200000, probe=None):
    """Step until the bodies have touched and separated; the contact's start and end times from
    the gap's zero crossings (linear interpolation between steps, the motion is force-free
    outside the contact)."""
    t_prev, g_prev = O.time, gap_fn()
    t_start = t_end = None
    for _ in range(max_steps):
        O.step()
        if probe is not None:
            probe()
        t, g = O.time, gap_fn()
        if t_start is None and g < 0.0 <= g_prev:
            t_start = t_prev + (t - t_prev) * g_prev / (g_prev - g)
        elif t_start is not None and g >= 0.0 > g_prev:
            t_end = t_prev + (t - t_prev) * (-g_prev) / (g - g_prev)
            for _ in range(3):
                O.step()
            return t_start, t_end
        t_prev, g_prev = t, g
    raise RuntimeError("the impact did not end")


# ------------------------------------------------------------------------------- cases
def _impact_pair(s, pair, v, dt_factor):
    """Build a head-on impact at relative speed v (no gravity); return the gap function and ids."""
    s.world(impact_velocity=v, dt_factor=dt_factor)
    gap0 = 0.01 * s.R
    if pair == "pp":
        a = s.sphere((0, 0, 0), vel=(0, 0, 0.5 * v))
        b = s.sphere((0, 0, 2 * s.R + gap0), vel=(0, 0, -0.5 * v))
        return a, b, lambda: (O.bodies[b].state.pos - O.bodies[a].state.pos).norm() - 2 * s.R
    a = s.facet()
    b = s.sphere((0, 0, s.R + gap0), vel=(0, 0, -v))
    return a, b, lambda: O.bodies[b].state.pos[2] - s.R


def case_normal(s, rows, pair, s_el):
    """Head-on impacts at IMPACT_SPEEDS (relative speed v), no gravity: at a converged time step
    (dt_safety / 10: > 130 steps per contact), and at the package's own time step (dt_safety)."""
    p = s.p
    e_in = p["restitution_pp"] if pair == "pp" else p["restitution_pw"]
    m_star = s.m / 2 if pair == "pp" else s.m
    r_star, e_star = (s.Rs_pp, s.E_pp) if pair == "pp" else (s.Rs_pw, s.E_pw)
    beta = H.damping_ratio(e_in)
    ratio = H.damped_to_elastic_time_ratio(e_in)
    for v in IMPACT_SPEEDS:
        for dt_factor, tag, tol_e, tol_t in ((CONVERGED_DT_FACTOR, "", 0.01, 0.03),
                                             (1.0, "_production_dt", PRODUCTION_TOL, PRODUCTION_TOL)):
            a, b, gap = _impact_pair(s, pair, v, dt_factor)
            seen = {}

            def probe():
                I = _contact(a, b)
                if I is not None:
                    seen["betan"] = I.phys.betan
            t0, t1 = _track_impact(gap, probe=probe)
            if pair == "pp":
                v_after = (O.bodies[b].state.vel - O.bodies[a].state.vel)[2]
            else:
                v_after = O.bodies[b].state.vel[2]
            e_meas = v_after / v
            tc_el = H.hertz_contact_time(m_star, r_star, e_star, v)
            tc_damped = H.damped_contact_time(m_star, r_star, e_star, v, e_in)
            case = f"normal_{pair}_v{v:g}{tag}"
            steps = (t1 - t0) / O.dt
            dt_note = (f"dt = {O.dt:.3g} s (dt_safety {s.p['dt_safety'] * dt_factor:g}), {steps:.0f} steps per contact"
                       + ("; tolerance: the package's time step, a discretisation-error bound" if tag else ""))
            rows.add(case, "restitution e", f"restitution_{pair} (input)", e_in, e_meas, tol_e,
                     note=f"v = {v:g} m/s relative; {dt_note}")
            rows.add(case, "contact duration t_c [s]", "damped Hertz, beta(e) (hertz_theory.damped_contact_time)",
                     tc_damped, t1 - t0, tol_t,
                     note=f"elastic Hertz (eq. 19 form, C = 2.9432): {tc_el:.4g} s; damped/elastic = {ratio:.4f} "
                          f"for e = {e_in:g} (beta = {beta:.4f}); measured/elastic = {(t1 - t0) / tc_el:.4f}")
            if v == IMPACT_SPEEDS[0] and not tag:
                _elastic_impact(s_el, rows, pair, m_star, r_star, e_star)
                rows.add(f"damping_ratio_{pair}", "YADE's beta_n for restitution_" + pair,
                         "beta(e) of the scaled damped Hertz impact (hertz_theory.damping_ratio)", beta,
                         seen["betan"], 0.01,
                         note="YADE maps e -> beta_n with Thornton et al. (2013) eq. B6-B7 (a fit); theory: "
                              "bisection on the RK4 solution of the scaled impact")


def _elastic_impact(s, rows, pair, m_star, r_star, e_star):
    """An undamped impact (restitution 1: YADE's beta_n = 0) against the elastic Hertz duration."""
    v = 0.2
    a, b, gap = _impact_pair(s, pair, v, CONVERGED_DT_FACTOR)
    t0, t1 = _track_impact(gap)
    if pair == "pp":
        theory = H.eq19_impact_time(s.R, s.p["young_modulus"], s.p["poisson_ratio"], s.p["density"], v)
        formula = "eq. 19: 2.94 (5 sqrt(2) pi rho (1-nu^2) / (4 E))^(2/5) R v^(-1/5)"
    else:
        theory = H.hertz_contact_time(m_star, r_star, e_star, v)
        formula = "2.9432 (15 m* / (16 E* sqrt(R*)))^(2/5) v^(-1/5), m* = m, R* = R"
    v_after = ((O.bodies[b].state.vel - O.bodies[a].state.vel)[2] if pair == "pp" else O.bodies[b].state.vel[2])
    rows.add(f"elastic_{pair}_v{v:g}", "contact duration t_c [s] (no damping)", formula, theory, t1 - t0, 0.03,
             note=f"restitution set to 1 (beta_n = 0); measured e = {v_after / v:.5f}; "
                  f"2.94 vs 2.9432: eq. 19 is 0.11 % short of the exact elastic duration")


def _oblique_on(s, rows, label, pair, theta, v, check, dt_factor, why=""):
    """A sphere (no spin) hits a fixed flat body at ``theta`` from the normal: a facet (p-w) or a
    fixed sphere of radius BIG_RADIUS of the particle material (p-p; R* = R (1 - 5e-5), the normal
    stays put). ``check``: 'sliding' (the gross-sliding answers) or 'bound' (Coulomb impulse bound)."""
    p = s.p
    mu = p["friction_" + pair]
    e = p["restitution_" + pair]
    s.world(impact_velocity=v, dt_factor=dt_factor)
    if pair == "pw":
        s.facet()
    else:
        s.sphere((0, 0, -BIG_RADIUS), radius=BIG_RADIUS, fixed=True)
    vn, vt = v * math.cos(theta), v * math.sin(theta)
    b = s.sphere((0, 0, s.R * 1.01), vel=(vt, 0, -vn))
    _track_impact(lambda: O.bodies[b].state.pos[2] - s.R if pair == "pw"
                  else (O.bodies[b].state.pos - Vector3(0, 0, -BIG_RADIUS)).norm() - BIG_RADIUS - s.R)
    st = O.bodies[b].state
    vt_after, vn_after, om = st.vel[0], st.vel[2], st.angVel[1]
    jn = vn_after + vn          # impulses per unit mass
    jt = vt - vt_after
    deg = math.degrees(theta)
    base = "facet" if pair == "pw" else f"fixed sphere R = {BIG_RADIUS:g} m (particle material)"
    setup = (f"on a {base}; {deg:.1f} deg from the normal, |v| = {v} m/s; dt = {O.dt:.3g} s "
             f"(dt_safety {p['dt_safety'] * dt_factor:g}); tangential_restitution_{pair} = "
             f"{p['tangential_restitution_' + pair]:g}; measured e = {vn_after / vn:.4f}, J_t/J_n = {jt / jn:.4f}"
             + (f"; {why}" if why else ""))
    if check == "sliding":
        th = H.sliding_impact(vn, vt, mu, e, s.R)
        rows.add(label, "centre tangential velocity change [m/s]", f"mu_{pair} (1 + e_{pair}) v_n", th["dvt"], jt, 0.02,
                 note=setup + f"; gross sliding needs tan >= 7/2 mu (1+e) = {H.gross_sliding_min_tan(mu, e):.3f} "
                              f"(here 1.5x)")
        rows.add(label, "spin after, omega R [m/s]", f"(5/2) mu_{pair} (1 + e_{pair}) v_n", th["omega"] * s.R, om * s.R,
                 0.03, note="3 %: YADE's lever arm is R - delta/2 (delta_max/R ~ 3 %)")
        rows.add(label, "rebound angle from the normal [deg]", "atan((v_t - mu (1+e) v_n) / (e v_n))",
                 th["rebound_angle_deg"], math.degrees(math.atan2(vt_after, vn_after)), 0.01)
        rows.add(label, "contact-point tangential restitution", "1 - (7/2) mu (1+e) v_n / v_t",
                 th["tangential_restitution"], (vt_after - om * s.R) / vt, 0.05,
                 note="5 %: 1 minus a near-equal term, errors of the two rows above amplified ~2x")
    else:
        rows.add(label, "tangential / normal impulse J_t/J_n", f"<= mu_{pair} (Coulomb: |F_t| <= mu |F_n| at all times)",
                 mu, jt / jn, 0.01, kind="upper_bound", note=setup)


def case_oblique(s, rows, s_nodamp):
    """Gross sliding (1.5x the threshold angle) at |v| = 0.2 m/s, p-w and p-p: the analytic answers
    at the package's time step; at a converged time step the Coulomb bound on the impulse, and the
    analytic answers again without shear damping (tangential_restitution = 1: YADE's beta_s = 0).
    Sticking regime (20 deg, p-w): the Coulomb bound."""
    p = s.p
    for pair in ("pw", "pp"):
        theta = math.atan(1.5 * H.gross_sliding_min_tan(p["friction_" + pair], p["restitution_" + pair]))
        _oblique_on(s, rows, f"oblique_{pair}_sliding", pair, theta, 0.2, "sliding", 1.0)
        _oblique_on(s, rows, f"oblique_{pair}_sliding_converged_dt", pair, theta, 0.2, "bound", CONVERGED_DT_FACTOR,
                    why="YADE's Mindlin law caps only the elastic shear force at mu F_n; the viscous shear force "
                        "(beta_s from tangential_restitution) is added unbounded while the elastic part is below "
                        "the cap, i.e. at the contact onset (thesis eq. 10-11 have the same structure)")
        _oblique_on(s_nodamp, rows, f"oblique_{pair}_sliding_no_shear_damping", pair, theta, 0.2, "sliding",
                    CONVERGED_DT_FACTOR)
        _oblique_on(s, rows, f"oblique_{pair}_sliding_slow", pair, theta, 0.02, "bound", 1.0,
                    why="a slow grazing impact (|v| = 0.02 m/s) at the package's own time step: the first contact "
                        "steps stick elastically, so the unbounded viscous shear force acts there too")
    _oblique_on(s, rows, "oblique_pw_sticking", "pw", math.radians(20.0), 0.2, "bound", CONVERGED_DT_FACTOR,
                why="sticking regime (tan < 7/2 mu (1+e)); no closed form for the damped Mindlin no-slip spring")


def _settle_overlap(s, a, b, seconds):
    O.run(max(1, int(seconds / O.dt)), True)
    I = _contact(a, b)
    return (I.geom.penetrationDepth, I.phys.normalForce.norm()) if I else (0.0, 0.0)


def case_static(s, rows):
    F = s.m * GRAVITY
    # p-w: released touching the facet, settles under its weight
    s.world(gravity=(0, 0, -GRAVITY))
    f = s.facet()
    b = s.sphere((0, 0, s.R))
    delta, fn = _settle_overlap(s, f, b, 0.05)
    rows.add("static_pw", "overlap under the weight [m]", "(9 F^2 / (16 R E*^2))^(1/3), F = m g, R* = R",
             H.static_overlap(F, s.Rs_pw, s.E_pw), delta, 0.02, note=f"normal force {fn:.5g} N (m g = {F:.5g} N)")
    # p-p: on a fixed sphere of the same size (only z free)
    s.world(gravity=(0, 0, -GRAVITY))
    a = s.sphere((0, 0, 0), fixed=True)
    b = s.sphere((0, 0, 2 * s.R), blocked="xyXYZ")
    delta, fn = _settle_overlap(s, a, b, 0.05)
    rows.add("static_pp", "overlap under the weight [m]", "(9 F^2 / (16 R* E*^2))^(1/3), F = m g, R* = R/2",
             H.static_overlap(F, s.Rs_pp, s.E_pp), delta, 0.02, note="upper sphere: x, y and rotations blocked")


def _slide_fit(samples, lo_frac=0.8, hi_frac=0.2):
    """Least-squares slope of v(t) while v0*hi_frac < v < v0*lo_frac."""
    v0 = samples[0][1]
    pts = [(t, v) for t, v in samples if hi_frac * v0 < v < lo_frac * v0]
    n = len(pts)
    if n < 5:
        raise RuntimeError(f"too few sliding samples ({n})")
    mt = sum(t for t, _ in pts) / n
    mv = sum(v for _, v in pts) / n
    return sum((t - mt) * (v - mv) for t, v in pts) / sum((t - mt) ** 2 for t, _ in pts), n


def _slide(b, v0):
    """Step a blocked-rotation sphere sliding along x; return the deceleration."""
    samples = [(O.time, v0)]
    while O.bodies[b].state.vel[0] > 0.1 * v0 and len(samples) < 200000:
        O.step()
        samples.append((O.time, O.bodies[b].state.vel[0]))
    slope, n = _slide_fit(samples)
    return -slope, n


def case_friction(s, rows):
    p = s.p
    g = GRAVITY
    v0 = 0.1
    # ---- sliding deceleration on a flat facet (mu_pw) and on a huge fixed sphere (mu_pp)
    for label, mu, big in (("slide_pw_flat_facet", p["friction_pw"], False), ("slide_pp_big_sphere", p["friction_pp"], True)):
        s.world(gravity=(0, 0, -g), impact_velocity=v0)
        if big:
            Rb = BIG_RADIUS
            s.sphere((0, 0, -Rb), radius=Rb, fixed=True)
            r_star, e_star = H.effective_radius(s.R, Rb), s.E_pp
        else:
            s.facet()
            r_star, e_star = s.Rs_pw, s.E_pw
        delta = H.static_overlap(s.m * g, r_star, e_star)
        b = s.sphere((0, 0, s.R - delta), vel=(v0, 0, 0), blocked="XYZ")
        decel, n = _slide(b, v0)
        rows.add(label, "sliding deceleration [m/s^2]", f"mu_{'pp' if big else 'pw'} g", H.sliding_deceleration(mu, g),
                 decel, 0.02, note=f"rotation blocked (blockedDOFs='XYZ'), v0 = {v0} m/s; slope of v(t) fitted over "
                                   f"{n} steps (0.8 > v/v0 > 0.2)" + (f"; fixed sphere R = {BIG_RADIUS:g} m of the particle "
                                                                      "material (curvature effects < 0.05 %)" if big else ""))
    # ---- tilted plane (gravity tilted by alpha): sticks just below atan(mu), slides just above
    t_run = 0.06
    for pair, mu in (("pw", p["friction_pw"]), ("pp", p["friction_pp"])):
        for factor in (0.98, 1.02):
            alpha = math.atan(factor * mu)
            gv = (g * math.sin(alpha), 0.0, -g * math.cos(alpha))
            s.world(gravity=gv)
            if pair == "pw":
                s.facet()
                r_star, e_star = s.Rs_pw, s.E_pw
            else:
                Rb = BIG_RADIUS
                s.sphere((0, 0, -Rb), radius=Rb, fixed=True)
                r_star, e_star = H.effective_radius(s.R, Rb), s.E_pp
            delta = H.static_overlap(s.m * g * math.cos(alpha), r_star, e_star)
            b = s.sphere((0, 0, s.R - delta), blocked="XYZ")
            n_steps = int(t_run / O.dt)
            O.run(n_steps // 2, True)
            t1, v1, x1 = O.time, O.bodies[b].state.vel[0], O.bodies[b].state.pos[0]
            O.run(n_steps - n_steps // 2, True)
            x2, t2, v2 = O.bodies[b].state.pos[0], O.time, O.bodies[b].state.vel[0]
            sticks = H.incline_sticks(math.degrees(alpha), mu)
            label = f"incline_{pair}_{'below' if factor < 1 else 'above'}"
            deg = math.degrees(alpha)
            if sticks:
                # at rest after the load's first transient; the sliding case moves ~0.2 R in that half
                rows.add(label, f"displacement {t_run / 2:g}-{t_run:g} s / R", "sticks: 0", 0.0,
                         abs(x2 - x1) / s.R, 1e-4, kind="absolute",
                         note=f"tilt {deg:.3f} deg = atan({factor} mu_{pair}); rotation blocked; released at rest with "
                              f"zero shear spring: first slip {abs(x1) / s.R:.2g} R (the suddenly applied load's "
                              f"overshoot), then at rest: speed at {t_run:g} s {abs(v2):.1e} m/s")
            else:
                a_th = H.incline_acceleration(deg, mu, g)
                rows.add(label, "down-slope acceleration [m/s^2]", f"g (sin a - mu_{pair} cos a)", a_th,
                         (v2 - v1) / (t2 - t1), 0.05,
                         note=f"tilt {deg:.3f} deg = atan({factor} mu_{pair}); rotation blocked; slid {x2 / s.R:.3f} R "
                              f"in {t_run} s; a from the speeds at {t_run / 2:g} and {t_run:g} s (tolerance 5 %: "
                              f"a is 1 % of g, the difference of two near-equal forces)")


def case_rolling(s, rows):
    """Kinematic rolling: the upper body turns at constant omega about an axis normal to the
    contact normal, positions fixed (overlap fixed, no normal velocity: no viscous normal force)."""
    p = s.p
    mu_r = p["rolling_friction_pp"]
    for pair in ("pp", "pw"):
        s.world()
        r_star, e_star = (s.Rs_pp, s.E_pp) if pair == "pp" else (s.Rs_pw, s.E_pw)
        delta = H.static_overlap(s.m * GRAVITY, r_star, e_star)      # the weight's overlap
        fn = H.hertz_force(delta, e_star, r_star)
        # k_r as documented in tubeflow.scenes.materials: factor mu_r^2 R^2 K_N(delta_ref = 1e-3 d), eq. 4, p-p pair
        kn_ref = 4.0 / 3.0 * s.E_pp * math.sqrt(1e-3 * p["particle_diameter"] * s.Rs_pp)
        kr = p["rolling_stiffness_factor"] * mu_r ** 2 * s.R ** 2 * kn_ref
        cap = H.rolling_moment_limit(mu_r, s.R, s.R, fn)
        theta_cap = cap / kr
        n_steps = 300
        omega = 3.0 * theta_cap / (n_steps * O.dt)
        if pair == "pp":
            a = s.sphere((0, 0, 0), fixed=True)
        else:
            a = s.facet()
        b = s.sphere((0, 0, (2 * s.R if pair == "pp" else s.R) - delta), blocked="xyzXYZ")
        O.bodies[b].state.angVel = (0, omega, 0)
        series = []
        for _ in range(n_steps):
            O.step()
            I = _contact(a, b)
            series.append((O.time, I.phys.momentBend.norm(), I.phys.normalForce.norm()))
        # elastic slope over the first third of the rotation (below the cap)
        k = n_steps // 4
        (t_a, m_a, _), (t_b, m_b, _) = series[2], series[k]
        slope = (m_b - m_a) / ((t_b - t_a) * omega)
        m_end, fn_end = series[-1][1], series[-1][2]
        note = f"omega = {omega:.3g} rad/s for {n_steps} steps (3x the rotation to reach the cap); F_n = {fn_end:.4g} N"
        rows.add(f"rolling_{pair}", "elastic rolling stiffness dM/dtheta [N m/rad]",
                 "rolling_stiffness_factor mu_r^2 R^2 K_N(1e-3 d) (tubeflow.scenes.materials)", kr, slope, 0.01, note=note)
        if pair == "pp":
            rows.add("rolling_pp", "rolling moment cap [N m]", "mu_r R |F_n| (YADE: eta (R1+R2)/2 |F_n|; thesis eq. 17)",
                     H.rolling_moment_limit(mu_r, s.R, s.R, fn_end), m_end, 0.01,
                     note=f"moment after 3x the cap rotation; F_n Hertz theory {fn:.4g} N")
        else:
            # hertzian facet: R_mean = (1e8 R + R)/2, the cap never binds: the moment keeps growing elastically
            rows.add("rolling_pw", "moment after 3x the p-p cap rotation [N m]",
                     "k_r theta (elastic: no cap on hertzian facets, R_mean = (1e8+1) R/2)",
                     kr * omega * (series[-1][0] - series[0][0] + O.dt), m_end, 0.02,
                     note=f"the thesis cap mu_r R |F_n| = {cap:.4g} N m is exceeded {m_end / cap:.2f}x: "
                          f"particle-wall rolling friction is elastic only (as tubeflow.scenes.materials documents)")


# ------------------------------------------------------------------------------- main
def main(argv):
    ap = argparse.ArgumentParser(prog="verify_contacts.py", description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick", help="parameter preset whose materials are verified (default quick)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--case", action="append", default=[], choices=CASES, help="run only this case group (repeatable)")
    ap.add_argument("--json", required=True, help="output JSON")
    a = ap.parse_args(argv)
    try:
        p = P.resolve(a.preset, P.parse_assignments(a.sets))
        if p["rolling_friction_pp"] > 0:
            p_roll = p
        else:
            p_roll = P.resolve(a.preset, dict(P.parse_assignments(a.sets), rolling_friction_pp=TABLE41_ROLLING_FRICTION,
                                              rolling_friction_pw=TABLE41_ROLLING_FRICTION))
        p_elastic = P.resolve(a.preset, dict(P.parse_assignments(a.sets), restitution_pp=1.0, restitution_pw=1.0,
                                             tangential_restitution_pp=1.0, tangential_restitution_pw=1.0))
        p_nodamp = P.resolve(a.preset, dict(P.parse_assignments(a.sets), tangential_restitution_pp=1.0,
                                            tangential_restitution_pw=1.0))
    except P.ParameterError as exc:
        print(f"verify_contacts: {exc}", file=sys.stderr)
        return 2
    if p["contact_law"] != "hertz_mindlin":
        print("verify_contacts: only contact_law='hertz_mindlin' is verified here", file=sys.stderr)
        return 2
    cases = a.case or list(CASES)
    rows = Rows()
    s = Setup(p)
    for c in cases:
        if c == "normal_pp":
            case_normal(s, rows, "pp", Setup(p_elastic))
        elif c == "normal_pw":
            case_normal(s, rows, "pw", Setup(p_elastic))
        elif c == "oblique":
            case_oblique(s, rows, Setup(p_nodamp))
        elif c == "friction":
            case_friction(s, rows)
        elif c == "rolling":
            case_rolling(Setup(p_roll), rows)
        elif c == "static":
            case_static(s, rows)
    s.world()
    import yade.config
    out = dict(preset=a.preset, overrides=a.sets, cases=cases, yade_version=str(yade.config.version),
               time_step=s.time_step_info(),
               materials={k: p[k] for k in ("particle_diameter", "density", "young_modulus", "wall_young_modulus",
                                            "poisson_ratio", "friction_pp", "friction_pw", "restitution_pp",
                                            "restitution_pw", "tangential_restitution_pp",
                                            "tangential_restitution_pw", "dt_safety")},
               rolling={k: p_roll[k] for k in ("rolling_friction_pp", "rolling_friction_pw", "rolling_stiffness_factor")},
               rows=rows.rows, n_rows=len(rows.rows), n_failed=sum(not r["pass"] for r in rows.rows))
    tmp = a.json + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(out, fh, indent=2)
    os.replace(tmp, a.json)
    print(f"[verify] {out['n_rows'] - out['n_failed']}/{out['n_rows']} comparisons passed -> {a.json}", flush=True)
    return 0 if out["n_failed"] == 0 else EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

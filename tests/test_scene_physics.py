"""The scene's physics read back from the simulation itself, each against an answer worked out
here rather than taken from the package: gravity from the free fall of one particle (sign and
size, vertical and inclined tube), the orifice's hole measured on the plate's facets, the
material of every wall facet of every group (tube, head, funnel, plug, plate), the contact
physics of particle-particle and particle-wall pairs (friction, rolling stiffness and cap), the
re-insertion's gaps measured to every particle and wall facet, and, on a real discharge of the
shared tiny fill with a warm-up, the steady window starting after the warm-up in the scene's
summary and in postproc.

Two small YADE scripts (written to the test's temporary folder) do the measuring: the first
builds empty tubes through :class:`tubeflow.scenes.scene.TubeScene` (a few seconds), the second
discharges the ``tiny_sweep`` fill through ``TubeScene.discharge`` and then probes the world it
leaves (about 20 s). Each writes its measurements as JSON; the tests below judge them.
"""
import json
import math
import os
import sys

import numpy as np
import pytest

from conftest import ROOT, load_json, requires_yade, run_yade

sys.path.insert(0, ROOT)

pytestmark = requires_yade

#: standard gravity as the package states it (tubeflow.core.params.GRAVITY), written out here so that
#: a change of the package's constant is caught too
G = 9.81

# ----------------------------------------------------------------------------- the YADE scripts
_COMMON = r'''
import json, math, os, sys
ROOT = sys.argv[1]
sys.path.insert(0, ROOT)
import numpy as np
from yade import O, utils
from yade.wrapper import PyRunner, Facet, Sphere, NewtonIntegrator, Law2_ScGeom_MindlinPhys_Mindlin
from tubeflow.core import params as P
from tubeflow.scenes.scene import TubeScene

def facet_vertices(b):
    return [list(b.state.pos + b.state.ori * v) for v in b.shape.vertices]

def materials():
    """facet material labels and ids, sphere material labels and ids"""
    out = dict(facets={}, spheres={})
    for b in O.bodies:
        if b is None:
            continue
        kind = "facets" if isinstance(b.shape, Facet) else "spheres"
        out[kind][str(b.id)] = [b.material.label, int(b.material.id), math.tan(b.material.frictionAngle)]
    return out

def group_materials(walls):
    out = {}
    for name, ids in walls.items():
        flat = [i for g in ids for i in (g if isinstance(g, list) else [g])]
        out[name] = sorted({(O.bodies[i].material.label, int(O.bodies[i].material.id)) for i in flat
                            if O.bodies[i] is not None})
    return out

def contact_physics():
    """every real interaction: pair kind, kr, maxBendPl, tan(friction)"""
    rows = []
    for i in O.interactions:
        if not i.isReal:
            continue
        f1 = isinstance(O.bodies[i.id1].shape, Facet)
        f2 = isinstance(O.bodies[i.id2].shape, Facet)
        kind = "pw" if (f1 or f2) else "pp"
        ph = i.phys
        rows.append(dict(kind=kind, kr=float(getattr(ph, "kr", 0.0)), max_bend=float(getattr(ph, "maxBendPl", 0.0)),
                         tan_friction=float(ph.tangensOfFrictionAngle)))
    return rows

def include_moment():
    for e in O.engines:
        if hasattr(e, "lawDispatcher"):
            for law in e.lawDispatcher.functors:
                if isinstance(law, Law2_ScGeom_MindlinPhys_Mindlin):
                    return bool(law.includeMoment)
    return None

def free_fall(n_steps=400, height=1.0):
    """one sphere far above everything, at rest, with the engines now in O.engines (PyRunners
    dropped): its velocity after n steps / elapsed time is the acceleration"""
    O.engines = [e for e in O.engines if not isinstance(e, PyRunner)]
    keep = None
    for b in list(O.bodies):
        if b is not None and isinstance(b.shape, Sphere):
            if keep is None:
                keep = b.id
            else:
                O.bodies.erase(b.id)
    if keep is None:
        keep = O.bodies.append(utils.sphere((0, 0, 0), 5e-4))
    st = O.bodies[keep].state
    st.pos = (0.0, 0.0, height)
    st.vel = (0.0, 0.0, 0.0)
    st.angVel = (0.0, 0.0, 0.0)
    t0 = O.time
    O.run(n_steps, True)
    t = O.time - t0
    v = O.bodies[keep].state.vel
    return [v[0] / t, v[1] / t, v[2] / t]
'''

PROBE_BUILD = _COMMON + r'''
from tubeflow.scenes.feed import RecirculatingFeed
from tubeflow.scenes.tracking import ParticleTracker
out = {}

# 1. gravity: the tube scene's engine list on an empty world, vertical and inclined tube
for name, preset, sets in (("vertical", "tiny", {}), ("inclined30", "tiny_recirculating", {"tube_inclination": 30.0})):
    s = TubeScene(P.resolve(preset, sets), "/nonexistent")
    s.new_world(s.d["wall_young_modulus"])
    O.bodies.append(utils.sphere((0, 0, 1.0), s.radius, material=s.mat_p))
    s.set_engines(0.0)
    out["gravity_" + name] = dict(measured=free_fall(), attrs=list(s.gravity), dt=O.dt)
# the scene core's default gravity, as the angle-of-repose heap uses it
from calibration import heap_params as HP
from calibration.heap_scene import HeapScene
s = HeapScene(HP.resolve_heap("tiny"), "/nonexistent", log=lambda m: None)
s.new_world(s.d["wall_young_modulus"])
O.bodies.append(utils.sphere((0, 0, 1.0), s.radius, material=s.mat_p))
s.set_engines(0.0)
out["gravity_heap"] = dict(measured=free_fall(), attrs=list(s.gravity), dt=O.dt)

# 2. walls of both reservoirs: every facet's material, per group; the plate after opening
for preset in ("tiny", "tiny_recirculating"):
    p = P.resolve(preset, {"friction_pp": 0.8, "friction_pw": 0.3})
    s = TubeScene(p, "/nonexistent")
    s._build_empty()
    before = group_materials(s.walls)
    d_o = 0.005
    s.geometry.open_orifice(s.walls, d_o, s.mat_w)
    plate = [facet_vertices(O.bodies[i]) for i in s.walls["plate"]]
    out["walls_" + preset] = dict(groups=before, groups_open=group_materials(s.walls), materials=materials(),
                                  mat_w=[O.materials[s.mat_w].label, int(s.mat_w)],
                                  mat_p=[O.materials[s.mat_p].label, int(s.mat_p)],
                                  plate=plate, orifice_diameter=d_o, tube_radius=s.domain.tube_radius,
                                  friction_pp=p["friction_pp"], friction_pw=p["friction_pw"])

# 3. contact physics: a sphere resting on the plug and one on top of it, rolling friction on and off
for name, sets in (("rolling_off", {}), ("rolling_on", {"rolling_friction_pp": 0.001, "rolling_friction_pw": 0.001})):
    p = P.resolve("tiny", dict(sets, friction_pp=0.8, friction_pw=0.3))
    s = TubeScene(p, "/nonexistent")
    s._build_empty()
    r = s.radius
    O.bodies.append(utils.sphere((0.0005, 0.0003, 0.99 * r), r, material=s.mat_p))
    O.bodies.append(utils.sphere((0.0005, 0.0003, 2.98 * r), r, material=s.mat_p))
    s.set_engines(0.0)
    O.run(3, True)
    out["contacts_" + name] = dict(rows=contact_physics(), include_moment=include_moment(), radius=r,
                                   params={k: p[k] for k in ("rolling_friction_pp", "rolling_friction_pw",
                                                             "rolling_stiffness_factor", "young_modulus",
                                                             "poisson_ratio", "particle_diameter", "friction_pp",
                                                             "friction_pw")})

# 4. re-insertion into a crowded zone: a half-emptied lattice around the insertion layer
p = P.resolve("tiny_recirculating")
s = TubeScene(p, "/nonexistent")
s._build_empty()
d = p["particle_diameter"]
rng = np.random.RandomState(11)
z_ins, z_span = 0.0060, 2.0 * d
pts = s.geometry.insertion_points(z_ins + z_span + 2.5 * d, 1.0, 0.0, rng)
pts = pts[(pts[:, 2] > z_ins - 2.5 * d)]
pts = pts[rng.uniform(size=len(pts)) < 0.55]
ids = s._insert(pts)
n_out = 15
below = [O.bodies.append(utils.sphere((0.02 + 1.2 * d * k, 0.0, -0.01), s.radius, material=s.mat_p))
         for k in range(n_out)]
s.tracker = ParticleTracker(ids + below)
s.n_inserted = s.tracker.n_present
feed = RecirculatingFeed(s, z_ins, np.random.RandomState(5), z_span=z_span)
rows = np.nonzero(np.isin(s.tracker.ids, below))[0]
feed.handle_below(rows, s.tracker.read_z(), 0.0, None)
placed = [i for i in below if O.bodies[i].state.pos[2] > 0 and O.bodies[i].state.vel[2] < 0]
wall_ids = [i for g in s.walls["tube_segments"] for i in g] + list(s.walls.get("head", []))
out["reinsertion"] = dict(
    placed=[list(O.bodies[i].state.pos) for i in placed], placed_ids=placed,
    spheres=[[b.id] + list(b.state.pos) + [b.shape.radius] for b in O.bodies if b is not None and isinstance(b.shape, Sphere)],
    walls=[facet_vertices(O.bodies[i]) for i in wall_ids], n_reinserted=feed.n_reinserted,
    gap=p["reinsertion_clearance"] * d, radius=s.radius, z_insert=z_ins, z_span=z_span, n_zone=len(ids))
json.dump(out, open(sys.argv[2], "w"))
'''

PROBE_DISCHARGE = _COMMON + r'''
fill_dir, run_out, seed, d_o, warm = sys.argv[3], sys.argv[4], int(sys.argv[5]), float(sys.argv[6]), float(sys.argv[7])
# the fill's own orifice list (the time step depends on the largest orifice), one discharged
p = P.resolve("tiny", {"seed": seed, "orifice_diameters": [0.005, 0.006], "warmup_time": warm,
                       "discharge_time_max": 0.2})
s = TubeScene(p, run_out)
out = {}
s.load_filled(fill_dir)                       # the filled state as the discharge finds it
out["filled"] = dict(groups=group_materials(s.walls), materials=materials(),
                     mat_w=[O.materials[s.mat_w].label, int(s.mat_w)], mat_p=[O.materials[s.mat_p].label, int(s.mat_p)])
summary = s.discharge(fill_dir, d_o)          # the real discharge path: load, open, run, summary
out["open"] = dict(groups=group_materials(s.walls), materials=materials(),
                   plate=[facet_vertices(O.bodies[i]) for i in s.walls["plate"]],
                   contacts=contact_physics(), include_moment=include_moment(),
                   mat_w=[O.materials[s.mat_w].label, int(s.mat_w)], mat_p=[O.materials[s.mat_p].label, int(s.mat_p)],
                   tube_radius=s.domain.tube_radius, status=summary["status"],
                   sphere_masses=[b.state.mass for b in O.bodies if b is not None and isinstance(b.shape, Sphere)])
out["gravity"] = dict(measured=free_fall(), attrs=list(s.gravity))
out["params"] = {k: p[k] for k in ("friction_pp", "friction_pw", "warmup_time", "rolling_friction_pp", "density",
                                   "particle_diameter")}
json.dump(out, open(sys.argv[2], "w"))
'''


def _run_probe(tmp_path, name, text, *args, timeout=600):
    script = tmp_path / f"{name}.py"
    script.write_text(text)
    out = tmp_path / f"{name}.json"
    proc = run_yade(str(script), ROOT, str(out), *[str(a) for a in args], timeout=timeout)
    if proc.returncode != 0 or not out.exists():
        raise RuntimeError(f"{name} failed (rc={proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return load_json(out)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    return _run_probe(tmp_path_factory.mktemp("probe_build"), "probe_build", PROBE_BUILD, timeout=300)


#: the discharge probe: 6 mm orifice on the tiny fill, a 0.06 s warm-up (the reference run's
#: steady window starts at 0.01 s, so a window measured from the opening starts before it)
D_O, WARMUP = 0.006, 0.06


@pytest.fixture(scope="module")
def discharged(tiny_sweep, tmp_path_factory):
    from drivers import regression_reference as RR
    seed = load_json(RR.REFERENCE)["reference_seed"]
    tmp = tmp_path_factory.mktemp("probe_discharge")
    data = _run_probe(tmp, "probe_discharge", PROBE_DISCHARGE, tiny_sweep / "fill", tmp / "run", seed, D_O, WARMUP)
    data["run_dir"] = str(tmp / "run" / "orifice_0.00600")
    return data


# ----------------------------------------------------------------------------- small functions
def _hole(plate):
    """(hole area by the shoelace formula over the inner vertices sorted by angle, their radii)."""
    v = np.array([q for f in plate for q in f])[:, :2]
    r = np.hypot(v[:, 0], v[:, 1])
    inner = v[r < 0.5 * (r.min() + r.max())]
    ang = np.arctan2(inner[:, 1], inner[:, 0])
    order = np.argsort(ang)
    inner, ang = inner[order], ang[order]
    inner = inner[np.concatenate([[True], np.diff(ang) > 1e-6])]       # each vertex once (facets share them)
    x, y = inner.T
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    return area, np.hypot(x, y)


def _check_gravity(acc, direction):
    a = np.array(acc)
    assert np.dot(a, direction) > 0, f"gravity points the wrong way: a = {a} m/s^2, expected along {direction}"
    assert np.linalg.norm(a) == pytest.approx(G, rel=1e-3), f"|g| = {np.linalg.norm(a):.5g} m/s^2, expected {G}"
    assert np.allclose(a, G * np.asarray(direction), rtol=0, atol=1e-3 * G), (a, direction)


# ----------------------------------------------------------------------------- gravity
def test_free_fall_gives_g_downwards_in_the_vertical_tube(built):
    """One particle falling freely under the tube scene's engines: a = (0, 0, -9.81) m/s^2."""
    _check_gravity(built["gravity_vertical"]["measured"], (0.0, 0.0, -1.0))


def test_free_fall_in_the_inclined_tube_is_g_rotated_about_x(built):
    """tube_inclination = 30 deg: gravity is rotated, a = 9.81 (0, -sin 30, -cos 30) m/s^2."""
    a = math.radians(30.0)
    _check_gravity(built["gravity_inclined30"]["measured"], (0.0, -math.sin(a), -math.cos(a)))


def test_free_fall_under_the_heap_scene_engines_gives_g(built):
    """The scene core's default gravity (the angle-of-repose heap): the same g, downwards."""
    _check_gravity(built["gravity_heap"]["measured"], (0.0, 0.0, -1.0))


def test_free_fall_under_the_discharge_engines_gives_g(discharged):
    """The engine list a real discharge ran with (its PyRunners dropped): the same g."""
    _check_gravity(discharged["gravity"]["measured"], (0.0, 0.0, -1.0))


# ----------------------------------------------------------------------------- orifice
def _check_plate(plate, d_o, tube_radius):
    area, r_inner = _hole(plate)
    assert area == pytest.approx(math.pi * d_o ** 2 / 4, rel=1e-9), \
        f"hole area {area:.6g} m^2 = circle of diameter {2 * math.sqrt(area / math.pi) * 1e3:.4g} mm, " \
        f"expected {d_o * 1e3:.4g} mm"
    assert np.ptp(r_inner) < 1e-12 and r_inner.max() < tube_radius     # a regular polygon inside the tube


def test_orifice_hole_measured_on_the_plate_has_the_orifice_area(built):
    """The plate opened for D_o = 5 mm: its inner vertices enclose the area pi D_o^2 / 4."""
    for preset in ("tiny", "tiny_recirculating"):
        w = built["walls_" + preset]
        _check_plate(w["plate"], w["orifice_diameter"], w["tube_radius"])


def test_the_discharged_plate_has_the_orifice_area(discharged):
    o = discharged["open"]
    assert o["status"] == "ok"
    _check_plate(o["plate"], D_O, o["tube_radius"])


# ----------------------------------------------------------------------------- wall material
def _check_materials(w, friction_pp, friction_pw):
    assert w["mat_w"][0] == "walls" and w["mat_p"][0] == "particles"
    for group, mats in w["groups"].items():
        assert mats in ([], [w["mat_w"]]), f"wall group {group!r} has materials {mats}, expected {w['mat_w']}"
    facets = w["materials"]["facets"]
    assert facets, "no wall facets"
    bad = {k: v for k, v in facets.items() if v[:2] != w["mat_w"] or abs(v[2] - friction_pw) > 1e-12}
    assert not bad, f"{len(bad)} of {len(facets)} wall facets not of the wall material: {list(bad.items())[:3]}"
    bad = {k: v for k, v in w["materials"]["spheres"].items()
           if v[:2] != w["mat_p"] or abs(v[2] - friction_pp) > 1e-12}
    assert not bad, f"{len(bad)} particles not of the particle material"


def test_every_wall_facet_of_every_group_has_the_wall_material(built):
    """Tube segments, head or funnel, plug, and the plate after opening: all the wall material
    (mu_pw), built for both reservoirs."""
    for preset in ("tiny", "tiny_recirculating"):
        w = built["walls_" + preset]
        groups = set(w["groups"])
        assert {"tube_segments", "plug", "funnel"} <= groups and w["groups"]["plug"]
        assert w["groups_open"]["plate"] == [w["mat_w"]] and w["groups_open"]["plug"] == []
        _check_materials(w, w["friction_pp"], w["friction_pw"])


def test_filled_and_discharged_walls_have_the_wall_material(discharged):
    p = discharged["params"]
    filled, opened = discharged["filled"], discharged["open"]
    assert filled["groups"]["plug"] and filled["groups"]["funnel"]
    _check_materials(filled, p["friction_pp"], p["friction_pw"])
    assert opened["groups"]["plate"] == [opened["mat_w"]]
    _check_materials(opened, p["friction_pp"], p["friction_pw"])


# ----------------------------------------------------------------------------- contact physics
def _rolling_stiffness(q):
    """k_r = factor mu_r^2 R^2 K_N(1e-3 d), K_N = 4/3 E/(2(1-nu^2)) sqrt(O_N d/4) (README, eq. 4-5)."""
    d = q["particle_diameter"]
    e_eq = q["young_modulus"] / (2.0 * (1.0 - q["poisson_ratio"] ** 2))
    kn = 4.0 / 3.0 * e_eq * math.sqrt(1e-3 * d * d / 4.0)
    return q["rolling_stiffness_factor"] * q["rolling_friction_pp"] ** 2 * (d / 2) ** 2 * kn


def _check_no_rolling(rows, include, mu_pp, mu_pw):
    assert {r["kind"] for r in rows} == {"pp", "pw"}
    assert include is False, "the rolling-moment law is on although rolling friction is off"
    for r in rows:
        assert r["kr"] == 0.0 and r["max_bend"] == 0.0, r
        assert r["tan_friction"] == pytest.approx(mu_pp if r["kind"] == "pp" else mu_pw, rel=1e-12), r


def test_contact_physics_without_rolling_friction(built):
    """Rolling friction off (the tiny preset): no rolling spring, no moment cap and no moment law
    on any pair, particle-particle or particle-wall; friction mu_pp / mu_pw per pair."""
    c = built["contacts_rolling_off"]
    _check_no_rolling(c["rows"], c["include_moment"], c["params"]["friction_pp"], c["params"]["friction_pw"])


def test_discharge_contact_physics_without_rolling_friction(discharged):
    """The same on every contact the real discharge left (bed on plate, tube and funnel)."""
    o, p = discharged["open"], discharged["params"]
    _check_no_rolling(o["contacts"], o["include_moment"], p["friction_pp"], p["friction_pw"])


def test_contact_physics_with_rolling_friction(built):
    """Rolling friction 0.001 (YADE: one (k_r, eta) for all pairs): both pairs get the README's k_r;
    the particle-particle cap is eta R |F_n| (R_mean = R), the particle-wall one does not bind
    (hertzian facet: R_mean ~ 1e8 R / 2, rolling resistance on walls elastic only)."""
    c = built["contacts_rolling_on"]
    q, r = c["params"], c["radius"]
    assert c["include_moment"] is True
    kinds = {row["kind"] for row in c["rows"]}
    assert kinds == {"pp", "pw"}
    for row in c["rows"]:
        assert row["kr"] == pytest.approx(_rolling_stiffness(q), rel=1e-9), row
        mu = q["friction_pp"] if row["kind"] == "pp" else q["friction_pw"]
        assert row["tan_friction"] == pytest.approx(mu, rel=1e-12), row
        if row["kind"] == "pp":
            assert row["max_bend"] == pytest.approx(q["rolling_friction_pp"] * r, rel=1e-9), row
        else:
            assert row["max_bend"] > 1e6 * q["rolling_friction_pw"] * r, row


# ----------------------------------------------------------------------------- re-insertion
def _facet_distance(c, tri):
    """Distance from point c to the plane of the (vertical) facet tri."""
    a, b, e = (np.asarray(v) for v in tri)
    n = np.cross(b - a, e - a)
    n /= np.linalg.norm(n)
    return abs(float(np.dot(c - a, n)))


def test_reinserted_particles_keep_the_clearance_to_every_particle_and_wall(built):
    """Fifteen discharged particles re-inserted into a half-emptied lattice around the insertion
    layer: every placed one keeps reinsertion_clearance d to every other sphere and wall facet
    (measured here on the bodies, not taken from the feed's own record)."""
    q = built["reinsertion"]
    gap, r = q["gap"], q["radius"]
    assert q["n_zone"] > 100 and 3 <= q["n_reinserted"] == len(q["placed"])
    sp = np.array(q["spheres"])
    walls = [np.array(t) for t in q["walls"]]
    for bid, c in zip(q["placed_ids"], q["placed"]):
        c = np.asarray(c)
        assert q["z_insert"] - 1e-12 <= c[2] <= q["z_insert"] + q["z_span"] + 1e-12
        other = sp[sp[:, 0] != bid]
        g = np.linalg.norm(other[:, 1:4] - c, axis=1) - other[:, 4] - r
        assert g.min() >= gap * (1 - 1e-9), f"re-inserted particle {bid}: gap {g.min():.3g} m < {gap:.3g} m"
        # walls: only the facets spanning this height
        near = [t for t in walls if t[:, 2].min() - 1e-12 <= c[2] <= t[:, 2].max() + 1e-12]
        dw = min(_facet_distance(c, t) for t in near)
        assert dw - r >= gap * (1 - 1e-9), f"re-inserted particle {bid}: wall gap {dw - r:.3g} m < {gap:.3g} m"


# ----------------------------------------------------------------------------- particle mass
def test_crossing_masses_are_the_simulated_particles_mass(discharged):
    """Every orifice crossing carries the mass of the body that crossed, rho pi d^3 / 6: the flow
    rate counts the mass YADE moves (a wrong bookkeeping mass scales every W)."""
    import h5py
    p, o = discharged["params"], discharged["open"]
    m = p["density"] * math.pi * p["particle_diameter"] ** 3 / 6.0
    assert np.allclose(o["sphere_masses"], m, rtol=1e-12, atol=0)
    with h5py.File(os.path.join(discharged["run_dir"], "samples.h5"), "r") as f:
        cm = f["orifice_crossings/mass"][:]
    assert cm.size > 100
    assert np.allclose(cm, m, rtol=1e-12, atol=0), f"crossing masses {cm.min():.6g}..{cm.max():.6g} kg, bodies {m:.6g} kg"


# ----------------------------------------------------------------------------- warm-up and window
def test_steady_window_starts_after_the_warm_up_in_the_summary(discharged):
    s = load_json(os.path.join(discharged["run_dir"], "summary.json"))
    assert s["status"] == "ok" and s["mass_flow_rate"] > 0
    assert s["estimate_start_time"] >= WARMUP - 1e-9
    assert s["steady_window"][0] >= s["estimate_start_time"] - 1e-12, \
        f"steady window {s['steady_window']} starts before the warm-up's end {s['estimate_start_time']:.4g} s"


def test_steady_window_starts_after_the_warm_up_in_postproc(discharged):
    from postproc.flowrate import analyse_flow_rate
    from postproc.io import load_run
    s = load_json(os.path.join(discharged["run_dir"], "summary.json"))
    res = analyse_flow_rate(load_run(discharged["run_dir"]).samples)
    assert res["record"][0] >= s["estimate_start_time"] - 1e-12
    assert res["steady_window"][0] >= s["estimate_start_time"] - 1e-12, \
        f"postproc's steady window {res['steady_window']} starts before the warm-up's end {s['estimate_start_time']:.4g} s"

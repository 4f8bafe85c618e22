"""Calibration, pure Python: the heap slope measurement on synthetic heaps, the noisy root
searches on analytic stand-ins (convergence, resumption), heap parameters, targets, the
Beverloo C fit, and the drivers' bad-input exits (no YADE needed)."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from calibration import heap_params as HP  # noqa: E402
from calibration.beverloo_fit import beverloo_mass_flow_rate, fit_C_k_held  # noqa: E402
from calibration.heap_geometry import heap_lattice_points, random_base_points  # noqa: E402
from calibration.search import (Evaluation, JsonMemo, MisfitPoint, deterministic_noise,  # noqa: E402
                                isotonic, local_root_search, regression_secant)
from calibration.slope import measure_angle, synthetic_heap  # noqa: E402
from calibration.targets import beverloo_rows, check_against_scene, read_targets, write_targets  # noqa: E402
from tubeflow.core import params as P  # noqa: E402

PY = "/usr/bin/python3" if os.path.exists("/usr/bin/python3") else sys.executable
D = 0.001


# ----------------------------------------------------------------------------- slope fitting
@pytest.mark.parametrize("angle", [18.0, 26.0, 34.0, 41.0])
@pytest.mark.parametrize("rounding, toe", [(0.0, 0), (0.3, 80)])
def test_slope_fit_recovers_the_angle_of_synthetic_heaps(angle, rounding, toe):
    rng = np.random.RandomState(int(angle * 10) + toe)
    pts = synthetic_heap(angle, 20 * D, D, rng, noise=0.12, apex_rounding=rounding, toe_particles=toe)
    m = measure_angle(pts, 0.5 * D, n_sectors=12)
    assert m["ok"], m["message"]
    assert m["n_sectors_fitted"] == 12
    assert abs(m["angle_deg"] - angle) < 1.5, (m["angle_deg"], angle)
    assert 0 < m["angle_ci95_deg"] < 2.0
    assert abs(m["angle_pooled_deg"] - angle) < 1.5
    # the window excludes the toe (loose particles on the plate) and the apex
    z0, z1 = m["window"]
    used = m["surface"]["used"]
    assert np.all(m["surface"]["z"][used] <= z1 + 2 * D) and np.all(m["surface"]["z"][used] >= z0 - 2 * D)


def test_excluding_toe_and_apex_beats_fitting_the_whole_surface():
    angle = 30.0
    pts = synthetic_heap(angle, 20 * D, D, np.random.RandomState(5), noise=0.1, apex_rounding=0.45,
                         toe_particles=150)
    good = measure_angle(pts, 0.5 * D)
    naive = measure_angle(pts, 0.5 * D, apex_exclusion=0.0, toe_exclusion=0.0)
    assert abs(good["angle_deg"] - angle) < 1.5
    assert abs(naive["angle_deg"] - angle) > abs(good["angle_deg"] - angle) + 1.0


def test_centre_of_mass_estimate_of_a_perfect_cone():
    pts = synthetic_heap(28.0, 25 * D, D, np.random.RandomState(2), noise=0.05)
    m = measure_angle(pts, 0.5 * D)
    assert abs(m["angle_com_deg"] - 28.0) < 3.0


def test_slope_fit_is_not_biased_by_the_heap_axis_offset():
    pts = synthetic_heap(25.0, 18 * D, D, np.random.RandomState(3), noise=0.1)
    shifted = pts + np.array([0.004, -0.003, 0.0])
    a = measure_angle(pts, 0.5 * D)["angle_deg"]
    b = measure_angle(shifted, 0.5 * D)["angle_deg"]
    assert abs(a - b) < 1.0


def test_a_flat_layer_gives_no_angle_but_a_message():
    rng = np.random.RandomState(0)
    xy = rng.uniform(-0.01, 0.01, size=(400, 2))
    pts = np.column_stack([xy, np.full(400, 0.5 * D) + rng.normal(0, 1e-6, 400)])
    m = measure_angle(pts, 0.5 * D)
    assert (not m["ok"] and m["message"]) or abs(m["angle_deg"]) < 3.0
    with pytest.raises(ValueError):
        measure_angle(np.zeros((3, 3)), 0.5 * D)


# ----------------------------------------------------------------------------- search logic
def angle_standin(mu, seed, noise=1.0):
    """A saturating, increasing 'angle of repose' with seed noise (deterministic per (mu, seed))."""
    return 30.0 - 12.0 * math.exp(-mu / 0.4) + deterministic_noise(mu, seed, noise)


TRUE_ROOT = 0.62
TARGET = 30.0 - 12.0 * math.exp(-TRUE_ROOT / 0.4)


def test_isotonic_regression_is_monotone_and_pools_violators():
    y = isotonic([1.0, 3.0, 2.0, 4.0], [1, 1, 1, 1])
    assert np.allclose(y, [1.0, 2.5, 2.5, 4.0])
    assert np.allclose(isotonic([3.0, 1.0], [1, 3], increasing=False), [3.0, 1.0])


def test_local_root_search_converges_to_the_known_root_despite_noise():
    calls = []

    def ev(x, seed):
        calls.append((x, seed))
        return Evaluation(x, seed, angle_standin(x, seed), True)

    # noise sd 1 deg, slope ~4 deg per unit ln(mu): one heap pins ln(mu) to ~0.25, so a 0.1
    # half-width (Fieller, Student-t) needs ~20 evaluations
    res = local_root_search(ev, TARGET, (0.05, 2.0), [0.2, 0.5, 1.0], seeds_per_level=2, max_evaluations=24,
                            x_tol=0.1, log=lambda s: None)
    assert res["status"] == "converged"
    assert res["ci95"] <= 0.1
    assert abs(res["root"] - TRUE_ROOT) < 2 * res["ci95"]
    assert len(res["rounds"]) >= 3                      # it refined the estimate with new points
    assert res["lo"] < TRUE_ROOT < res["hi"] or abs(res["root"] - TRUE_ROOT) < 0.05
    assert len(set(calls)) == len(calls)               # never the same (point, seed) twice
    # noise-free: the same search lands much closer
    res0 = local_root_search(lambda x, s: Evaluation(x, s, angle_standin(x, s, 0.0), True), TARGET, (0.05, 2.0),
                             [0.2, 0.5, 1.0], seeds_per_level=1, max_evaluations=12, x_tol=0.01, log=lambda s: None)
    assert abs(res0["root"] - TRUE_ROOT) < 0.03


def test_local_root_search_skips_failed_runs_and_reports_an_unreachable_target():
    def ev(x, seed):
        if seed == 2 and x > 0.9:
            return Evaluation(x, seed, float("nan"), False, dict(status="not_settled"))
        return Evaluation(x, seed, angle_standin(x, seed), True)

    res = local_root_search(ev, TARGET, (0.05, 2.0), [0.2, 0.5, 1.0], max_evaluations=16, x_tol=0.1,
                            log=lambda s: None)
    assert math.isfinite(res["root"]) and abs(res["root"] - TRUE_ROOT) < 0.2
    high = local_root_search(ev, 45.0, (0.05, 2.0), [0.2, 0.5, 1.0], max_evaluations=16, log=lambda s: None)
    assert high["status"] == "not_bracketed"
    assert any(e["x"] == 2.0 for e in high["evaluations"])          # it tried the bound


class Interrupted(Exception):
    pass


def memo_evaluator(memo, fail_after=None, counter=None):
    def ev(x, seed):
        key = JsonMemo.key(x, seed)
        got = memo.get(key)
        if got is None:
            if fail_after is not None and counter["n"] >= fail_after:
                raise Interrupted()
            counter["n"] += 1
            got = dict(y=angle_standin(x, seed))
            memo.put(key, got)
        return Evaluation(x, seed, got["y"], True)
    return ev


def test_local_root_search_resumes_from_its_records_after_an_interruption(tmp_path):
    kw = dict(seeds_per_level=2, max_evaluations=16, x_tol=0.05, log=lambda s: None)
    # reference: one uninterrupted search
    ref_count = {"n": 0}
    ref = local_root_search(memo_evaluator(JsonMemo(str(tmp_path / "ref.json")), None, ref_count), TARGET,
                            (0.05, 2.0), [0.2, 0.5, 1.0], **kw)
    # interrupted after 5 evaluations, then resumed from the records on disk
    path = str(tmp_path / "memo.json")
    count = {"n": 0}
    with pytest.raises(Interrupted):
        local_root_search(memo_evaluator(JsonMemo(path), 5, count), TARGET, (0.05, 2.0), [0.2, 0.5, 1.0], **kw)
    assert count["n"] == 5 and len(json.load(open(path))) == 5
    res = local_root_search(memo_evaluator(JsonMemo(path), None, count), TARGET, (0.05, 2.0), [0.2, 0.5, 1.0], **kw)
    assert count["n"] == ref_count["n"]                 # no evaluation was repeated
    assert res["root"] == ref["root"] and res["ci95"] == ref["ci95"]
    # a finished search costs nothing to rerun
    before = count["n"]
    again = local_root_search(memo_evaluator(JsonMemo(path), 0, count), TARGET, (0.05, 2.0), [0.2, 0.5, 1.0], **kw)
    assert count["n"] == before and again["root"] == res["root"]


def misfit_standin(x, noise=0.015):
    """A decreasing, slightly curved 'flow-rate misfit' with its root at 0.37."""
    return MisfitPoint(x, -0.6 * (x - 0.37) + 0.3 * (x - 0.37) ** 2 + deterministic_noise(x, 1, noise), 0.03, True)


def test_regression_secant_converges_and_resumes(tmp_path):
    res = regression_secant(misfit_standin, 0.8, -0.6, (0.02, 1.5), tol=0.01, max_iterations=8, log=lambda s: None)
    assert res["status"] in ("converged", "converged_within_noise")
    assert abs(res["history"][-1]["x"] - 0.37) < 0.08
    assert abs(res["root"] - 0.37) < max(0.06, res["ci95"])
    assert abs(res["history"][-1]["misfit"]) < abs(res["history"][0]["misfit"])
    # resume: interrupted after two evaluations, rerun from a memo of the points
    path = str(tmp_path / "m.json")
    n = {"k": 0}

    def ev(x, stop=None):
        memo = JsonMemo(path)
        got = memo.get(JsonMemo.key(x))
        if got is None:
            if stop is not None and n["k"] >= stop:
                raise Interrupted()
            n["k"] += 1
            p = misfit_standin(x)
            memo.put(JsonMemo.key(x), dict(m=p.misfit))
            got = dict(m=p.misfit)
        return MisfitPoint(x, got["m"], 0.03, True)

    with pytest.raises(Interrupted):
        regression_secant(lambda x: ev(x, 2), 0.8, -0.6, (0.02, 1.5), 0.01, 8, log=lambda s: None)
    again = regression_secant(ev, 0.8, -0.6, (0.02, 1.5), 0.01, 8, log=lambda s: None)
    assert [h["x"] for h in again["history"]] == [h["x"] for h in res["history"]]
    assert n["k"] == len(res["history"])


def test_regression_secant_stops_at_a_bound_that_does_not_bracket():
    res = regression_secant(lambda x: MisfitPoint(x, 0.5 - 0.1 * x, 0.01, True), 0.5, -0.6, (0.02, 1.5), 0.01, 10,
                            log=lambda s: None)
    assert res["status"] == "not_bracketed"
    assert res["history"][-1]["x"] == 1.5


# ----------------------------------------------------------------------------- heap parameters
def test_heap_specs_reuse_the_discharge_scene_material_specs():
    for name in ("friction_pp", "friction_pw", "young_modulus", "particle_diameter", "restitution_pp", "seed"):
        assert HP.HEAP_SPEC_BY_NAME[name] is P.SPEC_BY_NAME[name]
    q = HP.resolve_heap("quick")
    dq = P.resolve("quick")
    assert q["particle_diameter"] == dq["particle_diameter"] and q["young_modulus"] == dq["young_modulus"]
    for name in HP.HEAP_PRESETS:
        HP.resolve_heap(name)
    th = HP.resolve_heap("thesis")
    assert th["particle_diameter"] == 0.0003 and th["young_modulus"] == 75.8e9


@pytest.mark.parametrize("overrides, needle", [
    ({"container_radius": 0.002}, "'container_radius'"),
    ({"container": "box"}, "'container'"),
    ({"apex_exclusion": 0.5, "toe_exclusion": 0.4}, "'apex_exclusion'"),
    ({"friction_pp": -1}, "'friction_pp'"),
    ({"fill_height": 0.5}, "'fill_height'"),
    ({"lift_speed": 10.0}, "'lift_speed'"),
    ({"no_such_thing": 1}, "unknown parameter 'no_such_thing'"),
])
def test_bad_heap_parameters_are_named(overrides, needle):
    with pytest.raises(P.ParameterError) as exc:
        HP.resolve_heap("quick", overrides)
    assert needle in str(exc.value)


def test_heap_lattice_stays_inside_the_container_and_base_is_disordered():
    rng = np.random.RandomState(1)
    for container in ("cone", "cylinder"):
        pts = heap_lattice_points(container, 0.01, 40.0, 0.008, D, 1.04, 0.015, 24, rng, floor=D)
        assert len(pts) > 100
        rr = np.hypot(pts[:, 0], pts[:, 1])
        wall = 0.01 - pts[:, 2] / math.tan(math.radians(40)) if container == "cone" else np.full(len(pts), 0.01)
        assert np.all(rr < wall) and np.all(pts[:, 2] >= 1.5 * D)
    base = random_base_points(0.01, D, 0.45, np.random.RandomState(0))
    from scipy.spatial import cKDTree
    dist, _ = cKDTree(base[:, :2]).query(base[:, :2], k=2)
    assert dist[:, 1].min() >= D                                    # no overlaps
    assert dist[:, 1].std() > 0.05 * D                              # not a lattice
    cover = len(base) * math.pi * (0.5 * D) ** 2 / (math.pi * 0.0095 ** 2)
    assert 0.4 < cover < 0.55


# ----------------------------------------------------------------------------- targets, Beverloo
def test_shipped_targets_are_the_thesis_beverloo_curve():
    for name in ("thesis_beverloo.csv", "quick_beverloo.csv", "tiny_beverloo.csv"):
        t = read_targets(os.path.join(ROOT, "calibration", "targets_data", name))
        assert any("Beverloo" in c for c in t["comments"])
        for r in t["rows"]:
            want = 0.75 * 0.6 * 3934.06 * math.sqrt(9.81) * (r["orifice_diameter"] - 1.5 * r["particle_diameter"]) ** 2.5
            assert r["mass_flow_rate"] == pytest.approx(want, rel=1e-9)
    t = read_targets(os.path.join(ROOT, "calibration", "targets_data", "quick_beverloo.csv"))
    check_against_scene(t, P.resolve("quick"))
    with pytest.raises(P.ParameterError, match="particle_diameter"):
        check_against_scene(t, P.resolve("thesis"))


def test_targets_file_errors_are_named(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("# x\norifice_diameter,flow\n0.004,1\n")
    with pytest.raises(P.ParameterError, match="mass_flow_rate"):
        read_targets(str(bad))
    rows = beverloo_rows([0.004, 0.005], D, 0.008)
    write_targets(str(tmp_path / "ok.csv"), rows, ["made in a test"])
    back = read_targets(str(tmp_path / "ok.csv"))
    assert [r["mass_flow_rate"] for r in back["rows"]] == [r["mass_flow_rate"] for r in rows]
    with pytest.raises(P.ParameterError, match="k d"):
        beverloo_rows([0.001], D)


def test_C_with_k_held_recovers_the_coefficient():
    Do = np.array([0.0035, 0.0045, 0.0055, 0.0065])
    rho_b = 0.6 * 3934.06
    W = beverloo_mass_flow_rate(Do, 0.62, 1.5, rho_b, D)
    rng = np.random.RandomState(0)
    ci = 0.03 * W
    Wn = W * (1 + rng.normal(0, 0.015, W.size))
    f = fit_C_k_held(Do, Wn, ci, D, rho_b, 1.5)
    assert abs(f["C"] - 0.62) < 2 * f["C_ci95"] and f["C_ci95"] < 0.05
    one = fit_C_k_held(Do[:1], W[:1], ci[:1], D, rho_b)
    assert one["C"] == pytest.approx(0.62) and one["n_points"] == 1
    assert one["C_ci95"] == pytest.approx(0.03 * 0.62)     # the run's own interval, scaled by 1 / B


def test_C_with_k_held_is_the_thesis_maps_fit_and_widens_with_planted_scatter():
    """The calibration weighs its points as postproc does (one fit, not a twin): with 10 % planted
    scatter about eq. 1 and runs' intervals of 1 %, the k-held interval covers 0.62 and holds the
    scatter (the stated-sigma-only interval would be ~10x narrower)."""
    from postproc.beverloo import fit_beverloo_k_fixed
    Do = np.linspace(0.0035, 0.0075, 6)
    rho_b = 0.6 * 3934.06
    W = beverloo_mass_flow_rate(Do, 0.62, 1.5, rho_b, D) * (1 + np.array([0.1, -0.1, 0.05, -0.12, 0.08, -0.02]))
    ci = 0.01 * W
    f = fit_C_k_held(Do, W, ci, D, rho_b, 1.5)
    g = fit_beverloo_k_fixed(Do, W, ci, D, rho_b, k_fixed=1.5, extra_scatter="auto")
    assert f["C"] == g["C"] and f["C_ci95"] == g["C_ci95"] and f["extra_scatter_rel"] == g["extra_scatter_rel"]
    assert 0.05 < f["extra_scatter_rel"] < 0.15
    assert abs(f["C"] - 0.62) < f["C_ci95"] and f["C_ci95"] > 0.03
    with pytest.raises(ValueError, match="k d"):
        fit_C_k_held([0.001, 0.0012], [1e-4, 1e-4], [1e-6, 1e-6], D, rho_b)


def _sens_runs(W, rel_ci=0.03, dof=9):
    return {do: dict(status="ok", mass_flow_rate=w, mass_flow_rate_ci95=rel_ci * w, mass_flow_rate_dof=dof)
            for do, w in W.items()}


def test_sensitivity_fall_is_paired_so_eq1_misfit_cancels_and_the_interval_decides():
    from calibration.sensitivity import fall
    misfit = {0.004: 0.75, 0.005: 1.0, 0.006: 1.3}          # the orifices depart from eq. 1 alike
    first = _sens_runs({o: 1e-3 * m for o, m in misfit.items()})
    last = _sens_runs({o: 0.6e-3 * m for o, m in misfit.items()})
    f = fall(first, last, sorted(misfit), 0.60)
    assert f["ratio"] == pytest.approx(0.6) and f["n_orifices"] == 3
    assert f["effect_distinguishable"] and f["thesis_inside"] and f["ratio_ci95"] < 0.1
    # the fill term widens it: t_{0.975, 10} sqrt(2) 2.5 % of the ratio in quadrature
    g = fall(first, last, sorted(misfit), 0.60, fill_sd_rel=0.025, fill_dof=10)
    assert g["ratio_ci95_fills"] == pytest.approx(0.6 * 2.2281389 * math.sqrt(2) * 0.025, rel=1e-6)
    assert g["ratio_ci95"] == pytest.approx(math.hypot(f["ratio_ci95"], g["ratio_ci95_fills"]))
    flat = fall(first, _sens_runs({o: 0.99e-3 * m for o, m in misfit.items()}), sorted(misfit), 0.60)
    assert not flat["effect_distinguishable"] and not flat["thesis_inside"]
    # an orifice that clogged for one friction is left out; none in common -> NaN
    last_clogged = {**last, 0.004: dict(status="clogged", mass_flow_rate=None)}
    assert fall(first, last_clogged, sorted(misfit), 0.6)["n_orifices"] == 2
    none = fall(first, {o: dict(status="clogged") for o in misfit}, sorted(misfit), 0.6)
    assert math.isnan(none["ratio"]) and not none["effect_distinguishable"] and none["n_orifices"] == 0


def test_sensitivity_fall_covers_a_planted_ratio_only_with_the_fill_term():
    """Runs with 1 % intervals (9 dof) at 4 orifices, each friction one fill with an offset of 3 %
    sd, planted ratio 0.8 (400 sweeps): with the fill term the paired interval covers >= 0.93; the
    orifices' spread alone cannot see a fill offset and covers far less (measured 0.975 / 0.20)."""
    from calibration.sensitivity import fall
    orifices = [0.004, 0.005, 0.006, 0.007]
    cover = {}
    for fill_sd in (0.03, 0.0):
        rng = np.random.RandomState(7)
        hits = 0
        for _ in range(400):
            runs = []
            for fill, r in zip(rng.normal(0, 0.03, 2), (1.0, 0.8)):
                runs.append(_sens_runs({o: 1e-3 * r * (1 + fill) * (1 + rng.normal(0, 0.01 / 2.262)) for o in orifices},
                                       rel_ci=0.01))
            f = fall(runs[0], runs[1], orifices, 0.8, fill_sd_rel=fill_sd, fill_dof=10)
            hits += abs(f["ratio"] - 0.8) <= f["ratio_ci95"]
        cover[fill_sd] = hits / 400
    assert cover[0.03] >= 0.93 and cover[0.0] < 0.5, cover


# ----------------------------------------------------------------------------- driver bad input
def _run(args, cwd):
    return subprocess.run([PY, *args], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_drivers_reject_bad_input_with_exit_2_and_write_nothing(tmp_path):
    cases = [
        (["calibration/calibrate_friction.py", "--target-angle", "26", "--set", "friction_pp=0.5"], "friction_pp"),
        (["calibration/calibrate_friction.py", "--target-angle", "26", "--set", "container_radius=0.001"],
         "container_radius"),
        (["calibration/calibrate_friction.py", "--target-angle", "95"], "target-angle"),
        (["calibration/tune_wall_friction.py", "--targets", "calibration/targets_data/thesis_beverloo.csv"],
         "particle_diameter"),
        (["calibration/tune_wall_friction.py", "--targets", "calibration/targets_data/quick_beverloo.csv",
          "--set", "friction_pw=0.3"], "friction_pw"),
        (["calibration/tune_wall_friction.py", "--targets", "calibration/targets_data/quick_beverloo.csv",
          "--bounds", "0.5,0.1"], "bounds"),
        (["calibration/sensitivity.py", "--pw", "0.1,-0.2"], "friction_pw"),
        (["calibration/sensitivity.py", "--fill-sd-rel", "-0.1"], "fill-sd-rel"),
        (["calibration/sensitivity.py", "--fill-dof", "0"], "fill-dof"),
    ]
    for i, (args, needle) in enumerate(cases):
        out = tmp_path / f"out{i}"
        proc = _run(args + ["--out", str(out)], ROOT)
        assert proc.returncode == 2, (args, proc.stdout, proc.stderr)
        assert needle in proc.stderr, (needle, proc.stderr)
        assert not out.exists()


def test_first_crossing_bracket_finds_the_rise_of_a_plateauing_response():
    """Rise, plateau just above the target, and a fall at high x (as the angle of repose of
    spheres does): pooled monotone means would hide the crossing, the first crossing does not."""
    def f(x, seed):
        y = 26.4 - 8 * max(0.0, math.log(0.5 / x)) - 2.5 * max(0.0, math.log(x / 0.5)) + deterministic_noise(x, seed, 0.3)
        return Evaluation(x, seed, y, True)
    res = local_root_search(f, 26.0, (0.05, 4.0), [0.25, 0.5, 1.0, 2.0], max_evaluations=14, x_tol=0.03,
                            window=0.4, log=lambda s: None)
    assert res["status"] in ("converged", "budget") and res["root"] < 0.5
    truth = 0.5 * math.exp(-0.4 / 8)
    assert abs(res["root"] - truth) < max(0.05, 2 * res["ci95"])
    iso = local_root_search(f, 26.0, (0.05, 4.0), [0.25, 0.5, 1.0, 2.0], max_evaluations=14, bracket="isotonic",
                            log=lambda s: None)
    assert iso["status"] == "plateau"           # pooling hides the crossing: no root, but no wrong one


def test_search_handles_a_decreasing_response():
    def f(x, seed):
        return Evaluation(x, seed, 10.0 - 4.0 * math.log(x) + deterministic_noise(x, seed, 0.2), True)
    truth = math.exp((10.0 - 12.0) / 4.0)
    res = local_root_search(f, 12.0, (0.05, 4.0), [0.2, 1.0, 3.0], max_evaluations=12, x_tol=0.03,
                            increasing=False, log=lambda s: None)
    assert abs(res["root"] - truth) < max(0.05, 2 * res["ci95"])
    low = local_root_search(f, 30.0, (0.05, 4.0), [0.2, 1.0, 3.0], max_evaluations=12, increasing=False,
                            log=lambda s: None)
    assert low["status"] == "not_bracketed" and any(e["x"] == 0.05 for e in low["evaluations"])


def test_root_interval_has_close_to_nominal_coverage_over_noise_realisations():
    """60 independent noise realisations of the stand-in: the 95 % interval holds the true root
    in >= 85 % of them and the estimate is nearly unbiased."""
    errs, cover = [], 0
    for r in range(60):
        res = local_root_search(lambda x, s: Evaluation(x, s, 30.0 - 12.0 * math.exp(-x / 0.4)
                                                        + deterministic_noise(x, s + 1000 * r, 1.0), True),
                                TARGET, (0.05, 2.0), [0.25, 0.5, 1.0], seeds_per_level=2, max_evaluations=16,
                                x_tol=0.001, log=lambda s: None)
        errs.append(res["root"] - TRUE_ROOT)
        lo = res["lo"] if math.isfinite(res["lo"]) else -np.inf
        hi = res["hi"] if math.isfinite(res["hi"]) else np.inf
        cover += lo <= TRUE_ROOT <= hi
    errs = np.array(errs)
    assert cover / 60 >= 0.85
    assert abs(errs.mean()) < 0.03 and np.sqrt((errs ** 2).mean()) < 0.08


def test_regression_secant_stops_when_the_response_is_flat():
    """A misfit that does not depend on x (noise only): stop as 'insensitive' after two points
    instead of walking to a bound; a responsive misfit is not declared insensitive."""
    flat = regression_secant(lambda x: MisfitPoint(x, -0.3 + deterministic_noise(x, 3, 0.02), 0.05, True), 0.5,
                             -0.64, (0.02, 1.5), 0.02, 6, max_step=0.45, log=lambda s: None)
    assert flat["status"] == "insensitive" and len(flat["history"]) == 2
    assert abs(flat["slope"]) <= flat["slope_ci95"]
    steep = regression_secant(lambda x: MisfitPoint(x, -0.64 * (x - 0.2), 0.05, True), 0.5, -0.64, (0.02, 1.5),
                              0.02, 6, max_step=0.45, log=lambda s: None)
    assert steep["status"] == "converged"


def test_a_target_on_the_plateau_is_reported_as_not_identifiable():
    """Rises to ~26 and stays there with 2-degree seed noise; a target of 26 is never reached on
    average: 'plateau' (not a wrong root); a target of 35 is clearly out of reach: 'not_bracketed'."""
    def f(x, seed):
        return Evaluation(x, seed, 25.8 - 4.0 * math.exp(-x / 0.2) + deterministic_noise(x, seed + 40, 2.0), True)
    res = local_root_search(f, 27.0, (0.05, 2.0), [0.25, 0.5, 1.0], max_evaluations=12, log=lambda s: None)
    assert res["status"] == "plateau", [round(m, 2) for m in res["rounds"][-1]["means"]]
    far = local_root_search(f, 35.0, (0.05, 2.0), [0.25, 0.5, 1.0], max_evaluations=12, log=lambda s: None)
    assert far["status"] == "not_bracketed"


def test_a_budget_stop_with_an_unbounded_interval_is_not_identified():
    """The same plateau with a budget that runs out before the bound is tried (the 2026-12-21
    calibration: 10 heaps, friction_pp 'budget' at 1.0 with an unbounded interval, marked identified):
    the material file must not call such a root identified; a bounded root is."""
    from calibration.calibrate_friction import identification

    def f(x, seed):
        return Evaluation(x, seed, 25.8 - 4.0 * math.exp(-x / 0.2) + deterministic_noise(x, seed + 40, 2.0), True)
    res = local_root_search(f, 27.0, (0.05, 2.0), [0.25, 0.5, 1.0], max_evaluations=6, log=lambda s: None)
    ok, why = identification(res)
    assert res["status"] == "budget" and not math.isfinite(res["ci95"])   # deterministic: the case at issue
    assert not ok and "unbounded" in why
    assert identification(dict(status="budget", root=0.5, ci95=float("inf"), rounds=[{}]))[0] is False
    assert identification(dict(status="budget", root=0.5, ci95=0.1, rounds=[{}])) == (True, None)
    assert identification(dict(status="converged", root=0.5, ci95=0.05, rounds=[{}])) == (True, None)
    assert identification(dict(status="not_bracketed", root=2.0, ci95=float("inf"), rounds=[{}])) == (False, None)
    assert "levels off" in identification(dict(status="plateau", root=float("nan"), rounds=[{}]))[1]


def _unsound_below(limit):
    """misfit_standin, but the scene's guards stop every run below ``limit`` (unsound numerics)."""
    def ev(x):
        if x < limit:
            return MisfitPoint(x, float("nan"), float("nan"), False, dict(failed=["unstable_overlap"]), unsound=True)
        return misfit_standin(x)
    return ev


def test_regression_secant_backs_off_an_unsound_step():
    """From 0.8 with a too shallow prior slope the first step overshoots to ~0.12, where the
    numerics fail; the search goes back halfway (~0.46), never that low again, and still finds
    the root at 0.37."""
    res = regression_secant(_unsound_below(0.25), 0.8, -0.3, (0.02, 1.5), tol=0.01, max_iterations=8,
                            max_step=0.8, log=lambda s: None)
    xs = [h["x"] for h in res["history"]]
    assert res["unsound"] == [xs[1]] and xs[1] < 0.25 and xs[2] == round(0.5 * (0.8 + xs[1]), 3)
    assert all(x > xs[1] for x in xs[2:])
    assert res["status"] in ("converged", "converged_within_noise") and abs(res["root"] - 0.37) < 0.06


def test_regression_secant_fails_on_other_failures_or_too_many_unsound_points():
    crash = regression_secant(lambda x: MisfitPoint(x, float("nan"), float("nan"), x > 0.7) if x < 0.75
                              else misfit_standin(x), 0.8, -0.6, (0.02, 1.5), 0.01, 8, log=lambda s: None)
    assert crash["status"] == "failed" and crash["unsound"] == []            # not a guard stop: no retry
    first = regression_secant(_unsound_below(1.0), 0.8, -0.6, (0.02, 1.5), 0.01, 8, log=lambda s: None)
    assert first["status"] == "failed" and len(first["history"]) == 1     # no sound point to go back to
    many = regression_secant(_unsound_below(0.78), 0.8, -0.6, (0.02, 1.5), 0.01, 8, max_backtracks=2,
                             log=lambda s: None)
    assert many["status"] == "failed" and len(many["unsound"]) == 3
    last = regression_secant(_unsound_below(0.78), 0.8, -0.6, (0.02, 1.5), 0.01, 2, log=lambda s: None)
    assert last["status"] == "max_iterations" and last["best"]["x"] == 0.8    # the sound point stands


@pytest.mark.parametrize("statuses, unsound", [(("ok", "unstable_overlap"), True), (("fill_unstable_energy",) * 2, True),
                                               (("ok", "error"), False), (("ok", "clogged"), False)])
def test_tuning_evaluator_marks_guard_stops_as_unsound(monkeypatch, tmp_path, statuses, unsound):
    """Only runs stopped by the scene's physics guards make a friction 'unsound' (retried closer);
    a crash or an error stays a failure, a clog is a result."""
    import types
    from calibration import common as CC, tune_wall_friction as TW
    orifices = [0.004, 0.005]
    runs = {do: dict(status=st, mass_flow_rate=1e-3 if st == "ok" else None, mass_flow_rate_ci95=1e-5 if st == "ok"
                     else None, mass_flow_rate_dof=9) for do, st in zip(orifices, statuses)}
    monkeypatch.setattr(CC, "discharge_point", lambda *a, **k: dict(runs=runs, run_wall_seconds=1.0, reused=True))
    a = types.SimpleNamespace(preset="tiny", material=None, yade=None)
    v = dict(base=P.resolve("tiny", dict(orifice_diameters=orifices)), overrides={}, orifices=orifices,
             targets=dict(rows=[dict(orifice_diameter=do, mass_flow_rate=1e-3) for do in orifices]))
    evaluate, _ = TW.make_evaluator(a, v, str(tmp_path), lambda s: None)
    p = evaluate(0.3)
    assert p.ok == all(st in ("ok", "clogged") for st in statuses) and p.unsound is unsound


@pytest.mark.parametrize("raised,code,text", [("run", 1, "the heap run failed"), ("state", 4, "corrupt memo")])
def test_calibration_drivers_exit_with_one_line_for_a_failed_run_or_a_corrupt_file(raised, code, text, capsys):
    """Every calibration driver ends through ``calibration.common.run_main``: a failed YADE run
    exits 1, a corrupt file or unusable folder EXIT_STATE (4), each with one line on stderr."""
    from calibration import common as C
    from tubeflow.core.runfiles import EXIT_STATE, StateError

    def main():
        raise C.RunFailed("the heap run failed") if raised == "run" else StateError("corrupt memo")
    with pytest.raises(SystemExit) as exc:
        C.run_main(main)
    assert exc.value.code == code and (code != 4 or code == EXIT_STATE)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"tubeflow: error: {text}"]
    with pytest.raises(SystemExit) as exc:
        C.run_main(lambda: 0)
    assert exc.value.code == 0

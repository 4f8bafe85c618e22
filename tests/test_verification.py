"""Contact-law verification: the tiny single-contact YADE scenes (yade_scripts/verify_contacts.py)
against their analytic answers, the report driver (drivers.verification), and the pure-Python
theory formulas (tubeflow.core.hertz_theory) against known values. The whole scene runs in seconds."""
import json
import math

import pytest

from conftest import load_json, requires_yade, run_yade

from drivers import verification as V
from tubeflow.core import hertz_theory as H
from tubeflow.core import params as P
from tubeflow.core.timestep import hertz_impact_time

SCENE = "yade_scripts/verify_contacts.py"

#: Found by this verification (see docs/verification.md): YADE's Mindlin law caps only the elastic
#: shear force at mu F_n; while the elastic part is below the cap (the contact onset) the viscous
#: shear force set by tangential_restitution is added without bound, so in a grazing impact the
#: tangential impulse exceeds mu x the normal impulse at a converged time step. These rows fail
#: the Coulomb bound; the test below pins the measured excess (it fails, and must be revisited,
#: when tubeflow.scenes.materials changes the tangential damping).
KNOWN_COULOMB_EXCESS = {"oblique_pw_sliding_converged_dt": (1.15, 1.25),   # measured 1.19
                        "oblique_pp_sliding_converged_dt": (1.01, 1.06),   # measured 1.029
                        "oblique_pw_sliding_slow": (1.05, 1.15)}           # measured 1.10 (package's own dt)


@pytest.fixture(scope="module")
def verification(tmp_path_factory):
    out = tmp_path_factory.mktemp("verify") / "verification.json"
    proc = run_yade(SCENE, "--json", str(out), timeout=300)
    if proc.returncode not in (0, 4) or not out.exists():
        raise RuntimeError(f"verification scene failed (rc={proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    data = load_json(out)
    data["_rc"] = proc.returncode
    return data


# ----------------------------------------------------------------------------- the YADE scenes
@requires_yade
def test_scene_runs_every_case_group_and_its_exit_status_matches(verification):
    rows = verification["rows"]
    groups = {r["case"].split("_")[0] for r in rows}
    assert groups == {"normal", "damping", "elastic", "oblique", "slide", "incline", "rolling", "static"}
    speeds = {r["case"] for r in rows if r["case"].startswith("normal_") and not r["case"].endswith("_dt")}
    assert len(speeds) == 6                                  # 3 speeds x (p-p, p-w)
    assert verification["n_failed"] == sum(not r["pass"] for r in rows)
    assert verification["_rc"] == (4 if verification["n_failed"] else 0)
    for r in rows:                                           # every row is a real comparison
        assert math.isfinite(r["theory"]) and math.isfinite(r["measured"]), r


@requires_yade
@pytest.mark.parametrize("group", ["normal_pp", "normal_pw", "damping_ratio", "elastic", "oblique", "slide",
                                   "incline", "rolling", "static"])
def test_every_comparison_passes_its_tolerance(verification, group):
    rows = [r for r in verification["rows"] if r["case"].startswith(group) and r["case"] not in KNOWN_COULOMB_EXCESS]
    assert rows
    bad = [(r["case"], r["quantity"], r["theory"], r["measured"], r["tolerance"]) for r in rows if not r["pass"]]
    assert not bad, f"comparisons outside their tolerance: {bad}"


@requires_yade
def test_restitution_and_contact_time_at_the_converged_step_are_tight(verification):
    for r in verification["rows"]:
        if r["case"].startswith("normal_") and not r["case"].endswith("_production_dt"):
            limit = 0.005 if r["quantity"].startswith("restitution") else 0.01
            assert abs(r["error"]) < limit, r


@requires_yade
def test_documented_coulomb_excess_of_the_viscous_shear_force(verification):
    rows = {r["case"]: r for r in verification["rows"]}
    for case, (lo, hi) in KNOWN_COULOMB_EXCESS.items():
        r = rows[case]
        assert not r["pass"]
        assert lo < r["measured"] / r["theory"] < hi, (case, r["measured"], r["theory"])
    # the same impacts without shear damping obey Coulomb and the gross-sliding answers
    for pair in ("pw", "pp"):
        nod = [r for r in verification["rows"] if r["case"] == f"oblique_{pair}_sliding_no_shear_damping"]
        assert len(nod) == 4 and all(r["pass"] for r in nod)


@requires_yade
def test_case_option_runs_one_group(tmp_path):
    out = tmp_path / "static.json"
    proc = run_yade(SCENE, "--case", "static", "--json", str(out), timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    data = load_json(out)
    assert [r["case"] for r in data["rows"]] == ["static_pw", "static_pp"]
    assert all(r["pass"] for r in data["rows"])


@requires_yade
def test_bad_input_exits_2_and_the_driver_reports_it(tmp_path):
    out = tmp_path / "bad.json"
    proc = run_yade(SCENE, "--set", "friction_pw=-1", "--json", str(out), timeout=120)
    assert proc.returncode == 2 and not out.exists()
    assert "friction_pw" in proc.stderr
    with pytest.raises(V.VerificationError, match="exit status 2"):
        V.run_scene(sets=["friction_pw=-1"], cases=["static"])


# ----------------------------------------------------------------------------- the driver
@requires_yade
def test_driver_writes_the_table_and_exits_1_on_failures(verification, tmp_path, monkeypatch):
    data = {k: v for k, v in verification.items() if k != "_rc"}
    data.update(command="yade -n -j1 -x yade_scripts/verify_contacts.py --json OUT.json", scene_exit_status=4)
    monkeypatch.setattr(V, "run_scene", lambda *a, **k: json.loads(json.dumps(data)))
    md = tmp_path / "verification.md"
    rc = V.main(["--out", str(md)])
    assert rc == (1 if data["n_failed"] else 0)
    text = md.read_text()
    assert "| # | case | quantity | theory (formula) | theory | measured | error | tolerance | pass |" in text
    assert text.count("**FAIL**") == data["n_failed"]
    table = [line for line in text.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert len(table) == len(data["rows"])
    assert sum(line.endswith("| pass |") for line in table) == len(data["rows"]) - data["n_failed"]
    saved = load_json(tmp_path / "verification.json")
    assert saved["rows"] == data["rows"]
    # all pass -> exit 0
    for r in data["rows"]:
        r["pass"] = True
    data["n_failed"] = 0
    assert V.main(["--out", str(md)]) == 0
    assert "**FAIL**" not in md.read_text()
    # the planted-defects list another driver writes into the document survives a regeneration
    block = "<!-- planted-defects:begin (test) -->\n| defect | test |\n<!-- planted-defects:end -->"
    md.write_text(md.read_text() + "\n" + block + "\n")
    assert V.main(["--out", str(md)]) == 0
    assert md.read_text().count(block) == 1


def test_driver_reports_a_missing_yade_clearly(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("TUBEFLOW_YADE", "/nonexistent/yade")     # the launcher's one executable setting
    assert V.main(["--out", str(tmp_path / "v.md")]) == 1
    assert "cannot start YADE" in capsys.readouterr().err
    assert not (tmp_path / "v.md").exists()


# ----------------------------------------------------------------------------- the theory
def _thornton_beta(e):
    """Thornton, Cummins & Cleary (2013) eq. B6-B7: their fit of the damping ratio for Hertz contacts
    (an independent published reference for hertz_theory.damping_ratio)."""
    h = [-6.918798, -16.41105, 146.8049, -796.4559, 2928.711, -7206.864, 11494.29, -11342.18, 6276.757, -1489.915]
    alpha = e * sum(c * e ** k for k, c in enumerate(h))
    return math.sqrt(1.0 / (1.0 - (1.0 + e) ** 2 * math.exp(alpha)) - 1.0)


def test_hertz_time_coefficient_and_eq19():
    assert H.HERTZ_TIME_COEFFICIENT == pytest.approx(2.94328, abs=1e-5)
    # eq. 19 is the elastic duration of two identical spheres, with 2.9432 rounded to 2.94
    R, E, nu, rho, v = 5e-4, 2e6, 0.235, 3934.06, 0.2
    m = H.sphere_mass(R, rho)
    exact = H.hertz_contact_time(m / 2, R / 2, E / (2 * (1 - nu ** 2)), v)
    eq19 = H.eq19_impact_time(R, E, nu, rho, v)
    assert eq19 == pytest.approx(exact * 2.94 / H.HERTZ_TIME_COEFFICIENT, rel=1e-12)
    assert eq19 == pytest.approx(hertz_impact_time(R, E, nu, rho, v), rel=1e-12)     # the package's eq. 19
    assert H.hertz_contact_time_classical(m / 2, R / 2, E / (2 * (1 - nu ** 2)), v) == pytest.approx(exact, rel=1e-12)
    assert exact == pytest.approx(3.2590e-4, rel=1e-3)           # hand value for these numbers
    # 2.868 (m*^2 / (R* E*^2 v))^(1/5) with the textbook constant
    assert exact == pytest.approx(2.868 * ((m / 2) ** 2 / (R / 2 * (E / (2 * (1 - nu ** 2))) ** 2 * v)) ** 0.2, rel=2e-4)


def test_effective_values():
    assert H.effective_radius(1.0, 1.0) == 0.5 and H.effective_radius(2.0) == 2.0
    assert H.effective_modulus(2e6, 0.235) == pytest.approx(2e6 / (2 * (1 - 0.235 ** 2)))
    assert H.effective_shear_modulus(2e6, 0.235) == pytest.approx(2e6 / (4 * (2 - 0.235) * (1 + 0.235)))
    assert H.effective_mass(2.0, 2.0) == 1.0 and H.effective_mass(3.0) == 3.0
    assert H.sphere_mass(0.5, 6 / math.pi) == pytest.approx(1.0)


def test_elastic_damped_impact_is_the_hertz_impact():
    r = H.damped_impact(0.0)
    assert r["e"] == pytest.approx(1.0, abs=1e-8)
    assert r["tau_overlap"] == pytest.approx(H.HERTZ_TIME_COEFFICIENT * 1.25 ** 0.4, rel=1e-7)
    assert r["x_max"] == pytest.approx(1.25 ** 0.4, rel=1e-7)      # delta_max = (5 m v^2 / (4 k_no))^(2/5)


@pytest.mark.parametrize("e", [0.3, 0.5, 0.6, 0.8, 0.9])
def test_damping_ratio_matches_thornton_2013(e):
    beta = H.damping_ratio(e)
    assert H.damped_impact(beta)["e"] == pytest.approx(e, abs=2e-6)
    assert beta == pytest.approx(_thornton_beta(e), rel=5e-3)


def test_damped_impact_is_converged_and_longer_than_elastic():
    beta = H.damping_ratio(0.5)
    fine, coarse = H.damped_impact(beta, step=1e-4), H.damped_impact(beta)
    assert fine["tau_overlap"] == pytest.approx(coarse["tau_overlap"], rel=1e-6)
    assert fine["e"] == pytest.approx(coarse["e"], abs=2e-6)
    assert fine["tau_force"] < fine["tau_overlap"]             # the force vanishes before the overlap does
    assert H.damped_to_elastic_time_ratio(0.5) == pytest.approx(1.1051, abs=2e-4)
    assert H.damped_to_elastic_time_ratio(0.6) == pytest.approx(1.0699, abs=2e-4)
    assert 1.0 < H.damped_to_elastic_time_ratio(0.9) < H.damped_to_elastic_time_ratio(0.6)
    with pytest.raises(ValueError):
        H.damping_ratio(0.0)
    assert H.damping_ratio(1.0) == 0.0


def test_damped_contact_time_scales_as_v_to_the_minus_one_fifth():
    m, R, E = 2e-6, 5e-4, 1e6
    t1, t2 = H.damped_contact_time(m, R, E, 0.1, 0.5), H.damped_contact_time(m, R, E, 3.2, 0.5)
    assert t1 / t2 == pytest.approx(32 ** 0.2, rel=1e-9)
    assert t1 / H.hertz_contact_time(m, R, E, 0.1) == pytest.approx(H.damped_to_elastic_time_ratio(0.5), rel=1e-9)


def test_static_overlap():
    # hand value: F = 1 mN, R* = 1 mm, E* = 1 MPa -> (9e-6 / 1.6e10)^(1/3) = 8.2548e-6 m
    assert H.static_overlap(1e-3, 1e-3, 1e6) == pytest.approx(8.2548e-6, rel=1e-4)
    d = H.static_overlap(2e-5, 5e-4, 1.058e6)
    assert H.hertz_force(d, 1.058e6, 5e-4) == pytest.approx(2e-5, rel=1e-12)
    assert H.hertz_force(-1.0, 1.0, 1.0) == 0.0


def test_sliding_impact():
    r = H.sliding_impact(1.0, 10.0, 0.5, 0.5, 1.0)
    assert r["dvt"] == pytest.approx(0.75) and r["omega"] == pytest.approx(1.875)
    assert r["vt_contact"] == pytest.approx(10 - 0.75 - 1.875)
    assert r["tangential_restitution"] == pytest.approx(0.7375)
    assert r["rebound_angle_deg"] == pytest.approx(math.degrees(math.atan2(9.25, 0.5)))
    assert H.gross_sliding_min_tan(0.5, 0.5) == pytest.approx(2.625)
    with pytest.raises(ValueError, match="gross-sliding"):
        H.sliding_impact(1.0, 2.0, 0.5, 0.5, 1.0)


def test_friction_and_rolling_formulas():
    mu = 0.5
    below, above = math.degrees(math.atan(0.98 * mu)), math.degrees(math.atan(1.02 * mu))
    assert H.incline_sticks(below, mu) and not H.incline_sticks(above, mu)
    assert H.incline_acceleration(below, mu) == 0.0
    a = math.radians(above)
    assert H.incline_acceleration(above, mu, 10.0) == pytest.approx(10 * (math.sin(a) - mu * math.cos(a)))
    assert H.sliding_deceleration(0.8, 9.81) == pytest.approx(7.848)
    assert H.rolling_moment_limit(1e-3, 5e-4, 5e-4, 2e-5) == pytest.approx(1e-11)   # mu_r R F_n
    assert H.rolling_moment_limit(1e-3, 1e8 * 5e-4, 5e-4, 2e-5) > 1e7 * 1e-11         # hertzian facet: no cap


def test_the_verified_preset_is_hertz_mindlin():
    p = P.resolve("quick")
    assert p["contact_law"] == "hertz_mindlin" and p["rolling_friction_pp"] == 0.0   # rolling uses Table 4.1's 0.001

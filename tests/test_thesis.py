"""The thesis campaign: groups and budgets, the figure map's verdicts on planted
records, the committed figure map against its records, and one tiny real group end to end."""
import json
import math
import os
import re
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from drivers.thesis import driver as T  # noqa: E402
from drivers.thesis import cases as TC  # noqa: E402
from drivers.thesis import figure_map as M  # noqa: E402
from drivers.thesis import cost as COST  # noqa: E402
from tubeflow.core.stats import t975  # noqa: E402
from tubeflow.core import params as P  # noqa: E402

G = 9.81


# ----------------------------------------------------------------------------- groups
def test_facets_keep_the_wall_as_smooth_as_the_converged_study():
    assert TC.facets_for(0.008, 0.001) == 24           # the study's converged default at D/d = 8
    for D, d in ((0.007747, 0.0003), (0.007747, 0.0006), (0.010922, 0.0006), (0.005, 0.0006)):
        n = TC.facets_for(D, d)
        assert n % 8 == 0
        assert 0.5 * D * (1 - math.cos(math.pi / n)) <= 0.035 * d + 1e-15


def test_orifice_sets_span_four_diameters_to_past_unchoking():
    for name in ("D5000_d600", "D7747_d600", "D10922_d600", "D7747_d475", "D7747_d300"):
        g = TC.GROUPS[name]
        d, D = g.overrides["particle_diameter"], g.overrides["tube_diameter"]
        assert g.orifices[0] == pytest.approx(4 * d, abs=1e-4)
        assert g.orifices[-1] >= 0.9 * D                  # past the thesis' un-choking (0.90-0.92 D)
        assert g.orifices == sorted(g.orifices) and len(g.orifices) >= 6


@pytest.mark.parametrize("scale", TC.SCALES)
def test_every_case_of_every_figure_is_a_valid_parameter_set(scale):
    for fig in TC.FIGURES:
        for name in TC.figure_groups([fig]):
            for o in (TC.TINY_ORIFICES if scale == "tiny" else TC.GROUPS[name].orifices):
                plan = TC.plan_case(TC.GROUPS[name], o, scale)
                assert plan["params"]["orifice_diameters"] == [o]
                if scale == "thesis":
                    # the budget: at most case_cpu_hours at the planning speed
                    cpu = plan["particles"] * plan["t_max"] / plan["dt"] / TC.SPEED_PARTICLE_STEPS
                    assert cpu <= 3600 * TC.GROUPS[name].case_cpu_hours * 1.001
                    assert plan["params"]["young_modulus"] == TC.GROUPS[name].overrides.get("young_modulus", 2e6)


def test_groups_of_a_figure_share_nothing_but_what_they_vary():
    bases = [b for b, _o in TC.FRICTION_SWEEPS.values()]
    for fig, varied in (("friction_pw", "friction_pw"), ("friction_pp", "friction_pp")):
        assert TC.FIGURES[fig][:len(bases)] == bases
        swept = TC.FIGURES[fig][len(bases):]
        assert len(swept) == len(bases) * (4 if fig == "friction_pw" else 2)
        for name in swept:
            base_name = next(b for b in bases if name.startswith(b + "_"))
            o = TC.GROUPS[name].orifices[0]
            base, p = TC.GROUPS[base_name].params(o), TC.GROUPS[name].params(o)
            differ = {k for k in p if p[k] != base[k]}
            assert differ == {varied}, (name, differ)
    # each sweep runs orifices of its base group (paired per orifice), all below its tube's un-choking
    for tube, (base_name, orifices) in TC.FRICTION_SWEEPS.items():
        assert set(orifices) <= set(TC.GROUPS[base_name].orifices), tube
        assert max(orifices) <= 0.72 * TC.GROUPS[base_name].overrides["tube_diameter"], tube
        for name in TC.GROUPS:
            if name.startswith(base_name + "_fp"):
                assert TC.GROUPS[name].orifices == orifices


def test_thesis_setup_groups_are_the_funnel_on_the_75_mm_tube_varying_only_friction():
    """The thesis' own set-up (section 4.2): a batch funnel on a 10 D tube; its friction groups
    differ from its base in their friction only, at the same choked orifices; two more groups are
    the stiffness checks (mu_pw 0.9 at 2 MPa and mu_pw 0.1 at 8 MPa against the set-up's 4 MPa, one
    orifice each)."""
    names = list(TC.FIGURES["thesis_setup_friction"])
    base = TC.GROUPS[TC.THESIS_SETUP_BASE]
    assert names[0] == TC.THESIS_SETUP_BASE and len(names) == 6
    check = TC.GROUPS[names.pop()]
    check8 = TC.GROUPS[names.pop()]
    p8, p1 = check8.params(0.0054), TC.GROUPS[f"{TC.THESIS_SETUP_BASE}_fpw0.1"].params(0.0054)
    assert check8.name.endswith("_E8e6") and {k for k in p8 if p8[k] != p1[k]} == {"young_modulus"}
    assert p8["young_modulus"] == 8e6 and check8.orifices == [0.0054]
    pc, p9 = check.params(0.0042), TC.GROUPS[f"{TC.THESIS_SETUP_BASE}_fpw0.9"].params(0.0042)
    assert check.name.endswith("_E2e6") and {k for k in pc if pc[k] != p9[k]} == {"young_modulus"}
    assert pc["young_modulus"] == 2e6 and p9["young_modulus"] == TC.FUNNEL_YOUNG_MODULUS
    o = base.orifices[0]
    pb = base.params(o)
    assert pb["reservoir"] == "funnel" and pb["feed"] == "batch" and pb["tube_length"] == pytest.approx(10 * pb["tube_diameter"], rel=0.04)
    assert pb["funnel_diameter"] == pytest.approx(3 * pb["tube_diameter"]) and pb["particle_diameter"] == 0.0006
    assert all(o2 <= 0.72 * pb["tube_diameter"] for o2 in base.orifices)        # choked (un-choking at 0.85 D)
    varied = {}
    for name in names[1:]:
        g = TC.GROUPS[name]
        assert g.orifices == base.orifices and g.batch_funnel
        p = g.params(o)
        differ = {k for k in p if p[k] != pb[k]}
        assert len(differ) == 1 and differ <= {"friction_pw", "friction_pp"}, (name, differ)
        k = differ.pop()
        varied.setdefault(k, []).append(p[k])
    assert sorted(varied["friction_pw"]) == [0.1, 0.9] and varied["friction_pp"] == [0.3]
    pl = TC.plan_case(base, o)
    assert pl["params"]["warmup_time"] == TC.FUNNEL_WARMUP_TIME and pl["params"]["warmup_turnovers"] == 0.0
    assert pl["params"]["target_ci95_fraction"] == TC.FUNNEL_TARGET
    assert not set(names) & set(TC.FIGURES["friction_pw"] + TC.FIGURES["friction_pp"])


def test_unknown_figure_is_a_clear_error():
    with pytest.raises(TC.ThesisError, match="unknown figure 'nope'; allowed: stiffness"):
        TC.figure_groups(["nope"])
    r = subprocess.run([sys.executable, "-m", "drivers.thesis", "plan", "nope"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "unknown figure 'nope'" in r.stderr


def test_feed_carries_every_case_and_leaves_the_recorded_cases_alone():
    """The feed's placement and speed (drivers.thesis.cases.feed_settings): the default random feed
    where its measured capacity holds eq. 1's flow rate at C = FEED_C, the lattice feed (at
    most FEED_SPEED_MAX) elsewhere; the choked 5 mm cases recorded before the option keep their
    parameters (no override: same hash)."""
    from tubeflow.core import params as P
    for k, v in TC.ADDED_AFTER_RECORDS.items():
        assert P.resolve(TC.PRESET, {})[k] == v              # the old behaviour is the default
    for name, grp in TC.GROUPS.items():
        for o in grp.orifices:
            pl = TC.plan_case(grp, o)
            p = pl["params"]
            if grp.batch_funnel:            # the funnel empties: no feed settings at all
                assert p["feed"] == "batch" and not {"reinsertion_placement", "reinsertion_velocity"} & set(pl["explicit"])
                continue
            assert p["reinsertion_velocity"] <= TC.FEED_SPEED_MAX + 1e-12
            d = p["particle_diameter"]
            need = TC.FEED_C * 0.6 * p["density"] * G ** 0.5 * (min(o, p["tube_diameter"]) - 1.5 * d) ** 2.5
            cap = TC.FEED_CAPACITY_PER_AREA[p["reinsertion_placement"]] * TC.insertion_area(p) * \
                p["reinsertion_velocity"] / TC.FEED_SPEED
            assert cap >= need or p["reinsertion_velocity"] == pytest.approx(TC.FEED_SPEED_MAX), (name, o)
            if p["reinsertion_placement"] == "random":
                assert "reinsertion_placement" not in pl["explicit"] and p["reinsertion_velocity"] == TC.FEED_SPEED
    base = TC.GROUPS["D5000_d600"]
    assert [TC.plan_case(base, o)["params"]["reinsertion_placement"] for o in base.orifices] == \
        ["random"] * 4 + ["lattice"] * 4              # 2.4-3.4 mm recorded with the random feed
    p34 = TC.plan_case(base, 0.0034)["params"]
    assert TC.params_hash(p34) == TC.params_hash({k: v for k, v in p34.items() if k != "reinsertion_placement"})
    assert TC.params_hash(dict(p34, reinsertion_placement="lattice")) != TC.params_hash(p34)


def test_orifices_option_runs_only_known_orifices():
    r = subprocess.run([sys.executable, "-m", "drivers.thesis", "run", "beverloo_tube_diameter", "--groups",
                        "D5000_d600", "--orifices", "3.6", "--out", "/nonexistent/x"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "--orifices 3.6 mm: not an orifice of D5000_d600" in r.stderr and "3.7" in r.stderr
    r = subprocess.run([sys.executable, "-m", "drivers.thesis", "run", "--orifices", "x"], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 2 and "comma-separated list of numbers" in r.stderr


def test_a_carry_folder_asked_for_must_exist(tmp_path):
    """--carry naming a folder that is not there is refused (exit 2, the option and the value
    named), before anything runs or any map is rewritten."""
    docs = tmp_path / "docs"
    r = subprocess.run([sys.executable, "-m", "drivers.thesis", "map", "--carry", str(tmp_path / "nope"),
                        "--docs", str(docs)], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "--carry" in r.stderr and "nope" in r.stderr and "no such folder" in r.stderr
    assert not docs.exists()


# ----------------------------------------------------------------------------- verdicts
def test_value_verdict_uses_interval_and_quoted_precision():
    assert M.value_verdict(0.70, 0.04, 0.75, 0.005)["verdict"] == "not reproduced"
    assert M.value_verdict(0.71, 0.04, 0.75, 0.005)["verdict"] == "reproduced"      # 0.75 - 0.71 <= 0.045
    r = M.value_verdict(0.60, 0.02, 0.75, 0.005)
    assert r["difference"] == pytest.approx(-0.15)
    # an effect (ratio, null 1): an interval holding the thesis' 0.81 and 1 cannot tell them apart
    assert M.value_verdict(0.85, 0.16, 0.81, 0.005)["verdict"] == "reproduced"
    assert M.value_verdict(0.85, 0.16, 0.81, 0.005, null=1.0)["verdict"] == "not resolved"
    assert M.value_verdict(0.80, 0.10, 0.81, 0.005, null=1.0)["verdict"] == "reproduced"
    assert M.value_verdict(1.20, 0.14, 0.60, 0.005, null=1.0)["verdict"] == "not reproduced"
    assert M.range_verdict(2.3, 0.2, 1.0, 2.0)["verdict"] == "not reproduced"
    assert M.range_verdict(2.15, 0.2, 1.0, 2.0)["verdict"] == "reproduced"
    assert M.sign_verdict(0.5, 0.6, +1)["verdict"] == "not resolved"
    assert M.sign_verdict(-0.5, 0.4, +1)["verdict"] == "not reproduced"
    assert M.sign_verdict(0.5, 0.4, +1)["verdict"] == "reproduced"
    assert M.bracket_verdict([0.0066, 0.0072], 0.007, 0.0005)["verdict"] == "reproduced"
    assert M.bracket_verdict([0.0048, 0.0054], 0.007, 0.0005)["verdict"] == "not reproduced"


# ----------------------------------------------------------------------------- planted records
def _beverloo(Do, C, k, d, phi=0.6, rho=3934.06):
    return C * phi * rho * math.sqrt(G) * (Do - k * d) ** 2.5


def _record(group, Do, W, ci, d, D, phi=0.6, band=1.5, cpa=4e5, apc=3e-9, E=2e6, jan=None):
    run = dict(mass_flow_rate=W, mass_flow_rate_ci95=ci, mass_flow_rate_dof=19, particle_diameter=d, tube_diameter=D,
               density=3934.06, packing_fraction=phi, packing_fraction_ci95=0.002, shear_band_thickness_d=band,
               shear_band_thickness_d_ci95=0.05, gaussian=dict(r2=0.99),
               contacts=dict(contacts_per_area=cpa, contacts_per_area_ci95=0.01 * cpa, area_per_contact=apc,
                             area_per_contact_ci95=0.01 * apc), janssen=jan or {})
    return dict(group=group, orifice_diameter=Do, status="ok", run=run, young_modulus=E, friction_pp=0.8,
                friction_pw=0.5, seed=1, cost=dict(cpu_seconds=100.0, thesis_stiffness_cpu_seconds=100.0 * 195))


def _write(records_dir, recs):
    for r in recs:
        path = TC.record_path(str(records_dir), r["group"], r["orifice_diameter"])
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as fh:
            json.dump(r, fh)


def _planted_campaign(records_dir, C=0.6, k=1.5, rng=None):
    """D = 5 mm and 7.747 mm groups at C, k with 2 % noise, un-choked above 0.85 D (flow capped);
    friction groups with C falling linearly in mu_pw; band widening with W."""
    rng = rng or np.random.default_rng(4)
    recs = []
    d = 0.0006
    for name in ("D5000_d600", "D7747_d600"):
        g = TC.GROUPS[name]
        D = g.overrides["tube_diameter"]
        for Do in g.orifices:
            W = _beverloo(min(Do, 0.8 * D), C, k, d)
            phi = 0.6 if Do <= 0.85 * D else 0.5
            W = W * (1 + 0.01 * rng.standard_normal())
            recs.append(_record(name, Do, W, 0.02 * W, d, D, phi=phi, band=1.2 + 200 * W, cpa=5e5 - 2e7 * W))
    for base_name, D in (("D5000_d600", 0.005), ("D7747_d600", 0.007747)):
        for mu, Cmu in ((0.1, 0.8), (0.3, 0.7), (0.7, 0.5), (0.9, 0.4)):
            name = f"{base_name}_fpw{mu:g}"
            for Do in TC.GROUPS[name].orifices:
                W = _beverloo(Do, Cmu, k, d) * (1 + 0.005 * rng.standard_normal())
                recs.append(_record(name, Do, W, 0.02 * W, d, D))
    _write(records_dir, recs)
    return recs


def test_planted_beverloo_is_recovered_and_judged(tmp_path):
    _planted_campaign(tmp_path)
    res = M.compute(str(tmp_path))
    rows = {r["id"]: r for r in res["rows"]}
    c = rows["beverloo_Ck15_D7747_d600"]
    assert abs(c["value"] - 0.6) <= c["ci95"] + 0.01
    assert c["verdict"] == "not reproduced"                    # 0.6 against the thesis' 0.75
    assert rows["beverloo_k_D7747_d600"]["verdict"] in ("reproduced", "not reproduced")
    # un-choking: the capped points above 0.8 D are excluded, the bracket brackets 0.8 D
    br = rows["unchoking_D7747_d600"]["bracket"]
    assert br[0] <= 0.85 * 0.007747 and br[1] >= 0.8 * 0.007747
    # the friction sweep: C falls 0.8 -> 0.4 in the planted data, k held at the base's k
    for rid in ("C_ratio_fpw", "C_ratio_fpw_D7747_d600"):      # both tubes' sweeps
        ratio = rows[rid]
        assert abs(ratio["value"] - 0.5) <= ratio["ci95"] + 0.02, rid
        assert ratio["verdict"] == "not reproduced" or abs(0.5 - 0.69 / 1.15) <= ratio["ci95"] + 0.005
        assert "; 3 orifices; " in rows[rid.replace("ratio_fpw", "fpw0.1")]["note"]
        assert "weights:" in rows[rid.replace("ratio_fpw", "fpw0.1")]["note"]   # how the C fit weighed
    # the mu_pp sweep has no planted records: its rows say what they need
    assert rows["C_ratio_fpp_D7747_d600"]["verdict"] == "not run"
    assert "D7747_d600_fpp0.3" in rows["C_ratio_fpp_D7747_d600"]["note"]
    # the band widens with W (planted slope 200 d s/kg) and contacts fall (planted -2e7)
    assert rows["band_vs_W"]["verdict"] == "reproduced"
    assert rows["contacts_vs_W"]["verdict"] == "reproduced"
    # groups without records say so, with the command
    assert rows["beverloo_C_D10922_d600"]["verdict"] == "not run"
    assert "D10922_d600" in rows["beverloo_C_D10922_d600"]["note"]
    for r in res["rows"]:
        assert r["verdict"] in M.VERDICTS + M.CHECK_VERDICTS


def test_a_planted_zero_trend_is_not_called(tmp_path):
    rng = np.random.default_rng(11)
    recs = []
    g = TC.GROUPS["D7747_d600"]
    for Do in g.orifices:
        W = _beverloo(Do, 0.6, 1.5, 0.0006) * (1 + 0.01 * rng.standard_normal())
        recs.append(_record("D7747_d600", Do, W, 0.02 * W, 0.0006, 0.007747,
                            band=1.5 + 0.05 * rng.standard_normal()))
    _write(tmp_path, recs)
    rows = {r["id"]: r for r in M.compute(str(tmp_path))["rows"]}
    assert rows["band_vs_W"]["verdict"] == "not resolved"


# ----------------------------------------------------------------------------- the committed map
def test_committed_figure_map_comes_from_its_records():
    docs = os.path.join(ROOT, "docs", "thesis")
    with open(os.path.join(docs, "results.json")) as fh:
        stored = json.load(fh)
    text = open(os.path.join(docs, "README.md")).read()
    runall = open(os.path.join(ROOT, "run_all.sh")).read()
    assert re.search(r"^\s+thesis\)", runall, re.M), "run_all.sh has no 'thesis' mode"
    fresh = {r["id"]: r for r in M.compute(os.path.join(docs, "cases"))["rows"]}
    assert set(fresh) == {r["id"] for r in stored["rows"]}
    for r in stored["rows"]:
        fig = r["command"].split()[-1]
        assert r["command"] == f"./run_all.sh thesis {fig}" and fig in TC.FIGURES
        f = fresh[r["id"]]
        assert f["verdict"] == r["verdict"], r["id"]
        for key in ("value", "ci95"):
            if r.get(key) is not None:
                # at the precision the map prints (three significant figures): an ill-conditioned
                # fit's last digits depend on the CPU and its BLAS kernels (the 5 mm free fit's C,
                # C-k correlation 0.99, moved 2e-8 between two x86-64 machines)
                assert M._fmt(f[key]) == M._fmt(r[key]), (r["id"], key, f[key], r[key])
                assert M._fmt(r[key]) in text
        for path in r.get("files", []):
            assert os.path.exists(os.path.join(docs, "cases", path)), path
        assert r["quantity"] in text


#: a record's identity and set-up (which case it is, with which parameters): not measured, kept exact
RECORD_IDENTITY = ("group", "orifice_diameter", "params_hash", "friction_pp", "friction_pw", "young_modulus", "seed",
                   "plan", "feed", "git_commit", "status", "stop_reason", "stop_check")


def _perturbed(obj, rng, rel, keep=()):
    """``obj`` with every float multiplied by (1 +- rel), the sign at random (ints, integer-valued
    floats -- counts and degrees of freedom --, strings and the top-level keys ``keep`` kept)."""
    if isinstance(obj, float) and not obj.is_integer():
        return obj * (1.0 + rel * rng.choice((-1.0, 1.0)))
    if isinstance(obj, list):
        return [_perturbed(x, rng, rel) for x in obj]
    if isinstance(obj, dict):
        return {k: (v if k in keep else _perturbed(v, rng, rel)) for k, v in obj.items()}
    return obj


def test_map_prints_the_same_from_records_perturbed_at_1e_12(tmp_path):
    """The map's printed figures do not hang on the records' last bits: every measured float of
    every record (all but its identity and set-up, :data:`RECORD_IDENTITY`) moved by 1e-12
    (relative, random sign) gives the same map text."""
    src = os.path.join(ROOT, "docs", "thesis", "cases")
    rng = np.random.default_rng(20261224)
    for group in sorted(os.listdir(src)):
        os.makedirs(tmp_path / group)
        for name in sorted(os.listdir(os.path.join(src, group))):
            with open(os.path.join(src, group, name)) as fh:
                rec = json.load(fh)
            with open(tmp_path / group / name, "w") as fh:
                json.dump(_perturbed(rec, rng, 1e-12, RECORD_IDENTITY), fh)
    base = M.compute(src)
    moved = M.compute(str(tmp_path))
    assert M.markdown(moved, moved["plans"]) == M.markdown(base, base["plans"])


def test_every_disagreement_of_the_committed_map_carries_its_cause():
    """No row of the committed map is 'not reproduced' without a cause, and the map opens with the
    list of disagreements by kind; a definition (another datum, no Hertz area) is 'not comparable'."""
    with open(os.path.join(ROOT, "docs", "thesis", "results.json")) as fh:
        rows = json.load(fh)["rows"]
    text = open(os.path.join(ROOT, "docs", "thesis", "README.md")).read()
    assert "## Where the package and the thesis disagree" in text
    for r in rows:
        if r["verdict"] == "not reproduced":
            assert r.get("cause") and r.get("cause_kind") in ("genuine", "open"), r["id"]
        if r.get("cause_kind") == "definition":
            assert r["verdict"] == "not comparable" and r["verdict_measured"] == "not reproduced", r["id"]


def test_causes_are_composed_from_the_rows_they_cite():
    from drivers.thesis import causes as TC2
    rows = [dict(id="stiffness_mass_flow_rate", value=0.02, ci95=0.03, verdict="converged", quantity="W(E)"),
            dict(id="phi_mean", value=0.55, ci95=0.01, verdict="not reproduced", quantity="phi"),
            dict(id="beverloo_Ck15_D7747_d600", value=0.6, ci95=0.04, verdict="not reproduced", quantity="C"),
            dict(id="area_per_contact_D7747_d300", value=4e-13, ci95=1e-13, verdict="not reproduced",
                 thesis="1.1e-08", quantity="area", note="mean force per wall contact 1.6e-05-3.8e-05 N (wall ..."),
            dict(id="something_new", value=1.0, ci95=0.1, verdict="not reproduced", quantity="x")]
    summary = TC2.assign_causes(rows)
    by = {r["id"]: r for r in rows}
    c = by["beverloo_Ck15_D7747_d600"]["cause"]
    assert "+2 ± 3 %" in c and "phi = 0.44" in c and "thesis_setup_friction" in c      # 0.55 x 0.6 / 0.75
    assert by["area_per_contact_D7747_d300"]["verdict"] == "not comparable"
    assert "1.6e-05-3.8e-05 N" in by["area_per_contact_D7747_d300"]["cause"]
    assert by["something_new"]["cause_kind"] == "open" and by["something_new"]["cause"] == "no factor examined yet"
    assert [s["kind"] for s in summary] == ["open", "definition"]
    # the Hertz force of an area is the inverse of the area of a force (eqs. 5-6)
    F, R, E, nu = 2e-3, 3e-4, 75.8e9, 0.235
    a = (3 * F * R / (4 * E / (2 * (1 - nu ** 2)))) ** (1 / 3)
    assert TC2.hertz_force(math.pi * a * a, 2 * R) == pytest.approx(F, rel=1e-9)


def test_beverloo_c_is_genuine_only_when_the_setup_cannot_lift_it_to_the_thesis():
    """Beverloo's C (0.60 +- 0.04) against 0.75: 'open' until the thesis' set-up at the same
    friction is measured; 'genuine' when even the upper end of the set-up's W ratio times C's
    upper end stays below 0.745, 'open' when it reaches 0.75."""
    from drivers.thesis import causes as TC2

    def kind(ratio=None, h=0.05):
        rows = [dict(id="beverloo_Ck15_D7747_d600", value=0.6, ci95=0.04, verdict="not reproduced", quantity="C")]
        if ratio is not None:
            rows.append(dict(id="W_setup_over_short_tube", value=ratio, ci95=h, verdict="not distinguishable",
                             quantity="W ratio"))
        TC2.assign_causes(rows)
        return rows[0]["cause_kind"], rows[0]["cause"]
    assert kind()[0] == "open"
    k, text = kind(1.02)                   # (1.07) x (0.64) = 0.685 < 0.745
    assert k == "genuine" and "C at most 0.685" in text and "below the thesis' 0.75" in text
    k, text = kind(1.12)                   # (1.17) x (0.64) = 0.749: reaches 0.745
    assert k == "open" and "which reaches the thesis' 0.75 (its lower end 0.745)" in text


# ----------------------------------------------------------------------------- a tiny real group
def test_tiny_group_runs_records_and_resumes(tmp_path):
    out = tmp_path / "thesis"
    cmd = [sys.executable, "-m", "drivers.thesis", "run", "friction_pp", "--scale", "tiny",
           "--groups", "D5000_d600_fpp0.3", "--out", str(out), "--jobs", "2"]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    docs = out / "docs"
    recs = M.load_records(str(docs / "cases"))["D5000_d600_fpp0.3"]
    assert [x["orifice_diameter"] for x in recs] == TC.TINY_ORIFICES
    for x in recs:
        assert x["status"] == "ok" and x["friction_pp"] == 0.3
        assert x["run"]["mass_flow_rate"] > 0 and x["run"]["mass_flow_rate_ci95"] > 0
        assert x["cost"]["cpu_seconds"] > 0 and x["cost"]["max_overlap_fraction"] < 0.05
        assert x["params_hash"] == TC.params_hash(TC.plan_case(TC.GROUPS["D5000_d600_fpp0.3"], x["orifice_diameter"],
                                                             "tiny")["params"])
    assert (docs / "README.md").exists() and (docs / "results.json").exists()
    # each record is stored as its job ends, before the campaign's closing status (a driver
    # stopped later keeps the cases that finished), and once
    lines = r.stdout.splitlines()
    rec_lines = [i for i, l in enumerate(lines) if re.match(r"\[thesis\] D5000_d600_fpp0\.3 orifice_\S+: ok", l)]
    end_line = next(i for i, l in enumerate(lines) if re.search(r"\[campaign\] \d+ of \d+ case\(s\) ok", l))
    assert len(rec_lines) == len(TC.TINY_ORIFICES) and max(rec_lines) < end_line, r.stdout[-3000:]
    # a second run finds every record and runs nothing
    r2 = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    assert r2.returncode == 0 and "every case has a stored record" in r2.stdout


# ----------------------------------------------------------------------------- interval coverage
def _recs_with(values, path=("packing_fraction",)):
    out = []
    for i, v in enumerate(values):
        run = {}
        run[path[-1]] = float(v)
        out.append(dict(group="g", orifice_diameter=0.001 * (i + 1), status="ok", _file=f"g/{i}.json",
                        run=dict(run, mass_flow_rate=1e-3)))
    return out


@pytest.mark.parametrize("n", [3, 5, 8])
def test_run_mean_interval_covers_the_planted_mean(n):
    """The mean over runs (t_{0.975, n-1} s / sqrt(n), tubeflow.core.stats.mean_ci95, also the wall
    slip's interval over 8 runs) and the difference of two such means (half-widths combined in
    quadrature): coverage on planted normal runs with a known answer."""
    rng = np.random.default_rng(7 + n)
    reps, hit, hit_d = 1000, 0, 0
    for _ in range(reps):
        a = M.run_means(_recs_with(0.60 + 0.01 * rng.standard_normal(n)), ("packing_fraction",))
        b = M.run_means(_recs_with(0.58 + 0.02 * rng.standard_normal(n)), ("packing_fraction",))
        hit += abs(a["value"] - 0.60) <= a["ci95"]
        d, h = M.difference_ci95(a["value"], a["ci95"], b["value"], b["ci95"])
        hit_d += abs(d - 0.02) <= h
    assert 0.93 <= hit / reps <= 0.97
    assert hit_d / reps >= 0.94          # quadrature of two t half-widths: conservative, never liberal


def test_ratio_interval_of_two_fitted_constants_covers():
    """C(hi) / C(lo) with the delta-method half-width the map uses (friction sweeps, area ratio)."""
    rng = np.random.default_rng(3)
    reps, hit = 2000, 0
    for _ in range(reps):
        c_lo, c_hi = 0.9 + 0.03 * rng.standard_normal(), 0.6 + 0.03 * rng.standard_normal()
        ratio, h = M.ratio_ci95(c_hi, 1.96 * 0.03, c_lo, 1.96 * 0.03)
        hit += abs(ratio - 0.6 / 0.9) <= h
    assert 0.93 <= hit / reps <= 0.97


def _paired_recs(group, orifices, W, rel, dof, rng, phi=0.6):
    """One group's runs: W with relative noise ``rel`` and a t interval on ``dof`` dof."""
    out = []
    for o, w in zip(orifices, W):
        s_hat = rel * math.sqrt(rng.chisquare(dof) / dof)
        w_hat = w * (1 + rel * rng.standard_normal())
        out.append(dict(group=group, orifice_diameter=o, status="ok", _file=f"{group}/{o}.json",
                        run=dict(mass_flow_rate=w_hat, mass_flow_rate_ci95=t975(dof) * s_hat * w_hat,
                                 mass_flow_rate_dof=dof, packing_fraction=phi * (1 + 0.002 * rng.standard_normal()),
                                 packing_fraction_ci95=1.96 * 0.002 * phi)))
    return out


def _paired_coverage(reps, orifice_sd, fill_sd, fill_term, n=3, seed=1):
    """Coverage of paired_c_ratio for a planted C ratio 0.6: each orifice's ratio scattered by
    ``orifice_sd`` (log), each group shifted by its fill (``fill_sd``), the fill sd estimated
    from 2 x 3 planted fills (4 dof) when ``fill_term``; runs +-1.5 % on 8 dof."""
    rng = np.random.default_rng(seed)
    orifices = [0.0027, 0.003, 0.0034, 0.0038, 0.0042][:n]
    hit = 0
    for _ in range(reps):
        w_b = np.array([1.0, 1.3, 1.8, 2.2, 2.6][:n]) * 1e-3
        w_a = w_b * np.exp(math.log(0.6) + orifice_sd * rng.standard_normal(n)) * math.exp(fill_sd * rng.standard_normal())
        w_b = w_b * math.exp(fill_sd * rng.standard_normal())
        kw = {}
        if fill_term:
            fills = fill_sd * rng.standard_normal((2, 3))
            s2 = float(np.sum((fills - fills.mean(axis=1, keepdims=True)) ** 2) / 4) + 0.015 ** 2
            kw = dict(fill_sd_rel=math.sqrt(s2), fill_dof=4)
        r = M.paired_c_ratio(_paired_recs("a", orifices, w_a, 0.015, 8, rng),
                             _paired_recs("b", orifices, w_b, 0.015, 8, rng), **kw)
        hit += abs(r["value"] - 0.6) <= r["ci95"]
    return hit / reps


def test_paired_ratio_covers_equal_and_orifice_dependent_effects():
    """The friction sweeps' C ratio, paired per orifice: coverage of the planted ratio when the
    friction effect is the same at every orifice and when it differs between orifices (5 %)."""
    assert _paired_coverage(1000, 0.0, 0.0, False) >= 0.95
    assert _paired_coverage(1000, 0.05, 0.0, False, n=3) >= 0.94
    assert _paired_coverage(1000, 0.05, 0.0, False, n=5, seed=2) >= 0.92


def test_paired_ratio_needs_the_fill_term_when_groups_are_separate_fills():
    """A fill offset shared by a group's orifices is invisible between orifices: without the fill
    term the interval under-covers (planted 3 % fill sd), with it the coverage holds."""
    assert _paired_coverage(1000, 0.0, 0.03, False) < 0.90
    assert _paired_coverage(1000, 0.0, 0.03, True) >= 0.95
    assert _paired_coverage(1000, 0.05, 0.03, True, seed=3) >= 0.95


def test_paired_ratio_leaves_out_dilute_runs_and_needs_two_orifices():
    rng = np.random.default_rng(5)
    a = _paired_recs("a", [0.0027, 0.003, 0.0034], [1e-3, 1.2e-3, 1.5e-3], 0.015, 8, rng)
    b = _paired_recs("b", [0.0027, 0.003, 0.0034], [1e-3, 1.2e-3, 1.5e-3], 0.015, 8, rng)
    a[1]["run"]["packing_fraction"] = 0.45
    r = M.paired_c_ratio(a, b, dense_packing_fraction=0.6)
    assert r["n"] == 2 and [p["orifice_diameter"] for p in r["per_orifice"]] == [0.0027, 0.0034]
    assert not M.paired_c_ratio(a[:1], b)["available"]


def _eq1_recs(rng, fill_sd, bend=0.0):
    """Eq. 1 runs (C 0.6, k 1.5, d 600 um) at 8 orifices: run noise 1.5 % on 8 dof, a fill offset
    of ``fill_sd`` per run, and optionally a bend (W x (1 + bend) above 4.5 mm)."""
    from postproc.beverloo import beverloo_mass_flow_rate
    Do = np.linspace(0.0024, 0.0066, 8)
    W = beverloo_mass_flow_rate(Do, 0.6, 1.5, 0.6 * 3934.06, 600e-6, 9.81) * (1 + bend * (Do > 0.0045))
    W = W * np.exp(fill_sd * rng.standard_normal(Do.size))
    recs = _paired_recs("g", list(Do), W, 0.015, 8, rng)
    for r in recs:
        r["run"]["particle_diameter"] = 600e-6
    return recs, list(Do)


def test_eq1_shape_test_rejects_five_percent_of_true_eq1_data_and_catches_a_bend():
    rng = np.random.default_rng(11)
    reps = 300
    rejected = sum(M.eq1_shape_test(*_eq1_recs(rng, 0.025), 0.6 * 3934.06, fill_sd_rel=0.025)["p"] < 0.05
                   for _ in range(reps))
    assert 0.02 * reps <= rejected <= 0.09 * reps
    # without the fill term the same data are rejected far too often: the term is needed
    rng = np.random.default_rng(12)
    naive = sum(M.eq1_shape_test(*_eq1_recs(rng, 0.025), 0.6 * 3934.06)["p"] < 0.05 for _ in range(100))
    assert naive > 30
    rng = np.random.default_rng(13)
    caught = sum(M.eq1_shape_test(*_eq1_recs(rng, 0.025, bend=0.25), 0.6 * 3934.06, fill_sd_rel=0.025)["p"] < 0.05
                 for _ in range(100))
    assert caught >= 80


def test_flow_rate_ratio_of_one_orifice_covers():
    """The tube-length check: W_a / W_b paired at one orifice (by_packing=False), the two runs'
    intervals only (no fill term, none planted): coverage of a planted 1.1 over 1000 pairs."""
    rng = np.random.default_rng(31)
    hit = 0
    for _ in range(1000):
        a = _paired_recs("a", [0.0036], [1.1e-3], 0.015, 8, rng, phi=0.55)
        b = _paired_recs("b", [0.0036], [1.0e-3], 0.015, 8, rng, phi=0.60)
        r = M.paired_c_ratio(a, b, by_packing=False, min_orifices=1)
        hit += abs(r["value"] - 1.1) <= r["ci95"]
    assert 0.93 <= hit / 1000 <= 0.985
    assert not M.paired_c_ratio(a, b, by_packing=False)["available"]  # two orifices by default


def _setup_records(rng, C_by_mu, short_rel=0.9, level_change=(0.02, -0.03), orifices=TC.THESIS_SETUP_ORIFICES):
    """The thesis' set-up at one orifice (4.2 mm) per wall friction, C planted per friction, 2 %
    noise at a stated 2 % half-width; the short tube's runs at ``short_rel`` x its W; each
    set-up run's flow rate against the funnel's inventory changes by ``level_change``."""
    d, D = 0.0006, 0.007747
    recs = []
    for (mu, C), change in zip(C_by_mu.items(), level_change):
        for Do in orifices:
            W = _beverloo(Do, C, 1.5, d) * (1 + 0.01 * rng.standard_normal())
            r = _record(f"{TC.THESIS_SETUP_BASE}_fpw{mu:g}", Do, W, 0.02 * W, d, D)
            r["run"]["flow_rate_vs_level"] = dict(available=True, relative_change=change, relative_change_ci95=0.04,
                                                  dof=8)
            recs.append(r)
        for Do in TC.FRICTION_SWEEPS["7.747 mm"][1]:
            W = _beverloo(Do, C, 1.5, d)
            recs.append(_record(f"D7747_d600_fpw{mu:g}", Do, short_rel * W, 0.02 * W, d, D))
    return recs


def test_setup_rows_recover_planted_constants_falls_and_the_setups_effect(tmp_path):
    """C at k = 1.5 from one orifice per friction, the fall paired at that orifice, the set-up's
    effect on W against the short tube, and the flow rate against the funnel's level."""
    _write(tmp_path, _setup_records(np.random.default_rng(5), {0.1: 1.0, 0.9: 0.6}, short_rel=0.7))
    rows = {r["id"]: r for r in M.compute(str(tmp_path))["rows"]}
    lo, hi = rows["C_fpw0.1_D7747_d600_F75"], rows["C_fpw0.9_D7747_d600_F75"]
    assert abs(lo["value"] - 1.0) <= lo["ci95"] + 0.01 and abs(hi["value"] - 0.6) <= hi["ci95"] + 0.01
    assert lo["verdict"] == "not reproduced" and hi["verdict"] == "not reproduced"   # thesis 1.15, 0.69
    assert "k = 1.5" in lo["note"] and f"{len(TC.THESIS_SETUP_ORIFICES)} orifices" in lo["note"]
    fall = rows["C_ratio_fpw_D7747_d600_F75"]
    assert abs(fall["value"] - 0.6) <= fall["ci95"] + 0.01 and fall["verdict"] == "reproduced"   # thesis 0.60
    for mu in ("0.1", "0.9"):
        w = rows[f"W_setup_over_short_tube_fpw{mu}"]
        # the between-orifice rule's t at n - 1 dof (4.3 at three orifices) makes it wide, still decisive here
        assert abs(w["value"] - 1 / 0.7) <= w["ci95"] and w["verdict"] == "distinguishable"
    assert rows["W_setup_over_short_tube"]["verdict"] == "not run"            # no base set-up records
    assert rows["C_ratio_fpp_D7747_d600_F75"]["verdict"] == "not run"
    b = rows["batch_constant"]
    assert b["value"] == pytest.approx(-0.005, abs=1e-9) and b["verdict"] == "reproduced"   # |change| < 10 %
    # one orifice of the set-up's: the same rows, at most 'not resolved' (a partial group)
    _write(tmp_path / "one", _setup_records(np.random.default_rng(5), {0.1: 1.0, 0.9: 0.6},
                                            orifices=TC.THESIS_SETUP_ORIFICES[:1]))
    rows = {r["id"]: r for r in M.compute(str(tmp_path / "one"))["rows"]}
    fall = rows["C_ratio_fpw_D7747_d600_F75"]
    assert abs(fall["value"] - 0.6) <= fall["ci95"] + 0.01 and fall["verdict"] == "not resolved"
    assert "partial" in fall["note"] and "1 orifices" in rows["C_fpw0.1_D7747_d600_F75"]["note"]
    assert rows["batch_constant"]["verdict"] == "reproduced"      # each run answers it by itself


def test_one_run_c_interval_covers_a_planted_constant():
    """C from one orifice (:func:`drivers.thesis.figure_map.c_at_k` with ``min_points=1``): W and phi
    planted with errors of their stated half-widths (t, 8 dof); coverage of C over 2000 runs."""
    rng = np.random.default_rng(12)
    d, D, Do, hits = 0.0006, 0.007747, 0.0042, 0
    for i in range(2000):
        phi = 0.58 * (1 + 0.01 / 2.306 * rng.standard_t(8))
        W = _beverloo(Do, 0.7, 1.5, d, phi=0.58) * (1 + 0.03 / 2.306 * rng.standard_t(8))
        r = _record("g", Do, W, 0.03 * W, d, D, phi=phi)
        r["run"]["packing_fraction_ci95"], r["_file"] = 0.01 * phi, f"r{i}"
        c = M.c_at_k([r], 1.5, min_points=1)
        hits += abs(c["C"] - 0.7) <= c["C_ci95"]
    assert 0.93 <= hits / 2000 <= 0.975
    assert not M.c_at_k([r], 1.5)["available"]            # two orifices by default


def test_rows_from_a_partial_group_are_at_most_not_resolved():
    g = "D10922_d600"
    done = TC.GROUPS[g].orifices[-4:]
    recs = {g: [dict(group=g, orifice_diameter=o, status="ok", _file=f"{g}/o{o}.json",
                     run=dict(mass_flow_rate=1e-3)) for o in done],
            "D7747_d600": [dict(group="D7747_d600", orifice_diameter=o, status="ok", _file=f"D7747_d600/o{o}.json",
                                run=dict(mass_flow_rate=1e-3)) for o in TC.GROUPS["D7747_d600"].orifices]}
    rows = [dict(id="a", verdict="reproduced", files=[f"{g}/o{done[0]}.json"], note="x"),
            dict(id="b", verdict="not reproduced", files=["D7747_d600/o0.0024.json"]),
            dict(id="c", verdict="not run")]
    M.mark_partial_groups(rows, recs)
    assert rows[0]["verdict"] == "not resolved" and "4 of 10 orifices" in rows[0]["note"]
    assert rows[1]["verdict"] == "not reproduced" and "partial" not in (rows[1].get("note") or "")
    assert rows[2]["verdict"] == "not run"
    # a clogged case is finished: with the other six recorded the group is whole, the note says so
    recs[g] += [dict(group=g, orifice_diameter=o, status="clogged", _file=f"{g}/o{o}.json", run=dict(mass_flow_rate=None))
                for o in TC.GROUPS[g].orifices[:-5]]
    recs[g].append(dict(group=g, orifice_diameter=TC.GROUPS[g].orifices[-5], status="ok", _file="x",
                        run=dict(mass_flow_rate=1e-3)))
    rows = [dict(id="a", verdict="reproduced", files=[f"{g}/o{done[0]}.json"])]
    M.mark_partial_groups(rows, recs)
    jam = ", ".join(f"{o * 1e3:g}" for o in TC.GROUPS[g].orifices[:-5])
    assert rows[0]["verdict"] == "reproduced" and rows[0]["note"] == f"{g}: {jam} mm clogged (no steady flow, not in the fits)"
    recs[g] = [r for r in recs[g] if r["status"] != "clogged" or r["orifice_diameter"] != TC.GROUPS[g].orifices[0]]
    rows = [dict(id="a", verdict="reproduced", files=[f"{g}/o{done[0]}.json"])]
    M.mark_partial_groups(rows, recs)
    assert rows[0]["verdict"] == "not resolved" and "9 of 10 orifices" in rows[0]["note"]


def test_janssen_rows_take_the_free_surface_datum_only_when_every_run_has_it(tmp_path):
    """Two 75 mm runs whose bed sank 4 mm into the tube: one saturation depth row per run, 3 lambda
    of eq. 24 from the free surface, and mu_eff's change with W from the same fits; if one run
    lacks the free-surface fit (a full tube), the rows fall back to the tube-top fits."""
    d, D, L = 0.0006, 0.007747, 0.075

    def jan(lam_top, mu_top, lam_fs, mu_fs, fs=True):
        j = dict(saturation_length=lam_top, saturation_length_ci95=0.0004, mu_eff=mu_top, mu_eff_ci95=0.005)
        if fs:
            j.update(free_surface_height=L - 0.004, free_surface_saturation_length=lam_fs,
                     free_surface_saturation_length_ci95=0.0003, free_surface_mu_eff=mu_fs, free_surface_mu_eff_ci95=0.005)
        return j

    def campaign(folder, fs_second):
        recs = [_record("D7747_d600_L75", 0.0036, 1.4e-3, 4e-5, d, D, jan=jan(0.008, 0.24, 0.006, 0.25)),
                _record("D7747_d600_L75", 0.0054, 5.6e-3, 1.6e-4, d, D, jan=jan(0.009, 0.26, 0.0064, 0.30, fs_second))]
        for r in recs:
            r["run"]["tube_length"] = L
        _write(folder, recs)
        return {r["id"]: r for r in M.compute(str(folder))["rows"]}

    rows = campaign(tmp_path / "a", True)
    lo, hi, mu = rows["janssen_saturation_3.6mm"], rows["janssen_saturation_5.4mm"], rows["mu_eff_vs_W"]
    assert lo["value"] == pytest.approx(3 * 0.006) and hi["value"] == pytest.approx(3 * 0.0064)
    assert lo["ci95"] == pytest.approx(3 * 0.0003) and "free surface (4.0 mm below" in lo["note"]
    # 18 +- 0.9 mm against 30 +- 5 mm, but from the free surface, not the thesis' tube inlet
    assert lo["verdict"] == "not comparable" and lo["verdict_measured"] == "not reproduced"
    assert lo["cause_kind"] == "definition" and "tube inlet" in lo["cause"] and "janssen_inlet_depth_3.6mm" in lo["cause"]
    assert mu["value"] == pytest.approx(0.05) and mu["verdict"] == "reproduced" and "free surface" in mu["note"]
    rows = campaign(tmp_path / "b", False)
    lo, hi, mu = rows["janssen_saturation_3.6mm"], rows["janssen_saturation_5.4mm"], rows["mu_eff_vs_W"]
    assert lo["value"] == pytest.approx(3 * 0.008) and hi["value"] == pytest.approx(3 * 0.009)
    assert "the tube top" in lo["note"] and "the tube top" in mu["note"]
    assert mu["value"] == pytest.approx(0.02)


def test_a_resume_that_lost_its_cpu_seconds_is_costed_by_its_wall_time():
    """Summaries say whether their CPU seconds span every process of a resumed run; a summary
    from before that (no flag) is judged by CPU < 30 % of the wall time on one thread."""
    assert T.resumed_without_cpu(dict(cpu_seconds_complete=False, cpu_seconds=10.0, wall_seconds=100.0))
    assert not T.resumed_without_cpu(dict(cpu_seconds_complete=True, cpu_seconds=10.0, wall_seconds=100.0))
    assert T.resumed_without_cpu(dict(cpu_seconds=223.0, wall_seconds=2295.0, threads=1))     # the 10.922 mm 5.0 mm case
    assert not T.resumed_without_cpu(dict(cpu_seconds=100.0, wall_seconds=220.0, threads=1))  # four jobs on two cores
    assert not T.resumed_without_cpu(dict(cpu_seconds=100.0, wall_seconds=400.0, threads=4))


def test_cost_calibration_reports_the_measured_to_planned_ratio():
    recs = {"A": [dict(group="A", orifice_diameter=0.003, cost=dict(cpu_seconds=x * 100.0), plan=dict(cpu_seconds_estimate=100.0))
                  for x in (0.2, 0.3, 0.4, 0.5, 0.6)],
            "B": [dict(group="B", orifice_diameter=0.005, cost=dict(cpu_seconds=50.0, cpu_seconds_source="estimated: resumed"),
                       plan=dict(cpu_seconds_estimate=100.0)), dict(group="B", orifice_diameter=0.006, cost={}, plan={})]}
    cal = COST.cost_calibration(recs)
    assert cal["n"] == 6 and cal["median"] == pytest.approx(0.45) and cal["q25"] < cal["median"] < cal["q75"]
    assert cal["wall_costed"] == 1 and cal["wall_costed_files"] == ["B 5 mm"]
    assert COST.cost_calibration({"A": [dict(cost={}, plan={})]}) is None
    # what is still to run: a group with records at its own median ratio, one without at everyone's
    assert cal["group_median"] == {"A": pytest.approx(0.4), "B": pytest.approx(0.5)}
    total, used = COST.calibrated_estimate({"A": 10.0, "C": 4.0, "B": 0.0}, cal)
    assert used == {"A": pytest.approx(0.4), "C": pytest.approx(0.45)}
    assert total == pytest.approx(10.0 * 0.4 + 4.0 * 0.45)
    # against the current planner (replan): its estimate replaces the stored one, which stays the fallback
    cal2 = COST.cost_calibration(recs, replan=lambda g, o: 200.0 if g == "A" else None)
    assert cal2["group_median"] == {"A": pytest.approx(0.2), "B": pytest.approx(0.5)}


def test_cost_section_totals_like_for_like_and_says_when_nothing_is_left():
    """The cost section's total line: the measured CPU-h with the same runs at 75.8 GPa (sum of
    the groups' columns, and their ratio); "still to run" with its estimate while a planned case
    lacks a record, "nothing is left to run" (no estimate of zero) once every case has one."""
    recs = {"D5000_d600": [dict(group="D5000_d600", orifice_diameter=0.003,
                                cost=dict(cpu_seconds=3600.0), plan=dict(cpu_seconds_estimate=7200.0))]}
    groups = {"D5000_d600": dict(n_records=1, n_ok=1, cpu_seconds=3600.0, thesis_stiffness_cpu_seconds=720000.0),
              "D7747_d600": dict(n_records=1, n_ok=1, cpu_seconds=7200.0, thesis_stiffness_cpu_seconds=1080000.0)}
    done = COST.cost_section(dict(groups=groups, planned_hours={}, records=recs), [])
    total = [ln for ln in done if ln.startswith("Total measured")]
    assert len(total) == 1
    assert "Total measured: 3.00 CPU-h (the same runs at 75.8 GPa: 500 CPU-h (167 x))" in total[0]
    assert "nothing is left to run" in total[0] and "still to run" not in total[0]
    assert "cost a median 0.50 (quartiles 0.50-0.50)" in total[0]
    busy = COST.cost_section(dict(groups=groups, planned_hours={"D7747_d600": 4.0}, records=recs), [])
    line = [ln for ln in busy if ln.startswith("Total measured")][0]
    assert "still to run: 4.0 CPU-h" in line and "≈ 2.0 CPU-h (2.0-2.0)" in line
    assert "nothing is left" not in line


def test_expected_discharge_time_counts_the_minimum_time_from_the_warm_up():
    """The planner's expected stop (drivers.thesis.cases.expected_discharge_time) follows the scene:
    min_discharge_time is a minimum *window* (StoppingRule's t_open is the warm-up's end), the
    window is at least min_window_turnovers, the budget caps it."""
    p = dict(warmup_time=0.0, warmup_turnovers=0.5, min_window_turnovers=1.0, min_discharge_time=0.5)
    assert TC.expected_discharge_time(p, 0.2, 5.0) == pytest.approx(0.1 + 0.5)       # min_discharge_time binds
    assert TC.expected_discharge_time(p, 1.0, 5.0) == pytest.approx(0.5 + 1.0)       # the turnovers bind
    assert TC.expected_discharge_time(dict(p, warmup_time=0.3), 0.2, 5.0) == pytest.approx(0.3 + 0.5)
    assert TC.expected_discharge_time(p, 1.0, 1.2) == pytest.approx(1.2)             # the budget caps it
    # the scene's own rule on the same numbers: no stop before t_open + min_time
    from tubeflow.core.flowrate import StoppingRule
    rule = StoppingRule(0.5, min_time=0.5, min_crossings=1)
    times = list(np.sort(np.random.default_rng(1).uniform(0.0, 0.69, 700)))    # a steady stream, +-50 % target
    assert not rule.check(times, 1e-6, 0.2, 0.69)[0]     # 0.49 s after the warm-up: too early at any precision
    assert rule.check(times, 1e-6, 0.1, 0.69)[0]         # 0.59 s after it: stops


def test_hertz_area_check_round_trips_a_planted_hertz_contact():
    """A record whose wall contacts are Hertz contacts (eqs. 5-6) at the force wall stress /
    contacts per area: measured / Hertz = 1; the force the thesis' area needs at 75.8 GPa, put
    back into Hertz, gives that area; the E* it needs at the bed's force gives it too."""
    from tubeflow.core.hertz_theory import effective_modulus
    d, E, nu = 0.0006, 2e6, 0.235
    sigma, n_c = 120.0, 1.6e6
    F, R = sigma / n_c, d / 2
    e_star = effective_modulus(E, nu, E, nu)
    area = math.pi * (3 * F * R / (4 * e_star)) ** (2 / 3)
    rec = _record("D7747_d600", 0.0036, 1.4e-3, 4e-5, d, 0.007747, E=E)
    rec["run"]["contacts"].update(contacts_per_area=n_c, area_per_contact=area)
    rec["profiles"] = dict(walls=dict(normal_stress=[5.0, sigma, sigma, sigma], used_in_fit=[False, True, True, True]))
    h = M.hertz_area_check(rec, 2.01e-8)
    assert h["force"] == pytest.approx(F) and h["measured_over_hertz"] == pytest.approx(1.0)
    e_t = effective_modulus(75.8e9, nu)
    assert math.pi * (3 * h["thesis_area_force"] * R / (4 * e_t)) ** (2 / 3) == pytest.approx(2.01e-8)
    assert math.pi * (3 * F * R / (4 * h["thesis_area_modulus"])) ** (2 / 3) == pytest.approx(2.01e-8)
    assert h["hertz_area_thesis"] == pytest.approx(area * (e_star / e_t) ** (2 / 3))
    assert "Hertz check over 1 runs" in M.hertz_area_note([rec], 2.01e-8)


def test_particle_sizes_are_compared_at_a_common_flow_rate(tmp_path):
    """Contacts per area planted linear in W, 5e4 m^-2 more for 300 um than for 600 um at every
    W. The 300 um runs reach higher flow rates on average, so the plain run means give the wrong
    sign (+); the comparison at one W inside both ranges recovers -5e4 within its interval."""
    rng = np.random.default_rng(3)
    recs = []
    for name, d, offset in (("D7747_d600", 0.0006, 0.0), ("D7747_d300", 0.0003, 5e4)):
        for Do in TC.GROUPS[name].orifices:
            W = _beverloo(Do, 0.6, 1.5, d) * (1 + 0.01 * rng.standard_normal())
            cpa = 5e6 + offset - 2e8 * W
            cpa *= 1 + 0.002 * rng.standard_normal()
            recs.append(_record(name, Do, W, 0.02 * W, d, 0.007747, cpa=cpa))
    _write(tmp_path, recs)
    means = {n: np.mean([r["run"]["contacts"]["contacts_per_area"] for r in recs if r["group"] == n])
             for n in ("D7747_d600", "D7747_d300")}
    assert means["D7747_d600"] - means["D7747_d300"] > 0          # the naive comparison is fooled
    row = {r["id"]: r for r in M.compute(str(tmp_path))["rows"]}["contacts_vs_d"]
    assert abs(row["value"] - (-5e4)) <= row["ci95"] and row["verdict"] == "reproduced", row
    assert "at W = " in row["note"]


def test_packing_by_particle_size_row_at_common_flow_rate(tmp_path):
    """phi planted 3 % lower for 600 um than for 300 um at every W (falling with W in both):
    the row recovers -0.03 within its interval and reproduces the thesis' ~3 %."""
    rng = np.random.default_rng(5)
    recs = []
    for name, d, phi0 in (("D7747_d600", 0.0006, 0.6 * 0.97), ("D7747_d300", 0.0003, 0.6)):
        for Do in TC.GROUPS[name].orifices:
            W = _beverloo(Do, 0.6, 1.5, d)
            phi = phi0 * (1 - 2.0 * W) * (1 + 0.001 * rng.standard_normal())
            recs.append(_record(name, Do, W * (1 + 0.01 * rng.standard_normal()), 0.02 * W, d, 0.007747, phi=phi))
    _write(tmp_path, recs)
    row = {r["id"]: r for r in M.compute(str(tmp_path))["rows"]}["packing_vs_d"]
    assert abs(row["value"] - (-0.03)) <= row["ci95"] and row["ci95"] < 0.01, row
    assert row["verdict"] == "reproduced"


def test_contact_area_and_inertial_number_trend_rows(tmp_path):
    """Planted: area per contact rising with W, the total contact area per wall area falling,
    mu_eff rising with I: the three rows reproduce the thesis' signs; flat planted data give
    'not resolved' (the noise does not make the trend)."""
    def campaign(folder, slope_scale, seed):
        rng = np.random.default_rng(seed)
        recs = []
        for Do in TC.GROUPS["D7747_d600"].orifices:
            W = _beverloo(Do, 0.6, 1.5, 0.0006)
            r = _record("D7747_d600", Do, W * (1 + 0.01 * rng.standard_normal()), 0.02 * W, 0.0006, 0.007747)
            c = r["run"]["contacts"]
            c.update(area_per_contact=1.4e-9 * (1 + slope_scale * 50 * W + 0.01 * rng.standard_normal()),
                     contact_area_fraction=0.0024 * (1 - slope_scale * 20 * W + 0.01 * rng.standard_normal()),
                     contact_area_fraction_ci95=0.0024 * 0.02)
            c["area_per_contact_ci95"] = 0.02 * c["area_per_contact"]
            inertial = 2.0 * W
            r["run"].update(inertial_number=inertial, inertial_number_ci95=0.1 * inertial,
                            mu_eff=0.2 + slope_scale * 0.8 * inertial + 0.005 * rng.standard_normal(), mu_eff_ci95=0.01)
            recs.append(r)
        _write(folder, recs)
        return {r["id"]: r for r in M.compute(str(folder))["rows"]}

    rows = campaign(tmp_path / "trend", 1.0, 8)
    for rid in ("area_per_contact_vs_W", "contact_area_vs_W", "mu_eff_vs_I"):
        assert rows[rid]["verdict"] == "reproduced", rows[rid]
    assert "attenuate" in rows["mu_eff_vs_I"]["note"]
    flat = campaign(tmp_path / "flat", 0.0, 9)
    for rid in ("area_per_contact_vs_W", "contact_area_vs_W", "mu_eff_vs_I"):
        assert flat[rid]["verdict"] == "not resolved", flat[rid]


def test_wall_slip_row(tmp_path):
    """Planted slip ratio 0.4 +- noise over the choked runs: reproduced, mean within its interval;
    zero slip: not resolved."""
    for folder, ratio, want in (("slip", 0.4, "reproduced"), ("noslip", 0.0, "not resolved")):
        rng = np.random.default_rng(12)
        recs = []
        for Do in TC.GROUPS["D7747_d600"].orifices:
            W = _beverloo(Do, 0.6, 1.5, 0.0006)
            r = _record("D7747_d600", Do, W, 0.02 * W, 0.0006, 0.007747)
            r["run"]["velocity"] = dict(centre_velocity=0.03, slip_velocity=0.03 * (ratio + 0.05 * rng.standard_normal()))
            recs.append(r)
        _write(tmp_path / folder, recs)
        row = {r["id"]: r for r in M.compute(str(tmp_path / folder))["rows"]}["wall_slip"]
        assert row["verdict"] == want and abs(row["value"] - ratio) <= row["ci95"], row


def test_wall_shear_row_judges_a_small_and_a_large_change():
    """Two 75 mm runs: a 3 % change of the saturated wall shear stress is 'little dependence'
    (reproduced), a 40 % change is not."""
    import tempfile
    for change, want in ((0.03, "reproduced"), (0.40, "not reproduced")):
        folder = tempfile.mkdtemp()
        recs = []
        for Do, W, tau in ((0.0036, 1.4e-3, 42.0), (0.0054, 5.6e-3, 42.0 * (1 + change))):
            r = _record("D7747_d600_L75", Do, W, 0.03 * W, 0.0006, 0.007747)
            r["run"].update(saturated_shear_stress=tau, saturated_shear_stress_ci95=1.0, tube_length=0.075)
            recs.append(r)
        _write(folder, recs)
        row = {r["id"]: r for r in M.compute(folder)["rows"]}["wall_shear_vs_W"]
        assert row["verdict"] == want and row["value"] == pytest.approx(change), row


def test_resume_time_is_read_from_the_case_log(tmp_path):
    """The last "resume ... at t = X s" line of a case's campaign log; None without a log or a
    resume; a legacy summary with a logged resume counts as missing its first processes' CPU."""
    run_dir = tmp_path / "G" / "orifice_0.00500"
    run_dir.mkdir(parents=True)
    assert T.resume_time(str(run_dir), "G") is None
    logs = tmp_path / "G" / "campaign" / "logs"
    logs.mkdir(parents=True)
    (logs / "G_orifice_0.00500.log").write_text("[tubeflow] discharge\n[tubeflow] resume D_o = 5.000 mm at t = 0.2500 s "
                                                "(step 1)\n[tubeflow] resume D_o = 5.000 mm at t = 0.7500 s (step 2)\n")
    assert T.resume_time(str(run_dir), "G") == pytest.approx(0.75)
    assert T.resumed_without_cpu(dict(cpu_seconds=100.0, wall_seconds=150.0, threads=1), 0.75)
    assert not T.resumed_without_cpu(dict(cpu_seconds_complete=True, cpu_seconds=100.0, wall_seconds=150.0), 0.75)


def test_common_flow_rate_difference_covers_on_planted_lines():
    """Coverage of the value at W0 (each group's weighted line, intercept interval) and of the
    difference of two groups: planted lines with Gaussian noise of sd = ci95 / 1.96, 300 draws,
    the 95 % intervals of the difference cover the planted one in 90-99.5 % (measured 298 of 300:
    conservative, the scale never drops below 1 and t has n - 2 dof)."""
    rng = np.random.default_rng(21)
    wa, wb = np.linspace(0.4e-3, 14e-3, 9), np.linspace(0.1e-3, 17e-3, 6)
    line = lambda w, off: 5e6 + off - 2e8 * w
    hits, n = 0, 300
    for _ in range(n):
        recs = []
        for name, ws, off in (("A", wa, 0.0), ("B", wb, 5e4)):
            rs = []
            for i, w in enumerate(ws):
                true = line(w, off)
                ci = 0.01 * true
                y = true + ci / 1.96 * rng.standard_normal()
                rs.append(dict(status="ok", orifice_diameter=float(i), _file=f"{name}/{i}",
                               run=dict(mass_flow_rate=w, contacts=dict(contacts_per_area=y, contacts_per_area_ci95=ci))))
            recs.append(rs)
        c = M.at_common_flow_rate(recs[0], recs[1], ("contacts", "contacts_per_area"))
        d, h = M.difference_ci95(c["a"]["value"], c["a"]["ci95"], c["b"]["value"], c["b"]["ci95"])
        hits += abs(d - (-5e4)) <= h
    assert 0.90 * n <= hits <= 0.995 * n, hits


def test_the_475_um_group_gets_its_own_rows(tmp_path):
    """A planted 475 um group beside 600 um: same C and k (one curve: difference 0 within its
    interval), un-choked above 0.85 D (the bracket brackets it), 5 % more wall contacts and
    1.23 x smaller areas per contact at every W than 600 um (the rows recover both and judge
    them against the thesis' Fig. 5.20 line read at 475 um)."""
    rng = np.random.default_rng(21)
    recs = []
    D = 0.007747
    for name, d, cpa_scale, apc_scale in (("D7747_d600", 0.0006, 1.0, 1.0), ("D7747_d475", 0.000475, 1.05, 1 / 1.232)):
        for Do in TC.GROUPS[name].orifices:
            W = _beverloo(min(Do, 0.8 * D), 0.6, 1.5, d) * (1 + 0.01 * rng.standard_normal())
            phi = 0.6 if Do <= 0.85 * D else 0.5
            cpa = cpa_scale * (5e6 - 2e8 * W) * (1 + 0.002 * rng.standard_normal())
            apc = apc_scale * 1.4e-9 * (1 + 50 * W) * (1 + 0.002 * rng.standard_normal())
            r = _record(name, Do, W, 0.02 * W, d, D, phi=phi, cpa=cpa, apc=apc)
            r["run"]["contacts"].update(contact_area_fraction=cpa * apc, contact_area_fraction_ci95=0.01 * cpa * apc)
            recs.append(r)
    _write(tmp_path, recs)
    rows = {r["id"]: r for r in M.compute(str(tmp_path))["rows"]}
    one = rows["one_curve_beverloo_particle_size_475"]
    assert abs(one["value"]) <= one["ci95"] and one["verdict"] == "reproduced", one
    br = rows["unchoking_D7747_d475"]["bracket"]
    assert br[0] <= 0.85 * D and br[1] >= 0.8 * D, br
    assert rows["unchoking_D7747_d475"]["figure"] == "beverloo_particle_size"
    assert rows["eq1_fit_D7747_d475"]["verdict"] in ("reproduced", "not reproduced")
    c = rows["contacts_vs_d_475"]
    assert c["value"] < 0 and c["verdict"] == "reproduced" and "475 um" in c["note"], c
    ratio = rows["area_ratio_475"]
    assert abs(ratio["value"] - 1.232) <= ratio["ci95"] + 0.005 and ratio["verdict"] == "reproduced", ratio
    # total area planted 1.05 / 1.232 = 0.852 x at 475 um: 600 minus 475 > 0, against the thesis' sign
    ca = rows["contact_area_vs_d_475"]
    assert ca["value"] > ca["ci95"] and ca["verdict"] == "not reproduced", ca
    # profiles of the 475 um runs (planted: a constant 1.5 d band, phi 0.6 when choked)
    assert rows["band_width_D7747_d475"]["verdict"] == "reproduced", rows["band_width_D7747_d475"]
    assert rows["band_vs_W_D7747_d475"]["verdict"] == "not resolved", rows["band_vs_W_D7747_d475"]
    assert abs(rows["phi_mean_D7747_d475"]["value"] - 0.6) < 1e-9
    # the 300 um rows still wait for their group
    for rid in ("contacts_vs_d", "area_ratio", "one_curve_beverloo_particle_size", "unchoking_D7747_d300",
                "band_width_D7747_d300"):
        assert rows[rid]["verdict"] == "not run" and "D7747_d300" in rows[rid]["note"], rows[rid]


def test_map_writes_one_beverloo_figure_per_thesis_figure(tmp_path):
    """Figs. 5.18 (tube diameters) and 5.19 (particle sizes) are separate files, both listed in
    the map's README."""
    _planted_campaign(tmp_path / "records")
    res = M.write_map(str(tmp_path / "records"), str(tmp_path / "docs"))
    assert "beverloo_tube_diameter.png" in res["figures"]
    assert os.path.getsize(tmp_path / "docs" / "beverloo_tube_diameter.png") > 10000
    # the planted campaign has the 600 um group of the 7.747 mm tube: Fig. 5.19 shows it alone
    assert "beverloo_particle_size.png" in res["figures"]
    text = (tmp_path / "docs" / "README.md").read_text()
    assert "![beverloo_particle_size.png](beverloo_particle_size.png)" in text


def test_carried_part_runs_are_costed_at_their_own_rate(tmp_path):
    """drivers.thesis.figure_map.carried_cases: a missing case with a carried checkpoint is left at its own
    CPU per simulated second x (t_expected - t); a stored case or one without a checkpoint is not
    listed; without a carry folder nothing is."""
    rows = [dict(group="G", orifice_diameter=0.0036, stored=False, t_max=0.7, t_expected=0.6, cpu_hours_estimate=4.0),
            dict(group="G", orifice_diameter=0.0048, stored=True, t_max=0.7, t_expected=0.6, cpu_hours_estimate=4.0),
            dict(group="G", orifice_diameter=0.0060, stored=False, t_max=0.7, t_expected=0.6, cpu_hours_estimate=4.0)]
    for o in (0.0036, 0.0048):
        d = tmp_path / "G" / f"orifice_{o:.5f}"
        d.mkdir(parents=True)
        (d / "checkpoint.json").write_text(json.dumps(dict(time=0.2, cpu_seconds=7200.0)))
    c = COST.carried_cases(rows, str(tmp_path))
    assert [x["orifice_diameter"] for x in c] == [0.0036]
    assert c[0]["cpu_per_simulated_second"] == pytest.approx(36000.0)
    assert c[0]["left_cpu_hours"] == pytest.approx(36000.0 * 0.4 / 3600)
    assert COST.carried_cases(rows, None) == [] and COST.carried_cases(rows, str(tmp_path / "none")) == []
    # what is left in all: the part-run at its own rate, the group's other missing case at the
    # calibrated ratio or at the part-run's rate x its expected time
    cal = dict(median=0.5, group_median={"G": 1.0})
    ce = COST.carried_estimate(rows, c, {"G": 8.0}, cal)
    assert ce["total"] == pytest.approx(4.0 + 4.0 * 1.0)
    assert ce["group_rate"] == {"G": pytest.approx(36000.0)}
    assert ce["total_at_part_run_rate"] == pytest.approx(4.0 + 0.6 * 36000.0 / 3600)


def _ci_target_record(h_fraction, t_simulated, t_open=0.0975, w=0.0242):
    return dict(stop_reason="ci_target", cost=dict(t_simulated=t_simulated, dt=9e-6),
                run=dict(mass_flow_rate=w, mass_flow_rate_ci95=0.03 * w, mass_flow_rate_ci95_batch_means=h_fraction * w,
                         mass_flow_rate_dof=15, record=[t_open, t_simulated], mass_flux=w / 4.7e-5,
                         mass_flux_ci95=0.03 * w / 4.7e-5,
                         mass_flow_rate_interval=T.interval_statement(0.03, True)))


def test_restating_a_record_reports_the_raw_interval_only_where_the_minimum_time_set_the_stop():
    """The 300 um 7.2 mm case stopped at the first check after its 0.5 s minimum window with
    h = 0.39 % of W: its record's 3 % becomes 0.39 %; a stop one check later, a half-width near
    the target, or a time-limited run keep what they had; a second restate changes nothing."""
    params = dict(target_ci95_fraction=0.03, min_discharge_time=0.5, stop_check_interval=0.02)
    rec = _ci_target_record(0.0039, 0.5999)
    assert T.restate_interval(rec, params)
    run = rec["run"]
    assert run["mass_flow_rate_ci95"] == pytest.approx(0.0039 * 0.0242)
    assert run["mass_flux_ci95"] == pytest.approx(run["mass_flux"] * 0.0039)
    assert "batch-means half-width" in run["mass_flow_rate_interval"]
    assert not T.restate_interval(rec, params)                        # idempotent
    for kept in (_ci_target_record(0.0039, 0.5999 + 0.02),              # a later check: the interval chose
                 _ci_target_record(0.024, 0.5999),                      # h near the target: not exempt
                 dict(_ci_target_record(0.0039, 0.5999), stop_reason="time_limit")):
        before = json.dumps(kept, sort_keys=True)
        assert not T.restate_interval(kept, params)
        assert json.dumps(kept, sort_keys=True) == before


def test_committed_records_carry_the_current_rules_interval():
    """Every committed record whose parameters are its case's current ones is already restated."""
    for group, recs in M.load_records(os.path.join(ROOT, "docs", "thesis", "cases")).items():
        for rec in recs:
            pl = TC.plan_case(TC.GROUPS[group], rec["orifice_diameter"], "thesis")
            if rec.get("params_hash") == TC.params_hash(pl["params"]):
                assert not T.restate_interval(json.loads(json.dumps(rec)), pl["params"]), rec["_file"]


def test_a_short_tube_fall_the_setup_reproduces_is_caused_by_the_setup(tmp_path):
    """Planted: no wall-friction effect in the short tube (C 0.6 at mu_pw 0.1 and 0.9) and the
    thesis' fall (0.6) in the thesis' set-up: the short tube's fall row is 'not reproduced' and
    its cause is the set-up (kind 'set-up'), citing the set-up's fall; with the set-up's fall
    also absent, the short tube's row is genuine."""
    d, D = 0.0006, 0.007747
    rng = np.random.default_rng(8)

    def campaign(folder, setup_high):
        recs = []
        for name in ("D7747_d600", "D7747_d600_fpw0.1", "D7747_d600_fpw0.9"):
            for Do in TC.GROUPS[name].orifices:
                W = _beverloo(Do, 0.6, 1.5, d) * (1 + 0.005 * rng.standard_normal())
                recs.append(_record(name, Do, W, 0.02 * W, d, D))
        for mu, C in ((0.1, 1.0), (0.9, setup_high)):
            for Do in TC.THESIS_SETUP_ORIFICES:
                W = _beverloo(Do, C, 1.5, d) * (1 + 0.005 * rng.standard_normal())
                recs.append(_record(f"{TC.THESIS_SETUP_BASE}_fpw{mu:g}", Do, W, 0.02 * W, d, D))
        _write(folder, recs)
        return {r["id"]: r for r in M.compute(str(folder))["rows"]}
    rows = campaign(tmp_path / "a", 0.6)
    short = rows["C_ratio_fpw_D7747_d600"]
    assert short["verdict"] == "not reproduced" and short["cause_kind"] == "set-up", short
    assert "C_ratio_fpw_D7747_d600_F75" in short["cause"]
    assert rows["C_ratio_fpw_D7747_d600_F75"]["verdict"] == "reproduced"
    rows = campaign(tmp_path / "b", 1.0)
    assert rows["C_ratio_fpw_D7747_d600_F75"]["verdict"] == "not reproduced"
    assert rows["C_ratio_fpw_D7747_d600"]["cause_kind"] == "genuine"
    assert rows["C_ratio_fpw_D7747_d600_F75"]["cause_kind"] == "genuine"


def test_pooled_change_of_runs_covers_a_planted_zero():
    """batch_constant's combination (:func:`drivers.thesis.figure_map.pooled_change`): five runs
    with unequal standard errors and t-distributed errors (8-18 dof), planted change 0; coverage
    of the combined interval over 4000 campaigns."""
    rng = np.random.default_rng(21)
    ses, dofs = np.array([0.045, 0.03, 0.07, 0.04, 0.07]), np.array([8, 18, 10, 12, 9])
    hits = 0
    for _ in range(4000):
        ys = ses * rng.standard_t(dofs)
        v, h = M.pooled_change(ys, ses, dofs)
        hits += abs(v) <= h
    assert 0.94 <= hits / 4000 <= 0.99


def _fall_change_coverage(reps, fill_sd, fill_term, shape="normal", seed=21):
    """Coverage of fall_change for a planted change 0.8: the falls C(0.9) / C(0.1) are 0.8 and 1.0
    at one orifice, each of the four groups its own fill (offset ``fill_sd`` in log W, normal or
    uniform with the same sd), runs +-1.5 % on 8 dof; the fill sd estimated from 2 x 3 planted
    fills (4 dof) when ``fill_term``."""
    rng = np.random.default_rng(seed)
    hit = 0
    base = dict(a_hi=0.8 * 5e-3, a_lo=5e-3, b_hi=5.5e-3, b_lo=5.5e-3)

    def offset(size=None):
        if shape == "uniform":
            return fill_sd * math.sqrt(3.0) * rng.uniform(-1.0, 1.0, size)
        return fill_sd * rng.standard_normal(size)
    for _ in range(reps):
        recs = {name: _paired_recs(name, [0.0054], [w * math.exp(offset())], 0.015, 8, rng) for name, w in base.items()}
        fills = dict(available=False, sd_rel=None, dof=0)
        if fill_term:
            f = offset((2, 3))
            s2 = float(np.sum((f - f.mean(axis=1, keepdims=True)) ** 2) / 4) + 0.015 ** 2
            fills = dict(available=True, sd_rel=math.sqrt(s2), dof=4)
        r = M.fall_change(recs, "a_hi", "a_lo", "b_hi", "b_lo", 0.0054, fills)
        hit += abs(r["value"] - 0.8) <= r["ci95"]
    return hit / reps


def test_fall_change_covers_a_planted_change_of_the_friction_fall():
    """A factor's effect on the wall friction's fall, from four fills at one orifice: the interval
    covers the planted 0.8 with the fill term (normal and uniform fill offsets), and under-covers
    without it when the fills scatter."""
    assert _fall_change_coverage(1000, 0.0, False) >= 0.94
    assert _fall_change_coverage(1000, 0.03, True) >= 0.95
    assert _fall_change_coverage(1000, 0.03, True, shape="uniform", seed=22) >= 0.95
    assert _fall_change_coverage(1000, 0.03, False) < 0.90


def test_fall_change_is_the_ratio_of_the_two_paired_falls():
    rng = np.random.default_rng(23)
    recs = {n: _paired_recs(n, [0.0054], [w], 0.015, 8, rng) for n, w in
            (("a_hi", 4e-3), ("a_lo", 5e-3), ("b_hi", 5.2e-3), ("b_lo", 5.5e-3))}
    fills = dict(available=False, sd_rel=None, dof=0)
    r = M.fall_change(recs, "a_hi", "a_lo", "b_hi", "b_lo", 0.0054, fills)
    c = {n: v[0]["run"]["mass_flow_rate"] / v[0]["run"]["packing_fraction"] for n, v in recs.items()}
    assert r["value"] == pytest.approx((c["a_hi"] / c["a_lo"]) / (c["b_hi"] / c["b_lo"]), rel=1e-9)
    assert r["fall_a"] == pytest.approx(c["a_hi"] / c["a_lo"], rel=1e-9)
    assert not M.fall_change({k: v for k, v in recs.items() if k != "b_lo"}, "a_hi", "a_lo", "b_hi", "b_lo",
                             0.0054, fills)["available"]


def test_funnel_on_the_short_tube_groups_differ_from_the_setup_in_the_tube_length_only():
    """The set-up's factors: the same funnel on the 2 D tube, at mu_pw 0.1 and 0.9, at the set-up's
    larger orifice; against the set-up's group of the same friction only the tube (and so the
    wall's segments) differs."""
    names = TC.FIGURES["setup_factors"]
    assert names == [f"{TC.FUNNEL_SHORT_BASE}_fpw0.1", f"{TC.FUNNEL_SHORT_BASE}_fpw0.9"]
    for name in names:
        g, s = TC.GROUPS[name], TC.GROUPS[name.replace(TC.FUNNEL_SHORT_BASE, TC.THESIS_SETUP_BASE)]
        assert g.batch_funnel and g.orifices == [TC.THESIS_SETUP_FACTOR_ORIFICE]
        p, ps = g.params(g.orifices[0]), s.params(g.orifices[0])
        assert {k for k in p if p[k] != ps[k]} == {"tube_length", "wall_segments"}
        assert p["tube_length"] == pytest.approx(2 * p["tube_diameter"])


def test_setup_factor_rows_recover_planted_effects_and_the_fall_cites_them(tmp_path):
    """Planted at 5.4 mm: no friction fall in the short tube, none with the funnel on the 2 D tube
    (the funnel raises W 10 %), a fall of 0.6 on the 75 mm tube under the funnel: the tube length
    carries the fall (fall_change_tube_length 0.6, distinguishable), the funnel does not
    (fall_change_funnel 1, not distinguishable), and the short tube's fall row cites them."""
    d, D, o = 0.0006, 0.007747, TC.THESIS_SETUP_FACTOR_ORIFICE
    rng = np.random.default_rng(31)
    planted = {"D7747_d600_fpw0.1": 1.0, "D7747_d600_fpw0.9": 1.0, f"{TC.FUNNEL_SHORT_BASE}_fpw0.1": 1.1,
               f"{TC.FUNNEL_SHORT_BASE}_fpw0.9": 1.1, f"{TC.THESIS_SETUP_BASE}_fpw0.1": 1.2,
               f"{TC.THESIS_SETUP_BASE}_fpw0.9": 0.72}
    recs = []
    for name, rel in planted.items():
        for Do in TC.GROUPS[name].orifices:
            W = _beverloo(Do, 0.6, 1.5, d) * rel * (1 + 0.003 * rng.standard_normal())
            recs.append(_record(name, Do, W, 0.01 * W, d, D))
    _write(tmp_path, recs)
    rows = {r["id"]: r for r in M.compute(str(tmp_path))["rows"]}
    for rid, want, verdict in (("W_funnel_over_head_fpw0.1", 1.1, "distinguishable"),
                               ("W_tube_length_under_funnel_fpw0.9", 0.72 / 1.1, "distinguishable"),
                               ("C_ratio_fpw_D7747_d600_F15", 1.0, "not distinguishable"),
                               ("fall_change_funnel", 1.0, "not distinguishable"),
                               ("fall_change_tube_length", 0.6, "distinguishable")):
        r = rows[rid]
        assert abs(r["value"] - want) <= r["ci95"] + 0.01 and r["verdict"] == verdict, (rid, r)
    assert rows["W_funnel_over_head_L75"]["verdict"] == "not run"
    short = rows["C_ratio_fpw_D7747_d600"]
    assert "fall_change_tube_length" in short["cause"] and "fall_change_funnel" in short["cause"]


def test_batch_constant_allows_a_small_resolved_change_and_refuses_a_large_one(tmp_path):
    """'Constant while the funnel empties' allows |change| < 10 % of W: a planted steady -3 % per
    window (four runs) is resolved as a change and still judged constant; -25 % is not."""
    for folder, change, verdict in (("small", -0.03, "reproduced"), ("large", -0.25, "not reproduced")):
        _write(tmp_path / folder, _setup_records(np.random.default_rng(6), {0.1: 1.0, 0.9: 0.6},
                                                 level_change=(change, change)))
        b = {r["id"]: r for r in M.compute(str(tmp_path / folder))["rows"]}["batch_constant"]
        assert b["value"] == pytest.approx(change, abs=1e-9) and b["verdict"] == verdict, b
        assert "distinguishable from zero" in b["note"] and "not distinguishable" not in b["note"]

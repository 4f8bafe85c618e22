"""The study's analysis on planted rows (no YADE): a numerical choice that moves the flow rate
by 10 % is called unconverged, one inside the noise converged; the cheapest converged value is
chosen; the preset's own value is the seed pool; the tables and the chart are written."""
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(__file__)))
from drivers import study  # noqa: E402
from tubeflow.core.stats import group_relative_difference  # noqa: E402,F401
from tubeflow.core.stats import pooled_replicates  # noqa: E402

W, PHI, SIG = 2.7e-3, 0.58, 60.0


def _row(factor, value, w=W, phi=PHI, sig=SIG, rel=0.03, cost=50.0, status="ok"):
    return dict(name=f"{factor}_{value}", factor=factor, value=value, status=status,
                mass_flow_rate=w, mass_flow_rate_ci95=rel * w, packing_fraction=phi, packing_fraction_ci95=0.003,
                wall_normal_stress=sig, wall_normal_stress_ci95=0.03 * sig, centre_velocity=0.05,
                centre_velocity_ci95=0.002, slip_velocity=0.01, slip_velocity_ci95=0.001,
                cpu_seconds_per_simulated_second=cost, t_simulated=8.0, max_overlap_fraction=0.02)


def _reference(rows):
    refs = [r for r in rows if r["factor"] == "reference"]
    return {k: pooled_replicates([r[k] for r in refs], [r[f"{k}_ci95"] for r in refs]) for k in study.METRICS}


def _seeded(factor, value, n=3, spread=0.01, **kw):
    """n seeds of one configuration, the flow rate spread by +-spread (the fill's memory)."""
    w = kw.pop("w", W)
    return [dict(_row(factor, value, w=w * (1 + spread * (s - (n - 1) / 2)), **kw), name=f"{factor}_{value}_s{s}")
            for s in range(n)]


def test_convergence_picks_the_cheapest_value_inside_the_interval(tmp_path):
    rows = _seeded("reference", None, n=5)
    for r, s in zip(rows, range(1, 6)):
        r["value"] = s
    rows += _seeded("facets_per_circle", 12, w=1.10 * W, cost=35.0)          # +10 %: must be caught
    rows += _seeded("facets_per_circle", 48, w=1.005 * W, cost=60.0)
    rows += _seeded("facets_per_circle", 96, cost=80.0)
    rows += _seeded("dt_safety", 0.125, cost=100.0) + _seeded("dt_safety", 0.5, cost=25.0, phi=0.55)   # phi -5 %
    rows += [_row("dt_safety", 1.0, status="unstable_overlap")]
    rows += _seeded("young_modulus", 2e7, cost=160.0) + _seeded("young_modulus", 6e5, cost=30.0, w=1.01 * W)
    # phi and sigma need a seed spread too
    for i, r in enumerate(rows):
        r["packing_fraction"] *= 1 + 0.002 * ((i % 3) - 1)
        r["wall_normal_stress"] *= 1 + 0.02 * ((i % 3) - 1)
    pools = study.group_pools(rows)
    conv = study.convergence(rows, pools)
    f = conv["facets_per_circle"]
    by = {e["value"]: e for e in f["values"]}
    assert by[12]["distinguishable"] == ["mass_flow_rate"] and not by[12]["converged"]
    assert by[12]["difference_mass_flow_rate"] == pytest.approx(0.10, abs=0.01)
    assert by[48]["converged"] and by[24]["converged"] and by[24]["pooled"] and by[48]["n_seeds"] == 3
    assert f["cheapest_converged"] == 24 and f["preset_converged"]
    d = conv["dt_safety"]
    byd = {e["value"]: e for e in d["values"]}
    assert "packing_fraction" in byd[0.5]["distinguishable"] and not byd[1.0]["converged"]
    assert d["cheapest_converged"] == 0.25
    assert conv["young_modulus"]["cheapest_converged"] == 6e5
    result = dict(rows=rows, reference=_reference(rows), reference_seeds=[1, 2, 3, 4, 5], convergence=conv,
                  groups=study.group_table(rows, pools), seed_variance={}, limits=study.stability_limits(rows))
    study.write_markdown(result, str(tmp_path / "study.md"))
    text = (tmp_path / "study.md").read_text()
    assert "Cheapest converged value: **24**" in text and "**+10." in text
    for r in rows:
        if r["factor"] != "reference" and r["status"] == "ok":
            g = study.group_key(r)
            e = group_relative_difference(pools["mass_flow_rate"], g, study.REFERENCE_GROUP)
            r["error_mass_flow_rate"], r["error_mass_flow_rate_ci95"] = e["difference"], e["ci95"]
            r["error_mass_flow_rate_distinguishable"] = e["distinguishable"]
    study.pareto(rows, result["reference"], str(tmp_path / "p.png"))
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_a_missing_finest_case_is_said_not_guessed():
    rows = _seeded("reference", None) + [_row("facets_per_circle", 96, status="unstable_energy")]
    conv = study.convergence(rows, study.group_pools(rows))
    assert conv["facets_per_circle"]["values"] == [] and "did not finish" in conv["facets_per_circle"]["note"]


def test_a_stored_case_record_is_reused_only_for_the_same_parameters(tmp_path):
    case = [c for c in study.cases() if c["factor"] == "facets_per_circle"][0]
    row = _row("facets_per_circle", case["value"])
    study.save_record(str(tmp_path), case, row)
    assert study.load_record(str(tmp_path), case)["mass_flow_rate"] == row["mass_flow_rate"]
    other = dict(case, overrides=dict(case["overrides"], seed=7))
    assert study.load_record(str(tmp_path), other) is None
    res = study.analyse(str(tmp_path / "runs"), [case], records=str(tmp_path))
    assert res["rows"][0]["source"] == "stored record" and res["rows"][0]["status"] == "ok"
    res = study.analyse(str(tmp_path / "runs"), [case], records=None)
    assert res["rows"][0]["status"] == "not_run"


def test_a_coarse_value_that_differs_from_a_finer_intermediate_is_not_converged():
    """12 facets sits inside the single-seed finest case's wide interval but differs from the
    well-replicated 24 and 48: the answer has not stopped moving at 12."""
    rows = _seeded("reference", None, n=5, spread=0.02)
    rows += _seeded("facets_per_circle", 48, n=5, spread=0.02)
    rows += _seeded("facets_per_circle", 12, n=5, spread=0.02, w=1.08 * W)
    rows += [_row("facets_per_circle", 96, w=1.04 * W)]
    for i, r in enumerate(rows):
        r["packing_fraction"] *= 1 + 0.002 * ((i % 3) - 1)
        r["wall_normal_stress"] *= 1 + 0.02 * ((i % 3) - 1)
    conv = study.convergence(rows, study.group_pools(rows))["facets_per_circle"]
    by = {e["value"]: e for e in conv["values"]}
    assert "mass_flow_rate" not in by[12]["distinguishable"]          # not vs the finest alone
    assert any(a.startswith("mass_flow_rate vs") for a in by[12]["distinguishable_from_finer"])
    assert not by[12]["converged"] and by[24]["converged"] and conv["cheapest_converged"] == 24

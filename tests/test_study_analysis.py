"""The study's analysis on planted rows (no YADE): a numerical choice that moves the flow rate
by 10 % is called unconverged, one inside the noise converged; the cheapest converged value is
chosen; the preset's own value is the seed pool; the tables and the chart are written."""
import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(__file__)))
from drivers import study  # noqa: E402
from tubeflow.stats import pooled_replicates  # noqa: E402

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


def test_convergence_picks_the_cheapest_value_inside_the_interval(tmp_path):
    rows = [_row("reference", s, w=W * (1 + 0.004 * (s - 3))) for s in (1, 2, 3, 4, 5)]
    rows += [_row("facets_per_circle", 12, w=1.10 * W, cost=35.0),          # +10 %: must be caught
             _row("facets_per_circle", 48, w=1.005 * W, cost=60.0),
             _row("facets_per_circle", 96, cost=80.0),
             _row("dt_safety", 0.125, cost=100.0), _row("dt_safety", 0.5, cost=25.0, phi=0.55),   # phi -5 %
             _row("dt_safety", 1.0, status="unstable_overlap"),
             _row("young_modulus", 2e7, cost=160.0), _row("young_modulus", 6e5, cost=30.0, w=1.01 * W)]
    ref = _reference(rows)
    conv = study.convergence(rows, ref)
    f = conv["facets_per_circle"]
    by = {e["value"]: e for e in f["values"]}
    assert by[12]["distinguishable"] == ["mass_flow_rate"] and not by[12]["converged"]
    assert by[12]["difference_mass_flow_rate"] == pytest.approx(0.10, abs=1e-9)
    assert by[48]["converged"] and by[24]["converged"] and by[24]["pooled"]
    assert f["cheapest_converged"] == 24 and f["preset_converged"]
    d = conv["dt_safety"]
    byd = {e["value"]: e for e in d["values"]}
    assert "packing_fraction" in byd[0.5]["distinguishable"] and not byd[1.0]["converged"]
    assert d["cheapest_converged"] == 0.25
    assert conv["young_modulus"]["cheapest_converged"] == 6e5
    result = dict(rows=rows, reference=ref, reference_seeds=[1, 2, 3, 4, 5], convergence=conv,
                  limits=study.stability_limits(rows))
    study.write_markdown(result, str(tmp_path / "study.md"))
    text = (tmp_path / "study.md").read_text()
    assert "Cheapest converged value: **24**" in text and "**+10.0 ±" in text
    study.pareto(rows, ref, str(tmp_path / "p.png"))
    assert (tmp_path / "p.png").stat().st_size > 10_000


def test_a_missing_finest_case_is_said_not_guessed():
    rows = [_row("reference", s) for s in (1, 2, 3)] + [_row("facets_per_circle", 96, status="unstable_energy")]
    conv = study.convergence(rows, _reference(rows))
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

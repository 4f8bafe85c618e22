"""Beverloo (eq. 1): the fit with k held at k_fixed and the C-k correlation of the free fit,
on planted synthetic flow rates (C = 0.75, k = 1.5, 8 orifices, 3 % noise, per-run half-widths
made with 9..19 dof as the flow-rate estimator reports them): the k-fixed C interval covers
the planted C in >= 94 % (and <= 99.5 %) of 2000 replicates (a linear weighted fit with
exact relative weights: the interval is exact, 95 %)."""
import numpy as np
import pytest

from postproc.beverloo import beverloo_analysis, beverloo_mass_flow_rate, fit_beverloo, fit_beverloo_k_fixed
from tubeflow.stats import t975

C_TRUE, K_TRUE = 0.75, 1.5
D_P, RHO_B, G = 0.001, 0.6 * 3934.06, 9.81
DO = np.linspace(0.0035, 0.0075, 8)
N_REP = 2000


def planted(rng, rel=0.03):
    W = beverloo_mass_flow_rate(DO, C_TRUE, K_TRUE, RHO_B, D_P, G)
    dof = rng.integers(9, 20, size=DO.size)
    sigma = rel * W
    return W + sigma * rng.standard_normal(W.size), np.array([t975(d) for d in dof]) * sigma, dof


def test_k_fixed_C_interval_covers():
    hits = 0
    for i in range(N_REP):
        W, ci, dof = planted(np.random.default_rng([41, i]))
        f = fit_beverloo_k_fixed(DO, W, ci, D_P, RHO_B, k_fixed=1.5, g=G, mass_flow_rate_dof=dof)
        assert f["k"] == 1.5 and f["dof"] == DO.size - 1
        hits += abs(f["C"] - C_TRUE) <= f["C_ci95"]
    assert 0.94 <= hits / N_REP <= 0.995, f"coverage {hits / N_REP:.3f} on {N_REP} replicates"


def test_k_fixed_at_a_wrong_k_is_biased():
    # holding k at the wrong value moves C: the fixed-k C is not an estimate of the true C then
    W, ci, dof = planted(np.random.default_rng(5), rel=0.0)
    f = fit_beverloo_k_fixed(DO, W, ci + 1e-9, D_P, RHO_B, k_fixed=1.0, g=G)
    assert f["C"] < C_TRUE - 5 * f["C_ci95"]
    exact = fit_beverloo_k_fixed(DO, W, 0.01 * W, D_P, RHO_B, k_fixed=1.5, g=G)
    assert exact["C"] == pytest.approx(C_TRUE, rel=1e-9)


def test_C_k_correlation_reported_and_strong():
    W, ci, dof = planted(np.random.default_rng(7))
    f = fit_beverloo(DO, W, ci, D_P, RHO_B, G, mass_flow_rate_dof=dof)
    cov = np.asarray(f["cov"])
    assert f["C_k_correlation"] == pytest.approx(cov[0, 1] / np.sqrt(cov[0, 0] * cov[1, 1]))
    assert 0.8 < f["C_k_correlation"] < 1.0     # a larger k needs a larger C


def test_analysis_block_has_both_fits():
    W, ci, dof = planted(np.random.default_rng(8))
    pts = [dict(orifice_diameter=a, mass_flow_rate=b, mass_flow_rate_ci95=c, mass_flow_rate_dof=int(k),
                particle_diameter=D_P, tube_diameter=0.01, density=3934.06, packing_fraction=0.6)
           for a, b, c, k in zip(DO, W, ci, dof)]
    res = beverloo_analysis(pts, g=G, k_fixed=1.5)
    for key in ("C", "k", "C_ci95", "k_ci95", "C_k_correlation", "C_k_fixed", "C_k_fixed_ci95", "k_fixed"):
        assert res[key] is not None, key
    assert res["k_fixed"] == 1.5 and abs(res["C_k_fixed"] - C_TRUE) <= res["C_k_fixed_ci95"]
    assert res["C_k_fixed_ci95"] < res["C_ci95"]          # one parameter fewer: a tighter C
    assert all(p["beverloo_prediction_k_fixed"] > 0 for p in res["points"])


def test_per_point_dof_changes_the_weights():
    W, ci, _ = planted(np.random.default_rng(9))
    dof = np.array([9, 9, 9, 9, 19, 19, 19, 19])
    a = fit_beverloo_k_fixed(DO, W, ci, D_P, RHO_B, 1.5, G, mass_flow_rate_dof=dof)
    b = fit_beverloo_k_fixed(DO, W, ci, D_P, RHO_B, 1.5, G)                 # all at CI_DOF = 9
    assert a["C"] != pytest.approx(b["C"], rel=1e-12)

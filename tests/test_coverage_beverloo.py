"""Beverloo (eq. 1): the fit with k held at k_fixed and the C-k correlation of the free fit,
on planted synthetic flow rates (C = 0.75, k = 1.5, 8 orifices, 3 % noise, per-run half-widths
made with 9..19 dof as the flow-rate estimator reports them): the k-fixed C interval covers
the planted C in >= 94 % (and <= 99.5 %) of 2000 replicates (a linear weighted fit with
exact relative weights: the interval is exact, 95 %)."""
import numpy as np
import pytest

from postproc.beverloo import beverloo_analysis, beverloo_mass_flow_rate, fit_beverloo, fit_beverloo_k_fixed
from tubeflow.core.stats import t975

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


# ---- points that scatter about eq. 1 beyond their own intervals --------------------------
N_REP_SCATTER, TAU_TRUE = 200, 0.08


def planted_with_scatter(rng, tau=TAU_TRUE):
    """Eq. 1 times (1 + tau N(0,1)) per orifice (a scatter about the curve that no run's own
    interval holds), plus each run's own error, 0.3-3 % of W (log-uniform: some runs ran much
    longer than others)."""
    W = beverloo_mass_flow_rate(DO, C_TRUE, K_TRUE, RHO_B, D_P, G)
    dof = rng.integers(9, 20, size=DO.size)
    sigma = np.exp(rng.uniform(np.log(0.003), np.log(0.03), DO.size)) * W
    W_obs = W * (1 + tau * rng.standard_normal(W.size)) + sigma * rng.standard_normal(W.size)
    return W_obs, np.array([t975(d) for d in dof]) * sigma, dof


def test_extra_scatter_auto_restores_coverage_where_the_points_scatter_beyond_their_intervals():
    """With 8 % scatter beyond the runs' intervals the stated-sigma weights let the longest runs
    decide and the intervals undercover (measured 0.88 / 0.87 / 0.85 for C, k, C at k = 1.5);
    with the Paule-Mandel scatter (extra_scatter='auto') they cover (0.945 / 0.955 / 0.950)."""
    hits = {m: np.zeros(3) for m in ("stated", "auto")}
    taus = []
    for i in range(N_REP_SCATTER):
        W, ci, dof = planted_with_scatter(np.random.default_rng([77, i]))
        for m, es in (("stated", 0.0), ("auto", "auto")):
            f = fit_beverloo(DO, W, ci, D_P, RHO_B, G, mass_flow_rate_dof=dof, extra_scatter=es)
            fk = fit_beverloo_k_fixed(DO, W, ci, D_P, RHO_B, 1.5, G, mass_flow_rate_dof=dof, extra_scatter=es)
            hits[m] += [abs(f["C"] - C_TRUE) <= f["C_ci95"], abs(f["k"] - K_TRUE) <= f["k_ci95"],
                        abs(fk["C"] - C_TRUE) <= fk["C_ci95"]]
            if m == "auto":
                taus.append(f["extra_scatter_rel"])
                assert f["chi2_reduced"] > 1 or f["extra_scatter_rel"] == 0      # chi2 at the stated sigmas
    cov = {m: h / N_REP_SCATTER for m, h in hits.items()}
    assert np.all(cov["auto"] >= 0.925), cov
    assert np.all(cov["stated"] <= 0.90), cov            # the problem the scatter term solves
    assert 0.5 * TAU_TRUE < np.median(taus) < 1.5 * TAU_TRUE


def test_extra_scatter_is_zero_for_points_within_their_intervals_and_bad_values_are_refused():
    W = beverloo_mass_flow_rate(DO, C_TRUE, K_TRUE, RHO_B, D_P, G)
    f = fit_beverloo(DO, W * (1 + 1e-6 * np.arange(DO.size)), 0.03 * W, D_P, RHO_B, G, extra_scatter="auto")
    assert f["extra_scatter_rel"] == 0.0 and f["C"] == pytest.approx(C_TRUE, rel=1e-4)
    fixed = fit_beverloo_k_fixed(DO, W, 0.03 * W, D_P, RHO_B, 1.5, G, extra_scatter=0.05)
    assert fixed["extra_scatter_rel"] == 0.05
    for bad in (-0.1, "often", float("nan")):
        with pytest.raises(ValueError, match="extra_scatter"):
            fit_beverloo(DO, W, 0.03 * W, D_P, RHO_B, G, extra_scatter=bad)


def test_paule_mandel_root_on_a_known_chi_square():
    """chi2_red(tau) = 4 / (1 + (tau / 0.1)²) is 1 at tau = 0.1 * sqrt(3)."""
    from tubeflow.core.stats import paule_mandel_scatter
    tau = paule_mandel_scatter(lambda t: 4.0 / (1.0 + (t / 0.1) ** 2), rel_tol=1e-6)
    assert tau == pytest.approx(0.1 * np.sqrt(3), rel=1e-5)
    assert paule_mandel_scatter(lambda t: 0.7) == 0.0
    with pytest.raises(ValueError, match="still > 1"):
        paule_mandel_scatter(lambda t: 2.0, tau_max=1.0)

"""Trend slopes (postproc.trends): planted slopes recovered inside their 95 % interval about 95 %
of the time — with correct per-run intervals, with runs that scatter twice their intervals
(model error / unseen drift), and with runs whose errors are correlated along the sweep — and a
planted zero slope called "distinguishable" only about 5 % of the time."""
import numpy as np
import pytest

from postproc.trends import trends_vs_flow_rate, weighted_slope
from tubeflow.core.stats import t975

X = np.array([2.0, 2.8, 4.4, 6.0, 7.1, 8.9]) * 1e-3        # the quick sweep's flow rates (kg/s)
A_TRUE, B_TRUE = 2.7, -41.0                               # shear band (d) and its slope (d per kg/s)


def synthetic(rng, slope, sigma, inflate=1.0, rho=0.0):
    """y at X with per-run 1-sigma ``sigma``; the true errors are ``inflate`` x larger and AR(1)
    correlated along the sweep with coefficient ``rho``; the reported ci95 is 1.96 sigma x t9/1.96."""
    e = rng.standard_normal(X.size)
    for i in range(1, X.size):
        e[i] = rho * e[i - 1] + np.sqrt(1 - rho ** 2) * e[i]
    y = A_TRUE + slope * X + inflate * sigma * e
    return y, np.full(X.size, t975(9) * sigma)


def coverage(slope, inflate=1.0, rho=0.0, n=400, sigma=0.08):
    hits = dist = 0
    for s in range(n):
        y, ci = synthetic(np.random.default_rng(1000 + s), slope, sigma, inflate, rho)
        r = weighted_slope(X, y, ci)
        hits += abs(r["slope"] - slope) <= r["slope_ci95"]
        dist += r["distinguishable"]
    return hits / n, dist / n


def test_straight_line_recovered_exactly():
    r = weighted_slope(X, 1.0 + 3.0 * X, np.full(X.size, 0.01))
    assert r["slope"] == pytest.approx(3.0, rel=1e-9) and r["intercept"] == pytest.approx(1.0, rel=1e-9)
    assert r["chi2_reduced"] == pytest.approx(0.0, abs=1e-12) and r["scale"] == 1.0


def test_slope_coverage_with_correct_intervals():
    cov, _ = coverage(B_TRUE)
    assert 0.94 <= cov <= 0.995          # never scaled below the per-run intervals: slightly over 95 %


def test_slope_coverage_when_runs_scatter_twice_their_intervals():
    cov, _ = coverage(B_TRUE, inflate=2.0)
    assert cov >= 0.92                   # the chi2 scaling restores it (4 dof: t on n - 2)


def test_slope_coverage_with_errors_correlated_along_the_sweep():
    cov, _ = coverage(B_TRUE, rho=0.5)
    assert cov >= 0.92


def test_zero_slope_is_rarely_called_a_trend():
    for inflate in (1.0, 2.0):
        cov, dist = coverage(0.0, inflate=inflate)
        assert dist <= 0.06 and cov >= 0.92


def test_a_real_slope_is_found():
    _, dist = coverage(B_TRUE, sigma=0.04)          # slope x range = -0.28, sigma 0.04
    assert dist >= 0.9


def test_bad_input():
    with pytest.raises(ValueError, match="at least 3"):
        weighted_slope([1, 2], [1, 2], [0.1, 0.1])
    with pytest.raises(ValueError, match="two different x"):
        weighted_slope([1, 1, 1], [1, 2, 3], [0.1, 0.1, 0.1])
    # non-finite values and intervals drop out; what is left must still be >= 3 points
    r = weighted_slope([1, 2, 3, 4], [1, 2, np.nan, 4], [0.1, 0.1, 0.1, 0.1])
    assert r["n"] == 3 and r["slope"] == pytest.approx(1.0)


def test_trends_from_report_records():
    y, ci = synthetic(np.random.default_rng(5), B_TRUE, 0.04)
    recs = [dict(mass_flow_rate=x, shear_band_thickness_d=v, shear_band_thickness_d_ci95=c,
                 janssen=dict(mu_eff=0.3, mu_eff_ci95=0.01), contacts=None, packing_fraction=None)
            for x, v, c in zip(X, y, ci)]
    t = trends_vs_flow_rate(recs)
    sb = t["shear_band_thickness_d"]
    assert abs(sb["slope"] - B_TRUE) <= sb["slope_ci95"] and sb["verdict"] == "falls"
    assert t["janssen_mu_eff"]["verdict"] == "not distinguishable from zero"
    assert "needs 3" in t["contacts_per_area"]["reason"]

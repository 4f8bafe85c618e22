"""Coverage of the study's intervals (planted answers): the seed-pooled reference mean
(:func:`tubeflow.core.stats.pooled_replicates`) and a single-seed case's relative difference to it
(:func:`tubeflow.core.stats.relative_difference` with ``extra_sd = tau_upper``).

Synthetic runs: each run's value is the mean of 10 batch means (its interval a Student-t one with
9 dof, as a scene's batch-means flow rate), relative standard error 1.5 % (a +-3 % run), shifted
by a seed effect of standard deviation tau = 0, 1, 2, 3 x se (the fill remembered by the steady
flow: none, or as large as the run's own error and more). The reference pools 3 or 5 seeds, the
case is one seed with a planted +5 % effect. Measured (3000 replicates): reference 0.95-0.99,
difference 0.955-0.987 for 3 and 5 seeds; with tau itself as the extra sd the difference covered
only 0.91 at tau = 2-3 se, which is why the upper bound is used.
"""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(__file__)))
from tubeflow.core.stats import pooled_replicates, relative_difference, t975  # noqa: E402

N_REPLICATES = 1000


def _run(rng, mu, se, tau, n_batches=10):
    b = rng.normal(mu + rng.normal(0.0, tau), se * math.sqrt(n_batches), size=n_batches)
    return float(b.mean()), float(t975(n_batches - 1) * b.std(ddof=1) / math.sqrt(n_batches))


@pytest.mark.parametrize("n_seeds", [3, 5])
@pytest.mark.parametrize("tau_over_se", [0.0, 1.0, 3.0])
def test_reference_and_difference_cover(n_seeds, tau_over_se):
    rng = np.random.default_rng(100 * n_seeds + int(10 * tau_over_se))
    mu, se, effect = 2.7e-3, 2.7e-3 * 0.015, 0.05
    cover_ref = cover_diff = 0
    for _ in range(N_REPLICATES):
        reps = [_run(rng, mu, se, tau_over_se * se) for _ in range(n_seeds)]
        pr = pooled_replicates([r[0] for r in reps], [r[1] for r in reps], dofs=[9] * n_seeds)
        cover_ref += abs(pr["mean"] - mu) <= pr["ci95"]
        v, h = _run(rng, mu * (1 + effect), se, tau_over_se * se)
        d = relative_difference(v, h, pr["mean"], pr["ci95"], extra_sd=pr["tau_upper"])
        cover_diff += abs(d["difference"] - effect) <= d["ci95"]
    assert 0.94 <= cover_ref / N_REPLICATES <= 0.999
    assert 0.94 <= cover_diff / N_REPLICATES <= 0.999


def test_no_effect_is_rarely_called_distinguishable_and_a_large_one_is_found():
    rng = np.random.default_rng(7)
    mu, se = 1.0, 0.015
    false = found = 0
    for _ in range(500):
        reps = [_run(rng, mu, se, 0.0) for _ in range(5)]
        pr = pooled_replicates([r[0] for r in reps], [r[1] for r in reps], dofs=[9] * 5)
        v0, h0 = _run(rng, mu, se, 0.0)
        false += relative_difference(v0, h0, pr["mean"], pr["ci95"], pr["tau_upper"])["distinguishable"]
        v1, h1 = _run(rng, 1.12 * mu, se, 0.0)
        found += relative_difference(v1, h1, pr["mean"], pr["ci95"], pr["tau_upper"])["distinguishable"]
    assert false / 500 <= 0.05
    assert found / 500 >= 0.95


def test_pooled_replicates_and_difference_reject_bad_input():
    with pytest.raises(ValueError, match="need >= 2"):
        pooled_replicates([1.0], [0.1])
    with pytest.raises(ValueError, match="must be finite"):
        pooled_replicates([1.0, float("nan")], [0.1, 0.1])
    with pytest.raises(ValueError, match="reference = 0"):
        relative_difference(1.0, 0.1, 0.0, 0.1)
    d = relative_difference(1.1, 0.0, 1.0, 0.0)
    assert d["difference"] == pytest.approx(0.1) and d["ci95"] == 0.0 and d["distinguishable"]


@pytest.mark.parametrize("tau_over_se", [0.0, 2.0])
def test_one_way_pool_difference_covers(tau_over_se):
    """Five configurations with 3 seeds and a reference with 5, a planted +5 % effect on one:
    the group difference covers it >= 94 % (measured 0.95-0.96) whatever the seed effect."""
    from tubeflow.core.stats import group_relative_difference, one_way_pool
    rng = np.random.default_rng(int(10 * tau_over_se) + 3)
    mu, se = 2.9e-3, 2.9e-3 * 0.015
    cover = 0
    for _ in range(N_REPLICATES):
        groups = {"ref": [_run(rng, mu, se, tau_over_se * se)[0] for _ in range(5)]}
        for g in range(4):
            groups[g] = [_run(rng, mu, se, tau_over_se * se)[0] for _ in range(3)]
        groups["case"] = [_run(rng, 1.05 * mu, se, tau_over_se * se)[0] for _ in range(3)]
        d = group_relative_difference(one_way_pool(groups), "case", "ref")
        cover += abs(d["difference"] - 0.05) <= d["ci95"]
    assert 0.94 <= cover / N_REPLICATES <= 0.99


def test_one_way_pool_needs_replicates():
    from tubeflow.core.stats import group_relative_difference, one_way_pool
    pool = one_way_pool({"a": [1.0], "b": [2.0]})
    assert pool["dof"] == 0
    with pytest.raises(ValueError, match="no replicated configuration"):
        group_relative_difference(pool, "a", "b")
    pool = one_way_pool({"a": [1.0, 1.1], "b": [2.0, None]})
    assert pool["counts"]["b"] == 1 and pool["dof"] == 1


def test_log_ratio_term_by_hand_and_missing_values():
    from tubeflow.core.stats import log_ratio_term
    a, b = (2.0, 0.1, 9), (1.0, 0.04, None)
    t = log_ratio_term(a, b, extra_log_ses=[0.01], missing_dof=4)
    sa, sb = 0.1 / t975(9) / 2.0, 0.04 / t975(4) / 1.0
    se = math.sqrt(sa ** 2 + sb ** 2 + 0.01 ** 2)
    assert t["y"] == pytest.approx(math.log(2.0)) and t["se"] == pytest.approx(se)
    assert t["dof"] == pytest.approx(se ** 4 / (sa ** 4 / 9 + sb ** 4 / 4))
    assert log_ratio_term((2.0, 0.1, None), (1.0, 0.04, 0))["dof"] == math.inf      # normal quantiles
    for bad in ((0.0, 0.1, 9), (2.0, 0.0, 9), (2.0, float("nan"), 9), (2.0, None, 9), (None, 0.1, 9)):
        assert log_ratio_term(bad, b) is None


@pytest.mark.parametrize("batches", [(5, 5), (4, 12)])
def test_log_ratio_term_single_orifice_interval_covers(batches):
    """Two flow rates, each a mean of few batches with its t interval, planted ratio 0.8: the
    single-orifice interval t_{0.975, nu} s (Welch-Satterthwaite nu) covers >= 94 %; the normal
    quantile on the same s covers visibly less (measured ~0.91-0.92 with 4-5 batches)."""
    from tubeflow.core.stats import Z975, log_ratio_term
    rng = np.random.default_rng(sum(batches))
    cover = cover_normal = 0
    for _ in range(N_REPLICATES):
        runs = []
        for mu, n in zip((0.8, 1.0), batches):
            v = mu * np.exp(rng.normal(0.0, 0.03, n))
            runs.append((float(v.mean()), float(t975(n - 1) * v.std(ddof=1) / math.sqrt(n)), n - 1))
        t = log_ratio_term(*runs)
        err = abs(t["y"] - math.log(0.8))
        cover += err <= t975(t["dof"]) * t["se"]
        cover_normal += err <= Z975 * t["se"]
    assert 0.94 <= cover / N_REPLICATES <= 0.99
    assert cover_normal < cover

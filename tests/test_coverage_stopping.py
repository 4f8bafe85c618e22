"""The interval stopping rule (tubeflow.core.flowrate.StoppingRule): records generated long and
cut where the rule stops them (checks every 0.05 s from 0.25 s on, as the scene would); the
intervals the stopped runs report must cover the true rate in >= 94 % of 200 replicates per
stream (Poisson and a correlated, granular-like stream), and not absurdly often (<= 99.5 %).
The raw batch-means interval at the stop is shown to need the remedy (it covers less)."""
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from tubeflow.core.flowrate import StoppingRule, run_stopping_rule  # noqa: E402

RATE, T_MAX, N_REP = 2000.0, 4.0, 200
TARGET, CHECK, MIN_TIME = 0.08, 0.05, 0.25
STREAMS = {
    "poisson": lambda rng: S.poisson_times(RATE, T_MAX, rng),
    "correlated": lambda rng: S.ou_modulated_times(RATE, T_MAX, 0.002, 0.4, rng, regular=0.5),
}


@pytest.fixture(scope="module")
def stopped():
    rule = StoppingRule(TARGET, min_time=MIN_TIME)
    out = {}
    for name, gen in STREAMS.items():
        out[name] = [run_stopping_rule(rule, gen(np.random.default_rng([808, i])), 1.0, T_MAX, CHECK)
                     for i in range(N_REP)]
    return out


@pytest.mark.parametrize("name", list(STREAMS))
def test_stopped_runs_report_honest_intervals(stopped, name):
    runs = stopped[name]
    assert all(st for _, _, st in runs)              # every run was stopped by the rule
    hits = sum(abs(e["mass_flow_rate"] - RATE) <= e["mass_flow_rate_ci95"] for _, e, _ in runs)
    raw = sum(abs(e["mass_flow_rate"] - RATE) <= e["mass_flow_rate_ci95_batch_means"] for _, e, _ in runs)
    coverage = hits / N_REP
    assert 0.94 <= coverage <= 0.995, f"{name}: coverage {coverage:.3f} on {N_REP} stopped runs"
    assert raw < hits, (name, raw, hits)             # the remedy is needed


@pytest.mark.parametrize("name", list(STREAMS))
def test_stop_meets_the_target(stopped, name):
    for t_stop, e, _ in stopped[name]:
        assert t_stop >= MIN_TIME
        assert e["mass_flow_rate_ci95"] == pytest.approx(TARGET * e["mass_flow_rate"])  # reported: f W
        assert e["mass_flow_rate_ci95_batch_means"] <= TARGET * e["mass_flow_rate"]
        assert e["stopping_rule"]["target_fraction"] == TARGET


def test_rule_off_and_too_early():
    t = S.poisson_times(RATE, 1.0, np.random.default_rng(1))
    assert StoppingRule(0.0).check(t, 1.0, 0.0, 1.0) == (False, None)
    assert StoppingRule(0.5, min_time=0.3).check(t[t < 0.2], 1.0, 0.0, 0.2) == (False, None)
    stop, est = StoppingRule(0.5, min_time=0.3).check(t, 1.0, 0.0, 1.0)   # a loose target: stop at once
    assert stop and est["mass_flow_rate_ci95"] == pytest.approx(0.5 * est["mass_flow_rate"])
    stop, est = StoppingRule(0.001).check(t, 1.0, 0.0, 1.0)               # unreachable: go on, raw estimate
    assert not stop and est is not None and "stopping_rule" not in est
    with pytest.raises(ValueError, match="internal_factor"):
        StoppingRule(0.03, internal_factor=1.5)


def test_min_window_crossings_holds_the_stop():
    """The window must hold min_window_crossings crossings after t_open before any stop."""
    t = S.poisson_times(RATE, 1.0, np.random.default_rng(2))
    n_after = int(np.count_nonzero(t >= 0.4))
    assert StoppingRule(0.5, min_window_crossings=n_after + 1).check(t, 1.0, 0.4, 1.0) == (False, None)
    stop, est = StoppingRule(0.5, min_window_crossings=n_after).check(t, 1.0, 0.4, 1.0)
    assert stop and est["stopping_rule"]["min_window_crossings"] == n_after
    with pytest.raises(ValueError, match="min_window_crossings"):
        StoppingRule(0.03, min_window_crossings=-1)


# ---- a stop the interval did not choose: the minimum window time set it -------------------
MIN_TIME_BINDING, N_REP_BINDING = 1.5, 400


@pytest.fixture(scope="module")
def stopped_at_minimum():
    """min_time = 1.5 s: the half-width there is ~0.5 (Poisson) to ~0.8 (correlated) of the
    internal target, so the rule fires at its first allowed check in most runs."""
    rule = StoppingRule(TARGET, min_time=MIN_TIME_BINDING)
    return {name: [run_stopping_rule(rule, gen(np.random.default_rng([909, i])), 1.0, T_MAX, CHECK)
                   for i in range(N_REP_BINDING)] for name, gen in STREAMS.items()}


@pytest.mark.parametrize("name", list(STREAMS))
def test_runs_stopped_by_the_minimum_time_report_their_batch_means_interval_honestly(stopped_at_minimum, name):
    """Runs whose stop came at the first check min_time allows with h well below the target
    report h itself (narrower than f W); the reported intervals of all runs still cover the
    true rate in >= 94 % (measured 0.948 Poisson, 0.968 correlated)."""
    runs = stopped_at_minimum[name]
    assert all(st for _, _, st in runs)
    exempt = [e for _, e, _ in runs if not e["stopping_rule"]["interval_chose_stop"]]
    assert len(exempt) >= 0.4 * N_REP_BINDING, (name, len(exempt))        # the exemption is exercised
    for t_stop, e, _ in runs:
        if not e["stopping_rule"]["interval_chose_stop"]:
            assert t_stop - CHECK < MIN_TIME_BINDING                       # the first check allowed
            assert e["mass_flow_rate_ci95"] == e["mass_flow_rate_ci95_batch_means"] < TARGET * e["mass_flow_rate"]
        else:
            assert e["mass_flow_rate_ci95"] == pytest.approx(TARGET * e["mass_flow_rate"])
    coverage = np.mean([abs(e["mass_flow_rate"] - RATE) <= e["mass_flow_rate_ci95"] for _, e, _ in runs])
    assert 0.94 <= coverage <= 0.995, f"{name}: coverage {coverage:.3f} on {N_REP_BINDING} stopped runs"


def test_first_time_check_and_the_margin():
    rule = StoppingRule(0.03, min_time=0.5)
    assert rule.first_time_check(0.5975 + 0.0024, 0.0975, 0.02, 9e-6)        # previous check at 0.58 < 0.5975
    assert not rule.first_time_check(0.5975 + 0.021, 0.0975, 0.02, 9e-6)     # previous check at 0.5985: allowed
    est = dict(mass_flow_rate=1.0, mass_flow_rate_ci95=0.004, dof=15)
    assert not rule.interval_chose_stop(est, True) and rule.interval_chose_stop(est, False)
    kappa = rule.factor(15)
    edge = kappa * 0.03 / (1 + 2 / np.sqrt(30))                                # h at the margin
    assert not rule.interval_chose_stop(dict(est, mass_flow_rate_ci95=0.999 * edge), True)
    assert rule.interval_chose_stop(dict(est, mass_flow_rate_ci95=1.001 * edge), True)
    rep = rule.report(dict(est, mass_flow_rate_ci95=1.001 * edge), True)
    assert rep["mass_flow_rate_ci95"] == pytest.approx(0.03) and rep["stopping_rule"]["interval_chose_stop"]
    rep = rule.report(est, True)
    assert rep["mass_flow_rate_ci95"] == 0.004 and "batch-means half-width" in rep["stopping_rule"]["reported"]
    with pytest.raises(ValueError, match="check_interval"):
        rule.first_time_check(0.6, 0.1, 0.0)
    with pytest.raises(ValueError, match="raw_margin_z"):
        StoppingRule(0.03, raw_margin_z=-1)

"""The interval stopping rule (tubeflow.flowrate.StoppingRule): records generated long and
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

from tubeflow.flowrate import StoppingRule, run_stopping_rule  # noqa: E402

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

"""Coverage of the flow-rate interval and false cuts of the steady-window detector, on
stationary synthetic crossing streams with a known long-run rate (planted answers).

Streams (tests/synthetic.py), 2000 crossings/s over 1 s, particle mass 1:
* Poisson (independent gaps);
* granular-like and correlated: a renewal stream with gamma gaps (regular = 0.5, more regular
  than Poisson at short times) in the time of a log-normal intensity exp(0.4 X - 0.08), X an
  Ornstein-Uhlenbeck process with correlation time 2 ms (long-run Fano factor ~1.8: the
  sqrt(N) interval of independent crossings covers only ~85 %);
* bursty: clustered (Neyman-Scott) arrivals, 6 crossings per cluster spread over ~3 ms
  (long-run Fano factor ~6; the sqrt(N) interval covers ~55 %).
Measured (3000 replicates, other seeds): 0.95, 0.954, 0.950. With a 5 ms correlation time
(log-intensity sd 0.3) the coverage is 0.935-0.947: the t-interval of skewed batch rates runs
slightly short; that case is reported, not asserted.
The interval must cover the true rate in >= 94 % of the replicates and not absurdly often
(<= 99.5 %, so a merely huge interval fails).
"""
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from tubeflow.core.flowrate import steady_flow_rate, steady_window_bins  # noqa: E402
from tubeflow.core.stats import batch_plan, integrated_autocorrelation_time, t975  # noqa: E402

RATE, T = 2000.0, 1.0
N_REP = 2000         # replicates per stream for the interval coverage (>= 200)
N_CUT = 200          # replicates per stream for the false-cut rate
STREAMS = {
    "poisson": lambda rng: S.poisson_times(RATE, T, rng),
    "correlated": lambda rng: S.ou_modulated_times(RATE, T, 0.002, 0.4, rng, regular=0.5),
    "clustered": lambda rng: S.clustered_times(RATE, T, 6, 0.003, rng),
}


@pytest.fixture(scope="module")
def records():
    return {name: [gen(np.random.default_rng([606, i])) for i in range(N_REP)]
            for name, gen in STREAMS.items()}


@pytest.fixture(scope="module")
def estimates(records):
    return {name: [steady_flow_rate(t, 1.0, t_start=0.0, t_end=T) for t in recs] for name, recs in records.items()}


@pytest.mark.parametrize("name", list(STREAMS))
def test_flow_rate_interval_covers_the_true_rate(estimates, name):
    est = estimates[name]
    hits = sum(abs(e["mass_flow_rate"] - RATE) <= e["mass_flow_rate_ci95"] for e in est)
    coverage = hits / len(est)
    assert len(est) == N_REP
    assert 0.94 <= coverage <= 0.995, f"{name}: coverage {coverage:.3f} on {N_REP} replicates"


@pytest.mark.parametrize("name", list(STREAMS))
def test_value_and_interval_from_one_estimator(estimates, name):
    for e in estimates[name][:20]:
        rates = np.array(e["batch_rates"])
        assert e["n_batches"] == rates.size and 5 <= e["n_batches"] <= 20 and e["dof"] == e["n_batches"] - 1
        assert e["mass_flow_rate"] == pytest.approx(rates.mean(), rel=1e-12)   # equal batches cover the window
        assert e["mass_flow_rate_ci95"] == pytest.approx(t975(e["dof"]) * rates.std(ddof=1) / np.sqrt(rates.size))
        t0, t1 = e["steady_window"]
        assert e["batch_length"] == pytest.approx((t1 - t0) / e["n_batches"])
        assert abs(e["slope_rate"] - RATE) < 0.2 * RATE and e["correlation_time"] > 0


def test_correlated_streams_get_longer_batches(estimates):
    bl = {name: np.mean([e["batch_length"] for e in est]) for name, est in estimates.items()}
    ct = {name: np.mean([e["correlation_time"] for e in est]) for name, est in estimates.items()}
    assert bl["clustered"] > 1.05 * bl["poisson"] and bl["correlated"] > bl["poisson"], bl
    assert ct["clustered"] > 1.5 * ct["poisson"] and ct["correlated"] > ct["poisson"], ct


def test_a_poisson_interval_would_fail_on_the_correlated_streams(records):
    # the streams are hard: the sqrt(N) (independent-crossing) interval undercovers them
    for name in ("correlated", "clustered"):
        hits = sum(abs(t.size / T - RATE) <= t975(None) * np.sqrt(t.size) / T for t in records[name])
        assert hits / len(records[name]) < 0.9, name


@pytest.mark.parametrize("name", list(STREAMS))
def test_steady_window_rarely_cuts_a_stationary_record(records, name):
    # "cut": the window loses more than one bin beyond the always-dropped opening bin
    cuts = 0
    for t in records[name][:N_CUT]:
        w = steady_window_bins(t, 1.0, t_start=0.0, t_end=T)
        assert w["i0"] >= 1
        lost = (w["n_bins"] - 1) - (w["i1"] - w["i0"] + 1)
        cuts += lost > 1
    assert cuts / N_CUT <= 0.05, f"{name}: {cuts} of {N_CUT} stationary records cut"


def test_integrated_autocorrelation_time_of_ar1():
    # AR(1) with coefficient phi: tau_int = (1 + phi) / (1 - phi)
    taus = [integrated_autocorrelation_time(S.ar1_series(20000, 1, 0.8, np.random.default_rng(s))[:, 0])["tau_int"]
            for s in range(5)]
    assert np.mean(taus) == pytest.approx(9.0, rel=0.15)
    white = integrated_autocorrelation_time(np.random.default_rng(1).standard_normal(20000))["tau_int"]
    assert white == pytest.approx(1.0, abs=0.1)


def test_batch_plan_rule():
    p = batch_plan(1000, 4.0)                     # wanted 20 samples -> 50 batches -> capped at 20
    assert p["n_batches"] == 20 and not p["short_batches"] and p["dof"] == 19
    p = batch_plan(1000, 16.0)                    # 80 samples -> 12 batches
    assert p["n_batches"] == 12 and p["batch_length"] == pytest.approx(1000 / 12)
    p = batch_plan(200, 10.0)                     # 4 wanted batches -> 10, flagged short
    assert p["n_batches"] == 10 and p["short_batches"]
    p = batch_plan(1000, 0.3, min_length=80)      # anti-correlated: tau floored at 1, min length rules
    assert p["n_batches"] == 12


# ------------------------------------------------------------------ slow fluctuations
# A recirculating discharge's flow rate also wanders slowly (drivers.window_study: correlation
# visible at 0.1-0.3 s in a 5-12 s record). Log-normal OU intensity, log-sd 0.15 / 0.1, correlation
# time 50 ms / 200 ms, windows of 5 s (1 % / 4 % of the window), 200 replicates each. Measured
# with these seeds: multi-level correlation time 0.965 / 0.935; the fine-level Sokal window alone
# (the estimator before) 0.95 / 0.845. At 10 % of the window (500 ms) 0.905 (before: 0.725): no
# estimator finds a correlation time reliably from a record only ten of them long, which is why
# the window study (drivers.window_study) sets the minimum window of a scene.
SLOW_T = 5.0


def _slow_coverage(tau_c, sigma, n=200, rate=2000.0):
    hits, nb = 0, []
    for i in range(n):
        t = S.ou_modulated_times(rate, SLOW_T, tau_c, sigma, np.random.default_rng([77, i]), regular=0.5)
        e = steady_flow_rate(t, 1.0, window=(0.0, SLOW_T))
        hits += abs(e["mass_flow_rate"] - rate) <= e["mass_flow_rate_ci95"]
        nb.append(e["n_batches"])
    return hits / n, float(np.mean(nb))


def test_slow_fluctuation_1_percent_of_the_window_is_covered():
    cov, nb = _slow_coverage(0.05, 0.15)
    assert cov >= 0.94 and nb < 18          # longer, fewer batches than for a fast stream


def test_slow_fluctuation_4_percent_of_the_window_is_nearly_covered():
    cov, nb = _slow_coverage(0.2, 0.1)
    assert cov >= 0.90 and nb < 10


def test_multilevel_correlation_time_finds_the_slow_scale():
    from tubeflow.core.flowrate import multilevel_correlation_time
    rng = np.random.default_rng(3)
    t = S.ou_modulated_times(2000.0, SLOW_T, 0.2, 0.15, rng, regular=0.5)
    delta = SLOW_T / 1000
    c = np.bincount((t / delta).astype(int), minlength=1000)[:1000]
    ml = multilevel_correlation_time(c, delta)
    fine = integrated_autocorrelation_time(c)["tau_int"] * delta
    assert ml["level"] > 0 and ml["correlation_time"] > 1.4 * fine      # measured 0.100 s vs 0.065 s
    # a Poisson stream: no coarse level is significant, the fine value stands
    tp = S.poisson_times(2000.0, SLOW_T, rng)
    cp = np.bincount((tp / delta).astype(int), minlength=1000)[:1000]
    assert multilevel_correlation_time(cp, delta)["level"] == 0

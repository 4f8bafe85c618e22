"""Flow rate: a series with a start-up transient and a dry end -> the steady window is found."""
import math
import os
import shutil
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.flowrate import batch_means, cumulative_mass, detect_steady_window, steady_flow_rate  # noqa: E402

M = S.particle_mass(0.001)
Q = 2e-3  # kg/s, about 970 particles/s


def transient_and_dry_end(t):
    """Ramp 0.2 Q -> Q over 0.1 s, steady to 0.8 s, then the funnel runs dry over 0.15 s."""
    r = np.where(t < 0.1, Q * (0.2 + 0.8 * t / 0.1), Q)
    return np.where(t > 0.8, Q * np.clip(1 - (t - 0.8) / 0.15, 0, 1), r)


@pytest.mark.parametrize("seed", range(6))
def test_steady_window_excludes_transient_and_dry_end(seed):
    rng = np.random.default_rng(seed)
    t = S.crossing_times(transient_and_dry_end, 0.0, 1.0, M, rng, regular=0.5)
    t0, t1 = detect_steady_window(t, M, t_start=0.0, t_end=1.0)
    assert 0.06 <= t0 <= 0.2, (t0, t1)     # the ramp (below 0.8 Q before t = 0.06) is cut
    assert 0.65 <= t1 <= 0.84, (t0, t1)    # the dry end (below 0.73 Q after 0.84 s) is cut
    res = steady_flow_rate(t, M, t_start=0.0, t_end=1.0)
    assert abs(res["mass_flow_rate"] - Q) <= max(res["mass_flow_rate_ci95"], 0.03 * Q) * 1.5
    assert res["steady_window"] == [t0, t1]


def test_steady_record_keeps_nearly_everything():
    rng = np.random.default_rng(11)
    t = S.crossing_times(lambda tt: Q + 0 * tt, 0.0, 1.0, M, rng)
    t0, t1 = detect_steady_window(t, M, t_start=0.0, t_end=1.0)
    assert t0 < 0.1 and t1 > 0.9


def test_batch_means_interval_covers_the_planted_rate():
    hits = 0
    for seed in range(100):
        rng = np.random.default_rng(100 + seed)
        t = S.crossing_times(lambda tt: Q + 0 * tt, 0.0, 1.0, M, rng, regular=0.5)
        bm = batch_means(t, M, 0.0, 1.0, n_batches=10)
        hits += abs(bm["rate"] - Q) <= bm["ci95"]
    assert 88 <= hits <= 100


def test_cumulative_mass_sorts():
    t, m = cumulative_mass([0.3, 0.1, 0.2], [1.0, 2.0, 3.0])
    assert list(t) == [0.1, 0.2, 0.3] and list(m) == [2.0, 5.0, 6.0]


def test_too_few_crossings_raise():
    with pytest.raises(ValueError, match="too few crossings"):
        detect_steady_window([0.1, 0.2], M)
    with pytest.raises(ValueError, match="empty window"):
        batch_means([0.1], M, 0.5, 0.5)


def test_a_bed_running_out_inside_the_middle_third_is_cut():
    """A batch bed that empties at 55 % of the record (the rate decays inside the middle third,
    beyond the outer-thirds tests) is cut where the decay starts, and the rate is the plateau's."""
    rng = np.random.default_rng(11)
    rate, t_dry, t_end = 3000.0, 0.165, 0.3          # particles/s; the decay starts at t_dry
    t = np.sort(rng.uniform(0.0, t_dry, rng.poisson(rate * t_dry)))
    # after t_dry the rate decays exponentially (time constant 25 ms)
    n_tail = rng.poisson(rate * 0.025)
    tail = t_dry + rng.exponential(0.025, n_tail)
    t = np.concatenate([t, tail[tail < t_end]])
    res = steady_flow_rate(t, 1.0, t_start=0.0, t_end=t_end)
    assert res["steady_window"][1] <= t_dry + 0.02
    assert abs(res["mass_flow_rate"] - rate) <= max(res["mass_flow_rate_ci95"], 0.05 * rate)


@pytest.mark.parametrize("stop_after_minimum, widened, check_time", [(0.01, False, None), (0.03, True, None),
                                                                    (0.021, True, None), (0.021, False, 0.019)])
def test_a_run_stopped_by_the_interval_rule_reports_per_the_rule(tmp_path, stop_after_minimum, widened, check_time):
    """postproc reads a stop by the interval rule from summary.json: at the first check the
    minimum window time allowed (stop 0.01 s after it, checks every 0.02 s) with h well below
    the 10 % target it reports h; one check later it reports max(h, f W) = f W. A run that ended
    0.021 s after the minimum counts as a later check from its end time alone, but as the first
    when the summary has the scene's own check time (0.019 s after the minimum)."""
    import json
    from postproc.io import load_run
    from postproc.report import Options, analyse_run
    folder = S.discharge_run(str(tmp_path / "run"), 0.004, 4e-3, np.random.default_rng(5), duration=1.0)
    path = os.path.join(folder, "summary.json")
    with open(path) as fh:
        summary = json.load(fh)
    t_open, min_time = 0.05, 0.9 - stop_after_minimum
    summary.update(stop_reason="ci_target", estimate_start_time=t_open, t_simulated=t_open + min_time + stop_after_minimum,
                   parameters=dict(target_ci95_fraction=0.10, min_discharge_time=min_time, stop_check_interval=0.02))
    if check_time is not None:
        summary.update(stop_check_time=t_open + min_time + check_time, stop_check_period=0.02)
    with open(path, "w") as fh:
        json.dump(summary, fh)
    rec = analyse_run(load_run(folder), {"flowrate"}, Options()).record
    h, w = rec["mass_flow_rate_ci95_batch_means"], rec["mass_flow_rate"]
    assert h < 0.5 * 0.10 * w                                    # well below the target
    assert rec["mass_flow_rate_ci95"] == pytest.approx(0.10 * w if widened else h)
    assert ("max(batch means" in rec["mass_flow_rate_interval"]) == widened


# ------------------------------------------------------------------ flow rate while the funnel empties
def _draining(rng, elasticity=0.0, correlated=False, T=0.3, rate0=5400.0, n0=13000.0, mass=4.45e-7):
    """Crossing times of a batch discharge whose rate depends on the inventory N as
    rate0 (1 + elasticity (N / n0 - 1)), N draining by one per crossing; optionally modulated by
    an Ornstein-Uhlenbeck factor (correlation time 2 ms, 25 %). Returns times, level times,
    levels (sampled every 5 ms, as the scene's slab samples)."""
    dt = 1e-4
    grid = np.arange(0.0, T, dt)
    mod = np.ones_like(grid)
    if correlated:
        x, a = 0.0, math.exp(-dt / 2e-3)
        for i in range(grid.size):
            x = a * x + math.sqrt(1 - a * a) * rng.standard_normal()
            mod[i] = max(0.0, 1.0 + 0.25 * x)
    times, n, level = [], n0, np.empty_like(grid)
    for i, t in enumerate(grid):
        level[i] = n
        k = rng.poisson(rate0 * (1.0 + elasticity * (n / n0 - 1.0)) * mod[i] * dt)
        if k:
            times.extend(t + dt * rng.random(k))
            n -= k
    keep = np.arange(0, grid.size, 50)
    return np.sort(np.array(times)), grid[keep], level[keep], mass


@pytest.mark.parametrize("correlated", [False, True])
def test_flow_rate_against_level_covers_a_constant_flow(correlated):
    from postproc.flowrate import flow_rate_against_level
    rng = np.random.default_rng(7 if correlated else 3)
    n_rep, hits = 500, 0
    for _ in range(n_rep):
        t, lt, lv, m = _draining(rng, correlated=correlated)
        r = flow_rate_against_level(t, m, (0.0, 0.3), 10, lt, lv)
        assert r["available"] and r["inventory_first"] > r["inventory_last"]
        hits += abs(r["relative_change"]) <= r["relative_change_ci95"]
    assert 0.935 <= hits / n_rep <= 0.985, f"coverage {hits / n_rep:.3f} of {n_rep}"


def test_flow_rate_against_level_recovers_a_planted_dependence():
    from postproc.flowrate import flow_rate_against_level
    rng = np.random.default_rng(11)
    n_rep, hits, est = 300, 0, []
    for _ in range(n_rep):
        t, lt, lv, m = _draining(rng, elasticity=2.0)
        r = flow_rate_against_level(t, m, (0.0, 0.3), 10, lt, lv)
        hits += abs(r["fill_elasticity"] - 2.0) <= r["fill_elasticity_ci95"]
        est.append(r["fill_elasticity"])
    assert 0.93 <= hits / n_rep <= 0.985, f"coverage {hits / n_rep:.3f} of {n_rep}"
    assert abs(np.mean(est) - 2.0) < 0.1 * np.std(est) * 3 + 0.05


def test_flow_rate_against_level_needs_batches_and_a_changing_level():
    from postproc.flowrate import flow_rate_against_level
    t = np.linspace(0, 0.3, 1000)
    assert not flow_rate_against_level(t, 1e-6, (0, 0.3), 3, t, t)["available"]
    assert not flow_rate_against_level(t, 1e-6, (0, 0.3), 10, t, np.ones_like(t))["available"]


@pytest.mark.skipif(not os.path.exists(shutil.which("yade") or "/usr/bin/yade"), reason="YADE is not installed")
def test_flow_rate_against_level_on_a_real_batch_discharge(tiny_sweep):
    """The tiny batch scene's funnel drains during the window: the inventory read from the slab
    samples falls, and the analysis returns a finite slope with its interval."""
    from postproc.flowrate import analyse_flow_rate, analyse_flow_rate_vs_level
    from postproc.io import load_run
    run = load_run(str(tiny_sweep / "orifice_0.00500"))
    fr = analyse_flow_rate(run.samples)
    r = analyse_flow_rate_vs_level(run.samples, fr)
    assert r["available"], r
    assert r["inventory_first"] > r["inventory_last"] >= 0
    assert math.isfinite(r["slope"]) and r["slope_ci95"] > 0 and r["n_batches"] == fr["n_batches"]
    assert r["mass_flow_rate"] == pytest.approx(fr["mass_flow_rate"], rel=0.05)

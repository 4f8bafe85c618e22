"""Slow-drift check (postproc.window_study): on a stationary stream short segments' intervals
describe their scatter (R ~ 1, leave-one-out coverage ~ 95 %); a planted slow modulation of the
rate makes short segments over-dispersed (R > 1) and the recommended minimum window longer."""
import numpy as np
import pytest

from postproc.window_study import segment_estimates, window_study

RATE, MASS = 3300.0, 1.309e-6          # crossings/s and kg per particle: the quick 5.5 mm case
DURATION = 12.0


def stream(rng, modulation=0.0, period=4.0):
    """Inhomogeneous Poisson crossings by thinning: rate RATE (1 + modulation sin(2 pi t / period))."""
    top = RATE * (1 + abs(modulation))
    t = np.cumsum(rng.exponential(1.0 / top, size=int(top * DURATION * 1.2)))
    t = t[t < DURATION]
    keep = rng.random(t.size) < (1 + modulation * np.sin(2 * np.pi * t / period)) / (1 + abs(modulation))
    return t[keep]


def test_segments_tile_the_record():
    t = stream(np.random.default_rng(1))
    seg = segment_estimates(t, MASS, 0.0, DURATION, 0.5)
    assert len(seg) == 24 and seg[0]["t0"] == 0.0 and seg[-1]["t1"] == pytest.approx(12.0)
    total = sum(s["rate"] * 0.5 for s in seg)
    assert total == pytest.approx(t.size * MASS, rel=1e-9)      # every crossing in exactly one segment


def test_stationary_stream_is_consistent_at_every_window():
    ratios, cover = [], []
    for seed in range(20):
        res = window_study(stream(np.random.default_rng(10 + seed)), MASS, 0.0, DURATION, [0.25, 0.5, 1.0, 2.0],
                           inventory_mass=2104 * MASS)
        ratios += [r["dispersion_ratio"] for r in res["rows"]]
        cover += [r["coverage"] for r in res["rows"]]
    assert 0.85 <= np.mean(ratios) <= 1.15
    assert np.mean(cover) >= 0.92


def test_slow_modulation_is_seen_by_short_windows():
    res = window_study(stream(np.random.default_rng(3), modulation=0.10), MASS, 0.0, DURATION, [0.25, 0.5, 1.0, 2.0])
    short = res["rows"][0]
    assert short["dispersion_ratio_ci95"][0] > 1.0 and not short["consistent"]
    assert short["coverage"] < 0.8
    # a 10 % modulation with a 4 s period: no window shorter than the period is honest here
    assert res["recommended_min_window"] is None or res["recommended_min_window"] >= 2.0


def test_bad_segment_length():
    with pytest.raises(ValueError, match="segment_length"):
        segment_estimates([0.1, 0.2], MASS, 0.0, 1.0, 0.0)

"""Coverage of the density-wave intervals on planted answers (postproc.waves).

* Wave speed and amplitude growth: a travelling wave f(t, z) = exp(g z) (s(t - z/c) + noise),
  s a stationary sum of 30 random-phase sinusoids (2-30 Hz, or 1-8 Hz: periods up to a block),
  c = 1.7 m/s upward, g = 5 1/m, slabs 2 mm, samples 2 ms, 1 s — the long tube's sampling.
  Measured (50 / 40 replicates): the speed interval and the growth interval covered 100 % in
  every scenario (they are conservative: the larger of the fit's and the time blocks' interval).
* Fano factor and std of q high in the tube: doubly stochastic Poisson counts per 10 ms
  interval, intensity 1500 /s x exp(0.5 X - 0.125), X an Ornstein-Uhlenbeck process with
  correlation time 0.1 / 5 / 20 / 50 ms, 1 s windows, 10 heights sharing the intensity (a
  coherent wave); the true values from one 2000 s stream. Measured (400 replicates) with the
  calibrated log-jackknife: 0.98-0.99 / 0.96-1.0 / 0.96 / 0.94-0.955 (the earlier t-interval over
  per-block values: 0.91 / 0.84 / 0.75 at 5 / 20 / 50 ms).
"""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(__file__)))
from postproc.waves import block_growth, count_block_statistics, count_statistics, wave_speed  # noqa: E402

C_TRUE, G_TRUE = 1.7, 5.0


def travelling_wave(rng, n_t=400, dt=0.002, n_z=40, dz=0.002, noise=0.5, band=(2.0, 30.0), n_modes=30):
    t = np.arange(n_t) * dt
    z = (np.arange(n_z) + 0.5) * dz
    fr, ph, am = rng.uniform(*band, n_modes), rng.uniform(0, 2 * np.pi, n_modes), rng.normal(size=n_modes)
    arg = t[:, None] - z[None, :] / C_TRUE
    s = sum(am[k] * np.sin(2 * np.pi * fr[k] * arg + ph[k]) for k in range(n_modes)) / math.sqrt(n_modes / 2)
    return t, z, np.exp(G_TRUE * z)[None, :] * (s + noise * rng.normal(size=s.shape))


@pytest.mark.parametrize("band", [(2.0, 30.0), (1.0, 8.0)])
def test_wave_speed_and_growth_intervals_cover(band):
    rng = np.random.default_rng(int(10 * band[0]))
    n, found, cover_c, cover_g = 30, 0, 0, 0
    for _ in range(n):
        t, z, f = travelling_wave(rng, band=band)
        w = wave_speed(t, z, f)
        if w.get("speed") is not None:
            found += 1
            cover_c += abs(w["speed"] - C_TRUE) <= w["speed_ci95"]
            assert w["direction"] == "upward"
        b = block_growth(z, [f[i] for i in np.array_split(np.arange(t.size), 4)])
        cover_g += abs(b["growth_rate"] - G_TRUE) <= b["growth_rate_ci95"]
    assert found >= 0.9 * n
    assert cover_c / found >= 0.94 and cover_g / n >= 0.94


def _ou(rng, n, dt, tau):
    a = math.exp(-dt / tau)
    e = rng.normal(size=n) * math.sqrt(1 - a * a)
    x = np.empty(n)
    x[0] = rng.normal()
    for i in range(1, n):
        x[i] = a * x[i - 1] + e[i]
    return x


def bursty_counts(rng, n_int, tau, interval=0.01, rate=1500.0, sigma=0.5, n_z=10, sub=10):
    x = _ou(rng, n_int * sub, interval / sub, tau)
    lam = rate * np.exp(sigma * x - 0.5 * sigma ** 2)
    mu = lam.reshape(n_int, sub).mean(axis=1) * interval
    return rng.poisson(mu[:, None] * np.ones(n_z)[None, :])


@pytest.mark.parametrize("tau", [1e-4, 0.005, 0.02])
def test_fano_and_flow_std_intervals_cover_correlated_counts(tau):
    rng = np.random.default_rng(int(1e5 * tau) + 1)
    truth = count_statistics(bursty_counts(rng, 200_000, tau, n_z=2), 0.01, 1.0)
    true_f, true_s = float(np.mean(truth["fano"])), float(np.mean(truth["flow_std"]))
    n, cf, cs = 200, 0, 0
    for _ in range(n):
        b = count_block_statistics(bursty_counts(rng, 100, tau), 0.01, 1.0, n_blocks=4)
        cf += b["fano_top_ci95_low"] <= true_f <= b["fano_top_ci95_high"]
        cs += b["flow_std_top_ci95_low"] <= true_s <= b["flow_std_top_ci95_high"]
        assert b["fano_top_ci95"] == pytest.approx(0.5 * (b["fano_top_ci95_high"] - b["fano_top_ci95_low"]))
    # one quantile for every correlation time: conservative where the correlation is short
    assert 0.94 <= cf / n <= 0.999
    assert 0.94 <= cs / n <= 0.999


def test_poisson_counts_give_fano_one_inside_the_interval():
    rng = np.random.default_rng(5)
    b = count_block_statistics(rng.poisson(15.0, size=(400, 10)), 0.01, 1.0)
    assert b["fano_bottom_ci95_low"] <= 1.0 <= b["fano_bottom_ci95_high"]
    assert b["fano_top"] == pytest.approx(1.0, abs=0.15)

"""Density waves: a travelling wave with known speed and amplitude growth, written as slab
samples in the documented layout, is recovered (speed with direction, growth rate)."""
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.io import SampleFile  # noqa: E402
from postproc.waves import amplitude_growth, analyse_waves, wave_speed  # noqa: E402

SPEED, GROWTH, WAVELENGTH, AMP0 = 0.25, 12.0, 0.04, 0.008  # m/s upward, 1/m, m, 1


def wave_file(tmp_path, speed=SPEED, seed=0):
    rng = np.random.default_rng(seed)
    geo = S.geometry(tube_diameter=0.007747, tube_length=0.15, particle_diameter=0.0005)
    arrays = S.geometry_arrays(geo, n_segments=10, slab_height=0.003)
    ts = np.arange(0.0, 1.0, 0.002)
    k = 2 * np.pi / WAVELENGTH
    noise = lambda shape: 0.0005 * rng.standard_normal(shape)
    phi = lambda z, t: 0.6 + AMP0 * np.exp(GROWTH * z) * np.sin(k * (z - speed * t)) + noise(np.shape(z))
    q0 = 3e-3 / geo["density"]
    flow = lambda z, t: q0 * (1 + 0.5 * np.exp(GROWTH * z) / np.exp(GROWTH * 0.15) * np.sin(k * (z - speed * t)))
    tables = dict(slab_samples=S.slab_samples(ts, arrays, phi, flow, geo["particle_diameter"]))
    return S.write_samples(str(tmp_path / f"w{seed}.h5"), "discharge", geo, arrays, tables)


def test_travelling_wave_speed_and_growth(tmp_path):
    res = analyse_waves(SampleFile(wave_file(tmp_path)), window=[0.0, 1.0])
    sp = res["speed"]
    assert sp["direction"] == "upward"
    assert abs(sp["speed"] - SPEED) <= max(sp["speed_ci95"], 0.005 * SPEED)
    assert sp["speed_ci95"] < 0.1 * SPEED
    g = res["phi_growth"]
    assert abs(g["growth_rate"] - GROWTH) <= max(g["growth_rate_ci95"], 0.5)
    assert res["long_tube"] is True
    # axial statistics: the time mean stays uniform, the fluctuations grow with height
    st = res["phi_stats"]
    assert np.allclose(st["mean"], 0.6, atol=0.003)
    assert st["std"][-1] > 4 * st["std"][0]
    assert (st["max"] >= st["mean"]).all() and (st["min"] <= st["mean"]).all()
    assert res["flow_max_over_mean"] > 1.3


def test_downward_wave_sign():
    t = np.arange(0, 1, 0.002)
    z = np.arange(0.0015, 0.15, 0.003)
    T, Zm = np.meshgrid(t, z, indexing="ij")
    f = np.sin(2 * np.pi / WAVELENGTH * (Zm + 0.4 * T))
    sp = wave_speed(t, z, f)
    assert sp["direction"] == "downward" and sp["speed"] == pytest.approx(-0.4, rel=0.03)


def test_no_wave_in_noise():
    rng = np.random.default_rng(4)
    sp = wave_speed(np.arange(0, 1, 0.005), np.arange(10) * 0.002, rng.standard_normal((200, 10)))
    assert sp["speed"] is None and "no coherent" in sp["reason"]


def test_amplitude_growth_exact():
    z = np.linspace(0, 0.1, 8)
    g = amplitude_growth(z, 0.01 * np.exp(7.0 * z))
    assert g["growth_rate"] == pytest.approx(7.0, rel=1e-9)
    assert g["amplitude_ratio"] == pytest.approx(np.exp(0.7), rel=1e-9)


# --- local flow rate from boundary crossings (schema 3) ----------------------------------
RATE = 2.0e-3            # kg/s planted mean flow rate


def crossing_file(tmp_path, name, seed=0, amplitude=0.0, speed=0.5, wavelength=0.03, top_factor=1.0,
                  duration=2.0, dt=0.002):
    """Net downward crossings of every slab's lower boundary: Poisson counts per sample
    interval with a rate RATE (1 + amplitude sin(k (z - speed t))) (travelling upward for
    speed > 0); ``top_factor`` scales the rate in the upper half of the tube (a planted
    mass-balance violation)."""
    rng = np.random.default_rng(seed)
    geo = S.geometry(tube_diameter=0.007, tube_length=0.12, particle_diameter=0.001)
    arrays = S.geometry_arrays(geo, n_segments=6, slab_height=0.002)
    ts = np.arange(0.0, duration, dt)
    zl = arrays["slab_z_lower"]
    m = S.particle_mass(geo["particle_diameter"])
    k = 2 * np.pi / wavelength
    Z, T = np.meshgrid(zl, ts[1:])
    lam = RATE / m * dt * (1 + amplitude * np.sin(k * (Z - speed * T)))
    lam = lam * np.where(Z > 0.06, top_factor, 1.0)
    counts = rng.poisson(np.clip(lam, 0, None))
    cum = np.vstack([np.zeros((1, zl.size), np.int64), np.cumsum(counts, axis=0)])
    sl = S.slab_samples(ts, arrays, lambda z, t: 0.6 + 0 * z, lambda z, t: 0 * z + RATE / geo["density"],
                        geo["particle_diameter"])
    sl["down_crossings"] = cum
    sl["up_crossings"] = np.zeros_like(cum)
    return SampleFile(S.write_samples(str(tmp_path / f"{name}.h5"), "discharge", geo, arrays, dict(slab_samples=sl)))


def test_crossing_flux_recovers_planted_rate_and_balance(tmp_path):
    res = analyse_waves(crossing_file(tmp_path, "steady"), window=[0.0, 2.0])
    assert res["flow_source"] == "crossings"
    mb = res["mass_balance"]
    assert abs(mb["flow_mean"][0] - RATE) <= mb["flow_mean_ci95"][0]
    assert mb["balanced"] is True and mb["fraction_within"] >= 0.9
    # the slabs' mean axial velocity from the planted volume flux: v = -Q / (phi A)
    area = np.pi * 0.0035 ** 2
    assert np.allclose(res["axial_velocity_stats"]["mean"], -RATE / S.DENSITY / (0.6 * area), rtol=1e-6)
    assert np.allclose(res["centreline_velocity_stats"]["mean"], 0.0)      # the synthetic writer zero-fills it
    c = res["counts"]
    # Poisson counting: Fano factor 1, max/mean and empty intervals as the Poisson baseline
    assert np.nanmean(c["fano"]) == pytest.approx(1.0, abs=0.08)
    assert np.nanmedian(c["max_over_mean"] / c["max_over_mean_poisson"]) == pytest.approx(1.0, abs=0.15)
    # no wave planted: no dominant frequency, no coherent speed, no growth claimed
    assert res["frequency"]["frequency"] is None
    assert res["flow_speed"]["speed"] is None
    assert not res["flow_growth"]["distinguishable_from_zero"]


def test_planted_imbalance_is_detected(tmp_path):
    mb = analyse_waves(crossing_file(tmp_path, "leaky", top_factor=0.9), window=[0.0, 2.0])["mass_balance"]
    assert mb["balanced"] is False
    upper = mb["z"] > 0.06
    assert np.median(mb["flow_mean"][upper]) / RATE == pytest.approx(0.9, abs=0.02)
    # the paired difference carries the plate's own counting error (2-3 % here)
    assert np.median(mb["difference"][upper]) / mb["flow_mean"][0] == pytest.approx(-0.1, abs=0.04)


def test_planted_travelling_flux_wave(tmp_path):
    speed, wavelength = 0.5, 0.03
    res = analyse_waves(crossing_file(tmp_path, "wave", amplitude=0.8, speed=speed, wavelength=wavelength),
                        window=[0.0, 2.0], flow_average_time=0.002)
    fr = res["frequency"]
    assert fr["frequency"] == pytest.approx(speed / wavelength, abs=max(fr["frequency_ci95"], fr["resolution"]))
    sp = res["flow_speed"]
    assert sp["direction"] == "upward"
    assert abs(sp["speed"] - speed) <= max(sp["speed_ci95"], 0.05 * speed)
    assert np.nanmean(res["counts"]["fano"]) > 1.2      # bunching beyond counting noise


def test_growth_false_alarm_rate_on_noise(tmp_path):
    """No growth planted: the block interval claims a growth at most ~10 % of the time."""
    claims = 0
    n = 20
    for seed in range(n):
        g = analyse_waves(crossing_file(tmp_path, f"n{seed}", seed=seed + 10, duration=1.0), window=[0.0, 1.0])["flow_growth"]
        claims += bool(g["distinguishable_from_zero"])
    assert claims <= 3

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

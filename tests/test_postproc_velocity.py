"""Radial velocity profile: a planted Gaussian (eq. 22) with known A, B, Y, Z, written as
measuring-plane crossings in the documented layout, is recovered from the file."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.io import SampleFile  # noqa: E402
from postproc.velocity import (analyse_velocity_profile, fit_gaussian_profile, gaussian_profile,  # noqa: E402
                               profile_characteristics, ring_edges, ring_velocity_profile)

A, B, Y, Z = 0.05, 0.0005, 0.0035, 0.008   # m/s, m, m, m/s
R, D = 0.005, 0.001


def test_ring_edges_thinner_near_the_wall():
    e = ring_edges(R, D, core_width=0.5, wall_width=0.25, wall_zone=2.0)
    w = np.diff(e)
    assert e[0] == 0 and e[-1] == pytest.approx(R)
    assert np.allclose(w[e[:-1] >= R - 2 * D - 1e-12], 0.25 * D)
    assert np.allclose(w[e[1:] <= R - 2 * D + 1e-12], 0.5 * D)
    with pytest.raises(ValueError, match="wall_width"):
        ring_edges(R, D, wall_width=0)


def test_harmonic_mean_recovers_number_density_velocity():
    # flux-weighted crossings: the arithmetic mean is biased high, the harmonic one is not
    rng = np.random.default_rng(0)
    pc = S.plane_crossings(lambda r: 0.1 + 0 * r, R, D / 2, 1.0, 20000, rng, rel_noise=0.3)
    e = np.array([0.0, R])
    h = ring_velocity_profile(pc["r"], pc["vz"], pc["time"], e)
    a = ring_velocity_profile(pc["r"], pc["vz"], pc["time"], e, average="arithmetic")
    assert h["velocity"][0] == pytest.approx(0.1, rel=0.01)
    assert a["velocity"][0] == pytest.approx(0.1 * (1 + 0.3 ** 2), rel=0.02)  # E_flux[v] = E[v²]/E[v]


def test_planted_gaussian_recovered_from_file(tmp_path):
    rng = np.random.default_rng(1)
    geo = S.geometry(orifice_diameter=0.005)
    arrays = S.geometry_arrays(geo)
    pc = S.plane_crossings(lambda r: gaussian_profile(r, A, B, Y, Z), R, D / 2, 1.0, 40000, rng)
    path = S.write_samples(str(tmp_path / "samples.h5"), "discharge", geo, arrays, dict(plane_crossings=pc))
    res = analyse_velocity_profile(SampleFile(path), window=[0.0, 1.0])
    g = res["gaussian"]
    assert g["r2"] > 0.995
    for name, true in zip("ABYZ", (A, B, Y, Z)):
        assert abs(g[name] - true) <= max(g["ci95"][name], 0.02 * abs(true) + 1e-5) * 1.5, (name, g[name], true)
    assert abs(g["A"] - A) / A < 0.05 and abs(g["Y"] - Y) / Y < 0.05 and abs(g["Z"] - Z) / Z < 0.1


def test_characteristics_of_an_exact_gaussian():
    r = np.linspace(0, R - D / 2, 12)
    fit = fit_gaussian_profile(r, gaussian_profile(r, A, B, Y, Z), tube_radius=R)
    assert fit["r2"] == pytest.approx(1.0, abs=1e-9)
    ch = profile_characteristics(fit, R, D, mass_flow_rate=1e-3, bulk_density=2400.0)
    rs = R - D / 2
    assert ch["slip_velocity"] == pytest.approx(gaussian_profile(rs, A, B, Y, Z), rel=1e-6)
    # B > 0: the maximum lies at r = B, off the axis
    assert ch["centre_velocity"] == pytest.approx(A + Z, rel=1e-6)
    assert ch["axis_velocity"] == pytest.approx(gaussian_profile(0.0, A, B, Y, Z), rel=1e-6)
    assert ch["wall_shear_rate"] == pytest.approx(abs(2 * A * (rs - B) / Y ** 2 * math.exp(-((rs - B) / Y) ** 2)), rel=1e-6)
    assert ch["mean_velocity_from_flow_rate"] == pytest.approx(1e-3 / (2400.0 * math.pi * R ** 2))
    # band: where the normalised profile reaches 0.9, found independently by bisection
    vs, vc = ch["slip_velocity"], ch["centre_velocity"]
    lo, hi = B, rs
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if (gaussian_profile(mid, A, B, Y, Z) - vs) / (vc - vs) > 0.9:
            lo = mid
        else:
            hi = mid
    assert ch["shear_band_thickness_d"] == pytest.approx((rs - lo) / D, abs=2e-3)


def test_too_few_rings():
    with pytest.raises(ValueError, match="at least 5 rings"):
        fit_gaussian_profile([0, 1e-3, 2e-3], [1, 1, 1])

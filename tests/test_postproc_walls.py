"""Walls: a Janssen profile (eq. 24) with known mu_eff and saturation length, written as wall
forces in the documented layout, is recovered with its interval; eq. 23 in the saturated zone."""
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.io import SampleFile  # noqa: E402
from postproc.walls import analyse_walls, fit_janssen, janssen_wall_stress, mohr_coulomb_friction  # noqa: E402

MU, LAM, TOP = 0.35, 0.006, 20.0
RHO_B, R = 0.6 * 3934.06, 0.005


def test_eq24_limits():
    # K = 1 (lambda = R / (2 mu)): the thesis' eq. 24 exactly
    z = np.array([0.0, 0.001, 1.0])
    p = janssen_wall_stress(z, MU, R / (2 * MU), RHO_B, S.G, R)
    want = RHO_B * S.G * R / (2 * MU) * (1 - np.exp(-2 * MU * z / R))
    assert p == pytest.approx(want, rel=1e-12)
    assert mohr_coulomb_friction(2.0, 4.0) == pytest.approx(0.5)


def make_file(tmp_path, seed=0, rel_noise=0.03, top=TOP):
    rng = np.random.default_rng(seed)
    geo = S.geometry(tube_length=0.05, orifice_diameter=0.004)
    arrays = S.geometry_arrays(geo, n_segments=25)
    L = geo["tube_length"]
    sig = lambda z: S.janssen(L - z, MU, LAM, RHO_B, S.G, R, top)
    ts = np.arange(0, 0.5, 0.005)
    tables = dict(wall_samples=S.wall_samples(ts, arrays, sig, lambda z: MU * sig(z), rng, rel_noise=rel_noise))
    return S.write_samples(str(tmp_path / f"samples{seed}.h5"), "discharge", geo, arrays, tables)


def test_planted_janssen_recovered_within_interval(tmp_path):
    res = analyse_walls(SampleFile(make_file(tmp_path)), RHO_B, window=[0.0, 0.5])
    j = res["janssen"]
    assert abs(j["mu_eff"] - MU) <= j["mu_eff_ci95"] and j["mu_eff_ci95"] < 0.02
    assert abs(j["saturation_length"] - LAM) <= j["saturation_length_ci95"] and j["saturation_length_ci95"] < 0.001
    assert abs(j["top_stress"] - TOP) <= j["top_stress_ci95"]
    assert j["saturation_stress"] == pytest.approx(RHO_B * S.G * R / (2 * MU), rel=0.02)
    # eq. 23 in the saturated zone (depth >= 3 lambda)
    assert res["saturated"] is True
    assert res["saturated_zone_depth"][0] >= 3 * j["saturation_length"]
    assert abs(res["mu_eff"] - MU) <= max(res["mu_eff_ci95"], 0.005)
    # the segments within one orifice diameter of the plate are not fitted
    prof = res["profile"]
    assert not prof["used_in_fit"][prof["z"] < 0.004].any() and prof["used_in_fit"][prof["z"] > 0.004].all()


def test_interval_coverage_over_repeats(tmp_path):
    hits = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        depth = np.linspace(0.001, 0.05, 20)
        true = S.janssen(depth, MU, LAM, RHO_B, S.G, R, TOP)
        sd = 0.02 * true + 0.5
        s = true + sd * rng.standard_normal(depth.size)
        j = fit_janssen(depth, s, RHO_B, S.G, R, 1.96 * sd)
        hits += abs(j["mu_eff"] - MU) <= j["mu_eff_ci95"] and abs(j["saturation_length"] - LAM) <= j["saturation_length_ci95"]
    assert hits >= 16


def test_short_tube_not_saturated(tmp_path):
    rng = np.random.default_rng(1)
    geo = S.geometry(tube_length=0.01, orifice_diameter=0.004)
    arrays = S.geometry_arrays(geo, n_segments=10)
    sig = lambda z: S.janssen(0.01 - z, MU, LAM, RHO_B, S.G, R)
    ts = np.arange(0, 0.2, 0.005)
    path = S.write_samples(str(tmp_path / "s.h5"), "discharge", geo, arrays,
                           dict(wall_samples=S.wall_samples(ts, arrays, sig, lambda z: MU * sig(z), rng)))
    res = analyse_walls(SampleFile(path), RHO_B, exclude_bottom=0.0)
    assert res["saturated"] is False and res["mu_eff"] == pytest.approx(MU, abs=0.02)


def test_orifice_zone_cut_sensitivity_is_reported_and_covers_on_eq24_data(tmp_path):
    """The fit repeated with 1-3 tube diameters cut at the bottom: on planted eq. 24 profiles
    (no orifice disturbance) every cut's interval covers the planted lambda (30 draws; measured
    59/60/57 of 60 for 1/2/3 D, seeds 0-59), so a cut that moves lambda on real data means the
    profile departs from eq. 24 there, not noise."""
    hits, n = {1: 0, 2: 0, 3: 0}, 30
    for seed in range(n):
        j = analyse_walls(SampleFile(make_file(tmp_path, seed=seed)), RHO_B, window=[0.0, 0.5])["janssen"]
        for k in hits:
            assert f"saturation_length_exclude_{k}D" in j
            hits[k] += abs(j[f"saturation_length_exclude_{k}D"] - LAM) <= j[f"saturation_length_exclude_{k}D_ci95"]
    assert all(h >= 25 for h in hits.values()), hits


def sunk_bed_file(tmp_path, seed, surface):
    """Eq. 24 as written (zero stress at the free surface) below a surface ``surface`` that
    sank into the 50 mm tube; nothing above it."""
    rng = np.random.default_rng(seed)
    geo = S.geometry(tube_length=0.05, orifice_diameter=0.004)
    arrays = S.geometry_arrays(geo, n_segments=25)
    sig = lambda z: np.where(z < surface, S.janssen(np.clip(surface - z, 0, None), MU, LAM, RHO_B, S.G, R, 0.0), 0.0)
    ts = np.arange(0, 0.5, 0.005)
    tables = dict(wall_samples=S.wall_samples(ts, arrays, sig, lambda z: MU * sig(z), rng, rel_noise=0.03))
    return S.write_samples(str(tmp_path / f"sunk{seed}.h5"), "discharge", geo, arrays, tables)


def test_depth_from_a_sunk_free_surface_recovers_eq24(tmp_path):
    """A bed whose surface sank 5 mm into the tube: with depth from the surface (segments wholly
    below it, sigma_0 = 0, eq. 24 as written) lambda and mu_eff are recovered within their
    intervals (coverage over 20 draws; measured 55 and 54 of 60 for lambda and mu_eff, seeds
    100-159); the tube-top fit is offset instead (sigma_0 < 0 stands in for the empty top, and
    lambda comes out 1.7 x the planted one). A full tube (surface at the top) adds no
    free-surface fit."""
    surface, n = 0.045, 20
    hits = dict(lam=0, mu=0)
    tops = []
    for seed in range(n):
        j = analyse_walls(SampleFile(sunk_bed_file(tmp_path, seed, surface)), RHO_B, window=[0.0, 0.5],
                          surface_height=surface)["janssen"]
        assert j["free_surface_height"] == surface
        assert j["free_surface_n_points"] == sum(1 for zu in np.linspace(0, 0.05, 26)[1:] if zu <= surface + 1e-12
                                                 and zu - 0.002 >= 0.004 - 1e-12)
        hits["lam"] += abs(j["free_surface_saturation_length"] - LAM) <= j["free_surface_saturation_length_ci95"]
        hits["mu"] += abs(j["free_surface_mu_eff"] - MU) <= j["free_surface_mu_eff_ci95"]
        assert "free_surface_saturation_length_exclude_2D" in j
        tops.append(j["top_stress"])
    assert min(hits.values()) >= 16, hits
    assert np.median(tops) < 0          # the tube-top datum needs a negative inlet stress
    full = analyse_walls(SampleFile(make_file(tmp_path)), RHO_B, window=[0.0, 0.5], surface_height=0.0502)["janssen"]
    assert not any(k.startswith("free_surface") for k in full)

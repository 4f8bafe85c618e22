"""Coverage of the Janssen fit (eq. 24, postproc.walls) and of the Gaussian profile fit
(eq. 22 of the particle-centre radius seen through the solid-volume-weighted rings,
postproc.velocity.fit_gaussian_profile with the ring kernel, on ring-sample profiles,
postproc.profiles), of the slip velocity it gives and of the shear band read off the rings, on
synthetic time-correlated samples with planted profiles: 400 replicates each; every 95 %
interval must cover the planted value in >= 94 % and <= 99.5 %.

Noise (tests/synthetic.py): AR(1) in time (coefficient 0.6, tau_int = 4 samples), 400 samples,
a part common to the whole profile (the column loads and unloads together; the whole velocity
profile breathes with the flow) and a part per segment/ring. The common part is what the
one-fit covariance cannot see: that interval is shown to fail for mu_eff."""
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.profiles import ring_profiles  # noqa: E402
from postproc.velocity import (_band_of, fit_gaussian_profile, profile_characteristics, ring_edges,  # noqa: E402
                               ring_kernel, ring_mean_radius, shear_band)
from postproc.walls import janssen_from_series  # noqa: E402

N_REP = 400
MU, LAM, TOP = 0.35, 0.006, 20.0
RHO_B, R, D = 0.6 * 3934.06, 0.005, 0.001
A, B, Y, Z = 0.05, 0.0005, 0.0035, 0.008


@pytest.fixture(scope="module")
def janssen_fits():
    depth = np.linspace(0.001, 0.046, 23)
    truth = S.janssen(depth, MU, LAM, RHO_B, S.G, R, TOP)
    fits = []
    for i in range(N_REP):
        series = S.correlated_profile_series(truth, 400, np.random.default_rng([909, i]), ar=0.6, common=0.03, rel=0.03)
        fits.append(janssen_from_series(depth, series, RHO_B, S.G, R))
    return fits


@pytest.mark.parametrize("name,true", [("mu_eff", MU), ("saturation_length", LAM), ("top_stress", TOP)])
def test_janssen_intervals_cover(janssen_fits, name, true):
    js = [f["janssen"] for f in janssen_fits]
    assert all(j is not None and j.get("n_batch_fits", 0) >= 9 for j in js)
    cov = np.mean([abs(j[name] - true) <= j[name + "_ci95"] for j in js])
    assert 0.94 <= cov <= 0.995, f"{name}: coverage {cov:.3f} on {N_REP} replicates"


def test_janssen_one_fit_covariance_undercovers(janssen_fits):
    # the old interval (covariance of the fit of the time average) misses the common load
    cov = np.mean([abs(f["janssen"]["mu_eff"] - MU) <= f["janssen"]["mu_eff_ci95_fit"] for f in janssen_fits])
    assert cov < 0.8, cov


def _ring_fits(seed: int, area_model: bool = False, n_rep: int = N_REP):
    """Planted eq. 22 of the particle-centre radius, seen through the scene's solid-volume-
    weighted rings (tests/synthetic.py ring_volume_average: the caps of the wall spheres spill
    beyond r_s); fitted through the ring kernel (or, ``area_model``, as eq. 22 averaged over
    each ring's area, the former model)."""
    e = ring_edges(R, D)
    lo, hi = e[:-1], e[1:]
    vol = np.pi * (hi ** 2 - lo ** 2) * 0.01
    phi = 0.6 - 0.1 * (lo / R) ** 4
    v = S.ring_volume_average(lambda r: S.gaussian(r, A, B, Y, Z), lo, hi, D / 2)
    kernel = ring_kernel(lo, hi, D / 2, R - D / 2)
    fits = []
    for i in range(n_rep):
        cols = S.ring_sample_arrays(400, vol, phi, v, np.random.default_rng([seed, i]), ar=0.6)
        prof = ring_profiles(cols["solid_volume"], cols["axial_volume_velocity"], vol)
        model = dict(ring_bounds=(lo, hi)) if area_model else dict(kernel=kernel)
        fit = fit_gaussian_profile(ring_mean_radius(lo, hi), prof["velocity"], prof["velocity_ci95"], tube_radius=R,
                                   batch_velocities=prof["velocity_batches"], **model)
        ch = profile_characteristics(fit, R, D)
        band = shear_band(prof["velocity"], lo, hi, R, D, batch_velocities=prof["velocity_batches"])
        fits.append((prof, fit, ch, band))
    return fits, phi, v, _band_of(v, hi - lo, D / 2)


@pytest.fixture(scope="module")
def gaussian_fits():
    return _ring_fits(910)


@pytest.mark.parametrize("name,true", [("A", A), ("B", B), ("Y", Y), ("Z", Z)])
def test_gaussian_intervals_cover(gaussian_fits, name, true):
    fits = gaussian_fits[0]
    assert all(f.get("n_batch_fits", 0) >= 9 for _, f, _c, _b in fits)
    cov = np.mean([abs(f[name] - true) <= f["ci95"][name] for _, f, _c, _b in fits])
    assert 0.94 <= cov <= 0.995, f"{name}: coverage {cov:.3f} on {N_REP} replicates"


def test_slip_velocity_and_band_intervals_cover(gaussian_fits):
    # the slip velocity eq. 22 gives at r_s (postproc.velocity.profile_characteristics, Monte
    # Carlo over the batch-fit covariance) and the band read off the ring profile
    fits, _phi, _v, band_true = gaussian_fits
    slip = S.gaussian(R - D / 2, A, B, Y, Z)
    cov_slip = np.mean([abs(c["slip_velocity"] - slip) <= c["slip_velocity_ci95"] for _, _f, c, _b in fits])
    cov_band = np.mean([abs(b["shear_band_thickness"] - band_true) <= b["shear_band_thickness_ci95"]
                        for _, _f, _c, b in fits])
    assert 0.94 <= cov_slip <= 0.995 and 0.94 <= cov_band <= 0.995, (cov_slip, cov_band)


def test_area_model_misreads_volume_weighted_rings():
    # eq. 22 averaged over each ring's area, fitted to volume-weighted rings: biased, its
    # intervals miss the planted width
    fits = _ring_fits(911, area_model=True, n_rep=100)[0]
    cov = np.mean([abs(f["Y"] - Y) <= f["ci95"]["Y"] for _, f, _c, _b in fits])
    assert cov < 0.8, cov


def test_ring_profile_intervals_cover(gaussian_fits):
    fits, phi, v, _band = gaussian_fits
    cov_phi = np.mean([np.abs(p["phi"] - phi) <= p["phi_ci95"] for p, _f, _c, _b in fits])   # over rings and replicates
    cov_v = np.mean([np.abs(p["velocity"] - v) <= p["velocity_ci95"] for p, _f, _c, _b in fits])
    assert 0.94 <= cov_phi <= 0.995 and 0.94 <= cov_v <= 0.995, (cov_phi, cov_v)

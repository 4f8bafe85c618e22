"""Coverage of the Janssen fit (eq. 24, postproc.walls) and of the Gaussian profile fit
(eq. 22, postproc.velocity.fit_gaussian_profile on ring-sample profiles, postproc.profiles)
on synthetic time-correlated samples with planted profiles: 400 replicates each; every
parameter's 95 % interval must cover the planted value in >= 94 % and <= 99.5 %.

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
from postproc.velocity import fit_gaussian_profile, ring_edges, ring_mean_radius  # noqa: E402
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


@pytest.fixture(scope="module")
def gaussian_fits():
    e = ring_edges(R, D)
    lo, hi = e[:-1], e[1:]
    vol = np.pi * (hi ** 2 - lo ** 2) * 0.01
    phi = 0.6 - 0.1 * (lo / R) ** 4
    v = S.ring_average(lambda r: S.gaussian(r, A, B, Y, Z), lo, hi)
    fits = []
    for i in range(N_REP):
        cols = S.ring_sample_arrays(400, vol, phi, v, np.random.default_rng([910, i]), ar=0.6)
        prof = ring_profiles(cols["solid_volume"], cols["axial_volume_velocity"], vol)
        fits.append((prof, fit_gaussian_profile(ring_mean_radius(lo, hi), prof["velocity"], prof["velocity_ci95"],
                                                tube_radius=R, ring_bounds=(lo, hi),
                                                batch_velocities=prof["velocity_batches"])))
    return fits, phi, v


@pytest.mark.parametrize("name,true", [("A", A), ("B", B), ("Y", Y), ("Z", Z)])
def test_gaussian_intervals_cover(gaussian_fits, name, true):
    fits = gaussian_fits[0]
    assert all(f.get("n_batch_fits", 0) >= 9 for _, f in fits)
    cov = np.mean([abs(f[name] - true) <= f["ci95"][name] for _, f in fits])
    assert 0.94 <= cov <= 0.995, f"{name}: coverage {cov:.3f} on {N_REP} replicates"


def test_ring_profile_intervals_cover(gaussian_fits):
    fits, phi, v = gaussian_fits
    cov_phi = np.mean([np.abs(p["phi"] - phi) <= p["phi_ci95"] for p, _ in fits])       # over rings and replicates
    cov_v = np.mean([np.abs(p["velocity"] - v) <= p["velocity_ci95"] for p, _ in fits])
    assert 0.94 <= cov_phi <= 0.995 and 0.94 <= cov_v <= 0.995, (cov_phi, cov_v)

"""The shear band read off the ring profile (postproc.velocity.shear_band) and the ring kernel
(postproc.velocity.ring_kernel) it is seen through.

* The kernel is what the scene's solid-volume-weighted rings measure: particles placed at
  random and sampled with the scene's own ring writer (tubeflow.core.coarse.ring_sample) agree with
  K @ v(s).
* The band definition (twice the gradient-weighted mean distance from the wall) returns the
  planted width of a wall layer of the centre field within 0.1 d after the rings' smearing,
  for linear, exponential and Gaussian layers of 1-4 d; a 0.5 d layer (thinner than a particle
  radius) reads 0.38-0.47 d.
* Coverage: planted profiles of several shapes (plug + linear layer, plug + exponential layer,
  plug + Gaussian layer, each with bands of 0.5, 1, 2, 4 d; eq. 22 Gaussians on the axis of
  three widths), time-correlated ring samples (AR(1) 0.6, 400 samples, a common part the whole
  profile shares and a part per ring), N_REP = 400 replicates per shape (6000 in all): both
  intervals (batch means; ring intervals less their common part) cover the planted band in
  >= 94 % (and <= 99.5 %) of all replicates and >= 92 % of each case (2.5 sigma below 95 % on
  400). Measured: batch means 92.5-96.3 % per case, 94.7 % pooled; ring intervals 95.3-98.8 %.
"""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.profiles import ring_profiles  # noqa: E402
from postproc.velocity import _band_of, ring_edges, ring_kernel, shear_band  # noqa: E402
from tubeflow.core.coarse import ring_sample  # noqa: E402

N_REP = 400
R, D = 0.0038735, 0.0006          # the 7.747 mm tube with 600 um particles (R / d = 6.5)
RS = R - D / 2
VC = 0.05


def layer(kind: str, band_d: float):
    """Centre field (m/s) with a wall layer whose band (the definition's value) is band_d * d."""
    w = band_d * D
    if kind == "linear":      # 2 int (v_c - v) = w
        return lambda s: np.where(s < RS - w, VC, VC * (1 - 0.6 * (s - (RS - w)) / w))
    if kind == "exponential":  # length w / 2
        return lambda s: VC * (1 - 0.6 * np.exp(-(RS - s) / (w / 2)))
    if kind == "gaussian_layer":  # 2 int exp(-(x / l)^2) dx = l sqrt(pi)
        return lambda s: VC * (1 - 0.6 * np.exp(-((RS - s) / (w / math.sqrt(math.pi))) ** 2))
    if kind == "eq22":        # eq. 22 on the axis, Y = band_d * R (band_d read as Y / R here)
        return lambda s: 0.02 + 0.03 * np.exp(-(s / (band_d * R)) ** 2)
    raise ValueError(kind)


def field_band(f) -> float:
    s = np.linspace(0.0, RS, 40001)
    v = f(s)
    return float(2 * np.trapz(v[0] - v, s) / (v[0] - v[-1]))


def test_kernel_is_what_the_rings_measure():
    rng = np.random.default_rng(3)
    e = ring_edges(R, D)
    f = lambda s: S.gaussian(s, 0.04, 0.0, 0.6 * R, 0.01)
    s_nodes, K = ring_kernel(e[:-1], e[1:], D / 2, RS)
    reps = []
    for _ in range(6):
        n = 30000
        s = RS * np.sqrt(rng.random(n))
        th = 2 * np.pi * rng.random(n)
        pos = np.c_[s * np.cos(th), s * np.sin(th), rng.random(n) * 0.01]
        vel = np.c_[np.zeros(n), np.zeros(n), -f(s)]
        row = ring_sample(pos, vel, np.full(n, D / 2), e, 0.0, 0.01)
        reps.append(-row["axial_volume_velocity"] / row["solid_volume"])
    reps = np.array(reps)
    m, se = reps.mean(axis=0), reps.std(axis=0, ddof=1) / math.sqrt(len(reps))
    assert np.all(np.abs(m - K @ f(s_nodes)) <= 5 * se + 1e-6 * m)
    # the independent quadrature of the synthetic files agrees with the kernel
    assert K @ f(s_nodes) == pytest.approx(S.ring_volume_average(f, e[:-1], e[1:], D / 2), rel=2e-4)
    # and the area average over each ring (the former model) does not, beyond the noise
    area = S.ring_average(f, e[:-1], e[1:])
    assert np.max(np.abs(area - m) / se) > 20


@pytest.mark.parametrize("kind", ["linear", "exponential", "gaussian_layer"])
@pytest.mark.parametrize("geometry", [(0.0038735, 0.0006), (0.0038735, 0.0003), (0.005461, 0.0006)])
def test_ring_band_recovers_the_field_band(kind, geometry):
    global R, D, RS
    saved = (R, D, RS)
    R, D = geometry
    RS = R - D / 2
    try:
        e = ring_edges(R, D)
        s_nodes, K = ring_kernel(e[:-1], e[1:], D / 2, RS)
        for band_d in (0.5, 1.0, 2.0, 4.0):
            f = layer(kind, band_d)
            truth = field_band(f)
            if kind != "exponential" or band_d <= 2:      # a long exponential is cut off by the axis
                assert truth / D == pytest.approx(band_d, rel=0.05)
            rb = shear_band(K @ f(s_nodes), e[:-1], e[1:], R, D)["shear_band_thickness"]
            # a layer thinner than a particle radius is smeared by the caps: it reads thin
            assert abs(rb - truth) <= (0.1 if band_d >= 1 else 0.15) * D, (kind, geometry, band_d, rb / D, truth / D)
    finally:
        R, D, RS = saved


def _replicates(f, seed: int, v_shift: float = 0.0):
    e = ring_edges(R, D)
    lo, hi = e[:-1], e[1:]
    s_nodes, K = ring_kernel(lo, hi, D / 2, RS)
    v = K @ f(s_nodes)
    vol = np.pi * (hi ** 2 - lo ** 2) * 0.005
    phi = 0.6 - 0.05 * (lo / R) ** 4
    truth = _band_of(v, hi - lo, D / 2)
    hits = []
    for i in range(N_REP):
        cols = S.ring_sample_arrays(400, vol, phi, v, np.random.default_rng([seed, i]), ar=0.6, v_rel=0.02,
                                    v_common=0.04, v_shift=v_shift)
        p = ring_profiles(cols["solid_volume"], cols["axial_volume_velocity"], vol)
        b = shear_band(p["velocity"], lo, hi, R, D, batch_velocities=p["velocity_batches"])
        r = shear_band(p["velocity"], lo, hi, R, D, velocity_ci95=p["velocity_ci95"], dof=p["dof"])
        hits.append((abs(b["shear_band_thickness"] - truth) <= b["shear_band_thickness_ci95"],
                     abs(r["shear_band_thickness"] - truth) <= r["shear_band_thickness_ci95"]))
    return np.array(hits, dtype=float)


CASES = [(k, w) for k in ("linear", "exponential", "gaussian_layer") for w in (0.5, 1.0, 2.0, 4.0)] + \
        [("eq22", y) for y in (0.5, 1.0, 2.0)]


@pytest.fixture(scope="module")
def coverage():
    return {c: _replicates(layer(*c), 700 + i).mean(axis=0) for i, c in enumerate(CASES)}


@pytest.mark.parametrize("j,name", [(0, "batch means"), (1, "ring intervals")])
def test_band_intervals_cover(coverage, j, name):
    cov = {k: c[j] for k, c in coverage.items()}
    pooled = float(np.mean(list(cov.values())))          # len(CASES) * N_REP = 6000 replicates
    assert 0.94 <= pooled <= 0.995, (name, pooled, cov)
    assert min(cov.values()) >= 0.92, (name, cov)        # 2.5 sigma below 95 % on N_REP replicates


def test_band_intervals_cover_an_additive_common_part():
    # the whole profile shifted together (not the multiplicative breathing the ring-interval
    # split assumes): the band is shift-invariant, both intervals stay honest
    hits = _replicates(layer("linear", 1.5), 790, v_shift=0.002)
    cov = hits.mean(axis=0)
    assert np.all(cov >= 0.94) and np.all(cov <= 0.995), cov


def _centre_ring_truth(f, e):
    """The plane-crossing rings of a centre field (number-weighted per ring, rings cut at r_s)."""
    out = []
    for a, b in zip(e[:-1], e[1:]):
        if a >= RS:
            out.append(np.nan)
            continue
        r = np.linspace(a, min(b, RS), 2001)
        out.append(np.trapz(r * f(r), r) / np.trapz(r, r))
    return np.array(out)


@pytest.fixture(scope="module")
def plane_crossing_hits():
    from postproc.velocity import ring_velocity_profile
    e = ring_edges(R, D)
    out = {}
    for k, w in enumerate((0.5, 1.5, 3.0)):
        f = layer("linear", w)
        truth = shear_band(_centre_ring_truth(f, e), e[:-1], e[1:], R, D, centre_based=True)["shear_band_thickness"]
        hits, vals = [], []
        for i in range(N_REP):
            pc = S.plane_crossings(f, R, D / 2, 1.0, 20000, np.random.default_rng([56 + k, i]))
            p = ring_velocity_profile(pc["r"], pc["vz"], pc["time"], e)
            b = shear_band(p["velocity"], p["r_lower"], p["r_upper"], R, D, velocity_ci95=p["velocity_ci95"],
                           centre_based=True)
            hits.append(abs(b["shear_band_thickness"] - truth) <= b["shear_band_thickness_ci95"])
            vals.append(b["shear_band_thickness"])
        out[w] = (float(np.mean(hits)), truth, float(np.mean(vals)))
    return out


def test_plane_crossing_band_covers_and_reads_its_wall_ring(plane_crossing_hits):
    # rings by centre (postproc.velocity.analyse_velocity_profile): 3 x N_REP replicates; the
    # wall ring (0.25 d wide, cut at r_s) averages the layer over its width, so the band of a
    # linear layer reads 0.13-0.17 d wide of the field's
    cov = [c for c, _t, _m in plane_crossing_hits.values()]
    assert 0.94 <= np.mean(cov) <= 0.995 and min(cov) >= 0.92, plane_crossing_hits
    for w, (_c, truth, mean) in plane_crossing_hits.items():
        assert 0.1 * D <= truth - w * D <= 0.2 * D and abs(mean - truth) <= 0.02 * D, (w, truth / D, mean / D)


def test_planted_wall_layer_through_a_sample_file(tmp_path):
    """A plug with a linear 1.5 d wall layer (v = v_c for r < r_s - 1.5 d, falling to 0.4 v_c at
    r_s), written as /ring_samples with the scene's writer and read by
    postproc.profiles.analyse_ring_profiles: the band comes back at 1.5 d (within 0.1 d, the
    rings' smearing) and within its batch-means interval of what the rings hold; eq. 22's band
    is kept beside it."""
    from postproc.io import SampleFile
    from postproc.profiles import analyse_ring_profiles
    geo = S.geometry(tube_diameter=2 * R, tube_length=0.03, orifice_diameter=0.004, particle_diameter=D)
    arrays = S.geometry_arrays(geo)
    e = ring_edges(R, D)
    ra, attrs = S.ring_geometry(geo, e, 0.01, 0.02)
    geo.update(attrs)
    arrays.update(ra)
    f = layer("linear", 1.5)
    v = S.ring_volume_average(f, e[:-1], e[1:], D / 2)
    ts = np.arange(400) * 0.005
    cols = S.ring_sample_arrays(ts.size, ra["ring_volume"], np.full(v.size, 0.6), v, np.random.default_rng(4), ar=0.6,
                                v_rel=0.02)
    path = S.write_samples(str(tmp_path / "samples.h5"), "discharge", geo, arrays,
                           dict(ring_samples=S.ring_samples_table(ts, cols)))
    ch = analyse_ring_profiles(SampleFile(path))["characteristics"]
    rings_truth = _band_of(v, e[1:] - e[:-1], D / 2) / D
    assert abs(ch["shear_band_thickness_d"] - rings_truth) <= ch["shear_band_thickness_d_ci95"], ch
    assert abs(ch["shear_band_thickness_d"] - 1.5) <= 0.1 + ch["shear_band_thickness_d_ci95"], ch
    assert ch["shear_band_interval"].startswith("batch means") and "gaussian_shear_band_thickness_d" in ch

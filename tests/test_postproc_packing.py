"""Packing fraction by exact sphere–annulus volumes: regular packings with known phi per
annulus, including spheres cut by annulus boundaries and by the tube wall."""
import math
import os
import sys

import numpy as np
import pytest
from scipy import integrate

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.packing import (bulk_density, centroid_annulus_volumes, lens_area, packing_fraction_profile,  # noqa: E402
                              sphere_annulus_volumes, sphere_cylinder_volume, tube_packing_fraction)
from postproc.io import SampleFile  # noqa: E402

# the independent reference integral (scipy dblquad) warns about its own accuracy; it still
# agrees to < 2e-6, which is what the tests check
pytestmark = pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")


def on_axis_volume(a, rho):
    """Sphere centred on the axis inside a cylinder of radius rho: (4/3) pi (a³ - (a² - rho²)^(3/2))."""
    return 4 / 3 * math.pi * (a ** 3 - max(a * a - rho * rho, 0.0) ** 1.5)


def reference_volume(s, a, rho):
    """Independent: integrate the sphere's chord length 2 sqrt(a² - |x - c|²) over the disc r < rho."""
    f = lambda th, r: r * 2 * math.sqrt(max(a * a - (r * r + s * s - 2 * r * s * math.cos(th)), 0.0))
    brk = sorted({0.0, max(s - a, 0.0), min(s + a, rho)} | ({rho} if rho > 0 else set()))
    total = 0.0
    for r0, r1 in zip(brk[:-1], brk[1:]):
        if r1 > r0:
            total += integrate.dblquad(f, r0, min(r1, rho), 0, 2 * math.pi, epsabs=1e-14, epsrel=1e-10)[0]
    return total


def test_lens_area_limits():
    assert lens_area(1.0, 0.0, 2.0) == pytest.approx(math.pi)          # disc inside
    assert lens_area(1.0, 3.0, 1.0) == 0.0                             # disjoint
    assert lens_area(1.0, 0.0, 0.5) == pytest.approx(math.pi * 0.25)   # circle inside disc
    assert lens_area(1.0, 1.0, 1.0) == pytest.approx(2 * math.pi / 3 - math.sqrt(3) / 2)


@pytest.mark.parametrize("s,rho", [(0.5, 0.7), (0.3, 0.2), (1.2, 0.5), (0.9, 1.0), (0.2, 0.9), (1.5, 2.4)])
def test_single_sphere_against_independent_integration(s, rho):
    assert sphere_cylinder_volume(s, 1.0, rho) == pytest.approx(reference_volume(s, 1.0, rho), rel=2e-6)


def test_on_axis_chain_known_phi_per_annulus():
    # a chain of touching spheres on the axis (pitch 2a): phi in [r1, r2] is analytic; every
    # annulus edge cuts the spheres
    a = 0.0005
    frame = dict(x=np.zeros(20), y=np.zeros(20), z=a + 2 * a * np.arange(20), radius=np.full(20, a))
    edges = np.array([0.0, 0.1, 0.25, 0.4, 0.5, 0.7]) * 1e-3
    prof = packing_fraction_profile([frame], edges, z_range=[0.0, 40 * a])
    want = [(on_axis_volume(a, r2) - on_axis_volume(a, r1)) / (math.pi * (r2 ** 2 - r1 ** 2) * 2 * a)
            for r1, r2 in zip(edges[:-1], edges[1:])]
    assert prof["phi"] == pytest.approx(want, rel=1e-10)
    assert prof["phi"][-1] == 0.0  # beyond the spheres


def test_wall_ring_spheres_and_spheres_cut_by_the_wall():
    # a ring of 12 touching-the-wall spheres (centres at R - a): all their volume lies inside
    # r < R, spread over the outer annuli; centroid counting puts it all in one ring and
    # leaves the wall-most ring empty. Spheres pushed 0.3 a into the wall count only inside.
    R, a = 0.005, 0.0005
    s = np.full(12, R - a)
    edges = np.linspace(R - 2 * a, R, 5)
    V = sphere_annulus_volumes(s, a, edges)
    assert V.sum(axis=1) == pytest.approx(np.full(12, 4 / 3 * math.pi * a ** 3), rel=1e-12)
    assert np.all(V[:, -1] > 0)
    Vc = centroid_annulus_volumes(s, a, edges)
    assert Vc[:, -1].sum() == 0 and Vc[:, -2].sum() > 0
    # exact value of one shell, against the independent integral
    r1, r2 = edges[2], edges[3]
    assert V[0, 2] == pytest.approx(reference_volume(R - a, a, r2) - reference_volume(R - a, a, r1), rel=1e-5)
    cut = sphere_annulus_volumes(np.full(1, R - 0.7 * a), a, np.array([0.0, R]))[0, 0]
    assert cut == pytest.approx(reference_volume(R - 0.7 * a, a, R), rel=1e-6)
    assert cut < 4 / 3 * math.pi * a ** 3


def test_volume_conserved_and_area_average_equals_solid_fraction():
    rng = np.random.default_rng(2)
    R, d, L = 0.005, 0.001, 0.02
    frame = S.lattice_frame(R, L, d, rng, spacing=1.05, jitter=0.05)
    edges = np.linspace(0, R, 21)
    z_range = [0.0, L]
    prof = packing_fraction_profile([frame], edges, z_range)
    sel = (frame["z"] >= 0) & (frame["z"] < L)
    solid = np.sum(4 / 3 * math.pi * frame["radius"][sel] ** 3)
    assert prof["area_averaged"] == pytest.approx(solid / (math.pi * R ** 2 * L), rel=1e-10)
    cen = packing_fraction_profile([frame], edges, z_range, method="centroid")
    assert cen["area_averaged"] == pytest.approx(prof["area_averaged"], rel=1e-10)
    # exact method is smoother than centroid counting near the wall
    assert np.std(np.diff(prof["phi"][:-3])) < np.std(np.diff(cen["phi"][:-3]))


def test_bulk_density_eq26():
    assert bulk_density(0.6, 3934.06) == pytest.approx(0.6 * 3934.06)
    assert bulk_density(0.6, 3934.06, gas_density=1.2) == pytest.approx(0.6 * 3934.06 + 0.4 * 1.2)


def test_tube_packing_fraction_from_slabs(tmp_path):
    geo = S.geometry(orifice_diameter=0.004)
    arrays = S.geometry_arrays(geo)
    ts = np.arange(0, 0.5, 0.01)
    # phi = 0.6 in the tube, 0.3 in the funnel slabs (which must not count)
    pk = lambda z, t: np.where(z < geo["tube_length"], 0.6, 0.3) + 0.01 * np.sin(40 * t)
    tables = dict(slab_samples=S.slab_samples(ts, arrays, pk, lambda z, t: 0 * z, 0.001))
    path = S.write_samples(str(tmp_path / "samples.h5"), "discharge", geo, arrays, tables)
    tp = tube_packing_fraction(SampleFile(path), window=[0.0, 0.5])
    assert tp["packing_fraction"] == pytest.approx(0.6, abs=0.003)
    assert tp["z_range"][0] == pytest.approx(0.004)


def test_tube_packing_is_clipped_at_the_free_surface(tmp_path):
    """A bed 0.6 dense up to 25 mm in a 30 mm tube (the top empty): the run record's packing
    fraction (and bulk density, eq. 26) is the column's below the measured free surface, the
    whole-tube mean beside it; a full tube is not clipped."""
    from postproc.report import run_record
    for h_bed, clipped in ((0.025, True), (0.040, False)):
        rng = np.random.default_rng(1)
        geo = S.geometry(orifice_diameter=0.004)
        arrays = S.geometry_arrays(geo)
        ts = np.arange(0.0, 0.5, 0.005)
        tables = dict(slab_samples=S.slab_samples(ts, arrays, lambda z, t: np.where(z < h_bed, 0.6, 0.0) + 0 * t,
                                                  lambda z, t: 0 * z, geo["particle_diameter"]),
                      system_samples=S.system_samples(ts))
        folder = S.write_run(str(tmp_path / f"run{h_bed}"), "discharge", geo, arrays, tables,
                             dict(mass_flow_rate=0.01, mass_flow_rate_ci95=0.001, steady_window=[0.0, 0.5]))
        rec = run_record(folder, steps=("flowrate", "tube_packing"))
        z_lo = max(0.004, 2 * geo["particle_diameter"])
        if clipped:
            assert rec["packing_fraction"] == pytest.approx(0.6, abs=0.01)
            assert rec["packing_fraction_z_range"][1] == pytest.approx(h_bed, abs=1.5 * geo["particle_diameter"])
            # the whole-tube mean is the column's diluted by the empty top: phi (h - z_lo) / (L - z_lo),
            # the relation the figure map uses to re-derive the clipped value from a stored record
            h = rec["packing_fraction_z_range"][1]
            assert rec["packing_fraction_whole_tube"] == pytest.approx(0.6 * (h - z_lo) / (0.030 - z_lo), abs=0.005)
            assert "free surface" in rec["packing_fraction_column"]
        else:
            assert rec["packing_fraction"] == rec["packing_fraction_whole_tube"] == pytest.approx(0.6, abs=1e-9)
        assert rec["bulk_density"] == pytest.approx(rec["packing_fraction"] * geo["density"])


def test_clipped_packing_interval_covers(tmp_path):
    """Coverage of the run record's column packing fraction (clipped at the measured free
    surface) and of the figure map's re-derivation from the whole-tube mean
    (drivers.thesis.figure_map.clip_packing), 400 replicates: a bed planted at phi = 0.6 up to 24 mm of
    a 30 mm tube, time-correlated (AR(1) 0.6: tau_int = 4 samples, 400 samples, so the 10
    batches are 10 tau_int long) with a part the whole column shares (it breathes) and a part per
    slab; the record's interval covers 0.6 in >= 94 % and <= 99.5 % (measured 94.5 %), the map's
    in >= 94 % (measured 99.75 %: it adds half the free surface's range over the window, which
    a stored record holds in place of the surface's interval, so it is conservative). (With 200 samples the 10 batches are 5 tau_int long and the batch-means
    interval of postproc.packing.tube_packing_fraction covers 93.6 %, 4000 replicates of the
    same series: a limit of fixed batch counts on short records.)"""
    from drivers.thesis.figure_map import clip_packing
    from postproc.report import run_record
    geo = S.geometry(orifice_diameter=0.004)
    arrays = S.geometry_arrays(geo)
    d = geo["particle_diameter"]
    zm = 0.5 * (arrays["slab_z_lower"] + arrays["slab_z_upper"])
    ts = np.arange(400) * 0.005
    hit_rec, hit_map = [], []
    for i in range(400):
        rng = np.random.default_rng([77, i])
        X = S.ar1_series(ts.size, zm.size + 1, 0.6, rng)
        field = 0.6 * (1 + 0.02 * X[:, :1] + 0.03 * X[:, 1:]) * (zm < 0.024)[None, :]
        vol = field * arrays["slab_volume"][None, :]
        slabs = dict(step=(ts / 1e-5).astype(np.int64), time=ts, count=np.round(vol / (np.pi * d ** 3 / 6)).astype(np.int32),
                     solid_volume=vol, downward_volume_flow_rate=np.zeros_like(vol))
        folder = S.write_run(str(tmp_path / f"r{i}"), "discharge", geo, arrays,
                             dict(slab_samples=slabs, system_samples=S.system_samples(ts)),
                             dict(mass_flow_rate=0.01, mass_flow_rate_ci95=0.001, steady_window=[0.0, 2.0]))
        rec = run_record(folder, steps=("flowrate", "tube_packing"))
        hit_rec.append(abs(rec["packing_fraction"] - 0.6) <= rec["packing_fraction_ci95"])
        from postproc.io import SampleFile
        from postproc.waves import free_surface
        fs = free_surface(SampleFile(os.path.join(folder, "samples.h5")), [0.0, 2.0])
        old = dict(orifice_diameter=0.004, free_surface=fs,
                   run=dict(packing_fraction=rec["packing_fraction_whole_tube"], tube_length=geo["tube_length"],
                            packing_fraction_ci95=rec["packing_fraction_whole_tube_ci95"], particle_diameter=d))
        clip_packing(old)
        hit_map.append(abs(old["run"]["packing_fraction"] - 0.6) <= old["run"]["packing_fraction_ci95"])
    cov = (float(np.mean(hit_rec)), float(np.mean(hit_map)))
    assert 0.94 <= cov[0] <= 0.995 and cov[1] >= 0.94, cov

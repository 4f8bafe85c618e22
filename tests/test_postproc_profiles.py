"""Radial profiles from /ring_samples (schema version 2): planted packing-fraction and
Gaussian velocity profiles (eq. 22), written with the scene's writer, are recovered; the
report uses them as the primary profile and keeps the plane-crossing one; version-1 files
(no /ring_samples, no /reinsertions) still give the same report as before."""
import json
import os
import sys

import h5py
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.io import SampleFile  # noqa: E402
from postproc.profiles import analyse_ring_profiles, has_ring_samples  # noqa: E402
from postproc.report import build_report  # noqa: E402
from postproc.velocity import ring_edges  # noqa: E402

A, B, Y, Z = 0.05, 0.0005, 0.0035, 0.008
R, D = 0.005, 0.001


def planted_profiles(edges):
    lo, hi = edges[:-1], edges[1:]
    phi = 0.62 - 0.12 * (lo / R) ** 4
    v = S.ring_volume_average(lambda r: S.gaussian(r, A, B, Y, Z), lo, hi, D / 2)
    return phi, v


def v2_file(path, seed=0, n=600):
    rng = np.random.default_rng(seed)
    geo = S.geometry(orifice_diameter=0.005)
    arrays = S.geometry_arrays(geo)
    e = ring_edges(R, D)
    ra, attrs = S.ring_geometry(geo, e, 0.01, 0.02)
    geo.update(attrs)
    arrays.update(ra)
    phi, v = planted_profiles(e)
    ts = np.arange(n) * 0.005
    cols = S.ring_sample_arrays(n, ra["ring_volume"], phi, v, rng, ar=0.6)
    S.write_samples(path, "discharge", geo, arrays, dict(ring_samples=S.ring_samples_table(ts, cols)))
    return path, e, phi, v


def test_planted_ring_profiles_recovered(tmp_path):
    path, e, phi, v = v2_file(str(tmp_path / "samples.h5"))
    sf = SampleFile(path)
    assert sf.schema_version >= 2 and has_ring_samples(sf)
    res = analyse_ring_profiles(sf, window=[0.0, 3.0])
    p, g = res["profile"], res["gaussian"]
    assert res["source"] == "ring_samples" and res["ring_zone"] == [0.01, 0.02]
    # per ring, within a few intervals (each interval is ~95 %; 14 rings)
    assert np.all(np.abs(p["phi"] - phi) <= 2.5 * p["phi_ci95"])
    assert np.all(np.abs(p["velocity"] - v) <= 2.5 * p["velocity_ci95"])
    assert np.mean(np.abs(p["phi"] - phi) <= p["phi_ci95"]) >= 0.7
    assert np.max(np.abs(p["phi"] - phi)) < 0.01 and np.max(np.abs(p["velocity"] / v - 1)) < 0.03
    # velocity sign: downward positive, as the plane-crossing profile
    assert np.all(p["velocity"] > 0)
    # eq. 22 recovered with batch-fit intervals, R² reported
    assert g["r2"] > 0.99 and g["interval"].startswith("batch means")
    for name, true in zip("ABYZ", (A, B, Y, Z)):
        assert abs(g[name] - true) <= 2.5 * g["ci95"][name], (name, g[name], true, g["ci95"][name])
    assert abs(g["A"] / A - 1) < 0.05 and abs(g["Y"] / Y - 1) < 0.05
    area = np.pi * (e[1:] ** 2 - e[:-1] ** 2)
    assert res["packing"]["area_averaged"] == pytest.approx(float(phi @ area / area.sum()), abs=3 * res["packing"]["area_averaged_ci95"])
    ch = res["characteristics"]
    assert ch["slip_velocity"] == pytest.approx(S.gaussian(R - D / 2, A, B, Y, Z), rel=0.1)


def test_exact_ratio_estimators(tmp_path):
    # the estimators by hand: phi = sum S / (n V), v = -sum Q / sum S
    path, e, phi, v = v2_file(str(tmp_path / "s.h5"), n=50)
    sf = SampleFile(path)
    rs = sf.read("ring_samples", ["solid_volume", "axial_volume_velocity"])
    vol = sf.geo_array("ring_volume")
    res = analyse_ring_profiles(sf)
    assert res["profile"]["phi"] == pytest.approx(rs["solid_volume"].sum(axis=0) / (50 * vol), rel=1e-12)
    assert res["profile"]["velocity"] == pytest.approx(-rs["axial_volume_velocity"].sum(axis=0) /
                                                       rs["solid_volume"].sum(axis=0), rel=1e-12)


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    """The same synthetic sweep twice: v2 (with /ring_samples in every discharge run) and v1."""
    base = tmp_path_factory.mktemp("profiles")
    v1 = str(base / "v1")
    S.full_sweep(v1, orifice_diameters=(0.0035, 0.0045, 0.0055, 0.0065), duration=0.5, seed=3)
    v2 = str(base / "v2")
    S.full_sweep(v2, orifice_diameters=(0.0035, 0.0045, 0.0055, 0.0065), duration=0.5, seed=3)
    for run in sorted(os.listdir(v2)):
        if run.startswith("orifice_"):
            add_ring_samples(os.path.join(v2, run, "samples.h5"))
    for run in sorted(os.listdir(v1)):
        if os.path.isfile(os.path.join(v1, run, "samples.h5")):
            make_version_1(os.path.join(v1, run, "samples.h5"))
    return v1, v2


def add_ring_samples(path, n=100):
    """Append /ring_samples and the ring geometry (as a v2 scene writes them) to a file."""
    e = ring_edges(R, D)
    phi, v = planted_profiles(e)
    vol = np.pi * (e[1:] ** 2 - e[:-1] ** 2) * 0.01
    cols = S.ring_sample_arrays(n, vol, phi, v, np.random.default_rng(1), ar=0.3)
    with h5py.File(path, "a") as f:
        g = f["geometry"]
        g.create_dataset("ring_r_inner", data=e[:-1])
        g.create_dataset("ring_r_outer", data=e[1:])
        g.create_dataset("ring_volume", data=vol)
        g.attrs["ring_zone_z_lower"], g.attrs["ring_zone_z_upper"] = 0.01, 0.02
        grp = f.create_group("ring_samples")
        t = np.linspace(0.06, 0.49, n)
        for k, arr in S.ring_samples_table(t, cols).items():
            grp.create_dataset(k, data=arr)


def make_version_1(path):
    with h5py.File(path, "a") as f:
        for t in ("ring_samples", "reinsertions"):
            if t in f:
                del f[t]
        f.attrs["schema_version"] = 1


def test_report_uses_ring_profiles_as_primary(sweeps, tmp_path):
    v1, v2 = sweeps
    out = str(tmp_path / "rep2")
    build_report([v2], out)
    with open(os.path.join(out, "report.json")) as fh:
        rep = json.load(fh)
    for r in rep["runs"]:
        assert r["profile_source"] == "ring_samples"
        assert r["velocity"]["source"] == "ring_samples"
        g = r["gaussian"]
        assert abs(g["A"] - A) <= 3 * g["ci95"]["A"] and g["r2"] > 0.99
        assert "batch means" in g["interval"]
        # the plane-crossing profile is kept as a second, independent estimate
        assert r["gaussian_plane_crossings"]["r2"] is not None and r["velocity_plane_crossings"]["source"] == "plane_crossings"
        assert r["packing_profile"]["source"] == "ring_samples" and len(r["packing_profile"]["phi"]) == 14
        assert r["packing_profile_snapshots"]["area_averaged"] > 0
    assert os.path.exists(os.path.join(out, "velocity_profiles.png"))
    assert any(t.startswith("velocity_profile_plane_crossings_") for t in rep["tables"])
    assert any(t.startswith("packing_profile_rings_") for t in rep["tables"])


def test_version_1_files_report_as_before(sweeps, tmp_path):
    v1, _ = sweeps
    sf = SampleFile(os.path.join(v1, "orifice_0.00450", "samples.h5"))
    assert sf.schema_version == 1 and not sf.has("ring_samples") and not sf.has("reinsertions")
    assert not has_ring_samples(sf)
    info = sf.completeness()
    assert "ring_samples" not in info["rows"]
    out = str(tmp_path / "rep1")
    build_report([v1], out)
    with open(os.path.join(out, "report.json")) as fh:
        rep = json.load(fh)
    for r in rep["runs"]:
        assert r["profile_source"] == "plane_crossings"
        assert "gaussian_plane_crossings" not in r and "packing_profile_snapshots" not in r
        assert set(r["gaussian"]) >= {"A", "B", "Y", "Z", "r2"}
        assert r["packing_profile"]["n_frames"] >= 1
        assert not any("ring" in k for k in r["skipped"])
    b = rep["beverloo"]
    assert abs(b["C"] - 0.75) <= b["C_ci95"] and abs(b["C_k_fixed"] - 0.75) <= b["C_k_fixed_ci95"]
    assert b["k_fixed"] == 1.5 and -1 <= b["C_k_correlation"] <= 1

"""A tiny real long tube (preset tiny_long_tube: L/D = 10, recirculating feed): the slab
boundary-crossing counts agree with the orifice crossings, the time-averaged local flux
satisfies the mass balance along the tube within its intervals, the plate flux agrees with
the orifice flow rate, and the wave driver turns the run into its table and figures."""
import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import ROOT, load_json, requires_yade, scene_folder  # noqa: F401

sys.path.insert(0, ROOT)
from postproc.io import load_run  # noqa: E402
from postproc.report import Options, analyse_run  # noqa: E402

pytestmark = requires_yade
ORIFICE = "orifice_0.00400"


@pytest.fixture(scope="module")
def long_tube(tmp_path_factory):
    return scene_folder(tmp_path_factory, "long_tube", "--preset", "tiny_long_tube", "--stage", "all")


def test_conservation_and_boundary_counts(long_tube):
    s = load_json(long_tube / ORIFICE / "summary.json")
    assert s["status"] == "ok" and s["feed"] == "recirculate"
    assert s["n_remaining"] - s["n_pending"] + s["n_discharged"] - s["n_reinserted"] == s["n_inserted"]
    assert s["estimate_start_time"] >= s["parameters"]["warmup_time"] - 1e-9
    with h5py.File(long_tube / ORIFICE / "samples.h5", "r", swmr=True) as f:
        assert int(f.attrs["schema_version"]) >= 3
        dn, up = f["slab_samples/down_crossings"][:], f["slab_samples/up_crossings"][:]
        n_orifice = f["orifice_crossings/id"].shape[0]
        zl = f["geometry/slab_z_lower"][:]
        assert np.all(np.diff(dn, axis=0) >= 0) and np.all(np.diff(up, axis=0) >= 0)   # cumulative
        # the plate boundary (z = 0): net crossings = orifice crossings (a bounce back up cancels)
        assert zl[0] == 0.0
        assert abs(int(dn[-1, 0] - up[-1, 0]) - n_orifice) <= 3
        # along the tube the net count differs from the plate's only by the change of the
        # inventory below that height: at most the particles a tube section of that height holds
        L = s["parameters"]["tube_length"]
        tube = zl < L
        assert np.all(np.abs((dn[-1] - up[-1])[tube] - (dn[-1, 0] - up[-1, 0])) < 0.25 * s["n_inserted"])
        cl = f["slab_samples/centreline_axial_velocity"][:]
        assert np.nanmean(cl[:, tube]) < 0      # the core flows down


def test_mass_balance_along_the_tube(long_tube):
    res = analyse_run(load_run(str(long_tube / ORIFICE)), {"flowrate", "waves"}, Options())
    w = res.raw["waves"]
    assert w["flow_source"] == "crossings"
    mb = w["mass_balance"]
    assert mb["balanced"] is True, (mb["fraction_within"], mb["difference"], mb["difference_ci95"])
    rec = res.record
    # the plate flux and the orifice-crossing estimator measure the same stream
    assert abs(mb["flow_mean"][0] - rec["mass_flow_rate"]) <= rec["mass_flow_rate_ci95"]
    assert rec["waves"]["mass_balance"] is True


def test_wave_driver_writes_table_and_figures(long_tube, tmp_path):
    docs = tmp_path / "docs"
    proc = subprocess.run([sys.executable, "-m", "drivers.waves", "--runs", str(long_tube), "--docs", str(docs),
                           "--frames", "3"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    rows = json.load(open(docs / "wave_table.json"))["rows"]
    assert len(rows) == 1 and rows[0]["mass_balance"] is True
    for f in ("wave_table.md", "wave_table.csv", "axial_do40.png", "spacetime_do40.png", "noise_do40.png",
              "frame_example.png"):
        assert (docs / f).is_file(), f
    assert len([p for p in os.listdir(long_tube / "frames") if p.endswith(".png")]) == 3
    bad = subprocess.run([sys.executable, "-m", "drivers.waves", "--runs", str(long_tube), "--docs", str(docs),
                          "--frames", "-1"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--frames" in bad.stderr

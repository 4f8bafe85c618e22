"""Reader: rejects files that are not sample files and names the missing group; reads a file
cut off by a killed run (status 'running', columns of unequal length) and says how much."""
import os
import sys

import h5py
import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.flowrate import analyse_flow_rate  # noqa: E402
from postproc.io import MissingDataError, SampleFile, SampleFileError, discover  # noqa: E402
from postproc.velocity import analyse_velocity_profile  # noqa: E402


def small_file(tmp_path, status="ok", name="samples.h5"):
    rng = np.random.default_rng(0)
    geo = S.geometry(orifice_diameter=0.005)
    arrays = S.geometry_arrays(geo)
    m = S.particle_mass(0.001)
    t = S.crossing_times(lambda tt: 2e-3 + 0 * tt, 0.0, 0.5, m, rng)
    tables = dict(orifice_crossings=S.orifice_crossings(t, m, 0.005, rng),
                  system_samples=S.system_samples(np.arange(0, 0.5, 0.01)))
    return S.write_samples(str(tmp_path / name), "discharge", geo, arrays, tables, status=status)


def test_not_a_sample_file(tmp_path):
    p = tmp_path / "other.h5"
    with h5py.File(p, "w") as f:
        f.attrs["file_kind"] = "something.else"
    with pytest.raises(SampleFileError, match=r"other\.h5.*not a tubeflow sample file.*something\.else"):
        SampleFile(str(p))
    q = tmp_path / "text.h5"
    q.write_text("hello")
    with pytest.raises(SampleFileError, match=r"text\.h5: cannot open as HDF5"):
        SampleFile(str(q))


def test_missing_group_is_named(tmp_path):
    path = small_file(tmp_path)
    with h5py.File(path, "a") as f:
        del f["plane_crossings"]
    sf = SampleFile(path)
    with pytest.raises(SampleFileError, match=r"samples\.h5: group /plane_crossings is missing \(needed by the velocity profile"):
        analyse_velocity_profile(sf)


def test_empty_group_is_reported(tmp_path):
    sf = SampleFile(small_file(tmp_path))
    with pytest.raises(MissingDataError, match=r"group /plane_crossings has 0 rows"):
        analyse_velocity_profile(sf)


def test_killed_run_uses_shortest_column_and_says_so(tmp_path):
    path = small_file(tmp_path, status="running")
    with h5py.File(path, "a") as f:  # one column a flush ahead, as while the writer appends
        ds = f["orifice_crossings/time"]
        n = ds.shape[0]
        ds.resize((n + 7,))
        ds[n:] = 99.0
    sf = SampleFile(path)
    assert sf.length("orifice_crossings") == n
    oc = sf.read("orifice_crossings", ["time", "mass"])
    assert oc["time"].size == oc["mass"].size == n and oc["time"].max() < 1.0
    info = sf.completeness()
    assert info["status"] == "running" and "killed" in info["note"] and info["rows"]["orifice_crossings"] == n
    fr = analyse_flow_rate(sf)
    assert fr["mass_flow_rate"] == pytest.approx(2e-3, rel=0.15)


def test_discover_sweep_and_missing_runs(tmp_path):
    os.makedirs(tmp_path / "sw" / "orifice_0.00500")
    small_file(tmp_path / "sw" / "orifice_0.00500")
    S.write_sweep_summary(str(tmp_path / "sw"), [dict(orifice_diameter=0.005, status="ok"),
                                                dict(orifice_diameter=0.006, status="clogged")])
    coll = discover([str(tmp_path)])
    assert [r.name for r in coll.discharge] == ["orifice_0.00500"]
    assert coll.discharge[0].orifice_diameter == pytest.approx(0.005)
    assert coll.missing == [dict(sweep=str(tmp_path / "sw"), orifice_diameter=0.006, status="clogged")]
    with pytest.raises(SampleFileError, match="no such file or folder"):
        discover([str(tmp_path / "nope")])

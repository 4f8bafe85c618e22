"""Unit tests of the pure-Python scene modules (no YADE): parameters, time step, domain,
lattice, HDF5 writer and schema document."""
import json
import math
import os
import sys

import h5py
import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from tubeflow.core import params as P, schema, timestep  # noqa: E402
from tubeflow.core.domain import Domain, sphere_slab_volumes  # noqa: E402
from tubeflow.core.h5io import SampleWriter, checkpoint_row  # noqa: E402
from tubeflow.core.insertion import lattice_points  # noqa: E402


# ----------------------------------------------------------------------------- parameters
@pytest.mark.parametrize("overrides, needle", [
    ({"tube_diameter": -0.01}, "'tube_diameter'"),
    ({"orifice_diameters": [0.02]}, "'orifice_diameters'"),
    ({"orifice_diameters": [-0.004]}, "'orifice_diameters'"),
    ({"bogus_key": 1}, "unknown parameter 'bogus_key'"),
    ({"restitution_pp": 0.0}, "'restitution_pp'"),
    ({"restitution_pw": 1.2}, "'restitution_pw'"),
    ({"wall_segments": 2.5}, "'wall_segments'"),
    ({"friction_pp": "high"}, "'friction_pp'"),
    ({"rolling_friction_pp": 0.01}, "'rolling_friction_pp'"),
])
def test_bad_parameters_are_named(overrides, needle):
    with pytest.raises(P.ParameterError) as exc:
        P.resolve("quick", overrides)
    assert needle in str(exc.value)
    # the message gives the value and an allowed range or the known names
    assert ("allowed" in str(exc.value)) or ("known parameters" in str(exc.value))


def test_presets_resolve_and_thesis_is_table_4_1():
    for name in P.PRESETS:
        P.resolve(name)
    th = P.resolve("thesis")
    assert th["particle_diameter"] == 0.0003 and th["young_modulus"] == 75.8e9
    assert th["friction_pp"] == 0.8 and th["friction_pw"] == 0.5
    assert th["tube_diameter"] == 0.007747 and th["tube_length"] == 0.075


def test_fill_hash_ignores_orifice_but_not_friction():
    a = P.resolve("quick")
    b = P.resolve("quick", {"orifice_diameters": [0.004]})
    c = P.resolve("quick", {"friction_pw": 0.3})
    assert P.fill_hash(a) == P.fill_hash(b) != P.fill_hash(c)


def test_parse_assignments_literals():
    got = P.parse_assignments(["orifice_diameters=[0.004,0.005]", "seed=3", "contact_law=hertz_mindlin"])
    assert got == {"orifice_diameters": [0.004, 0.005], "seed": 3, "contact_law": "hertz_mindlin"}
    with pytest.raises(P.ParameterError):
        P.parse_assignments(["no_equals_sign"])


def test_material_file(tmp_path):
    path = tmp_path / "mat.json"
    path.write_text(json.dumps({"parameters": {"friction_pp": 0.42}}))
    assert P.resolve("quick", material_file=str(path))["friction_pp"] == 0.42
    path.write_text(json.dumps({"parameters": {"orifice_diameters": [0.004]}}))
    with pytest.raises(P.ParameterError, match="not a material"):
        P.resolve("quick", material_file=str(path))


# ----------------------------------------------------------------------------- time step
def test_time_step_limits_match_hand_calculation():
    r, E, nu, rho, v = 1.5e-4, 75.8e9, 0.235, 3934.06, 1.0
    G = E / (2 * (1 + nu))
    vr = (0.1631 * nu + 0.876605) * math.sqrt(G / rho)
    assert timestep.rayleigh_time(r, E, nu, rho) == pytest.approx(math.pi * r / vr)
    # eq. 19 by hand
    t2 = 2.94 * (5 * math.sqrt(2) * math.pi * rho * (1 - nu ** 2) / (4 * E)) ** 0.4 * r / v ** 0.2
    assert timestep.hertz_impact_time(r, E, nu, rho, v) == pytest.approx(t2)
    info = timestep.choose_time_step(r, E, nu, rho, v, 0.25)
    assert info["dt_limiting"] == "dt_rayleigh"           # stiff glass-ceramic: Rayleigh rules
    assert info["dt"] == pytest.approx(0.25 * info["dt_rayleigh"])
    assert 1.8e-7 < info["dt_rayleigh"] < 1.9e-7
    soft = timestep.choose_time_step(r, 1e6, nu, rho, 5.0, 1.0)
    assert soft["dt_limiting"] == "dt_travel"              # soft and fast: travel per step rules
    assert soft["dt"] == pytest.approx(r / 50.0)


# ----------------------------------------------------------------------------- domain
def test_sphere_slab_volumes_are_exact():
    rng = np.random.RandomState(0)
    z = rng.uniform(0.0, 0.01, 200)
    r = np.full(200, 0.0007)
    edges = np.linspace(-0.001, 0.011, 13)
    vols = sphere_slab_volumes(z, r, edges)
    assert np.allclose(vols.sum(axis=1), 4 / 3 * math.pi * r ** 3)     # each sphere fully counted
    # a sphere centred on an edge is split in equal halves
    half = sphere_slab_volumes(np.array([0.0]), np.array([0.001]), np.array([-0.002, 0.0, 0.002]))
    assert half[0, 0] == pytest.approx(half[0, 1])


def test_domain_volumes():
    dom = Domain(tube_radius=0.005, tube_length=0.03, funnel_radius=0.01, funnel_height=0.008, wall_segments=6,
                 slab_height=0.002)
    cone = math.pi * 0.008 / 3 * (0.005 ** 2 + 0.005 * 0.01 + 0.01 ** 2)
    assert dom.slab_volumes().sum() == pytest.approx(math.pi * 0.005 ** 2 * 0.03 + cone)
    assert dom.segment_areas().sum() == pytest.approx(2 * math.pi * 0.005 * 0.03)
    assert float(dom.wall_radius(0.034)) == pytest.approx(0.0075)


def test_lattice_points_fit_inside_and_do_not_overlap():
    p = P.resolve("tiny")
    d = P.derived(p)
    dom = Domain.from_params(p, d)
    pts = lattice_points(dom, p["particle_diameter"], d["fill_top"], 1.04, 0.015, p["facets_per_circle"],
                         p["funnel_wall_angle"], np.random.RandomState(1))
    from scipy.spatial import cKDTree
    dist, _ = cKDTree(pts).query(pts, k=2)
    assert dist[:, 1].min() >= p["particle_diameter"]
    rr = np.hypot(pts[:, 0], pts[:, 1])
    r = 0.5 * p["particle_diameter"]
    assert np.all(rr + r <= dom.wall_radius(pts[:, 2]) + 1e-12)
    assert pts[:, 2].min() >= r
    again = lattice_points(dom, p["particle_diameter"], d["fill_top"], 1.04, 0.015, p["facets_per_circle"],
                           p["funnel_wall_angle"], np.random.RandomState(1))
    assert np.array_equal(pts, again)                                  # seeded: deterministic
    top_up = lattice_points(dom, p["particle_diameter"], d["fill_top"], 1.04, 0.015, p["facets_per_circle"],
                            p["funnel_wall_angle"], np.random.RandomState(2), existing=pts)
    if len(top_up):
        dist, _ = cKDTree(pts).query(top_up, k=1)
        assert dist.min() >= p["particle_diameter"]


# ----------------------------------------------------------------------------- writer
def _writer(path):
    return SampleWriter(str(path), stage="discharge", n_segments=3, n_slabs=4, geometry={"tube_diameter": 0.01},
                        geometry_arrays={"slab_volume": np.ones(4)}, provenance={"seed": 1})


def test_writer_appends_and_survives_without_close(tmp_path):
    path = tmp_path / "samples.h5"
    w = _writer(path)
    for k in range(5):
        w.add_row("wall_samples", step=k, time=0.1 * k, normal_force=np.ones(3) * k, shear_force=np.zeros(3),
                  contact_count=np.arange(3), contact_area=np.zeros(3), plate_force=1.0, funnel_normal_force=0.0)
    w.flush()
    # a reader sees the flushed rows while the writer is still open (SWMR)
    with h5py.File(path, "r", swmr=True) as f:
        assert f["wall_samples/normal_force"].shape == (5, 3)
        assert f.attrs["schema_version"] == schema.SCHEMA_VERSION
        assert f["provenance"].attrs["status"] == "running"
    w.close({"status": "ok"})
    with h5py.File(path, "r") as f:
        assert f["provenance"].attrs["status"] == "ok"
        assert f["wall_samples/normal_force"][4, 0] == 4


def test_writer_resume_truncates_to_checkpoint(tmp_path):
    path = tmp_path / "samples.h5"
    w = _writer(path)
    w.add_rows("orifice_crossings", step=[1, 2], time=[0.1, 0.2], id=[5, 6], x=[0, 0], y=[0, 0], z=[0, 0],
               vx=[0, 0], vy=[0, 0], vz=[-1, -1], mass=[1e-6, 1e-6])
    checkpoint_row(w, 2, 0.2, "checkpoint.yade.gz")
    # rows written after the checkpoint, then the run is killed
    w.add_rows("orifice_crossings", step=[3], time=[0.3], id=[7], x=[0], y=[0], z=[0], vx=[0], vy=[0], vz=[-1],
               mass=[1e-6])
    w.flush()
    w.f.close()
    with h5py.File(path, "r") as f:
        lengths = json.loads(f["checkpoints/table_lengths"][-1])
    assert lengths["orifice_crossings"] == 2
    w2 = SampleWriter.open_for_resume(str(path), lengths)
    w2.add_rows("orifice_crossings", step=[3], time=[0.3], id=[7], x=[0], y=[0], z=[0], vx=[0], vy=[0], vz=[-1],
                mass=[1e-6])
    w2.close({"status": "ok"})
    with h5py.File(path, "r") as f:
        assert f["orifice_crossings/id"][:].tolist() == [5, 6, 7]      # no gap, no duplicate


def test_writer_flush_failing_part_way_keeps_columns_even(tmp_path):
    """A flush that fails after some columns of a table are written is retried whole."""
    path = tmp_path / "samples.h5"
    w = _writer(path)
    w.add_row("snapshot_index", step=1, time=0.1, start=0, count=3)
    w.flush()
    w.add_row("snapshot_index", step=2, time=0.2, start=3, count=3)
    w._buffers["snapshot_index"]["time"][0] = "not a time"     # planted: the 2nd column's write fails
    with pytest.raises(ValueError):
        w.flush()
    w._buffers["snapshot_index"]["time"][0] = 0.2
    w.add_row("snapshot_index", step=3, time=0.3, start=6, count=3)
    w.close({"status": "ok"})
    with h5py.File(path, "r") as f:
        g = f["snapshot_index"]
        assert {c: g[c].shape[0] for c in g} == {"step": 3, "time": 3, "start": 3, "count": 3}
        assert g["step"][:].tolist() == [1, 2, 3] and g["start"][:].tolist() == [0, 3, 6]


def test_writer_rejects_a_bad_value_before_buffering_it(tmp_path):
    w = _writer(tmp_path / "s.h5")
    with pytest.raises(TypeError, match="snapshot_index, column step"):
        w.add_row("snapshot_index", step=None, time=0.1, start=0, count=3)
    assert w.pending("snapshot_index") == 0          # nothing of the bad row kept
    w.add_row("snapshot_index", step=1, time=0.1, start=0, count=3)
    w.close()


def test_writer_rejects_wrong_columns(tmp_path):
    w = _writer(tmp_path / "s.h5")
    with pytest.raises(KeyError):
        w.add_row("system_samples", step=1)
    w.close()


def test_schema_document_is_in_sync():
    text = open(os.path.join(ROOT, "docs", "hdf5-schema.md")).read()
    assert schema.tables_markdown() in text
    assert f"version {schema.SCHEMA_VERSION}" in text


def test_parameter_document_table_is_in_sync():
    text = open(os.path.join(ROOT, "docs", "parameters.md")).read()
    assert P.README_BEGIN in text and P.describe_markdown() in text


def test_resume_after_a_killed_swmr_writer(tmp_path):
    """A writer killed with SIGKILL leaves the file flagged 'open for write'; it stays readable in
    SWMR mode and open_for_resume repairs it."""
    import subprocess
    path = tmp_path / "killed.h5"
    code = f"""
import os, sys, numpy as np
sys.path.insert(0, {ROOT!r})
from tubeflow.core.h5io import SampleWriter, checkpoint_row
w = SampleWriter({str(path)!r}, stage="discharge", n_segments=2, n_slabs=2, geometry={{}}, geometry_arrays={{}},
                 provenance={{}})
w.add_rows("orifice_crossings", step=[1, 2], time=[0.1, 0.2], id=[5, 6], x=[0, 0], y=[0, 0], z=[0, 0],
           vx=[0, 0], vy=[0, 0], vz=[-1, -1], mass=[1e-6, 1e-6])
checkpoint_row(w, 2, 0.2, "c.yade.gz")
w.add_rows("orifice_crossings", step=[3], time=[0.3], id=[7], x=[0], y=[0], z=[0], vx=[0], vy=[0], vz=[-1], mass=[1e-6])
w.flush()
os.kill(os.getpid(), 9)
"""
    proc = subprocess.run([sys.executable, "-c", code])
    assert proc.returncode == -9
    with pytest.raises(OSError):
        h5py.File(path, "r")
    with h5py.File(path, "r", swmr=True) as f:
        assert f["orifice_crossings/id"][:].tolist() == [5, 6, 7]
        lengths = json.loads(f["checkpoints/table_lengths"][-1])
    w = SampleWriter.open_for_resume(str(path), lengths)
    w.close({"status": "ok"})
    with h5py.File(path, "r") as f:
        assert f["orifice_crossings/id"][:].tolist() == [5, 6]
        assert f["provenance"].attrs["status"] == "ok"


def test_one_parameter_digest_behind_every_reuse_check():
    """Every "same parameters?" check is tubeflow.core.params.digest of its own parameter set, and the
    digest is the one the stored records were made with (sha256 of the sorted JSON)."""
    import hashlib
    import json
    from calibration import common, heap_params
    from drivers import study
    from drivers.thesis import cases as thesis_cases
    p = P.resolve("tiny")
    want = hashlib.sha256(json.dumps({s.name: p[s.name] for s in P.SPECS if s.fill}, sort_keys=True).encode())
    assert P.fill_hash(p) == want.hexdigest()[:16] == P.digest({s.name: p[s.name] for s in P.SPECS if s.fill})
    assert common.params_hash(p, exclude=["seed"]) == P.digest({k: v for k, v in p.items() if k != "seed"}, 10)
    h = heap_params.resolve_heap("tiny")
    assert heap_params.run_hash(h) == P.digest(h)
    assert study.case_params_hash(dict(overrides={})) == P.digest(P.resolve("study"))
    plan = thesis_cases.plan_case(thesis_cases.GROUPS["D7747_d600"], 0.0042)
    assert thesis_cases.params_hash(plan["params"]) == P.digest(
        {k: v for k, v in plan["params"].items() if k != "reinsertion_placement"})
    assert P.digest({"a": 1, "b": [0.1]}) == P.digest({"b": [0.1], "a": 1}) != P.digest({"a": 1, "b": [0.2]})


def test_one_parser_of_comma_separated_options():
    from tubeflow.core import cli
    assert cli.number_list("4.2, 5.4", "--orifices") == [4.2, 5.4]
    for text, positive, why in (("4.2,x", False, "is not a comma-separated list of numbers"), (" , ", False, "holds no number"),
                                ("1,-2", True, "every number must be > 0")):
        with pytest.raises(P.ParameterError, match=f"option --orifices: value .*{why}"):
            cli.number_list(text, "--orifices", positive=positive)


@pytest.mark.parametrize("module,args", [("drivers.reservoir_study", ["--heads", "0.5,x"]),
                                         ("drivers.window_study", ["--segments", "1,0,x"]),
                                         ("drivers.inclination", ["--angles", "0,thirty"]),
                                         ("drivers.thesis", ["run", "--orifices", "4.2;5.4", "--docs", ""])])
def test_drivers_refuse_a_bad_number_list_naming_the_option(module, args, tmp_path):
    import subprocess
    r = subprocess.run([sys.executable, "-m", module, *args, "--out", str(tmp_path / "o")], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, (module, r.stdout[-500:], r.stderr[-500:])
    assert "option --" in r.stderr and "is not a comma-separated list of numbers" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()

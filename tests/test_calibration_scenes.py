"""Calibration on real (tiny) YADE scenes: one heap end to end, its determinism, the time
limit and bad input; a tiny wall-friction tuning loop on the discharge scene. Seconds to a
minute each."""
import json
import math
import os
import subprocess

import h5py
import numpy as np
import pytest

from conftest import ROOT, load_json, requires_yade, run_yade

pytestmark = requires_yade
PY = "/usr/bin/python3" if os.path.exists("/usr/bin/python3") else "python3"


@pytest.fixture(scope="module")
def tiny_heap(tmp_path_factory):
    out = tmp_path_factory.mktemp("heap")
    proc = run_yade("calibration/angle_of_repose.py", "--preset", "tiny", "--out", str(out))
    return out, proc


def test_tiny_heap_settles_with_a_plausible_angle(tiny_heap):
    out, proc = tiny_heap
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    s = load_json(out / "summary.json")
    assert s["status"] == "settled", s["message"]
    assert 10.0 < s["angle_deg"] < 45.0
    for k in ("friction_pp", "angle_ci95_deg", "angle_com_deg", "n_particles", "t_simulated", "wall_seconds"):
        assert s[k] is not None and (not isinstance(s[k], float) or math.isfinite(s[k])), k
    assert s["angle_ci95_deg"] > 0 and 0 < s["angle_com_deg"] < 45
    assert s["n_particles"] + s["n_escaped"] == s["n_inserted"] > 100
    assert s["max_overlap_fraction"] < 0.05
    assert s["kinetic_energy_ratio"] < s["parameters"]["rest_kinetic_energy"]
    assert set(s["stage_times"]) == {"fill", "settle", "rest"}      # the cone is removed at once (tiny/quick)
    with h5py.File(out / "samples.h5", "r") as f:
        assert f["provenance"].attrs["status"] == "settled"
        assert f.attrs["stage"] == "heap"
        stages = {x.decode() if isinstance(x, bytes) else x for x in f["heap_samples/stage"][:]}
        assert {"fill", "settle", "rest"} <= stages
        ratio = f["heap_samples/kinetic_energy_ratio"][:]
        assert ratio[-1] < s["parameters"]["rest_kinetic_energy"]
        assert f["snapshot_index/count"].shape[0] == 2               # settled fill + final heap
        assert f["snapshot_index/count"][-1] == s["n_particles"]
        assert f["heap_sectors/angle_deg"].shape[0] == s["parameters"]["n_sectors"]
        used = f["heap_surface/used"][:] == 1
        assert used.sum() >= 3 * s["n_sectors_fitted"]
        # the reported angle is the mean of the sector fits stored in the file
        assert np.nanmean(f["heap_sectors/angle_deg"][:]) == pytest.approx(s["angle_deg"])


def test_heap_is_deterministic(tiny_heap, tmp_path):
    out, _ = tiny_heap
    proc = run_yade("calibration/angle_of_repose.py", "--preset", "tiny", "--out", str(tmp_path / "again"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    a, b = load_json(out / "summary.json"), load_json(tmp_path / "again" / "summary.json")
    for k in ("angle_deg", "angle_com_deg", "n_particles", "steps", "t_simulated"):
        assert a[k] == b[k], k
    # refuses to overwrite without --overwrite (exit 2)
    proc = run_yade("calibration/angle_of_repose.py", "--preset", "tiny", "--out", str(tmp_path / "again"))
    assert proc.returncode == 2 and "exists" in proc.stderr


def test_heap_time_limit_reports_not_settled_instead_of_an_angle(tmp_path):
    out = tmp_path / "limit"
    proc = run_yade("calibration/angle_of_repose.py", "--preset", "tiny", "--set", "rest_time_max=0.03",
                    "--set", "rest_time_min=0.0", "--out", str(out))
    assert proc.returncode == 3, proc.stderr[-2000:]
    s = load_json(out / "summary.json")
    assert s["status"] == "not_settled" and "rest_time_max" in s["message"]
    assert s["angle_deg"] is None and s["angle_ci95_deg"] is None


def test_heap_bad_input_exits_2_and_writes_nothing(tmp_path):
    out = tmp_path / "bad"
    proc = run_yade("calibration/angle_of_repose.py", "--set", "container_radius=0.001", "--out", str(out))
    assert proc.returncode == 2
    assert "'container_radius'" in proc.stderr and "allowed" in proc.stderr
    assert not out.exists()


def test_tiny_tuning_loop_moves_the_misfit_towards_zero(tmp_path):
    """The loop on a real scene where wall friction controls the rate: a converging hopper (the
    tiny funnel widened, a 3 mm tube, the orifice nearly as wide as the tube; measured here
    19.1 +- 0.5 g/s at friction_pw = 0 and 16.0 +- 0.5 at 0.9; a flat orifice plate's rate
    hardly depends on wall friction, see docs/calibration.md). Target 16.5 g/s from
    friction_pw = 0: two iterations, more wall friction, |misfit| shrinks; recorded; a rerun
    costs nothing. The fills stop settling after 0.1 s (settle_kinetic_energy 10: the loop is
    tested, not the settled packing; 18.7 g/s at friction_pw = 0 and 15.5 at 0.54 that way, 77 s
    for both iterations against 166 s with the full settle, beside one other job)."""
    targets = tmp_path / "targets.csv"
    targets.write_text("# test target for the tiny hopper\n"
                       "orifice_diameter,mass_flow_rate,particle_diameter,tube_diameter\n"
                       "0.0075,0.0165,0.001,0.008\n")
    out = tmp_path / "tune"
    args = ["calibration/tune_wall_friction.py", "--targets", str(targets), "--preset", "tiny", "--initial", "0.0",
            "--bounds", "0.0,1.5", "--prior-slope", "-0.25", "--max-step", "1.0", "--max-iterations", "2",
            "--tolerance", "0.01", "--out", str(out),
            "--set", "tube_length=0.003", "--set", "funnel_diameter=0.022", "--set", "wall_segments=1",
            "--set", "discharge_time_max=0.2", "--set", "min_discharge_time=0.08", "--set", "snapshot_interval=0.0",
            "--set", "settle_kinetic_energy=10.0", "--set", "settle_time_max=0.1"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run([PY, *args], cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    s = load_json(out / "tuning.json")
    hist = s["history"]
    assert len(hist) >= 2
    assert hist[0]["misfit"] > 0                                      # too much flow at friction_pw = 0 ...
    assert hist[1]["friction_pw"] > hist[0]["friction_pw"]          # ... so more wall friction
    assert abs(hist[1]["misfit"]) < abs(hist[0]["misfit"])
    assert s["friction_pw"] is not None and s["friction_pw_ci95"] > 0
    with h5py.File(out / "tuning.h5", "r") as f:
        assert f["tuning_history/iteration"].shape[0] == len(hist)
        assert np.allclose(f["tuning_history/misfit"][:], [h["misfit"] for h in hist])
        assert f["tuning_runs/orifice_diameter"].shape[0] == len(hist)
        assert np.all(f["tuning_runs/mass_flow_rate"][:] > 0)
    assert (out / "tuning_history.png").stat().st_size > 1000
    mat = load_json(out / "material.json")
    assert mat["parameters"]["friction_pw"] == s["friction_pw"]
    assert mat["calibration"]["friction_pw"]["value"] == s["friction_pw"]
    # the material file is accepted by the discharge scene's parameter resolution
    import sys
    sys.path.insert(0, ROOT)
    from tubeflow.core import params as P
    assert P.resolve("tiny", material_file=str(out / "material.json"))["friction_pw"] == s["friction_pw"]
    # rerun: every run is reused, same answer, no YADE run
    proc = subprocess.run([PY, *args], cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0
    again = load_json(out / "tuning.json")
    assert again["runs_this_call"] == 0 and again["friction_pw"] == s["friction_pw"]

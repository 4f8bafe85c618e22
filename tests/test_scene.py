"""Real tiny YADE scenes: conservation, static Janssen saturation, flow vs orifice, walls,
determinism, exit codes, bad input. Each scene runs in seconds."""
import json
import os

import h5py
import numpy as np
import pytest

from conftest import ROOT, load_json, requires_yade, run_yade

pytestmark = requires_yade


def _h5(path):
    return h5py.File(path, "r")


def test_particles_are_conserved_through_fill_and_discharge(tiny_sweep):
    fill = load_json(tiny_sweep / "fill" / "summary.json")
    assert fill["status"] == "ok"
    assert fill["n_present"] == fill["n_inserted"] > 300
    sweep = load_json(tiny_sweep / "summary.json")
    assert sweep["n_runs"] == 2
    for run in sweep["runs"]:
        assert run["n_inserted"] == fill["n_inserted"]
        assert run["n_inserted"] == run["n_remaining"] + run["n_discharged"]
        with _h5(tiny_sweep / run["run_dir"] / "samples.h5") as f:
            n_cross = f["orifice_crossings/id"].shape[0]
            ids = f["orifice_crossings/id"][:]
            present = f["system_samples/n_present"][:]
            gone = f["system_samples/n_discharged"][:]
            assert np.all(present + gone == run["n_inserted"])      # at every sample
            assert len(np.unique(ids)) == n_cross                   # each particle counted once
            assert n_cross >= run["n_discharged"]                   # removal happens below the plate
            assert n_cross - run["n_discharged"] < 60               # ... a few diameters below it


def test_plugged_orifice_gives_no_flow(tiny_sweep):
    with _h5(tiny_sweep / "fill" / "samples.h5") as f:
        assert f["orifice_crossings/id"].shape[0] == 0
        assert f["provenance"].attrs["status"] == "ok"
        assert f["system_samples/n_discharged"][-1] == 0
        creep = f["slab_samples/downward_volume_flow_rate"][-1].max() * f["geometry"].attrs["density"]
    flowing = min(r["mass_flow_rate"] for r in load_json(tiny_sweep / "summary.json")["runs"])
    assert creep < 0.05 * flowing          # the settled bed only creeps (KE criterion)


def test_open_orifice_flow_is_positive_steady_and_grows_with_orifice(tiny_sweep):
    runs = load_json(tiny_sweep / "summary.json")["runs"]
    rates = [r["mass_flow_rate"] for r in runs]
    assert all(r["status"] == "ok" for r in runs), [(r["status"], r["message"]) for r in runs]
    assert all(w > 0 for w in rates)
    assert rates[1] > 1.5 * rates[0]           # 5 mm -> 6 mm: Beverloo (k = 1.5) predicts 1.9x; 2.3-3.0x over seeds 1-5
    for r in runs:
        t0, t1 = r["steady_window"]
        assert 0 < t0 < t1 <= r["t_simulated"] + 1e-9
        assert r["mass_flow_rate_ci95"] < 0.5 * r["mass_flow_rate"]
        # steady: the discharged mass grows linearly over the window (rate of first and second half agree)
        with _h5(tiny_sweep / r["run_dir"] / "samples.h5") as f:
            t = np.sort(f["orifice_crossings/time"][:])
        mid = 0.5 * (t0 + t1)
        first = np.count_nonzero((t >= t0) & (t < mid))
        second = np.count_nonzero((t >= mid) & (t < t1))
        assert abs(first - second) < 4 * np.sqrt(first + second) + 5


def test_no_particle_outside_the_walls_and_small_overlaps(tiny_sweep):
    for name in ["fill"] + [r["run_dir"] for r in load_json(tiny_sweep / "summary.json")["runs"]]:
        with _h5(tiny_sweep / name / "samples.h5") as f:
            assert f["system_samples/n_outside"][:].max() == 0
            assert f["system_samples/max_overlap_pp"][:].max() < 0.05
            assert f["system_samples/max_overlap_pw"][:].max() < 0.05
            # crossings of the orifice plane lie inside the hole
            r = np.hypot(f["orifice_crossings/x"][:], f["orifice_crossings/y"][:])
            if r.size:
                assert r.max() < 0.5 * f["geometry"].attrs["orifice_diameter"]


def test_summary_has_the_documented_keys(tiny_sweep):
    keys = {"status", "orifice_diameter", "n_inserted", "n_discharged", "n_remaining", "dt", "steps",
            "t_simulated", "wall_seconds", "particle_steps_per_second", "mass_flow_rate",
            "mass_flow_rate_ci95", "steady_window"}
    for r in load_json(tiny_sweep / "summary.json")["runs"]:
        assert keys <= set(r)
        prov = _h5(tiny_sweep / r["run_dir"] / "samples.h5")["provenance"].attrs
        for k in ("dt_rayleigh", "dt_hertz", "dt_travel", "seed", "git_commit", "yade_version", "parameters_json"):
            assert k in prov
        assert prov["dt"] == pytest.approx(r["dt"])
        assert prov["dt"] <= min(prov["dt_rayleigh"], prov["dt_hertz"], prov["dt_travel"])


def test_static_wall_stress_saturates_with_depth(tmp_path):
    """Plugged narrow tube, 5 D tall (Janssen, eq. 24): the walls carry part of the weight (static
    force balance: plate + wall shear + funnel = weight), the plate feels less than the weight,
    and the wall stress grows with depth ever more slowly than hydrostatically (sigma/depth falls)."""
    out = tmp_path / "janssen"
    proc = run_yade("yade_scripts/tube_discharge.py", "--preset", "tiny", "--stage", "fill", "--out", str(out),
                    "--set", "tube_diameter=0.007", "--set", "tube_length=0.035", "--set", "wall_segments=7",
                    "--set", "funnel_diameter=0.009", "--set", "orifice_diameters=[0.004]",
                    "--set", "settle_kinetic_energy=1e-3")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    fill = load_json(out / "fill" / "summary.json")
    with _h5(out / "fill" / "samples.h5") as f:
        g = f["geometry"]
        w = f["wall_samples"]
        sigma = w["normal_force"][-3:].mean(axis=0) / g["wall_segment_area"][:]
        shear = w["shear_force"][-3:].sum(axis=1).mean()
        plate = w["plate_force"][-3:].mean()
        funnel = w["funnel_normal_force"][-3:].mean()
        lo, hi = g["wall_segment_z_lower"][:], g["wall_segment_z_upper"][:]
        d = g.attrs["particle_diameter"]
        mass = g.attrs["density"] * np.pi * d ** 3 / 6
    weight = fill["n_present"] * mass * 9.81
    assert abs(plate + shear + funnel - weight) < 0.05 * weight            # static equilibrium
    assert shear > 0.2 * weight                                            # the walls carry load
    assert plate < 0.8 * weight                                            # Janssen: plate < weight
    top = fill["bed_top"]
    # segments inside the bed (upper edge >= 2 d below the top centre: not the loose surface
    # layer, where the continuum Janssen profile does not hold), not on the plate
    full = (hi < top - 2 * d) & (lo > 0)
    depth = top - 0.5 * (lo + hi)
    ratio = sigma[full] / depth[full]               # hydrostatic would keep this constant
    assert ratio[0] < 0.85 * ratio[-1], (sigma, depth)   # deepest (first) vs shallowest (last)


def _tiny_det_args(out):
    return ["--preset", "tiny", "--out", str(out), "--set", "fill_rounds=1", "--set", "settle_time_max=0.1",
            "--set", "settle_kinetic_energy=10.0", "--set", "discharge_time_max=0.06", "--set",
            "orifice_diameters=[0.006]", "--set", "target_ci95_fraction=0", "--set", "tube_length=0.008",
            "--set", "min_discharge_time=0.0"]


def test_same_seed_gives_identical_output(tmp_path):
    results = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        proc = run_yade("yade_scripts/tube_discharge.py", *_tiny_det_args(out))
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
        with _h5(out / "orifice_0.00600" / "samples.h5") as f:
            results.append({k: f[k][:] for k in ("orifice_crossings/time", "orifice_crossings/id",
                                                  "wall_samples/normal_force", "snapshots/z")})
    for key in results[0]:
        assert results[0][key].size > 0
        assert np.array_equal(results[0][key], results[1][key]), key
    # and a different seed gives a different packing
    out = tmp_path / "seed2"
    proc = run_yade("yade_scripts/tube_discharge.py", *_tiny_det_args(out), "--set", "seed=2")
    assert proc.returncode == 0
    with _h5(out / "orifice_0.00600" / "samples.h5") as f:
        assert not np.array_equal(f["snapshots/z"][:], results[0]["snapshots/z"])


def test_failing_script_makes_yade_exit_nonzero(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("raise RuntimeError('deliberate failure')\n")
    proc = run_yade(str(bad))
    assert proc.returncode != 0
    ok = tmp_path / "ok.py"
    ok.write_text("import sys\nsys.exit(0)\n")
    assert run_yade(str(ok)).returncode == 0


@pytest.mark.parametrize("setting, needle", [
    ("particle_diameter=-0.001", "'particle_diameter'"),
    ("orifice_diameters=[0.02]", "'orifice_diameters'"),
    ("no_such_parameter=1", "unknown parameter 'no_such_parameter'"),
    ("restitution_pp=1.5", "'restitution_pp'"),
    ("restitution_pw=0", "'restitution_pw'"),
])
def test_bad_parameter_is_named_and_writes_nothing(tmp_path, setting, needle):
    out = tmp_path / "out"
    proc = run_yade("yade_scripts/tube_discharge.py", "--preset", "tiny", "--out", str(out), "--set", setting)
    assert proc.returncode == 2
    assert needle in proc.stderr
    assert not out.exists()


def test_existing_results_are_not_overwritten(tiny_sweep):
    before = (tiny_sweep / "summary.json").read_bytes()
    proc = run_yade("yade_scripts/tube_discharge.py", "--preset", "tiny", "--out", str(tiny_sweep))
    assert proc.returncode == 2 and "exists" in proc.stderr
    assert (tiny_sweep / "summary.json").read_bytes() == before


def test_guard_stops_an_unstable_run_with_a_clear_status(tmp_path):
    """A time step far beyond the stability limit must end with an 'unstable_*' status and no
    flow rate, not with silent garbage."""
    out = tmp_path / "unstable"
    proc = run_yade("yade_scripts/tube_discharge.py", *_tiny_det_args(out)[2:], "--out", str(out),
                    "--preset", "tiny", "--set", "dt_safety=6")
    assert proc.returncode == 3, proc.stdout[-2000:] + proc.stderr[-2000:]
    s = load_json(out / "fill" / "summary.json")
    assert s["status"] in ("unstable_energy", "unstable_overlap", "leak")
    assert not (out / "fill" / "filled.yade.gz").exists()


def _resume_args(tiny_sweep, out):
    return ["--preset", "tiny", "--stage", "discharge", "--filled", str(tiny_sweep / "fill"), "--out", str(out),
            "--set", "orifice_diameters=[0.006]", "--set", "discharge_time_max=0.2", "--set",
            "checkpoint_interval=0.05", "--set", "target_ci95_fraction=0", "--set", "sample_interval=0.004"]


def _assert_no_gaps_or_duplicates(f, sample_interval_steps=None):
    for table in ("system_samples", "wall_samples", "slab_samples"):
        steps = f[table + "/step"][:]
        assert np.all(np.diff(steps) > 0), table                   # no duplicate, in order
        if sample_interval_steps:
            assert np.all(np.diff(steps) == sample_interval_steps), table   # no gap
    ids = f["orifice_crossings/id"][:]
    assert len(np.unique(ids)) == len(ids)


def test_killed_discharge_resumes_without_gaps_or_duplicates(tiny_sweep, tmp_path):
    import shutil
    import signal
    import subprocess
    import time as _time
    from conftest import YADE
    full = tmp_path / "full"
    proc = run_yade("yade_scripts/tube_discharge.py", *_resume_args(tiny_sweep, full))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    run_full = full / "orifice_0.00600"
    ref = load_json(run_full / "summary.json")
    # a run killed after its first checkpoint
    killed = tmp_path / "killed"
    cmd = [YADE, "-n", "-x", os.path.join(ROOT, "yade_scripts/tube_discharge.py"), *_resume_args(tiny_sweep, killed)]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ck = killed / "orifice_0.00600" / "checkpoint.json"
    deadline = _time.time() + 120
    while not ck.exists() and _time.time() < deadline and p.poll() is None:
        _time.sleep(0.05)
    _time.sleep(0.3)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert ck.exists()
    assert not (killed / "orifice_0.00600" / "summary.json").exists()
    with h5py.File(killed / "orifice_0.00600" / "samples.h5", "r", swmr=True) as f:   # readable after the kill
        assert f["provenance"].attrs["status"] == "running"
    t_ck = load_json(ck)["time"]
    proc = run_yade("yade_scripts/tube_discharge.py", *_resume_args(tiny_sweep, killed), "--resume")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    res = load_json(killed / "orifice_0.00600" / "summary.json")
    assert res["status"] == "ok"
    assert res["steps"] == ref["steps"] and res["t_simulated"] == pytest.approx(ref["t_simulated"])
    assert res["n_inserted"] == res["n_remaining"] + res["n_discharged"]
    with h5py.File(killed / "orifice_0.00600" / "samples.h5", "r") as f, h5py.File(run_full / "samples.h5", "r") as g:
        period = int(np.median(np.diff(g["system_samples/step"][:])))
        _assert_no_gaps_or_duplicates(f, period)
        _assert_no_gaps_or_duplicates(g, period)
        assert f["system_samples/step"].shape == g["system_samples/step"].shape
        assert f["provenance"].attrs["status"] == "ok"
        # identical up to the checkpoint the resumed run started from
        a, b = f["orifice_crossings/time"][:], g["orifice_crossings/time"][:]
        assert np.array_equal(np.sort(a[a < t_ck - 1e-9]), np.sort(b[b < t_ck - 1e-9]))
    # the same flow rate within the intervals
    assert abs(res["mass_flow_rate"] - ref["mass_flow_rate"]) < 2 * (res["mass_flow_rate_ci95"] + ref["mass_flow_rate_ci95"])


def test_a_checkpoint_on_request_resumes_like_a_periodic_one(tiny_sweep, tmp_path):
    """drivers.thesis.carry's request file (tubeflow.core.runfiles.CHECKPOINT_REQUEST) makes a running
    discharge write a checkpoint now, between periodic ones (here none is due: the interval is
    longer than the run); killed right after it, the run resumes to the uninterrupted steps with
    identical crossings up to the checkpoint."""
    import signal
    import subprocess
    import time as _time
    from conftest import YADE
    from tubeflow.core.runfiles import CHECKPOINT_REQUEST
    args = lambda out: [a.replace("checkpoint_interval=0.05", "checkpoint_interval=1.0") for a in _resume_args(tiny_sweep, out)]
    full = tmp_path / "full"
    proc = run_yade("yade_scripts/tube_discharge.py", *args(full))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    ref = load_json(full / "orifice_0.00600" / "summary.json")
    assert not (full / "orifice_0.00600" / "checkpoint.json").exists()        # no periodic checkpoint
    killed = tmp_path / "killed"
    run_dir = killed / "orifice_0.00600"
    p = subprocess.Popen([YADE, "-n", "-x", os.path.join(ROOT, "yade_scripts/tube_discharge.py"), *args(killed)],
                         cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = _time.time() + 120
    while not (run_dir / "samples.h5").exists() and _time.time() < deadline and p.poll() is None:
        _time.sleep(0.05)
    (run_dir / CHECKPOINT_REQUEST).write_text("now")
    while not (run_dir / "checkpoint.json").exists() and _time.time() < deadline and p.poll() is None:
        _time.sleep(0.05)
    _time.sleep(0.3)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert (run_dir / "checkpoint.json").exists(), "no checkpoint written on request"
    assert not (run_dir / CHECKPOINT_REQUEST).exists()                       # seen and removed
    assert not (run_dir / "summary.json").exists()
    t_ck = load_json(run_dir / "checkpoint.json")["time"]
    assert 0.0 < t_ck < 0.2
    proc = run_yade("yade_scripts/tube_discharge.py", *args(killed), "--resume")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    res = load_json(run_dir / "summary.json")
    assert res["status"] == "ok" and res["steps"] == ref["steps"]
    with h5py.File(run_dir / "samples.h5", "r") as f, h5py.File(full / "orifice_0.00600" / "samples.h5", "r") as g:
        _assert_no_gaps_or_duplicates(f)
        a, b = f["orifice_crossings/time"][:], g["orifice_crossings/time"][:]
        assert np.array_equal(np.sort(a[a < t_ck - 1e-9]), np.sort(b[b < t_ck - 1e-9]))


def test_scene_runs_as_a_yade_batch_table_line(tmp_path):
    """Parameters arrive through readParamsFromTable: same names as --set, plus run control."""
    import subprocess
    out = tmp_path / "batch_out"
    table = tmp_path / "cases.table"
    table.write_text(
        "description preset out stage fill_rounds settle_time_max settle_kinetic_energy discharge_time_max "
        "orifice_diameters target_ci95_fraction tube_length min_discharge_time seed\n"
        f"ok_case 'tiny' '{out}' 'all' 1 0.1 10.0 0.04 [0.006] 0 0.008 0.0 7\n"
        f"bad_case 'tiny' '{out}_bad' 'all' 1 0.1 10.0 0.04 [0.006] 0 0.008 0.0 -1\n")
    proc = subprocess.run(["yade-batch", "--job-threads=1", "-j", "1", "--nice", "0", "--plot-update=0",
                           "--log", str(tmp_path / "@.log"), str(table),
                           os.path.join(ROOT, "yade_scripts/tube_discharge.py")],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0          # yade-batch exits 0 even when a job fails ...
    s = load_json(out / "orifice_0.00600" / "summary.json")
    assert s["status"] == "ok"
    assert s["parameters"]["seed"] == 7 and s["parameters"]["tube_length"] == 0.008
    assert s["parameters"]["orifice_diameters"] == [0.006]
    # ... so the driver must look at each job: the bad line wrote nothing and its log names the value
    assert not (tmp_path / "batch_out_bad").exists()
    log = (tmp_path / "bad_case.log").read_text()
    assert "'seed'" in log and "-1" in log


def test_dry_run_estimates_without_running(tmp_path):
    out = tmp_path / "dry"
    proc = run_yade("yade_scripts/tube_discharge.py", "--preset", "tiny", "--dry-run", "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = proc.stdout[proc.stdout.index("{"):proc.stdout.rindex("}") + 1]
    info = json.loads(text)
    for k in ("n_particles_estimate", "dt", "dt_limits", "total_steps_estimate", "cpu_hours_estimate",
              "particle_steps_per_second"):
        assert k in info
    assert 300 < info["n_particles_estimate"] < 3000
    assert info["dt"] <= min(info["dt_limits"].values())
    assert info["cpu_hours_estimate"] > 0
    assert not out.exists()


def test_pause_after_step_lets_the_step_finish_before_run_returns(tmp_path):
    """The stop every stage rule and guard uses: the engines after the stopping callback finish
    their step before O.run(N, True) returns in the main thread (O.pause() inside a PyRunner does
    not wait for them: the race that emptied a sample-file buffer under a flush)."""
    script = tmp_path / "stop.py"
    script.write_text(f"""
import sys, time, builtins
sys.path.insert(0, {ROOT!r})
from yade import O
from yade.wrapper import PyRunner
from tubeflow.scenes.scenecore import pause_after_step
seen = []
builtins.stop_now = lambda: pause_after_step() if O.iter == 5 else None
def late():
    if O.iter == 5:
        time.sleep(0.3)
        seen.append(O.iter)
builtins.late = late
O.dt = 1e-3
O.engines = [PyRunner(command="stop_now()", iterPeriod=1), PyRunner(command="late()", iterPeriod=1)]
O.run(100, True)
print("RESULT", seen, O.iter)
""")
    proc = run_yade(str(script))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "RESULT [5] 6" in proc.stdout          # the late runner ran before run() returned; one step only

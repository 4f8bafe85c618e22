"""The scaling driver's commands run end to end on the tiny scene (``--smoke``): the fill, the
-j1/-j2 discharges and YADE's MPI module (``yade.mpy`` under ``mpirun``, 3 ranks) on the same
filled state. The figures of a smoke run mean nothing (the scene is tiny, the machine shared);
this checks that the commands work and that the MPI run conserves the particles and stays close
to the serial one."""
import json
import os
import subprocess

import pytest

from conftest import requires_yade

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@requires_yade
def test_scaling_smoke_runs_threads_and_mpi(tmp_path):
    out = tmp_path / "scaling"
    proc = subprocess.run(["/usr/bin/python3", "-m", "drivers.scaling", "--smoke", "--skip-campaign", "--repeats", "1",
                           "--mpi-steps", "40", "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    res = json.load(open(out / "scaling.json"))
    runs = res["threads"]["runs"]
    assert [r["threads"] for r in runs] == [1, 2] and all(r["exit"] == 0 for r in runs)
    assert all(r["particle_steps_per_second"] > 0 for r in runs)
    # the same scene, the same number of steps: -j2 gives the same step count as -j1
    assert runs[0]["steps"] == runs[1]["steps"]
    serial, mpi = res["mpi"]["serial"], res["mpi"]["mpi_np3"]
    assert serial["exit"] == 0 and mpi["exit"] == 0, (serial.get("error"), mpi.get("error"))
    assert mpi["ranks"] == 3 and mpi["iter"] == serial["iter"]
    assert serial["n_spheres_after"] == serial["n_spheres"] == mpi["n_spheres_after"]   # no sphere lost by the split
    # 40 steps of a settled bed: the mean height agrees to a small fraction of a diameter
    d = 0.001
    assert abs(mpi["mean_z"] - serial["mean_z"]) < 0.01 * d
    assert mpi["kinetic_energy"] == pytest.approx(serial["kinetic_energy"], rel=0.2)


@requires_yade
def test_scaling_case_times_one_job_two_jobs_and_two_threads_from_the_cases_fill(tmp_path):
    """``--case``: a campaign case from its own fill, short and long runs in three settings; the
    marginal rates are positive, the two-job setting has two jobs, and every run of a setting
    made the same number of steps (the same case, the same simulated time)."""
    out = tmp_path / "camp"
    table = tmp_path / "one.table"
    table.write_text("description preset out stage orifice_diameters fill_rounds\n"
                     f"do6 'tiny' '{out}' 'discharge' [0.006] 1\n")
    fill = subprocess.run(["yade", "-n", "-x", os.path.join(ROOT, "yade_scripts", "tube_discharge.py"), "--preset", "tiny",
                           "--set", "orifice_diameters=[0.006]", "--set", "fill_rounds=1", "--stage", "fill", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert fill.returncode == 0, fill.stdout[-2000:] + fill.stderr[-2000:]
    res_dir = tmp_path / "scaling"
    proc = subprocess.run(["/usr/bin/python3", "-m", "drivers.scaling", "--skip-threads", "--skip-mpi", "--skip-campaign",
                           "--case", f"{table}:do6", "--case-time", "0.01", "--out", str(res_dir)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    c = json.load(open(res_dir / "scaling.json"))["case"]
    assert "threads" not in json.load(open(res_dir / "scaling.json"))
    assert c["case"] == "do6" and c["n_particles"] > 0
    for name, jobs in (("one_job", 1), ("two_jobs", 2), ("two_threads", 1)):
        st = c["settings"][name]
        assert len(st["runs"]["long"]) == len(st["runs"]["short"]) == len(st["particle_steps_per_second_per_job"]) == jobs
        assert len({r["steps"] for r in st["runs"]["long"]}) == 1
        assert st["runs"]["long"][0]["steps"] > st["runs"]["short"][0]["steps"]
        assert all(r > 0 for r in st["particle_steps_per_second_per_job"])
    thr = {k: v["throughput_particle_steps_per_second"] for k, v in c["settings"].items()}
    assert c["ratio_two_jobs_over_one"] == thr["two_jobs"] / thr["one_job"]


def test_scaling_case_names_a_missing_table_or_case(tmp_path):
    proc = subprocess.run(["/usr/bin/python3", "-m", "drivers.scaling", "--skip-threads", "--skip-mpi", "--skip-campaign",
                           "--case", str(tmp_path / "none.table"), "--out", str(tmp_path / "s")],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "--case" in proc.stderr and "does not exist" in proc.stderr
    table = tmp_path / "one.table"
    table.write_text("description preset out stage orifice_diameters\n"
                     f"do6 'tiny' '{tmp_path / 'camp'}' 'discharge' [0.006]\n")
    proc = subprocess.run(["/usr/bin/python3", "-m", "drivers.scaling", "--skip-threads", "--skip-mpi", "--skip-campaign",
                           "--case", f"{table}:do9", "--out", str(tmp_path / "s")],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "no case 'do9'" in proc.stderr and "do6" in proc.stderr
    proc = subprocess.run(["/usr/bin/python3", "-m", "drivers.scaling", "--skip-threads", "--skip-mpi", "--skip-campaign",
                           "--case", str(table), "--out", str(tmp_path / "s")],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "has no fill" in proc.stderr

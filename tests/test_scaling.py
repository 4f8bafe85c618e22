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

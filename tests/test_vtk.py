"""ParaView output (``vtk_interval``): off by default; when set, YADE's VTKRecorder writes the
spheres (radius, id, velocity) at the set interval and the walls once per discharge."""
import glob
import json
import os
import re

import numpy as np

from conftest import requires_yade, run_yade


def _points(path):
    with open(path, "rb") as fh:
        head = fh.read(4000).decode("latin-1")
    return int(re.search(r'NumberOfPoints="\s*(\d+)', head).group(1)), head


@requires_yade
def test_vtk_output_when_asked_only(tiny_sweep, tmp_path):
    assert not glob.glob(os.path.join(str(tiny_sweep), "**", "*.vtu"), recursive=True)      # default: off
    out = str(tmp_path / "vtk_run")
    proc = run_yade("yade_scripts/tube_discharge.py", "--preset", "tiny", "--stage", "discharge", "--filled",
                    os.path.join(str(tiny_sweep), "fill"), "--set", "orifice_diameters=[0.006]", "--set",
                    "discharge_time_max=0.1", "--set", "vtk_interval=0.025", "--out", out)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    run = os.path.join(out, "orifice_0.00600")
    spheres = sorted(glob.glob(os.path.join(run, "vtk", "spheres-spheres.*.vtu")),
                     key=lambda p: int(p.split(".")[-2]))
    walls = glob.glob(os.path.join(run, "vtk", "walls-facets.*.vtu"))
    assert len(walls) == 1
    assert 4 <= len(spheres) <= 5                      # 0.1 s every 0.025 s (the first at the opening)
    n_inserted = json.load(open(os.path.join(run, "summary.json")))["n_inserted"]
    n0, head = _points(spheres[0])
    assert n0 == n_inserted                            # at the opening every particle is there
    for name in ("radii", "id", "linVelVec"):
        assert f'Name="{name}"' in head
    n_last, _ = _points(spheres[-1])
    assert 0 < n_last < n0                             # batch feed: particles have left
    nw, _ = _points(walls[0])
    assert nw > 0
    # the plain-Python reader (postproc.vtu) decodes the recorder's base64 + zlib arrays
    from postproc.vtu import read_vtu, render_frame
    d = read_vtu(spheres[0])
    assert d["Points"].shape == (n0, 3) and d["radii"].shape == (n0,) and d["linVelVec"].shape == (n0, 3)
    assert len(set(d["id"].astype(int))) == n0                  # one point per particle
    assert abs(float(d["radii"][0]) - 0.0005) < 1e-12           # d = 1 mm
    par = json.load(open(os.path.join(run, "summary.json")))["parameters"]
    in_tube = d["Points"][:, 2] < par["tube_length"]                        # (above it: the funnel)
    assert in_tube.sum() > n0 / 2
    rho = np.hypot(d["Points"][in_tube, 0], d["Points"][in_tube, 1])
    assert float(rho.max()) < par["tube_diameter"] / 2                      # every tube centre inside the wall
    png = render_frame(spheres[-1], str(tmp_path / "frame.png"))
    assert os.path.getsize(png) > 10000

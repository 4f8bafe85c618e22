"""drivers.thesis.carry: a campaign's resumable state packed into a carry folder outside git and
restored on another machine (synthetic run folders; the scene's own resume is tested in test_scene.py)."""
import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from drivers.thesis import carry
from drivers.campaign import checkpoint_problem
from tubeflow.core.h5io import SampleWriter, checkpoint_row, copy_for_resume

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GROUP = "D7747_d300"          # a real group: prune() reads its orifices


def _crossings(w, ids):
    n = len(ids)
    w.add_rows("orifice_crossings", step=list(ids), time=[0.01 * i for i in ids], id=list(ids), x=[0] * n,
               y=[0] * n, z=[0] * n, vx=[0] * n, vy=[0] * n, vz=[-1] * n, mass=[1e-6] * n)


def _running_case(root, case="orifice_0.00720", group=GROUP, t=0.25, rows=(1, 2, 3), after=(4, 5)):
    """A group folder with a fill and a case killed after a checkpoint (rows written after the
    checkpoint included); the sample writer is left open as a running scene leaves it."""
    gdir = os.path.join(root, group)
    fill = os.path.join(gdir, "fill")
    os.makedirs(fill, exist_ok=True)
    for f, text in (("filled.yade.gz", "FILLED-STATE"), ("fill_meta.json", '{"fill_hash": "abc"}'),
                    ("summary.json", '{"wall_seconds": 2700}')):
        with open(os.path.join(fill, f), "w") as fh:
            fh.write(text)
    run = os.path.join(gdir, case)
    os.makedirs(run, exist_ok=True)
    w = SampleWriter(os.path.join(run, "samples.h5"), stage="discharge", n_segments=3, n_slabs=4,
                     geometry={"tube_diameter": 0.007747}, geometry_arrays={"slab_volume": np.ones(4)},
                     provenance={"seed": 1})
    _crossings(w, rows)
    state = f"checkpoint_{len(rows)}.yade.gz"
    checkpoint_row(w, len(rows), t, state)
    with open(os.path.join(run, state), "w") as fh:
        fh.write(f"STATE-AT-{t}")
    ck = dict(step=len(rows), time=t, state_file=state, table_lengths=w.table_lengths())
    with open(os.path.join(run, "checkpoint.json"), "w") as fh:
        json.dump(ck, fh)
    _crossings(w, after)          # after the checkpoint: dropped by a resume, and by the carry
    w.flush()
    return run, w


def test_pack_then_unpack_restores_a_resumable_case(tmp_path):
    run, w = _running_case(str(tmp_path / "runs"))
    lines = carry.pack(str(tmp_path / "runs"), str(tmp_path / "carry"), records=str(tmp_path / "records"))
    w.f.close()
    assert any("checkpoint at t = 0.250 s carried" in x for x in lines)
    assert any("fill/filled.yade.gz: carried" in x for x in lines)
    carried = tmp_path / "carry" / GROUP / "orifice_0.00720"
    with h5py.File(carried / "samples.h5", "r") as f:        # cut to the checkpoint: rows 4, 5 dropped
        assert f["orifice_crossings/id"][:].tolist() == [1, 2, 3]
        assert f["orifice_crossings/id"].maxshape[0] is None          # still appendable
    fresh = tmp_path / "fresh"
    lines = carry.unpack(str(tmp_path / "carry"), str(fresh))
    assert any("fill: restored" in x for x in lines) and any("restored" in x and "orifice" in x for x in lines)
    rdir = fresh / GROUP / "orifice_0.00720"
    assert checkpoint_problem(str(rdir)) is None
    assert (fresh / GROUP / "fill" / "filled.yade.gz").read_text() == "FILLED-STATE"
    assert (rdir / "checkpoint_3.yade.gz").read_text() == "STATE-AT-0.25"
    ck = json.loads((rdir / "checkpoint.json").read_text())
    w2 = SampleWriter.open_for_resume(str(rdir / "samples.h5"), ck["table_lengths"])   # the scene's resume path
    _crossings(w2, [4])
    w2.close({"status": "ok"})
    with h5py.File(rdir / "samples.h5", "r") as f:
        assert f["orifice_crossings/id"][:].tolist() == [1, 2, 3, 4]


def test_unpack_never_replaces_newer_state(tmp_path):
    _, w = _running_case(str(tmp_path / "runs"), t=0.25)
    carry.pack(str(tmp_path / "runs"), str(tmp_path / "carry"), records=None)
    w.f.close()
    # here a later checkpoint (0.5 s) and a different fill already exist: both kept
    here = str(tmp_path / "here")
    _, w3 = _running_case(here, t=0.5, rows=(1, 2, 3, 4, 5, 6), after=())
    w3.f.close()
    (tmp_path / "here" / GROUP / "fill" / "filled.yade.gz").write_text("OTHER-FILL")
    lines = carry.unpack(str(tmp_path / "carry"), here)
    assert any("t = 0.500 s is here, left alone" in x for x in lines)
    assert (tmp_path / "here" / GROUP / "fill" / "filled.yade.gz").read_text() == "OTHER-FILL"
    assert json.loads((tmp_path / "here" / GROUP / "orifice_0.00720" / "checkpoint.json").read_text())["time"] == 0.5
    # a finished case is left alone too
    (tmp_path / "here" / GROUP / "orifice_0.00720" / "summary.json").write_text("{}")
    assert any("finished here" in x for x in carry.unpack(str(tmp_path / "carry"), here))


def test_recorded_cases_and_unneeded_fills_are_dropped(tmp_path):
    _, w = _running_case(str(tmp_path / "runs"))
    w.f.close()
    records = tmp_path / "records"
    carry.pack(str(tmp_path / "runs"), str(tmp_path / "carry"), records=str(records))
    assert (tmp_path / "carry" / GROUP / "orifice_0.00720").is_dir()
    (records / GROUP).mkdir(parents=True)
    (records / GROUP / "orifice_0.00720.json").write_text("{}")
    lines = carry.prune(str(tmp_path / "carry"), str(records))
    assert lines == [f"{GROUP}/orifice_0.00720: has a record, dropped from the carry"]
    assert (tmp_path / "carry" / GROUP / "fill" / "filled.yade.gz").is_file()    # other orifices need it
    from drivers.thesis.cases import GROUPS
    from tubeflow.core.runfiles import orifice_run_name
    for o in GROUPS[GROUP].orifices:
        (records / GROUP / (orifice_run_name(o) + ".json")).write_text("{}")
    assert carry.prune(str(tmp_path / "carry"), str(records)) == [
        f"{GROUP}: every case has a record, fill dropped from the carry"]
    assert not (tmp_path / "carry" / GROUP).exists()


def test_pack_skips_finished_and_unusable_cases(tmp_path):
    run, w = _running_case(str(tmp_path / "runs"))
    w.f.close()
    os.remove(os.path.join(run, "checkpoint_3.yade.gz"))          # a torn pair: not carried
    lines = carry.pack(str(tmp_path / "runs"), str(tmp_path / "carry"), records=None)
    assert not any("orifice" in x for x in lines)
    assert not (tmp_path / "carry" / GROUP / "orifice_0.00720").exists()


def test_copy_for_resume_refuses_a_file_shorter_than_its_checkpoint(tmp_path):
    run, w = _running_case(str(tmp_path / "runs"))
    w.f.close()
    with pytest.raises(ValueError, match="orifice_crossings/.* has 5 rows, the checkpoint says 9"):
        copy_for_resume(os.path.join(run, "samples.h5"), str(tmp_path / "x.h5"), {"orifice_crossings": 9})
    assert not (tmp_path / "x.h5").exists() and not (tmp_path / "x.h5.tmp").exists()


def test_cli_bad_folder_is_a_clear_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "drivers.thesis.carry", "pack", "--out", str(tmp_path / "nope"),
                        "--carry", str(tmp_path / "carry")], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2 and "--out" in r.stderr and "no such folder" in r.stderr
    assert not (tmp_path / "carry").exists()


def test_thesis_run_unpacks_the_carried_state_of_its_cases_first(tmp_path, monkeypatch):
    """On a fresh machine ``drivers.thesis run`` resumes from the carry: the carried fill and
    checkpoint are in place when the campaign starts (the campaign itself is stubbed here), and
    a case the driver does not run is not unpacked."""
    from drivers.thesis import driver as thesis
    _, w = _running_case(str(tmp_path / "old"), case="orifice_0.00720")
    w.f.close()
    _, w = _running_case(str(tmp_path / "old"), case="orifice_0.00600")
    w.f.close()
    carry.pack(str(tmp_path / "old"), str(tmp_path / "carry"), records=None)
    seen = {}

    def fake_campaign_run(table, jobs, state, on_case_end=None):
        gdir = os.path.dirname(table)
        seen["fill"] = os.path.isfile(os.path.join(gdir, "fill", "filled.yade.gz"))
        seen["cases"] = sorted(c for c in os.listdir(gdir) if c.startswith("orifice_"))
        seen["resumable"] = checkpoint_problem(os.path.join(gdir, "orifice_0.00720")) is None
        return 0
    monkeypatch.setattr(thesis.campaign, "run", fake_campaign_run)
    status = thesis.run(["beverloo_particle_size"], str(tmp_path / "new"), jobs=1, records=str(tmp_path / "rec"),
                        only_groups=[GROUP], only_orifices=[0.0072], carry_root=str(tmp_path / "carry"))
    assert status == 1                     # the stub left no summary: not recorded
    assert seen == {"fill": True, "cases": ["orifice_0.00720"], "resumable": True}
    # the tiny scale never takes the campaign's carried state
    seen.clear()
    thesis.run(["beverloo_particle_size"], str(tmp_path / "tiny"), jobs=1, records=str(tmp_path / "rec2"),
               scale="tiny", only_groups=[GROUP], carry_root=str(tmp_path / "carry"))
    assert seen["fill"] is False and seen["cases"] == []


def test_fresh_pack_asks_running_cases_for_a_checkpoint_and_waits(tmp_path):
    """pack --fresh: a running case (samples.h5 just written) gets the request file and is
    waited for; a case that stopped long ago is not asked; one that never answers is reported
    and its last periodic checkpoint carried, the request file removed."""
    import threading
    import time as _time
    from tubeflow.core.runfiles import CHECKPOINT_REQUEST
    root = str(tmp_path / "runs")
    live, w1 = _running_case(root, case="orifice_0.00720")
    dead, w2 = _running_case(root, case="orifice_0.00600")
    mute, w3 = _running_case(root, case="orifice_0.00480")
    for w in (w1, w2, w3):
        w.f.close()
    old = _time.time() - 3600
    os.utime(os.path.join(dead, "samples.h5"), (old, old))

    def scene():                 # answers like the scene's checkpoint_request runner
        req = os.path.join(live, CHECKPOINT_REQUEST)
        for _ in range(200):
            if os.path.exists(req):
                with open(os.path.join(live, "checkpoint.json")) as fh:
                    ck = json.load(fh)
                ck["time"] = 0.3
                with open(os.path.join(live, "checkpoint.json"), "w") as fh:
                    json.dump(ck, fh)
                os.remove(req)
                return
            _time.sleep(0.02)
    th = threading.Thread(target=scene)
    th.start()
    lines = carry.request_checkpoints(root, wait_seconds=1.5, poll=0.05)
    th.join()
    assert f"{GROUP}/orifice_0.00720: checkpoint written on request" in lines
    assert any(x.startswith(f"{GROUP}/orifice_0.00480: no checkpoint within 1.5 s") for x in lines)
    assert not any("orifice_0.00600" in x for x in lines)               # not running: not asked
    assert not any(os.path.exists(os.path.join(d, CHECKPOINT_REQUEST)) for d in (live, dead, mute))
    lines = carry.pack(root, str(tmp_path / "carry"), records=None)
    assert f"{GROUP}/orifice_0.00720: checkpoint at t = 0.300 s carried" in lines

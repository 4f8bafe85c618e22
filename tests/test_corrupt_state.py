"""Corrupt or unusable state is detected, never continued (docs/exit-status.md): each damaged
file, a full disk and a read-only folder give one line naming the file or folder and what to do,
exit status 4, and leave every earlier file as it was. Real tiny scenes: one fill and one short
discharge with periodic checkpoints per module, copied for each case."""
import hashlib
import json
import os
import shutil
import subprocess
import tempfile

import h5py
import pytest

from conftest import ROOT, load_json, requires_yade, run_yade

from tubeflow.core.runfiles import EXIT_STATE, CorruptFileError, read_json

RUN = "orifice_0.00600"
SCENE = "yade_scripts/tube_discharge.py"


def _args(fill, out):
    return ["--preset", "tiny", "--stage", "discharge", "--filled", str(fill), "--out", str(out),
            "--set", "orifice_diameters=[0.006]", "--set", "discharge_time_max=0.1", "--set",
            "checkpoint_interval=0.03", "--set", "target_ci95_fraction=0", "--set", "sample_interval=0.004"]


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A tiny fill and one discharge that wrote periodic checkpoints (its last one is kept)."""
    root = tmp_path_factory.mktemp("corrupt_base")
    proc = run_yade(SCENE, "--preset", "tiny", "--stage", "fill", "--out", str(root))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    proc = run_yade(SCENE, *_args(root / "fill", root / "done"))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert (root / "done" / RUN / "checkpoint.json").exists()
    return root


def _killed_copy(base, tmp_path, name="killed"):
    """The finished run without its summary: what a run killed after its last checkpoint leaves
    (the resume cuts the tables back to the checkpoint's lengths)."""
    out = tmp_path / name
    shutil.copytree(base / "done" / RUN, out / RUN)
    (out / RUN / "summary.json").unlink()
    return out


def _digests(folder):
    return {p: hashlib.sha256((folder / p).read_bytes()).hexdigest() for p in sorted(os.listdir(folder))}


def _state(out):
    return out / RUN / load_json(out / RUN / "checkpoint.json")["state_file"]


def _resume_refused(base, out, needle):
    """--resume exits 4 with one error line containing ``needle``; nothing in the run folder changed."""
    before = _digests(out / RUN)
    proc = run_yade(SCENE, *_args(base / "fill", out), "--resume")
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("tubeflow: error:")]
    assert proc.returncode == EXIT_STATE, proc.stdout[-1500:] + proc.stderr[-1500:]
    assert len(errors) == 1 and needle in errors[0], proc.stderr[-1500:]
    assert "Traceback" not in proc.stderr
    assert _digests(out / RUN) == before                    # nothing appended, overwritten or removed
    return errors[0]


pytestmark = requires_yade


def test_checkpoint_cut_to_half_its_size_is_refused(base, tmp_path):
    out = _killed_copy(base, tmp_path)
    state = _state(out)
    recorded = load_json(out / RUN / "checkpoint.json")["state_bytes"]
    assert recorded == state.stat().st_size
    with open(state, "r+b") as fh:
        fh.truncate(recorded // 2)
    msg = _resume_refused(base, out, f"{state} is corrupt: {recorded // 2} bytes, {recorded} when it was written")
    assert f"move or delete {out / RUN}" in msg


def test_zero_byte_checkpoint_is_refused(base, tmp_path):
    out = _killed_copy(base, tmp_path)
    _state(out).write_bytes(b"")
    _resume_refused(base, out, f"{_state(out)} is corrupt: empty (0 bytes)")


def test_checkpoint_with_the_recorded_size_but_other_bytes_is_refused(base, tmp_path):
    out = _killed_copy(base, tmp_path)
    state = _state(out)
    data = bytearray(state.read_bytes())
    data[len(data) // 2] ^= 0xFF
    state.write_bytes(bytes(data))
    _resume_refused(base, out, "its SHA-256 differs from the one recorded")


def test_truncated_checkpoint_without_a_recorded_size_is_found_by_its_gzip_stream(base, tmp_path):
    """A checkpoint.json written before sizes were recorded: the state's gzip stream is read whole."""
    out = _killed_copy(base, tmp_path)
    ck = load_json(out / RUN / "checkpoint.json")
    for k in ("state_bytes", "state_sha256"):
        ck.pop(k)
    (out / RUN / "checkpoint.json").write_text(json.dumps(ck))
    state = _state(out)
    with open(state, "r+b") as fh:
        fh.truncate(state.stat().st_size // 2)
    _resume_refused(base, out, "Compressed file ended before the end-of-stream marker was reached")


def test_sample_file_truncated_as_by_a_kill_during_a_flush_is_refused(base, tmp_path):
    out = _killed_copy(base, tmp_path)
    h5 = out / RUN / "samples.h5"
    with open(h5, "r+b") as fh:
        fh.truncate(h5.stat().st_size // 2)
    _resume_refused(base, out, f"{h5} is corrupt: HDF5 cannot open it (Unable to open file (truncated file")


def test_sample_file_shorter_than_the_checkpoint_is_refused(base, tmp_path):
    out = _killed_copy(base, tmp_path)
    h5 = out / RUN / "samples.h5"
    n = load_json(out / RUN / "checkpoint.json")["table_lengths"]["system_samples"]
    with h5py.File(h5, "r+") as f:
        for c in f["system_samples"]:
            f["system_samples"][c].resize((n - 2,) + f["system_samples"][c].shape[1:])
    _resume_refused(base, out, f"{h5} is corrupt: table system_samples/")
    with h5py.File(h5, "r") as f:
        assert f["system_samples/step"].shape[0] == n - 2


def test_checkpoint_json_cut_in_half_is_refused(base, tmp_path):
    out = _killed_copy(base, tmp_path)
    ck = out / RUN / "checkpoint.json"
    ck.write_bytes(ck.read_bytes()[: ck.stat().st_size // 2])
    _resume_refused(base, out, f"{ck} is corrupt: not valid JSON")


def test_summary_json_cut_in_half_is_refused_by_a_resume(base, tmp_path):
    out = tmp_path / "finished"
    shutil.copytree(base / "done" / RUN, out / RUN)
    summary = out / RUN / "summary.json"
    summary.write_bytes(summary.read_bytes()[: summary.stat().st_size // 2])
    msg = _resume_refused(base, out, f"{summary} is corrupt: not valid JSON")
    assert "delete it to resume" in msg


def test_corrupt_filled_state_is_refused_before_a_discharge(base, tmp_path):
    fill = tmp_path / "fill"
    shutil.copytree(base / "fill", fill)
    state = fill / "filled.yade.gz"
    with open(state, "r+b") as fh:
        fh.truncate(state.stat().st_size // 2)
    proc = run_yade(SCENE, *_args(fill, tmp_path / "out"))
    assert proc.returncode == EXIT_STATE, proc.stderr[-1500:]
    assert f"{state} is corrupt" in proc.stderr and "fill again" in proc.stderr
    assert not (tmp_path / "out" / RUN / "samples.h5").exists()


def _mount(*args):
    return subprocess.run(["mount", *args], capture_output=True, text=True)


@pytest.fixture
def small_disk():
    """A 4.4 MiB tmpfs: room for a discharge's sample file and one checkpoint, not two."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    where = tempfile.mkdtemp(prefix="tubeflow_small_disk_")
    proc = _mount("-t", "tmpfs", "-o", "size=4400k", "tmpfs", where)
    if proc.returncode != 0:
        os.rmdir(where)
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    yield where
    subprocess.run(["umount", where], check=False)
    os.rmdir(where)


def test_full_disk_stops_the_run_keeps_its_checkpoint_and_resumes_once_freed(base, small_disk):
    out = os.path.join(small_disk, "out")
    proc = run_yade(SCENE, *_args(base / "fill", out))
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("tubeflow: error:")]
    assert proc.returncode == EXIT_STATE, proc.stdout[-1500:] + proc.stderr[-1500:]
    assert len(errors) == 1 and "the disk is full" in errors[0] and out in errors[0], proc.stderr[-1500:]
    run_dir = os.path.join(out, RUN)
    ck = load_json(os.path.join(run_dir, "checkpoint.json"))
    assert os.path.getsize(os.path.join(run_dir, ck["state_file"])) == ck["state_bytes"]   # the last one, whole
    assert not os.path.exists(os.path.join(run_dir, "summary.json"))
    assert not [f for f in os.listdir(run_dir) if f.endswith(".tmp.yade.gz")]
    assert _mount("-o", "remount,size=40m", small_disk).returncode == 0              # space freed
    proc = run_yade(SCENE, *_args(base / "fill", out), "--resume")
    assert proc.returncode == 0, proc.stdout[-1500:] + proc.stderr[-1500:]
    res = load_json(os.path.join(run_dir, "summary.json"))
    ref = load_json(base / "done" / RUN / "summary.json")
    assert res["status"] == "ok" and res["steps"] == ref["steps"]
    with h5py.File(os.path.join(run_dir, "samples.h5"), "r") as f, \
            h5py.File(base / "done" / RUN / "samples.h5", "r") as g:
        assert f["system_samples/step"].shape == g["system_samples/step"].shape        # no gap, no duplicate


@pytest.fixture
def read_only_copy(base, tmp_path):
    """A killed run's folder seen through a read-only bind mount (root ignores permission bits)."""
    if os.geteuid() != 0:
        pytest.skip("a read-only bind mount needs root")
    src = _killed_copy(base, tmp_path, "src")
    ro = tmp_path / "ro"
    ro.mkdir()
    if _mount("--bind", str(src), str(ro)).returncode != 0:
        pytest.skip("bind mounts are not permitted here")
    proc = _mount("-o", "remount,ro,bind", str(ro))
    if proc.returncode != 0:
        subprocess.run(["umount", str(ro)], check=False)
        pytest.skip(f"cannot remount read-only here: {proc.stderr.strip()}")
    yield ro
    subprocess.run(["umount", str(ro)], check=False)


def test_read_only_output_folder_is_refused(base, read_only_copy):
    msg = _resume_refused(base, read_only_copy, "the folder is read-only")
    assert str(read_only_copy / RUN) in msg
    proc = run_yade(SCENE, *_args(base / "fill", read_only_copy / "new"))
    assert proc.returncode == EXIT_STATE and "the folder is read-only" in proc.stderr, proc.stderr[-1500:]


def test_campaign_does_not_run_or_clear_a_case_whose_checkpoint_is_corrupt(base, tmp_path):
    from drivers.campaign import case_plan, corrupt_state
    from drivers.campaign_table import read_campaign
    out = _killed_copy(base, tmp_path, "o")
    table = tmp_path / "t.table"
    table.write_text("description preset out orifice_diameters discharge_time_max checkpoint_interval "
                     "target_ci95_fraction sample_interval\nc1 'tiny' 'o' [0.006] 0.1 0.03 0 0.004\n")
    case = read_campaign(str(table), cwd=str(tmp_path), check_existing=False)[0]
    assert case_plan(case) == "resume" and corrupt_state(str(out / RUN)) is None
    _state(out).write_bytes(b"")
    assert case_plan(case) == "corrupt"
    assert corrupt_state(str(out / RUN)).endswith(f"move or delete {out / RUN} to run this case again from its "
                                                  f"filled state (or restore the file from a copy and resume)")
    proc = subprocess.run(["/usr/bin/python3", "-m", "drivers.campaign", "case-plan", str(table), "2"],
                          cwd=str(tmp_path), capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=ROOT))
    assert proc.returncode == EXIT_STATE and "is corrupt: empty (0 bytes)" in proc.stderr, proc.stderr
    assert _state(out).exists() and (out / RUN / "samples.h5").exists()       # nothing removed


# ------------------------------------------------------------------ the one JSON reader (no scene)
def test_one_json_reader_names_the_corrupt_file_everywhere(tmp_path):
    import calibration.common as C
    from postproc.io import SampleFileError, read_json as postproc_read_json
    bad = tmp_path / "summary.json"
    bad.write_text('{"status": "ok", "mass_flow_ra')
    with pytest.raises(CorruptFileError, match=rf"{bad} is corrupt: not valid JSON \(30 bytes; line 1 column 18: Unterminated string"):
        read_json(str(bad))
    with pytest.raises(CorruptFileError, match=f"{bad} is corrupt"):
        C.read_json(str(bad))                       # no longer None: no silent re-run over it
    with pytest.raises(SampleFileError, match=f"{bad} is corrupt"):
        postproc_read_json(str(bad))
    assert read_json(str(tmp_path / "absent.json"), missing_ok=True) is None
    assert C.read_json(str(tmp_path / "absent.json")) is None
    assert postproc_read_json(str(tmp_path / "absent.json")) is None


#: enable once drivers.thesis.cases.load_record reads through tubeflow.core.runfiles.read_json
#: (docs/exit-status.md, "A thesis record JSON ...")
RECORD_READER_ENABLED = True


def _thesis_plan():
    from drivers.thesis.cases import GROUPS, TINY_ORIFICES, plan_case
    name = sorted(GROUPS)[0]
    return dict(plan_case(GROUPS[name], TINY_ORIFICES[0], "tiny"), group=name, orifice_diameter=TINY_ORIFICES[0])


def test_thesis_record_with_another_parameter_hash_is_not_stored(tmp_path):
    """A changed parameter (another hash) means 'not stored: run again' -- not an error."""
    from drivers.thesis.cases import load_record, record_path
    plan = _thesis_plan()
    path = record_path(str(tmp_path), plan["group"], plan["orifice_diameter"])
    os.makedirs(os.path.dirname(path))
    with open(path, "w") as fh:
        json.dump(dict(params_hash="0" * 16, mass_flow_rate=1.0), fh)
    assert load_record(str(tmp_path), plan) is None


@pytest.mark.skipif(not RECORD_READER_ENABLED, reason="drivers.thesis.cases.load_record does not use "
                    "tubeflow.core.runfiles.read_json yet (docs/exit-status.md)")
def test_corrupt_thesis_record_names_the_file(tmp_path):
    from drivers.thesis.cases import load_record, record_path
    plan = _thesis_plan()
    path = record_path(str(tmp_path), plan["group"], plan["orifice_diameter"])
    os.makedirs(os.path.dirname(path))
    with open(path, "w") as fh:
        fh.write('{"params_hash": "abc", "mass_fl')
    with pytest.raises(CorruptFileError, match=f"{path} is corrupt: not valid JSON"):
        load_record(str(tmp_path), plan)


def test_campaign_refuses_a_corrupt_fill_meta_json(tmp_path):
    """The table check finds it first (drivers.campaign_table): bad input, nothing run."""
    fill = tmp_path / "o" / "fill"
    fill.mkdir(parents=True)
    (fill / "filled.yade.gz").write_bytes(b"")
    (fill / "fill_meta.json").write_text('{"fill_hash": "ab')
    table = tmp_path / "t.table"
    table.write_text("description preset out orifice_diameters\nc1 'tiny' 'o' [0.006]\n")
    proc = subprocess.run(["/usr/bin/python3", "-m", "drivers.campaign", "run", str(table), "--state",
                           str(tmp_path / "state")], cwd=str(tmp_path), capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=ROOT), timeout=120)
    assert proc.returncode == 2, proc.stdout[-1500:] + proc.stderr[-1500:]
    assert f"{fill / 'fill_meta.json'} is unreadable" in proc.stderr and "remove it or use another 'out'" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "state" / "fills.table").exists()


def test_campaign_exits_4_when_a_scene_finds_its_state_corrupt(base, tmp_path):
    """The fill matches (same fill hash) but its state was cut: the discharge job exits 4, and
    so does the campaign; the fill and the table's other files are left as they were."""
    fill = tmp_path / "o" / "fill"
    shutil.copytree(base / "fill", fill)
    state = fill / "filled.yade.gz"
    with open(state, "r+b") as fh:
        fh.truncate(state.stat().st_size // 2)
    before = _digests(fill)
    table = tmp_path / "t.table"
    table.write_text("description preset out orifice_diameters discharge_time_max\nc1 'tiny' 'o' [0.006] 0.1\n")
    proc = subprocess.run(["/usr/bin/python3", "-m", "drivers.campaign", "run", str(table), "--state",
                           str(tmp_path / "state")], cwd=str(tmp_path), capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=ROOT), timeout=300)
    assert proc.returncode == EXIT_STATE, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "c1" in proc.stdout and "exit 4" in proc.stdout
    log = (tmp_path / "state" / "logs" / "c1.log").read_text()
    assert f"tubeflow: error: {state} is corrupt" in log
    assert _digests(fill) == before

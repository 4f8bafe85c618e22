"""One run per output folder (tubeflow.core.runlock): a second run on a held folder refuses at once,
naming the holder, with exit status 4 -- for ./run_all.sh, the campaign, thesis and study
drivers and the scene itself; the holder's own jobs go on under its lock."""
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, requires_yade, run_yade

from tubeflow.core import runlock
from tubeflow.core.runfiles import EXIT_STATE

PY = "/usr/bin/python3" if os.path.exists("/usr/bin/python3") else sys.executable


def _env():
    env = dict(os.environ, PYTHONPATH=ROOT)
    env.pop(runlock.ENV, None)             # these tests' children start outside any hold
    return env


def _start(cmd, env=None):
    return subprocess.Popen(cmd, cwd=ROOT, env=env or _env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


def _wait_for_holder(folder, needle, proc, timeout=60.0):
    path = os.path.join(folder, runlock.LOCK_NAME)
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if os.path.exists(path) and needle in open(path).read():
            return open(path).read().strip()
        time.sleep(0.05)
    raise AssertionError(f"no holder {needle!r} in {path} (exit {proc.poll()})")


def _stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)       # its own process group: the holder and what it started
    proc.wait()


@pytest.fixture
def held(tmp_path):
    """``tmp_path/out`` held by another process (a sleeper started under the lock)."""
    out = tmp_path / "out"
    proc = _start([PY, "-m", "tubeflow.core.runlock", "hold", str(out), "a test holder", "--", "sleep", "60"])
    holder = _wait_for_holder(str(out), "a test holder", proc)
    yield out, proc, holder
    _stop(proc)


def _refused(proc, out, pid):
    assert proc.returncode == EXIT_STATE, proc.stdout[-1500:] + proc.stderr[-1500:]
    lines = [ln for ln in proc.stderr.splitlines() if "is in use by another run" in ln]
    assert len(lines) == 1, proc.stderr[-1500:]
    assert str(out) in lines[0] and f"pid {pid} " in lines[0] and "use another output folder" in lines[0]
    assert "Traceback" not in proc.stderr


def test_a_second_holder_is_refused_naming_the_first(held):
    out, proc, holder = held
    assert holder.startswith(f"pid {proc.pid} on ") and "a test holder, since " in holder
    with pytest.raises(runlock.FolderBusy, match=rf"{out} is in use by another run \(pid {proc.pid} on .*a test holder"):
        runlock.acquire(str(out), "a second")
    with pytest.raises(runlock.FolderBusy):
        runlock.refuse_if_held(str(out))


def test_the_lock_is_free_once_its_holder_is_killed(held):
    out, proc, _ = held
    _stop(proc)
    path = runlock.acquire(str(out), "after the kill")
    try:
        assert f"pid {os.getpid()} " in open(path).read()
    finally:
        runlock.release(path)
    assert runlock.ENV not in os.environ or path not in os.environ[runlock.ENV]


def test_holds_nest_in_one_process_and_pass_to_children(tmp_path):
    out = str(tmp_path / "out")
    with runlock.hold([out, out], "outer"):
        with runlock.hold(out, "inner"):               # re-entrant: no self-refusal
            pass
        code = ("import sys; from tubeflow import runlock; runlock.refuse_if_held(sys.argv[1]); "
                "p = runlock.acquire(sys.argv[1], 'child'); print(runlock.held_by_ancestor(sys.argv[1]))")
        child = subprocess.run([PY, "-c", code, out], cwd=ROOT, capture_output=True, text=True,
                               env=dict(os.environ, PYTHONPATH=ROOT))
        assert child.returncode == 0 and child.stdout.strip() == "True", child.stderr
        other = subprocess.run([PY, "-c", code, out], cwd=ROOT, capture_output=True, text=True, env=_env())
        assert other.returncode != 0 and "FolderBusy" in other.stderr and f"pid {os.getpid()} " in other.stderr
    assert subprocess.run([PY, "-c", code, out], cwd=ROOT, capture_output=True, env=_env()).returncode == 0


def test_a_folder_made_for_the_lock_alone_is_removed_again(tmp_path):
    """A run refused for its input after taking the lock leaves no folder behind."""
    out = tmp_path / "new" / "out"
    with pytest.raises(ValueError):
        with runlock.hold(str(out), "refused later"):
            assert (out / runlock.LOCK_NAME).exists()
            raise ValueError("bad input")
    assert not (tmp_path / "new").exists()
    with runlock.hold(str(out), "writes"):
        (out / "result.json").write_text("{}")
    assert (out / "result.json").exists()


def test_run_all_sweep_and_quick_refuse_a_held_folder(held):
    out, proc, _ = held
    for cmd, env in ((["./run_all.sh", "sweep", "tiny", str(out)], {}), (["./run_all.sh"], {"OUT": str(out)})):
        t0 = time.time()
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=dict(_env(), **env), timeout=60)
        _refused(p, out, proc.pid)
        assert time.time() - t0 < 30                  # at once: no dependency check, no fill


def test_campaign_refuses_a_held_case_folder(held, tmp_path):
    out, proc, _ = held
    table = tmp_path / "t.table"
    table.write_text(f"description preset out orifice_diameters\nc1 'tiny' '{out}' [0.006]\n")
    p = subprocess.run([PY, "-m", "drivers.campaign", "run", str(table), "--state", str(tmp_path / "state")],
                       cwd=ROOT, capture_output=True, text=True, env=_env(), timeout=60)
    _refused(p, out, proc.pid)
    assert not (tmp_path / "state" / "fills.table").exists()          # nothing was started


def test_a_second_campaign_on_the_same_state_folder_is_refused(tmp_path):
    state = tmp_path / "state"
    holder = _start([PY, "-m", "tubeflow.core.runlock", "hold", str(state), "drivers.campaign run t.table", "--",
                     "sleep", "60"])
    try:
        _wait_for_holder(str(state), "drivers.campaign", holder)
        table = tmp_path / "t.table"
        table.write_text("description preset out orifice_diameters\nc1 'tiny' 'o' [0.006]\n")
        p = subprocess.run([PY, "-m", "drivers.campaign", "run", str(table), "--state", str(state)],
                           cwd=str(tmp_path), capture_output=True, text=True, env=_env(), timeout=60)
        _refused(p, state, holder.pid)
    finally:
        _stop(holder)


def test_thesis_driver_refuses_a_held_output_folder(held):
    out, proc, _ = held
    p = subprocess.run([PY, "-m", "drivers.thesis", "run", "--scale", "tiny", "--out", str(out), "--carry", ""],
                       cwd=ROOT, capture_output=True, text=True, env=_env(), timeout=120)
    _refused(p, out, proc.pid)


def test_study_driver_refuses_a_held_output_folder(held):
    out, proc, _ = held
    p = subprocess.run([PY, "-m", "drivers.study", "--out", str(out), "--docs", "", "--records", ""],
                       cwd=ROOT, capture_output=True, text=True, env=_env(), timeout=120)
    _refused(p, out, proc.pid)


@requires_yade
def test_scene_refuses_a_folder_another_run_holds(held):
    out, proc, _ = held
    p = run_yade("yade_scripts/tube_discharge.py", "--preset", "tiny", "--stage", "fill", "--out", str(out),
                 env={runlock.ENV: ""})
    _refused(p, out, proc.pid)
    assert not (out / "fill").exists()


@requires_yade
def test_two_run_all_sweeps_on_one_folder(tmp_path):
    """A real sweep holds its folder (run_all.sh itself, then its jobs); a second sweep, a
    campaign and a scene started by hand on that folder refuse at once naming it."""
    out = tmp_path / "sweep"
    first = _start(["./run_all.sh", "sweep", "tiny", str(out)], env=dict(_env(), JOBS="1"))
    try:
        holder = _wait_for_holder(str(out), "./run_all.sh sweep tiny", first)
        assert holder.startswith(f"pid {first.pid} on ")          # the script itself holds it (exec)
        p = subprocess.run(["./run_all.sh", "sweep", "tiny", str(out)], cwd=ROOT, capture_output=True, text=True,
                           env=_env(), timeout=60)
        _refused(p, out, first.pid)
        table = tmp_path / "t.table"
        table.write_text(f"description preset out orifice_diameters\nc1 'tiny' '{out}' [0.006]\n")
        p = subprocess.run([PY, "-m", "drivers.campaign", "run", str(table), "--state", str(tmp_path / "state")],
                           cwd=ROOT, capture_output=True, text=True, env=_env(), timeout=60)
        _refused(p, out, first.pid)
        # the sweep's own fill job runs under the sweep's hold
        deadline = time.time() + 120
        while not (out / "fill" / "samples.h5").exists() and time.time() < deadline and first.poll() is None:
            time.sleep(0.1)
        assert (out / "fill" / "samples.h5").exists(), f"the sweep's fill did not start (exit {first.poll()})"
    finally:
        _stop(first)


@pytest.mark.parametrize("module", ["drivers.bench", "drivers.reservoir_study", "drivers.window_study",
                                    "drivers.inclination", "drivers.scaling"])
def test_every_study_driver_refuses_a_held_output_folder(held, module):
    """The drivers run directly (not through run_all.sh) hold their --out too: the second run on
    a held folder refuses before it starts anything."""
    out, proc, _holder = held
    before = sorted(os.listdir(out))
    r = subprocess.run([PY, "-m", module, "--out", str(out)], cwd=ROOT, env=_env(), capture_output=True,
                       text=True, timeout=120)
    _refused(r, out, proc.pid)
    assert sorted(os.listdir(out)) == before

"""Shared functions and fixtures for tests that run real (tiny) YADE scenes."""
import fcntl
import json
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

YADE = shutil.which("yade") or "/usr/bin/yade"


def run_yade(script, *args, timeout=600, env=None):
    """Run ``yade -n -x script args`` and return the CompletedProcess (never raises on rc)."""
    full_env = dict(os.environ, OMP_NUM_THREADS="1")
    full_env.pop("YADE_BATCH", None)
    if env:
        full_env.update(env)
    return subprocess.run([YADE, "-n", "-x", os.path.join(ROOT, script), *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, env=full_env)


def scene_folder(tmp_path_factory, name, *args):
    """The discharge scene run once (``args``) into a fresh temporary folder ``name``; its exit
    status must be 0. The module-scoped real-scene fixtures are this."""
    out = tmp_path_factory.mktemp(name)
    proc = run_yade("yade_scripts/tube_discharge.py", *args, "--out", str(out))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out


def load_json(path):
    with open(path) as fh:
        return json.load(fh)


requires_yade = pytest.mark.skipif(not os.path.exists(YADE), reason="YADE is not installed")


def shared_tmp_dir(tmp_path_factory, name):
    """A folder ``name`` shared by every pytest-xdist worker of one test run (the run's own
    temporary base without xdist), and the lock file that serialises building it."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent                  # pytest-N/popen-gwK -> pytest-N, one per run
    return base / name, base / (name + ".lock")


@pytest.fixture(scope="session")
def tiny_sweep(tmp_path_factory):
    """One tiny fill + two orifice discharges (5 and 6 mm), the shared real-scene fixture: it is
    the regression reference's ``batch`` scene run with the reference seed
    (:func:`drivers.regression_reference.run_scene`), so ``test_regression.py`` pins these very
    numbers instead of running the scene again. Built once per test run even when several xdist
    workers ask for it (the first builds it under a lock, the others wait and reuse it; a failed
    build is retried by the next worker, never half-reused)."""
    from drivers import regression_reference as RR
    with open(RR.REFERENCE) as fh:
        seed = json.load(fh)["reference_seed"]
    out, lock_path = shared_tmp_dir(tmp_path_factory, "tiny_sweep")
    done = out / ".complete"
    with open(lock_path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            if out.exists():
                shutil.rmtree(out)
            proc = RR.run_scene("batch", str(out), seed)
            if proc.returncode != 0:
                raise RuntimeError(f"tiny sweep failed (rc={proc.returncode}):\n{proc.stdout[-3000:]}\n"
                                   f"{proc.stderr[-3000:]}")
            done.touch()
    return out

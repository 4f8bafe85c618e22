"""Shared helpers for tests that run real (tiny) YADE scenes."""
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


def load_json(path):
    with open(path) as fh:
        return json.load(fh)


requires_yade = pytest.mark.skipif(not os.path.exists(YADE), reason="YADE is not installed")


@pytest.fixture(scope="session")
def tiny_sweep(tmp_path_factory):
    """One tiny fill + two orifice discharges (the shared real-scene fixture)."""
    out = tmp_path_factory.mktemp("tiny_sweep")
    proc = run_yade("yade_scripts/tube_discharge.py", "--preset", "tiny", "--out", str(out))
    if proc.returncode != 0:
        raise RuntimeError(f"tiny sweep failed (rc={proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return out

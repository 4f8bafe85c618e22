"""One launcher: every YADE and yade-batch subprocess is built by tubeflow.core.launch and honours
TUBEFLOW_YADE. A stand-in ``yade`` (and ``yade-batch`` beside it) records its command line; each
driver's launch goes to it."""
import json
import os
import re
import stat

import pytest

from conftest import ROOT

from tubeflow.core import launch

FAKE = """#!/bin/sh
# stand-in for {name}: record the command line, write nothing else
echo "{name} $*" >> "{record}"
exit 0
"""


@pytest.fixture()
def fake_yade(tmp_path, monkeypatch):
    record = tmp_path / "calls.txt"
    folder = tmp_path / "bin"
    folder.mkdir()
    for name in ("yade", "yade-batch"):
        path = folder / name
        path.write_text(FAKE.format(name=name, record=record))
        path.chmod(path.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv(launch.YADE_ENV, str(folder / "yade"))
    monkeypatch.delenv("YADE_BATCH", raising=False)
    return record


def _calls(record):
    return record.read_text().splitlines() if record.exists() else []


def test_commands_and_environment():
    cmd = launch.scene_command("yade_scripts/tube_discharge.py", ["--preset", "tiny"], threads=2, yade="/x/yade")
    assert cmd == ["/x/yade", "-n", "-j", "2", "-x", os.path.join(ROOT, "yade_scripts/tube_discharge.py"),
                   "--preset", "tiny"]
    env = launch.scene_env(3)
    assert env["OMP_NUM_THREADS"] == "3" and env["HDF5_USE_FILE_LOCKING"] == "FALSE" and "YADE_BATCH" not in env


def test_every_driver_launches_through_tubeflow_yade(fake_yade, tmp_path):
    from calibration import common
    from drivers import batch, bench, regression_reference, verification
    assert launch.yade_executable().endswith("bin/yade") and launch.yade_batch_executable().endswith("bin/yade-batch")
    bench.yade_run(["--preset", "tiny"], 1, str(tmp_path / "bench.log"))
    regression_reference.run_scene("batch", str(tmp_path / "rr"), 1)
    common.run_scene("calibration/angle_of_repose.py", ["--preset", "tiny"], str(tmp_path / "cal" / "heap.log"))
    with pytest.raises(verification.VerificationError):        # the stand-in writes no JSON
        verification.run_scene("quick")
    (tmp_path / "b").mkdir()
    batch.run_batch(str(tmp_path / "t.table"), str(tmp_path / "b"), 2)
    calls = _calls(fake_yade)
    assert len(calls) == 5, calls
    assert sum(c.startswith("yade -n -j 1 -x ") for c in calls) == 4
    assert any(c.startswith("yade-batch --job-threads=1 -j 2 ") for c in calls)
    with open(tmp_path / "bench.log") as fh:          # a log starts with the command it ran
        assert fh.readline().startswith("$ " + launch.yade_executable())


def test_no_other_module_writes_a_yade_command_line():
    """Outside tubeflow/core/launch.py no driver or library module spells a yade executable into a
    command (tests, the scenes themselves and the shell driver are not launch sites)."""
    pattern = re.compile(r"""\[\s*["'](?:yade|yade-batch)["']|which\(["']yade|["']/usr/bin/yade["']""")
    bad = []
    for folder in ("drivers", "calibration", "tubeflow", "postproc"):
        for name in sorted(os.listdir(os.path.join(ROOT, folder))):
            path = os.path.join(ROOT, folder, name)
            if not name.endswith(".py") or path == os.path.join(ROOT, "tubeflow", "launch.py"):
                continue
            text = open(path).read()
            bad += [f"{folder}/{name}:{i}" for i, line in enumerate(text.splitlines(), 1) if pattern.search(line)]
    assert not bad, bad

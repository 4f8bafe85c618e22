"""The one way the package starts YADE: every scene and ``yade-batch`` subprocess is built here.

Drivers never write a YADE command line themselves: :func:`scene_command` and
:func:`batch_command` build them, :func:`scene_env` the environment, and :func:`run` /
:func:`start` run them (output to a log file or captured). One environment variable chooses the
executable for all of them:

* ``TUBEFLOW_YADE``: the ``yade`` executable (default: ``yade`` on ``PATH``, else ``/usr/bin/yade``);
* ``yade-batch`` is the one beside it (``yade`` -> ``yade-batch`` in the same folder), else
  ``yade-batch`` on ``PATH``.

A scene runs as ``yade -n -j THREADS -x SCRIPT ARGS`` with ``OMP_NUM_THREADS = THREADS``,
``HDF5_USE_FILE_LOCKING=FALSE`` (a reader of a running ``samples.h5`` must not lock its writer
out) and no inherited ``YADE_BATCH`` (which would make the scene read a table line instead of its
command line). Plain Python, no YADE.
"""
from __future__ import annotations

import os
import shlex
import shutil
import subprocess
from typing import Dict, List, Optional, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
#: the environment variable naming the yade executable
YADE_ENV = "TUBEFLOW_YADE"
#: the discharge scene
TUBE_SCENE = os.path.join(ROOT, "yade_scripts", "tube_discharge.py")


def yade_executable(explicit: Optional[str] = None) -> str:
    """``explicit``, else ``$TUBEFLOW_YADE``, else ``yade`` on ``PATH``, else ``/usr/bin/yade``."""
    return explicit or os.environ.get(YADE_ENV) or shutil.which("yade") or "/usr/bin/yade"


def yade_batch_executable(explicit: Optional[str] = None) -> str:
    """``yade-batch`` beside :func:`yade_executable` (``yade-2023`` -> ``yade-2023-batch`` too),
    else ``yade-batch`` on ``PATH``."""
    yade = yade_executable(explicit)
    folder, name = os.path.split(yade)
    beside = os.path.join(folder, name + "-batch") if folder else ""
    if beside and os.path.exists(beside):
        return beside
    return shutil.which("yade-batch") or "yade-batch"


def scene_command(script: str, args: Sequence[str] = (), threads: int = 1, yade: Optional[str] = None) -> List[str]:
    """``yade -n -j THREADS -x SCRIPT ARGS`` (``script`` relative to the repository or absolute)."""
    path = script if os.path.isabs(script) else os.path.join(ROOT, script)
    return [yade_executable(yade), "-n", "-j", str(int(threads)), "-x", path, *map(str, args)]


def batch_command(table: str, script: str, jobs: int, log_pattern: str, extra: Sequence[str] = (),
                  yade: Optional[str] = None) -> List[str]:
    """``yade-batch --job-threads=1 -j JOBS --nice 0 --plot-update=0 --log LOG EXTRA TABLE SCRIPT``
    (``log_pattern``: yade-batch's, ``@`` = the line's description)."""
    path = script if os.path.isabs(script) else os.path.join(ROOT, script)
    return [yade_batch_executable(yade), "--job-threads=1", "-j", str(int(jobs)), "--nice", "0", "--plot-update=0",
            "--log", log_pattern, *extra, table, path]


def as_text(cmd: Sequence[str]) -> str:
    """A command as a reader would type it: the executable by its name (``yade``), paths inside
    the repository relative to it (for records and documents, which must not name a machine's
    folders)."""
    words = [os.path.basename(cmd[0])] + [os.path.relpath(w, ROOT) if os.path.isabs(w) and w.startswith(ROOT + os.sep)
                                          else w for w in cmd[1:]]
    return shlex.join(words)


def scene_env(threads: int = 1, extra: Optional[Dict[str, str]] = None) -> Dict[str, str]:
    """The environment of a YADE subprocess (module docstring)."""
    env = dict(os.environ, OMP_NUM_THREADS=str(int(threads)), HDF5_USE_FILE_LOCKING="FALSE")
    env.pop("YADE_BATCH", None)
    env.update(extra or {})
    return env


def _open_log(log: str, cmd: Sequence[str]):
    os.makedirs(os.path.dirname(os.path.abspath(log)), exist_ok=True)
    fh = open(log, "w")
    fh.write("$ " + " ".join(cmd) + "\n")
    fh.flush()
    return fh


def run(cmd: Sequence[str], log: Optional[str] = None, cwd: str = ROOT, env: Optional[Dict[str, str]] = None,
        timeout: Optional[float] = None, threads: int = 1) -> subprocess.CompletedProcess:
    """Run ``cmd`` to its end: its output to ``log`` (first line the command) or, without a log,
    captured (``.stdout`` / ``.stderr``, text). Never raises on the exit status; raises
    ``FileNotFoundError`` if the executable is missing and ``subprocess.TimeoutExpired``."""
    env = scene_env(threads) if env is None else env
    if log is None:
        return subprocess.run(list(cmd), cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    with _open_log(log, cmd) as fh:
        return subprocess.run(list(cmd), cwd=cwd, env=env, stdout=fh, stderr=subprocess.STDOUT, timeout=timeout)


def start(cmd: Sequence[str], log: Optional[str] = None, cwd: str = ROOT, env: Optional[Dict[str, str]] = None,
          threads: int = 1, pipe: bool = False) -> subprocess.Popen:
    """Start ``cmd`` in the background: output to ``log`` or, with ``pipe``, readable from
    ``.stdout`` (text, stderr merged)."""
    env = scene_env(threads) if env is None else env
    if pipe:
        return subprocess.Popen(list(cmd), cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True)
    if log is None:
        return subprocess.Popen(list(cmd), cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    fh = _open_log(log, cmd)
    try:
        return subprocess.Popen(list(cmd), cwd=cwd, env=env, stdout=fh, stderr=subprocess.STDOUT)
    finally:
        fh.close()                      # the child holds its own copy of the descriptor

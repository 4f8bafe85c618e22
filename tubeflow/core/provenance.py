"""Provenance of a run: versions, git commit, host. Pure Python."""
from __future__ import annotations

import datetime
import os
import platform
import socket
import subprocess
import sys

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def git_commit(repo: str = REPO_ROOT) -> str:
    """HEAD commit of the package's repository, '+dirty' if tracked files changed; 'unknown' if no git."""
    try:
        head = subprocess.run(["git", "-C", repo, "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", repo, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def yade_version() -> str:
    try:
        import yade.config  # inside YADE only (guarded)
        return str(yade.config.version)
    except Exception:  # noqa: BLE001 - not inside YADE
        return "not-yade"


def basic() -> dict:
    from tubeflow import __version__
    return dict(
        yade_version=yade_version(), python_version=platform.python_version(),
        git_commit=git_commit(), tubeflow_version=__version__,
        created_utc=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        hostname=socket.gethostname(), executable=sys.executable,
        threads=int(os.environ.get("OMP_NUM_THREADS", "1") or 1),
    )

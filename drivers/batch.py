"""What the study drivers share: run a generated table through ``yade-batch`` and copy the
finished outputs to the docs folder.

``yade-batch`` exits 0 even when jobs fail, so :func:`run_batch` returns nothing to trust: the
callers judge every case by its own ``summary.json``.
"""
from __future__ import annotations

import os
import shutil
import subprocess
from typing import Optional, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "yade_scripts", "tube_discharge.py")


def run_batch(table: str, out_dir: str, jobs: int, scene: str = SCENE) -> None:
    """``yade-batch --job-threads=1 -j jobs table scene`` in ``out_dir``: one log per job
    (``out_dir/<description>.log``), yade-batch's own output in ``out_dir/batch.log``."""
    cmd = ["yade-batch", "--job-threads=1", "--nice", "0", "-j", str(jobs), "--log", os.path.join(out_dir, "@.log"),
           "--plot-update=0", table, scene]
    with open(os.path.join(out_dir, "batch.log"), "w") as log:
        subprocess.run(cmd, cwd=out_dir, stdout=log, stderr=subprocess.STDOUT)   # exits 0 even on failures


def publish(out_dir: str, docs: Optional[str], names: Sequence[str]) -> None:
    """Copy ``names`` from ``out_dir`` to ``docs`` (nothing when ``docs`` is empty)."""
    if not docs:
        return
    os.makedirs(docs, exist_ok=True)
    for name in names:
        shutil.copy(os.path.join(out_dir, name), os.path.join(docs, name))

"""Runs a generated table through yade-batch and copies the finished outputs to the docs.

What the study drivers share: run a generated table through ``yade-batch`` and copy the
finished outputs to the docs folder.

``yade-batch`` exits 0 even when jobs fail, so :func:`run_batch` returns nothing to trust: the
callers judge every case by its own ``summary.json``.
"""
from __future__ import annotations

import os
import shutil
from typing import Optional, Sequence

from tubeflow.core import launch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "yade_scripts", "tube_discharge.py")


def run_batch(table: str, out_dir: str, jobs: int, scene: str = SCENE) -> None:
    """``yade-batch --job-threads=1 -j jobs table scene`` in ``out_dir``: one log per job
    (``out_dir/<description>.log``), yade-batch's own output in ``out_dir/batch.log``."""
    cmd = launch.batch_command(table, scene, jobs, os.path.join(out_dir, "@.log"))
    launch.run(cmd, log=os.path.join(out_dir, "batch.log"), cwd=out_dir)      # exits 0 even on failures


def publish(out_dir: str, docs: Optional[str], names: Sequence[str]) -> None:
    """Copy ``names`` from ``out_dir`` to ``docs`` (nothing when ``docs`` is empty)."""
    if not docs:
        return
    os.makedirs(docs, exist_ok=True)
    for name in names:
        shutil.copy(os.path.join(out_dir, name), os.path.join(docs, name))

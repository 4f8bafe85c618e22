"""Run-folder names and atomic JSON files (pure Python; shared by scenes, drivers, tests)."""
from __future__ import annotations

import json
import os
from typing import Dict

import numpy as np


#: a file that asks a running discharge for a checkpoint now (``drivers.carry pack --fresh``); the
#: scene looks for it every 1 ms of simulated time, writes the checkpoint and deletes the file
CHECKPOINT_REQUEST = "checkpoint.request"


def orifice_run_name(orifice_diameter: float) -> str:
    """Folder of one orifice run inside a sweep folder, e.g. ``orifice_0.00350``."""
    return f"orifice_{orifice_diameter:.5f}"


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")


def write_json(path: str, data: Dict) -> None:
    """Write JSON atomically (temporary file + rename), so a kill never leaves half a file."""
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=2, sort_keys=True, default=_json_default)
    os.replace(tmp, path)


def replace_generated_section(path: str, begin: str, end: str, text: str) -> None:
    """Replace what lies between the marker lines ``begin`` and ``end`` of a document."""
    with open(path) as fh:
        head, rest = fh.read().split(begin, 1)
    _, tail = rest.split(end, 1)
    with open(path, "w") as fh:
        fh.write(head + begin + "\n" + text + "\n" + end + tail)

"""Run-folder names, atomic JSON files, the one JSON reader and the corrupt-state error.

Pure Python; shared by scenes, drivers, post-processing, calibration, tests.

:class:`StateError` is what every reader raises when a file a run needs is corrupt (invalid
JSON, a truncated checkpoint or sample file) or a folder is unusable (full disk, read-only,
held by another run); entry points turn it into exit status :data:`EXIT_STATE` with its
one-line message (``docs/exit-status.md``).
"""
from __future__ import annotations

import errno
import gzip
import hashlib
import json
import os
import zlib
from typing import Dict, Optional

import numpy as np

#: exit status of every entry point for corrupt or unusable state (docs/exit-status.md)
EXIT_STATE = 4


class StateError(Exception):
    """A file or folder a run needs is corrupt or unusable; ``str()`` is the one-line message
    (what is wrong, which file, what to do). Entry points exit with :data:`EXIT_STATE`."""

    exit_status = EXIT_STATE


class CorruptFileError(StateError, ValueError):
    """A file is there but cannot be used (invalid JSON, a truncated or mismatched state)."""


#: a file that asks a running discharge for a checkpoint now (``drivers.thesis.carry pack --fresh``); the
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
    """Write JSON atomically (temporary file + rename), so a kill never leaves half a file; a
    full disk or a read-only folder raises :class:`StateError` (the earlier file is kept)."""
    tmp = path + ".tmp"
    try:
        with open(tmp, "w") as fh:
            json.dump(data, fh, indent=2, sort_keys=True, default=_json_default)
        os.replace(tmp, path)
    except OSError as exc:
        _remove_quietly(tmp)
        raise_if_unwritable(exc, path)
        raise


#: errno values meaning "this folder cannot take the output" (full disk, quota, read-only)
UNWRITABLE_ERRNOS = {errno.ENOSPC: "the disk is full", errno.EDQUOT: "the disk quota is exceeded",
                     errno.EROFS: "the folder is read-only", errno.EACCES: "permission denied",
                     errno.EPERM: "permission denied"}


def unwritable_reason(exc: BaseException) -> Optional[str]:
    """'the disk is full' / 'the folder is read-only' / ... when ``exc`` (an OSError, or an
    HDF5/YADE error whose text carries the errno) means the output cannot be written, else None."""
    code = getattr(exc, "errno", None)
    if code in UNWRITABLE_ERRNOS:
        return UNWRITABLE_ERRNOS[code]
    text = str(exc)
    for code, reason in UNWRITABLE_ERRNOS.items():
        if f"errno = {code}," in text or os.strerror(code) in text:
            return reason
    return None


def unwritable_error(path: str, reason: str) -> StateError:
    folder = os.path.dirname(os.path.abspath(path))
    return StateError(f"cannot write {path}: {reason}; earlier files in {folder} are kept as they were: free "
                      f"space or make the folder writable, then run again (a discharge resumes with --resume)")


def raise_if_unwritable(exc: BaseException, path: str) -> None:
    """Raise :class:`StateError` for ``path`` if ``exc`` is a full-disk / read-only error."""
    reason = unwritable_reason(exc)
    if reason:
        raise unwritable_error(path, reason) from None


def output_problem(folder: str, need_bytes: int) -> Optional[str]:
    """Why ``folder`` cannot take ``need_bytes`` more (read-only, or too little free space on
    its file system), else None. Checked before writing: HDF5 and YADE report a full disk late
    or not at all (h5py drops failed metadata writes, ``O.save`` loops on a full disk)."""
    try:
        st = os.statvfs(folder)
    except OSError:
        return None
    if st.f_flag & os.ST_RDONLY:
        return "the folder is read-only"
    free = st.f_bavail * st.f_frsize
    if free < need_bytes:
        return f"the disk is full ({free / 2 ** 20:.1f} MiB free, a checkpoint needs about {need_bytes / 2 ** 20:.1f} MiB)"
    return None


def check_output_folder(folder: str, need_bytes: int = 1 << 20) -> None:
    """Raise :class:`StateError` if ``folder`` is read-only or lacks ``need_bytes`` of space."""
    reason = output_problem(folder, need_bytes)
    if reason:
        raise StateError(f"cannot write to {folder}: {reason}; earlier files are kept as they were: free space "
                         f"or make the folder writable, then run again (a discharge resumes with --resume)")


def state_reserve_bytes(n_particles: int) -> int:
    """Free space kept for the next saved state of ``n_particles`` (twice a state's size,
    ~1 kB per particle in ``.yade.gz``, plus 1 MiB for the sample file's flushes)."""
    return 2048 * int(n_particles) + (1 << 20)


def _remove_quietly(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass


def read_json(path: str, missing_ok: bool = False, fix: str = "") -> Optional[Dict]:
    """The one JSON reader: the file's content; None if it is absent and ``missing_ok``.

    A file that is there but is not valid JSON (cut off by a kill or a full disk, edited by
    hand) raises :class:`CorruptFileError` naming the file, the place and what to do (``fix``,
    else: delete or restore it and run what wrote it again); never a silent re-run."""
    try:
        with open(path) as fh:
            return json.load(fh)
    except FileNotFoundError:
        if missing_ok:
            return None
        raise
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        where = f"line {exc.lineno} column {exc.colno}: {exc.msg}" if isinstance(exc, json.JSONDecodeError) else str(exc)
        size = os.path.getsize(path)
        raise CorruptFileError(f"{path} is corrupt: not valid JSON ({size} bytes; {where}); "
                               f"{fix or 'delete it or restore it from a copy, then run what wrote it again'}") from None


def file_fingerprint(path: str) -> Dict[str, object]:
    """Size and SHA-256 of a file (recorded beside a checkpoint's state, checked before use)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return dict(state_bytes=os.path.getsize(path), state_sha256=h.hexdigest())


def verify_state_file(path: str, recorded: Dict, fix: str) -> None:
    """Refuse a saved YADE state that is missing, empty, truncated or not the one recorded:
    size and SHA-256 against ``recorded`` (``state_bytes``, ``state_sha256``) when they are
    there, else a full gzip read (a truncated or damaged ``.gz`` fails its end-of-stream or CRC
    check). Raises :class:`CorruptFileError` (``fix``: what to do)."""
    if not os.path.isfile(path):
        raise CorruptFileError(f"{path} is missing (the checkpoint names it); {fix}")
    size = os.path.getsize(path)
    if size == 0:
        raise CorruptFileError(f"{path} is corrupt: empty (0 bytes); {fix}")
    if recorded.get("state_bytes") is not None:
        if size != recorded["state_bytes"]:
            raise CorruptFileError(f"{path} is corrupt: {size} bytes, {recorded['state_bytes']} when it was written; {fix}")
        if file_fingerprint(path)["state_sha256"] != recorded.get("state_sha256"):
            raise CorruptFileError(f"{path} is corrupt: its SHA-256 differs from the one recorded when it was written; {fix}")
        return
    if path.endswith(".gz"):
        try:
            with gzip.open(path, "rb") as fh:
                while fh.read(1 << 20):
                    pass
        except (OSError, EOFError, zlib.error) as exc:
            raise CorruptFileError(f"{path} is corrupt: {exc}; {fix}") from None


def replace_generated_section(path: str, begin: str, end: str, text: str) -> None:
    """Replace what lies between the marker lines ``begin`` and ``end`` of a document."""
    with open(path) as fh:
        head, rest = fh.read().split(begin, 1)
    _, tail = rest.split(end, 1)
    with open(path, "w") as fh:
        fh.write(head + begin + "\n" + text + "\n" + end + tail)

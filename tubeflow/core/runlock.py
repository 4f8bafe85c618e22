"""One run per output folder: an advisory lock on ``FOLDER/.tubeflow.lock`` (pure Python).

Every entry point that owns an output folder (``./run_all.sh``'s sweeps, ``drivers.campaign``,
``drivers.thesis``, ``drivers.study``) holds its folder's lock while it runs; a second one on the
same folder refuses at once with :class:`FolderBusy` (exit status
:data:`tubeflow.core.runfiles.EXIT_STATE`), naming the holder written in the lock file (process id,
command, host, start time). The lock is ``flock`` on the file, so it is released when its
holder ends, however it ends (a killed holder leaves a file whose lock is free and whose text
the next holder overwrites).

The processes a holder starts (yade-batch jobs, scenes, a nested driver on the same folder)
inherit the held folders in the environment variable :data:`ENV` and go on under their
parent's lock; a scene started by hand on a folder another run holds refuses
(:func:`refuse_if_held`) but takes no lock itself, so the parallel jobs of one sweep share
their folder.

    /usr/bin/python3 -m tubeflow.core.runlock hold FOLDER WHAT -- COMMAND ...   take the lock, then become
        COMMAND (same process id): it and every process it starts hold the lock until the last ends
    /usr/bin/python3 -m tubeflow.core.runlock held FOLDER      exit 0 if an ancestor holds it, 1 if not
"""
from __future__ import annotations

import contextlib
import datetime
import fcntl
import os
import socket
import sys
from typing import Callable, Dict, Iterator, List, Optional

from tubeflow.core.runfiles import EXIT_STATE, StateError, raise_if_unwritable

LOCK_NAME = ".tubeflow.lock"
#: lock files held by this process or an ancestor (os.pathsep-separated real paths)
ENV = "TUBEFLOW_HELD_LOCKS"

_held: Dict[str, List] = {}          # lock path -> [open file, hold count, folder made by acquire]


class FolderBusy(StateError):
    """Another run holds the output folder."""


def lock_path(folder: str) -> str:
    return os.path.join(os.path.realpath(folder), LOCK_NAME)


def _inherited() -> List[str]:
    return [p for p in os.environ.get(ENV, "").split(os.pathsep) if p]


def held_by_ancestor(folder: str) -> bool:
    """True if this process or one that started it holds ``folder``'s lock."""
    return lock_path(folder) in _inherited()


def _holder_text(path: str) -> str:
    try:
        with open(path) as fh:
            text = fh.read().strip()
    except OSError:
        text = ""
    return text or "a process that wrote no holder line"


def _busy(folder: str, path: str) -> FolderBusy:
    return FolderBusy(f"{os.path.abspath(folder)} is in use by another run ({_holder_text(path)}); nothing was "
                      f"started: wait for it to finish (or stop it), or use another output folder")


def _first_missing(folder: str) -> Optional[str]:
    """The outermost folder of ``folder``'s path that does not exist yet (None: it exists)."""
    folder, missing = os.path.realpath(folder), None
    while not os.path.isdir(folder):
        missing, folder = folder, os.path.dirname(folder)
    return missing


def acquire(folder: str, what: str) -> str:
    """Hold ``folder``'s lock (re-entrant in one process; a no-op under an ancestor's hold).
    Raises :class:`FolderBusy` naming the holder. Returns the lock path (for :func:`release`)."""
    try:
        created = _first_missing(folder)
        os.makedirs(folder, exist_ok=True)
        path = lock_path(folder)
        if path in _held:
            _held[path][1] += 1
            return path
        if path in _inherited():
            return path
        fh = open(path, "a+")
    except OSError as exc:
        raise_if_unwritable(exc, os.path.join(folder, LOCK_NAME))
        raise
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.close()
        raise _busy(folder, path) from None
    fh.seek(0)
    fh.truncate()
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    fh.write(f"pid {os.getpid()} on {socket.gethostname()}: {what}, since {stamp}\n")
    fh.flush()
    _held[path] = [fh, 1, created]
    os.environ[ENV] = os.pathsep.join(_inherited() + [path])
    return path


def release(path: str) -> None:
    """Give back one hold of :func:`acquire` (the lock is freed at the last; a folder that
    :func:`acquire` made and nothing else wrote to is removed again, so a run refused for its
    input leaves no folder behind)."""
    entry = _held.get(path)
    if entry is None:
        return
    entry[1] -= 1
    if entry[1] > 0:
        return
    del _held[path]
    os.environ[ENV] = os.pathsep.join(p for p in _inherited() if p != path)
    folder = os.path.dirname(path)
    if entry[2] and os.listdir(folder) == [LOCK_NAME]:      # made for the lock, then nothing written
        os.remove(path)
        while True:                                          # up to the first folder acquire made
            os.rmdir(folder)
            if folder == entry[2] or os.listdir(os.path.dirname(folder)):
                break
            folder = os.path.dirname(folder)
    fcntl.flock(entry[0], fcntl.LOCK_UN)
    entry[0].close()


@contextlib.contextmanager
def hold(folders, what: str) -> Iterator[None]:
    """Hold the lock of one folder or of several (all or none: a busy one releases the others)."""
    folders = [folders] if isinstance(folders, str) else list(dict.fromkeys(folders))
    taken: List[str] = []
    try:
        for f in folders:
            taken.append(acquire(f, what))
        yield
    finally:
        for path in reversed(taken):
            release(path)


def run_holding(folder: str, what: str, run: Callable[[], int], prog: str) -> int:
    """A driver's whole run under the lock of its output folder: ``run()``'s exit status, or,
    when the folder is held or unusable, the one-line message ``[prog] error: ...`` and
    :data:`EXIT_STATE`."""
    try:
        with hold(folder, what):
            return run()
    except StateError as exc:
        print(f"[{prog}] error: {exc}", file=sys.stderr, flush=True)
        return EXIT_STATE


def refuse_if_held(folder: str) -> None:
    """Raise :class:`FolderBusy` if a run other than this process's ancestors holds ``folder``
    (takes no lock: the jobs of one sweep run side by side in their folder)."""
    path = lock_path(folder)
    if path in _held or path in _inherited() or not os.path.exists(path):
        return
    try:
        with open(path) as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                raise _busy(folder, path) from None
    except OSError:
        return


def main(argv: Optional[List[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) == 2 and argv[0] == "held":
        return 0 if held_by_ancestor(argv[1]) else 1
    if len(argv) >= 5 and argv[0] == "hold" and argv[3] == "--":
        try:
            path = acquire(argv[1], argv[2])
        except StateError as exc:
            print(f"tubeflow: error: {exc}", file=sys.stderr, flush=True)
            return EXIT_STATE
        if path in _held:              # the command (same process id) and its children keep the lock
            os.set_inheritable(_held[path][0].fileno(), True)
        os.execvp(argv[4], argv[4:])
    print("usage: python3 -m tubeflow.core.runlock hold FOLDER WHAT -- COMMAND ... | held FOLDER", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())

"""Carry a long campaign's resumable state to another machine, outside the repository.

A thesis group at d = 300 um costs a 45-60 min fill and about 2 CPU-h per case, so a machine
allocated for a few hours may end before a fill plus a case, or a case begun late, can finish,
and a killed case's checkpoint lives in ``runs/``, which another machine does not have. ``pack``
copies what a campaign needs to resume into a carry folder **outside git** (default
``runs/carry/``, ignored; point ``--carry`` at a disk both machines see). Filled states,
checkpoints and sample files are never committed: they would make every clone heavier forever.
``unpack`` puts the state back under a run root:

* each group's filled state (``fill/filled.yade.gz``, ``fill_meta.json``, ``summary.json``);
* each unfinished case's last checkpoint (with ``--fresh`` one written on request first, so a
  running case loses nothing since its last periodic one; then stop the drivers): ``checkpoint.json``, the state it names, and its
  ``samples.h5`` cut to the checkpoint's table lengths (:func:`tubeflow.core.h5io.copy_for_resume`,
  gzip, read in SWMR mode, so a case still running yields a consistent copy).

A case whose record is stored (``docs/thesis/cases/GROUP/orifice_X.json``) is dropped from the
carry folder, and so is a group's fill once no carried case and no missing record needs it.
``unpack`` never replaces newer state: a run folder whose own checkpoint is at a later simulated
time, or a finished one, is left alone; a fill is copied only where none is present.

    /usr/bin/python3 -m drivers.thesis.carry pack   --out runs/thesisB [--carry DIR] [--fresh]
    /usr/bin/python3 -m drivers.thesis.carry unpack --out runs/thesisB [--carry DIR]
    /usr/bin/python3 -m drivers.thesis.carry list   [--carry DIR]

``drivers.thesis run`` unpacks the carried state of the cases it is about to run by itself, so
on the next machine the campaign command resumes where the last machine's ``pack`` left it.
"""
from __future__ import annotations

import argparse
import filecmp
import json
import os
import shutil
import sys
import time
from typing import Dict, List, Optional, Sequence

os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")

from drivers.campaign import checkpoint_problem  # noqa: E402
from drivers.thesis.cases import DOCS, GROUPS  # noqa: E402
from tubeflow.core import h5io  # noqa: E402
from tubeflow.core.runfiles import CHECKPOINT_REQUEST, orifice_run_name, read_json  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CARRY = os.path.join(ROOT, "runs", "carry")
FILL_FILES = ("filled.yade.gz", "fill_meta.json", "summary.json")
#: largest file carried: a d = 300 um state is a few tens of MB
MAX_FILE_BYTES = 50 * 2 ** 20
#: a case whose samples.h5 was written this recently counts as running (a 300 um case samples
#: every ~1 min of wall time on the slower machine)
ALIVE_SECONDS = 300.0


class CarryError(Exception):
    """Bad input to pack / unpack (missing folder, a file too large to carry)."""


def _checkpoint(run_dir: str) -> Optional[Dict[str, object]]:
    path = os.path.join(run_dir, "checkpoint.json")
    return read_json(path, missing_ok=True)


def _copy(src: str, dst: str) -> None:
    """Copy one file atomically (to ``dst.tmp``, then rename)."""
    if os.path.getsize(src) > MAX_FILE_BYTES:
        raise CarryError(f"{src}: {os.path.getsize(src) / 2 ** 20:.1f} MB, above the carry limit "
                         f"{MAX_FILE_BYTES / 2 ** 20:.0f} MB")
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    shutil.copyfile(src, dst + ".tmp")
    os.replace(dst + ".tmp", dst)


def _record_exists(records: Optional[str], group: str, case: str) -> bool:
    return bool(records) and os.path.isfile(os.path.join(records, group, case + ".json"))


def _groups_under(root: str) -> List[str]:
    return sorted(g for g in os.listdir(root) if os.path.isdir(os.path.join(root, g))) if os.path.isdir(root) else []


def _cases_under(group_dir: str) -> List[str]:
    return sorted(c for c in os.listdir(group_dir)
                  if c.startswith("orifice_") and os.path.isdir(os.path.join(group_dir, c)))


def _unfinished_cases(out_root: str) -> List[str]:
    return [os.path.join(out_root, g, c) for g in _groups_under(out_root) for c in _cases_under(os.path.join(out_root, g))
            if not os.path.isfile(os.path.join(out_root, g, c, "summary.json"))
            and os.path.isfile(os.path.join(out_root, g, c, "samples.h5"))]


def request_checkpoints(out_root: str, wait_seconds: float = 600.0, alive_seconds: float = ALIVE_SECONDS,
                        poll: float = 1.0) -> List[str]:
    """Ask every running case under ``out_root`` (no summary, its ``samples.h5`` written within
    ``alive_seconds``) for a checkpoint now (:data:`tubeflow.core.runfiles.CHECKPOINT_REQUEST`, which
    the scene looks for every 1 ms of simulated time) and wait until each has written it or finished."""
    now = time.time()
    asked = {}
    for run_dir in _unfinished_cases(out_root):
        if now - os.path.getmtime(os.path.join(run_dir, "samples.h5")) <= alive_seconds:
            with open(os.path.join(run_dir, CHECKPOINT_REQUEST), "w") as fh:
                fh.write(f"asked at {now}\n")
            asked[run_dir] = now
    done: List[str] = []
    deadline = now + wait_seconds
    while asked and time.time() < deadline:
        for run_dir in list(asked):
            ck = os.path.join(run_dir, "checkpoint.json")
            written = os.path.isfile(ck) and os.path.getmtime(ck) >= asked[run_dir] \
                and not os.path.exists(os.path.join(run_dir, CHECKPOINT_REQUEST))
            if written or os.path.isfile(os.path.join(run_dir, "summary.json")):
                done.append(f"{os.path.relpath(run_dir, out_root)}: "
                            + ("checkpoint written on request" if written else "finished meanwhile"))
                del asked[run_dir]
        if asked:
            time.sleep(poll)
    for run_dir in asked:                      # not answered: carry its last periodic checkpoint
        try:
            os.remove(os.path.join(run_dir, CHECKPOINT_REQUEST))
        except FileNotFoundError:
            pass
        done.append(f"{os.path.relpath(run_dir, out_root)}: no checkpoint within {wait_seconds:g} s "
                    f"(not running?), its last one is carried")
    return done


def pack(out_root: str, carry_root: str = CARRY, records: Optional[str] = DOCS + "/cases",
         fresh: bool = False, wait_seconds: float = 600.0) -> List[str]:
    """Copy the resumable state under ``out_root`` into ``carry_root``; drop carried cases that
    have a record, and fills nothing needs any more. ``fresh``: first ask the running cases for a
    checkpoint now (:func:`request_checkpoints`), so nothing since their last periodic one is
    lost. Returns one line per action."""
    if not os.path.isdir(out_root):
        raise CarryError(f"--out {out_root!r}: no such folder")
    done: List[str] = request_checkpoints(out_root, wait_seconds) if fresh else []
    for group in _groups_under(out_root):
        if _group_complete(records, group):          # nothing of it is needed: prune would drop it
            continue
        gdir, cdir = os.path.join(out_root, group), os.path.join(carry_root, group)
        fill = os.path.join(gdir, "fill")
        if all(os.path.isfile(os.path.join(fill, f)) for f in FILL_FILES[:2]):
            for f in FILL_FILES:
                src, dst = os.path.join(fill, f), os.path.join(cdir, "fill", f)
                if os.path.isfile(src) and not (os.path.isfile(dst) and filecmp.cmp(src, dst, shallow=False)):
                    _copy(src, dst)
                    done.append(f"{group}/fill/{f}: carried")
        for case in _cases_under(gdir):
            run_dir, dst = os.path.join(gdir, case), os.path.join(cdir, case)
            if os.path.isfile(os.path.join(run_dir, "summary.json")) or _record_exists(records, group, case):
                continue
            if checkpoint_problem(run_dir) is not None:
                continue
            old = _checkpoint(dst)
            for attempt in range(3):      # a running case may replace its checkpoint meanwhile: retry
                ck = _checkpoint(run_dir)
                if old is not None and old.get("state_file") == ck["state_file"]:
                    break                                   # this checkpoint is carried already
                try:
                    _pack_case(run_dir, dst, ck)
                except FileNotFoundError:
                    if attempt == 2:
                        raise
                    continue
                done.append(f"{group}/{case}: checkpoint at t = {_time(ck)} carried")
                break
    done += prune(carry_root, records)
    return done


def _pack_case(run_dir: str, dst: str, ck: Dict[str, object]) -> None:
    """Copy one case's checkpoint pair and its cut sample file into ``dst`` (via ``dst.packing``)."""
    tmp = dst + ".packing"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    try:
        _copy(os.path.join(run_dir, ck["state_file"]), os.path.join(tmp, ck["state_file"]))
        h5io.copy_for_resume(os.path.join(run_dir, "samples.h5"), os.path.join(tmp, "samples.h5"),
                             ck["table_lengths"])
        if os.path.getsize(os.path.join(tmp, "samples.h5")) > MAX_FILE_BYTES:
            raise CarryError(f"{run_dir}/samples.h5: its compact copy is above the carry limit "
                             f"{MAX_FILE_BYTES / 2 ** 20:.0f} MB")
        with open(os.path.join(tmp, "checkpoint.json"), "w") as fh:
            json.dump(ck, fh, indent=1, sort_keys=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(dst, ignore_errors=True)
    os.replace(tmp, dst)


def _time(ck: Dict[str, object]) -> str:
    t = ck.get("time", ck.get("t"))
    return f"{float(t):.3f} s" if t is not None else "?"


def _group_complete(records: Optional[str], group: str) -> bool:
    """Every orifice of a known campaign group has a stored record."""
    grp = GROUPS.get(group)
    return grp is not None and all(_record_exists(records, group, orifice_run_name(o)) for o in grp.orifices)


def prune(carry_root: str, records: Optional[str]) -> List[str]:
    """Drop carried cases that have a record, and a group's fill when every orifice of the group
    has a record (a fill is still needed while any orifice of its group lacks one)."""
    done = []
    for group in _groups_under(carry_root):
        cdir = os.path.join(carry_root, group)
        for case in _cases_under(cdir):
            if _record_exists(records, group, case):
                shutil.rmtree(os.path.join(cdir, case))
                done.append(f"{group}/{case}: has a record, dropped from the carry")
        if _group_complete(records, group):
            shutil.rmtree(cdir)
            done.append(f"{group}: every case has a record, fill dropped from the carry")
    return done


def unpack(carry_root: str, out_root: str, only: Optional[Dict[str, Sequence[str]]] = None) -> List[str]:
    """Put the carried state under ``out_root`` where nothing newer is there; ``only`` (group ->
    case folder names) restricts it to those groups and cases (a driver unpacks what it runs)."""
    if not os.path.isdir(carry_root):
        raise CarryError(f"--carry {carry_root!r}: no such folder")
    done: List[str] = []
    for group in _groups_under(carry_root):
        if only is not None and group not in only:
            continue
        cdir, gdir = os.path.join(carry_root, group), os.path.join(out_root, group)
        src_fill, dst_fill = os.path.join(cdir, "fill"), os.path.join(gdir, "fill")
        if os.path.isdir(src_fill):
            if os.path.isfile(os.path.join(dst_fill, "filled.yade.gz")):
                done.append(f"{group}/fill: present, left alone")
            else:
                for f in FILL_FILES:
                    if os.path.isfile(os.path.join(src_fill, f)):
                        _copy(os.path.join(src_fill, f), os.path.join(dst_fill, f))
                done.append(f"{group}/fill: restored")
        for case in _cases_under(cdir):
            if only is not None and case not in only[group]:
                continue
            src, dst = os.path.join(cdir, case), os.path.join(gdir, case)
            ck = _checkpoint(src)
            if ck is None:
                continue
            if os.path.isfile(os.path.join(dst, "summary.json")):
                done.append(f"{group}/{case}: finished here, left alone")
                continue
            here = _checkpoint(dst) if checkpoint_problem(dst) is None else None
            if here is not None and float(here.get("time", 0.0)) >= float(ck.get("time", 0.0)):
                done.append(f"{group}/{case}: a checkpoint at t = {_time(here)} is here, left alone")
                continue
            os.makedirs(dst, exist_ok=True)
            for name in os.listdir(dst):          # an older or torn pair: the carried one replaces it
                if name == "checkpoint.json" or (name.startswith("checkpoint") and name.endswith(".yade.gz")):
                    os.remove(os.path.join(dst, name))
            _copy(os.path.join(src, ck["state_file"]), os.path.join(dst, ck["state_file"]))
            _copy(os.path.join(src, "samples.h5"), os.path.join(dst, "samples.h5"))
            _copy(os.path.join(src, "checkpoint.json"), os.path.join(dst, "checkpoint.json"))
            done.append(f"{group}/{case}: checkpoint at t = {_time(ck)} restored")
    return done


def listing(carry_root: str) -> List[str]:
    rows = []
    for group in _groups_under(carry_root):
        cdir = os.path.join(carry_root, group)
        size = sum(os.path.getsize(os.path.join(dp, f)) for dp, _, fs in os.walk(cdir) for f in fs)
        cases = [f"{c} (t = {_time(_checkpoint(os.path.join(cdir, c)) or {})})" for c in _cases_under(cdir)]
        rows.append(f"{group}: {'fill, ' if os.path.isdir(os.path.join(cdir, 'fill')) else ''}"
                    f"{', '.join(cases) or 'no cases'}; {size / 2 ** 20:.1f} MB")
    return rows


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m drivers.thesis.carry", description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=("pack", "unpack", "list"))
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "thesis"), help="the run root (drivers.thesis --out)")
    ap.add_argument("--carry", default=CARRY, help="the carry folder (outside git; default runs/carry)")
    ap.add_argument("--records", default=DOCS + "/cases", help="the stored records (a recorded case is not carried)")
    ap.add_argument("--fresh", action="store_true", help="pack: ask the running cases for a checkpoint now first")
    ap.add_argument("--wait", type=float, default=600.0, help="pack --fresh: longest wait for the checkpoints (s)")
    args = ap.parse_args(argv)
    if args.wait <= 0:
        print(f"[carry] --wait {args.wait}: allowed range (0, +inf) s", file=sys.stderr)
        return 2
    try:
        if args.command == "pack":
            lines = pack(args.out, args.carry, args.records, fresh=args.fresh, wait_seconds=args.wait)
        elif args.command == "unpack":
            lines = unpack(args.carry, args.out)
        else:
            lines = listing(args.carry)
    except (CarryError, ValueError, OSError) as exc:
        print(f"[carry] {exc}", file=sys.stderr)
        return 2
    for line in lines or ["nothing to do"]:
        print(f"[carry] {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

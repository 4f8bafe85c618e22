"""Campaign driver: run one parameter table (fills first, then discharges via yade-batch), resumably.

    /usr/bin/python3 -m drivers.campaign run TABLE [--jobs N] [--force] [--slurm] [--state DIR]
                                              [--progress SECONDS]
    /usr/bin/python3 -m drivers.campaign validate TABLE
    /usr/bin/python3 -m drivers.campaign collect TABLE [--state DIR]
    (./run_all.sh campaign TABLE [--jobs N] [--force] [--slurm] calls ``run``)

Pure Python: YADE runs as ``yade``/``yade-batch`` subprocesses whose exit codes are checked,
and every case is judged by its own ``summary.json`` (yade-batch exits 0 even when jobs fail).

1. Every line is validated (:mod:`drivers.campaign_table`) before anything runs; one message
   per bad line, exit 2, nothing written.
2. Each distinct fill (``OUT/fill``, shared by the lines with that ``out``) runs once, unless a
   filled state with the same fill hash is there.
3. The discharge lines run through ``yade-batch --job-threads=1 -j N`` (``!THREADS`` per line).
   Finished cases (``summary.json`` with the same parameters) are skipped (``--force`` redoes
   them); killed cases resume from their checkpoint (stage ``'resume'``) or start again when
   they have none. A progress line per running job every ``--progress`` seconds reads the
   job's ``samples.h5`` while it is written (SWMR).
4. A final status table (case, status, W +- 95 %, log) and ``STATE/campaign.json``; the exit
   status is 4 if a case's saved state is corrupt (that case is not run and nothing of it is
   removed: ``corrupt_state``) or a scene exited 4 (corrupt or unusable state, e.g. a full
   disk), else 1 if any case failed, 0 otherwise.

The state folder and every case's ``out`` are held (:mod:`tubeflow.core.runlock`) while it runs: a
second driver on any of them refuses at once, naming the holder (exit 4).

``--slurm`` writes an array job instead (``STATE/slurm/job.sh``: one task per line, the task
runs the line's fill itself under a file lock if it is missing; ``collect.sh``; ``submit.sh``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from typing import Callable, Dict, List, Optional, Tuple

# HDF5 (1.10) locks a file on every open, SWMR readers included: a progress read that holds
# samples.h5 while its scene reopens it read-write (right after creating it, in close() for the
# final status, at a resume) makes the scene fail with "unable to lock file" (errno 11). SWMR
# needs no locks: the driver and the scenes it starts run without them (set before h5py loads).
os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")

from tubeflow.core import launch  # noqa: E402
from tubeflow.core import params as P  # noqa: E402
from drivers.campaign_table import Case, CampaignTableError, read_campaign  # noqa: E402
from tubeflow.core import runlock  # noqa: E402
from tubeflow.core.runfiles import EXIT_STATE, StateError, read_json, write_json  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "yade_scripts", "tube_discharge.py")
PY = "/usr/bin/python3" if os.path.exists("/usr/bin/python3") else sys.executable
OK_STATUSES = ("ok", "clogged")
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2      # EXIT_STATE (4): corrupt state or a busy folder


def log(msg: str) -> None:
    print(f"[campaign] {msg}", flush=True)


def default_state_dir(table: str) -> str:
    stem = os.path.splitext(os.path.basename(table))[0]
    return os.path.abspath(os.path.join("runs", "campaigns", stem))


# ------------------------------------------------------------------------------ case state
def checkpoint_problem(run_dir: str) -> Optional[str]:
    """None if the run folder holds a usable checkpoint pair, else why not.

    The scene (``SceneCore.write_checkpoint``) saves each state under a new name,
    ``checkpoint_<step>.yade.gz``, then renames ``checkpoint.json`` naming it, then deletes the
    older state: the JSON always names a complete state of its own. Folders written before that
    (one ``checkpoint.yade.gz`` replaced in place) can hold a torn pair, a state newer than its
    JSON, which is still detected here."""
    ck = os.path.join(run_dir, "checkpoint.json")
    if not os.path.isfile(ck):
        return "no checkpoint"
    try:
        with open(ck) as fh:
            meta = json.load(fh)
        state = os.path.join(run_dir, meta["state_file"])
    except (OSError, ValueError, KeyError) as exc:
        return f"unreadable checkpoint.json ({exc})"
    if not os.path.isfile(state):
        return f"checkpoint.json names {meta['state_file']}, which is missing"
    if os.path.basename(state) == "checkpoint.yade.gz" and os.stat(state).st_mtime_ns > os.stat(ck).st_mtime_ns:
        return "torn checkpoint pair (checkpoint.yade.gz is newer than checkpoint.json)"
    if not os.path.isfile(os.path.join(run_dir, "samples.h5")):
        return "checkpoint without samples.h5"
    return None


def read_summary(run_dir: str) -> Optional[dict]:
    """The case's ``summary.json``, None if absent; invalid JSON raises CorruptFileError."""
    path = os.path.join(run_dir, "summary.json")
    return read_json(path, missing_ok=True, fix=f"nothing was changed: delete it to resume {run_dir} from its "
                                                f"last checkpoint, or move {run_dir} away to run the case again")


def corrupt_state(run_dir: str) -> Optional[str]:
    """The one-line message if the case's saved state cannot be used (invalid ``summary.json``
    or ``checkpoint.json``, a checkpoint state whose size/SHA-256 or gzip stream is wrong, a
    ``samples.h5`` HDF5 cannot open or shorter than the checkpoint), else None: the same checks
    the scene makes before a resume. Such a case is never run (nor cleared) by the driver."""
    from tubeflow.core import h5io
    from tubeflow.core.runfiles import verify_state_file
    try:
        if read_summary(run_dir) is not None or not os.path.isfile(os.path.join(run_dir, "checkpoint.json")):
            return None                       # finished (its leftover checkpoint is not used), or none
        fix = (f"nothing was changed: move or delete {run_dir} to run this case again from its filled state "
               f"(or restore the file from a copy and resume)")
        ck = read_json(os.path.join(run_dir, "checkpoint.json"), fix=fix)
        if not isinstance(ck, dict) or not ck.get("state_file"):
            return f"{os.path.join(run_dir, 'checkpoint.json')} is corrupt: it names no state file; {fix}"
        state = os.path.join(run_dir, ck["state_file"])
        if not os.path.isfile(state) or checkpoint_problem(run_dir) is not None or \
                os.path.basename(state) == "checkpoint.yade.gz":
            # no pair or a torn pair: a fresh start, as before; the legacy in-place pair is
            # checked by the scene itself when it resumes (it refuses with exit 4 before any write)
            return None
        verify_state_file(state, ck, fix)
        if "table_lengths" in ck:
            h5io.check_for_resume(os.path.join(run_dir, "samples.h5"), ck["table_lengths"], fix)
    except StateError as exc:
        return str(exc)
    return None


def fill_ready(case: Case) -> bool:
    """A filled state with this case's fill hash is in ``OUT/fill``."""
    meta = os.path.join(case.fill_dir, "fill_meta.json")
    if not (os.path.isfile(meta) and os.path.isfile(os.path.join(case.fill_dir, "filled.yade.gz"))):
        return False
    return read_json(meta, fix=f"move or delete {case.fill_dir} to fill again").get("fill_hash") == case.fill_hash


def discharge_order(rows: List[tuple]) -> List[tuple]:
    """The discharge rows (case, description, stage) with the resumed ones first, each kind in table order.

    yade-batch runs its lines in order, so with ``-j`` smaller than the number of lines a case
    resumed near its end would otherwise wait behind a fresh one that takes hours.
    """
    return [r for r in rows if r[2] == "resume"] + [r for r in rows if r[2] != "resume"]


def case_plan(case: Case, force: bool = False) -> str:
    """'done' (finished: skip), 'resume' (killed after a checkpoint), 'fresh', or 'corrupt'
    (its saved state cannot be used: :func:`corrupt_state`; not run, nothing removed)."""
    if not force and corrupt_state(case.run_dir):
        return "corrupt"
    if read_summary(case.run_dir) is not None and not force:
        return "done"
    if force:
        return "fresh"
    return "resume" if checkpoint_problem(case.run_dir) is None else "fresh"


def clear_case(case: Case, everything: bool) -> None:
    """Before a fresh run: drop a stale checkpoint pair (or, for --force, the whole folder)."""
    if everything and os.path.isdir(case.run_dir):
        shutil.rmtree(case.run_dir)
        return
    if not os.path.isdir(case.run_dir):
        return
    for name in os.listdir(case.run_dir):
        if name == "checkpoint.json" or (name.startswith("checkpoint") and name.endswith(".yade.gz")):
            os.remove(os.path.join(case.run_dir, name))


# ------------------------------------------------------------------------------ batch tables
def _cell(v) -> str:
    text = repr(v).replace(" ", "")
    if re.search(r"\s", text):                  # pragma: no cover - validation refuses blanks
        raise ValueError(f"value {v!r} cannot be written to a yade-batch table")
    return text


def write_batch_table(path: str, rows: List[Tuple[Case, str, str]]) -> Dict[str, int]:
    """A yade-batch table of (case, description, stage) rows; parameters every row does not set
    carry the case's resolved value. Returns description -> line number."""
    keys = sorted({k for c, _, _ in rows for k in c.explicit})
    threads = any(c.threads != 1 for c, _, _ in rows)
    cols = ["description"] + (["!THREADS"] if threads else []) + ["preset", "out", "stage", "material"] + keys
    lines = {}
    with open(path + ".tmp", "w") as fh:
        fh.write("# generated by drivers.campaign; one line per job (paths absolute)\n")
        fh.write(" ".join(cols) + "\n")
        for i, (c, desc, stage) in enumerate(rows):
            cells = [desc] + ([str(c.threads)] if threads else []) + [
                _cell(c.preset), _cell(c.out), _cell(stage), _cell(c.material)]
            cells += [_cell(c.params[k]) for k in keys]
            fh.write(" ".join(cells) + "\n")
            lines[desc] = i + 3
    os.replace(path + ".tmp", path)
    return lines


# ------------------------------------------------------------------------------ progress
def expected_stop_time(p: Dict[str, object], t: float, n_out: int, n_present: int,
                       w: Optional[float], ci: Optional[float], dof: Optional[int] = None) -> float:
    """The simulated time at which a running discharge is expected to stop, for its ETA: the
    earlier of ``discharge_time_max`` and the first time the stopping rule
    (:class:`tubeflow.core.flowrate.StoppingRule`) can fire, which is the latest of
    ``min_discharge_time``; the crossings of the warm-up and of the minimum window,
    the warm-up's end plus min_window_turnovers x the inventory at the crossing rate seen so far
    (n_out / t); and the time the half-width, shrinking like 1 / sqrt(time), reaches the rule's
    internal target kappa f W (kappa = StoppingRule.factor(dof), 0.81-0.86). The minimum time
    counts from the warm-up's end (the rule's ``t_open``): the later of ``warmup_time`` and
    warmup_turnovers x the inventory at the rate so far (the turnovers only with the
    recirculating feed, as in the scene)."""
    from tubeflow.core.flowrate import CI_DOF, StoppingRule
    t_max = float(p["discharge_time_max"])
    f = float(p.get("target_ci95_fraction") or 0.0)
    if f <= 0 or t <= 0:
        return t_max

    def time_of(crossings: float) -> float:
        """When ``crossings`` will have crossed at the rate so far (t_max if none yet)."""
        return t * crossings / n_out if n_out > 0 else (t_max if crossings > 0 else 0.0)
    recirculating = p.get("feed", "recirculate") == "recirculate"
    warm = float(p.get("warmup_turnovers") or 0.0) * n_present if recirculating else 0.0
    t_warm = max(float(p.get("warmup_time") or 0.0), time_of(warm))
    t_cross = t_warm + time_of(float(p.get("min_window_turnovers") or 0.0) * n_present)
    t_ci = t_max
    if w and ci:
        kappa = StoppingRule(f).factor(int(dof) if dof else CI_DOF)
        t_ci = t * (ci / (kappa * f * w)) ** 2
    return min(t_max, max(t, t_warm + float(p.get("min_discharge_time") or 0.0), t_cross, t_ci))


def warmup_end_time(p: Dict[str, object], times, n_discharged, n_present) -> Optional[float]:
    """The simulated time a running discharge's warm-up ended, from its system samples: the first
    sample at which the scene's rule (:func:`tubeflow.core.flowrate.warmup_over`, the inventory
    being the first sample's particles) holds; None while the warm-up lasts. The progress line's
    W is the record's window from here on, not the opening's transient."""
    from tubeflow.core.flowrate import warmup_over
    if len(times) == 0:
        return None
    recirculating = p.get("feed", "recirculate") == "recirculate"
    rule = (float(n_present[0]), float(p.get("warmup_time") or 0.0), float(p.get("warmup_turnovers") or 0.0),
            recirculating)
    return next((float(t) for t, n_out in zip(times, n_discharged) if warmup_over(float(t), float(n_out), *rule)),
                None)


class Progress:
    """Progress of one running discharge from its samples.h5 (SWMR: readable while written)."""

    def __init__(self, case: Case, fill: bool = False):
        self.case = case
        self.fill = fill
        self.seen: Optional[Tuple[float, float]] = None      # (wall, simulated) at first sight
        self.first: Optional[Tuple[float, float]] = None     # ... at the first advance after it
        self.last: Optional[Tuple[float, float]] = None      # ... at the latest advance

    def _clock(self, now: float, t: float) -> None:
        """Track the simulated time against the wall clock. The rate is timed from the first
        advance after the first sight, not from the first sight itself: a resumed case first
        shows the samples its last run left (written before its checkpoint), and its first
        advance comes after the restart, not after simulation at the running speed."""
        if self.seen is None or t < self.seen[1]:
            self.seen, self.first, self.last = (now, t), None, None
        elif t > (self.last or self.seen)[1]:
            self.last = (now, t)
            if self.first is None:
                self.first = self.last

    def eta(self, now: float, t_end: float) -> Optional[float]:
        """Wall seconds to ``t_end`` at the rate between the first and the latest advance,
        counting down from the latest (the samples advance in steps of the sample interval);
        None until two advances have been seen."""
        if self.first is None or self.last is None or self.last[1] <= self.first[1]:
            return None
        (w0, s0), (w1, s1) = self.first, self.last
        return max(0.0, (t_end - s1) * (w1 - w0) / (s1 - s0) - (now - w1))

    def line(self) -> str:
        c = self.case
        path = os.path.join(c.fill_dir if self.fill else c.run_dir, "samples.h5")
        name = ("fill." if self.fill else "") + c.description
        if self.fill and os.path.isfile(path):
            try:
                from postproc.io import SampleFile
                sysd = SampleFile(path).read("system_samples", ["time", "n_present"])
                return (f"{name}: filling, t = {float(sysd['time'][-1]):.3f} s simulated, "
                        f"{int(sysd['n_present'][-1])} particles") if sysd["time"].size else f"{name}: filling"
            except Exception as exc:  # noqa: BLE001 - a file being written: report, retry later
                return f"{name}: filling (samples.h5 not readable yet: {type(exc).__name__})"
        if not os.path.isfile(path):
            return f"{name}: starting (no samples.h5 yet)"
        try:
            from postproc.io import SampleFile, SampleFileError
            from tubeflow.core.flowrate import steady_flow_rate
            sf = SampleFile(path)
            sysd = sf.read("system_samples", ["time", "n_discharged", "n_present"])
            cr = sf.read("orifice_crossings", ["time", "mass"])
        except Exception as exc:  # noqa: BLE001 - a file being created or extended: report, retry later
            return f"{name}: samples.h5 not readable yet ({type(exc).__name__})"
        if sysd["time"].size == 0:
            return f"{name}: opened, no sample yet"
        t = float(sysd["time"][-1])
        n_out = int(sysd["n_discharged"][-1])
        n_present = int(sysd["n_present"][-1])
        now = time.time()
        self._clock(now, t)
        p = c.params
        rate_text, w, ci, dof = "W = -", None, None, None
        t_warm = warmup_end_time(p, sysd["time"], sysd["n_discharged"], sysd["n_present"])
        try:
            est = steady_flow_rate(cr["time"], cr["mass"], t_start=0.0 if t_warm is None else t_warm, t_end=t)
            w, ci, dof = est["mass_flow_rate"], est["mass_flow_rate_ci95"], est.get("dof")
            rate_text = (f"W = {w * 1e3:.4g} +- {ci * 1e3:.2g} g/s "
                         + ("(warm-up: from the opening)" if t_warm is None else f"(from t = {t_warm:.3g} s)"))
        except (ValueError, IndexError):
            pass
        t_end = expected_stop_time(p, t, n_out, n_present, w, ci, dof)
        eta = self.eta(now, t_end)
        eta = "ETA -" if eta is None else f"ETA {eta:.0f} s"
        return (f"{name}: t = {t:.3f} / {p['discharge_time_max']:.3g} s, {n_out} discharged, {rate_text}, {eta}")


# ------------------------------------------------------------------------------ yade-batch
_STARTED = re.compile(r"^#(\d+) \((\S+?)(?:/\d+)?\) started on")
def job_exit_code(status: int) -> int:
    """A job's exit status from yade-batch's number, a wait status (``os.system``: 4 -> 1024);
    a job killed by signal N gives -N."""
    try:
        return os.waitstatus_to_exitcode(status)
    except ValueError:
        return status


_FINISHED = re.compile(r"^#(\d+) \((\S+?)(?:/\d+)?\) (done|FAILED)\s+\(exit status (\d+)\)")


def run_batch(table: str, jobs: int, logs: str, batch_log: str, progress: Dict[str, Progress],
              every: float, on_finished: Optional[Callable[[str, int], None]] = None) -> Dict[str, int]:
    """Run a generated table through yade-batch; print progress of the running jobs every
    ``every`` s. ``on_finished(description, exit_status)`` is called (in this thread, within
    ~0.2 s) as each job ends, while the others run on; an exception it raises is logged, not
    raised. Returns description -> exit status of each finished job."""
    cmd = launch.batch_command(table, SCENE, jobs, os.path.join(logs, "@.log"), extra=["--disable-pynotify"])
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("YADE_BATCH", None)
    running: Dict[str, float] = {}
    finished: Dict[str, int] = {}
    ended: List[str] = []           # jobs ended since on_finished was last called
    lock = threading.Lock()

    def report_ended():
        with lock:
            names, ended[:] = list(ended), []
        for n in names:
            if on_finished is not None:
                try:
                    on_finished(n, finished[n])
                except Exception as exc:  # a failing callback must not stop the running jobs
                    log(f"{n}: the end-of-job step failed: {type(exc).__name__}: {exc}")
    with open(batch_log, "a") as blog:
        blog.write(f"\n$ {' '.join(cmd)}\n")
        blog.flush()
        proc = subprocess.Popen(cmd, cwd=os.path.dirname(table), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, env=env)

        def reader():
            for line in proc.stdout:
                blog.write(line)
                blog.flush()
                m = _STARTED.match(line)
                if m:
                    with lock:
                        running[m.group(2)] = time.time()
                    log(f"{m.group(2)}: started")
                m = _FINISHED.match(line)
                if m:
                    with lock:
                        running.pop(m.group(2), None)
                        finished[m.group(2)] = code = job_exit_code(int(m.group(4)))
                        ended.append(m.group(2))
                    log(f"{m.group(2)}: job ended ({'exit 0' if m.group(3) == 'done' else f'FAILED, exit {code}'})")

        th = threading.Thread(target=reader, daemon=True)
        th.start()
        next_tick = time.time() + every
        while proc.poll() is None:
            time.sleep(0.2)
            report_ended()
            if time.time() >= next_tick:
                next_tick += every
                with lock:
                    names = sorted(running)
                for n in names:
                    if n in progress:
                        log(progress[n].line())
        th.join(timeout=10)
        report_ended()
    if proc.returncode != 0:
        raise RuntimeError(f"yade-batch itself failed (exit {proc.returncode}); see {batch_log}")
    return finished


# ------------------------------------------------------------------------------ status
def case_result(case: Case, log_path: str, note: str = "") -> Dict[str, object]:
    s = read_summary(case.run_dir)
    row = dict(case=case.description, line=case.lineno, run_dir=case.run_dir, log=log_path, note=note)
    if s is None:
        row.update(status="failed", detail=note or "no summary.json", ok=False)
        return row
    row.update(status=s["status"], ok=s["status"] in OK_STATUSES, mass_flow_rate=s.get("mass_flow_rate"),
               mass_flow_rate_ci95=s.get("mass_flow_rate_ci95"), t_simulated=s.get("t_simulated"),
               stop_reason=s.get("stop_reason"), detail=s.get("message", ""))
    return row


def print_status(rows: List[Dict[str, object]]) -> None:
    w = max([4] + [len(r["case"]) for r in rows])
    print(f"{'case':<{w}}  {'status':<22}  {'W +- 95% (g/s)':<20}  log", flush=True)
    for r in rows:
        rate = (f"{r['mass_flow_rate'] * 1e3:.4g} +- {r['mass_flow_rate_ci95'] * 1e3:.2g}"
                if r.get("mass_flow_rate") is not None else "-")
        status = r["status"] + (f" ({r['note']})" if r.get("note") else "")
        print(f"{r['case']:<{w}}  {status:<22}  {rate:<20}  {r['log']}", flush=True)
    bad = [r for r in rows if not r["ok"]]
    for r in bad:
        print(f"FAILED {r['case']} (table line {r['line']}): {r['status']}: {r.get('detail') or ''} -- log {r['log']}",
              flush=True)


def _rotate(path: str) -> None:
    """Keep an earlier attempt's log as path.1, path.2, ..."""
    if os.path.exists(path):
        k = 1
        while os.path.exists(f"{path}.{k}"):
            k += 1
        os.replace(path, f"{path}.{k}")


# ------------------------------------------------------------------------------ run
def run(table: str, jobs: int = 1, force: bool = False, state: Optional[str] = None,
        every: float = 15.0, on_case_end: Optional[Callable[[Case, int], None]] = None) -> int:
    """Run a campaign table: missing fills first, then the discharges (resumed before fresh),
    skipping finished cases; ``on_case_end(case, exit_status)`` is called as each discharge job
    ends (e.g. to store its result before the others finish). Returns the exit status."""
    t_start = time.time()
    try:
        cases = read_campaign(table)
    except CampaignTableError as exc:
        for m in exc.messages:
            print(m, file=sys.stderr, flush=True)
        print(f"[campaign] {len(exc.messages)} problem(s) in {table} ({exc.n_lines} lines); nothing was run",
              file=sys.stderr, flush=True)
        return EXIT_BAD_INPUT
    state = os.path.abspath(state or default_state_dir(table))
    try:
        # the state folder and every case's output folder: one run each (tubeflow.core.runlock)
        with runlock.hold([state] + [c.out for c in cases], f"drivers.campaign run {table}"):
            return _run_cases(table, cases, jobs, force, state, every, on_case_end, t_start)
    except StateError as exc:
        print(f"[campaign] error: {exc}", file=sys.stderr, flush=True)
        return EXIT_STATE


def _run_cases(table: str, cases: List[Case], jobs: int, force: bool, state: str, every: float,
               on_case_end: Optional[Callable[[Case, int], None]], t_start: float) -> int:
    """:func:`run` under the folders' locks."""
    logs = os.path.join(state, "logs")
    os.makedirs(logs, exist_ok=True)
    batch_log = os.path.join(state, "batch.log")
    log(f"{len(cases)} case(s) from {table}; {len({c.out for c in cases})} fill(s); state in {state}")

    # 1. fills
    groups: Dict[str, Case] = {}
    for c in cases:
        groups.setdefault(c.out, c)
    fill_rows = []
    for out, c in groups.items():
        if fill_ready(c):
            log(f"fill {c.fill_dir}: present with the same fill parameters, reused")
        else:
            fill_rows.append((c, "fill." + c.description, "fill"))
    fill_failed: Dict[str, str] = {}
    if fill_rows:
        for c, d, _ in fill_rows:
            os.makedirs(c.out, exist_ok=True)
            _rotate(os.path.join(logs, d + ".log"))
        ft = os.path.join(state, "fills.table")
        write_batch_table(ft, fill_rows)
        log(f"running {len(fill_rows)} fill(s) with yade-batch -j {jobs}")
        run_batch(ft, jobs, logs, batch_log, {d: Progress(c, fill=True) for c, d, _ in fill_rows}, every)
        for c, d, _ in fill_rows:
            if not fill_ready(c):
                s = read_summary(c.fill_dir)
                fill_failed[c.out] = (f"fill failed ({s['status']})" if s else "fill failed") + \
                    f", see {os.path.join(logs, d + '.log')}"
                log(f"FAILED {fill_failed[c.out]}")

    # 2. discharges
    plans = {c.description: case_plan(c, force) for c in cases}
    rows, progress = [], {}
    for c in cases:
        if c.out in fill_failed or plans[c.description] in ("done", "corrupt"):
            if plans[c.description] == "corrupt":
                log(f"{c.description}: NOT RUN: {corrupt_state(c.run_dir)}")
            continue
        if plans[c.description] == "fresh":
            why = checkpoint_problem(c.run_dir)
            if why not in ("no checkpoint", None) and not force:
                log(f"{c.description}: {why}: starting again")
            clear_case(c, everything=force)
        else:
            log(f"{c.description}: resuming from its checkpoint")
        _rotate(os.path.join(logs, c.description + ".log"))
        rows.append((c, c.description, "resume" if plans[c.description] == "resume" else "discharge"))
        progress[c.description] = Progress(c)
    n_skip = sum(1 for p in plans.values() if p == "done")
    if n_skip:
        log(f"{n_skip} finished case(s) skipped (--force redoes them)")
    exits: Dict[str, int] = {}
    rows = discharge_order(rows)
    if rows:
        ct = os.path.join(state, "cases.table")
        write_batch_table(ct, rows)
        log(f"running {len(rows)} discharge(s) with yade-batch -j {jobs} (progress every {every:g} s)")
        by_name = {c.description: c for c, _, _ in rows}
        exits = run_batch(ct, jobs, logs, batch_log, progress, every,
                          on_finished=None if on_case_end is None else
                          (lambda n, code: on_case_end(by_name[n], code) if n in by_name else None))

    # 3. status
    results = []
    for c in cases:
        lp = os.path.join(logs, c.description + ".log")
        if c.out in fill_failed:
            results.append(case_result(c, lp, note=fill_failed[c.out]))
        elif plans[c.description] == "done":
            results.append(case_result(c, lp, note="done earlier"))
        elif plans[c.description] == "corrupt":
            results.append(dict(case=c.description, line=c.lineno, run_dir=c.run_dir, log=lp, note="not run",
                                status="corrupt_state", detail=corrupt_state(c.run_dir), ok=False))
        else:
            note = "" if c.description not in exits or exits[c.description] == 0 else f"exit {exits[c.description]}"
            if plans[c.description] == "resume":
                note = ("resumed" + (", " + note if note else ""))
            results.append(case_result(c, lp, note=note))
    print_status(results)
    n_bad = sum(1 for r in results if not r["ok"])
    write_json(os.path.join(state, "campaign.json"), dict(
        table=os.path.abspath(table), jobs=jobs, force=force, n_cases=len(cases), n_run=len(rows),
        n_fills_run=len(fill_rows), n_failed=n_bad, wall_seconds=time.time() - t_start, cases=results))
    log(f"{len(cases) - n_bad} of {len(cases)} case(s) ok; {len(rows)} run now, {n_skip} skipped; "
        f"{time.time() - t_start:.0f} s; record {os.path.join(state, 'campaign.json')}")
    if any(r["status"] == "corrupt_state" for r in results) or EXIT_STATE in exits.values():
        return EXIT_STATE            # a case's state is corrupt, or a scene found its folder unusable
    return EXIT_FAILED if n_bad else EXIT_OK


def collect(table: str, state: Optional[str] = None) -> int:
    """Status table and campaign.json from the result files alone (after a SLURM array)."""
    cases = read_campaign(table, check_existing=False)
    state = os.path.abspath(state or default_state_dir(table))
    os.makedirs(state, exist_ok=True)
    results = [case_result(c, os.path.join(state, "logs", c.description + ".log")) for c in cases]
    print_status(results)
    n_bad = sum(1 for r in results if not r["ok"])
    write_json(os.path.join(state, "campaign.json"), dict(table=os.path.abspath(table), n_cases=len(cases),
                                                          n_failed=n_bad, cases=results))
    return EXIT_FAILED if n_bad else EXIT_OK


# ------------------------------------------------------------------------------ SLURM
def particles_and_time_step(p: Dict[str, object]) -> Dict[str, float]:
    """Expected particle count (phi = 0.6 of the filled volume) and time step of a parameter set."""
    from tubeflow.core.domain import Domain
    from tubeflow.core.timestep import choose_time_step, free_fall_velocity
    d = P.derived(p)
    dom = Domain.from_params(p, d)
    n = 0.6 * dom.volume(d["fill_top"]) / (math.pi * p["particle_diameter"] ** 3 / 6)
    dt = choose_time_step(0.5 * p["particle_diameter"], p["young_modulus"], p["poisson_ratio"], p["density"],
                          p["impact_velocity"] or free_fall_velocity(d["characteristic_fall_height"]),
                          p["dt_safety"])["dt"]
    return dict(particles=n, dt=dt)


def cost_estimate(case: Case) -> Dict[str, float]:
    """Rough particle count and CPU seconds of one line (fill + discharge) for --time/--mem."""
    p = case.params
    e = particles_and_time_step(p)
    steps = (p["fill_rounds"] * 0.15 + p["discharge_time_max"]) / e["dt"]
    return dict(particles=e["particles"], cpu_seconds=e["particles"] * steps / 1.5e5 + 60.0)   # 1.5e5 particle-steps/s: slow node


TEMPLATES = os.path.join(os.path.dirname(os.path.abspath(__file__)), "templates")


def fill_template(name: str, values: Dict[str, str]) -> str:
    """``drivers/templates/NAME`` with every ``@KEY@`` token replaced by ``values[KEY]``; a token
    without a value is an error (a template and its driver out of step)."""
    with open(os.path.join(TEMPLATES, name)) as fh:
        text = fh.read()
    text = re.sub(r"@([A-Z_]+)@", lambda m: values[m.group(1)] if m.group(1) in values else m.group(0), text)
    left = sorted(set(re.findall(r"@([A-Z_]+)@", text)))
    if left:
        raise KeyError(f"template {name}: no value for {', '.join(left)}")
    return text


def write_slurm(table: str, state: Optional[str] = None, time_limit: Optional[str] = None,
                mem: Optional[str] = None, partition: Optional[str] = None) -> Dict[str, str]:
    cases = read_campaign(table)
    state = os.path.abspath(state or default_state_dir(table))
    sdir = os.path.join(state, "slurm")
    logs = os.path.join(state, "logs")
    os.makedirs(sdir, exist_ok=True)
    os.makedirs(logs, exist_ok=True)
    stable = os.path.join(sdir, "cases.table")
    # the stage column is '' so that the command line (--stage fill / discharge, --resume) decides
    lines = write_batch_table(stable, [(c, c.description, "") for c in cases])
    est = [cost_estimate(c) for c in cases]
    threads = max(c.threads for c in cases)
    if time_limit is None:
        sec = 3.0 * max(e["cpu_seconds"] for e in est) / threads
        minutes = max(10, int(math.ceil(sec / 60.0)))
        time_limit = f"{minutes // 1440}-{(minutes % 1440) // 60:02d}:{minutes % 60:02d}:00"
    if mem is None:
        mem = f"{max(1024, int(math.ceil(4e-3 * max(e['particles'] for e in est))) + 512)}M"
    n = len(cases)
    name = "tubeflow-" + os.path.splitext(os.path.basename(table))[0]
    arr = lambda vals: "(-- " + " ".join(vals) + ")"   # noqa: E731 - index 0 unused: tasks are 1..n
    part = f"#SBATCH --partition={partition}\n" if partition else ""
    values = dict(TABLE_SOURCE=os.path.abspath(table), N=str(n), NAME=name, THREADS=str(threads), MEM=mem,
                  TIME_LIMIT=time_limit, PARTITION_LINE=part, LOGS=logs, ROOT=ROOT, PY=PY, TABLE=stable,
                  LINES=arr([str(lines[c.description]) for c in cases]), NAMES=arr([c.description for c in cases]),
                  OUTS=arr([c.out for c in cases]), THREAD_LIST=arr([str(c.threads) for c in cases]), STATE=state,
                  SDIR=sdir, YADE=launch.yade_executable())
    job, collect_sh, submit = (fill_template(t, values) for t in ("slurm_job.sh", "slurm_collect.sh", "slurm_submit.sh"))
    paths = {}
    for fname, text in (("job.sh", job), ("collect.sh", collect_sh), ("submit.sh", submit)):
        path = os.path.join(sdir, fname)
        with open(path, "w") as fh:
            fh.write(text)
        os.chmod(path, 0o755)
        paths[fname] = path
    paths["table"] = stable
    return paths


def _case_at(table: str, line: int) -> Case:
    for c in read_campaign(table, check_existing=False):
        if c.lineno == line:
            return c
    raise SystemExit(f"[campaign] {table} has no case on line {line}")


# ------------------------------------------------------------------------------ command line
def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m drivers.campaign", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="validate, fill, discharge, report")
    r.add_argument("table")
    r.add_argument("--jobs", "-j", type=int, default=int(os.environ.get("JOBS", 1)),
                   help="parallel yade-batch jobs (cores; default JOBS or 1)")
    r.add_argument("--force", action="store_true", help="redo finished cases (the fill is reused when it matches)")
    r.add_argument("--slurm", action="store_true", help="write a SLURM array job instead of running")
    r.add_argument("--state", default=None, help="campaign folder for logs/tables/record (default runs/campaigns/STEM)")
    r.add_argument("--progress", type=float, default=15.0, help="seconds between progress lines (default 15)")
    r.add_argument("--slurm-time", default=None, help="--time per task (default: estimated)")
    r.add_argument("--slurm-mem", default=None, help="--mem per task (default: estimated)")
    r.add_argument("--slurm-partition", default=None)
    v = sub.add_parser("validate", help="only validate the table")
    v.add_argument("table")
    c = sub.add_parser("collect", help="status table from the result files (after a SLURM array)")
    c.add_argument("table")
    c.add_argument("--state", default=None)
    for name in ("fill-ready", "case-plan"):
        s = sub.add_parser(name, help="(used by the SLURM job script)")
        s.add_argument("table")
        s.add_argument("line", type=int)
    a = ap.parse_args(argv)
    if a.cmd == "run":
        if a.jobs < 1:
            ap.error(f"--jobs {a.jobs}: allowed range [1, +inf)")
        if a.slurm:
            try:
                paths = write_slurm(a.table, a.state, a.slurm_time, a.slurm_mem, a.slurm_partition)
            except CampaignTableError as exc:
                print("\n".join(exc.messages), file=sys.stderr)
                return EXIT_BAD_INPUT
            log(f"SLURM array job: {paths['job.sh']}\n[campaign] collect step: {paths['collect.sh']}\n"
                f"[campaign] submit both: bash {paths['submit.sh']}   (one task by hand: "
                f"SLURM_ARRAY_TASK_ID=1 bash {paths['job.sh']})")
            return EXIT_OK
        try:
            return run(a.table, a.jobs, a.force, a.state, a.progress)
        except RuntimeError as exc:          # yade-batch itself failed (not a case)
            print(f"[campaign] error: {exc}", file=sys.stderr, flush=True)
            return EXIT_FAILED
    if a.cmd == "validate":
        try:
            cases = read_campaign(a.table)
        except CampaignTableError as exc:
            print("\n".join(exc.messages), file=sys.stderr)
            return EXIT_BAD_INPUT
        log(f"{len(cases)} valid case(s) in {a.table}")
        return EXIT_OK
    if a.cmd == "collect":
        return collect(a.table, a.state)
    case = _case_at(a.table, a.line)
    if a.cmd == "fill-ready":
        return 0 if fill_ready(case) else 1
    plan = case_plan(case)
    if plan == "corrupt":
        print(f"[campaign] error: {corrupt_state(case.run_dir)}", file=sys.stderr, flush=True)
        return EXIT_STATE
    if plan == "fresh":
        clear_case(case, everything=False)
    print(plan)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Campaign driver: every bad table line refused before anything runs (nothing touched); a real
tiny campaign killed (process group, SIGKILL) at a random-ish moment and rerun ends complete,
without gaps or duplicates, with the uninterrupted run's flow rates; a failed case does not stop
the others; the SLURM array script runs exactly its task's line."""
import math
import json
import os
import random
import re
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from conftest import ROOT, load_json, requires_yade

from tubeflow.core import params as P
from drivers.campaign_table import read_campaign

DATA = os.path.join(ROOT, "tests", "data")
PY = "/usr/bin/python3" if os.path.exists("/usr/bin/python3") else sys.executable


def _campaign(*args, cwd, timeout=600, **kw):
    env = dict(os.environ, PYTHONPATH=ROOT, OMP_NUM_THREADS="1")
    env.pop("YADE_BATCH", None)
    return subprocess.run([PY, "-m", "drivers.campaign", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout, **kw)


def _expectations(path):
    """{line number: [fragments]} from the '# expect:' comments of the data lines."""
    out, header_seen, first = {}, False, {}
    with open(path) as fh:
        raw = fh.read().split("\n")
    for no, line in enumerate(raw, start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        if not header_seen:
            header_seen = True
            continue
        first.setdefault(body.split()[0], no)
        out[no] = [f.strip() for f in line.split("# expect:", 1)[1].split("|")]
    return {no: [re.sub(r"@(\w+)", lambda m: str(first[m.group(1)]), f) for f in frags]
            for no, frags in out.items()}


def _snapshot(folder):
    """Every file under folder with its mtime and content."""
    snap = {}
    for root, _, files in os.walk(folder):
        for f in files:
            p = os.path.join(root, f)
            with open(p, "rb") as fh:
                snap[p] = (os.stat(p).st_mtime_ns, fh.read())
    return snap


def _plant_earlier_results(tmp_path):
    """bad_out/shared: a fill made with seed 9 and one finished case, as an earlier campaign left them."""
    p9 = P.resolve("tiny", dict(seed=9, orifice_diameters=[0.004]))
    fill = tmp_path / "bad_out" / "shared" / "fill"
    run = tmp_path / "bad_out" / "shared" / "orifice_0.00400"
    fill.mkdir(parents=True)
    run.mkdir()
    (fill / "fill_meta.json").write_text(json.dumps(dict(fill_hash=P.fill_hash(p9), parameters=p9)))
    (fill / "filled.yade.gz").write_bytes(b"planted state")
    (run / "summary.json").write_text(json.dumps(dict(status="ok", parameters=p9, mass_flow_rate=0.001,
                                                      mass_flow_rate_ci95=0.0001)))
    (run / "samples.h5").write_bytes(b"planted samples")
    old = time.time() - 3600
    for f in (fill / "fill_meta.json", fill / "filled.yade.gz", run / "summary.json", run / "samples.h5"):
        os.utime(f, (old, old))


def test_every_bad_line_is_refused_before_anything_runs(tmp_path):
    table = os.path.join(DATA, "bad_inputs.table")
    expect = _expectations(table)
    assert len(expect) >= 25
    _plant_earlier_results(tmp_path)
    before = _snapshot(tmp_path / "bad_out")
    proc = _campaign("run", table, "--jobs", "1", cwd=tmp_path)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    messages = [l for l in proc.stderr.splitlines() if l.startswith("bad_inputs.table:")]
    by_line = {}
    for m in messages:
        no = int(m.split(":")[1].split()[0])
        assert no not in by_line, f"two messages for line {no}"
        by_line[no] = m
    assert sorted(by_line) == sorted(expect)            # every line refused, one message each
    for no, frags in expect.items():
        for frag in frags:
            assert frag in by_line[no], (no, frag, by_line[no])
    assert "nothing was run" in proc.stderr
    assert _snapshot(tmp_path / "bad_out") == before    # earlier results untouched, nothing added
    assert sorted(os.listdir(tmp_path)) == ["bad_out"]  # no state folder, no other output


def test_unknown_column_is_refused_naming_the_header(tmp_path):
    table = os.path.join(DATA, "bad_column.table")
    proc = _campaign("validate", table, cwd=tmp_path)
    assert proc.returncode == 2
    lines = [l for l in proc.stderr.splitlines() if l.strip()]
    assert len(lines) == 1
    assert lines[0].startswith("bad_column.table:3 (header): unknown column 'frictoin_pp'")
    assert "--list-params" in lines[0] and not os.listdir(tmp_path)


def test_shipped_tables_are_valid():
    quick = read_campaign(os.path.join(ROOT, "campaigns", "quick.table"), check_existing=False)
    assert [c.orifice for c in quick] == P.resolve("quick")["orifice_diameters"]
    assert len({c.out for c in quick}) == 1                       # one shared fill
    tiny = read_campaign(os.path.join(ROOT, "campaigns", "tiny.table"), check_existing=False)
    assert len(tiny) >= 8 and len({c.out for c in tiny}) == 4
    for out in {c.out for c in tiny}:
        assert len({c.fill_hash for c in tiny if c.out == out}) == 1
    assert all(c.params["checkpoint_interval"] > 0 for c in tiny)


# ---------------------------------------------------------------------------------- real runs
# Quick fills for the tests where the campaign's bookkeeping is tested, not the packing: one fill
# round, settling cut at 0.1 s (columns and values of a table line).
QUICK_FILL_COLS = "fill_rounds settle_time_max settle_kinetic_energy"
QUICK_FILL_VALS = "1 0.1 10.0"


def _table(path, prefix, extra_cols="", extra_vals=("", "", "", ""), n_cases=4, discharge_time=0.2):
    cols = (f"description preset out stage {QUICK_FILL_COLS} seed "
            "orifice_diameters checkpoint_interval target_ci95_fraction discharge_time_max " + extra_cols)
    rows = []
    for k, (seed, do) in enumerate([(1, 0.005), (1, 0.006), (2, 0.005), (2, 0.006)][:n_cases]):
        rows.append(f"s{seed}_do{int(do * 1e3)} 'tiny' '{prefix}/s{seed}' 'discharge' {QUICK_FILL_VALS} {seed} [{do}] "
                    f"0.05 0 {discharge_time} " + extra_vals[k])
    path.write_text(cols.strip() + "\n" + "\n".join(rows) + "\n")
    return str(path)


def _crossings(run_dir):
    with h5py.File(os.path.join(run_dir, "samples.h5"), "r") as f:
        return (f["orifice_crossings/time"][:], f["orifice_crossings/id"][:], f["system_samples/step"][:],
                f["checkpoints/step"][:] if "checkpoints" in f else np.array([]))


@requires_yade
def test_killed_campaign_resumes_to_the_uninterrupted_result(tmp_path):
    # three cases on two fills (two seeds), 0.15 s each: the kill lands in one of them
    ref_table = _table(tmp_path / "ref.table", "ref", n_cases=3, discharge_time=0.15)
    proc = _campaign("run", ref_table, "--jobs", "1", "--progress", "2", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    # progress lines were read from the running files
    prog = [l for l in proc.stdout.splitlines() if " discharged, W = " in l]
    assert prog and any("+-" in l and "ETA" in l for l in prog), proc.stdout[-3000:]
    ref = {c.description: c for c in read_campaign(ref_table, cwd=str(tmp_path))}

    table = _table(tmp_path / "killed.table", "kil", n_cases=3, discharge_time=0.15)
    cases = read_campaign(table, cwd=str(tmp_path))
    rng = random.Random()
    victim = cases[rng.randrange(len(cases) - 1)]         # kill while a case before the last is running
    delay = rng.uniform(0.0, 1.0)
    env = dict(os.environ, PYTHONPATH=ROOT, OMP_NUM_THREADS="1")
    env.pop("YADE_BATCH", None)
    with open(tmp_path / "killed.out", "w") as out:
        p = subprocess.Popen([PY, "-m", "drivers.campaign", "run", table, "--jobs", "1"], cwd=tmp_path, env=env,
                             stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        ck = os.path.join(victim.run_dir, "checkpoint.json")
        deadline = time.time() + 240
        while not os.path.exists(ck) and time.time() < deadline and p.poll() is None:
            time.sleep(0.05)
        time.sleep(delay)
        os.killpg(p.pid, signal.SIGKILL)                   # the driver, yade-batch and the running job
        p.wait()
    assert p.returncode == -signal.SIGKILL, (victim.description, open(tmp_path / "killed.out").read()[-2000:])
    killed = [c for c in cases if not os.path.exists(os.path.join(c.run_dir, "summary.json"))]
    assert killed, f"kill at {delay:.2f} s after {victim.description}'s first checkpoint hit no running case"
    with_ck = [c for c in killed if os.path.exists(os.path.join(c.run_dir, "checkpoint.json"))]
    t_ck = {c.description: load_json(os.path.join(c.run_dir, "checkpoint.json"))["time"] for c in with_ck}
    cpu_ck = {c.description: load_json(os.path.join(c.run_dir, "checkpoint.json"))["cpu_seconds"] for c in with_ck}

    proc = _campaign("run", table, "--jobs", "1", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for c in with_ck:
        assert f"{c.description}: resuming from its checkpoint" in proc.stdout
    done_before = [c for c in cases if c not in killed]
    for c in done_before:
        assert re.search(rf"^{c.description}\s+ok \(done earlier\)", proc.stdout, re.M), proc.stdout
    identical = {}
    for c in cases:
        s, r = load_json(os.path.join(c.run_dir, "summary.json")), load_json(
            os.path.join(ref[c.description].run_dir, "summary.json"))
        assert s["status"] == "ok" == r["status"]
        assert s["n_inserted"] == s["n_remaining"] + s["n_discharged"]
        t, ids, steps, ck_steps = _crossings(c.run_dir)
        t_r, ids_r, steps_r, _ = _crossings(ref[c.description].run_dir)
        # no gaps, no duplicates: the same sampling grid as the uninterrupted run, each particle once.
        # A resumed run is not bitwise identical after its checkpoint, so a data-driven stop (interval
        # target, bed emptied) may come a few checks earlier or later: same grid on the common part.
        if c in with_ck:
            n = min(len(steps), len(steps_r))
            assert np.array_equal(steps[:n], steps_r[:n]) and np.all(np.diff(steps) > 0), c.description
        else:
            assert s["steps"] == r["steps"] and np.array_equal(steps, steps_r), c.description
        assert len(np.unique(ids)) == len(ids)
        # the cost carries over a resume: CPU seconds up to the checkpoint plus the resumed process's
        assert s["cpu_seconds_complete"] is True
        if c in with_ck:
            assert s["cpu_seconds"] > cpu_ck[c.description] > 0, (s["cpu_seconds"], cpu_ck[c.description])
        if c in with_ck:
            tc = t_ck[c.description]           # identical up to the checkpoint the resume started from
            assert np.array_equal(np.sort(t[t < tc - 1e-9]), np.sort(t_r[t_r < tc - 1e-9]))
        assert abs(s["mass_flow_rate"] - r["mass_flow_rate"]) <= s["mass_flow_rate_ci95"] + r["mass_flow_rate_ci95"]
        identical[c.description] = np.array_equal(np.sort(t), np.sort(t_r))
    # runs that were not resumed (finished before the kill, or restarted from scratch) are bitwise
    # deterministic; record what a resume gives (README/report: checked, not assumed)
    for c in cases:
        if c not in with_ck:
            assert identical[c.description], c.description
    print("resumed:", [c.description for c in with_ck], "identical:", identical)


@requires_yade
def test_failed_case_is_reported_and_does_not_stop_the_others(tmp_path):
    # the second line's guard (overlap above 0.01 % d) stops its discharge at the first sample
    table = tmp_path / "fail.table"
    table.write_text(
        "description preset out stage fill_rounds settle_time_max settle_kinetic_energy tube_length "
        "orifice_diameters discharge_time_max target_ci95_fraction max_overlap_fraction\n"
        "good_a 'tiny' 'f' 'discharge' 1 0.1 10.0 0.008 [0.006] 0.06 0 0.05\n"
        "bad_b 'tiny' 'f' 'discharge' 1 0.1 10.0 0.008 [0.005] 0.06 0 0.0001\n"
        "good_c 'tiny' 'f' 'discharge' 1 0.1 10.0 0.008 [0.004] 0.06 0 0.05\n")
    proc = _campaign("run", str(table), "--jobs", "1", cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-3000:]
    log = os.path.join(str(tmp_path), "runs", "campaigns", "fail", "logs", "bad_b.log")
    assert re.search(r"^FAILED bad_b \(table line 3\): unstable_overlap: .*-- log " + re.escape(log), proc.stdout, re.M)
    assert os.path.exists(log)
    assert load_json(tmp_path / "f" / "orifice_0.00600" / "summary.json")["status"] == "ok"
    assert load_json(tmp_path / "f" / "orifice_0.00400" / "summary.json")["status"] in ("ok", "clogged")
    rec = load_json(tmp_path / "runs" / "campaigns" / "fail" / "campaign.json")
    assert rec["n_failed"] == 1 and [r["case"] for r in rec["cases"] if not r["ok"]] == ["bad_b"]


@requires_yade
def test_slurm_array_task_runs_exactly_its_line(tmp_path):
    # the shipped table, each line made quick (one fill round, a short tube, a 0.06 s discharge):
    # what is tested is which line a task runs, not the flow
    src = os.path.join(ROOT, "campaigns", "tiny.table")
    table = tmp_path / "tiny.table"
    quick_cols = f" {QUICK_FILL_COLS} tube_length discharge_time_max"
    quick_vals = f" {QUICK_FILL_VALS} 0.008 0.06"
    lines, header_seen = [], False
    for line in open(src).read().replace("'runs/campaign_tiny/", "'out/").splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            line += quick_vals if header_seen else quick_cols
            header_seen = True
        lines.append(line)
    table.write_text("\n".join(lines) + "\n")
    proc = _campaign("run", str(table), "--slurm", "--state", str(tmp_path / "st"), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    sdir = tmp_path / "st" / "slurm"
    for name in ("job.sh", "collect.sh", "submit.sh"):
        assert subprocess.run(["bash", "-n", str(sdir / name)]).returncode == 0, name
    job = (sdir / "job.sh").read_text()
    cases = read_campaign(str(table), cwd=str(tmp_path))
    assert f"#SBATCH --array=1-{len(cases)}" in job and "#SBATCH --cpus-per-task=1" in job
    assert re.search(r"^#SBATCH --mem=\d+M$", job, re.M) and re.search(r"^#SBATCH --time=\d-\d\d:\d\d:00$", job, re.M)
    env = dict(os.environ, SLURM_ARRAY_TASK_ID="2", PYTHONPATH=ROOT)
    env.pop("YADE_BATCH", None)
    run = subprocess.run(["bash", str(sdir / "job.sh")], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    task = cases[1]          # a 6 mm orifice: flows in the quick setting (the 4 mm ones may clog)
    made = sorted(os.path.relpath(os.path.join(r, d), tmp_path / "out")
                  for r, ds, _ in os.walk(tmp_path / "out") for d in ds)
    assert made == sorted([os.path.relpath(task.out, tmp_path / "out"),
                           os.path.relpath(task.fill_dir, tmp_path / "out"),
                           os.path.relpath(task.run_dir, tmp_path / "out")])     # exactly line 2
    s = load_json(os.path.join(task.run_dir, "summary.json"))
    assert s["status"] == "ok" and s["parameters"] == task.params
    # a second run of the same task finds it finished; collect reports the 7 others as failed
    again = subprocess.run(["bash", str(sdir / "job.sh")], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert again.returncode == 0 and f"case {task.description}: done" in again.stdout
    col = subprocess.run(["bash", str(sdir / "collect.sh")], cwd=tmp_path, env=dict(env, PYTHONPATH=ROOT),
                         capture_output=True, text=True)
    assert col.returncode == 1 and re.search(rf"^{task.description}\s+ok", col.stdout, re.M)


def test_case_plan_and_torn_checkpoint_pair(tmp_path):
    """done / resume / fresh from the files a (killed) run leaves; a checkpoint state newer than
    its checkpoint.json (a kill between the scene's two renames) is not resumed."""
    from drivers.campaign import case_plan, checkpoint_problem, clear_case
    table = tmp_path / "t.table"
    table.write_text("description preset out orifice_diameters\nc1 'tiny' 'o' [0.004]\n")
    case = read_campaign(str(table), cwd=str(tmp_path))[0]
    run = tmp_path / "o" / "orifice_0.00400"
    assert case_plan(case) == "fresh" and checkpoint_problem(str(run)) == "no checkpoint"
    run.mkdir(parents=True)
    (run / "samples.h5").write_bytes(b"partial")
    (run / "checkpoint.yade.gz").write_bytes(b"state")
    (run / "checkpoint.json").write_text(json.dumps(dict(state_file="checkpoint.yade.gz", time=0.05)))
    os.utime(run / "checkpoint.yade.gz", ns=(1, 10 ** 18))
    os.utime(run / "checkpoint.json", ns=(1, 10 ** 18 + 1))
    assert checkpoint_problem(str(run)) is None and case_plan(case) == "resume"
    os.utime(run / "checkpoint.yade.gz", ns=(1, 10 ** 18 + 2))       # state renamed, JSON not yet
    assert "torn" in checkpoint_problem(str(run)) and case_plan(case) == "fresh"
    clear_case(case, everything=False)
    assert not (run / "checkpoint.json").exists() and (run / "samples.h5").exists()
    (run / "summary.json").write_text(json.dumps(dict(status="ok", parameters=case.params)))
    assert case_plan(case) == "done" and case_plan(case, force=True) == "fresh"
    clear_case(case, everything=True)
    assert not run.exists()


def test_progress_reader_does_not_lock_out_the_writer(tmp_path):
    """HDF5 1.10 locks files on open, SWMR readers included; a scene reopening its samples.h5
    read-write (after creating it, at close, at resume) while the campaign's progress reader has
    it open failed with 'unable to lock file'. The driver reads without locks."""
    path = tmp_path / "samples.h5"
    with h5py.File(path, "w", libver="latest") as f:
        f.create_dataset("x", data=[1.0])
    reader = ("import sys, time; sys.path.insert(0, %r); import drivers.campaign; import h5py; "
              "f = h5py.File(%r, 'r', swmr=True); print('open', flush=True); time.sleep(5)") % (ROOT, str(path))
    env = {k: v for k, v in os.environ.items() if k != "HDF5_USE_FILE_LOCKING"}
    r = subprocess.Popen([PY, "-c", reader], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert r.stdout.readline().strip() == "open"
        w = subprocess.run([PY, "-c", "import h5py, sys; h5py.File(sys.argv[1], 'r+', libver='latest')", str(path)],
                           capture_output=True, text=True, env=env)
        assert w.returncode == 0, w.stderr[-500:]       # the writer (default locking) gets the file
    finally:
        r.kill()
        r.wait()


def test_expected_stop_time_honours_every_condition_of_the_stopping_rule():
    """The ETA's stop time: the crossing floor (warm-up + minimum window turnovers of the
    inventory at the rate so far), the interval shrinking like 1/sqrt(t) to the rule's stricter
    internal target, the minimum time, and the budget cap, whichever binds."""
    from drivers.campaign import expected_stop_time
    from tubeflow.core.flowrate import StoppingRule
    p = dict(discharge_time_max=2.0, target_ci95_fraction=0.03, min_discharge_time=0.5,
             warmup_turnovers=1.0, min_window_turnovers=2.0)
    # interval already met, but only 1 of the 3 turnovers crossed at t = 0.2 s: the floor binds
    # (min_discharge_time 0.3 s after the warm-up's end at 0.2 s: 0.5 s, before the floor)
    assert math.isclose(expected_stop_time(dict(p, min_discharge_time=0.3), 0.2, 1000, 1000, 1.0, 0.01, 19), 0.6)
    # crossings plenty, interval 2x too wide: t x (2 / kappa)^2
    kappa = StoppingRule(0.03).factor(19)
    assert math.isclose(expected_stop_time(p, 0.3, 10000, 1000, 1.0, 0.06, 19), min(2.0, 0.3 * (2 / kappa) ** 2))
    # a slow orifice: capped by the budget; no rule: the budget
    assert expected_stop_time(p, 0.3, 10, 1000, 1.0, 0.5, 19) == 2.0
    assert expected_stop_time(dict(p, target_ci95_fraction=0.0), 0.3, 10000, 1000, 1.0, 0.01) == 2.0
    # the minimum time binds when everything else is met early; it counts from the warm-up's end
    # (here 1000 of 100000 crossings: t = 0.001 s)
    assert math.isclose(expected_stop_time(p, 0.1, 100000, 1000, 1.0, 0.001, 19), 0.501)
    # the 300 um 6.0 mm case: a warm-up ending at t = 0.1 s puts the minimum at 0.6 s, past the
    # crossing floor (0.3 s) and the interval (met)
    assert math.isclose(expected_stop_time(p, 0.2, 2000, 1000, 1.0, 0.001, 19), 0.6)
    # warmup_time later than the turnovers' end: the warm-up ends at 0.4 s, the minimum at 0.9 s,
    # the window floor (2 turnovers at 1000 per 0.1 s) at 0.6 s
    assert math.isclose(expected_stop_time(dict(p, warmup_time=0.4), 0.2, 2000, 1000, 1.0, 0.001, 19), 0.9)
    # ... and with a long window, the floor counts from the warm-up's end too: 0.4 + 1.0 s
    assert math.isclose(expected_stop_time(dict(p, warmup_time=0.4, min_window_turnovers=10.0),
                                           0.2, 2000, 1000, 1.0, 0.001, 19), 1.4)
    # the batch feed has no turnovers to wait for (the scene ignores them there): 0.5 s minimum
    # after a warm-up of warmup_time = 0, floor 2 turnovers at 0.1 s each = 0.2 s
    assert math.isclose(expected_stop_time(dict(p, feed="batch"), 0.2, 2000, 1000, 1.0, 0.001, 19), 0.5)


def test_progress_flow_rate_counts_from_the_warm_up_end_as_the_scene_does():
    """The progress line's W is the record's window: from the first sample at or after
    warmup_time by which (recirculating feed) warmup_turnovers x the inventory has gone out."""
    from drivers.campaign import warmup_end_time
    t = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    out = [0, 300, 700, 1100, 1500, 1900]
    present = [1000] * 6
    p = dict(feed="recirculate", warmup_turnovers=1.0, warmup_time=0.0)
    assert warmup_end_time(p, t, out, present) == 0.3                        # 1100 >= 1 x 1000
    assert warmup_end_time(dict(p, warmup_time=0.45), t, out, present) == 0.5
    assert warmup_end_time(dict(p, warmup_turnovers=2.0), t, out, present) is None   # still warming up
    # the batch feed has no turnovers: warmup_time alone (the funnel's 0.1 s)
    assert warmup_end_time(dict(feed="batch", warmup_turnovers=5.0, warmup_time=0.1), t, out, present) == 0.1
    assert warmup_end_time(p, [], [], []) is None


def test_progress_eta_is_timed_from_the_first_advance_and_counts_down_between_samples():
    """A resumed case first shows the samples its previous run left; the restart's jump to the
    checkpoint's time is not simulation at the running speed. The rate is timed from the first
    advance on, and between two sample writes the ETA counts down instead of growing."""
    from drivers.campaign import Progress
    pr = Progress(None)                           # the clock needs no case
    pr._clock(1000.0, 0.525)                      # the stale file from the last run
    assert pr.eta(1000.0, 0.669) is None
    pr._clock(1010.0, 0.530)                      # the restart's jump: starts the clock only
    assert pr.eta(1010.0, 0.669) is None
    pr._clock(1130.0, 0.535)                      # 0.005 s simulated in 120 s of wall time
    assert math.isclose(pr.eta(1130.0, 0.669), (0.669 - 0.535) / 0.005 * 120.0)
    pr._clock(1160.0, 0.535)                      # no new sample yet: 30 s less to go
    assert math.isclose(pr.eta(1160.0, 0.669), (0.669 - 0.535) / 0.005 * 120.0 - 30.0)
    pr._clock(1200.0, 0.100)                      # a fresh run in the same directory: start over
    assert pr.eta(1200.0, 0.669) is None


def test_resumed_discharges_run_before_fresh_ones_in_table_order():
    """yade-batch runs its lines in order: with -j 1 a case resumed near its end must not wait
    hours behind a fresh one (it did: the 300 um group's carried 4.8 mm case queued behind 2.4 mm)."""
    from drivers.campaign import discharge_order
    rows = [("a", "fresh_small", "discharge"), ("b", "resumed_big", "resume"),
            ("c", "fresh_mid", "discharge"), ("d", "resumed_mid", "resume")]
    assert [r[1] for r in discharge_order(rows)] == ["resumed_big", "resumed_mid", "fresh_small", "fresh_mid"]
    assert discharge_order([]) == [] and discharge_order(rows[:1]) == rows[:1]

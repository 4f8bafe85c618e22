"""Scaling: OpenMP threads and MPI ranks on one large discharge, campaign jobs on one table.

    /usr/bin/python3 -m drivers.scaling [--out runs/scaling] [--time 0.02] [--repeats 2]
        [--table campaigns/tiny.table] [--mpi-steps 500] [--skip-threads] [--skip-mpi] [--skip-campaign]
        [--case TABLE[:DESCRIPTION] [--case-time 0.0054]] [--smoke]
    (./run_all.sh scaling)

Run it on an idle machine: every figure is a wall-clock ratio, and other load on the cores
makes it meaningless (this module only measures; nothing here was run for figures).

1. **Threads.** One large discharge: the ``quick`` geometry with d = 0.5 mm (``BIG``: D/d = 20,
   >= 20 000 particles), D_o = 5 mm, a fixed ``--time`` of simulated discharge, no checkpoints or
   snapshots. The fill runs once (reused when its fill hash matches; by a rough estimate, not a
   measurement, an hour or more of one core), then the
   same discharge runs with ``yade -j1`` and ``yade -j2`` (``OMP_NUM_THREADS`` alike),
   ``--repeats`` times each; the figure is particle-steps/s (from each ``summary.json``) and the
   speed-up = best -j2 / best -j1.
2. **MPI.** ``yade_scripts/mpi_probe.py`` on the same filled state (orifice open): serially and
   under ``mpirun --allow-run-as-root --oversubscribe -np 3`` (master + 2 workers, facets on the
   master); particle-steps/s of both and their ratio. The probe runs the scene's physics only:
   tubeflow's scene (callbacks, tracking, removal, HDF5) is not MPI-aware.
3. **Campaign throughput.** The same table (default ``campaigns/tiny.table``, outputs moved
   under ``--out``) run with ``--jobs 1`` and with ``--jobs 2`` (``--force``: fills and cases
   from scratch, one run each); cases per hour from the driver's wall time and their ratio.

4. **Jobs or threads on one large case** (``--case TABLE[:DESCRIPTION]``, the table's first case
   by default): the campaign case itself, from its existing fill (``Case.fill_dir``), with no
   stopping rule, checkpoints or snapshots, in three settings: one job on one thread, two
   copies at once on one thread each, one job on two threads. Each setting runs a short
   (``--case-time`` / 10) and a long (``--case-time``) discharge; the marginal rate
   N (steps_long - steps_short) / (wall_long - wall_short) removes the load and the first
   steps, and the machine's throughput is the sum over the setting's jobs. Reported: each
   setting's particle-steps per wall second and the ratios two jobs / one job, two threads /
   one job, two jobs / two threads (one invocation, like for like). A run that a physics guard
   stopped fails the measurement; a run too short for a flow rate (not_settled, clogged) is timed.

Prints the figures and writes ``OUT/scaling.json``. ``--smoke`` swaps the large scene for the
tiny preset (seconds): it checks the commands, its figures mean nothing.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from typing import Dict, List

from tubeflow.core import launch  # noqa: E402
from tubeflow.core import runlock  # noqa: E402
from tubeflow.core import params as P
from tubeflow.core.schema import GUARD_STATUSES
from drivers.campaign import PY, ROOT, SCENE, write_batch_table
from drivers.campaign_table import read_campaign
from tubeflow.core.runfiles import orifice_run_name, write_json

PROBE = os.path.join(ROOT, "yade_scripts", "mpi_probe.py")
#: the large discharge: quick geometry with a 30 mm tube, d = 0.5 mm (D/d = 20, D_o/d = 10; the 25 mm tube
#: held 18 500 particles, short of the 20 000 asked for)
BIG = dict(particle_diameter=0.0005, tube_length=0.03, warmup_turnovers=0.0, orifice_diameters=[0.005], checkpoint_interval=0.0, snapshot_interval=0.0,
           target_ci95_fraction=0.0, funnel_low_fraction=0.0, min_discharge_time=0.0)
SMOKE = dict(warmup_turnovers=0.0, orifice_diameters=[0.005], checkpoint_interval=0.0, snapshot_interval=0.0, target_ci95_fraction=0.0,
             funnel_low_fraction=0.0, min_discharge_time=0.0, fill_rounds=1)


def _sets(over: Dict[str, object]) -> List[str]:
    out = []
    for k, v in sorted(over.items()):
        out += ["--set", f"{k}={v!r}"]
    return out


def _start_yade(args: List[str], threads: int, log: str, prefix: List[str] = ()) -> subprocess.Popen:
    """Start ``yade -n -jN -x ARGS`` with its output (after the command line) in ``log``."""
    cmd = list(prefix) + launch.scene_command(args[0], args[1:], threads)
    return launch.start(cmd, log=log, threads=threads)


def _yade(args: List[str], threads: int, log: str, prefix: List[str] = ()) -> int:
    return _start_yade(args, threads, log, prefix).wait()


def _tail(path: str, n: int = 15) -> str:
    with open(path, errors="replace") as fh:
        return "".join(fh.readlines()[-n:])


def ensure_fill(out: str, preset: str, over: Dict[str, object]) -> int:
    """Fill the large scene once (reused while its fill hash matches); return its particle count."""
    p = P.resolve(preset, over)
    fill_dir = os.path.join(out, "big", "fill")
    meta = os.path.join(fill_dir, "fill_meta.json")
    if not (os.path.isfile(meta) and json.load(open(meta)).get("fill_hash") == P.fill_hash(p)):
        print(f"[scaling] filling the large scene once ({fill_dir}; long: reused by later runs)", flush=True)
        rc = _yade([SCENE, "--preset", preset, *_sets(over), "--stage", "fill", "--overwrite", "--out",
                    os.path.join(out, "big")], 1, os.path.join(out, "big_fill.log"))
        if rc != 0:
            raise RuntimeError(f"the large fill failed (exit {rc}): see {out}/big_fill.log\n{_tail(out + '/big_fill.log')}")
    return int(json.load(open(meta))["n_inserted"])


def measure_threads(out: str, preset: str, over: Dict[str, object], repeats: int) -> Dict[str, object]:
    p = P.resolve(preset, over)
    fill_dir = os.path.join(out, "big", "fill")
    n = ensure_fill(out, preset, over)
    print(f"[scaling] large scene: {n} particles, {p['discharge_time_max']} s of discharge per run", flush=True)
    runs = []
    for threads in (1, 2):
        for k in range(repeats):
            run_out = os.path.join(out, f"threads{threads}_r{k}")
            log = run_out + ".log"
            rc = _yade([SCENE, "--preset", preset, *_sets(over), "--stage", "discharge", "--filled", fill_dir,
                        "--overwrite", "--out", run_out], threads, log)
            s = json.load(open(os.path.join(run_out, orifice_run_name(p["orifice_diameters"][0]), "summary.json"))) \
                if rc == 0 else {}
            runs.append(dict(threads=threads, repeat=k, exit=rc, log=log,
                             particle_steps_per_second=s.get("particle_steps_per_second"),
                             wall_seconds=s.get("wall_seconds"), steps=s.get("steps"),
                             cpu_seconds_per_simulated_second=s.get("cpu_seconds_per_simulated_second")))
            print(f"[scaling] -j{threads} #{k}: exit {rc}, {runs[-1]['particle_steps_per_second'] or float('nan'):.4g} "
                  f"particle-steps/s, {runs[-1]['wall_seconds'] or float('nan'):.1f} s wall", flush=True)
    best = {t: max([r["particle_steps_per_second"] or 0.0 for r in runs if r["threads"] == t]) for t in (1, 2)}
    return dict(n_particles=n, discharge_time=p["discharge_time_max"], overrides=over, preset=preset, runs=runs,
                best_particle_steps_per_second=best,
                speedup_2_threads=(best[2] / best[1]) if best[1] else None)


def measure_mpi(out: str, steps: int, orifice: float) -> Dict[str, object]:
    fill_dir = os.path.join(out, "big", "fill")
    res = {}
    for label, prefix, ranks in (("serial", [], 1),
                                 ("mpi_np3", ["mpirun", "--allow-run-as-root", "--oversubscribe", "-np", "3"], 3)):
        js = os.path.join(out, f"mpi_{label}.json")
        if os.path.exists(js):
            os.remove(js)
        log = os.path.join(out, f"mpi_{label}.log")
        rc = _yade([PROBE, "--filled", fill_dir, "--steps", str(steps), "--open", repr(orifice), "--json", js],
                   1, log, prefix)
        r = json.load(open(js)) if (rc == 0 and os.path.exists(js)) else dict(error=_tail(log))
        r.update(exit=rc, log=log, ranks=ranks)
        res[label] = r
        print(f"[scaling] MPI probe {label}: exit {rc}, "
              f"{r.get('particle_steps_per_second', float('nan')):.4g} particle-steps/s", flush=True)
    a, b = res["serial"].get("particle_steps_per_second"), res["mpi_np3"].get("particle_steps_per_second")
    res["speedup_np3"] = (b / a) if (a and b) else None
    return res


def measure_campaign(out: str, table: str) -> Dict[str, object]:
    cases = read_campaign(table, check_existing=False)
    res = {}
    for jobs in (1, 2):
        base = os.path.join(out, f"campaign_jobs{jobs}")
        moved = []
        for c in cases:     # the same cases, outputs under OUT/campaign_jobsN/<out's last two parts>
            tail = os.path.join(*c.out.split(os.sep)[-2:])
            moved.append((dataclasses.replace(c, out=os.path.join(base, "runs", tail)), c.description, "discharge"))
        os.makedirs(base, exist_ok=True)
        tpath = os.path.join(base, "campaign.table")
        write_batch_table(tpath, moved)
        state = os.path.join(base, "state")
        t0 = time.time()
        env = dict(os.environ, PYTHONPATH=ROOT)
        env.pop("YADE_BATCH", None)
        with open(os.path.join(base, "driver.log"), "w") as fh:
            rc = subprocess.run([PY, "-m", "drivers.campaign", "run", tpath, "--jobs", str(jobs), "--force",
                                 "--state", state], cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT, env=env).returncode
        wall = time.time() - t0
        rec = json.load(open(os.path.join(state, "campaign.json"))) if os.path.exists(
            os.path.join(state, "campaign.json")) else {}
        res[f"jobs{jobs}"] = dict(exit=rc, wall_seconds=wall, n_cases=len(cases), n_failed=rec.get("n_failed"),
                                  cases_per_hour=len(cases) / wall * 3600.0, log=os.path.join(base, "driver.log"))
        print(f"[scaling] campaign --jobs {jobs}: exit {rc}, {len(cases)} cases in {wall:.0f} s = "
              f"{res[f'jobs{jobs}']['cases_per_hour']:.1f} cases/h", flush=True)
    res["throughput_ratio_jobs2_over_jobs1"] = res["jobs2"]["cases_per_hour"] / res["jobs1"]["cases_per_hour"]
    return res


def _pick_case(spec: str):
    """The case named by ``TABLE[:DESCRIPTION]`` (the table's first case without a name)."""
    table, _, desc = spec.partition(":")
    if not os.path.isfile(table):
        raise SystemExit(f"--case: table {table!r} does not exist (allowed: a campaign table file[:case description])")
    cases = read_campaign(table, check_existing=False)
    if not desc:
        return cases[0]
    named = [c for c in cases if c.description == desc]
    if not named:
        raise SystemExit(f"--case: no case {desc!r} in {table} (allowed: {', '.join(c.description for c in cases)})")
    return named[0]


def _time_runs(case, outs: List[str], threads: int, discharge_time: float) -> List[Dict[str, object]]:
    """Run the case's discharge in each of ``outs`` at once (``threads`` each); their summaries."""
    over = dict(case.explicit, discharge_time_max=discharge_time, target_ci95_fraction=0.0, checkpoint_interval=0.0,
                snapshot_interval=0.0)
    args = [SCENE, "--preset", case.preset] + (["--material", case.material] if case.material else []) + _sets(over)
    procs = [(run_out, _start_yade(args + ["--stage", "discharge", "--filled", case.fill_dir, "--overwrite",
                                           "--out", run_out], threads, run_out + ".log")) for run_out in outs]
    res = []
    for run_out, proc in procs:
        rc = proc.wait()
        path = os.path.join(run_out, orifice_run_name(case.orifice), "summary.json")
        s = json.load(open(path)) if os.path.isfile(path) else {}
        if rc not in (0, 3) or not s or s.get("status") in GUARD_STATUSES:
            raise RuntimeError(f"timing run {run_out}: exit {rc}, status {s.get('status')!r} "
                               f"(a guard or an error: no timing)\n{_tail(run_out + '.log')}")
        res.append(dict(exit=rc, status=s["status"], steps=s["steps"], wall_seconds=s["wall_seconds"],
                        cpu_seconds=s.get("cpu_seconds"), n_particles=s["n_inserted"], log=run_out + ".log"))
    return res


def measure_case(out: str, spec: str, long_time: float) -> Dict[str, object]:
    """Jobs or threads on one large campaign case (module docstring, item 4)."""
    case = _pick_case(spec)
    if not os.path.isfile(os.path.join(case.fill_dir, "fill_meta.json")):
        raise SystemExit(f"--case: {case.description} has no fill at {case.fill_dir}: run its campaign "
                         f"(the fill stage) first")
    base = os.path.join(out, "case", case.description)
    os.makedirs(base, exist_ok=True)
    settings = {}
    for name, jobs, threads in (("one_job", 1, 1), ("two_jobs", 2, 1), ("two_threads", 1, 2)):
        runs = {length: _time_runs(case, [os.path.join(base, f"{name}_{length}_{k}") for k in range(jobs)], threads, t)
                for length, t in (("short", long_time / 10.0), ("long", long_time))}
        rates = []
        for short, long in zip(runs["short"], runs["long"]):
            d_steps, d_wall = long["steps"] - short["steps"], long["wall_seconds"] - short["wall_seconds"]
            if d_steps <= 0 or d_wall <= 0:
                raise RuntimeError(f"{name}: the long run ({long['steps']} steps, {long['wall_seconds']:.1f} s) is not "
                                   f"longer than the short one ({short['steps']}, {short['wall_seconds']:.1f} s): "
                                   f"raise --case-time")
            rates.append(long["n_particles"] * d_steps / d_wall)
        settings[name] = dict(jobs=jobs, threads=threads, runs=runs, particle_steps_per_second_per_job=rates,
                              throughput_particle_steps_per_second=sum(rates))
        print(f"[scaling] case {case.description}, {name} ({jobs} job(s) x {threads} thread(s)): "
              + ", ".join(f"{r:.4g}" for r in rates) + f" particle-steps/s per job, {sum(rates):.4g} in all", flush=True)
    thr = {k: v["throughput_particle_steps_per_second"] for k, v in settings.items()}
    return dict(case=case.description, table=case.table, fill=case.fill_dir, discharge_time=long_time,
                n_particles=settings["one_job"]["runs"]["long"][0]["n_particles"], settings=settings,
                ratio_two_jobs_over_one=thr["two_jobs"] / thr["one_job"],
                ratio_two_threads_over_one=thr["two_threads"] / thr["one_job"],
                ratio_two_jobs_over_two_threads=thr["two_jobs"] / thr["two_threads"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m drivers.scaling", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "scaling"))
    ap.add_argument("--time", type=float, default=0.02, help="simulated discharge per thread run (s)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--mpi-steps", type=int, default=500)
    ap.add_argument("--table", default=os.path.join(ROOT, "campaigns", "tiny.table"))
    ap.add_argument("--skip-threads", action="store_true", help="skip the large scene's -j1/-j2 runs (and its fill)")
    ap.add_argument("--skip-mpi", action="store_true")
    ap.add_argument("--skip-campaign", action="store_true")
    ap.add_argument("--case", default=None, metavar="TABLE[:DESCRIPTION]",
                    help="also time one campaign case from its fill: one job, two jobs, two threads")
    ap.add_argument("--case-time", type=float, default=0.0054,
                    help="simulated discharge of the long timing runs of --case (s; the short ones: a tenth)")
    ap.add_argument("--smoke", action="store_true", help="tiny scene instead of the large one: checks the commands only")
    ap.add_argument("--fill-only", action="store_true",
                    help="make (or check) the large fill and stop: the long part, which needs no idle machine")
    a = ap.parse_args(argv)
    # one run per output folder (tubeflow.core.runlock): a second scaling on it refuses at once
    return runlock.run_holding(a.out, "drivers.scaling", lambda: _run(a), "scaling")


def _run(a) -> int:
    """The scaling with its arguments parsed (under the output folder's lock)."""
    out = os.path.abspath(a.out)
    os.makedirs(out, exist_ok=True)
    preset, over = ("tiny", dict(SMOKE)) if a.smoke else ("quick", dict(BIG))
    over["discharge_time_max"] = a.time
    result = dict(machine=dict(nproc=os.cpu_count(), load_average=os.getloadavg()), smoke=a.smoke,
                  started=time.strftime("%Y-%m-%d %H:%M:%S"))
    if a.fill_only:
        n = ensure_fill(out, preset, over)
        print(f"[scaling] large fill ready: {n} particles in {os.path.join(out, 'big', 'fill')}")
        return 0
    if a.case_time <= 0:
        raise SystemExit(f"--case-time = {a.case_time!r} s: must be > 0")
    if not a.skip_threads:
        result["threads"] = measure_threads(out, preset, over, a.repeats)
    if a.case:
        result["case"] = measure_case(out, a.case, a.case_time)
    if not a.skip_mpi:
        ensure_fill(out, preset, over)
        result["mpi"] = measure_mpi(out, a.mpi_steps, over["orifice_diameters"][0])
    if not a.skip_campaign:
        result["campaign"] = measure_campaign(out, a.table)
    result["load_average_after"] = os.getloadavg()
    write_json(os.path.join(out, "scaling.json"), result)
    if "threads" in result:
        th = result["threads"]
        print(f"[scaling] {th['n_particles']} particles: -j1 {th['best_particle_steps_per_second'][1]:.4g}, "
              f"-j2 {th['best_particle_steps_per_second'][2]:.4g} particle-steps/s, speed-up {th['speedup_2_threads'] or 0:.2f}x")
    if "case" in result:
        c = result["case"]
        print(f"[scaling] case {c['case']} ({c['n_particles']} particles): two jobs / one job "
              f"{c['ratio_two_jobs_over_one']:.2f}x, two threads / one job {c['ratio_two_threads_over_one']:.2f}x, "
              f"two jobs / two threads {c['ratio_two_jobs_over_two_threads']:.2f}x")
    if "mpi" in result:
        print(f"[scaling] MPI np=3 / serial: {result['mpi']['speedup_np3'] or float('nan'):.2f}x")
    if "campaign" in result:
        c = result["campaign"]
        print(f"[scaling] campaign: {c['jobs1']['cases_per_hour']:.1f} cases/h (--jobs 1), "
              f"{c['jobs2']['cases_per_hour']:.1f} (--jobs 2), ratio {c['throughput_ratio_jobs2_over_jobs1']:.2f}")
    print(f"[scaling] {os.path.join(out, 'scaling.json')} (load average before {result['machine']['load_average']}, "
          f"after {result['load_average_after']}: measure on an idle machine)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

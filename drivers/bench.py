"""Performance benchmark of the discharge scene (``./run_all.sh bench``). Plain Python driver.

    /usr/bin/python3 -m drivers.bench [--preset quick] [--out DIR] [--time 0.1] [--orifice D]

Runs the same short discharge from one filled state several times, each as its own
``yade -n -x`` process so thread counts can differ:

1. 1 thread, recording on (the normal run) — with per-engine timing (``O.timingEnabled``);
2. 1 thread, recording off (no samples, no sampling guards: the bare simulation);
3. 2 threads, recording on.

and prints particle-steps per second on 1 and 2 threads, the share of time per engine and
the sampling overhead (1 - speed_on / speed_off, measured in this one invocation), then
writes them to ``bench.json``. Wall times are measured, never asserted.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

from tubeflow.core import launch  # noqa: E402
from tubeflow.core import runlock  # noqa: E402
from tubeflow.core import params as P
from tubeflow.core.runfiles import orifice_run_name, write_json

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "yade_scripts", "tube_discharge.py")


def yade_run(args, threads: int, log_path: str) -> None:
    cmd = launch.scene_command(SCENE, args, threads)
    proc = launch.run(cmd, log=log_path, threads=threads)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited with {proc.returncode}; see {log_path}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m drivers.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="quick")
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "bench"))
    ap.add_argument("--time", type=float, default=0.1, help="simulated discharge time per case (s)")
    ap.add_argument("--orifice", type=float, default=None, help="orifice diameter (m); default: the preset's largest")
    ap.add_argument("--filled", default=None, help="reuse this filled state folder (must match the preset)")
    args = ap.parse_args(argv)
    # one run per output folder (tubeflow.core.runlock): a second bench on it refuses at once
    return runlock.run_holding(args.out, "drivers.bench", lambda: _run(args), "bench")


def _run(args) -> int:
    """The bench with its arguments parsed (under the output folder's lock)."""
    p = P.resolve(args.preset)
    orifice = args.orifice or max(p["orifice_diameters"])
    os.makedirs(args.out, exist_ok=True)
    fill_dir = args.filled or os.path.join(args.out, "fill")
    if not os.path.exists(os.path.join(fill_dir, "fill_meta.json")):
        print(f"[bench] filling once ({args.preset}) ...", flush=True)
        yade_run(["--preset", args.preset, "--stage", "fill", "--out", args.out], 1,
                 os.path.join(args.out, "fill.log"))
    common = ["--preset", args.preset, "--stage", "discharge", "--filled", fill_dir, "--overwrite",
              "--set", f"orifice_diameters=[{orifice!r}]", "--set", f"discharge_time_max={args.time!r}",
              "--set", "target_ci95_fraction=0", "--set", "funnel_low_fraction=0", "--set", "checkpoint_interval=0",
              "--set", "warmup_turnovers=0"]   # a timing run: no warm-up (it would outlast the short run)
    cases = [("1thread_recording", 1, ["--set", "record=True", "--set", "engine_timing=True"]),
             ("1thread_bare", 1, ["--set", "record=False"]),
             ("2threads_recording", 2, ["--set", "record=True"])]
    results = {}
    for name, threads, extra in cases:
        out = os.path.join(args.out, name)
        t = time.time()
        yade_run(common + extra + ["--out", out], threads, os.path.join(args.out, name + ".log"))
        with open(os.path.join(out, orifice_run_name(orifice), "summary.json")) as fh:
            s = json.load(fh)
        results[name] = s
        print(f"[bench] {name}: {s['particle_steps_per_second']:.4g} particle-steps/s, "
              f"{s['cpu_seconds_per_simulated_second']:.4g} CPU s per simulated s, {s['steps']} steps, "
              f"{time.time() - t:.1f} s", flush=True)
    on, off = results["1thread_recording"], results["1thread_bare"]
    eng = on.get("engine_seconds", {})
    total = sum(eng.values()) or 1.0
    shares = {k: v / total for k, v in sorted(eng.items(), key=lambda kv: -kv[1])}
    bench = dict(
        preset=args.preset, orifice_diameter=orifice, simulated_time=args.time,
        n_particles=on["n_inserted"], dt=on["dt"], steps=on["steps"],
        particle_steps_per_second_1thread=on["particle_steps_per_second"],
        particle_steps_per_second_1thread_bare=off["particle_steps_per_second"],
        particle_steps_per_second_2threads=results["2threads_recording"]["particle_steps_per_second"],
        speedup_2threads=results["2threads_recording"]["particle_steps_per_second"] / on["particle_steps_per_second"],
        sampling_overhead_fraction=1.0 - on["particle_steps_per_second"] / off["particle_steps_per_second"],
        cpu_seconds_per_simulated_second_1thread=on["cpu_seconds_per_simulated_second"],
        engine_time_shares=shares,
    )
    write_json(os.path.join(args.out, "bench.json"), bench)
    print("[bench] per-engine share of the step time (1 thread, recording on):")
    for k, v in shares.items():
        print(f"[bench]   {k:>22s}: {100 * v:5.1f} %")
    print(f"[bench] sampling + guards overhead: {100 * bench['sampling_overhead_fraction']:.1f} % "
          f"(target <= 10 %); 2 threads: {bench['speedup_2threads']:.2f}x")
    print(f"[bench] wrote {os.path.join(args.out, 'bench.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

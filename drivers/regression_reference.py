"""Pinned regression references: the tiny scenes' key numbers and their seed noise.

A driver, plain Python.

    /usr/bin/python3 -m drivers.regression_reference [--seeds 5] [--reference-seed 1]
        [--scenes batch,recirculating,heap] [--out runs/regression_reference]
        [--reference tests/data/regression_reference.json]

The scenes (:data:`SCENES`, the ones ``tests/test_regression.py`` runs with the reference seed):

- ``batch``: the ``tiny`` preset with orifices 5 and 6 mm: its fill (particle count, packing
  fraction of the settled bed, bed top) and the two batch discharges (flow rate over the steady
  window, tube packing fraction over that window);
- ``recirculating``: ``tiny_recirculating`` (an 8 mm tube, two fill rounds, ~440 particles:
  stated again on its command line, as when the reference was made) with one 6 mm orifice for
  0.8 s (about 8 turnovers of the inventory, ~3 000 crossings): its fill's particle count, the
  flow rate and the tube packing fraction;
- ``heap``: the ``tiny`` angle-of-repose heap (``calibration/angle_of_repose.py``): particles
  left in the heap and its angle.

Every number is taken as the report takes it (:func:`postproc.report.run_record`, the fill's
:func:`postproc.report.analyse_fill`, the heap's ``summary.json``): :func:`measure`, which the
test calls too. For each scene the driver runs seeds ``1..N`` (``seed`` is a fill parameter:
lattice jitter, and the re-insertion stream of the recirculating feed), one thread each, one
after the other, and stores per quantity: the reference seed's value (the test's expectation:
the same seed on one thread is bitwise deterministic), every seed's value, their mean and
sample standard deviation (ddof = 1), and the tolerance

    tolerance = max(3 x seed standard deviation, floor)

(``floor``: :data:`QUANTITIES`, a small change that is not noise). The fills' particle counts are
compared exactly (``exact: true``; their seed spread is stored for information); the heap's count
after its collapse gets a tolerance (the collapse is chaotic: it differed by 2 between two CPUs).

Flow-rate sensitivity: the recirculating flow rate is ``sensitive``: the driver refuses to
write a reference whose tolerance for it is not below 10 % of the rate, so a change of the flow
rate by 10 % fails the test. The tiny *batch* flow rates cannot be pinned that tightly: a batch
bed of ~830 particles gives one short discharge whose steady window the draining bed cuts at a
seed-dependent time; measured seed spreads 4 % (5 mm) and 8 % (6 mm); trials with 0.5 s of
discharge or a 1 400-particle bed spread as much over their first 2-3 seeds. They are pinned at their measured 3 sigma
(``catches_10_percent_change: false`` in the file). Existing seed folders under ``--out`` are
reused when complete. Nothing in the repository changes before every run has finished and
passed the check.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import subprocess
import sys
from typing import Dict, List, Optional

from tubeflow.core import launch  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REFERENCE = os.path.join(ROOT, "tests", "data", "regression_reference.json")

#: scene name -> (script, arguments before --out); the seed is appended as --set seed=N
SCENES: Dict[str, Dict[str, object]] = {
    "batch": dict(script="yade_scripts/tube_discharge.py",
                  args=["--preset", "tiny", "--set", "orifice_diameters=[0.005, 0.006]"],
                  runs={"do5": "orifice_0.00500", "do6": "orifice_0.00600"}),
    "recirculating": dict(script="yade_scripts/tube_discharge.py",
                          args=["--preset", "tiny_recirculating", "--set", "tube_length=0.008", "--set", "fill_rounds=2",
                                "--set", "orifice_diameters=[0.006]", "--set", "discharge_time_max=0.8"],
                          runs={"do6": "orifice_0.00600"}),
    "heap": dict(script="calibration/angle_of_repose.py", args=["--preset", "tiny"], runs={}),
}

#: per scene, quantity -> kind ('exact': integers, compared exactly; 'relative': floor as a
#: fraction of the value; 'absolute': floor in the quantity's unit), floor, unit, and
#: ``sensitive``: a flow rate whose tolerance must stay below 10 % of the rate (the driver
#: refuses a reference where it does not). The batch flow rates are pinned at their measured
#: 3 sigma, which is wider than 10 % (see the module docstring).
W = dict(kind="relative", floor=0.01, unit="kg/s")
PHI = dict(kind="absolute", floor=0.002, unit="1")
QUANTITIES: Dict[str, Dict[str, Dict[str, object]]] = {
    "batch": {
        "fill_n_inserted": dict(kind="exact", unit="1"),
        "fill_packing_fraction": PHI,
        "fill_bed_top": dict(kind="absolute", floor=1e-4, unit="m"),
        "mass_flow_rate_do5": dict(W, sensitive=False), "packing_fraction_do5": PHI,
        "mass_flow_rate_do6": dict(W, sensitive=False), "packing_fraction_do6": PHI,
    },
    "recirculating": {
        "fill_n_inserted": dict(kind="exact", unit="1"),
        "mass_flow_rate_do6": dict(W, sensitive=True), "packing_fraction_do6": PHI,
    },
    "heap": {
        # not exact: the count is what stays in the container after the heap's collapse, and the
        # collapse is chaotic -- the same seed gave 229 on a 2-core AMD EPYC machine and
        # 231 on an Intel Xeon one, same Debian YADE; one machine stays bitwise
        # deterministic (tests/test_calibration_scenes.py::test_heap_is_deterministic)
        "n_particles": dict(kind="absolute", floor=1.0, unit="1"),
        "angle_deg": dict(kind="absolute", floor=0.5, unit="deg"),
    },
}
FLOORS = {f"{s}.{q}": v.get("floor") for s, qs in QUANTITIES.items() for q, v in qs.items()}
MAX_FLOW_RATE_TOLERANCE = 0.10       # relative; a 10 % change of the flow rate must fail


def scene_command(scene: str, out: str, seed: int) -> List[str]:
    sc = SCENES[scene]
    return launch.scene_command(sc["script"], [*sc["args"], "--set", f"seed={int(seed)}", "--out", out])


def run_scene(scene: str, out: str, seed: int, timeout: float = 900) -> subprocess.CompletedProcess:
    """One scene, one seed, one thread (never raises on the exit status)."""
    return launch.run(scene_command(scene, out, seed), timeout=timeout)


def _load(path: str) -> Dict:
    with open(path) as fh:
        return json.load(fh)


def measure(scene: str, out: str) -> Dict[str, object]:
    """The pinned numbers of one finished scene folder (the report's numbers)."""
    if scene == "heap":
        s = _load(os.path.join(out, "summary.json"))
        if s.get("status") != "settled":
            raise RuntimeError(f"heap in {out}: status {s.get('status')!r} ({s.get('message')})")
        return dict(n_particles=int(s["n_particles"]), angle_deg=float(s["angle_deg"]))
    from postproc.io import load_run
    from postproc.report import Options, analyse_fill, run_record
    fill_dir = os.path.join(out, "fill")
    fs = _load(os.path.join(fill_dir, "summary.json"))
    if fs.get("status") != "ok":
        raise RuntimeError(f"{scene} in {out}: fill {fs.get('status')!r} ({fs.get('message')})")
    res: Dict[str, object] = dict(fill_n_inserted=int(fs["n_inserted"]))
    for key, name in SCENES[scene]["runs"].items():
        run_dir = os.path.join(out, name)
        rs = _load(os.path.join(run_dir, "summary.json"))
        if rs.get("status") != "ok":
            raise RuntimeError(f"{scene} in {out}: {name} {rs.get('status')!r} ({rs.get('message')})")
        rec = run_record(run_dir, ("flowrate", "tube_packing"))
        res[f"mass_flow_rate_{key}"] = float(rec["mass_flow_rate"])
        res[f"packing_fraction_{key}"] = float(rec["packing_fraction"])
    if scene == "batch":
        frec = analyse_fill(load_run(fill_dir), {"tube_packing"}, Options()).record
        res.update(fill_packing_fraction=float(frec["packing_fraction"]), fill_bed_top=float(fs["bed_top"]))
    return res


def tolerance(kind: str, floor: Optional[float], ref: float, sd: float) -> Optional[float]:
    if kind == "exact":
        return 0.0
    small = floor * abs(ref) if kind == "relative" else floor
    return max(3.0 * sd, small)


def summarise(values: Dict[str, Dict[int, Dict[str, object]]], reference_seed: int) -> Dict[str, object]:
    """Per scene and quantity: reference value, seed values, mean, sd, tolerance and its derivation."""
    import numpy as np
    scenes = {}
    for scene, by_seed in values.items():
        seeds = sorted(by_seed)
        q_out = {}
        for q, spec in QUANTITIES[scene].items():
            v = np.array([float(by_seed[s][q]) for s in seeds])
            ref = by_seed[reference_seed][q]
            sd = float(np.std(v, ddof=1)) if len(v) > 1 else float("nan")
            tol = tolerance(spec["kind"], spec.get("floor"), float(ref), sd)
            entry = dict(value=ref, unit=spec["unit"], exact=spec["kind"] == "exact",
                         sensitive=bool(spec.get("sensitive", False)),
                         seed_values=[by_seed[s][q] for s in seeds], seed_mean=float(v.mean()), seed_sd=sd,
                         seed_sd_relative=sd / abs(float(v.mean())) if v.mean() else None,
                         tolerance=tol)
            if spec["kind"] != "exact":
                small = spec["floor"] * abs(float(ref)) if spec["kind"] == "relative" else spec["floor"]
                if q.startswith("mass_flow_rate"):
                    entry["catches_10_percent_change"] = bool(tol < MAX_FLOW_RATE_TOLERANCE * abs(float(ref)))
                entry.update(tolerance_relative=tol / abs(float(ref)),
                             tolerance_rule=f"max(3 x seed_sd = {3 * sd:.4g}, floor = {small:.4g}"
                                            + (f" = {spec['floor']:g} x value" if spec["kind"] == "relative" else "")
                                            + f") {spec['unit']}",
                             tolerance_from="3 x seed_sd" if 3 * sd >= small else "floor")
            else:
                entry["tolerance_rule"] = "exact (same seed, one thread: bitwise deterministic)"
            q_out[q] = entry
        scenes[scene] = dict(command=launch.as_text(launch.scene_command(
                                 SCENES[scene]["script"], [*SCENES[scene]["args"], "--set", f"seed={reference_seed}",
                                                           "--out", "DIR"], yade="yade")),
                             seeds=seeds, quantities=q_out)
    return scenes


def check_flow_rate_tolerances(scenes: Dict[str, object]) -> List[str]:
    bad = []
    for name, sc in scenes.items():
        for qn, q in sc["quantities"].items():
            if q.get("sensitive") and not q["tolerance_relative"] < MAX_FLOW_RATE_TOLERANCE:
                bad.append(f"{name}.{qn}: flow-rate tolerance {q['tolerance_relative']:.1%} of the rate is not below "
                           f"{MAX_FLOW_RATE_TOLERANCE:.0%} (seed sd {q['seed_sd_relative']:.1%})")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds 1..N per scene (>= 5 for a usable spread)")
    ap.add_argument("--reference-seed", type=int, default=1, help="the seed the test runs (one of 1..N)")
    ap.add_argument("--scenes", default=",".join(SCENES), help="comma-separated subset (default: all)")
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "regression_reference"),
                    help="run folders (reused if a seed's folder is complete)")
    ap.add_argument("--reference", default=REFERENCE, help="the JSON file to rewrite")
    ap.add_argument("--allow-wide", action="store_true",
                    help="write even if a flow-rate tolerance is >= 10 %% (the test would then miss a 10 %% change)")
    a = ap.parse_args(argv)
    if a.seeds < 2 or not 1 <= a.reference_seed <= a.seeds:
        ap.error("need --seeds >= 2 and 1 <= --reference-seed <= --seeds")
    scenes = [s.strip() for s in a.scenes.split(",") if s.strip()]
    unknown = set(scenes) - set(SCENES)
    if unknown:
        ap.error(f"unknown scene(s) {sorted(unknown)}; known: {', '.join(SCENES)}")
    values: Dict[str, Dict[int, Dict[str, object]]] = {}
    for scene in scenes:
        values[scene] = {}
        for seed in range(1, a.seeds + 1):
            out = os.path.join(a.out, scene, f"seed{seed}")
            try:
                values[scene][seed] = measure(scene, out)
                print(f"{scene} seed {seed}: reused {out}", flush=True)
                continue
            except (OSError, RuntimeError, KeyError, TypeError, ValueError):
                shutil.rmtree(out, ignore_errors=True)
            t = datetime.datetime.now()
            proc = run_scene(scene, out, seed)
            if proc.returncode != 0:
                sys.stderr.write(f"{scene} seed {seed} failed (exit {proc.returncode}):\n{proc.stdout[-2000:]}\n"
                                 f"{proc.stderr[-2000:]}\n")
                return 1
            values[scene][seed] = measure(scene, out)
            print(f"{scene} seed {seed}: {values[scene][seed]} "
                  f"({(datetime.datetime.now() - t).total_seconds():.0f} s)", flush=True)
    summary = summarise(values, a.reference_seed)
    old = _load(a.reference) if os.path.exists(a.reference) else {}
    if set(scenes) != set(SCENES):                # a subset: keep the other scenes' references
        merged = dict(old.get("scenes", {}))
        merged.update(summary)
        summary = merged
    bad = check_flow_rate_tolerances(summary)
    for b in bad:
        sys.stderr.write(b + "\n")
    if bad and not a.allow_wide:
        sys.stderr.write(f"{a.reference} not rewritten: lengthen the scenes or pass --allow-wide\n")
        return 1
    from tubeflow.core.provenance import git_commit
    doc = dict(
        description="Pinned regression values of the tiny real scenes (tests/test_regression.py). The test runs "
                    "each scene once with reference_seed and compares every quantity with 'value': exactly for "
                    "the fills' particle counts, within 'tolerance' otherwise.",
        regenerate="/usr/bin/python3 -m drivers.regression_reference --seeds " + str(a.seeds),
        tolerance_derivation="tolerance = max(3 x seed_sd, floor): seed_sd is the sample standard deviation "
                             "(ddof=1) over seeds 1..N of the same scene (seed = fill lattice jitter and the "
                             "re-insertion stream), i.e. the measured run-to-run noise of the number; floor = "
                             + json.dumps({k: v for k, v in FLOORS.items() if v is not None})
                             + " (relative floors as a fraction of the value). Sensitive flow rates (the "
                               "recirculating one) must have a tolerance below 10 % of the rate, so a change of the "
                               "flow rate by 10 % fails; the tiny batch flow rates are noisier (one short draining "
                               "discharge) and are pinned at their 3 sigma (catches_10_percent_change false). With "
                               "N = 5 seeds the sd itself is uncertain by about +-35 % (chi-square, 4 dof).",
        reference_seed=a.reference_seed, n_seeds=a.seeds,
        generated=datetime.datetime.utcnow().strftime("%Y-%m-%dT%H:%M:%SZ"), git_commit=git_commit(ROOT),
        scenes=summary)
    os.makedirs(os.path.dirname(os.path.abspath(a.reference)), exist_ok=True)
    tmp = a.reference + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(doc, fh, indent=2, sort_keys=False)
        fh.write("\n")
    os.replace(tmp, a.reference)
    print(f"wrote {a.reference}")
    for name, sc in summary.items():
        for q, e in sc["quantities"].items():
            print(f"  {name}.{q}: {e['value']!r} +- {e['tolerance']:.4g} ({e['tolerance_rule']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

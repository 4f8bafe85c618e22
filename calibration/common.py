"""What the calibration drivers share: running scenes, reusing run folders, records.

Shared pieces of the calibration drivers (plain /usr/bin/python3): running YADE scenes
as subprocesses, reusing finished run folders, writing record files. No YADE import.

Run folders are named after a hash of every parameter except the searched ones, so two
calibrations with different settings never share (or overwrite) a run, and every finished
run is found again by the next invocation: that is what makes the drivers resumable.
"""
from __future__ import annotations

import json
import math
import os
import sys
import time
from typing import Dict, Iterable, List, Optional, Sequence

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from tubeflow.core import launch  # noqa: E402
from tubeflow.core import cli, params as P  # noqa: E402
from tubeflow.core import runfiles  # noqa: E402
from tubeflow.core.runfiles import orifice_run_name, write_json  # noqa: E402


class RunFailed(RuntimeError):
    """A scene subprocess failed in a way that is not a physical outcome (exit 1 or 2)."""


def yade_executable(name: Optional[str] = None) -> str:
    """The yade executable (:func:`tubeflow.core.launch.yade_executable`: ``name``, ``$TUBEFLOW_YADE``, PATH)."""
    return launch.yade_executable(name)


def params_hash(p: Dict, exclude: Iterable[str] = ()) -> str:
    """The package's parameter digest (:func:`tubeflow.core.params.digest`) of ``p`` without
    ``exclude``, 10 hex digits (the length the calibration's stored runs carry)."""
    ex = set(exclude)
    return P.digest({k: p[k] for k in sorted(p) if k not in ex}, 10)


def set_args(overrides: Dict) -> List[str]:
    """``--set key=value`` arguments; values as Python literals (repr), lists included."""
    out: List[str] = []
    for k in sorted(overrides):
        out += ["--set", f"{k}={overrides[k]!r}"]
    return out


def run_scene(script: str, args: Sequence[str], log_path: str, yade: Optional[str] = None,
              timeout: Optional[float] = None) -> int:
    """Run ``yade -n -x script args`` single-threaded, its output to ``log_path``; the exit code."""
    return launch.run(launch.scene_command(script, args, yade=yade_executable(yade)), log=log_path,
                      timeout=timeout).returncode


def log_tail(path: str, n: int = 25) -> str:
    try:
        with open(path) as fh:
            return "".join(fh.readlines()[-n:])
    except OSError:
        return ""


def read_json(path: str) -> Optional[Dict]:
    """A run's JSON file, None if absent; a corrupt one (invalid JSON) raises
    :class:`tubeflow.core.runfiles.CorruptFileError` naming it (:func:`tubeflow.core.runfiles.read_json`,
    the one reader), never a silent re-run over it."""
    return runfiles.read_json(path, missing_ok=True)


def csv_floats(text: str, name: str) -> List[float]:
    """A comma-separated option's numbers (:func:`tubeflow.core.cli.number_list`)."""
    return cli.number_list(text, name)


# ------------------------------------------------------------------------------ discharge runs
def discharge_point(out_dir: str, preset: str, material: Optional[str], overrides: Dict,
                    orifices: Sequence[float], yade: Optional[str] = None, log=print) -> Dict:
    """Fill (once) and discharge ``orifices`` with the discharge scene in ``out_dir``, reusing
    every finished orifice run whose parameters match. Returns dict(runs={d: {...}},
    wall_seconds (time spent in this call), run_wall_seconds (what the fill and the orifice runs
    cost when they ran, from their summaries), reused (bool), parameters)."""
    p = P.resolve(preset, dict(overrides, orifice_diameters=list(orifices)), material)
    ref = {k: v for k, v in p.items() if k != "orifice_diameters"}
    runs, missing = {}, []
    for do in orifices:
        s = read_json(os.path.join(out_dir, orifice_run_name(do), "summary.json"))
        # a parameter added since the run was made counts as its default (the run used that behaviour)
        stored = s.get("parameters", {}) if s is not None else {}
        same = s is not None and {k: stored.get(k, P.SPEC_BY_NAME[k].default) for k in ref} == ref
        if same:
            runs[do] = s
        else:
            missing.append(do)
    wall = 0.0
    if missing:
        args = ["--preset", preset] + (["--material", material] if material else []) + \
            set_args(dict(overrides, orifice_diameters=list(missing))) + ["--stage", "all", "--out", out_dir]
        # a stale (other-parameter) orifice summary would block the scene: it is a re-run by design
        stale = [do for do in missing if os.path.exists(os.path.join(out_dir, orifice_run_name(do), "summary.json"))]
        if stale:
            args.append("--overwrite")
        t0 = time.time()
        os.makedirs(out_dir, exist_ok=True)
        n_logs = sum(1 for f in os.listdir(out_dir) if f.startswith("discharge_") and f.endswith(".log"))
        log_path = os.path.join(out_dir, f"discharge_{n_logs}.log")
        rc = run_scene("yade_scripts/tube_discharge.py", args, log_path, yade)
        wall = time.time() - t0
        if rc not in (0, 3):
            raise RunFailed(f"tube_discharge.py exited {rc} in {out_dir} (see {log_path}):\n{log_tail(log_path)}")
        for do in missing:
            s = read_json(os.path.join(out_dir, orifice_run_name(do), "summary.json"))
            if s is None:
                if rc == 3:       # the fill was stopped by a guard: no orifice run
                    fill = read_json(os.path.join(out_dir, "fill", "summary.json")) or {}
                    s = dict(status="fill_" + str(fill.get("status", "failed")), mass_flow_rate=None,
                             mass_flow_rate_ci95=None, message=fill.get("message", ""), wall_seconds=0.0)
                else:
                    raise RunFailed(f"no summary for D_o = {do} in {out_dir} (see {log_path})")
            runs[do] = s
    fill = read_json(os.path.join(out_dir, "fill", "summary.json")) or {}
    cost = float(fill.get("wall_seconds", 0.0)) + sum(float(runs[do].get("wall_seconds") or 0.0) for do in orifices)
    runs = {do: report_quantities(os.path.join(out_dir, orifice_run_name(do)), s) for do, s in runs.items()}
    return dict(runs=runs, wall_seconds=wall, reused=not missing, parameters=p, run_wall_seconds=cost)


def report_quantities(run_dir: str, summary: Dict) -> Dict:
    """The run's summary with its flow rate and packing fraction as :mod:`postproc`'s report
    computes them from ``samples.h5`` (the same numbers the report shows; the summary's own
    values are kept as ``scene_mass_flow_rate``/``_ci95``)."""
    if summary.get("status") != "ok" or not os.path.exists(os.path.join(run_dir, "samples.h5")):
        return summary
    from postproc.report import run_record
    rec = run_record(run_dir)
    if rec.get("mass_flow_rate") is None:
        return summary
    out = dict(summary, scene_mass_flow_rate=summary.get("mass_flow_rate"),
               scene_mass_flow_rate_ci95=summary.get("mass_flow_rate_ci95"))
    out.update(mass_flow_rate=rec["mass_flow_rate"], mass_flow_rate_ci95=rec["mass_flow_rate_ci95"],
               packing_fraction=rec.get("packing_fraction"), flow_rate_source="postproc report")
    return out


# ------------------------------------------------------------------------------ record files
def write_records(path: str, stage: str, tables: Dict[str, List[Dict]], attrs: Dict[str, object]) -> None:
    """Write a calibration record file (HDF5, :mod:`tubeflow.core.schema` tables) atomically."""
    from tubeflow.core import provenance
    from tubeflow.core.h5io import SampleWriter
    tmp = path + ".new"
    prov = provenance.basic()
    prov.update({k: (json.dumps(v) if isinstance(v, (dict, list)) else v) for k, v in attrs.items()})
    w = SampleWriter(tmp, stage=stage, n_segments=0, n_slabs=0, geometry={}, geometry_arrays={},
                     provenance=prov, tables=list(tables))
    for t, rows in tables.items():
        for row in rows:
            w.add_row(t, **row)
    w.close(dict(status="ok"))
    os.replace(tmp, path)


def finite_or_nan(v) -> float:
    try:
        v = float(v)
    except (TypeError, ValueError):
        return float("nan")
    return v if math.isfinite(v) else float("nan")


def material_file(path: str, p: Dict, names: Sequence[str], calibration: Dict, valid_for: Dict) -> Dict:
    """Write a calibrated material file the discharge scene takes with ``--material``."""
    from tubeflow.core import provenance
    params = {k: p[k] for k in names}
    for k in params:
        spec = P.SPEC_BY_NAME.get(k)
        if spec is None or not spec.fill:
            raise AssertionError(f"{k} is not a material parameter of the discharge scene")
    data = dict(parameters=params, calibration=calibration, valid_for=valid_for,
                note=("Calibrated at the scale in 'valid_for' (particle size, softened Young's modulus); "
                      "see docs/calibration.md before using it at another scale."),
                provenance=provenance.basic())
    write_json(path, data)
    return data


def uniq(values: Iterable[float]) -> List[float]:
    out: List[float] = []
    for v in values:
        if v not in out:
            out.append(v)
    return out


def run_main(main) -> None:
    """Run a calibration driver's ``main()`` and exit with its status; a failed YADE run exits
    with ``cli.EXIT_ERROR``, a corrupt file or an unusable folder with ``EXIT_STATE``
    (docs/exit-status.md), each with a one-line message instead of a traceback."""
    try:
        sys.exit(main())
    except RunFailed as exc:
        cli.fail(str(exc), cli.EXIT_ERROR)
    except runfiles.StateError as exc:
        cli.fail(str(exc), runfiles.EXIT_STATE)


def start_driver(build_parser, validate, argv=None):
    """Shared start of every calibration driver: parse, validate (bad input -> exit 2, nothing
    written), create the output folder. Returns (args, validated, out_dir, log, t0)."""
    from tubeflow.core import cli
    from tubeflow.core import params as P
    a = build_parser().parse_args(argv)
    try:
        v = validate(a)
    except P.ParameterError as exc:
        cli.fail(str(exc), cli.EXIT_BAD_INPUT)
    out = os.path.abspath(a.out)
    os.makedirs(out, exist_ok=True)
    return a, v, out, (lambda s: print(s, flush=True)), time.time()

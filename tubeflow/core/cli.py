"""Command line and yade-batch parameter handling shared by the scenes. Pure Python.

A scene is run either as

    yade -n -x yade_scripts/<scene>.py [--preset NAME] [--material FILE] [--set key=value ...] --out DIR

or as one line of a ``yade-batch`` table whose columns are parameter names (the same names
as ``--set``) plus the run-control columns ``preset``, ``out``, ``stage``, ``material``.
In table mode every value is first read by the literal reader (:mod:`tubeflow.core.literal`), then
with YADE's ``readParamsFromTable``, which ``eval``s it (a literal evaluates to itself).
"""
from __future__ import annotations

import argparse
import fcntl
import glob
import os
import sys
from typing import Dict, List, Optional, Tuple

from tubeflow.core import params as P
from tubeflow.core.runfiles import read_json

EXIT_OK = 0
EXIT_ERROR = 1
EXIT_BAD_INPUT = 2
EXIT_UNSTABLE = 3
#: corrupt or unusable state, or an output folder another run holds (docs/exit-status.md)
EXIT_STATE = 4


def build_parser(prog: str, description: str, stages: Tuple[str, ...] = (), presets=None,
                 default_preset: Optional[str] = None) -> argparse.ArgumentParser:
    """The options every scene shares (the heap scene passes its own ``presets``)."""
    ap = argparse.ArgumentParser(prog=prog, description=description)
    ap.add_argument("--preset", default=default_preset,
                    help=f"parameter preset: {', '.join(presets or P.PRESETS)} (default quick)")
    ap.add_argument("--material", default=None, help="calibrated material file (JSON, from calibration/)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="override a parameter (SI units); repeatable")
    ap.add_argument("--out", default=None, help="output folder")
    ap.add_argument("--overwrite", action="store_true", help="replace earlier results in --out")
    ap.add_argument("--dry-run", action="store_true",
                    help="print the particle count and the time step (tube scene: also steps and a CPU estimate)")
    ap.add_argument("--list-params", action="store_true", help="print the parameter table and exit")
    if stages:
        ap.add_argument("--stage", default=stages[0], choices=stages, help="which stage(s) to run")
        ap.add_argument("--filled", default=None, help="folder with the filled state (default OUT/fill)")
        ap.add_argument("--resume", action="store_true",
                        help="continue killed discharges from their last checkpoint (appends to samples.h5)")
    return ap


def check_table_line(table_file: str, line_no: int, columns: Dict[str, str]) -> Dict[str, object]:
    """Every value of one table line read by the literal reader (:mod:`tubeflow.core.literal`), before
    YADE's ``readParamsFromTable`` evaluates any of them; raises :class:`ParameterError` naming the
    line, the column and the value. ``!`` columns other than ``!THREADS`` / ``!OMP_NUM_THREADS``
    are refused (yade-batch acts on ``!EXEC``, ``!SCRIPT``, ``!AFFINITY``, ``!COUNT`` itself)."""
    from tubeflow.core.literal import LiteralError, parse_literal, shown
    values: Dict[str, object] = {}
    for k, text in columns.items():
        if k == "description":
            continue
        if k.startswith("!"):
            if k not in ("!THREADS", "!OMP_NUM_THREADS") or not str(text).isdigit():
                raise P.ParameterError(f"table {table_file} line {line_no}, column {k!r}: value {shown(str(text))} "
                                       f"is not allowed (allowed: !THREADS or !OMP_NUM_THREADS with a positive integer)")
            continue
        try:
            values[k] = parse_literal(text)
        except LiteralError as exc:
            raise P.ParameterError(f"table {table_file} line {line_no}, column {k!r}: {exc}") from None
    return values


def table_overrides() -> Optional[Dict[str, object]]:
    """The explicit columns of this job's yade-batch table line, or None outside yade-batch.
    Every value is first proven a literal (:func:`check_table_line`); only then does YADE's
    ``readParamsFromTable`` (which ``eval``s each value) see the table."""
    line = os.environ.get("YADE_BATCH", "")
    if not line:
        return None
    from yade import utils  # inside YADE only
    import yade.params  # noqa: F401  inside YADE only
    table_file, line_no = line.split(":")[0], int(line.split(":")[1])
    columns = utils.TableParamReader(table_file).paramDict()[line_no]
    explicit = {k for k in columns if k != "description" and not k.startswith("!")}
    unknown = sorted(k for k in explicit if k not in P.SPEC_BY_NAME and k not in P.RUN_CONTROL_KEYS)
    if unknown:
        raise P.ParameterError(f"table {table_file} line {line_no}: unknown column(s) {unknown}")
    literal = check_table_line(table_file, line_no, columns)
    preset = literal.get("preset", "quick")
    material = literal.get("material") or None
    if not isinstance(preset, str) or (material is not None and not isinstance(material, str)):
        raise P.ParameterError(f"table {table_file} line {line_no}: 'preset' and 'material' must be quoted strings")
    defaults = P.resolve(preset, material_file=material)
    defaults.update(preset=preset, out="", stage="all", filled_state="", material=material or "")
    utils.readParamsFromTable(noTableOk=True, unknownOk=False, **defaults)
    table = yade.params.table
    return {k: getattr(table, k) for k in explicit}


def resolve_args(args: argparse.Namespace) -> Tuple[Dict[str, object], Dict[str, object]]:
    """(parameters, run control) from the command line or the yade-batch table line."""
    control = dict(preset=args.preset or "quick", out=args.out, material=args.material,
                   stage=getattr(args, "stage", None), filled=getattr(args, "filled", None))
    overrides = P.parse_assignments(args.sets)
    tab = table_overrides()
    if tab is not None:
        for k in list(tab):
            if k in P.RUN_CONTROL_KEYS:
                v = tab.pop(k)
                key = "filled" if k == "filled_state" else k
                if v not in ("", None):
                    control[key] = v
        overrides.update(tab)
    params = P.resolve(control["preset"], overrides, control["material"])
    if not control["out"] and not args.dry_run:
        raise P.ParameterError("no output folder: give --out DIR (or an 'out' table column)")
    return params, control


def number_list(text: str, option: str, positive: bool = False) -> List[float]:
    """The numbers of a comma-separated option value (``--orifices 4.2,5.4``), the one parser of
    such lists; raises :class:`ParameterError` naming the option and the value when one is not
    a number, the list is empty, or (``positive``) a number is not > 0."""
    try:
        values = [float(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise P.ParameterError(f"option {option}: value {text!r} is not a comma-separated list of numbers") from None
    if not values:
        raise P.ParameterError(f"option {option}: value {text!r} holds no number (allowed: e.g. 4.2,5.4)")
    if positive and min(values) <= 0:
        raise P.ParameterError(f"option {option}: value {text!r}: every number must be > 0")
    return values


def fail(message: str, code: int) -> None:
    print(f"tubeflow: error: {message}", file=sys.stderr, flush=True)
    sys.exit(code)


def rebuild_sweep_summary(out_dir: str) -> Dict[str, object]:
    """Collect every ``orifice_*/summary.json`` under ``out_dir`` into ``out_dir/summary.json``
    (under a file lock, so parallel jobs of one sweep do not lose each other's entries)."""
    from tubeflow.core.runfiles import write_json
    lock_path = os.path.join(out_dir, ".summary.lock")
    with open(lock_path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        runs = []
        for path in sorted(glob.glob(os.path.join(out_dir, "orifice_*", "summary.json"))):
            s = {k: v for k, v in read_json(path).items() if k != "parameters"}
            s["run_dir"] = os.path.relpath(os.path.dirname(path), out_dir)
            runs.append(s)
        runs.sort(key=lambda s: s["orifice_diameter"])
        fill = None
        fpath = os.path.join(out_dir, "fill", "summary.json")
        if os.path.exists(fpath):
            fill = read_json(fpath)
        data = dict(runs=runs, fill=fill, n_runs=len(runs),
                    statuses={s["run_dir"]: s["status"] for s in runs})
        write_json(os.path.join(out_dir, "summary.json"), data)
        fcntl.flock(lock, fcntl.LOCK_UN)
    return data


def check_sweep(out_dir: str, preset: str) -> int:
    """After a batch: every orifice of ``preset`` must have a summary with an accepted status.
    Prints one line per run; returns the number of failed runs (yade-batch itself exits 0)."""
    from tubeflow.core.runfiles import orifice_run_name
    bad = 0
    for do in P.resolve(preset)["orifice_diameters"]:
        path = os.path.join(out_dir, orifice_run_name(do), "summary.json")
        if not os.path.exists(path):
            print(f"[check] D_o = {do * 1e3:.3f} mm: no summary (job failed; see {out_dir}/orifice_{do!r}.log)")
            bad += 1
            continue
        s = read_json(path)
        rate = (f"W = {s['mass_flow_rate'] * 1e3:.4g} +- {s['mass_flow_rate_ci95'] * 1e3:.2g} g/s"
                if s.get("mass_flow_rate") is not None else "no flow rate")
        print(f"[check] D_o = {do * 1e3:.3f} mm: {s['status']} ({s.get('stop_reason', '')}), {rate}, "
              f"t = {s['t_simulated']:.3f} s, {s['wall_seconds']:.0f} s wall, "
              f"{s['particle_steps_per_second']:.3g} particle-steps/s")
        if s["status"] not in ("ok", "clogged"):
            bad += 1
    rebuild_sweep_summary(out_dir)
    return bad


def fill_matches(fill_dir: str, preset: str, material: str = "") -> bool:
    """True if ``fill_dir`` holds a filled state made with ``preset``'s (and ``material``'s)
    fill parameters."""
    path = os.path.join(fill_dir, "fill_meta.json")
    meta = read_json(path, missing_ok=True)
    return meta is not None and meta.get("fill_hash") == P.fill_hash(P.resolve(preset, material_file=material or None))


if __name__ == "__main__":  # python3 -m tubeflow.core.cli check-sweep OUT PRESET | fill-matches FILL_DIR PRESET
    if len(sys.argv) == 4 and sys.argv[1] == "check-sweep":
        sys.exit(1 if check_sweep(sys.argv[2], sys.argv[3]) else 0)
    if len(sys.argv) in (4, 5) and sys.argv[1] == "fill-matches":
        sys.exit(0 if fill_matches(*sys.argv[2:]) else 1)
    print("usage: python3 -m tubeflow.core.cli check-sweep OUT PRESET | fill-matches FILL_DIR PRESET", file=sys.stderr)
    sys.exit(2)

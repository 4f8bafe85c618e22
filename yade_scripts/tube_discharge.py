"""Funnel -> tube -> orifice discharge: fill once, discharge every orifice, sample to HDF5.

    yade -n -x yade_scripts/tube_discharge.py [--preset quick|thesis|study|tiny] [--material FILE]
        [--set key=value ...] [--stage all|fill|discharge|resume] [--filled DIR] --out DIR
        [--overwrite] [--resume] [--dry-run] [--list-params]

Also runs as a yade-batch table line (columns = parameter names + preset/out/stage/...);
``--stage resume`` (or a table line's stage 'resume') is ``--resume``: yade-batch passes no
command-line options, so a campaign resumes killed lines through the stage column.
Exit status: 0 every run ok (or clogged: a physical outcome), 2 bad input (nothing written),
3 a run was stopped by a guard (unstable energy/overlap, leak, conservation), 4 corrupt or
unusable state (a damaged checkpoint, sample file or JSON, a full disk, a read-only or busy
output folder: docs/exit-status.md), 1 other error.
"""
import json
import os
import sys

# HDF5 1.10 locks files on open: a reader of a running samples.h5 (postproc, a campaign's progress
# line) would make this writer's read-write reopen fail ("unable to lock file"); SWMR needs no locks
os.environ.setdefault("HDF5_USE_FILE_LOCKING", "FALSE")
# under yade -x, __file__ is /usr/bin/yade: locate the repository from the script path
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(sys.argv[0]))))

from tubeflow.core import cli, params as P, runlock  # noqa: E402
from tubeflow.core.runfiles import EXIT_STATE, StateError, read_json, unwritable_error, unwritable_reason  # noqa: E402


def main(argv):
    ap = cli.build_parser("tube_discharge.py", __doc__.splitlines()[0], stages=("all", "fill", "discharge", "resume"))
    args = ap.parse_args(argv)
    if args.list_params:
        print(P.describe_markdown())
        return cli.EXIT_OK
    try:
        p, control = cli.resolve_args(args)
    except P.ParameterError as exc:
        cli.fail(str(exc), cli.EXIT_BAD_INPUT)

    from tubeflow.core.runfiles import orifice_run_name
    from tubeflow.scenes.scene import TubeScene  # needs YADE
    out = control["out"] or "."
    runlock.refuse_if_held(out)                 # another run (not the one that started this) holds it
    scene = TubeScene(p, out)
    if args.dry_run:
        info = scene.dry_run()
        print(json.dumps(info, indent=2))
        return cli.EXIT_OK

    stage = control["stage"] or "all"
    if stage not in ("all", "fill", "discharge", "resume"):       # a table's stage bypasses argparse
        cli.fail(f"run control 'stage': value {stage!r} is not allowed; allowed: 'all', 'fill', 'discharge', "
                 f"'resume'", cli.EXIT_BAD_INPUT)
    fill_dir = control["filled"] or os.path.join(out, "fill")
    if args.resume or stage == "resume":
        worst = cli.EXIT_OK
        for do in p["orifice_diameters"]:
            run_dir = os.path.join(out, orifice_run_name(do))
            if os.path.exists(os.path.join(run_dir, "summary.json")):
                read_json(os.path.join(run_dir, "summary.json"), fix=f"nothing was changed: delete it to resume "
                          f"{run_dir} from its last checkpoint, or move {run_dir} away to run it again")
                print(f"[tubeflow] {run_dir} is finished; nothing to resume", flush=True)
                continue
            s = scene.resume(fill_dir, do)
            cli.rebuild_sweep_summary(out)
            if s["status"] not in ("ok", "clogged"):
                worst = cli.EXIT_UNSTABLE
        return worst
    # refuse to overwrite finished results unless asked, before anything is written
    if not args.overwrite and stage in ("all", "discharge"):
        for do in p["orifice_diameters"]:
            done = os.path.join(out, orifice_run_name(do), "summary.json")
            if os.path.exists(done):
                cli.fail(f"{done} exists (an earlier result); use --overwrite or another --out", cli.EXIT_BAD_INPUT)
    os.makedirs(out, exist_ok=True)

    worst = cli.EXIT_OK
    if stage in ("all", "fill"):
        have = os.path.exists(os.path.join(fill_dir, "fill_meta.json"))
        reuse = False
        if have and not args.overwrite:
            reuse = read_json(os.path.join(fill_dir, "fill_meta.json"), fix=f"fill again with --overwrite, or "
                              f"use another --out").get("fill_hash") == P.fill_hash(p)
            if not reuse:
                cli.fail(f"{fill_dir} holds a filled state made with other parameters; use --overwrite "
                         f"or another --out", cli.EXIT_BAD_INPUT)
        if reuse and stage == "all":
            print(f"[tubeflow] reusing the filled state in {fill_dir}", flush=True)
        else:
            s = scene.fill()
            if s["status"] != "ok":
                print(f"[tubeflow] fill failed: {s['status']}: {s['message']}", file=sys.stderr, flush=True)
                return cli.EXIT_UNSTABLE
    if stage in ("all", "discharge"):
        for do in p["orifice_diameters"]:
            s = scene.discharge(fill_dir, do)
            cli.rebuild_sweep_summary(out)
            if s["status"] not in ("ok", "clogged"):
                worst = cli.EXIT_UNSTABLE
    return worst


try:
    code = main(sys.argv[1:])
except SystemExit:
    raise
except StateError as exc:                     # corrupt or unusable state (docs/exit-status.md)
    cli.fail(str(exc), EXIT_STATE)
except OSError as exc:
    if unwritable_reason(exc) is None:
        raise
    cli.fail(str(unwritable_error(getattr(exc, "filename", None) or ".", unwritable_reason(exc))), EXIT_STATE)
except (P.ParameterError, FileNotFoundError) as exc:
    cli.fail(str(exc), cli.EXIT_BAD_INPUT)
except RuntimeError as exc:
    if getattr(exc, "status", None):          # SceneAbort: an invariant failed outside a callback
        cli.fail(str(exc), cli.EXIT_UNSTABLE)
    raise
sys.exit(code)

"""Angle of repose of a heap formed by removing (or lifting) a cone or cylinder.

    yade -n -x calibration/angle_of_repose.py [--preset quick|cylinder|tiny|thesis] [--material FILE]
        [--set key=value ...] --out DIR [--overwrite] [--dry-run] [--list-params]

Stages fill -> settle -> lift -> rest -> measure (calibration/heap_scene.py). Writes
DIR/samples.h5 (heap samples, snapshots of the settled fill and of the heap, surface points,
per-sector flank fits) and DIR/summary.json (status, friction_pp, angle_deg, angle_ci95_deg,
angle_com_deg, n_particles, t_simulated, wall_seconds, ...).
Exit status: 0 settled (an angle was measured), 2 bad input (nothing written), 3 no valid
angle (not_settled, a guard fired, container_limited, measurement_failed), 1 other error.
"""
import argparse
import json
import os
import sys

# under yade -x, __file__ is /usr/bin/yade: locate the repository from the script path
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(sys.argv[0]))))

from tubeflow.core import cli, params as P  # noqa: E402
from calibration import heap_params as HP  # noqa: E402


def build_parser() -> argparse.ArgumentParser:
    return cli.build_parser("angle_of_repose.py", __doc__.splitlines()[0], presets=HP.HEAP_PRESETS,
                            default_preset="quick")


def dry_run(p) -> dict:
    import numpy as np
    from calibration.heap_geometry import heap_lattice_points
    from calibration.heap_scene import HeapScene
    scene = HeapScene(p, ".")
    pts = heap_lattice_points(p["container"], p["container_radius"], p["cone_wall_angle"], scene.d["fill_height"],
                              p["particle_diameter"], p["lattice_spacing_factor"], p["lattice_jitter"],
                              p["facets_per_circle"], np.random.RandomState(p["seed"]))
    return dict(n_first_round=len(pts), dt=scene.dt, dt_limiting=scene.dtinfo["dt_limiting"], **scene.d)


def main(argv) -> int:
    args = build_parser().parse_args(argv)
    if args.list_params:
        print(HP.describe_markdown())
        return cli.EXIT_OK
    try:
        p = HP.resolve_heap(args.preset, P.parse_assignments(args.sets), args.material)
    except P.ParameterError as exc:
        cli.fail(str(exc), cli.EXIT_BAD_INPUT)
    if args.dry_run:
        print(json.dumps(dry_run(p), indent=2))
        return cli.EXIT_OK
    if not args.out:
        cli.fail("no output folder: give --out DIR", cli.EXIT_BAD_INPUT)
    done = os.path.join(args.out, "summary.json")
    if os.path.exists(done) and not args.overwrite:
        cli.fail(f"{done} exists (an earlier result); use --overwrite or another --out", cli.EXIT_BAD_INPUT)
    for stale in ("summary.json", "samples.h5"):
        if os.path.exists(os.path.join(args.out, stale)):
            os.remove(os.path.join(args.out, stale))
    from calibration.heap_scene import HeapScene  # needs YADE
    summary = HeapScene(p, args.out).run()
    return cli.EXIT_OK if summary["status"] == "settled" else cli.EXIT_UNSTABLE


try:
    code = main(sys.argv[1:])
except SystemExit:
    raise
except P.ParameterError as exc:
    cli.fail(str(exc), cli.EXIT_BAD_INPUT)
sys.exit(code)

"""Probe YADE's MPI module (yade.mpy) on the tube scene: a filled state (facets + spheres) split over ranks.

    yade -n -x yade_scripts/mpi_probe.py --filled RUN/fill [--steps N] [--open D_O] [--json FILE]
    mpirun --allow-run-as-root --oversubscribe -np 3 yade -n -x yade_scripts/mpi_probe.py --filled RUN/fill ...

Every rank loads the same filled state (``filled.yade.gz`` + ``fill_meta.json`` of a
``--stage fill`` run), rebuilds the discharge engines (the scene's contact law, no sampling
callbacks), optionally opens the orifice (``--open``: the plug facets are erased and the
annular plate added, as the scene does), gives the facets to the master (subdomain 0) and
the spheres to the workers by the sign of x, then runs ``mpy.mpirun(N, withMerge=True)``.
Without mpirun it runs the same steps serially (``O.run``), the reference. Rank 0 prints one
``[mpi_probe] {json}`` line: ranks, steps, wall seconds, particle-steps/s, sphere count,
kinetic energy and the mean sphere height after the run (compare serial and MPI).
"""
import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(sys.argv[0]))))

from yade import O  # noqa: E402
from yade.wrapper import (Bo1_Facet_Aabb, Bo1_Sphere_Aabb, ForceResetter, InsertionSortCollider,  # noqa: E402
                          NewtonIntegrator, Sphere)

from tubeflow.scenes import geometry, materials  # noqa: E402

from tubeflow.core import params as P  # noqa: E402


def main(argv):
    ap = argparse.ArgumentParser(prog="mpi_probe.py")
    ap.add_argument("--filled", required=True, help="fill folder (filled.yade.gz + fill_meta.json)")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--open", type=float, default=0.0, help="open an orifice of this diameter (m) first")
    ap.add_argument("--json", default=None, help="also write rank 0's result to this file")
    a = ap.parse_args(argv)
    size = int(os.environ.get("OMPI_COMM_WORLD_SIZE", "0") or 0)
    rank = int(os.environ.get("OMPI_COMM_WORLD_RANK", "0") or 0)
    with open(os.path.join(a.filled, "fill_meta.json")) as fh:
        meta = json.load(fh)
    p = meta["parameters"]
    p = {k: v for k, v in p.items() if k in P.SPEC_BY_NAME}
    O.load(os.path.join(a.filled, "filled.yade.gz"))
    mat_p, mat_w = meta["materials"]
    walls = meta["walls"]
    if a.open > 0:
        geometry.TubeGeometry(p, P.derived(p)).open_orifice(walls, a.open, mat_w)
    radius = 0.5 * p["particle_diameter"]
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Facet_Aabb()], verletDist=p["verlet_distance_fraction"] * radius,
                              label="collider"),
        materials.interaction_loop(p, mat_p, mat_w),
        NewtonIntegrator(gravity=(0, 0, -P.GRAVITY), damping=0.0, label="newton"),
    ]
    spheres = [b for b in O.bodies if b is not None and isinstance(b.shape, Sphere)]
    result = dict(ranks=max(size, 1), steps=a.steps, n_spheres=len(spheres), n_bodies=len(O.bodies),
                  orifice_open=a.open, dt=O.dt, mean_z_before=sum(b.state.pos[2] for b in spheres) / max(1, len(spheres)),
                  min_z_before=min(b.state.pos[2] for b in spheres))
    t0 = time.time()
    if size > 1:
        from yade import mpy as mp
        for b in O.bodies:
            if b is None:
                continue
            b.subdomain = (1 + (0 if b.state.pos[0] < 0 else 1) % (size - 1)) if isinstance(b.shape, Sphere) else 0
        mp.VERBOSE_OUTPUT = False
        mp.mpirun(a.steps, size, False)
        own = [b for b in O.bodies if b is not None and isinstance(b.shape, Sphere) and b.subdomain == rank]
        print(f"[mpi_probe rank {rank}] owns {len(own)} spheres; holds {len(O.bodies)} body slots", flush=True)
        wall_run = time.time() - t0
        mp.mergeScene()                         # rank 0 holds the whole scene afterwards
    else:
        O.run(a.steps, True)
        wall_run = time.time() - t0
    wall = wall_run
    if rank == 0:
        sph = [b for b in O.bodies if b is not None and isinstance(b.shape, Sphere)]
        ke = sum(0.5 * b.state.mass * b.state.vel.squaredNorm() for b in sph)
        result.update(wall_seconds=wall, particle_steps_per_second=len(spheres) * a.steps / max(wall, 1e-9),
                      n_spheres_after=len(sph), kinetic_energy=ke,
                      mean_z=sum(b.state.pos[2] for b in sph) / max(1, len(sph)),
                      min_z=min(b.state.pos[2] for b in sph), iter=O.iter)
        print("[mpi_probe] " + json.dumps(result), flush=True)
        if a.json:
            with open(a.json, "w") as fh:
                json.dump(result, fh, indent=2)
    return 0


sys.exit(main(sys.argv[1:]))

"""The funnel -> tube -> orifice discharge scene: fill once, then discharge per orifice.

Runs inside YADE (``yade -n -x yade_scripts/tube_discharge.py``). Stages, each an explicit
method: :meth:`TubeScene.fill` (lattice insertion rounds with the orifice plugged, settle on a
kinetic-energy criterion, save the filled state) and :meth:`TubeScene.discharge` (load the
filled state, open the orifice, run until the stopping rule). Every stage samples to its
own ``samples.h5`` (:mod:`tubeflow.h5io`) and ends with a ``summary.json``.

Callbacks are small named ``PyRunner`` functions: ``tf_crossings`` (orifice/plane crossings,
removal, conservation), ``tf_sample`` (walls, slabs, invariants and guards), ``tf_snapshot``,
``tf_stop_rule`` and ``tf_checkpoint``. A callback that finds a violated invariant records
the status and pauses the simulation; no result is written for such a run.
"""
from __future__ import annotations

import json
import math
import os
import time
from typing import Dict, List, Optional

import numpy as np
from yade import O, utils
from yade.wrapper import (Bo1_Facet_Aabb, Bo1_Sphere_Aabb, ForceResetter, InsertionSortCollider,
                          NewtonIntegrator, PyRunner)

from . import contacts, geometry, h5io, params as P, provenance, sampling
from .domain import Domain
from .packing import lattice_points
from .runfiles import orifice_run_name, write_json
from .timestep import choose_time_step, free_fall_velocity
from .tracking import ParticleTracker

GRAVITY = 9.81
PARTICLE_COLOR = (0.85, 0.7, 0.3)


class SceneAbort(RuntimeError):
    """An invariant was violated; ``status`` says which."""

    def __init__(self, status: str, message: str):
        super().__init__(f"{status}: {message}")
        self.status = status


class TubeScene:
    """One parameter set; :meth:`fill` once, then :meth:`discharge` for each orifice."""

    def __init__(self, p: Dict, out_dir: str, log=None):
        self.p = p
        self.d = P.derived(p)
        self.domain = Domain.from_params(p, self.d)
        self.out = out_dir
        self.log = log or (lambda msg: print(msg, flush=True))
        self.radius = 0.5 * p["particle_diameter"]
        velocity = p["impact_velocity"] or free_fall_velocity(self.d["characteristic_fall_height"], GRAVITY)
        self.dtinfo = choose_time_step(self.radius, p["young_modulus"], p["poisson_ratio"], p["density"],
                                       velocity, p["dt_safety"])
        self.dt = self.dtinfo["dt"]
        inc = math.radians(p["tube_inclination"])
        self.gravity = (0.0, -GRAVITY * math.sin(inc), -GRAVITY * math.cos(inc))
        self.fill_hash = P.fill_hash(p)
        self.writer: Optional[h5io.SampleWriter] = None
        self.status = "running"
        self.settle_ratio = float("inf")
        self.stop_reason = ""
        self.message = ""
        self.walls: Dict[str, object] = {}

    # ------------------------------------------------------------------ periods (in steps)
    def steps(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.dt)))

    @property
    def crossing_period(self) -> int:
        v = self.dtinfo["characteristic_velocity"]
        return max(1, int(self.p["crossing_travel_fraction"] * self.p["particle_diameter"] / (v * self.dt)))

    # ------------------------------------------------------------------ building
    def _build_empty(self) -> None:
        O.reset()
        self.mat_p, self.mat_w = contacts.add_materials(self.p, self.d["wall_young_modulus"])
        self.walls = geometry.build_walls(self.domain, self.p["facets_per_circle"], self.mat_w)
        O.dt = self.dt

    def _engines(self, damping: float, runners: List[PyRunner]) -> None:
        O.engines = [
            ForceResetter(),
            InsertionSortCollider([Bo1_Sphere_Aabb(), Bo1_Facet_Aabb()],
                                  verletDist=self.p["verlet_distance_fraction"] * self.radius, label="collider"),
            contacts.interaction_loop(self.p, self.mat_p, self.mat_w),
            NewtonIntegrator(gravity=self.gravity, damping=damping, label="newton"),
        ] + runners
        import __main__
        for name in ("tf_crossings", "tf_sample", "tf_snapshot", "tf_stop_rule", "tf_checkpoint", "tf_settle_rule"):
            setattr(__main__, name, getattr(self, "_cb_" + name[3:]))

    def _insert(self, points: np.ndarray) -> List[int]:
        from yade.utils import sphere
        return list(O.bodies.append([sphere(tuple(pt), self.radius, material=self.mat_p, color=PARTICLE_COLOR)
                                     for pt in points]))

    # ------------------------------------------------------------------ output helpers
    def _provenance(self, stage: str, extra: Dict) -> Dict:
        prov = provenance.basic()
        prov.update(parameters_json=json.dumps(self.p, sort_keys=True), seed=self.p["seed"],
                    stage=stage, fill_hash=self.fill_hash, threads=int(O.numThreads))
        for k in ("dt", "dt_rayleigh", "dt_hertz", "dt_travel", "dt_safety", "dt_limiting"):
            prov[k] = self.dtinfo[k]
        prov.update(extra)
        return prov

    def _geometry_attrs(self, orifice_diameter: float) -> Dict:
        p, d = self.p, self.d
        return dict(tube_diameter=p["tube_diameter"], tube_length=p["tube_length"],
                    orifice_diameter=orifice_diameter, funnel_diameter=p["funnel_diameter"],
                    funnel_height=d["funnel_height"], funnel_wall_angle=p["funnel_wall_angle"],
                    tube_inclination=p["tube_inclination"], particle_diameter=p["particle_diameter"],
                    density=p["density"], gravity_x=self.gravity[0], gravity_y=self.gravity[1],
                    gravity_z=self.gravity[2])

    def _geometry_arrays(self) -> Dict[str, np.ndarray]:
        lo, hi = self.domain.segment_edges()
        e = self.domain.slab_edges()
        return dict(wall_segment_z_lower=lo, wall_segment_z_upper=hi,
                    wall_segment_area=self.domain.segment_areas(), slab_z_lower=e[:-1],
                    slab_z_upper=e[1:], slab_volume=self.domain.slab_volumes(),
                    measuring_plane_heights=np.array(self.d["measuring_plane_heights"]))

    def _open_writer(self, path: str, stage: str, orifice_diameter: float, n_inserted: int) -> None:
        if not self.p["record"]:
            self.writer = None
            return
        self.writer = h5io.SampleWriter(
            path, stage=stage, n_segments=self.p["wall_segments"], n_slabs=len(self.domain.slab_edges()) - 1,
            geometry=self._geometry_attrs(orifice_diameter), geometry_arrays=self._geometry_arrays(),
            provenance=self._provenance(stage, dict(n_inserted=n_inserted)))

    # ------------------------------------------------------------------ callbacks
    def _now(self) -> float:
        return O.time - self.t0

    def _abort(self, status: str, message: str) -> None:
        if self.status == "running":
            self.status, self.message = status, message
            self.log(f"[tubeflow] ABORT {status}: {message}")
        O.pause()

    def _cb_crossings(self) -> None:
        res = self.tracker.check(self.d["measuring_plane_heights"], self.d["drop_depth"])
        w = self.writer
        m = self.d["particle_mass"]
        for (tc, bid, x, y, vx, vy, vz, rad) in res["orifice"]:
            if math.hypot(x, y) > self.hole_radius + self.p["leak_tolerance"] * rad:
                self._abort("leak", f"particle {bid} crossed the plate at r = {math.hypot(x, y):.4g} m, "
                                    f"outside the orifice (radius {0.5 * self.orifice_diameter:.4g} m)")
            self.crossing_times.append(tc - self.t0)
            if w is not None:
                w.add_row("orifice_crossings", step=O.iter, time=tc - self.t0, id=bid, x=x, y=y, z=0.0,
                          vx=vx, vy=vy, vz=vz, mass=m)
        if w is not None:
            for (tc, plane, bid, x, y, vx, vy, vz, direction, rad) in res["planes"]:
                w.add_row("plane_crossings", step=O.iter, time=tc - self.t0, plane=plane, id=bid, x=x, y=y,
                          r=math.hypot(x, y), vx=vx, vy=vy, vz=vz, direction=direction, radius=rad)
        self.last_z = res["z"]
        # conservation: inserted = present + discharged, and every discharged particle crossed
        n_present, n_removed = self.tracker.n_present, self.tracker.n_removed
        if n_present + n_removed != self.n_inserted or n_removed > len(self.tracker.crossed):
            self._abort("conservation_violated",
                        f"inserted {self.n_inserted} != present {n_present} + discharged {n_removed} "
                        f"(crossings {len(self.tracker.crossed)})")

    def _cb_sample(self) -> None:
        pos, vel = self.tracker.read_full()
        radii = self.tracker.radii
        ws = self.wall_sampler.sample()
        ke = sampling.kinetic_energy()
        ov_pp = sampling.max_overlap_pp_over_d()
        ov_pw = ws["max_overlap_pw"] / self.p["particle_diameter"]
        n_out = sampling.count_outside(pos, radii, self.domain, self.p["leak_tolerance"], 10 * self.p["particle_diameter"])
        self.max_overlap_seen = max(self.max_overlap_seen, ov_pp, ov_pw)
        self.n_samples += 1
        if self.writer is not None:
            t = self._now()
            self.writer.add_row("wall_samples", step=O.iter, time=t, normal_force=ws["normal_force"],
                                shear_force=ws["shear_force"], contact_count=ws["contact_count"],
                                contact_area=ws["contact_area"], plate_force=ws["plate_force"],
                                funnel_normal_force=ws["funnel_normal_force"])
            sl = sampling.slab_sample(pos[:, 2], vel[:, 2], radii, self.domain.slab_edges())
            self.writer.add_row("slab_samples", step=O.iter, time=t, **sl)
            self.writer.add_row("system_samples", step=O.iter, time=t, n_present=self.tracker.n_present,
                                n_discharged=self.tracker.n_removed, kinetic_energy=ke, max_overlap_pp=ov_pp,
                                max_overlap_pw=ov_pw, n_outside=n_out)
            self.writer.flush()
        # guards
        if not math.isfinite(ke) or ke > self.ke_limit:
            self._abort("unstable_energy", f"kinetic energy {ke:.4g} J exceeds {self.ke_limit:.4g} J "
                                           f"(energy_blowup_factor * N m g H)")
        elif max(ov_pp, ov_pw) > self.p["max_overlap_fraction"]:
            self._abort("unstable_overlap", f"overlap {max(ov_pp, ov_pw):.4g} d exceeds max_overlap_fraction="
                                            f"{self.p['max_overlap_fraction']} (particle-particle {ov_pp:.3g} d, "
                                            f"particle-wall {ov_pw:.3g} d)")
        elif n_out:
            self._abort("leak", f"{n_out} particle centre(s) beyond the walls")
        elif (n_yade := sampling.count_spheres()) != self.tracker.n_present:
            self._abort("conservation_violated", f"YADE holds {n_yade} spheres, the tracker "
                                                 f"{self.tracker.n_present}")

    def _cb_snapshot(self) -> None:
        if self.writer is None:
            return
        pos, vel = self.tracker.read_full()
        start = self.snapshot_rows
        n = len(pos)
        self.writer.add_rows("snapshots", id=self.tracker.ids, x=pos[:, 0], y=pos[:, 1], z=pos[:, 2],
                             vx=vel[:, 0], vy=vel[:, 1], vz=vel[:, 2], radius=self.tracker.radii)
        self.writer.add_row("snapshot_index", step=O.iter, time=self._now(), start=start, count=n)
        self.snapshot_rows += n
        self.writer.flush()

    def _cb_settle_rule(self) -> None:
        ke = sampling.kinetic_energy()
        n = max(1, self.tracker.n_present)
        self.settle_ratio = ke / (n * self.d["particle_mass"] * GRAVITY * self.p["particle_diameter"])
        # intermediate rounds only wait for the lattice to collapse (100x looser), the last settles fully
        threshold = self.p["settle_kinetic_energy"] * (1.0 if self.final_round else 100.0)
        if O.time - self.round_t0 >= 0.02 and self.settle_ratio < threshold:
            self.stop_reason = "settled"
            O.pause()
        elif O.time - self.round_t0 >= self.p["settle_time_max"]:
            self.stop_reason = "settle_time_max"
            O.pause()

    def _cb_stop_rule(self) -> None:
        t = self._now()
        p = self.p
        if t >= p["discharge_time_max"] - 0.5 * self.dt:
            self.stop_reason = "time_limit"
        elif self.funnel_at_open >= 50 and np.count_nonzero(self.last_z > p["tube_length"]) < \
                p["funnel_low_fraction"] * self.funnel_at_open:
            self.stop_reason = "funnel_low"
        last = self.crossing_times[-1] if self.crossing_times else 0.0
        if not self.stop_reason and t - last > p["clog_time"]:
            self.status, self.stop_reason = "clogged", "clogged"
            self.message = f"no particle crossed the orifice for {t - last:.3g} s (clog_time={p['clog_time']} s)"
        if not self.stop_reason and p["target_ci95_fraction"] > 0 and t >= p["min_discharge_time"] \
                and len(self.crossing_times) >= 60:
            est = self._flow_rate(t)
            if est is not None and est["mass_flow_rate"] > 0 and \
                    est["mass_flow_rate_ci95"] <= p["target_ci95_fraction"] * est["mass_flow_rate"]:
                self.stop_reason = "ci_target"
        if self.stop_reason:
            O.pause()
        elif t >= self.next_progress:
            self.next_progress += 0.1
            self.log(f"[tubeflow]   t = {t:.2f} s: {len(self.crossing_times)} crossings, "
                     f"{self.tracker.n_present} present")

    def _cb_checkpoint(self) -> None:
        if O.iter > self.iter0:
            self.checkpoint_due = True   # written by the main loop between steps
            O.pause()

    # ------------------------------------------------------------------ stage: fill
    def fill(self) -> Dict:
        """Lattice insertion into the plugged domain, settle, save the filled state."""
        fill_dir = os.path.join(self.out, "fill")
        os.makedirs(fill_dir, exist_ok=True)
        wall_t0 = time.time()
        self._build_empty()
        rng = np.random.RandomState(self.p["seed"])
        self.t0 = 0.0
        self.orifice_diameter = float("nan")
        self.tracker = ParticleTracker([])
        self.crossing_times = []
        self.max_overlap_seen, self.n_samples, self.snapshot_rows = 0.0, 0, 0
        self.wall_sampler = sampling.WallSampler(self.walls)
        self.wall_sampler.set_bottom(self.walls["plug"])
        n_rounds_done = 0
        # insertion rounds: insert at every free lattice point, let the lattice collapse
        # (kinetic energy 100x above the settle criterion), top up; then settle once, fully.
        for rnd in range(self.p["fill_rounds"]):
            existing = self.tracker.read_full()[0] if rnd else None
            pts = lattice_points(self.domain, self.p["particle_diameter"], self.d["fill_top"],
                                 self.p["lattice_spacing_factor"], self.p["lattice_jitter"],
                                 self.p["facets_per_circle"], self.p["funnel_wall_angle"], rng, existing)
            if rnd and len(pts) < 0.01 * self.n_inserted:
                break
            self._insert(pts)
            ids = [b.id for b in O.bodies if b.dynamic]
            self.tracker = ParticleTracker(ids)
            self.n_inserted = len(ids)
            if rnd == 0:
                self._open_writer(os.path.join(fill_dir, "samples.h5"), "fill", float("nan"), self.n_inserted)
            # the fill starts with the free fall of a whole lattice: a looser energy bound
            self.ke_limit = 10 * self.p["energy_blowup_factor"] * self.n_inserted * self.d["particle_mass"] * \
                GRAVITY * self.d["domain_top"]
            self.log(f"[tubeflow] fill round {rnd + 1}: inserted {len(pts)} (total {self.n_inserted})")
            self._settle(final=False)
            n_rounds_done += 1
            if self.status != "running":
                break
        if self.status == "running":
            self._settle(final=True)
            if self.status == "running" and self.stop_reason != "settled":
                self.status = "not_settled"
                self.message = (f"kinetic energy ratio {self.settle_ratio:.3g} still above settle_kinetic_energy="
                                f"{self.p['settle_kinetic_energy']} after settle_time_max={self.p['settle_time_max']} s")
        # final static sample and snapshot of the settled bed
        self.ke_limit = self.p["energy_blowup_factor"] * self.n_inserted * self.d["particle_mass"] * GRAVITY * \
            self.d["domain_top"]
        O.engines = O.engines[:4]
        O.run(1, True)
        if self.status == "running":
            self._cb_sample()
            self._cb_snapshot()
        status = "ok" if self.status == "running" else self.status
        bed_top = float(np.max(self.tracker.read_z())) if self.tracker.n_present else 0.0
        summary = dict(stage="fill", status=status, message=self.message, n_inserted=self.n_inserted,
                       n_present=self.tracker.n_present, fill_rounds=n_rounds_done, t_simulated=O.time,
                       steps=O.iter, dt=self.dt, dt_limits={k: self.dtinfo[k] for k in ("dt_rayleigh", "dt_hertz", "dt_travel")},
                       dt_limiting=self.dtinfo["dt_limiting"], wall_seconds=time.time() - wall_t0,
                       bed_top=bed_top, fill_top=self.d["fill_top"], fill_hash=self.fill_hash,
                       max_overlap_fraction=self.max_overlap_seen, settle_kinetic_energy_ratio=self.settle_ratio,
                       particle_steps_per_second=self.n_inserted * O.iter / max(1e-9, time.time() - wall_t0))
        if self.writer is not None:
            self.writer.close(dict(status=status, stop_reason=self.stop_reason, wall_seconds=summary["wall_seconds"],
                                   n_inserted=self.n_inserted))
        if status == "ok":
            state = os.path.join(fill_dir, "filled.yade.gz")
            O.save(state + ".tmp.yade.gz")
            os.replace(state + ".tmp.yade.gz", state)
            write_json(os.path.join(fill_dir, "fill_meta.json"), dict(
                walls=self.walls, n_inserted=self.n_inserted, fill_hash=self.fill_hash, t_fill=O.time,
                steps=O.iter, materials=[self.mat_p, self.mat_w], parameters=self.p))
        write_json(os.path.join(fill_dir, "summary.json"), summary)
        self.log(f"[tubeflow] fill {status}: {self.n_inserted} particles, bed top {bed_top:.4g} m "
                 f"(target {self.d['fill_top']:.4g} m), {O.iter} steps, {summary['wall_seconds']:.1f} s")
        return summary

    def _settle(self, final: bool) -> None:
        """Run with settle damping until the kinetic-energy criterion (or settle_time_max)."""
        self.final_round = final
        self._engines(self.p["settle_damping"], [
            PyRunner(command="tf_sample()", iterPeriod=self.steps(self.p["sample_interval"]), label="sampler"),
            PyRunner(command="tf_settle_rule()", iterPeriod=self.steps(0.005), label="settle_rule"),
        ])
        self.round_t0 = O.time
        self.stop_reason = ""
        self._run_until_paused()
        self.log(f"[tubeflow]   {'settle' if final else 'collapse'}: {self.stop_reason} after "
                 f"{O.time - self.round_t0:.3f} s, kinetic energy ratio {self.settle_ratio:.2e}")

    def _run_until_paused(self, max_steps: int = 10 ** 9) -> None:
        """Run until a callback pauses the simulation (stop rule, settle rule or guard)."""
        O.run(max_steps, True)

    # ------------------------------------------------------------------ stage: discharge
    def load_filled(self, fill_dir: str) -> Dict:
        meta_path = os.path.join(fill_dir, "fill_meta.json")
        state = os.path.join(fill_dir, "filled.yade.gz")
        if not (os.path.exists(meta_path) and os.path.exists(state)):
            raise FileNotFoundError(f"no filled state in {fill_dir!r} (need filled.yade.gz and fill_meta.json); "
                                    f"run the fill stage first")
        with open(meta_path) as fh:
            meta = json.load(fh)
        if meta["fill_hash"] != self.fill_hash:
            changed = sorted(k for k, v in meta["parameters"].items()
                             if P.SPEC_BY_NAME.get(k) and P.SPEC_BY_NAME[k].fill and self.p.get(k) != v)
            raise P.ParameterError(f"the filled state in {fill_dir!r} was made with different fill parameters "
                                   f"({', '.join(changed)}); refill or use the same values")
        O.reset()
        O.load(state)
        self.walls = meta["walls"]
        self.mat_p, self.mat_w = meta["materials"]
        self.n_inserted = meta["n_inserted"]
        O.dt = self.dt
        return meta

    def discharge(self, fill_dir: str, orifice_diameter: float) -> Dict:
        """Open ``orifice_diameter`` on the filled state and discharge until the stopping rule."""
        run_dir = os.path.join(self.out, orifice_run_name(orifice_diameter))
        os.makedirs(run_dir, exist_ok=True)
        wall_t0 = time.time()
        cpu_t0 = time.process_time()
        self.load_filled(fill_dir)
        self.status, self.stop_reason, self.message = "running", "", ""
        self.orifice_diameter = orifice_diameter
        self.hole_radius = geometry.orifice_hole(orifice_diameter, self.p["facets_per_circle"])[1]
        geometry.open_orifice(self.walls, self.domain, orifice_diameter, self.p["facets_per_circle"], self.mat_w)
        self.t0 = O.time
        self.iter0 = O.iter
        ids = [b.id for b in O.bodies if b.dynamic]
        if len(ids) != self.n_inserted:
            raise SceneAbort("conservation_violated", f"filled state holds {len(ids)} particles, meta says {self.n_inserted}")
        self.tracker = ParticleTracker(ids)
        self.last_z = self.tracker.z_prev
        self.funnel_at_open = int(np.count_nonzero(self.last_z > self.p["tube_length"]))
        self.crossing_times: List[float] = []
        self.next_progress = 0.1
        self.max_overlap_seen, self.n_samples, self.snapshot_rows = 0.0, 0, 0
        self.wall_seconds_before = 0.0
        self.run_dir = run_dir
        self._open_writer(os.path.join(run_dir, "samples.h5"), "discharge", orifice_diameter, self.n_inserted)
        self._discharge_engines()
        self.log(f"[tubeflow] discharge D_o = {orifice_diameter * 1e3:.3f} mm: {self.n_inserted} particles, "
                 f"dt = {self.dt:.3g} s ({self.dtinfo['dt_limiting']}), crossing check every {self.crossing_period} steps")
        return self._discharge_loop(run_dir, wall_t0, cpu_t0)

    def resume(self, fill_dir: str, orifice_diameter: float) -> Dict:
        """Continue a killed discharge from its last checkpoint, appending to the same samples.h5
        (every table is cut back to its length at the checkpoint: no gaps, no duplicates)."""
        run_dir = os.path.join(self.out, orifice_run_name(orifice_diameter))
        ck_path = os.path.join(run_dir, "checkpoint.json")
        if not os.path.exists(ck_path):
            raise FileNotFoundError(f"no checkpoint in {run_dir!r} (checkpoint.json); cannot resume")
        wall_t0 = time.time()
        cpu_t0 = time.process_time()
        with open(ck_path) as fh:
            ck = json.load(fh)
        meta = self.load_filled(fill_dir)       # checks the fill parameters
        O.reset()
        O.load(os.path.join(run_dir, ck["state_file"]))
        O.dt = self.dt
        self.walls = ck["walls"]
        self.mat_p, self.mat_w = meta["materials"]
        self.n_inserted = meta["n_inserted"]
        self.status, self.stop_reason, self.message = "running", "", ""
        self.orifice_diameter = ck["orifice_diameter"]
        self.hole_radius = geometry.orifice_hole(self.orifice_diameter, self.p["facets_per_circle"])[1]
        self.t0, self.iter0 = ck["t0"], ck["iter0"]
        self.tracker = ParticleTracker.from_state_dict(ck["tracker"])
        self.last_z = self.tracker.z_prev
        self.funnel_at_open = ck["funnel_at_open"]
        self.crossing_times = ck["crossing_times"]
        self.next_progress = ck["next_progress"]
        self.max_overlap_seen, self.n_samples, self.snapshot_rows = ck["max_overlap_seen"], ck["n_samples"], ck["snapshot_rows"]
        self.wall_seconds_before = ck["wall_seconds"]
        self.run_dir = run_dir
        self.writer = h5io.SampleWriter.open_for_resume(os.path.join(run_dir, "samples.h5"), ck["table_lengths"])
        self._discharge_engines(ck["runner_iter_last"])
        self.log(f"[tubeflow] resume D_o = {self.orifice_diameter * 1e3:.3f} mm at t = {self._now():.4f} s "
                 f"(step {O.iter - self.iter0})")
        return self._discharge_loop(run_dir, wall_t0, cpu_t0)

    def _discharge_engines(self, iter_last: Optional[Dict[str, int]] = None) -> None:
        self.ke_limit = self.p["energy_blowup_factor"] * self.n_inserted * self.d["particle_mass"] * GRAVITY * \
            (self.d["domain_top"] + self.d["drop_depth"])
        self.wall_sampler = sampling.WallSampler(self.walls)
        self.wall_sampler.set_bottom(self.walls["plate"])
        runners = [
            PyRunner(command="tf_crossings()", iterPeriod=self.crossing_period, label="crossings"),
            PyRunner(command="tf_sample()", iterPeriod=self.steps(self.p["sample_interval"]), label="sampler"),
            PyRunner(command="tf_stop_rule()", iterPeriod=self.steps(self.p["stop_check_interval"]), label="stop_rule"),
        ]
        if self.p["snapshot_interval"] > 0:
            runners.append(PyRunner(command="tf_snapshot()", iterPeriod=self.steps(self.p["snapshot_interval"]),
                                    label="snapshots"))
        if self.p["checkpoint_interval"] > 0 and self.writer is not None:
            runners.append(PyRunner(command="tf_checkpoint()", iterPeriod=self.steps(self.p["checkpoint_interval"]),
                                    label="checkpointer"))
        if not self.p["record"]:
            runners = runners[:1] + runners[2:3]      # crossings + stop rule only: the bare cost
        for r in runners:
            if iter_last and r.label in iter_last:
                # a fresh PeriodicEngine re-bases iterLast on its first call; firstIterRun keeps
                # the resumed run on the uninterrupted run's sampling grid
                r.iterLast = iter_last[r.label]
                r.firstIterRun = iter_last[r.label] + r.iterPeriod
        self._engines(0.0, runners)
        O.timingEnabled = bool(self.p["engine_timing"])
        self.checkpoint_due = False

    def _discharge_loop(self, run_dir: str, wall_t0: float, cpu_t0: float) -> Dict:
        """Run to discharge_time_max unless a callback pauses earlier; checkpoints are written
        here, between two steps, so a resumed run continues from a consistent state."""
        end_iter = self.iter0 + self.steps(self.p["discharge_time_max"])
        while O.iter < end_iter:
            O.run(end_iter - O.iter, True)
            if self.checkpoint_due and self.status == "running" and not self.stop_reason:
                self.checkpoint_due = False
                self.save_checkpoint(wall_t0)
                continue
            break
        if not self.stop_reason and self.status == "running":
            self.stop_reason = "time_limit"
        return self._finish_discharge(run_dir, wall_t0, cpu_t0)

    def _flow_rate(self, t_end: float) -> Optional[Dict]:
        from .flowrate import steady_flow_rate
        try:
            return steady_flow_rate(self.crossing_times, self.d["particle_mass"], t_start=0.0, t_end=t_end)
        except ValueError:
            return None

    def _finish_discharge(self, run_dir: str, wall_t0: float, cpu_t0: float) -> Dict:
        t_sim = self._now()
        steps = O.iter - self.iter0
        wall = self.wall_seconds_before + time.time() - wall_t0
        if self.status == "running":
            self.status = "ok"
        est = self._flow_rate(t_sim) if self.status == "ok" else None
        if self.status == "ok" and est is None:
            self.status, self.message = "clogged", f"only {len(self.crossing_times)} crossings: no steady flow"
        summary = dict(
            stage="discharge", status=self.status, stop_reason=self.stop_reason, message=self.message,
            orifice_diameter=self.orifice_diameter, tube_diameter=self.p["tube_diameter"],
            particle_diameter=self.p["particle_diameter"], n_inserted=self.n_inserted,
            n_discharged=self.tracker.n_removed, n_remaining=self.tracker.n_present,
            n_orifice_crossings=len(self.crossing_times), dt=self.dt,
            dt_limits={k: self.dtinfo[k] for k in ("dt_rayleigh", "dt_hertz", "dt_travel")},
            dt_limiting=self.dtinfo["dt_limiting"], steps=steps, t_simulated=t_sim, wall_seconds=wall,
            cpu_seconds=time.process_time() - cpu_t0,
            cpu_seconds_per_simulated_second=(time.process_time() - cpu_t0) / max(t_sim, 1e-12),
            particle_steps_per_second=0.5 * (self.n_inserted + self.tracker.n_present) * steps / max(wall, 1e-9),
            max_overlap_fraction=self.max_overlap_seen, threads=int(O.numThreads), seed=self.p["seed"],
            mass_flow_rate=est["mass_flow_rate"] if est else None,
            mass_flow_rate_ci95=est["mass_flow_rate_ci95"] if est else None,
            steady_window=est["steady_window"] if est else None,
            n_crossings_in_window=est["n_crossings_in_window"] if est else None,
            fill_hash=self.fill_hash, parameters=self.p)
        if self.p["engine_timing"]:
            summary["engine_seconds"] = {(e.label or type(e).__name__): e.execTime * 1e-9 for e in O.engines}
        if self.writer is not None:
            self.writer.close(dict(status=self.status, stop_reason=self.stop_reason, wall_seconds=wall))
        write_json(os.path.join(run_dir, "summary.json"), summary)
        rate = f"{summary['mass_flow_rate'] * 1e3:.4g} ± {summary['mass_flow_rate_ci95'] * 1e3:.2g} g/s" if est else "-"
        self.log(f"[tubeflow] D_o = {self.orifice_diameter * 1e3:.3f} mm {self.status} ({self.stop_reason}): "
                 f"W = {rate}, discharged {self.tracker.n_removed}, t = {t_sim:.3f} s, {steps} steps, "
                 f"{wall:.1f} s wall, {summary['particle_steps_per_second']:.3g} particle-steps/s")
        return summary

    # ------------------------------------------------------------------ checkpoints
    def save_checkpoint(self, wall_t0: float) -> None:
        """State + tracker + table lengths, each written to a temporary name and renamed."""
        state = os.path.join(self.run_dir, "checkpoint.yade.gz")
        O.save(state + ".tmp.yade.gz")
        os.replace(state + ".tmp.yade.gz", state)
        h5io.checkpoint_row(self.writer, O.iter, self._now(), "checkpoint.yade.gz")
        write_json(os.path.join(self.run_dir, "checkpoint.json"), dict(
            step=O.iter, time=self._now(), t0=self.t0, iter0=self.iter0, state_file="checkpoint.yade.gz",
            tracker=self.tracker.state_dict(), crossing_times=self.crossing_times,
            snapshot_rows=self.snapshot_rows, n_samples=self.n_samples, max_overlap_seen=self.max_overlap_seen,
            next_progress=self.next_progress, table_lengths=self.writer.table_lengths(),
            funnel_at_open=self.funnel_at_open, walls=self.walls, orifice_diameter=self.orifice_diameter,
            runner_iter_last={e.label: e.iterLast for e in O.engines if isinstance(e, PyRunner)},
            wall_seconds=self.wall_seconds_before + time.time() - wall_t0))

    # ------------------------------------------------------------------ dry run
    def dry_run(self, sample_steps: int = 30) -> Dict:
        """Particle count, dt, steps and a CPU estimate from a short timed sample of a dense bed."""
        self._build_empty()
        rng = np.random.RandomState(self.p["seed"])
        # a touching simple-cubic lattice (6 contacts per particle, like a dense bed) for timing
        pts = lattice_points(self.domain, self.p["particle_diameter"], self.d["fill_top"], 0.999, 0.0,
                             self.p["facets_per_circle"], self.p["funnel_wall_angle"], rng)
        volume = self.domain.volume(self.d["fill_top"])
        v_particle = math.pi * self.p["particle_diameter"] ** 3 / 6
        n_est = int(0.6 * volume / v_particle)
        self._insert(pts)
        self._engines(0.0, [])
        O.run(3, True)  # collider initialisation
        t = time.time()
        O.run(sample_steps, True)
        elapsed = time.time() - t
        psps = len(pts) * sample_steps / max(elapsed, 1e-9)
        fill_steps = int(self.p["fill_rounds"] * 0.15 / self.dt)
        discharge_steps = int(self.p["discharge_time_max"] / self.dt)
        total = fill_steps + len(self.p["orifice_diameters"]) * discharge_steps
        cpu_h = n_est * total / psps / 3600.0
        return dict(n_particles_estimate=n_est, n_timing_particles=len(pts), dt=self.dt,
                    dt_limits={k: self.dtinfo[k] for k in ("dt_rayleigh", "dt_hertz", "dt_travel")},
                    dt_limiting=self.dtinfo["dt_limiting"], fill_steps_estimate=fill_steps,
                    discharge_steps_per_orifice=discharge_steps, n_orifices=len(self.p["orifice_diameters"]),
                    total_steps_estimate=total, particle_steps_per_second=psps,
                    cpu_hours_estimate=cpu_h, threads=int(O.numThreads),
                    note="fill assumed 0.15 s per insertion round; discharge runs to discharge_time_max")

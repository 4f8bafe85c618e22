"""The tube discharge scene's stages: fill once, discharge per orifice, resume, dry run.

Runs inside YADE.

Built on :class:`tubeflow.scenes.scenecore.SceneCore` (engines, callbacks, guards, writer, checkpoints,
summaries) and :class:`tubeflow.scenes.geometry.TubeGeometry` (facets, volumes, areas). Stages, each an
explicit method: :meth:`TubeScene.fill` (lattice insertion rounds, settle on a kinetic-energy
criterion, save the filled state) and :meth:`TubeScene.discharge` (load the filled state, open
the orifice, run until the stopping rule; :meth:`TubeScene.resume` continues a killed one).

Callbacks (labelled PyRunners): ``crossings`` (orifice/plane crossings, removal or re-insertion,
conservation), ``sampler`` (walls, slabs, rings, invariants and guards), ``snapshots``,
``stop_rule``, ``checkpointer``; in the fill ``sampler`` and ``settle_rule``. A callback that
finds a violated invariant records the status and pauses; no result is written for such a run.

Feed (``feed``): ``batch`` — the reservoir empties, as in the thesis; ``recirculate`` — every
particle that reaches ``drop_depth`` below the plate is moved back to a free position on a layer
just above the bed's top at opening (:class:`tubeflow.scenes.feed.RecirculatingFeed`), so the inventory
and the free surface stay constant. The conservation invariant, checked at every crossing check:

    n_inserted = (n_present - n_pending) + n_discharged - n_reinserted

(n_pending: discharged particles still waiting below the plate for a free position; batch feed:
n_pending = n_reinserted = 0), and every discharged particle crossed the orifice.
"""
from __future__ import annotations

import math
import os
import time
from typing import Dict, List, Optional

import numpy as np
from yade import O
from yade.utils import sphere

from tubeflow.core import coarse, params as P

from tubeflow.scenes import sampling
from tubeflow.scenes.feed import RecirculatingFeed
from tubeflow.core.flowrate import StoppingRule, steady_flow_rate, warmup_over
from tubeflow.scenes.geometry import TubeGeometry, orifice_hole
from tubeflow.core.runfiles import (CHECKPOINT_REQUEST, CorruptFileError, check_output_folder, orifice_run_name, read_json,
                       state_reserve_bytes, verify_state_file, write_json)
from tubeflow.scenes.scenecore import (GRAVITY, SceneAbort, SceneCore, Timer, pause_after_step, read_checkpoint, restart_hint,
                        verify_checkpoint)
from tubeflow.scenes.tracking import ParticleTracker

PARTICLE_COLOR = (0.85, 0.7, 0.3)
__all__ = ["TubeScene", "SceneAbort"]


class TubeScene(SceneCore):
    """One parameter set; :meth:`fill` once, then :meth:`discharge` for each orifice."""

    def __init__(self, p: Dict, out_dir: str, log=None):
        self.d = P.derived(p)
        inc = math.radians(p["tube_inclination"])
        super().__init__(p, out_dir, self.d["characteristic_fall_height"],
                         gravity=(0.0, -GRAVITY * math.sin(inc), -GRAVITY * math.cos(inc)), log=log)
        self.geometry = TubeGeometry(self.p, self.d)
        self.domain = self.geometry.domain
        self.fill_hash = P.fill_hash(p)
        self.ring_edges = coarse.ring_edges(self.d["tube_radius"], self.p.particle_diameter)
        L = self.p.tube_length
        self.ring_zone = (self.p.profile_zone_lower_fraction * L, self.p.profile_zone_upper_fraction * L)
        self.walls: Dict[str, object] = {}
        self.tracker = ParticleTracker([])
        self.feed: Optional[RecirculatingFeed] = None
        self.crossing_times: List[float] = []
        self.orifice_diameter = float("nan")
        self.hole_radius = 0.0
        self.t0, self.iter0, self.n_inserted = 0.0, 0, 0
        self.ke_limit = float("inf")
        self.final_round = True
        self.funnel_at_open = 0
        self.last_z = np.zeros(0)
        self.next_progress = 0.1
        self.checkpoint_due = False
        self.run_dir = out_dir
        self.material_changed: List[str] = []
        self.stopping_rule: Optional[StoppingRule] = None     # set per discharge (_discharge_engines)
        self.stop_check_time: Optional[float] = None          # the check that stopped the run (ci_target)
        self.stop_check_period: Optional[float] = None        # s between checks (whole steps)
        self.t_estimate_start: Optional[float] = 0.0     # None: still warming up (recirculating feed)
        self.slab_boundaries = self.domain.slab_edges()[:-1]   # lower edge of every slab
        self._reset_boundary_counts()

    def _reset_boundary_counts(self) -> None:
        """Cumulative crossings of each slab's lower boundary since the orifice opened."""
        self.boundary_down = np.zeros(self.slab_boundaries.size, dtype=np.int64)
        self.boundary_up = np.zeros(self.slab_boundaries.size, dtype=np.int64)

    # ------------------------------------------------------------------ periods (in steps)
    @property
    def crossing_period(self) -> int:
        v = self.dtinfo["characteristic_velocity"]
        return max(1, int(self.p.crossing_travel_fraction * self.p.particle_diameter / (v * self.dt)))

    def _now(self) -> float:
        return O.time - self.t0

    def _energy_limit(self, factor: float = 1.0, with_drop: bool = False) -> float:
        """energy_blowup_factor * N m g H (H: domain top, plus the drop below the plate in a discharge)."""
        height = self.d["domain_top"] + (self.d["drop_depth"] if with_drop else 0.0)
        return factor * self.p.energy_blowup_factor * self.n_inserted * self.particle_mass * GRAVITY * height

    # ------------------------------------------------------------------ output
    def _geometry_attrs(self, orifice_diameter: float) -> Dict:
        p, d = self.p, self.d
        return dict(tube_diameter=p.tube_diameter, tube_length=p.tube_length,
                    orifice_diameter=orifice_diameter, funnel_diameter=p.funnel_diameter,
                    funnel_height=d["funnel_height"], funnel_wall_angle=p.funnel_wall_angle,
                    tube_inclination=p.tube_inclination, particle_diameter=p.particle_diameter,
                    density=p.density, gravity_x=self.gravity[0], gravity_y=self.gravity[1],
                    gravity_z=self.gravity[2], ring_zone_z_lower=self.ring_zone[0],
                    ring_zone_z_upper=self.ring_zone[1], feed=p.feed,
                    polygon_sides=self.domain.polygon_sides)

    def _geometry_arrays(self) -> Dict[str, np.ndarray]:
        arrays = self.geometry.arrays()
        e = self.ring_edges
        arrays.update(measuring_plane_heights=np.array(self.d["measuring_plane_heights"]), ring_r_inner=e[:-1],
                      ring_r_outer=e[1:], ring_volume=coarse.ring_volumes(
                          e, self.ring_zone[1] - self.ring_zone[0], self.domain.polygon_sides, self.domain.tube_radius))
        return arrays

    def _open_writer(self, path: str, stage: str, orifice_diameter: float) -> None:
        self.open_writer(path, stage, self._geometry_attrs(orifice_diameter), self._geometry_arrays(),
                         self.fill_hash, dict(n_inserted=self.n_inserted), n_segments=self.p.wall_segments,
                         n_slabs=len(self.domain.slab_edges()) - 1, n_rings=len(self.ring_edges) - 1)

    # ------------------------------------------------------------------ callbacks
    def _cb_crossings(self) -> None:
        recirculate = self.feed is not None
        res = self.tracker.check(self.d["measuring_plane_heights"], self.d["drop_depth"], remove=not recirculate,
                                 boundaries=self.slab_boundaries if self.p.record else None)
        if "boundary_down" in res:
            self.boundary_down += res["boundary_down"]
            self.boundary_up += res["boundary_up"]
        w = self.writer
        m = self.particle_mass
        for (tc, bid, x, y, vx, vy, vz, rad) in res["orifice"]:
            if math.hypot(x, y) > self.hole_radius + self.p.leak_tolerance * rad:
                self.abort("leak", f"particle {bid} crossed the plate at r = {math.hypot(x, y):.4g} m, "
                                   f"outside the orifice (radius {0.5 * self.orifice_diameter:.4g} m)")
            self.crossing_times.append(tc - self.t0)
            if w is not None:
                w.add_row("orifice_crossings", step=O.iter, time=tc - self.t0, id=bid, x=x, y=y, z=0.0,
                          vx=vx, vy=vy, vz=vz, mass=m)
        if w is not None:
            for (tc, plane, bid, x, y, vx, vy, vz, direction, rad) in res["planes"]:
                w.add_row("plane_crossings", step=O.iter, time=tc - self.t0, plane=plane, id=bid, x=x, y=y,
                          r=math.hypot(x, y), vx=vx, vy=vy, vz=vz, direction=direction, radius=rad)
        if recirculate:
            self.feed.handle_below(res["below"], res["z"], self._now(), w)
        if self.t_estimate_start is None and warmup_over(
                self._now(), self.feed.n_discharged if recirculate else 0, self.n_inserted, self.p.warmup_time,
                self.p.warmup_turnovers, recirculate):
            self.t_estimate_start = self._now()
            self.say(f"  warm-up done at t = {self.t_estimate_start:.3f} s ({self.p.warmup_turnovers:g} turnover(s) "
                     f"of the inventory, at least {self.p.warmup_time:g} s): the flow rate is measured from here")
        self.last_z = res["z"]
        self._check_conservation()

    def _check_conservation(self) -> None:
        """inserted = (present - pending) + discharged - re-inserted; discharged <= crossings."""
        tr = self.tracker
        pending = self.feed.n_pending if self.feed else 0
        reinserted = self.feed.n_reinserted if self.feed else 0
        discharged = tr.n_removed + (self.feed.n_discharged if self.feed else 0)
        if tr.n_present - pending + discharged - reinserted != self.n_inserted or \
                discharged > tr.n_orifice_crossings:
            self.abort("conservation_violated",
                       f"inserted {self.n_inserted} != present {tr.n_present} - pending {pending} + discharged "
                       f"{discharged} - re-inserted {reinserted} (orifice crossings {tr.n_orifice_crossings})")

    def _cb_sample(self) -> None:
        pos, vel = self.tracker.read_full()
        radii = self.tracker.radii
        ws = self.wall_sampler.sample()
        ke = self.read_kinetic_energy()
        ov_pp = self.read_overlaps_pp()
        ov_pw = ws["max_overlap_pw"] / self.p.particle_diameter
        n_out = self.geometry.count_outside(pos, radii)
        self.n_samples += 1
        if self.writer is not None and self.check_space(os.path.dirname(self.writer.path), self.n_inserted):
            t = self._now()
            self.writer.add_row("wall_samples", step=O.iter, time=t, normal_force=ws["normal_force"],
                                shear_force=ws["shear_force"], contact_count=ws["contact_count"],
                                contact_area=ws["contact_area"], plate_force=ws["plate_force"],
                                funnel_normal_force=ws["funnel_normal_force"])
            sl = sampling.slab_sample(pos[:, 2], vel[:, 2], radii, self.domain.slab_edges(),
                                      r=np.hypot(pos[:, 0], pos[:, 1]), centreline_radius=self.p.particle_diameter)
            self.writer.add_row("slab_samples", step=O.iter, time=t, down_crossings=self.boundary_down.copy(),
                                up_crossings=self.boundary_up.copy(), **sl)
            rs = coarse.ring_sample(pos, vel, radii, self.ring_edges, *self.ring_zone)
            self.writer.add_row("ring_samples", step=O.iter, time=t, **rs)
            self.writer.add_row("system_samples", step=O.iter, time=t, n_present=self.tracker.n_present,
                                n_discharged=self.n_discharged, kinetic_energy=ke, max_overlap_pp=ov_pp,
                                max_overlap_pw=ov_pw, n_outside=n_out)
            self.writer.flush()
        self.check_guards(ke, self.ke_limit, ov_pp, ov_pw, n_out,
                          counted=(sampling.count_spheres(), self.tracker.n_present))

    @property
    def n_discharged(self) -> int:
        return self.tracker.n_removed + (self.feed.n_discharged if self.feed else 0)

    def _cb_snapshot(self) -> None:
        self.write_snapshot(self.tracker, self._now())

    def _cb_settle_rule(self) -> None:
        ratio = self.kinetic_energy_ratio(self.read_kinetic_energy(), self.tracker.n_present)
        # intermediate rounds only wait for the lattice to collapse (100x looser), the last settles fully
        if self.final_round:
            self.settle_rule(ratio, self.p.settle_kinetic_energy)
        else:
            self.settle_rule(ratio, 100.0 * self.p.settle_kinetic_energy, min_time=self.p.fill_collapse_time)

    def _cb_stop_rule(self) -> None:
        t = self._now()
        p = self.p
        if t >= p.discharge_time_max - 0.5 * self.dt:
            self.stop_reason = "time_limit"
        elif self.feed is None and self.funnel_at_open >= 50 and \
                np.count_nonzero(self.last_z > p.tube_length) < p.funnel_low_fraction * self.funnel_at_open:
            self.stop_reason = "funnel_low"
        if not self.stop_reason and self.feed is None and self._bed_exhausted():
            self.stop_reason = "emptied"
        last = self.crossing_times[-1] if self.crossing_times else 0.0
        if not self.stop_reason and t - last > p.clog_time:
            self.status, self.stop_reason = "clogged", "clogged"
            self.message = f"no particle crossed the orifice for {t - last:.3g} s (clog_time={p.clog_time} s)"
        if not self.stop_reason and self.stopping_rule.active and self.t_estimate_start is not None:
            # a stricter internal target + the target width reported: intervals stay honest
            # although the stop looks at the data (tubeflow.core.flowrate.StoppingRule)
            stop, _ = self.stopping_rule.check(self.crossing_times, self.particle_mass, self.t_estimate_start, t)
            if stop:
                self.stop_reason = "ci_target"
                self.stop_check_time = t         # the run ends a step later: the rule needs the check's time
        if self.stop_reason:
            pause_after_step()
        elif t >= self.next_progress:
            self.next_progress += 0.1
            self.say(f"  t = {t:.2f} s: {len(self.crossing_times)} crossings, {self.tracker.n_present} present")

    def _bed_exhausted(self) -> bool:
        """A batch bed has run out when what is left above the plate is lower than the orifice
        diameter (98th percentile of the heights): the dead zone on the plate, which cannot flow
        (not a clog)."""
        above = self.last_z[self.last_z > 0.0]
        return above.size == 0 or float(np.percentile(above, 98)) < self.orifice_diameter

    def _cb_checkpoint(self) -> None:
        if O.iter > self.iter0:
            self.checkpoint_due = True   # written by the main loop between steps
            pause_after_step()

    def _cb_checkpoint_request(self) -> None:
        """A checkpoint now when ``CHECKPOINT_REQUEST`` is in the run folder (drivers.thesis.carry asks
        before it packs a case for the next machine); the file is deleted once seen."""
        request = os.path.join(self.run_dir, CHECKPOINT_REQUEST)
        if O.iter > self.iter0 and not self.stop_reason and os.path.exists(request):   # not at the start: no state yet
            os.remove(request)
            self._cb_checkpoint()

    # ------------------------------------------------------------------ stage: fill
    def _insert(self, points: np.ndarray) -> List[int]:
        return list(O.bodies.append([sphere(tuple(pt), self.radius, material=self.mat_p, color=PARTICLE_COLOR)
                                     for pt in points]))

    def _build_empty(self) -> None:
        self.new_world(self.d["wall_young_modulus"])
        self.walls = self.geometry.build(self.mat_w)

    def fill(self) -> Dict:
        """Lattice insertion into the plugged domain, settle, save the filled state."""
        fill_dir = os.path.join(self.out, "fill")
        os.makedirs(fill_dir, exist_ok=True)
        check_output_folder(fill_dir)
        timer = Timer()
        self._build_empty()
        rng = np.random.RandomState(self.p.seed)
        self.wall_sampler = sampling.WallSampler(self.walls)
        self.wall_sampler.set_bottom(self.walls["plug"])
        n_rounds_done = 0
        # insertion rounds: insert at every free lattice point, let the lattice collapse
        # (kinetic energy 100x above the settle criterion), top up; then settle once, fully.
        for rnd in range(self.p.fill_rounds):
            existing = self.tracker.read_full()[0] if rnd else None
            pts = self.geometry.insertion_points(self.d["fill_top"], self.p.lattice_spacing_factor,
                                                 self.p.lattice_jitter, rng, existing)
            if rnd and len(pts) < 0.01 * self.n_inserted:
                break
            self._insert(pts)
            self.tracker = ParticleTracker([b.id for b in O.bodies if b.dynamic])
            self.n_inserted = self.tracker.n_present
            if rnd == 0:
                self._open_writer(os.path.join(fill_dir, "samples.h5"), "fill", float("nan"))
            # the fill starts with the free fall of a whole lattice: a looser energy bound
            self.ke_limit = self._energy_limit(10.0)
            self.say(f"fill round {rnd + 1}: inserted {len(pts)} (total {self.n_inserted})")
            self._settle(final=False)
            n_rounds_done += 1
            if self.status != "running":
                break
        if self.status == "running":
            self._settle(final=True)
            if self.status == "running" and self.stop_reason != "settled":
                self.status = "not_settled"
                self.message = (f"kinetic energy ratio {self.settle_ratio:.3g} still above settle_kinetic_energy="
                                f"{self.p.settle_kinetic_energy} after settle_time_max={self.p.settle_time_max} s")
        # final static sample and snapshot of the settled bed
        self.ke_limit = self._energy_limit()
        self.physics_only()
        O.run(1, True)
        if self.status == "running":
            self._cb_sample()
            self._cb_snapshot()
        status = "ok" if self.status == "running" else self.status
        bed_top = float(np.max(self.tracker.read_z())) if self.tracker.n_present else 0.0
        summary = dict(stage="fill", status=status, message=self.message, n_inserted=self.n_inserted,
                       n_present=self.tracker.n_present, fill_rounds=n_rounds_done, t_simulated=O.time,
                       steps=O.iter, dt=self.dt, dt_limits=self._dt_limits(),
                       dt_limiting=self.dtinfo["dt_limiting"], wall_seconds=timer.wall,
                       bed_top=bed_top, fill_top=self.d["fill_top"], fill_hash=self.fill_hash,
                       max_overlap_fraction=self.max_overlap_seen, settle_kinetic_energy_ratio=self.settle_ratio,
                       particle_steps_per_second=self.n_inserted * O.iter / max(1e-9, timer.wall))
        if status == "ok":
            state = os.path.join(fill_dir, "filled.yade.gz")
            fingerprint = self.save_state(state)
            write_json(os.path.join(fill_dir, "fill_meta.json"), dict(
                **fingerprint, walls=self.walls, n_inserted=self.n_inserted, fill_hash=self.fill_hash, t_fill=O.time,
                steps=O.iter, materials=[self.mat_p, self.mat_w], parameters=self.p.as_dict()))
        self.finish(os.path.join(fill_dir, "summary.json"), summary,
                    dict(status=status, stop_reason=self.stop_reason, wall_seconds=summary["wall_seconds"],
                         n_inserted=self.n_inserted))
        self.say(f"fill {status}: {self.n_inserted} particles, bed top {bed_top:.4g} m "
                 f"(target {self.d['fill_top']:.4g} m), {O.iter} steps, {summary['wall_seconds']:.1f} s")
        return summary

    def _dt_limits(self) -> Dict[str, float]:
        return {k: self.dtinfo[k] for k in ("dt_rayleigh", "dt_hertz", "dt_travel")}

    def _settle(self, final: bool) -> None:
        """Run with settle damping until the kinetic-energy criterion (or settle_time_max)."""
        self.final_round = final
        self.run_stage("settle" if final else "collapse", self.p.settle_damping, [
            self.runner("sampler", self._cb_sample, self.steps(self.p.sample_interval)),
            self.runner("settle_rule", self._cb_settle_rule, self.steps(0.005)),
        ])
        self.say(f"  {'settle' if final else 'collapse'}: {self.stop_reason} after "
                 f"{O.time - self.stage_t0:.3f} s, kinetic energy ratio {self.settle_ratio:.2e}")

    # ------------------------------------------------------------------ stage: discharge
    def load_filled(self, fill_dir: str) -> Dict:
        """Load the saved filled state (refusing one made with other fill parameters)."""
        meta_path = os.path.join(fill_dir, "fill_meta.json")
        state = os.path.join(fill_dir, "filled.yade.gz")
        if not (os.path.exists(meta_path) and os.path.exists(state)):
            raise FileNotFoundError(f"no filled state in {fill_dir!r} (need filled.yade.gz and fill_meta.json); "
                                    f"run the fill stage first")
        fix = f"fill again into {fill_dir} (--stage fill --overwrite) or use another --filled"
        meta = read_json(meta_path, fix=fix)
        verify_state_file(state, meta, fix)
        self.material_changed = []
        if meta["fill_hash"] != self.fill_hash:
            mine = self.p.as_dict()
            changed = sorted(k for k, v in meta["parameters"].items()
                             if P.SPEC_BY_NAME.get(k) and P.SPEC_BY_NAME[k].fill and mine.get(k) != v)
            missing = sorted(s.name for s in P.SPECS if s.fill and s.name not in meta["parameters"])
            reusable = self.p.reuse_fill_material and not missing and set(changed) <= set(P.MATERIAL_REUSABLE)
            if not reusable:
                hint = ("; with feed='recirculate', reuse_fill_material=True allows changing only "
                        + ", ".join(P.MATERIAL_REUSABLE)) if self.p.feed == "recirculate" else ""
                raise P.ParameterError(f"the filled state in {fill_dir!r} was made with different fill parameters "
                                       f"({', '.join(changed + missing)}); refill or use the same values{hint}")
            self.material_changed = changed
        self._load_state(state, fix)
        self.walls = meta["walls"]
        self.mat_p, self.mat_w = meta["materials"]
        self.n_inserted = meta["n_inserted"]
        O.dt = self.dt
        if self.material_changed:
            self._reassign_materials()
        return meta

    @staticmethod
    def _load_state(path: str, fix: str) -> None:
        """``O.load`` a checked state; YADE's own read error (e.g. "gzip error") is reported as
        a corrupt file, never a traceback."""
        O.reset()
        try:
            O.load(path)
        except RuntimeError as exc:
            raise CorruptFileError(f"{path} is corrupt: YADE cannot load it ({exc}); {fix}") from None

    def _reassign_materials(self) -> None:
        """A reused filled state gets this run's material properties; every contact is dropped
        (the collider re-creates them with the new contact physics at the next step)."""
        p = self.p
        for mid, young, mu in ((self.mat_p, p.young_modulus, p.friction_pp),
                               (self.mat_w, self.d["wall_young_modulus"], p.friction_pw)):
            mat = O.materials[mid]
            mat.young, mat.poisson, mat.frictionAngle = young, p.poisson_ratio, math.atan(mu)
        O.interactions.clear()
        self.say(f"reusing the filled state with other material parameters: {', '.join(self.material_changed)}")

    def _start_run(self, orifice_diameter: float) -> str:
        run_dir = os.path.join(self.out, orifice_run_name(orifice_diameter))
        self.status, self.stop_reason, self.message = "running", "", ""
        self.orifice_diameter = orifice_diameter
        self.hole_radius = orifice_hole(orifice_diameter, self.p.facets_per_circle)[1]
        self.run_dir = run_dir
        return run_dir

    def discharge(self, fill_dir: str, orifice_diameter: float) -> Dict:
        """Open ``orifice_diameter`` on the filled state and discharge until the stopping rule."""
        timer = Timer()
        run_dir = self._start_run(orifice_diameter)
        os.makedirs(run_dir, exist_ok=True)
        self.load_filled(fill_dir)
        check_output_folder(run_dir, state_reserve_bytes(self.n_inserted))
        self.geometry.open_orifice(self.walls, orifice_diameter, self.mat_w)
        self.t0 = O.time
        self.iter0 = O.iter
        ids = [b.id for b in O.bodies if b.dynamic]
        if len(ids) != self.n_inserted:
            raise SceneAbort("conservation_violated", f"filled state holds {len(ids)} particles, meta says {self.n_inserted}")
        self.tracker = ParticleTracker(ids)
        self.last_z = self.tracker.z_prev
        self.funnel_at_open = int(np.count_nonzero(self.last_z > self.p.tube_length))
        self.crossing_times = []
        self.next_progress = 0.1
        self.max_overlap_seen, self.n_samples, self.snapshot_rows = 0.0, 0, 0
        self.feed = RecirculatingFeed.at_opening(self, orifice_diameter) if self.p.feed == "recirculate" else None
        self.t_estimate_start = None if ((self.feed is not None and self.p.warmup_turnovers > 0)
                                         or self.p.warmup_time > 0) else 0.0
        self._reset_boundary_counts()
        self._open_writer(os.path.join(run_dir, "samples.h5"), "discharge", orifice_diameter)
        self._discharge_engines()
        feed = f", recirculating feed at z = {self.feed.z_insert:.4g} m" if self.feed else ""
        self.say(f"discharge D_o = {orifice_diameter * 1e3:.3f} mm: {self.n_inserted} particles, "
                 f"dt = {self.dt:.3g} s ({self.dtinfo['dt_limiting']}), crossing check every "
                 f"{self.crossing_period} steps{feed}")
        return self._discharge_loop(timer)

    def resume(self, fill_dir: str, orifice_diameter: float) -> Dict:
        """Continue a killed discharge from its last checkpoint, appending to the same samples.h5
        (every table is cut back to its length at the checkpoint: no gaps, no duplicates)."""
        from tubeflow.core import h5io
        run_dir = os.path.join(self.out, orifice_run_name(orifice_diameter))
        ck = read_checkpoint(run_dir)
        state = verify_checkpoint(run_dir, ck)          # every check before anything is written
        samples = os.path.join(run_dir, "samples.h5")
        h5io.check_for_resume(samples, ck["table_lengths"], restart_hint(run_dir))
        meta = self.load_filled(fill_dir)       # checks the fill parameters
        # room for the repaired sample file and the next checkpoint, before anything is changed
        check_output_folder(run_dir, os.path.getsize(samples) + state_reserve_bytes(meta["n_inserted"]))
        self._start_run(ck["orifice_diameter"])
        timer = Timer(ck["wall_seconds"], ck.get("cpu_seconds"))
        self._load_state(state, restart_hint(run_dir))
        O.dt = self.dt
        self.walls = ck["walls"]
        self.mat_p, self.mat_w = meta["materials"]
        self.n_inserted = meta["n_inserted"]
        self.t0, self.iter0 = ck["t0"], ck["iter0"]
        self.tracker = ParticleTracker.from_state_dict(ck["tracker"])
        self.last_z = self.tracker.z_prev
        self.funnel_at_open = ck["funnel_at_open"]
        self.crossing_times = ck["crossing_times"]
        self.next_progress = ck["next_progress"]
        self.max_overlap_seen, self.n_samples, self.snapshot_rows = ck["max_overlap_seen"], ck["n_samples"], ck["snapshot_rows"]
        self.feed = RecirculatingFeed.from_state_dict(self, ck["feed"]) if ck.get("feed") else None
        self.t_estimate_start = ck.get("t_estimate_start", 0.0)
        self._reset_boundary_counts()
        if ck.get("boundary_down") is not None:
            self.boundary_down[:] = ck["boundary_down"]
            self.boundary_up[:] = ck["boundary_up"]
        self.writer = h5io.SampleWriter.open_for_resume(samples, ck["table_lengths"], restart_hint(run_dir))
        self._discharge_engines(ck["runner_iter_last"])
        self.say(f"resume D_o = {self.orifice_diameter * 1e3:.3f} mm at t = {self._now():.4f} s "
                 f"(step {O.iter - self.iter0})")
        return self._discharge_loop(timer)

    def _discharge_engines(self, iter_last: Optional[Dict[str, int]] = None) -> None:
        self.stopping_rule = StoppingRule(self.p.target_ci95_fraction, min_time=self.p.min_discharge_time,
                                          min_window_crossings=int(math.ceil(self.p.min_window_turnovers * self.n_inserted)))
        self.ke_limit = self._energy_limit(with_drop=True)
        self.wall_sampler = sampling.WallSampler(self.walls)
        self.wall_sampler.set_bottom(self.walls["plate"])
        p = self.p
        runners = [self.runner("crossings", self._cb_crossings, self.crossing_period)]
        if p.record:
            runners.append(self.runner("sampler", self._cb_sample, self.steps(p.sample_interval)))
        runners.append(self.runner("stop_rule", self._cb_stop_rule, self.steps(p.stop_check_interval)))
        self.stop_check_period = self.steps(p.stop_check_interval) * self.dt
        if p.record and p.snapshot_interval > 0:
            runners.append(self.runner("snapshots", self._cb_snapshot, self.steps(p.snapshot_interval)))
        if p.record and p.checkpoint_interval > 0 and self.writer is not None:
            runners.append(self.runner("checkpointer", self._cb_checkpoint, self.steps(p.checkpoint_interval)))
            # looks for a file only (every 1 ms of simulated time), so the dynamics are untouched
            runners.append(self.runner("checkpoint_request", self._cb_checkpoint_request, self.steps(0.001)))
        self.restore_runner_grid(runners, iter_last)
        extra = self.vtk_recorders(os.path.join(self.run_dir, "vtk"), self.steps(p.vtk_interval)) \
            if p.vtk_interval > 0 else []
        self.set_engines(0.0, runners, extra)
        O.timingEnabled = bool(p.engine_timing)
        self.checkpoint_due = False

    def _discharge_loop(self, timer: Timer) -> Dict:
        """Run to discharge_time_max unless a callback pauses earlier; checkpoints are written
        here, between two steps, so a resumed run continues from a consistent state."""
        end_iter = self.iter0 + self.steps(self.p.discharge_time_max)
        while O.iter < end_iter:
            O.run(end_iter - O.iter, True)
            self.raise_state_error()
            if self.checkpoint_due and self.status == "running" and not self.stop_reason:
                self.checkpoint_due = False
                self._save_checkpoint(timer)
                continue
            break
        if not self.stop_reason and self.status == "running":
            self.stop_reason = "time_limit"
        return self._finish_discharge(timer)

    def _flow_rate(self, t_end: float) -> Optional[Dict]:
        if self.t_estimate_start is None:      # the run ended inside its warm-up
            return None
        try:
            return steady_flow_rate(self.crossing_times, self.particle_mass, t_start=self.t_estimate_start, t_end=t_end)
        except ValueError:
            return None

    def _finish_discharge(self, timer: Timer) -> Dict:
        t_sim = self._now()
        steps = O.iter - self.iter0
        wall = timer.wall
        if self.status == "running":
            self.status = "ok"
        est = self._flow_rate(t_sim) if self.status == "ok" else None
        if est is not None and self.stop_reason == "ci_target":
            est = self.stopping_rule.report(est, self.stopping_rule.first_time_check(
                self.stop_check_time, self.t_estimate_start, self.stop_check_period))
        if self.status == "ok" and est is None and self.t_estimate_start is None:
            self.status, self.message = "not_settled", (f"the run ended inside its warm-up ({self.p.warmup_turnovers:g} "
                                                         f"turnovers): raise discharge_time_max")
        elif self.status == "ok" and est is None:
            self.status, self.message = "clogged", f"only {len(self.crossing_times)} crossings: no steady flow"
        summary = dict(
            stage="discharge", status=self.status, stop_reason=self.stop_reason, message=self.message,
            orifice_diameter=self.orifice_diameter, tube_diameter=self.p.tube_diameter,
            particle_diameter=self.p.particle_diameter, n_inserted=self.n_inserted,
            n_discharged=self.n_discharged, n_remaining=self.tracker.n_present,
            n_orifice_crossings=len(self.crossing_times), dt=self.dt,
            dt_limits=self._dt_limits(), dt_limiting=self.dtinfo["dt_limiting"], steps=steps, t_simulated=t_sim,
            wall_seconds=wall, cpu_seconds=timer.cpu, cpu_seconds_complete=timer.cpu_complete,
            cpu_seconds_per_simulated_second=timer.cpu / max(t_sim, 1e-12),
            particle_steps_per_second=0.5 * (self.n_inserted + self.tracker.n_present) * steps / max(wall, 1e-9),
            max_overlap_fraction=self.max_overlap_seen, threads=int(O.numThreads), seed=self.p.seed,
            mass_flow_rate=est["mass_flow_rate"] if est else None,
            mass_flow_rate_ci95=est["mass_flow_rate_ci95"] if est else None,
            steady_window=est["steady_window"] if est else None,
            n_crossings_in_window=est["n_crossings_in_window"] if est else None,
            mass_flow_rate_dof=est["dof"] if est else None,
            mass_flow_rate_ci95_batch_means=est.get("mass_flow_rate_ci95_batch_means", est["mass_flow_rate_ci95"])
            if est else None,
            interval_chose_stop=est.get("stopping_rule", {}).get("interval_chose_stop") if est else None,
            stop_check_time=self.stop_check_time, stop_check_period=self.stop_check_period,
            flow_rate_correlation_time=est.get("correlation_time") if est else None,
            flow_rate_batches=est.get("n_batches") if est else None,
            feed=self.p.feed, estimate_start_time=self.t_estimate_start, fill_hash=self.fill_hash,
            parameters=self.p.as_dict(),
            reused_fill_material_changes=self.material_changed or None)
        if self.feed is not None:
            summary.update(self.feed.summary())
        if self.p.engine_timing:
            summary["engine_seconds"] = {(e.label or type(e).__name__): e.execTime * 1e-9 for e in O.engines}
        self.finish(os.path.join(self.run_dir, "summary.json"), summary,
                    dict(status=self.status, stop_reason=self.stop_reason, wall_seconds=wall,
                         estimate_start_time=self.t_estimate_start if self.t_estimate_start is not None else float("nan")))
        rate = f"{summary['mass_flow_rate'] * 1e3:.4g} ± {summary['mass_flow_rate_ci95'] * 1e3:.2g} g/s" if est else "-"
        self.say(f"D_o = {self.orifice_diameter * 1e3:.3f} mm {self.status} ({self.stop_reason}): "
                 f"W = {rate}, discharged {self.n_discharged}, t = {t_sim:.3f} s, {steps} steps, "
                 f"{wall:.1f} s wall, {summary['particle_steps_per_second']:.3g} particle-steps/s")
        return summary

    # ------------------------------------------------------------------ checkpoints
    def _save_checkpoint(self, timer: Timer) -> None:
        """State + tracker + feed + table lengths, as one consistent pair (SceneCore.write_checkpoint)."""
        self.write_checkpoint(self.run_dir, self._now(), dict(
            t0=self.t0, iter0=self.iter0, tracker=self.tracker.state_dict(), crossing_times=self.crossing_times,
            snapshot_rows=self.snapshot_rows, n_samples=self.n_samples, max_overlap_seen=self.max_overlap_seen,
            next_progress=self.next_progress, funnel_at_open=self.funnel_at_open, walls=self.walls,
            orifice_diameter=self.orifice_diameter, feed=self.feed.state_dict() if self.feed else None,
            t_estimate_start=self.t_estimate_start,
            boundary_down=self.boundary_down.tolist(), boundary_up=self.boundary_up.tolist(),
            wall_seconds=timer.wall, cpu_seconds=timer.cpu))

    # ------------------------------------------------------------------ dry run
    def dry_run(self, sample_steps: int = 30) -> Dict:
        """Particle count, dt, steps and a CPU estimate from a short timed sample of a dense bed."""
        self._build_empty()
        rng = np.random.RandomState(self.p.seed)
        # a touching simple-cubic lattice (6 contacts per particle, like a dense bed) for timing
        pts = self.geometry.insertion_points(self.d["fill_top"], 0.999, 0.0, rng)
        volume = self.domain.volume(self.d["fill_top"])
        v_particle = math.pi * self.p.particle_diameter ** 3 / 6
        n_est = int(0.6 * volume / v_particle)
        self._insert(pts)
        self.set_engines(0.0)
        O.run(3, True)  # collider initialisation
        t = time.time()
        O.run(sample_steps, True)
        elapsed = time.time() - t
        psps = len(pts) * sample_steps / max(elapsed, 1e-9)
        fill_steps = int(self.p.fill_rounds * 0.15 / self.dt)
        discharge_steps = int(self.p.discharge_time_max / self.dt)
        total = fill_steps + len(self.p.orifice_diameters) * discharge_steps
        cpu_h = n_est * total / psps / 3600.0
        return dict(n_particles_estimate=n_est, n_timing_particles=len(pts), dt=self.dt,
                    dt_limits=self._dt_limits(), dt_limiting=self.dtinfo["dt_limiting"],
                    fill_steps_estimate=fill_steps, discharge_steps_per_orifice=discharge_steps,
                    n_orifices=len(self.p.orifice_diameters), total_steps_estimate=total,
                    particle_steps_per_second=psps, cpu_hours_estimate=cpu_h, threads=int(O.numThreads),
                    note="fill assumed 0.15 s per insertion round; discharge runs to discharge_time_max")

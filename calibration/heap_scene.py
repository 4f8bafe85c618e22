"""Angle-of-repose heap: fill -> settle -> lift -> rest -> measure (runs inside YADE).

A cone (apex up, the thesis' Fig. 4.5) or a cylinder stands on a base plate; particles are
inserted on a jittered lattice inside it and settle at rest (``fill`` with top-up rounds,
then ``settle``, both with the fill's numerical damping like the discharge scene). The
container is then removed at once or lifted at ``lift_speed`` and removed once its rim
clears the heap (``lift``); the heap forms with physical contacts only (``rest``, Newton
damping ``heap_damping``, default 0) until its kinetic energy stays below the rest
criterion, or ``rest_time_max`` passes (status ``not_settled``: no angle is reported).
``measure`` fits the free surface (:mod:`calibration.slope`).

Contacts are the discharge scene's (:mod:`tubeflow.scenes.materials`: Hertz-Mindlin, separate p-p and
p-w friction and restitution); the plate and the container use the wall material. The
default ``rough`` base covers the plate with a jittered hexagonal layer of fixed particles of
the particle material (spheres with almost no rolling resistance roll away on a smooth plate
like ball bearings and the heap spreads to a monolayer), so the heap's angle depends on the
particle-particle contacts only; heights are measured from the top of that layer.
The plate is one large triangular facet whose inscribed circle is the plate radius (no
internal edges, so no sphere gets two plate contacts). It acts as a finite base: particles
that roll beyond the plate radius are removed and counted (``n_escaped``; with almost no
rolling resistance a sphere rolling off the heap would roll on for ever); too many of them
means the heap spread over the whole plate (status ``escaped``).

One callback, ``aor_check`` (a labelled PyRunner), samples the invariants, applies the
guards (energy blow-up, overlap, leak through the container, escaped particles) and the
current stage's stopping rule; it pauses the simulation when the stage is done or a guard
fires.
"""
from __future__ import annotations

import math
import os
from typing import Dict, List, Optional

import numpy as np
from yade import O, geom, utils
from yade.minieigenHP import Vector3
from yade.wrapper import TranslationEngine

from tubeflow.scenes.scenecore import GRAVITY, SceneCore, Timer, pause_after_step
from tubeflow.scenes.tracking import ParticleSet

from . import heap_params as HP
from .heap_geometry import count_outside_container, heap_lattice_points, random_base_points, rough_base_points
from .slope import measure_angle

HEAP_TABLES = ["heap_samples", "snapshot_index", "snapshots", "heap_surface", "heap_sectors"]
# collider masks: bodies interact only if their masks share a bit, so the fixed base layer
# never touches the fixed plate or container (YADE would create those inert interactions)
MASK_PARTICLE, MASK_PLATE, MASK_BASE, MASK_CONTAINER = 7, 1, 2, 4


class HeapScene(SceneCore):
    """One heap: :meth:`run` does fill, settle, lift, rest and measure and returns the summary.
    Built on :class:`tubeflow.scenes.scenecore.SceneCore` (engines, callbacks, guards, writer, summary)."""

    log_tag = "aor"

    def __init__(self, p: Dict, out_dir: str, log=print):
        self.d = HP.derived_heap(p)
        super().__init__(p, out_dir, max(self.d["fill_height"], p["particle_diameter"]), specs=HP.HEAP_SPECS, log=log)
        self.particles = ParticleSet([])
        self.n_inserted = 0
        self.n_escaped = 0
        self.ke_ratio = float("inf")
        self.wall_lift = 0.0
        self.last_top = float("inf")
        self.quiet_since: Optional[float] = None
        self.container: List[int] = []
        self.base_ids: List[int] = []

    # ------------------------------------------------------------------ geometry
    def _build(self) -> None:
        """Base plate (one triangle whose inscribed circle is the plate), rough base, container."""
        self.new_world(self.d["wall_young_modulus"])
        kw = dict(material=self.mat_w, fixed=True, color=(0.6, 0.6, 0.7))
        rp = self.d["plate_radius"]
        verts = [Vector3(2 * rp * math.cos(a), 2 * rp * math.sin(a), 0.0)
                 for a in (math.pi / 2, math.pi / 2 + 2 * math.pi / 3, math.pi / 2 + 4 * math.pi / 3)]
        self.plate = O.bodies.append(utils.facet(verts, wire=False, mask=MASK_PLATE, **kw))
        p, n = self.p, self.p["facets_per_circle"]
        if p["base"] != "smooth":
            base_rng = np.random.RandomState(p["seed"] + 7919)
            if p["base"] == "random":
                pts = random_base_points(rp, p["particle_diameter"], p["base_coverage"], base_rng)
            else:
                pts = rough_base_points(rp, p["particle_diameter"], p["base_spacing"], p["base_jitter"], base_rng)
            self.base_ids = list(O.bodies.append([utils.sphere(tuple(pt), self.radius, material=self.mat_p,
                                                               fixed=True, color=(0.4, 0.4, 0.4), mask=MASK_BASE)
                                                  for pt in pts]))
        H = self.d["container_height"]
        if p["container"] == "cone":
            # apex up; a small opening at the top avoids degenerate facets at the apex
            r_top = min(p["particle_diameter"], 0.25 * p["container_radius"])
            h = H - r_top * math.tan(math.radians(p["cone_wall_angle"]))
            facets = geom.facetCone(center=Vector3(0, 0, 0.5 * h), radiusTop=r_top,
                                    radiusBottom=p["container_radius"], height=h, segmentsNumber=n,
                                    wallMask=4, wire=True, mask=MASK_CONTAINER, **kw)
        else:
            facets = geom.facetCylinder(center=Vector3(0, 0, 0.5 * H), radius=p["container_radius"], height=H,
                                        segmentsNumber=n, wallMask=4, wire=True, mask=MASK_CONTAINER, **kw)
        self.container = list(O.bodies.append(facets))

    def _refresh(self) -> None:
        self.particles = ParticleSet.dynamic()

    def positions(self) -> np.ndarray:
        return self.particles.read_full()[0]

    # ------------------------------------------------------------------ callback and guards
    def _max_overlap_pw(self) -> float:
        m = 0.0
        for fid in [self.plate] + self.container:
            for i in O.interactions.withBody(fid):
                if i.isReal and i.geom.penetrationDepth > m:
                    m = i.geom.penetrationDepth
        return m / self.p["particle_diameter"]

    def _remove_escaped(self, pos: np.ndarray) -> np.ndarray:
        """Particles that rolled over the plate's edge are removed (runoff: the plate is a finite
        base, and a sphere with almost no rolling resistance would roll on forever). Falling
        through the plate is a leak, being flung far above the fill an escape: both are guards."""
        rr = np.hypot(pos[:, 0], pos[:, 1])
        d = self.p["particle_diameter"]
        off = rr > self.d["plate_radius"]
        through = (~off) & (pos[:, 2] < -d)
        flung = pos[:, 2] > 10 * self.d["fill_height"] + 10 * d
        if through.any():
            self.abort("leak", f"{int(through.sum())} particle(s) fell through the base plate")
        elif flung.any():
            self.abort("escaped", f"{int(flung.sum())} particle(s) flung above {10 * self.d['fill_height'] + 10 * d:.3g} m")
        if off.any():
            self.particles.erase(np.nonzero(off)[0])
            self.n_escaped += int(off.sum())
            pos = pos[~off]
            if self.n_escaped > self.p["max_escaped_fraction"] * self.n_inserted:
                self.abort("escaped", f"{self.n_escaped} of {self.n_inserted} particles rolled off the plate "
                                      f"(max_escaped_fraction={self.p['max_escaped_fraction']}): the heap spread "
                                      f"over the whole plate; use a larger plate_radius")
        return pos

    def _rest_ratio(self) -> float:
        """Translational kinetic energy per particle / (m g d), without the fastest
        rest_ignore_fraction of the particles (a straggler rolling off over the base at the toe
        would otherwise keep a heap that has stopped from ever being 'at rest')."""
        vel = self.particles.read_full()[1]
        if not len(vel):
            return 0.0
        v2 = np.sort(np.einsum("ij,ij->i", vel, vel))
        keep = len(v2) - int(self.p["rest_ignore_fraction"] * len(v2))
        return 0.5 * float(v2[:keep].mean()) / (GRAVITY * self.p["particle_diameter"]) if keep > 0 else 0.0

    def _cb_check(self) -> None:
        pos = self._remove_escaped(self.positions())
        n = self.particles.n_present
        ke = self.read_kinetic_energy()
        # fill/settle: the total kinetic energy (the discharge scene's criterion); rest: trimmed
        self.ke_ratio = self._rest_ratio() if self.stage == "rest" else self.kinetic_energy_ratio(ke, n)
        ov_pp = self.read_overlaps_pp()
        ov_pw = self._max_overlap_pw()
        top = float(pos[:, 2].max()) if len(pos) else 0.0
        if self.writer is not None:
            self.writer.add_row("heap_samples", step=O.iter, time=O.time, stage=self.stage, n_present=n,
                                n_escaped=self.n_escaped, kinetic_energy=ke, kinetic_energy_ratio=self.ke_ratio,
                                max_overlap_pp=ov_pp, max_overlap_pw=ov_pw,
                                wall_lift=self.wall_lift if self.container else float("nan"), heap_top=top)
            if self.writer.pending("heap_samples") >= 20:
                self.writer.flush()
        limit = self.p["energy_blowup_factor"] * self.n_inserted * self.particle_mass * GRAVITY * \
            self.d["fill_height"] * (10.0 if self.stage == "fill" else 1.0)
        n_out = 0
        if self.stage in ("fill", "settle") and len(pos):
            n_out = count_outside_container(pos, self.p["container"], self.p["container_radius"],
                                            self.p["cone_wall_angle"], self.radius, self.p["leak_tolerance"])
        if self.check_guards(ke, limit, ov_pp, ov_pw, n_out, leak_what="the container wall"):
            getattr(self, "_rule_" + self.stage)(top)

    # ------------------------------------------------------------------ stage rules
    def _rule_fill(self, top: float) -> None:
        """An insertion round waits for the lattice to collapse: the top has stopped dropping
        (by less than d/20 since the last check) and the kinetic energy is below 10x the
        settle criterion; the last round then settles fully (:meth:`_rule_settle`)."""
        t = O.time - self.stage_t0
        dropping = self.last_top - top > 0.05 * self.p["particle_diameter"]
        self.last_top = top
        if t >= 0.03 and not dropping and self.ke_ratio < 10 * self.p["settle_kinetic_energy"]:
            self.stop_reason = "collapsed"
            pause_after_step()
        elif t >= self.p["settle_time_max"]:
            self.stop_reason = "settle_time_max"
            pause_after_step()

    def _rule_settle(self, top: float) -> None:
        self.settle_rule(self.ke_ratio, self.p["settle_kinetic_energy"])

    def _rule_lift(self, top: float) -> None:
        self.wall_lift = self.p["lift_speed"] * (O.time - self.stage_t0)
        if self.wall_lift >= top + self.radius + self.d["lift_clearance"]:
            self.stop_reason = "cleared"
            pause_after_step()
        elif O.time - self.stage_t0 > self.p["rest_time_max"] + (self.d["container_height"] + 0.1) / \
                max(self.p["lift_speed"], 1e-9):
            self.stop_reason = "lift_time_max"
            pause_after_step()

    def _rule_rest(self, top: float) -> None:
        t = O.time - self.stage_t0
        if self.ke_ratio >= self.p["rest_kinetic_energy"] or t < self.p["rest_time_min"]:
            self.quiet_since = None
        elif self.quiet_since is None:
            self.quiet_since = O.time
        if self.quiet_since is not None and O.time - self.quiet_since >= self.p["rest_hold_time"] - 0.5 * self.dt:
            self.stop_reason = "at_rest"
            pause_after_step()
        elif t >= self.p["rest_time_max"]:
            self.stop_reason = "rest_time_max"
            pause_after_step()

    # ------------------------------------------------------------------ stages
    def _run_stage(self, stage: str, damping: float, extra: Optional[list] = None) -> None:
        """One stage: the shared engine list + the ``check`` callback (and ``extra`` engines)."""
        self.run_stage(stage, damping, [self.runner("check", self._cb_check, self.steps(self.p["check_interval"]))],
                       extra or ())
        if self.writer is not None:
            self.writer.flush()

    def fill(self) -> None:
        """Lattice insertion rounds inside the container, each waiting for the lattice to collapse."""
        self._build()
        rng = np.random.RandomState(self.p["seed"])
        p, d = self.p, self.d
        self.n_inserted = 0
        for rnd in range(p["fill_rounds"]):
            existing = self.positions() if rnd else None
            pts = heap_lattice_points(p["container"], p["container_radius"], p["cone_wall_angle"], d["fill_height"],
                                      p["particle_diameter"], p["lattice_spacing_factor"], p["lattice_jitter"],
                                      p["facets_per_circle"], rng, existing, floor=d["base_top"])
            if rnd and len(pts) < 0.01 * self.n_inserted:
                break
            O.bodies.append([utils.sphere(tuple(pt), self.radius, material=self.mat_p, color=(0.85, 0.7, 0.3),
                                          mask=MASK_PARTICLE) for pt in pts])
            self._refresh()
            self.n_inserted = self.particles.n_present + self.n_escaped
            if rnd == 0:
                self._open_writer()
            self.last_top = float("inf")
            self._run_stage("fill", p["settle_damping"])
            self.say(f"fill round {rnd + 1}: inserted {len(pts)} (total {self.n_inserted}), {self.stop_reason} "
                     f"after {O.time - self.stage_t0:.3f} s")
            if self.status != "running":
                return

    def settle(self) -> None:
        """Full settle in the container (kinetic-energy criterion) and a snapshot of the bed."""
        self._run_stage("settle", self.p["settle_damping"])
        if self.status == "running" and self.stop_reason != "settled":
            self.status = "not_settled"
            self.message = (f"the filled container did not settle: kinetic energy ratio {self.ke_ratio:.3g} above "
                            f"settle_kinetic_energy={self.p['settle_kinetic_energy']} after "
                            f"settle_time_max={self.p['settle_time_max']} s")
        self._snapshot()
        self.say(f"settle: {self.stop_reason} after {self.stage_times['settle']:.3f} s, "
                 f"{self.particles.n_present} particles, kinetic energy ratio {self.ke_ratio:.2e}")

    def lift(self) -> None:
        """Remove the container at once, or lift it at lift_speed until it clears the heap."""
        self.wall_lift = 0.0
        if self.p["lift_speed"] > 0:
            mover = TranslationEngine(ids=self.container, translationAxis=(0, 0, 1), velocity=self.p["lift_speed"],
                                      label="lift")
            self._run_stage("lift", self.p["heap_damping"], [mover])
            self.say(f"lift: {self.stop_reason} after {self.stage_times['lift']:.3f} s "
                     f"(lifted {self.wall_lift * 1e3:.2f} mm)")
            if self.status == "running" and self.stop_reason != "cleared":
                self.status, self.message = "not_settled", "the lifted container did not clear the heap"
        for i in self.container:
            O.bodies.erase(i)
        self.container = []

    def rest(self) -> None:
        self.quiet_since = None
        self._run_stage("rest", self.p["heap_damping"])
        self.say(f"rest: {self.stop_reason} after {self.stage_times['rest']:.3f} s, "
                 f"kinetic energy ratio {self.ke_ratio:.2e}, {self.n_escaped} escaped")
        if self.status == "running" and self.stop_reason != "at_rest":
            self.status = "not_settled"
            self.message = (f"the heap was still moving after rest_time_max={self.p['rest_time_max']} s: its "
                            f"kinetic energy ratio (now {self.ke_ratio:.3g}) did not stay below "
                            f"rest_kinetic_energy={self.p['rest_kinetic_energy']} for rest_hold_time="
                            f"{self.p['rest_hold_time']} s: no angle reported")

    def measure(self) -> Dict:
        pos = self.positions()
        self._snapshot()
        pos[:, 2] -= self.d["base_top"]          # heights above the base
        p = self.p
        m = measure_angle(pos, self.radius, n_sectors=p["n_sectors"], bin_width=self.d["surface_bin_width"],
                          apex_exclusion=p["apex_exclusion"], toe_exclusion=p["toe_exclusion"],
                          min_points_per_sector=p["min_points_per_sector"], axis_xy=None)
        if self.writer is not None:
            s = m["surface"]
            ids = self.particles.ids[s["index"]]
            self.writer.add_rows("heap_surface", id=ids, sector=s["sector"], azimuth=s["azimuth"], r=s["r"], z=s["z"],
                                 used=s["used"].astype(np.int8))
            for row in m["sectors"]:
                self.writer.add_row("heap_sectors", **{k: row[k] for k in schema_columns("heap_sectors")})
            self.writer.flush()
        return m

    def _snapshot(self) -> None:
        self.write_snapshot(self.particles, O.time)

    # ------------------------------------------------------------------ output
    def _open_writer(self) -> None:
        p, d = self.p, self.d
        geometry = dict(container=p["container"], container_radius=p["container_radius"],
                        container_height=d["container_height"], cone_wall_angle=p["cone_wall_angle"],
                        fill_height=d["fill_height"], plate_radius=d["plate_radius"], lift_speed=p["lift_speed"],
                        particle_diameter=p["particle_diameter"], density=p["density"],
                        gravity_x=0.0, gravity_y=0.0, gravity_z=-GRAVITY)
        self.open_writer(os.path.join(self.out, "samples.h5"), "heap", geometry, {}, HP.run_hash(p.as_dict()),
                         dict(n_inserted=self.n_inserted), tables=HEAP_TABLES)

    def run(self) -> Dict:
        os.makedirs(self.out, exist_ok=True)
        timer = Timer()
        m: Dict = {}
        self.fill()
        if self.status == "running":
            self.settle()
        if self.status == "running":
            self.lift()
        if self.status == "running":
            self.rest()
        if self.status == "running" or (self.status == "not_settled" and self.particles.n_present):
            try:
                m = self.measure()
            except ValueError as exc:
                m = dict(ok=False, message=str(exc))
        if self.status == "running":
            if not m.get("ok"):
                self.status, self.message = "measurement_failed", m.get("message", "")
            elif self.p["container"] == "cone" and m["angle_deg"] >= self.p["cone_wall_angle"] - 2.0:
                self.status = "container_limited"
                self.message = (f"the heap kept the cone's shape (angle {m['angle_deg']:.1f} deg >= cone_wall_angle - 2 "
                                f"= {self.p['cone_wall_angle'] - 2:.1f} deg): use a steeper cone")
            else:
                self.status = "settled"
        return self._finish(m, timer)

    def _finish(self, m: Dict, timer: Timer) -> Dict:
        wall = timer.wall
        valid = self.status == "settled"
        keys = ("angle_deg", "angle_ci95_deg", "angle_spread_deg", "angle_pooled_deg", "angle_com_deg")
        res = {k: (float(m[k]) if valid and k in m else None) for k in keys}
        # measured values of a heap that did not settle are kept apart, for diagnosis only
        unsettled = {k: float(m[k]) for k in keys if not valid and k in m and m.get("ok")}
        summary = dict(
            stage="heap", status=self.status, message=self.message, stop_reason=self.stop_reason,
            friction_pp=self.p["friction_pp"], friction_pw=self.p["friction_pw"], seed=self.p["seed"],
            container=self.p["container"], lift_speed=self.p["lift_speed"], **res,
            measured_but_not_valid=unsettled or None,
            n_sectors_fitted=m.get("n_sectors_fitted"), heap_height=m.get("heap_height"),
            fit_window=m.get("window"), radial_window=m.get("radial_window"),
            sector_angles_deg=[s["angle_deg"] for s in m.get("sectors", [])] or None,
            n_inserted=self.n_inserted, n_particles=self.particles.n_present,
            n_escaped=self.n_escaped, t_simulated=O.time, stage_times=self.stage_times, steps=O.iter, dt=self.dt,
            dt_limiting=self.dtinfo["dt_limiting"], kinetic_energy_ratio=self.ke_ratio,
            max_overlap_fraction=self.max_overlap_seen, wall_seconds=wall,
            particle_steps_per_second=self.particles.n_present * O.iter / max(wall, 1e-9),
            run_hash=HP.run_hash(self.p.as_dict()), parameters=self.p.as_dict())
        self.finish(os.path.join(self.out, "summary.json"), summary,
                    dict(status=self.status, stop_reason=self.stop_reason, wall_seconds=wall))
        ang = f"{res['angle_deg']:.2f} +- {res['angle_ci95_deg']:.2f} deg (COM {res['angle_com_deg']:.2f})" \
            if valid else "-"
        self.say(f"{self.status}: friction_pp = {self.p['friction_pp']}, angle {ang}, "
                 f"{summary['n_particles']} particles, t = {O.time:.3f} s, {O.iter} steps, {wall:.1f} s wall")
        return summary


def schema_columns(table: str) -> List[str]:
    from tubeflow.core import schema
    return list(schema.TABLES[table]["columns"])

"""The recirculating feed puts discharged particles back on top of the bed at free positions.

Runs inside YADE.

At the opening the insertion zone is fixed: z_insert = (highest particle centre) + 1.5 d up to
2 d higher (or the top of the domain less d/2). Each crossing check, every particle that has
reached ``drop_depth`` below the plate (it was counted as discharged when it crossed the
orifice) is moved — same body, id and mass — to a random point of that zone that keeps a gap
of at least ``reinsertion_clearance`` d to every particle and to the walls (checked against all
particles near the zone, :func:`tubeflow.core.insertion.free_layer_positions`; with
``reinsertion_placement = 'lattice'`` the zone's hexagonal-layer sites are tried first,
:func:`tubeflow.core.insertion.zone_lattice_sites`), with velocity
(0, 0, -``reinsertion_velocity``) and no spin; the downward speed clears the zone for the next
ones (a zone of area A holds about A / (1.2 d^2) particles per layer and is cleared in
d / v). A particle that finds no free point is *pending*: parked at rest beside the exit
stream, below the plate (still a body, counted as discharged, not yet re-inserted), and tried
again at the next check; more than ``max_pending_fraction`` of the inventory pending means the
feed cannot keep up with the orifice (the inventory above the plate is no longer constant):
the run stops with status ``feed_saturated``. Every re-insertion is a row of ``/reinsertions``.

Bookkeeping (the scene's conservation invariant uses it): ``n_discharged`` particles reached
the removal depth, ``n_reinserted`` were put back, ``n_pending`` wait.
"""
from __future__ import annotations

from typing import Dict, Optional

import numpy as np
from yade import O

from tubeflow.core.insertion import free_layer_positions, zone_lattice_sites

# seeds the re-insertion positions apart from the lattice jitter of the fill
_SEED_OFFSET = 104729


class RecirculatingFeed:
    def __init__(self, scene, z_insert: float, rng: np.random.RandomState, z_span: float = 0.0):
        self.scene = scene
        self.z_insert = float(z_insert)
        self.z_span = float(z_span)
        self.rng = rng
        self.n_discharged = 0
        self.n_reinserted = 0
        self.pending: set = set()
        self.max_pending = 0
        self.min_clearance_seen = float("inf")
        self._sites = None               # the zone's lattice sites (reinsertion_placement 'lattice'), made once

    @classmethod
    def at_opening(cls, scene, orifice_diameter: float) -> "RecirculatingFeed":
        """The layer just above the bed's top; one random stream per (seed, orifice)."""
        d = scene.p.particle_diameter
        z_top = float(np.max(scene.tracker.z_prev)) if scene.tracker.n_present else 0.0
        z_ins = z_top + 1.5 * d
        limit = scene.domain.top - 0.5 * d
        if z_ins > limit:
            from tubeflow.scenes.scenecore import SceneAbort
            raise SceneAbort("leak", f"no room above the bed to re-insert particles: bed top {z_top:.4g} m + 1.5 d "
                                     f"> domain top - d/2 = {limit:.4g} m (lower funnel_fill_fraction)")
        seed = (int(scene.p.seed) * 1000003 + int(round(orifice_diameter * 1e7)) + _SEED_OFFSET) % (2 ** 32)
        return cls(scene, z_ins, np.random.RandomState(seed), z_span=max(0.0, min(2.0 * d, limit - z_ins)))

    @property
    def n_pending(self) -> int:
        return len(self.pending)

    def handle_below(self, rows: np.ndarray, z: np.ndarray, t: float, writer) -> None:
        """Count the particles found below the removal depth and re-insert as many as fit."""
        if not len(rows):
            return
        tr = self.scene.tracker
        ids = tr.ids[rows]
        for bid in ids:
            if int(bid) not in self.pending:
                self.pending.add(int(bid))
                self.n_discharged += 1
        p = self.scene.p
        d = p.particle_diameter
        r = 0.5 * d
        gap = p.reinsertion_clearance * d
        near = np.nonzero((z > self.z_insert - 2.0 * r - gap) & (z < self.z_insert + self.z_span + 2.0 * r + gap))[0]
        near = near[~np.isin(near, rows)]
        npos = tr.read_full(near)[0] if near.size else np.zeros((0, 3))
        r_wall = float(self.scene.geometry.clearance_radius(np.array([self.z_insert]), r, 2.0 * p.reinsertion_clearance)[0])
        if p.reinsertion_placement == "lattice" and self._sites is None:
            self._sites = zone_lattice_sites(self.z_insert, self.z_span, r, r_wall, gap)
        sites = self._sites if p.reinsertion_placement == "lattice" else None
        placed, clearance = free_layer_positions(len(rows), self.z_insert, r, r_wall, npos, tr.radii[near], gap,
                                                 self.rng, z_span=self.z_span, sites=sites)
        n = len(placed)
        if n:
            put = rows[:n]
            vel = (0.0, 0.0, -float(p.reinsertion_velocity))
            tr.relocate(put, placed, vel)
            for bid, q, c in zip(ids[:n], placed, clearance):
                self.pending.discard(int(bid))
                if writer is not None:
                    writer.add_row("reinsertions", step=O.iter, time=t, id=int(bid), x=q[0], y=q[1], z=q[2],
                                   vx=vel[0], vy=vel[1], vz=vel[2], clearance=c)
            self.n_reinserted += n
            self.min_clearance_seen = min(self.min_clearance_seen, float(np.min(clearance)))
        if n < len(rows):
            self._park(rows[n:])
        self.max_pending = max(self.max_pending, self.n_pending)
        if self.n_pending > max(20, p.max_pending_fraction * self.scene.n_inserted):
            self.scene.abort("feed_saturated", f"{self.n_pending} discharged particles wait for a free insertion point "
                                               f"(max_pending_fraction={p.max_pending_fraction}): the feed cannot keep "
                                               f"up with this orifice; the inventory above the plate is not constant")

    def _park(self, rows: np.ndarray) -> None:
        """Pending particles wait at rest in a row beside the exit stream, below the plate
        (spaced 1.1 d: no contacts), so they neither gain energy nor hit the falling stream."""
        tr, d = self.scene.tracker, self.scene.p.particle_diameter
        x0 = self.scene.domain.tube_radius + 3.0 * d
        z0 = -self.scene.d["drop_depth"] - 2.0 * d
        spots = np.array([[x0 + 1.1 * d * k, 0.0, z0] for k in range(len(rows))])
        tr.relocate(rows, spots, (0.0, 0.0, 0.0))
        for bid in tr.ids[rows]:          # relocate() forgets the crossing: they are still pending
            tr.crossed.add(int(bid))

    def summary(self) -> Dict[str, object]:
        return dict(n_reinserted=self.n_reinserted, n_pending=self.n_pending, max_pending=self.max_pending,
                    reinsertion_height=self.z_insert, reinsertion_zone_height=self.z_span,
                    min_reinsertion_clearance=self.min_clearance_seen if self.n_reinserted else None)

    # -- checkpoint ---------------------------------------------------------------------------
    def state_dict(self) -> Dict[str, object]:
        name, keys, pos, has_gauss, cached = self.rng.get_state()
        return dict(z_insert=self.z_insert, z_span=self.z_span, n_discharged=self.n_discharged, n_reinserted=self.n_reinserted,
                    pending=sorted(self.pending), max_pending=self.max_pending,
                    min_clearance_seen=self.min_clearance_seen if np.isfinite(self.min_clearance_seen) else None,
                    rng=[name, keys.tolist(), int(pos), int(has_gauss), float(cached)])

    @classmethod
    def from_state_dict(cls, scene, st: Dict[str, object]) -> "RecirculatingFeed":
        rng = np.random.RandomState()
        name, keys, pos, has_gauss, cached = st["rng"]
        rng.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
        obj = cls(scene, st["z_insert"], rng, z_span=st.get("z_span", 0.0))
        obj.n_discharged, obj.n_reinserted = int(st["n_discharged"]), int(st["n_reinserted"])
        obj.pending = set(int(i) for i in st["pending"])
        obj.max_pending = int(st["max_pending"])
        mc: Optional[float] = st.get("min_clearance_seen")
        obj.min_clearance_seen = float("inf") if mc is None else float(mc)
        return obj

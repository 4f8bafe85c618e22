"""The recirculating feed: particles that left through the orifice go back on top of the bed at a
free position, so the inventory and the free surface stay constant (runs inside YADE).

At the opening the insertion layer is fixed at z_insert = (highest particle centre) + 1.5 d,
below the top of the domain. Each crossing check, every particle that has reached
``drop_depth`` below the plate (it was counted as discharged when it crossed the orifice) is
moved — same body, id and mass — to a random point of that layer that keeps a gap of at least
``reinsertion_clearance`` d to every particle and to the walls (checked against all particles
near the layer, :func:`tubeflow.packing.free_layer_positions`), with velocity
(0, 0, -``reinsertion_velocity``) and no spin. A particle that finds no free point stays
*pending* below the plate (still a body, counted as discharged, not yet re-inserted) and is
tried again at the next check. Every re-insertion is a row of ``/reinsertions``.

Bookkeeping (the scene's conservation invariant uses it): ``n_discharged`` particles reached
the removal depth, ``n_reinserted`` were put back, ``n_pending`` wait.
"""
from __future__ import annotations

from typing import Dict, Optional

import numpy as np
from yade import O

from .packing import free_layer_positions

# seeds the re-insertion positions apart from the lattice jitter of the fill
_SEED_OFFSET = 104729


class RecirculatingFeed:
    def __init__(self, scene, z_insert: float, rng: np.random.RandomState):
        self.scene = scene
        self.z_insert = float(z_insert)
        self.rng = rng
        self.n_discharged = 0
        self.n_reinserted = 0
        self.pending: set = set()
        self.max_pending = 0
        self.min_clearance_seen = float("inf")

    @classmethod
    def at_opening(cls, scene, orifice_diameter: float) -> "RecirculatingFeed":
        """The layer just above the bed's top; one random stream per (seed, orifice)."""
        d = scene.p.particle_diameter
        z_top = float(np.max(scene.tracker.z_prev)) if scene.tracker.n_present else 0.0
        z_ins = z_top + 1.5 * d
        limit = scene.domain.top - 0.5 * d
        if z_ins > limit:
            from .scenecore import SceneAbort
            raise SceneAbort("leak", f"no room above the bed to re-insert particles: bed top {z_top:.4g} m + 1.5 d "
                                     f"> domain top - d/2 = {limit:.4g} m (lower funnel_fill_fraction)")
        seed = (int(scene.p.seed) * 1000003 + int(round(orifice_diameter * 1e7)) + _SEED_OFFSET) % (2 ** 32)
        return cls(scene, z_ins, np.random.RandomState(seed))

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
        near = np.nonzero(np.abs(z - self.z_insert) < 2.0 * r + gap + r)[0]
        near = near[~np.isin(near, rows)]
        npos = tr.read_full(near)[0] if near.size else np.zeros((0, 3))
        r_wall = float(self.scene.geometry.clearance_radius(np.array([self.z_insert]), r, 2.0 * p.reinsertion_clearance)[0])
        placed, clearance = free_layer_positions(len(rows), self.z_insert, r, r_wall, npos, tr.radii[near], gap,
                                                 self.rng)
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
        self.max_pending = max(self.max_pending, self.n_pending)

    def summary(self) -> Dict[str, object]:
        return dict(n_reinserted=self.n_reinserted, n_pending=self.n_pending, max_pending=self.max_pending,
                    reinsertion_height=self.z_insert,
                    min_reinsertion_clearance=self.min_clearance_seen if self.n_reinserted else None)

    # -- checkpoint ---------------------------------------------------------------------------
    def state_dict(self) -> Dict[str, object]:
        name, keys, pos, has_gauss, cached = self.rng.get_state()
        return dict(z_insert=self.z_insert, n_discharged=self.n_discharged, n_reinserted=self.n_reinserted,
                    pending=sorted(self.pending), max_pending=self.max_pending,
                    min_clearance_seen=self.min_clearance_seen if np.isfinite(self.min_clearance_seen) else None,
                    rng=[name, keys.tolist(), int(pos), int(has_gauss), float(cached)])

    @classmethod
    def from_state_dict(cls, scene, st: Dict[str, object]) -> "RecirculatingFeed":
        rng = np.random.RandomState()
        name, keys, pos, has_gauss, cached = st["rng"]
        rng.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
        obj = cls(scene, st["z_insert"], rng)
        obj.n_discharged, obj.n_reinserted = int(st["n_discharged"]), int(st["n_reinserted"])
        obj.pending = set(int(i) for i in st["pending"])
        obj.max_pending = int(st["max_pending"])
        mc: Optional[float] = st.get("min_clearance_seen")
        obj.min_clearance_seen = float("inf") if mc is None else float(mc)
        return obj

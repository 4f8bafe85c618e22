"""Particle bookkeeping inside YADE: alive ids, cached states, plane crossings, removal.

Reading every particle's position from Python is the expensive part of sampling (about
0.5 us per particle per component here), so the tracker caches ``State`` objects and reads
only z at each crossing check; full positions/velocities are read for the few particles
that crossed, and for all particles only at sample and snapshot times.
"""
from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import numpy as np
from yade import O


class ParticleTracker:
    """Alive spheres and the plane-crossing detector (orifice plane z = 0 + measuring planes)."""

    def __init__(self, ids: List[int]):
        self.ids = np.asarray(sorted(ids), dtype=np.int64)
        self._refresh_states()
        self.z_prev = self.read_z()
        self.t_prev = O.time
        self.crossed = set()      # ids that crossed z = 0 downward (recorded once)
        self.n_removed = 0

    # -- reading -------------------------------------------------------------------------------
    def _refresh_states(self) -> None:
        self.states = [O.bodies[int(i)].state for i in self.ids]
        self.radii = np.array([O.bodies[int(i)].shape.radius for i in self.ids], dtype=float)

    def read_z(self) -> np.ndarray:
        return np.fromiter((s.pos[2] for s in self.states), dtype=float, count=len(self.states))

    def read_full(self, index: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (n, 3) of all alive particles or of ``index`` rows."""
        sts = self.states if index is None else [self.states[int(k)] for k in index]
        pos = np.empty((len(sts), 3))
        vel = np.empty((len(sts), 3))
        for k, s in enumerate(sts):
            p, v = s.pos, s.vel
            pos[k, 0], pos[k, 1], pos[k, 2] = p[0], p[1], p[2]
            vel[k, 0], vel[k, 1], vel[k, 2] = v[0], v[1], v[2]
        return pos, vel

    def read_z_vz(self) -> Tuple[np.ndarray, np.ndarray]:
        z = self.read_z()
        vz = np.fromiter((s.vel[2] for s in self.states), dtype=float, count=len(self.states))
        return z, vz

    @property
    def n_present(self) -> int:
        return len(self.ids)

    # -- crossings ----------------------------------------------------------------------------
    def check(self, planes: List[float], drop_depth: float) -> Dict[str, object]:
        """Detect crossings since the last check; remove particles below ``-drop_depth``.

        Returns a dict: ``orifice`` (rows for new downward crossings of z = 0, each a tuple
        (time, id, x, y, vx, vy, vz, radius)), ``planes`` (rows (time, plane, id, x, y, vx, vy,
        vz, direction, radius)), ``removed`` (count) and ``z`` (current heights).
        """
        t_now = O.time
        z = self.read_z()
        zp = self.z_prev
        out = dict(orifice=[], planes=[], removed=0, z=z)
        # orifice plane z = 0, downward
        hits = np.nonzero((zp >= 0.0) & (z < 0.0))[0]
        plane_hits = [(k, np.nonzero((zp - h) * (z - h) < 0.0)[0]) for k, h in enumerate(planes)]
        need = set(hits.tolist())
        for _, idx in plane_hits:
            need.update(idx.tolist())
        if need:
            need_idx = np.array(sorted(need), dtype=np.int64)
            pos, vel = self.read_full(need_idx)
            row_of = {int(k): j for j, k in enumerate(need_idx)}
            for k in hits:
                bid = int(self.ids[k])
                if bid in self.crossed:
                    continue
                self.crossed.add(bid)
                f = zp[k] / (zp[k] - z[k])
                j = row_of[int(k)]
                # position at the crossing: interpolate from the previous check (x, y barely move)
                tc = self.t_prev + f * (t_now - self.t_prev)
                out["orifice"].append((tc, bid, pos[j, 0], pos[j, 1], vel[j, 0], vel[j, 1], vel[j, 2],
                                       self.radii[k]))
            for plane, idx in plane_hits:
                h = planes[plane]
                for k in idx:
                    f = (zp[k] - h) / (zp[k] - z[k])
                    j = row_of[int(k)]
                    tc = self.t_prev + f * (t_now - self.t_prev)
                    direction = 1 if z[k] > zp[k] else -1
                    out["planes"].append((tc, plane, int(self.ids[k]), pos[j, 0], pos[j, 1],
                                          vel[j, 0], vel[j, 1], vel[j, 2], direction, self.radii[k]))
        gone = np.nonzero(z < -drop_depth)[0]
        if gone.size:
            for k in gone:
                O.bodies.erase(int(self.ids[k]))
            keep = np.ones(len(self.ids), dtype=bool)
            keep[gone] = False
            self.ids = self.ids[keep]
            self.states = [s for s, kk in zip(self.states, keep) if kk]
            self.radii = self.radii[keep]
            z = z[keep]
            self.n_removed += int(gone.size)
            out["removed"] = int(gone.size)
            out["z"] = z
        self.z_prev = z
        self.t_prev = t_now
        return out

    # -- checkpoint state ---------------------------------------------------------------------
    def state_dict(self) -> Dict[str, object]:
        return dict(ids=self.ids.tolist(), z_prev=self.z_prev.tolist(), t_prev=self.t_prev,
                    crossed=sorted(self.crossed), n_removed=self.n_removed)

    @classmethod
    def from_state_dict(cls, st: Dict[str, object]) -> "ParticleTracker":
        obj = cls.__new__(cls)
        obj.ids = np.asarray(st["ids"], dtype=np.int64)
        obj._refresh_states()
        obj.z_prev = np.asarray(st["z_prev"], dtype=float)
        obj.t_prev = float(st["t_prev"])
        obj.crossed = set(int(i) for i in st["crossed"])
        obj.n_removed = int(st["n_removed"])
        return obj

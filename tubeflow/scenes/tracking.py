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
from yade.minieigenHP import Vector3

from tubeflow.core.domain import boundary_crossings


class ParticleSet:
    """The alive spheres of a scene: ids, cached ``State`` objects and radii, read as arrays.

    Every scene reads its particles through this class (the heap scene too), so the cost-aware
    reading lives once."""

    def __init__(self, ids: List[int]):
        self.ids = np.asarray(sorted(ids), dtype=np.int64)
        self._refresh_states()

    @classmethod
    def dynamic(cls) -> "ParticleSet":
        """All dynamic bodies currently in the simulation."""
        return cls([b.id for b in O.bodies if b.dynamic])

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

    def erase(self, index: np.ndarray) -> np.ndarray:
        """Erase the bodies at rows ``index`` from YADE and from the set; returns the keep mask."""
        for k in index:
            O.bodies.erase(int(self.ids[k]))
        keep = np.ones(len(self.ids), dtype=bool)
        keep[index] = False
        self.ids = self.ids[keep]
        self.states = [s for s, kk in zip(self.states, keep) if kk]
        self.radii = self.radii[keep]
        return keep


class ParticleTracker(ParticleSet):
    """Alive spheres and the plane-crossing detector (orifice plane z = 0 + measuring planes)."""

    def __init__(self, ids: List[int]):
        super().__init__(ids)
        self.z_prev = self.read_z()
        self.t_prev = O.time
        self.crossed = set()      # ids that crossed z = 0 downward since their (re-)insertion
        self.n_removed = 0
        self.n_orifice_crossings = 0

    # -- crossings ----------------------------------------------------------------------------
    def check(self, planes: List[float], drop_depth: float, remove: bool = True,
              boundaries: Optional[np.ndarray] = None) -> Dict[str, object]:
        """Detect crossings since the last check; remove particles below ``-drop_depth``
        (``remove=False``: report their rows as ``below`` instead, for re-insertion).
        With ``boundaries`` (slab edges, m) also ``boundary_down`` / ``boundary_up``: the
        centres that crossed each edge since the last check (:func:`domain.boundary_crossings`;
        a re-inserted particle's jump is not a crossing: :meth:`relocate` resets its height).

        Returns a dict: ``orifice`` (rows for new downward crossings of z = 0, each a tuple
        (time, id, x, y, vx, vy, vz, radius)), ``planes`` (rows (time, plane, id, x, y, vx, vy,
        vz, direction, radius)), ``removed`` (count) and ``z`` (current heights).
        """
        t_now = O.time
        z = self.read_z()
        zp = self.z_prev
        out = dict(orifice=[], planes=[], removed=0, z=z, below=np.zeros(0, dtype=np.int64))
        if boundaries is not None:
            out["boundary_down"], out["boundary_up"] = boundary_crossings(zp, z, boundaries)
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
                self.n_orifice_crossings += 1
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
        if gone.size and remove:
            keep = self.erase(gone)
            z = z[keep]
            self.n_removed += int(gone.size)
            out["removed"] = int(gone.size)
            out["z"] = z
        elif gone.size:
            out["below"] = gone          # the caller re-inserts them (recirculating feed)
        self.z_prev = z
        self.t_prev = t_now
        return out

    def relocate(self, rows: np.ndarray, positions: np.ndarray, velocity: Tuple[float, float, float]) -> None:
        """Move the particles at ``rows`` to ``positions`` with ``velocity`` and no spin (a
        re-insertion: the body, its id and its mass stay; its next orifice crossing counts)."""
        for k, q in zip(rows, positions):
            st = self.states[int(k)]
            st.pos = Vector3(float(q[0]), float(q[1]), float(q[2]))
            st.vel = Vector3(*velocity)
            st.angVel = Vector3(0.0, 0.0, 0.0)
            self.z_prev[int(k)] = float(q[2])
            self.crossed.discard(int(self.ids[int(k)]))

    # -- checkpoint state ---------------------------------------------------------------------
    def state_dict(self) -> Dict[str, object]:
        return dict(ids=self.ids.tolist(), z_prev=self.z_prev.tolist(), t_prev=self.t_prev,
                    crossed=sorted(self.crossed), n_removed=self.n_removed,
                    n_orifice_crossings=self.n_orifice_crossings)

    @classmethod
    def from_state_dict(cls, st: Dict[str, object]) -> "ParticleTracker":
        obj = cls.__new__(cls)
        obj.ids = np.asarray(st["ids"], dtype=np.int64)
        obj._refresh_states()
        obj.z_prev = np.asarray(st["z_prev"], dtype=float)
        obj.t_prev = float(st["t_prev"])
        obj.crossed = set(int(i) for i in st["crossed"])
        obj.n_removed = int(st["n_removed"])
        obj.n_orifice_crossings = int(st.get("n_orifice_crossings", len(obj.crossed)))
        return obj

"""Boundary sampling inside YADE: wall segments, axial slabs, system invariants.

Wall forces come from ``O.forces.f(facet)`` (the force the particles exert on the facet in
the step just computed); the segment's normal force is the sum of its facets' forces along
their outward normals, the shear force the sum of -f_z (positive = particles drag the wall
downward). Contacts are read from ``O.interactions.withBody(facet)``; a particle touching two
facets at a shared edge counts once (its larger overlap is kept), in the segment where its
overlap is largest. Contact area per contact: Hertz, a^2 = R delta with R = the particle
radius (infinite-radius wall, thesis section 4.1.1), area = pi a^2.
"""
from __future__ import annotations

import math
from typing import Dict, List, Optional

import numpy as np
from yade import O, utils

from tubeflow.core.domain import sphere_slab_volumes


class WallSampler:
    def __init__(self, walls: Dict[str, object]):
        self.segments: List[List[int]] = walls["tube_segments"]
        self.funnel: List[int] = list(walls["funnel"])
        self.normals = {}
        for seg in self.segments:
            for fid in seg:
                c = O.bodies[fid].state.pos
                rr = math.hypot(c[0], c[1])
                self.normals[fid] = (c[0] / rr, c[1] / rr)
        self.bottom: List[int] = []

    def set_bottom(self, ids: List[int]) -> None:
        self.bottom = list(ids)

    def sample(self) -> Dict[str, object]:
        n_seg = len(self.segments)
        normal = np.zeros(n_seg)
        shear = np.zeros(n_seg)
        best: Dict[int, tuple] = {}      # sphere id -> (overlap, segment)
        max_overlap = 0.0
        for k, seg in enumerate(self.segments):
            for fid in seg:
                f = O.forces.f(fid)
                nx, ny = self.normals[fid]
                normal[k] += f[0] * nx + f[1] * ny
                shear[k] -= f[2]
                for i in O.interactions.withBody(fid):
                    if not i.isReal:
                        continue
                    sid = i.id2 if i.id1 == fid else i.id1
                    delta = i.geom.penetrationDepth
                    if delta > max_overlap:
                        max_overlap = delta
                    prev = best.get(sid)
                    if prev is None or delta > prev[0]:
                        best[sid] = (delta, k)
        count = np.zeros(n_seg, dtype=np.int32)
        area = np.zeros(n_seg)
        for sid, (delta, k) in best.items():
            r = O.bodies[sid].shape.radius
            count[k] += 1
            area[k] += math.pi * r * max(delta, 0.0)
        plate = 0.0
        for fid in self.bottom:
            plate -= O.forces.f(fid)[2]
            max_overlap = max(max_overlap, _max_overlap(fid))
        fun = np.zeros(3)
        for fid in self.funnel:
            f = O.forces.f(fid)
            fun += (f[0], f[1], f[2])
            max_overlap = max(max_overlap, _max_overlap(fid))
        return dict(normal_force=normal, shear_force=shear, contact_count=count, contact_area=area,
                    plate_force=plate, funnel_normal_force=float(np.linalg.norm(fun)),
                    max_overlap_pw=max_overlap)


def _max_overlap(fid: int) -> float:
    m = 0.0
    for i in O.interactions.withBody(fid):
        if i.isReal and i.geom.penetrationDepth > m:
            m = i.geom.penetrationDepth
    return m


def slab_sample(z: np.ndarray, vz: np.ndarray, radii: np.ndarray, edges: np.ndarray,
                r: Optional[np.ndarray] = None, centreline_radius: float = 0.0) -> Dict[str, np.ndarray]:
    """Per slab: centre count, exact solid volume, downward volume flow rate (m^3/s) and, with
    the centres' distances ``r`` from the axis, the centre-line axial velocity: the mean vz of
    the centres within ``centreline_radius`` of the axis (NaN in a slab without one)."""
    vols = sphere_slab_volumes(z, radii, edges)            # (n, n_slabs)
    heights = np.diff(edges)
    count, _ = np.histogram(z, bins=edges)
    out = dict(count=count.astype(np.int32), solid_volume=vols.sum(axis=0),
               downward_volume_flow_rate=(vols * (-vz)[:, None]).sum(axis=0) / heights)
    if r is not None:
        near = np.asarray(r) < centreline_radius
        n_c, _ = np.histogram(z[near], bins=edges)
        s_c, _ = np.histogram(z[near], bins=edges, weights=vz[near])
        with np.errstate(invalid="ignore", divide="ignore"):
            out["centreline_axial_velocity"] = np.where(n_c > 0, s_c / np.maximum(n_c, 1), np.nan)
    return out


def count_spheres() -> int:
    """Independent count of the spheres in the simulation (for the conservation check)."""
    return sum(1 for b in O.bodies if b.dynamic)


def kinetic_energy() -> float:
    return float(utils.kineticEnergy())


def max_overlap_pp_over_d() -> float:
    """Largest particle-particle overlap / d (YADE's maxOverlapRatio is u_N / (2 R_eq) = u_N / r)."""
    return 0.5 * float(utils.maxOverlapRatio())

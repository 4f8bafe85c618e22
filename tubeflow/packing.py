"""Lattice insertion points (thesis Fig. 4.2): pure numpy, no YADE.

A simple-cubic lattice of spacing ``lattice_spacing_factor * d`` with a seeded random jitter
fills the funnel + tube up to ``z_top``; points that would touch a wall are dropped, and in
top-up rounds so are points that would overlap a particle already present ("a particle at
every lattice point where free space is available").
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from .domain import Domain


def wall_clearance_radius(domain: Domain, z: np.ndarray, radius: float, n_facets: int,
                          funnel_wall_angle_deg: float, gap: float) -> np.ndarray:
    """Largest distance from the axis a sphere centre at height z may have without touching the
    inscribed-polygon walls (tube: R cos(pi/n) - r; cone: horizontal gap r / sin(alpha))."""
    shrink = math.cos(math.pi / n_facets)
    r_need = radius * (1.0 + gap)
    tube = domain.tube_radius * shrink - r_need
    sin_a = math.sin(math.radians(funnel_wall_angle_deg))
    cone = domain.wall_radius(z) * shrink - r_need / sin_a
    # a sphere whose lower part reaches into the tube must also clear the tube wall
    lim = np.where(z - r_need < domain.tube_length, np.minimum(tube, cone), cone)
    return lim


def lattice_points(domain: Domain, particle_diameter: float, z_top: float, spacing_factor: float,
                   jitter: float, n_facets: int, funnel_wall_angle_deg: float,
                   rng: np.random.RandomState, existing: Optional[np.ndarray] = None,
                   gap: float = 0.02) -> np.ndarray:
    """Insertion points (n, 3) inside the domain between the plate and ``z_top``."""
    d = particle_diameter
    r = 0.5 * d
    s = spacing_factor * d
    rmax = domain.funnel_radius
    xs = np.arange(-rmax, rmax + 1e-12, s)
    zs = np.arange(r * (1 + gap) + jitter * d, z_top - r, s)
    X, Y, Z = np.meshgrid(xs, xs, zs, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    if jitter > 0:
        pts = pts + rng.uniform(-jitter * d, jitter * d, size=pts.shape)
    rr = np.hypot(pts[:, 0], pts[:, 1])
    keep = (rr <= wall_clearance_radius(domain, pts[:, 2], r, n_facets, funnel_wall_angle_deg, gap))
    keep &= pts[:, 2] >= r * (1 + gap)
    keep &= pts[:, 2] <= min(z_top, domain.top) - r
    pts = pts[keep]
    if existing is not None and len(existing) and len(pts):
        from scipy.spatial import cKDTree
        dist, _ = cKDTree(existing).query(pts, k=1)
        pts = pts[dist >= d * (1.0 + gap)]
    # lattice points are jittered by < s - d, so they never overlap each other
    return pts

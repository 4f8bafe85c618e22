"""Insertion points: the fill's lattice and the recirculating feed's free positions.

Insertion points: the fill's lattice (thesis Fig. 4.2) and the recirculating feed's free
positions on a layer. Pure numpy, no YADE.

A simple-cubic lattice of spacing ``lattice_spacing_factor * d`` with a seeded random jitter
fills the funnel + tube up to ``z_top``; points that would touch a wall are dropped, and in
top-up rounds so are points that would overlap a particle already present ("a particle at
every lattice point where free space is available"). :func:`free_layer_positions` finds free
random points on one layer for re-inserted particles.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from tubeflow.core.domain import Domain


def wall_clearance_radius(domain: Domain, z: np.ndarray, radius: float, n_facets: int,
                          funnel_wall_angle_deg: float, gap: float) -> np.ndarray:
    """Largest distance from the axis a sphere centre at height z may have without touching the
    inscribed-polygon walls (tube: R cos(pi/n) - r; cone: horizontal gap r / sin(alpha))."""
    shrink = math.cos(math.pi / n_facets)
    r_need = radius * (1.0 + gap)
    tube = domain.tube_radius * shrink - r_need
    if domain.funnel_height <= 0:          # straight tube (+ head) only
        return np.full(np.shape(z), tube)
    sin_a = math.sin(math.radians(funnel_wall_angle_deg))
    cone = domain.wall_radius(z) * shrink - r_need / sin_a
    # a sphere whose lower part reaches into the tube must also clear the tube wall
    lim = np.where(z - r_need < domain.straight_top, np.minimum(tube, cone), cone)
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


def zone_lattice_sites(z_layer: float, z_span: float, radius: float, r_wall: float, gap: float) -> np.ndarray:
    """Hexagonal-layer sites of the recirculating feed's insertion zone (``reinsertion_placement
    = 'lattice'``), top level first: levels z_layer + z_span, ... down to z_layer, spaced
    s = 2 radius + gap; in each level a triangular lattice of spacing s (area s² sqrt(3)/2 per
    site), alternate levels shifted by (s/2, s/(2 sqrt 3)), sites with r <= ``r_wall`` only.
    A layer inserted at the top level and moving down at the re-insertion speed v frees the
    level after s / v, so the feed can deliver a stream of packing fraction
    (pi/6) d³ / (s³ sqrt(3)/2) ≈ 0.52 (d = s / 1.05): about 3x the random placement's."""
    s = 2.0 * radius + gap + 1e-12
    n_lev = int(math.floor(z_span / s + 1e-9)) + 1
    out = []
    n = int(math.ceil(r_wall / s)) + 2
    for lev in range(n_lev):
        z = z_layer + z_span - lev * s
        dx, dy = (0.5 * s, 0.5 * s / math.sqrt(3.0)) if lev % 2 else (0.0, 0.0)
        for j in range(-n, n + 1):
            for i in range(-n, n + 1):
                x = (i + 0.5 * (j % 2)) * s + dx
                y = j * s * math.sqrt(3.0) / 2.0 + dy
                if math.hypot(x, y) <= r_wall:
                    out.append((x, y, z))
    return np.array(out).reshape(-1, 3)


def free_layer_positions(n_wanted: int, z_layer: float, radius: float, r_wall: float, neighbours: np.ndarray,
                         neighbour_radii: np.ndarray, gap: float, rng: np.random.RandomState,
                         tries_per_particle: int = 40, z_span: float = 0.0, sites: Optional[np.ndarray] = None):
    """Up to ``n_wanted`` free sphere centres in the insertion zone z_layer <= z <= z_layer + z_span
    (recirculating feed; ``z_span`` = 0: one layer).

    ``sites`` (optional, (m, 3)) are tried first, in their order (the lattice placement,
    :func:`zone_lattice_sites`); then candidates are uniform random points of the cylinder
    r <= ``r_wall`` (the largest centre distance that clears the wall polygon). A candidate is
    accepted if its surface keeps at least ``gap`` to every sphere in ``neighbours`` (centres
    (n, 3), radii) and to every centre accepted before it. Returns (positions (k, 3),
    clearances (k,)) with k <= n_wanted, the clearance being the smallest surface gap to any
    sphere (or the wall margin if no sphere is near).
    """
    out, gaps = [], []
    if n_wanted <= 0 or r_wall <= 0:
        return np.zeros((0, 3)), np.zeros(0)
    others = np.asarray(neighbours, float).reshape(-1, 3)
    other_r = np.asarray(neighbour_radii, float).reshape(-1)

    def try_point(c):
        cand = others if not out else np.vstack([others, np.array(out)])
        cand_r = other_r if not out else np.concatenate([other_r, np.full(len(out), radius)])
        if len(cand):
            g = float((np.linalg.norm(cand - c, axis=1) - cand_r - radius).min())
            if g < gap:
                return
        else:
            g = float("inf")
        rr = math.hypot(c[0], c[1])
        out.append(c)
        gaps.append(min(g, gap + (r_wall - rr)))        # the wall: r_wall already keeps ``gap`` to it

    for c in (sites if sites is not None else ()):
        if len(out) >= n_wanted:
            break
        try_point(np.asarray(c, float))
    for _ in range(tries_per_particle * n_wanted):
        if len(out) >= n_wanted:
            break
        rr = r_wall * math.sqrt(rng.uniform())
        phi = rng.uniform(0.0, 2.0 * math.pi)
        zc = z_layer + (rng.uniform(0.0, z_span) if z_span > 0 else 0.0)
        try_point(np.array([rr * math.cos(phi), rr * math.sin(phi), zc]))
    return np.array(out).reshape(-1, 3), np.array(gaps)

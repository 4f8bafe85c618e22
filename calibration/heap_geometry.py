"""Container geometry of the heap scene and its insertion lattice. Pure numpy.

Frame: the base plate is z = 0, the container axis is the z axis. The cone stands apex up
(wall angle ``alpha`` from the horizontal, radius R at the plate, R - z / tan(alpha) above);
the cylinder has radius R. Both are inscribed polygons of ``n_facets`` sides in YADE.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np


def container_wall_radius(z, container: str, radius: float, cone_wall_angle_deg: float):
    """Inner wall radius at height z (m)."""
    z = np.asarray(z, dtype=float)
    if container == "cylinder":
        return np.full(z.shape, radius)
    return np.clip(radius - z / math.tan(math.radians(cone_wall_angle_deg)), 0.0, None)


def clearance_radius(z, container: str, radius: float, cone_wall_angle_deg: float, particle_radius: float,
                     n_facets: int, gap: float = 0.02):
    """Largest distance from the axis of a sphere centre at height z that does not touch the
    inscribed-polygon wall (horizontal gap r for the cylinder, r / sin(alpha) for the cone)."""
    shrink = math.cos(math.pi / n_facets)
    r_need = particle_radius * (1.0 + gap)
    if container == "cylinder":
        return np.full(np.shape(z), radius * shrink - r_need)
    a = math.radians(cone_wall_angle_deg)
    # the inscribed polygon's wall at height z is at shrink * R(z); the sphere touches the
    # inclined wall when its horizontal distance is below r / sin(alpha)
    return container_wall_radius(z, container, radius, cone_wall_angle_deg) * shrink - r_need / math.sin(a)


def heap_lattice_points(container: str, radius: float, cone_wall_angle_deg: float, fill_height: float,
                        particle_diameter: float, spacing_factor: float, jitter: float, n_facets: int,
                        rng: np.random.RandomState, existing: Optional[np.ndarray] = None,
                        gap: float = 0.02, floor: float = 0.0) -> np.ndarray:
    """Jittered simple-cubic insertion points (n, 3) inside the container from ``floor`` (the
    top of the base) up to ``fill_height``; in top-up rounds, points that would overlap
    ``existing`` particles are dropped."""
    d = particle_diameter
    r = 0.5 * d
    s = spacing_factor * d
    xs = np.arange(-radius, radius + 1e-12, s)
    zs = np.arange(floor + r * (1 + gap) + jitter * d, fill_height - r + 1e-12, s)
    if zs.size == 0:
        return np.zeros((0, 3))
    X, Y, Z = np.meshgrid(xs, xs, zs, indexing="ij")
    pts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    if jitter > 0:
        pts = pts + rng.uniform(-jitter * d, jitter * d, size=pts.shape)
    rr = np.hypot(pts[:, 0], pts[:, 1])
    keep = rr <= clearance_radius(pts[:, 2], container, radius, cone_wall_angle_deg, r, n_facets, gap)
    keep &= (pts[:, 2] >= floor + r * (1 + gap)) & (pts[:, 2] <= fill_height - r)
    pts = pts[keep]
    if existing is not None and len(existing) and len(pts):
        from scipy.spatial import cKDTree
        dist, _ = cKDTree(existing).query(pts, k=1)
        pts = pts[dist >= d * (1.0 + gap)]
    return pts


def count_outside_container(pos: np.ndarray, container: str, radius: float, cone_wall_angle_deg: float,
                            particle_radius: float, tolerance: float, z_shift: float = 0.0) -> int:
    """Particle centres beyond the container wall by more than ``tolerance * r`` (leak check
    while the particles are confined); ``z_shift`` is how far the container has been lifted."""
    rr = np.hypot(pos[:, 0], pos[:, 1])
    z = pos[:, 2] - z_shift
    wall = container_wall_radius(np.clip(z, 0.0, None), container, radius, cone_wall_angle_deg)
    if container == "cone":
        slack = tolerance * particle_radius / math.sin(math.radians(cone_wall_angle_deg))
        inside_z = z < radius * math.tan(math.radians(cone_wall_angle_deg))
    else:
        slack = tolerance * particle_radius
        inside_z = z >= 0.0
    return int(np.count_nonzero(inside_z & (rr > wall + slack)))


def rough_base_points(plate_radius: float, particle_diameter: float, spacing: float, jitter: float,
                      rng: np.random.RandomState) -> np.ndarray:
    """Centres (n, 3) of the rough base: a hexagonal layer of spacing ``spacing * d`` with a
    random in-plane jitter of ``jitter * d``, resting on the plate (z = d / 2), inside
    ``plate_radius``. With spacing 1.25 the gaps (<= 0.45 d) are too narrow for a particle to
    reach the plate, and the pockets stop particles rolling."""
    d = particle_diameter
    s = spacing * d
    n = int(math.ceil(plate_radius / s)) + 1
    i, j = np.meshgrid(np.arange(-n, n + 1), np.arange(-2 * n, 2 * n + 1), indexing="ij")
    x = (i + 0.5 * (j % 2)) * s
    y = j * s * math.sqrt(0.75)
    pts = np.column_stack([x.ravel(), y.ravel()])
    if jitter > 0:
        pts = pts + rng.uniform(-jitter * d, jitter * d, size=pts.shape)
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= plate_radius - 0.5 * d]
    return np.column_stack([pts, np.full(len(pts), 0.5 * d)])


def random_base_points(plate_radius: float, particle_diameter: float, coverage: float,
                       rng: np.random.RandomState, min_gap: float = 0.02) -> np.ndarray:
    """Centres (n, 3) of a disordered rough base: random sequential addition of non-overlapping
    particles resting on the plate (z = d / 2) inside ``plate_radius`` until the area
    ``coverage`` is reached (the jamming limit of random sequential addition is 0.547) or the
    attempts run out. Its pockets differ in shape and depth, so no ordered packing grows on it."""
    from scipy.spatial import cKDTree
    d = particle_diameter
    r_max = plate_radius - 0.5 * d
    target = int(coverage * (r_max / (0.5 * d)) ** 2)
    pts = np.zeros((0, 2))
    tree = None
    batch = max(64, target // 4)
    for _ in range(200):
        if len(pts) >= target:
            break
        rr = r_max * np.sqrt(rng.uniform(0, 1, batch))
        ph = rng.uniform(0, 2 * math.pi, batch)
        cand = np.column_stack([rr * np.cos(ph), rr * np.sin(ph)])
        accepted = []
        for c in cand:
            if tree is not None and tree.query(c, k=1)[0] < d * (1 + min_gap):
                continue
            if accepted and np.min(np.hypot(*(np.asarray(accepted) - c).T)) < d * (1 + min_gap):
                continue
            accepted.append(c)
            if len(pts) + len(accepted) >= target:
                break
        if accepted:
            pts = np.vstack([pts, np.asarray(accepted)])
            tree = cKDTree(pts)
    return np.column_stack([pts, np.full(len(pts), 0.5 * d)])

"""Pure geometry of a tube domain: tube, optional straight head, optional funnel (no YADE).

Tube frame: z is the tube axis, the orifice plate is at z = 0, the measuring tube spans
0 <= z <= L (its wall is cut into the sampling segments), a straight reservoir head of the
tube's radius may continue it up to L + H_h, and a conical funnel may span
L + H_h <= z <= L + H_h + H_f with its radius growing from R_t to R_f. The batch scene uses
tube + funnel (H_h = 0), the recirculating short tube tube + head (H_f = 0). Used by the
scene (facets, leak checks, sampling bins, volumes, areas) and by the tests.

Polygon walls: the scene builds tube, head and funnel as regular polygons with
``polygon_sides`` = n sides whose vertices lie on the nominal radius R (``facetCylinder``,
``facetCone``). Every container volume and wall area here is the one of that polygon, not of the
circle: cross-section A_n = (n/2) R^2 sin(2 pi / n) (24 sides: 0.98862 pi R^2, 12: 0.95493),
perimeter P_n = 2 n R sin(pi / n) (24: 0.99715 x 2 pi R). ``polygon_sides = 0`` is the exact
circle (for analytic checks). Packing fractions and wall stresses divided by these are those of
the walls actually simulated.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Tuple

import numpy as np


def polygon_area_fraction(n: int) -> float:
    """A_n / (pi R^2) of a regular n-gon inscribed in the circle of radius R: n sin(2 pi/n) / (2 pi)
    (1 for n = 0, the circle)."""
    if n == 0:
        return 1.0
    if n < 3:
        raise ValueError(f"polygon_area_fraction: polygon_sides = {n!r}, allowed 0 (circle) or >= 3")
    return n * math.sin(2.0 * math.pi / n) / (2.0 * math.pi)


def polygon_perimeter_fraction(n: int) -> float:
    """P_n / (2 pi R) of the inscribed regular n-gon: n sin(pi/n) / pi (1 for n = 0)."""
    if n == 0:
        return 1.0
    if n < 3:
        raise ValueError(f"polygon_perimeter_fraction: polygon_sides = {n!r}, allowed 0 (circle) or >= 3")
    return n * math.sin(math.pi / n) / math.pi


def polygon_disc_area(n: int, circumradius: float, rho):
    """Area (m^2) of the regular n-gon with vertices on ``circumradius`` intersected with the
    coaxial disc of radius ``rho`` (array). With apothem h = R cos(pi/n): pi rho^2 for rho <= h,
    A_n for rho >= R, and in between, per half-sector of angle alpha = pi/n, with the circle
    meeting the side at beta = arccos(h / rho):
        a = h^2 tan(beta) / 2 + rho^2 (alpha - beta) / 2,   area = 2 n a.
    n = 0: the circle, pi min(rho, R)^2."""
    rho = np.asarray(rho, dtype=float)
    if n == 0:
        return math.pi * np.minimum(rho, circumradius) ** 2
    if n < 3:
        raise ValueError(f"polygon_disc_area: polygon_sides = {n!r}, allowed 0 (circle) or >= 3")
    alpha = math.pi / n
    h = circumradius * math.cos(alpha)
    r = np.clip(rho, 0.0, circumradius)
    beta = np.arccos(np.clip(h / np.maximum(r, 1e-300), -1.0, 1.0))
    partial = 2 * n * (0.5 * h * h * np.tan(beta) + 0.5 * r * r * (alpha - beta))
    return np.where(r <= h, math.pi * r * r, partial)


@dataclass(frozen=True)
class Domain:
    tube_radius: float
    tube_length: float
    funnel_radius: float
    funnel_height: float
    wall_segments: int
    slab_height: float
    head_height: float = 0.0
    polygon_sides: int = 0

    @classmethod
    def from_params(cls, p: Dict, d: Dict) -> "Domain":
        return cls(tube_radius=d["tube_radius"], tube_length=p["tube_length"],
                   funnel_radius=d["funnel_radius"], funnel_height=d["funnel_height"],
                   wall_segments=p["wall_segments"], slab_height=d["slab_height"],
                   head_height=d.get("head_height", 0.0), polygon_sides=int(p["facets_per_circle"]))

    @property
    def top(self) -> float:
        return self.tube_length + self.head_height + self.funnel_height

    @property
    def straight_top(self) -> float:
        """Top of the straight part (tube + head), where the funnel (if any) begins."""
        return self.tube_length + self.head_height

    def wall_radius(self, z):
        """Inner wall radius at height z (m); the funnel radius above the straight part."""
        z = np.asarray(z, dtype=float)
        if self.funnel_height <= 0:
            return np.full(z.shape, self.tube_radius)
        cone = self.tube_radius + (z - self.straight_top) * (self.funnel_radius - self.tube_radius) / self.funnel_height
        return np.where(z <= self.straight_top, self.tube_radius, np.minimum(cone, self.funnel_radius))

    def segment_edges(self) -> Tuple[np.ndarray, np.ndarray]:
        """Axial tube-wall segments (bottom first): lower and upper z (m)."""
        e = np.linspace(0.0, self.tube_length, self.wall_segments + 1)
        return e[:-1], e[1:]

    def segment_areas(self) -> np.ndarray:
        """Inner wall area of each tube segment: the polygon's perimeter x height (m^2)."""
        lo, hi = self.segment_edges()
        return 2.0 * math.pi * self.tube_radius * polygon_perimeter_fraction(self.polygon_sides) * (hi - lo)

    def slab_edges(self) -> np.ndarray:
        """Edges of the axial sampling slabs from z = 0 to the funnel top (last slab may be thinner)."""
        n = int(math.ceil(self.top / self.slab_height - 1e-9))
        e = np.arange(n + 1) * self.slab_height
        e[-1] = min(e[-1], self.top)
        return e

    def slab_volumes(self) -> np.ndarray:
        """Container volume of each slab: the polygon prism in the tube, the polygon frustum in
        the funnel (m^3)."""
        e = self.slab_edges()
        return np.array([self._container_volume(a, b) for a, b in zip(e[:-1], e[1:])])

    def _container_volume(self, a: float, b: float) -> float:
        vol = 0.0
        lt = self.straight_top
        if a < lt:
            vol += math.pi * self.tube_radius ** 2 * (min(b, lt) - a)
        if b > lt:
            z0, z1 = max(a, lt), b
            r0, r1 = float(self.wall_radius(z0)), float(self.wall_radius(z1))
            vol += math.pi * (z1 - z0) * (r0 * r0 + r0 * r1 + r1 * r1) / 3.0
        return vol * polygon_area_fraction(self.polygon_sides)    # similar polygons: one factor

    def volume(self, z_top: float) -> float:
        """Container volume from the plate up to z_top (m^3)."""
        return self._container_volume(0.0, min(z_top, self.top))


def sphere_below_plane_volume(center_z, radius, plane_z):
    """Volume of a sphere below the plane z = plane_z (spherical cap, exact), vectorised:
    V = pi u^2 (3 r - u) / 3 with u = clip(plane_z - (z_c - r), 0, 2 r)."""
    u = np.clip(np.asarray(plane_z) - (np.asarray(center_z) - radius), 0.0, 2.0 * np.asarray(radius))
    return math.pi * u * u * (3.0 * np.asarray(radius) - u) / 3.0


def sphere_slab_volumes(center_z: np.ndarray, radius: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Exact volume of each sphere inside each slab [edges[k], edges[k+1]]: shape (n, n_slabs)."""
    cz = np.asarray(center_z, dtype=float)[:, None]
    r = np.asarray(radius, dtype=float)[:, None]
    below = sphere_below_plane_volume(cz, r, np.asarray(edges, dtype=float)[None, :])
    return np.diff(below, axis=1)


def free_surface_height(slab_lower: np.ndarray, slab_upper: np.ndarray, solid_volume: np.ndarray,
                        slab_volume: np.ndarray, phi_reference: float, level: float = 0.5) -> float:
    """Height (m) of the bed's free surface from one row of slab samples: the highest height at
    which the slab packing fraction, interpolated linearly between slab mid-heights, falls
    through ``level`` * ``phi_reference`` (dilute particles falling above the bed stay below
    that level and do not count). NaN if no slab reaches the level."""
    mid = 0.5 * (np.asarray(slab_lower, float) + np.asarray(slab_upper, float))
    phi = np.asarray(solid_volume, float) / np.asarray(slab_volume, float)
    thr = level * phi_reference
    dense = np.nonzero(phi >= thr)[0]
    if not dense.size:
        return float("nan")
    k = int(dense[-1])
    if k + 1 >= phi.size:
        return float(slab_upper[-1])
    f = (phi[k] - thr) / (phi[k] - phi[k + 1]) if phi[k] != phi[k + 1] else 0.0
    return float(mid[k] + f * (mid[k + 1] - mid[k]))


def boundary_crossings(z_before: np.ndarray, z_after: np.ndarray, edges: np.ndarray):
    """Particle centres crossing each horizontal boundary ``edges[b]`` between two checks:
    (downward, upward) counts, int64 arrays of len(edges).

    A centre crosses boundary b downward when z_before >= e_b > z_after and upward when
    z_before < e_b <= z_after (the orifice convention: z >= 0 is above the plate), so a
    particle moving several slabs in one interval is counted at every boundary it passes.
    Vectorised with a difference array: for a downward mover the crossed boundaries are the
    index range [#(e <= z_after), #(e <= z_before))."""
    e = np.asarray(edges, dtype=float)
    zb, za = np.asarray(z_before, dtype=float), np.asarray(z_after, dtype=float)
    if zb.shape != za.shape:
        raise ValueError(f"boundary_crossings: z_before {zb.shape} and z_after {za.shape} differ in shape")
    nb = np.searchsorted(e, zb, side="right")
    na = np.searchsorted(e, za, side="right")
    out = []
    for lo, hi in ((na, nb), (nb, na)):          # downward: [na, nb); upward: [nb, na)
        m = hi > lo
        diff = np.zeros(e.size + 1, dtype=np.int64)
        np.add.at(diff, lo[m], 1)
        np.add.at(diff, hi[m], -1)
        out.append(np.cumsum(diff)[:-1])
    return out[0], out[1]

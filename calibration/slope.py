"""Angle of repose from a heap's particle positions. Pure numpy (tested on synthetic heaps).

Method (free-surface slope):

1. The heap axis is the horizontal centre of mass of the particles (or a given point);
   every particle gets a radius r and an azimuth from it.
2. Surface particles: the plane is cut into square cells of side ``bin_width`` (one particle
   diameter by default); the highest particle centre of each cell is a surface particle. Its
   azimuth puts it into one of ``n_sectors`` sectors.
3. Heap height H = highest surface centre + particle radius (above the plate z = 0). The toe
   (below ``toe_exclusion * H``: the curved foot and particles lying loose on the plate) and
   the apex (above ``(1 - apex_exclusion) * H``: the rounded top, where a sector holds few
   points) are excluded. The height window is turned into a radial window [r_in, r_out]
   through a pooled line fit of the points inside it (two passes), and the points are then
   selected by radius: selecting them by height, the fitted variable, would bias every
   slope towards zero (truncation bias; 1-4 degrees on small synthetic heaps).
4. On each sector (one flank at that azimuth) a straight line z = a + b r is fitted to the
   remaining surface points; the flank angle is atan(-b).
5. The heap's angle is the mean over the fitted sectors; its spread is their standard
   deviation and its 95 % interval t_{0.975, n-1} * sd / sqrt(n) (sectors hold disjoint
   particles; neighbouring sectors of one heap are not fully independent, so this interval
   describes the azimuthal scatter of one heap, not heap-to-heap scatter: that needs seeds).

Also reported: the pooled fit of all sectors' points, and the centre-of-mass estimate of a
solid cone: z_com = H / 4 and <r^2> = 3 R^2 / 10, so tan(theta) = 4 z_com / sqrt(10 <r^2> / 3)
(biased by the toe and a rounded apex; given for comparison only).
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Sequence

import numpy as np


from tubeflow.core.stats import t975  # noqa: E402,F401  (the one statistics module)


def com_angle_deg(pos: np.ndarray, axis_xy: Optional[Sequence[float]] = None) -> float:
    """Centre-of-mass estimate of the angle of a conical heap on the plate z = 0 (degrees)."""
    pos = np.asarray(pos, dtype=float)
    cx, cy = (pos[:, 0].mean(), pos[:, 1].mean()) if axis_xy is None else axis_xy
    r2 = (pos[:, 0] - cx) ** 2 + (pos[:, 1] - cy) ** 2
    zc = float(pos[:, 2].mean())
    base = math.sqrt(10.0 * float(r2.mean()) / 3.0)
    return math.degrees(math.atan2(4.0 * zc, base))


def surface_cells(pos: np.ndarray, n_sectors: int, bin_width: float,
                  axis_xy: Optional[Sequence[float]] = None) -> Dict[str, np.ndarray]:
    """The highest particle of each square cell (side ``bin_width``) of a horizontal grid
    centred on the axis: index, sector (by the particle's azimuth), radius, height.

    Square cells have the same area everywhere, so every surface point is the top of about
    the same number of particle columns and lies the same distance below the free surface on
    average, at any radius (cells of constant angle and radial width would hold more columns
    far from the axis and bias the slope low)."""
    pos = np.asarray(pos, dtype=float)
    cx, cy = (pos[:, 0].mean(), pos[:, 1].mean()) if axis_xy is None else axis_xy
    dx, dy = pos[:, 0] - cx, pos[:, 1] - cy
    r = np.hypot(dx, dy)
    phi = np.mod(np.arctan2(dy, dx), 2 * math.pi)
    sector = np.minimum((phi / (2 * math.pi) * n_sectors).astype(np.int64), n_sectors - 1)
    ix = np.floor(dx / bin_width + 0.5).astype(np.int64)
    iy = np.floor(dy / bin_width + 0.5).astype(np.int64)
    ix -= ix.min()
    iy -= iy.min()
    cell = ix * (int(iy.max()) + 1) + iy
    # highest z per cell: sort by cell, then by z descending; the first of each cell wins
    order = np.lexsort((-pos[:, 2], cell))
    first = np.ones(order.size, dtype=bool)
    first[1:] = cell[order][1:] != cell[order][:-1]
    idx = order[first]
    return dict(index=idx, sector=sector[idx], r=r[idx], z=pos[idx, 2], azimuth=phi[idx],
                axis_x=float(cx), axis_y=float(cy))


def _line_fit(r: np.ndarray, z: np.ndarray):
    """z = a + b r by least squares; returns a, b, stderr(b)."""
    A = np.column_stack([np.ones_like(r), r])
    coef, *_ = np.linalg.lstsq(A, z, rcond=None)
    a, b = float(coef[0]), float(coef[1])
    n = r.size
    if n > 2:
        resid = z - (a + b * r)
        s2 = float(resid @ resid) / (n - 2)
        sxx = float(((r - r.mean()) ** 2).sum())
        se = math.sqrt(s2 / sxx) if sxx > 0 else float("nan")
    else:
        se = float("nan")
    return a, b, se


def measure_angle(pos: np.ndarray, particle_radius: float, n_sectors: int = 12, bin_width: Optional[float] = None,
                  apex_exclusion: float = 0.25, toe_exclusion: float = 0.15, min_points_per_sector: int = 3,
                  axis_xy: Optional[Sequence[float]] = None) -> Dict[str, object]:
    """Angle of repose of the heap formed by particle centres ``pos`` (n, 3) on the plate z = 0.

    Returns a dict: ``angle_deg`` (mean over fitted sectors), ``angle_spread_deg`` (sd over
    sectors), ``angle_ci95_deg``, ``angle_pooled_deg``, ``angle_com_deg``, ``heap_height``,
    ``n_sectors_fitted``, ``sectors`` (list of per-sector dicts), ``surface`` (arrays of the
    surface points with a ``used`` flag), ``window`` (z range of the fit), ``ok`` and
    ``message``.
    """
    pos = np.asarray(pos, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3 or len(pos) < 10:
        raise ValueError(f"measure_angle needs an (n >= 10, 3) array of positions, got shape {pos.shape}")
    bw = bin_width or 2.0 * particle_radius
    cells = surface_cells(pos, n_sectors, bw, axis_xy)
    height = float(cells["z"].max()) + particle_radius
    z_lo, z_hi = toe_exclusion * height, (1.0 - apex_exclusion) * height
    # The window is defined in height but applied in radius: selecting points on z (the fitted
    # variable) would bias the slope towards zero. A pooled fit of the points in the z window
    # maps it to radii; two passes.
    rs, zs = cells["r"], cells["z"]
    used = (zs >= z_lo) & (zs <= z_hi)
    r_in, r_out = 0.0, float(rs.max())
    for _ in range(2):
        if used.sum() < 3 or np.ptp(rs[used]) <= 0:
            break
        a, b, _ = _line_fit(rs[used], zs[used])
        if b >= 0:
            break
        r_in, r_out = max(0.0, (z_hi - a) / b), max(0.0, (z_lo - a) / b)
        used = (rs >= r_in) & (rs <= r_out)
    sectors = []
    for k in range(n_sectors):
        m = used & (cells["sector"] == k)
        row = dict(sector=k, azimuth_deg=(k + 0.5) * 360.0 / n_sectors, n_points=int(m.sum()),
                   angle_deg=float("nan"), slope=float("nan"), intercept=float("nan"),
                   slope_stderr=float("nan"), r_min=float("nan"), r_max=float("nan"))
        if m.sum() >= min_points_per_sector and np.ptp(cells["r"][m]) > 0:
            a, b, se = _line_fit(cells["r"][m], cells["z"][m])
            row.update(angle_deg=math.degrees(math.atan(-b)), slope=b, intercept=a, slope_stderr=se,
                       r_min=float(cells["r"][m].min()), r_max=float(cells["r"][m].max()))
        else:
            used[m] = False
        sectors.append(row)
    angles = np.array([s["angle_deg"] for s in sectors])
    good = np.isfinite(angles)
    n_fit = int(good.sum())
    out = dict(heap_height=height, window=(z_lo, z_hi), radial_window=(r_in, r_out), n_sectors=n_sectors, n_sectors_fitted=n_fit,
               sectors=sectors, bin_width=bw, axis_xy=(cells["axis_x"], cells["axis_y"]),
               angle_com_deg=com_angle_deg(pos, (cells["axis_x"], cells["axis_y"])),
               surface=dict(index=cells["index"], sector=cells["sector"], r=cells["r"], z=cells["z"],
                            azimuth=cells["azimuth"], used=used))
    if n_fit < max(3, n_sectors // 2):
        out.update(ok=False, message=f"only {n_fit} of {n_sectors} sectors have >= {min_points_per_sector} "
                                     f"surface points between z = {z_lo:.3g} and {z_hi:.3g} m",
                   angle_deg=float("nan"), angle_spread_deg=float("nan"), angle_ci95_deg=float("nan"),
                   angle_pooled_deg=float("nan"))
        return out
    a_good = angles[good]
    sd = float(a_good.std(ddof=1))
    _, b_all, _ = _line_fit(cells["r"][used], cells["z"][used])
    out.update(ok=True, message="", angle_deg=float(a_good.mean()), angle_spread_deg=sd,
               angle_ci95_deg=t975(n_fit - 1) * sd / math.sqrt(n_fit),
               angle_pooled_deg=math.degrees(math.atan(-b_all)))
    return out


# ------------------------------------------------------------------------ synthetic heaps
def synthetic_heap(angle_deg: float, base_radius: float, particle_diameter: float, rng: np.random.RandomState,
                   noise: float = 0.1, apex_rounding: float = 0.0, toe_particles: int = 0,
                   spacing: float = 1.0) -> np.ndarray:
    """A point cloud of a conical heap with a known angle (for tests).

    Jittered points on alternately shifted square layers (spacing ``spacing * d``, layer
    distance ``sqrt(3)/2 * spacing * d``, Gaussian jitter ``noise * d``) whose centres lie
    below the cone z = (R - r) tan(theta) and at least d/2 above the plate.
    ``apex_rounding`` (a fraction of R) replaces the tip inside r_c = apex_rounding * R by the
    parabola that meets the cone with the same value and slope at r_c (the top drops by
    r_c tan(theta) / 2). ``toe_particles`` scatters loose particles on the plate within 4 d
    outside the foot."""
    d = particle_diameter
    t = math.tan(math.radians(angle_deg))
    H = base_radius * t
    s = spacing * d
    dz = s * math.sqrt(0.75)
    xs = np.arange(-base_radius, base_radius + 1e-12, s)
    zs = np.arange(0.5 * d, H + 1e-12, dz)
    X, Y, Z = np.meshgrid(xs, xs, zs, indexing="ij")
    shift = (np.round((Z - 0.5 * d) / dz) % 2) * 0.5 * s
    pts = np.column_stack([(X + shift).ravel(), (Y + shift).ravel(), Z.ravel()])
    pts = pts + rng.normal(0.0, noise * d, size=pts.shape)
    r = np.hypot(pts[:, 0], pts[:, 1])
    surface = (base_radius - r) * t
    if apex_rounding > 0:
        rc = apex_rounding * base_radius
        cap = H - 0.5 * t * rc - t * r ** 2 / (2 * rc)
        surface = np.where(r < rc, cap, surface)
    pts = pts[(pts[:, 2] <= surface) & (pts[:, 2] >= 0.5 * d - 3 * noise * d)]
    pts[:, 2] = np.maximum(pts[:, 2], 0.5 * d)
    if toe_particles:
        phi = rng.uniform(0, 2 * math.pi, toe_particles)
        rr = base_radius + rng.uniform(0.0, 4 * d, toe_particles)
        toe = np.column_stack([rr * np.cos(phi), rr * np.sin(phi), np.full(toe_particles, 0.5 * d)])
        pts = np.vstack([pts, toe])
    return pts

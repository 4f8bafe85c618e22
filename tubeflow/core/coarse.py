"""Coarse-graining geometry: rings thinner near the wall and exact sphere volumes in rings.

Core layer, no YADE.

The scene uses these to write ``/ring_samples`` at every sample (per ring: the exact solid
volume of the spheres whose centre lies in the axial measuring zone, and its axial momentum
density), and :mod:`postproc` uses the same functions for its snapshot-based packing
profiles, so scene and analysis share one definition of a ring and of "the sphere's volume
inside it".

Sphere (radius a, centre at distance s from the axis) ∩ cylinder of radius rho:

    V(s, a, rho) = ∫_{-a}^{a} L(sqrt(a² - h²), s, rho) dh

with L(c, s, rho) the area of the lens between a disc of radius c centred at distance s and
the disc of radius rho at the origin. The integrand is smooth except where the slice circle
becomes tangent to the cylinder, h = sqrt(a² - (rho ∓ s)²); the integral is split there and
each piece done, after a smoothstep change of variable, by 24-point Gauss–Legendre quadrature
(relative error below 1e-12: exact to rounding for practical purposes). A shell's volume is V(rho_2) - V(rho_1).
"""
from __future__ import annotations

import math  # noqa: F401

import numpy as np

from tubeflow.core.domain import polygon_disc_area


def ring_edges(tube_radius: float, particle_diameter: float, core_width: float = 0.5,
               wall_width: float = 0.25, wall_zone: float = 2.0) -> np.ndarray:
    """Ring edges (m) from the axis to the wall: rings ``core_width`` particle diameters wide
    in the core and ``wall_width`` wide within ``wall_zone`` diameters of the wall (the
    thesis' "annular rings, thinner near the wall"). The edges end at the tube radius."""
    for name, v in (("core_width", core_width), ("wall_width", wall_width), ("wall_zone", wall_zone)):
        if not v > 0:
            raise ValueError(f"ring_edges: {name} = {v!r} must be > 0 (in particle diameters)")
    d = particle_diameter
    r_zone = max(tube_radius - wall_zone * d, 0.0)
    n_core = max(1, int(round(r_zone / (core_width * d)))) if r_zone > 0 else 0
    n_wall = max(1, int(round((tube_radius - r_zone) / (wall_width * d))))
    core = np.linspace(0.0, r_zone, n_core + 1) if n_core else np.array([0.0])
    wall = np.linspace(r_zone, tube_radius, n_wall + 1)
    return np.unique(np.concatenate([core, wall]))


_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)


def lens_area(c, s, rho):
    """Area of the intersection of a disc of radius c centred at distance s from the origin
    with the disc of radius rho centred at the origin (arrays broadcast)."""
    c, s, rho = np.broadcast_arrays(np.asarray(c, float), np.asarray(s, float), np.asarray(rho, float))
    out = np.zeros(c.shape)
    full = s <= np.abs(rho - c)
    out[full] = np.pi * np.minimum(c[full], rho[full]) ** 2
    part = (~full) & (s < c + rho) & (c > 0) & (rho > 0)
    if part.any():
        cc, ss, rr = c[part], s[part], rho[part]
        a1 = np.arccos(np.clip((ss * ss + cc * cc - rr * rr) / (2 * ss * cc), -1, 1))
        a2 = np.arccos(np.clip((ss * ss + rr * rr - cc * cc) / (2 * ss * rr), -1, 1))
        k = (-ss + cc + rr) * (ss + cc - rr) * (ss - cc + rr) * (ss + cc + rr)
        out[part] = cc * cc * a1 + rr * rr * a2 - 0.5 * np.sqrt(np.clip(k, 0, None))
    return out


def sphere_cylinder_volume(centre_distance, sphere_radius, cylinder_radius):
    """Exact volume (m³) of a sphere inside the infinite cylinder r < ``cylinder_radius``
    coaxial with the tube; the sphere's centre lies ``centre_distance`` from the axis
    (arrays broadcast). See the module docstring for the quadrature."""
    s, a, rho = np.broadcast_arrays(np.abs(np.asarray(centre_distance, float)),
                                    np.asarray(sphere_radius, float), np.asarray(cylinder_radius, float))
    out = np.zeros(s.shape)
    full = rho >= s + a
    out[full] = 4.0 / 3.0 * np.pi * a[full] ** 3
    part = (~full) & (rho > s - a) & (rho > 0)
    if not part.any():
        return out
    ss, aa, rr = s[part], a[part], rho[part]
    # breakpoints in h in [0, a]: tangency with |rho - s| (always here) and with rho + s (if < a)
    h1 = np.sqrt(np.clip(aa ** 2 - (rr - ss) ** 2, 0, None))
    h2 = np.where(rr + ss < aa, np.sqrt(np.clip(aa ** 2 - (rr + ss) ** 2, 0, None)), 0.0)
    total = np.zeros(ss.shape)
    # smoothstep map h = lo + (hi - lo)(3u² - 2u³) on each piece: the (h - h_k)^(3/2) tangency
    # behaviour at the piece ends becomes analytic in u, so Gauss-Legendre converges fast
    u = 0.5 * (_GL_X + 1.0)
    hmap, dh = 3 * u ** 2 - 2 * u ** 3, 6 * u * (1 - u)
    for lo, hi in ((np.zeros_like(h2), h2), (h2, h1), (h1, aa)):
        span = hi - lo
        h = lo[:, None] + span[:, None] * hmap[None, :]
        c = np.sqrt(np.clip(aa[:, None] ** 2 - h ** 2, 0, None))
        total += 0.5 * span * np.sum((_GL_W * dh)[None, :] * lens_area(c, ss[:, None], rr[:, None]), axis=1)
    out[part] = 2.0 * total  # symmetric in h
    return out


def sphere_annulus_volumes(centre_distance, sphere_radius, edges) -> np.ndarray:
    """(n_spheres, n_rings) exact volumes of each sphere inside each shell
    edges[j] <= r < edges[j+1] (m³)."""
    s = np.asarray(centre_distance, float).ravel()
    a = np.broadcast_to(np.asarray(sphere_radius, float), s.shape).ravel()
    e = np.asarray(edges, float)
    V = sphere_cylinder_volume(s[:, None], a[:, None], e[None, :])
    return np.diff(V, axis=1)


def ring_volumes(edges, height: float, polygon_sides: int = 0, wall_radius: float = 0.0) -> np.ndarray:
    """Container volume (m^3) of each ring edges[j] <= r < edges[j+1] over ``height``: the
    annulus, or with ``polygon_sides`` = n > 0 the annulus inside the regular n-gon whose
    vertices lie on ``wall_radius`` (the tube the scene builds; only rings reaching beyond the
    polygon's apothem differ, :func:`tubeflow.core.domain.polygon_disc_area`)."""

    e = np.asarray(edges, float)
    if polygon_sides == 0:
        return np.pi * (e[1:] ** 2 - e[:-1] ** 2) * height
    if not wall_radius > 0:
        raise ValueError(f"ring_volumes: wall_radius = {wall_radius!r} must be > 0 with polygon_sides = {polygon_sides}")
    return np.diff(polygon_disc_area(polygon_sides, wall_radius, e)) * height


def ring_sample(pos: np.ndarray, vel: np.ndarray, radii: np.ndarray, edges: np.ndarray, z_lower: float,
                z_upper: float) -> dict:
    """One ``/ring_samples`` row: per ring, for the spheres whose centre lies in the measuring
    zone z_lower <= z < z_upper, the centre count, the exact solid volume sum_i V_i,ring and the
    axial volume-velocity sum_i V_i,ring vz_i (V_i,ring: the part of sphere i inside the ring,
    :func:`sphere_annulus_volumes`; axially the spheres are selected by centre, whose edge
    effects cancel on average). phi_ring = solid_volume / ring_volume, and the volume-weighted
    axial velocity of the ring = axial_volume_velocity / solid_volume."""
    e = np.asarray(edges, float)
    sel = (pos[:, 2] >= z_lower) & (pos[:, 2] < z_upper)
    n_r = e.size - 1
    if not sel.any():
        zero = np.zeros(n_r)
        return dict(count=np.zeros(n_r, dtype=np.int32), solid_volume=zero, axial_volume_velocity=zero.copy())
    s = np.hypot(pos[sel, 0], pos[sel, 1])
    V = sphere_annulus_volumes(s, np.asarray(radii, float)[sel], e)
    ring = np.clip(np.searchsorted(e, s, side="right") - 1, 0, n_r - 1)
    return dict(count=np.bincount(ring, minlength=n_r).astype(np.int32), solid_volume=V.sum(axis=0),
                axial_volume_velocity=(V * vel[sel, 2][:, None]).sum(axis=0))

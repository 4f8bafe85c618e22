"""Synthetic sample files with planted answers, written with the scene's own writer
(:class:`tubeflow.core.h5io.SampleWriter`) so they follow ``docs/hdf5-schema.md`` exactly.

Building blocks (all SI):
* :func:`geometry` / :func:`geometry_arrays` — ``/geometry`` attributes and datasets
* generators of table columns: :func:`orifice_crossings`, :func:`plane_crossings`,
  :func:`wall_samples`, :func:`slab_samples`, :func:`system_samples`, :func:`snapshot_tables`
* :func:`write_samples` — one ``samples.h5`` (optionally left "running", as a killed run)
* :func:`write_run` / :func:`write_sweep` — run folders with ``summary.json``
"""
from __future__ import annotations

import json
import math
import os
from typing import Callable, Dict, Optional, Sequence

import numpy as np

from tubeflow.core import schema
from tubeflow.core.h5io import SampleWriter

DENSITY = 3934.06
G = 9.81


def particle_mass(d: float, density: float = DENSITY) -> float:
    return density * math.pi * d ** 3 / 6.0


def geometry(tube_diameter=0.010, tube_length=0.030, orifice_diameter=float("nan"),
             particle_diameter=0.001, density=DENSITY, gravity=(0.0, 0.0, -G),
             funnel_diameter=0.020, funnel_wall_angle=60.0) -> Dict[str, float]:
    funnel_height = (funnel_diameter - tube_diameter) / 2 * math.tan(math.radians(funnel_wall_angle))
    return dict(tube_diameter=tube_diameter, tube_length=tube_length, orifice_diameter=orifice_diameter,
                funnel_diameter=funnel_diameter, funnel_height=funnel_height,
                funnel_wall_angle=funnel_wall_angle, tube_inclination=0.0,
                particle_diameter=particle_diameter, density=density,
                gravity_x=gravity[0], gravity_y=gravity[1], gravity_z=gravity[2])


def geometry_arrays(geo: Dict[str, float], n_segments: int = 10, slab_height: Optional[float] = None,
                    n_funnel_slabs: int = 2, measuring_plane_heights: Sequence[float] = ()) -> Dict[str, np.ndarray]:
    L, D = geo["tube_length"], geo["tube_diameter"]
    h = slab_height or 2 * geo["particle_diameter"]
    zs = np.linspace(0.0, L, n_segments + 1)
    n_tube_slabs = int(round(L / h))
    zl = np.concatenate([np.arange(n_tube_slabs) * h, L + np.arange(n_funnel_slabs) * h])
    zu = zl + h
    vol = np.pi * (D / 2) ** 2 * h * np.ones_like(zl)
    t = math.tan(math.radians(geo["funnel_wall_angle"]))
    for i in range(n_tube_slabs, zl.size):  # cone frustum above the tube
        r1 = D / 2 + (zl[i] - L) / t
        r2 = D / 2 + (zu[i] - L) / t
        vol[i] = math.pi * h / 3 * (r1 * r1 + r1 * r2 + r2 * r2)
    planes = list(measuring_plane_heights) or [L / 2]
    return dict(wall_segment_z_lower=zs[:-1], wall_segment_z_upper=zs[1:],
                wall_segment_area=np.pi * D * np.diff(zs), slab_z_lower=zl, slab_z_upper=zu,
                slab_volume=vol, measuring_plane_heights=np.asarray(planes, dtype=float))


# ---------------------------------------------------------------------------------------
# column generators
# ---------------------------------------------------------------------------------------
def crossing_times(rate: Callable[[np.ndarray], np.ndarray], t0: float, t1: float, mass: float,
                   rng: np.random.Generator, regular: float = 0.0) -> np.ndarray:
    """Crossing times of an inhomogeneous Poisson stream whose mean *mass* rate is
    ``rate(t)`` (kg/s), particles of ``mass``. ``regular`` in [0, 1) makes the stream more
    regular than Poisson (gamma-distributed gaps with shape 1/(1-regular))."""
    grid = np.linspace(t0, t1, 20001)
    lam = np.concatenate([[0.0], np.cumsum(0.5 * (rate(grid[1:]) + rate(grid[:-1])) * np.diff(grid))]) / mass
    shape = 1.0 / (1.0 - regular)
    n_max = int(lam[-1] * 1.2 + 50)
    u = np.cumsum(rng.gamma(shape, 1.0 / shape, size=n_max))
    u = u[u < lam[-1]]
    return np.interp(u, lam, grid)


def orifice_crossings(times: np.ndarray, mass: float, orifice_diameter: float,
                      rng: np.random.Generator, step_dt: float = 1e-5) -> Dict[str, np.ndarray]:
    n = times.size
    rr = 0.5 * orifice_diameter * np.sqrt(rng.random(n))
    th = rng.random(n) * 2 * np.pi
    return dict(step=(times / step_dt).astype(np.int64), time=times, id=np.arange(n, dtype=np.int64),
                x=rr * np.cos(th), y=rr * np.sin(th), z=np.zeros(n), vx=np.zeros(n), vy=np.zeros(n),
                vz=-0.3 - 0.05 * rng.random(n), mass=np.full(n, mass))


def plane_crossings(profile: Callable[[np.ndarray], np.ndarray], tube_radius: float, radius: float,
                    duration: float, n_crossings: int, rng: np.random.Generator, plane: int = 0,
                    rel_noise: float = 0.05, t0: float = 0.0) -> Dict[str, np.ndarray]:
    """Crossings of a plane by particles whose time-averaged downward speed at radius r is
    ``profile(r)``: the number density is uniform over the cross-section r <= R - radius, the
    crossing rate is flux-weighted (∝ r · v(r)), each speed carries ``rel_noise`` scatter."""
    r_max = tube_radius - radius
    grid = np.linspace(0, r_max, 4001)
    w = grid * profile(grid)
    cdf = np.concatenate([[0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(grid))])
    r = np.interp(rng.random(n_crossings) * cdf[-1], cdf, grid)
    v = profile(r)
    # speeds drawn flux-weighted from a gamma distribution with mean v: a crossing-weighted
    # sample whose harmonic mean is exactly v (shape k: flux-weighted draw ~ Gamma(k+1, v/k))
    k = 1.0 / rel_noise ** 2
    speed = rng.gamma(k + 1, v / k)
    th = rng.random(n_crossings) * 2 * np.pi
    t = np.sort(t0 + rng.random(n_crossings) * duration)
    return dict(step=(t / 1e-5).astype(np.int64), time=t, plane=np.full(n_crossings, plane, dtype=np.int32),
                id=np.arange(n_crossings, dtype=np.int64), x=r * np.cos(th), y=r * np.sin(th), r=r,
                vx=np.zeros(n_crossings), vy=np.zeros(n_crossings), vz=-speed,
                direction=np.full(n_crossings, -1, dtype=np.int8), radius=np.full(n_crossings, radius))


def wall_samples(times: np.ndarray, arrays: Dict[str, np.ndarray], normal_stress: Callable, shear_stress: Callable,
                 rng: np.random.Generator, rel_noise: float = 0.02, contact_count: Optional[np.ndarray] = None,
                 contact_area_each: float = 1e-8) -> Dict[str, np.ndarray]:
    """Wall table from stress profiles ``normal_stress(z)``, ``shear_stress(z)`` (Pa) at the
    segment mid-heights, with multiplicative noise per sample and segment."""
    zm = 0.5 * (arrays["wall_segment_z_lower"] + arrays["wall_segment_z_upper"])
    area = arrays["wall_segment_area"]
    n, m = times.size, zm.size
    noise = lambda: 1 + rel_noise * rng.standard_normal((n, m))
    if contact_count is None:
        contact_count = np.full(m, 50)
    cc = rng.poisson(np.broadcast_to(contact_count, (n, m))).astype(np.int32)
    return dict(step=(times / 1e-5).astype(np.int64), time=times,
                normal_force=normal_stress(zm)[None, :] * area[None, :] * noise(),
                shear_force=shear_stress(zm)[None, :] * area[None, :] * noise(),
                contact_count=cc, contact_area=cc * contact_area_each * noise(),
                plate_force=np.ones(n), funnel_normal_force=np.ones(n))


def slab_samples(times: np.ndarray, arrays: Dict[str, np.ndarray], packing: Callable, flow: Callable,
                 d: float) -> Dict[str, np.ndarray]:
    """Slab table from fields ``packing(z, t)`` (1) and ``flow(z, t)`` (downward volume flow
    rate, m³/s) on the slab mid-heights (broadcast over a (n_t, n_slabs) grid)."""
    zm = 0.5 * (arrays["slab_z_lower"] + arrays["slab_z_upper"])
    Z, T = np.meshgrid(zm, times)
    phi = packing(Z, T)
    vol = phi * arrays["slab_volume"][None, :]
    return dict(step=(times / 1e-5).astype(np.int64), time=times,
                count=np.round(vol / (np.pi * d ** 3 / 6)).astype(np.int32), solid_volume=vol,
                downward_volume_flow_rate=flow(Z, T))


def system_samples(times: np.ndarray, n_inserted: int = 1000, discharged: Optional[np.ndarray] = None) -> Dict[str, np.ndarray]:
    n = times.size
    dis = np.zeros(n, dtype=np.int64) if discharged is None else discharged.astype(np.int64)
    return dict(step=(times / 1e-5).astype(np.int64), time=times, n_present=n_inserted - dis, n_discharged=dis,
                kinetic_energy=np.full(n, 1e-6), max_overlap_pp=np.full(n, 0.01),
                max_overlap_pw=np.full(n, 0.01))


def snapshot_tables(frames: Sequence[Dict[str, np.ndarray]], times: Sequence[float]) -> Dict[str, Dict[str, np.ndarray]]:
    """``snapshot_index`` + ``snapshots`` tables from frames with x, y, z, radius (and
    optionally vx, vy, vz)."""
    starts, counts, cols = [], [], {c: [] for c in ("id", "x", "y", "z", "vx", "vy", "vz", "radius")}
    start = 0
    for fr in frames:
        n = len(fr["x"])
        starts.append(start)
        counts.append(n)
        start += n
        for c in cols:
            cols[c].append(np.asarray(fr.get(c, np.arange(n) if c == "id" else np.zeros(n))))
    times = np.asarray(times, dtype=float)
    return dict(snapshot_index=dict(step=(times / 1e-5).astype(np.int64), time=times,
                                    start=np.array(starts, dtype=np.int64), count=np.array(counts, dtype=np.int64)),
                snapshots={c: np.concatenate(v) for c, v in cols.items()})


# ---------------------------------------------------------------------------------------
# files and folders
# ---------------------------------------------------------------------------------------
def _schema_columns(table: str, cols: Dict[str, np.ndarray], n_segments: int, n_slabs: int,
                    n_rings: int = 0) -> Dict[str, object]:
    """The columns ``schema.TABLES[table]`` defines, from ``cols``; a column the generator
    does not provide is zero-filled (so the writer follows the current schema)."""
    n = len(next(iter(cols.values())))
    out = {}
    for c, (dt, _unit, _doc) in schema.TABLES[table]["columns"].items():
        if c in cols:
            v = np.asarray(cols[c])
        else:
            width = n_segments if (table, c) in schema.PER_SEGMENT else n_slabs if (table, c) in schema.PER_SLAB else \
                n_rings if (table, c) in schema.PER_RING else None
            v = np.array([""] * n, dtype=object) if dt == "str" else np.zeros((n,) if width is None else (n, width), dtype=dt)
        out[c] = v.tolist() if v.ndim > 1 else v
    return out


def write_samples(path: str, stage: str, geo: Dict[str, float], arrays: Dict[str, np.ndarray],
                  tables: Dict[str, Dict[str, np.ndarray]], status: str = "ok", seed: int = 1,
                  n_inserted: int = 1000) -> str:
    """Write ``samples.h5`` with the given tables (others stay empty). ``status='running'``
    leaves the file as a killed run would (no final status)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    n_segments = arrays["wall_segment_area"].size
    n_slabs = arrays["slab_volume"].size
    n_rings = int(arrays["ring_volume"].size) if "ring_volume" in arrays else 0
    prov = dict(parameters_json=json.dumps(dict(particle_diameter=geo["particle_diameter"])),
                yade_version="synthetic", python_version="3", git_commit="synthetic",
                tubeflow_version="0", seed=seed, dt=1e-5, stage=stage, n_inserted=n_inserted)
    w = SampleWriter(path, stage=stage, n_segments=n_segments, n_slabs=n_slabs, geometry=geo,
                     geometry_arrays=arrays, provenance=prov, n_rings=n_rings)
    for t, cols in tables.items():
        w.add_rows(t, **_schema_columns(t, cols, n_segments, n_slabs, n_rings))
    if status == "running":
        w.flush()
        w.f.close()
        w.f = None
    else:
        w.close(final_provenance=dict(status=status, stop_reason="synthetic"))
    return path


def write_run(folder: str, stage: str, geo, arrays, tables, summary: Dict[str, object], status: str = "ok") -> str:
    os.makedirs(folder, exist_ok=True)
    write_samples(os.path.join(folder, "samples.h5"), stage, geo, arrays, tables, status=status)
    summ = dict(status=status, **summary)
    with open(os.path.join(folder, "summary.json"), "w") as fh:
        json.dump(summ, fh, indent=1)
    return folder


def write_sweep_summary(folder: str, entries: Sequence[Dict[str, object]]) -> None:
    with open(os.path.join(folder, "summary.json"), "w") as fh:
        json.dump(dict(runs=list(entries)), fh, indent=1)


# ---------------------------------------------------------------------------------------
# planted physics
# ---------------------------------------------------------------------------------------
def beverloo_rate(orifice_diameter, C, k, bulk_density, particle_diameter, g=G):
    """Eq. 1: W = C rho_b sqrt(g) (D_o - k d)^(5/2)."""
    return C * bulk_density * math.sqrt(g) * np.clip(np.asarray(orifice_diameter) - k * particle_diameter, 0, None) ** 2.5


def gaussian(r, A, B, Y, Z):
    """Eq. 22: v(r) = A exp(-((r - B)/Y)^2) + Z."""
    return A * np.exp(-((np.asarray(r) - B) / Y) ** 2) + Z


def janssen(depth, mu_eff, length, bulk_density, g, tube_radius, top=0.0):
    """Eq. 24 generalised: sigma_w = P_sat (1 - exp(-depth/length)) + top exp(-depth/length)."""
    p_sat = bulk_density * g * tube_radius / (2 * mu_eff)
    e = np.exp(-np.asarray(depth) / length)
    return p_sat * (1 - e) + top * e


def discharge_run(folder: str, orifice_diameter: float, mass_flow_rate: float, rng, geo_kwargs=None,
                  duration: float = 1.0, phi: float = 0.6, status: str = "ok", transient: float = 0.05,
                  n_segments: int = 10, extra_tables: Optional[Dict] = None) -> str:
    """A discharge run at a constant planted mass flow rate (with a short start-up ramp),
    a uniform packing fraction ``phi`` in the slabs, and a plain Janssen wall profile."""
    geo = geometry(orifice_diameter=orifice_diameter, **(geo_kwargs or {}))
    arrays = geometry_arrays(geo, n_segments=n_segments)
    d = geo["particle_diameter"]
    m = particle_mass(d, geo["density"])
    rate = lambda t: mass_flow_rate * np.clip(t / transient, 0, 1)
    times = crossing_times(rate, 0.0, duration, m, rng, regular=0.5)
    ts = np.arange(0.0, duration, 0.005)
    R = geo["tube_diameter"] / 2
    rho_b = phi * geo["density"]
    L = geo["tube_length"]
    sig = lambda z: janssen(L - z, 0.4, 0.006, rho_b, G, R)
    tables = dict(orifice_crossings=orifice_crossings(times, m, orifice_diameter, rng),
                  wall_samples=wall_samples(ts, arrays, sig, lambda z: 0.4 * sig(z), rng),
                  slab_samples=slab_samples(ts, arrays, lambda z, t: phi + 0 * z,
                                            lambda z, t: mass_flow_rate / geo["density"] + 0 * z, d),
                  system_samples=system_samples(ts, discharged=np.searchsorted(times, ts)))
    tables.update(extra_tables or {})
    summary = dict(orifice_diameter=orifice_diameter, n_inserted=1000, n_discharged=int(times.size),
                   n_remaining=1000 - int(times.size), dt=1e-5, steps=int(duration / 1e-5),
                   t_simulated=duration, wall_seconds=1.0, particle_steps_per_second=1e6,
                   mass_flow_rate=mass_flow_rate, mass_flow_rate_ci95=0.03 * mass_flow_rate,
                   steady_window=[transient, duration])
    return write_run(folder, "discharge", geo, arrays, tables, summary, status=status)


def lattice_frame(tube_radius: float, tube_length: float, d: float, rng, spacing: float = 1.0,
                  jitter: float = 0.0) -> Dict[str, np.ndarray]:
    """Spheres of diameter d on a simple cubic lattice (pitch ``spacing`` d) inside the tube
    (centres within R - d/2), optionally jittered; one snapshot frame."""
    h = spacing * d
    g = np.arange(-tube_radius, tube_radius + h, h)
    X, Y, Z = np.meshgrid(g, g, np.arange(d / 2, tube_length, h), indexing="ij")
    x, y, z = X.ravel(), Y.ravel(), Z.ravel()
    if jitter:
        x = x + jitter * d * rng.standard_normal(x.size)
        y = y + jitter * d * rng.standard_normal(x.size)
    keep = np.hypot(x, y) <= tube_radius - d / 2
    n = int(keep.sum())
    return dict(id=np.arange(n), x=x[keep], y=y[keep], z=z[keep], vx=np.zeros(n), vy=np.zeros(n),
                vz=np.zeros(n), radius=np.full(n, d / 2))


def full_sweep(folder: str, C: float = 0.75, k: float = 1.5, phi: float = 0.6,
               orifice_diameters: Sequence[float] = (0.0035, 0.0045, 0.0055, 0.0065), seed: int = 0,
               duration: float = 0.6, statuses: Optional[Sequence[str]] = None,
               profile=(0.05, 0.0, 0.004, 0.01)) -> str:
    """A quick-case-like sweep (D = 10 mm, d = 1 mm, L = 30 mm): ``fill/`` with a static bed
    and one discharge run per orifice with every table filled (planted Beverloo flow rates,
    Gaussian velocity profile with parameters ``profile`` scaled by the flow rate, Janssen
    walls, uniform slabs, lattice snapshots)."""
    rng = np.random.default_rng(seed)
    os.makedirs(folder, exist_ok=True)
    geo0 = geometry()
    d, R, L = geo0["particle_diameter"], geo0["tube_diameter"] / 2, geo0["tube_length"]
    rho_b = phi * geo0["density"]
    frame = lattice_frame(R, L, d, rng, spacing=1.0, jitter=0.02)
    snaps = snapshot_tables([frame, frame], [0.1, 0.2])
    arrays = geometry_arrays(geo0)
    ts = np.arange(0.0, 0.2, 0.005)
    sig = lambda z: janssen(L - z, 0.35, 0.008, rho_b, G, R)
    fill_tables = dict(wall_samples=wall_samples(ts, arrays, sig, lambda z: 0.35 * sig(z), rng),
                       slab_samples=slab_samples(ts, arrays, lambda z, t: phi + 0 * z, lambda z, t: 0 * z, d),
                       system_samples=system_samples(ts), **snaps)
    write_run(os.path.join(folder, "fill"), "fill", geo0, arrays, fill_tables, dict(stage="fill", n_inserted=1000))
    entries = []
    statuses = list(statuses or ["ok"] * len(orifice_diameters))
    for do, status in zip(orifice_diameters, statuses):
        W = float(beverloo_rate(do, C, k, rho_b, d))
        A, B, Y, Z = profile
        scale = W / float(beverloo_rate(orifice_diameters[0], C, k, rho_b, d))
        prof = lambda r, s=scale: gaussian(r, A * s, B, Y, Z * s)
        pc = plane_crossings(prof, R, d / 2, duration, 6000, rng)
        sub = os.path.join(folder, f"orifice_{do:.5f}")
        discharge_run(sub, do, W, rng, duration=duration, phi=phi, status=status,
                      extra_tables=dict(plane_crossings=pc, **snapshot_tables([frame], [duration / 2])))
        entries.append(dict(orifice_diameter=do, status=status, mass_flow_rate=W))
    write_sweep_summary(folder, entries)
    return folder


# ---------------------------------------------------------------------------------------
# stationary crossing processes with a known long-run rate (coverage tests)
# ---------------------------------------------------------------------------------------
def poisson_times(count_rate: float, duration: float, rng, t0: float = 0.0) -> np.ndarray:
    """Homogeneous Poisson crossing times on [t0, t0 + duration): long-run rate ``count_rate`` (1/s)."""
    n = rng.poisson(count_rate * duration)
    return np.sort(t0 + duration * rng.random(n))


def ou_path(duration: float, tau_c: float, rng, dt: float) -> np.ndarray:
    """A stationary Ornstein-Uhlenbeck path X (mean 0, variance 1, correlation exp(-|s|/tau_c))
    on the grid 0, dt, 2 dt, ... < duration + dt (exact AR(1) update)."""
    n = int(math.ceil(duration / dt)) + 1
    a = math.exp(-dt / tau_c)
    eps = rng.standard_normal(n)
    eps[1:] *= math.sqrt(1.0 - a * a)
    # x_i = a x_{i-1} + eps_i as a linear filter (vectorised)
    from scipy.signal import lfilter
    return lfilter([1.0], [1.0, -a], eps)


def ou_modulated_times(count_rate: float, duration: float, tau_c: float, sigma: float, rng,
                       regular: float = 0.0, dt: Optional[float] = None, t0: float = 0.0) -> np.ndarray:
    """Bursty, time-correlated crossings: intensity lambda(t) = count_rate exp(sigma X(t) - sigma²/2)
    with X a stationary unit Ornstein-Uhlenbeck process of correlation time ``tau_c`` (a log-normal
    Cox process). E[lambda] = count_rate exactly, so the long-run rate is ``count_rate`` (1/s).
    With ``regular`` > 0 the crossings are, in the intensity's time, a renewal stream with
    gamma gaps of shape 1/(1 - regular) (more regular than Poisson at short times, like a
    granular discharge; the long-run rate stays ``count_rate`` up to an O(1)-crossing start effect).

    Pair correlation of the intensity: cov(lambda(0), lambda(s)) = count_rate² (exp(sigma² e^{-|s|/tau_c}) - 1),
    so the long-run variance of the count in a window T is
    ~ count_rate T [F + 2 count_rate ∫_0^∞ (exp(sigma² e^{-s/tau_c}) - 1) ds] (F = 1 - regular for the renewal part).
    """
    dt = dt or min(tau_c / 10.0, 0.2 / count_rate)
    x = ou_path(duration, tau_c, rng, dt)
    lam = count_rate * np.exp(sigma * x - 0.5 * sigma * sigma)
    grid = dt * np.arange(x.size)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (lam[1:] + lam[:-1]) * dt)])
    if regular > 0:
        shape = 1.0 / (1.0 - regular)
        n_max = int(cum[-1] * 1.3 + 50)
        u = np.cumsum(rng.gamma(shape, 1.0 / shape, size=n_max))
    else:
        u = np.cumsum(rng.exponential(1.0, size=int(cum[-1] * 1.3 + 50)))
    u = u[u < np.interp(duration, grid, cum)]
    return t0 + np.interp(u, cum, grid)


def clustered_times(count_rate: float, duration: float, mean_cluster: float, spread: float, rng,
                    t0: float = 0.0) -> np.ndarray:
    """Clustered (bursty) crossings, a stationary Neyman-Scott process: cluster centres are Poisson,
    each cluster has 1 + Poisson(mean_cluster - 1) crossings displaced by exponential delays of
    mean ``spread`` (s) after the centre. Long-run rate ``count_rate`` (1/s) exactly (centres
    start ``20 spread`` before t0 so the record is stationary)."""
    lead = 20.0 * spread
    parent_rate = count_rate / mean_cluster
    n_par = rng.poisson(parent_rate * (duration + lead))
    centres = -lead + (duration + lead) * rng.random(n_par)
    size = 1 + rng.poisson(mean_cluster - 1.0, size=n_par)
    t = np.repeat(centres, size) + rng.exponential(spread, size=int(size.sum()))
    t = t[(t >= 0) & (t < duration)]
    return t0 + np.sort(t)


def ar1_series(n: int, n_columns: int, phi: float, rng) -> np.ndarray:
    """(n, n_columns) independent stationary AR(1) series x_i = phi x_{i-1} + e_i with unit
    marginal variance (correlation time -1 / ln(phi) samples)."""
    from scipy.signal import lfilter
    e = rng.standard_normal((n, n_columns))
    e[1:] *= math.sqrt(1.0 - phi * phi)
    return lfilter([1.0], [1.0, -phi], e, axis=0)


# ---------------------------------------------------------------------------------------
# schema version 2: /ring_samples (coarse-grained radial profiles)
# ---------------------------------------------------------------------------------------
def ring_geometry(geo: Dict[str, float], edges: Sequence[float], z_lower: float, z_upper: float):
    """/geometry datasets ring_r_inner, ring_r_outer, ring_volume and attributes
    ring_zone_z_lower/upper (returned as (arrays, attrs)) for rings with ``edges`` (m)."""
    e = np.asarray(edges, dtype=float)
    vol = np.pi * (e[1:] ** 2 - e[:-1] ** 2) * (z_upper - z_lower)
    return (dict(ring_r_inner=e[:-1], ring_r_outer=e[1:], ring_volume=vol),
            dict(ring_zone_z_lower=float(z_lower), ring_zone_z_upper=float(z_upper), feed="batch"))


def ring_average(profile: Callable, r_lower, r_upper, n: int = 2001) -> np.ndarray:
    """Area-weighted ring averages int f(r) r dr / int r dr of ``profile`` (trapezoid, n points)."""
    out = []
    for a, b in zip(np.asarray(r_lower, float), np.asarray(r_upper, float)):
        r = np.linspace(a, b, n)
        w = r * profile(r)
        out.append(np.trapz(w, r) / np.trapz(r, r))
    return np.array(out)


def ring_volume_average(profile: Callable, r_lower, r_upper, particle_radius: float, n: int = 3001) -> np.ndarray:
    """What the scene's solid-volume-weighted rings hold for a centre field ``profile(s)``
    (downward speed of a particle whose centre lies at distance s from the axis), with the
    centres spread uniformly over 0 <= s <= r_s = R - a (R = r_upper[-1]): ring j's value
    int s V_j(s) v(s) ds / int s V_j(s) ds, V_j the sphere's exact volume in the ring
    (:func:`tubeflow.core.coarse.sphere_annulus_volumes`, the scene's own), Simpson on ``n`` points."""
    from scipy.integrate import simpson
    from tubeflow.core.coarse import sphere_annulus_volumes
    lo, hi = np.asarray(r_lower, float), np.asarray(r_upper, float)
    s = np.linspace(0.0, hi[-1] - particle_radius, n)
    V = sphere_annulus_volumes(s, particle_radius, np.append(lo, hi[-1]))
    w = (s * profile(s))[:, None] * V
    return simpson(w, x=s, axis=0) / simpson(s[:, None] * V, x=s, axis=0)


def ring_sample_arrays(n_samples: int, ring_volume, phi_rings, velocity_rings, rng, particle_diameter: float = 0.001,
                       ar: float = 0.8, phi_rel: float = 0.03, phi_common: float = 0.01, v_rel: float = 0.05,
                       v_common: float = 0.04, v_shift: float = 0.0) -> Dict[str, np.ndarray]:
    """Time-correlated ``/ring_samples`` columns with planted time-averaged profiles.

    phi_j(t) = phi_j (1 + phi_common X_0(t) + phi_rel X_j(t)), downward speed
    v_j(t) = v_j (1 + v_common Y_0(t) + v_rel Y_j(t)), with X, Y independent unit AR(1) series
    (coefficient ``ar``; X_0, Y_0 common to all rings: the whole profile breathes with the
    flow), solid_volume = phi_j(t) ring_volume_j, axial_volume_velocity = -v_j(t) solid_volume
    (v_z < 0 downward), count = solid volume / particle volume. phi and v fluctuate
    independently, so E[sum Q] / E[sum S] = -v_j: the planted velocity is the solid-volume-
    weighted mean the analysis estimates. ``v_shift`` (m/s) adds a common *additive* part
    v_shift Y_0(t) to every ring (a shape the multiplicative model does not assume)."""
    V = np.asarray(ring_volume, float)
    m = V.size
    X = ar1_series(n_samples, m + 1, ar, rng)
    Y = ar1_series(n_samples, m + 1, ar, rng)
    phi_t = np.asarray(phi_rings, float)[None, :] * (1 + phi_common * X[:, :1] + phi_rel * X[:, 1:])
    v_t = np.asarray(velocity_rings, float)[None, :] * (1 + v_common * Y[:, :1] + v_rel * Y[:, 1:]) + v_shift * Y[:, :1]
    S = phi_t * V[None, :]
    vp = math.pi * particle_diameter ** 3 / 6
    return dict(solid_volume=S, axial_volume_velocity=-v_t * S, count=np.round(S / vp).astype(np.int32))


def ring_samples_table(times, cols: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
    times = np.asarray(times, float)
    return dict(step=(times / 1e-5).astype(np.int64), time=times, count=cols["count"], solid_volume=cols["solid_volume"],
                axial_volume_velocity=cols["axial_volume_velocity"])


def correlated_profile_series(truth, n_samples: int, rng, ar: float = 0.6, common: float = 0.03,
                              rel: float = 0.03) -> np.ndarray:
    """(n_samples, n_points) samples of a profile ``truth`` with time-correlated multiplicative
    noise: truth_j (1 + common X_0(t) + rel X_j(t)), X unit AR(1) series with coefficient ``ar``
    (X_0 shared by all points: the whole profile fluctuates together, as wall stresses do when
    the column loads and unloads). The time mean of every point is ``truth`` exactly."""
    truth = np.asarray(truth, float)
    X = ar1_series(n_samples, truth.size + 1, ar, rng)
    return truth[None, :] * (1 + common * X[:, :1] + rel * X[:, 1:])

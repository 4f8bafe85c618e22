"""Ring solid volumes are exact sphere-ring volumes, not whole spheres counted by their centre:
a sphere straddling ring edges is split as the analytic (on the axis) or a fine Monte Carlo
(off the axis) answer says, in the scene's sampler (:func:`tubeflow.core.coarse.ring_sample`) and in
postproc's snapshot profile (:func:`postproc.packing.packing_fraction_profile`, default method);
and in the real tiny fill the ring at the wall, which holds no particle centre, holds solid."""
import math
import os
import sys

import h5py
import numpy as np
import pytest

from conftest import ROOT, requires_yade

sys.path.insert(0, ROOT)
from tubeflow.core import coarse  # noqa: E402


def _axis_sphere_in_cylinder(a, rho):
    """Volume of a sphere of radius a centred on the axis inside the cylinder r < rho (analytic)."""
    rho = np.minimum(np.asarray(rho, float), a)
    return 4.0 / 3.0 * math.pi * (a ** 3 - (a * a - rho * rho) ** 1.5)


def _monte_carlo_split(s, a, edges, n=2_000_000, seed=3):
    """Per ring, the sphere's volume (centre at distance s from the axis) by uniform points."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-a, a, size=(n, 3))
    p = p[np.einsum("ij,ij->i", p, p) <= a * a]
    r = np.hypot(p[:, 0] + s, p[:, 1])
    counts = np.histogram(r, bins=edges)[0]
    return counts / p.shape[0] * 4.0 / 3.0 * math.pi * a ** 3, p.shape[0]


def _one_sphere(x, y, z=0.015):
    return np.array([[x, y, z]]), np.array([[0.0, 0.0, -0.2]])


def test_a_sphere_on_the_axis_is_split_over_the_rings_it_straddles():
    a = 0.0005
    edges = np.array([0.0, 0.2 * a, 0.6 * a, 1.5 * a, 3.0 * a])
    pos, vel = _one_sphere(0.0, 0.0)
    res = coarse.ring_sample(pos, vel, np.array([a]), edges, 0.01, 0.02)
    exact = np.diff(_axis_sphere_in_cylinder(a, edges))
    assert res["count"].tolist() == [1, 0, 0, 0]                 # the centre is in the first ring only
    assert np.allclose(res["solid_volume"], exact, rtol=1e-9, atol=1e-30), (res["solid_volume"], exact)
    assert np.allclose(res["axial_volume_velocity"], -0.2 * exact, rtol=1e-9, atol=1e-30)


@pytest.mark.parametrize("s_over_a", [0.9, 1.7])
def test_an_off_axis_sphere_is_split_as_monte_carlo_says(s_over_a):
    """A sphere of the tiny preset (d = 1 mm) across the core/wall ring edges of the 8 mm tube."""
    d, R = 0.001, 0.004
    a = 0.5 * d
    edges = coarse.ring_edges(R, d)
    s = 2.0 * d + (s_over_a - 1.0) * a                            # centre near the 2 mm edge
    pos, vel = _one_sphere(s * math.cos(0.3), s * math.sin(0.3))
    res = coarse.ring_sample(pos, vel, np.array([a]), edges, 0.01, 0.02)
    mc, n_in = _monte_carlo_split(s, a, edges)
    v = 4.0 / 3.0 * math.pi * a ** 3
    assert (mc > 0).sum() >= 2                                    # it does straddle an edge
    sd = np.sqrt(mc / v * (1 - mc / v) / n_in) * v                # binomial sd per ring
    assert np.all(np.abs(res["solid_volume"] - mc) <= 5 * sd + 1e-12 * v), (res["solid_volume"], mc)
    assert res["solid_volume"].sum() == pytest.approx(v, rel=1e-9)


def test_postproc_packing_profile_splits_a_straddling_sphere_by_default():
    """postproc's snapshot profile (default method) gives the same exact split."""
    from postproc.packing import packing_fraction_profile
    a = 0.0005
    edges = np.array([0.0, 0.2 * a, 0.6 * a, 1.5 * a, 3.0 * a])
    frame = dict(x=np.array([0.0]), y=np.array([0.0]), z=np.array([0.015]), radius=np.array([a]))
    prof = packing_fraction_profile([frame, frame], edges, [0.01, 0.02])
    ring_vol = math.pi * np.diff(edges ** 2) * 0.01
    exact = np.diff(_axis_sphere_in_cylinder(a, edges)) / ring_vol
    assert np.allclose(prof["phi"], exact, rtol=1e-9, atol=1e-15), (prof["phi"], exact)


@requires_yade
def test_the_wall_ring_of_the_real_fill_holds_solid_but_no_centre(tiny_sweep):
    """The settled tiny bed: the outermost ring (0.25 d wide at the wall) cannot hold a particle
    centre (centres stay about d/2 from the wall facets), yet the wall layer reaches into it: its
    solid volume fraction is well above zero in the final sample, as the exact split says."""
    with h5py.File(os.path.join(tiny_sweep, "fill", "samples.h5"), "r") as f:
        count = f["ring_samples/count"][-1]
        solid = f["ring_samples/solid_volume"][-1]
        vol = f["geometry/ring_volume"][:]
        r_in = f["geometry/ring_r_inner"][:]
    assert count[-1] == 0, f"{count[-1]} centres in the wall ring from r = {r_in[-1]:.4g} m"
    phi = solid / vol
    assert phi[-1] > 0.02, f"wall ring phi = {phi[-1]:.3g}: the wall layer's solid is missing"
    assert 0.45 < solid.sum() / vol.sum() < 0.7                   # the bed's packing fraction in the zone

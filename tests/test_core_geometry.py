"""Planted-answer tests of the core's geometry functions: the ring sample, the free surface,
the re-insertion layer search, the straight-head domain and the typed parameters' table."""
import math
import os
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from tubeflow.core import coarse, params as P  # noqa: E402
from tubeflow.core.domain import Domain, free_surface_height  # noqa: E402
from tubeflow.core.insertion import free_layer_positions, lattice_points, zone_lattice_sites  # noqa: E402


def test_ring_sample_volumes_and_velocity_are_exact_for_planted_spheres():
    R, d = 0.005, 0.001
    edges = coarse.ring_edges(R, d)
    rng = np.random.default_rng(3)
    n = 400
    r = R * np.sqrt(rng.uniform(0, 0.8, n))          # well inside the tube
    a = rng.uniform(0, 2 * math.pi, n)
    z = rng.uniform(0.0, 0.03, n)
    pos = np.column_stack([r * np.cos(a), r * np.sin(a), z])
    vel = np.zeros((n, 3))
    vel[:, 2] = -0.1                                   # uniform plug flow
    radii = np.full(n, 0.5 * d)
    res = coarse.ring_sample(pos, vel, radii, edges, 0.01, 0.02)
    inside = (z >= 0.01) & (z < 0.02)
    v_sphere = 4 / 3 * math.pi * (0.5 * d) ** 3
    assert res["count"].sum() == inside.sum()
    assert res["solid_volume"].sum() == pytest.approx(inside.sum() * v_sphere, rel=1e-9)
    with np.errstate(invalid="ignore"):
        v = res["axial_volume_velocity"] / res["solid_volume"]
    assert np.allclose(v[res["solid_volume"] > 0], -0.1)


def test_free_surface_is_found_between_slabs_and_ignores_falling_particles():
    edges = np.arange(0, 0.041, 0.002)
    vol = np.full(edges.size - 1, 1.0)
    mid = 0.5 * (edges[:-1] + edges[1:])
    phi = np.where(mid < 0.025, 0.6, 0.0)
    phi[(mid > 0.03) & (mid < 0.034)] = 0.05         # a few particles falling from the insertion layer
    h = free_surface_height(edges[:-1], edges[1:], phi * vol, vol, 0.6)
    assert 0.024 <= h <= 0.026
    assert math.isnan(free_surface_height(edges[:-1], edges[1:], 0 * vol, vol, 0.6))


def test_reinsertion_layer_positions_are_free_and_inside():
    rng = np.random.RandomState(5)
    r, gap, r_wall = 0.0005, 0.00005, 0.0044
    # a crowded layer: existing spheres on a lattice with holes
    xs = np.arange(-0.004, 0.0041, 0.0011)
    X, Y = np.meshgrid(xs, xs)
    keep = np.hypot(X, Y) < r_wall
    nb = np.column_stack([X[keep], Y[keep], np.full(keep.sum(), 0.0202)])
    nb = nb[rng.uniform(size=len(nb)) < 0.5]
    pts, clear = free_layer_positions(12, 0.02, r, r_wall, nb, np.full(len(nb), r), gap, rng)
    assert 0 < len(pts) <= 12
    assert np.all(np.hypot(pts[:, 0], pts[:, 1]) <= r_wall + 1e-12)
    allc = np.vstack([nb, pts])
    for k, q in enumerate(pts):
        dist = np.linalg.norm(allc - q, axis=1)
        dist[len(nb) + k] = np.inf
        assert dist.min() >= 2 * r + gap - 1e-12
    assert np.all(clear >= gap - 1e-12)
    # a full layer gives nothing rather than an overlap
    full = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, 0.02)])
    pts, _ = free_layer_positions(5, 0.02, 0.0006, r_wall, full, np.full(X.size, 0.0006), gap, rng)
    assert len(pts) == 0


def test_zone_lattice_sites_are_spaced_inside_and_top_level_first():
    d, gap = 0.0006, 0.00003
    r_wall = 0.0025 * math.cos(math.pi / 32) - 0.55 * d
    sites = zone_lattice_sites(0.01, 2 * d, 0.5 * d, r_wall, gap)
    s = d + gap
    assert np.all(np.hypot(sites[:, 0], sites[:, 1]) <= r_wall + 1e-12)
    assert np.all((sites[:, 2] >= 0.01 - 1e-12) & (sites[:, 2] <= 0.01 + 2 * d + 1e-12))
    assert np.all(np.diff(sites[:, 2]) <= 1e-15)                   # top level first
    dist = np.linalg.norm(sites[:, None, :] - sites[None, :, :], axis=2) + np.eye(len(sites))
    assert dist.min() >= s - 1e-9                                  # no two sites overlap
    # a triangular layer: close to the area density 2 / (sqrt 3 s^2) of the disc
    top = sites[sites[:, 2] == sites[0, 2]]
    assert 0.8 <= len(top) / (math.pi * r_wall ** 2 * 2 / (math.sqrt(3) * s ** 2)) <= 1.05


def test_lattice_placement_fills_an_empty_zone_denser_than_random_points():
    """The feed's capacity is the stream's packing fraction x rho_p v A: in an empty zone of
    height 2 d the lattice sites take about 1.5x the random points' count, without overlaps."""
    d, gap = 0.0006, 0.00003
    r, r_wall = 0.5 * d, 0.0025 * math.cos(math.pi / 32) - 0.55 * d
    sites = zone_lattice_sites(0.0, 2 * d, r, r_wall, gap)
    none = (np.zeros((0, 3)), np.zeros(0))
    rand, _ = free_layer_positions(300, 0.0, r, r_wall, *none, gap, np.random.RandomState(1), z_span=2 * d)
    lat, clear = free_layer_positions(300, 0.0, r, r_wall, *none, gap, np.random.RandomState(1), z_span=2 * d,
                                      sites=sites)
    assert len(lat) >= 1.3 * len(rand) and len(lat) >= len(sites)
    dist = np.linalg.norm(lat[:, None, :] - lat[None, :, :], axis=2) + np.eye(len(lat))
    assert dist.min() >= d + gap - 1e-9 and np.all(clear >= gap - 1e-12)
    # with the zone's lower level occupied, only free sites are used
    taken = sites[sites[:, 2] < sites[0, 2]]
    lat2, _ = free_layer_positions(300, 0.0, r, r_wall, taken, np.full(len(taken), r), gap,
                                   np.random.RandomState(2), z_span=2 * d, sites=sites)
    both = np.vstack([taken, lat2])
    dist = np.linalg.norm(both[:, None, :] - both[None, :, :], axis=2) + np.eye(len(both))
    assert dist.min() >= d + gap - 1e-9


def test_straight_head_domain_has_tube_radius_everywhere_and_its_volume():
    p = P.resolve("tiny_recirculating")
    d = P.derived(p)
    dom = Domain.from_params(p, d)
    assert d["funnel_height"] == 0 and dom.top == pytest.approx(d["domain_top"])
    assert np.allclose(dom.wall_radius(np.linspace(0, dom.top, 20)), 0.004)
    from tubeflow.core.domain import polygon_area_fraction
    assert dom.polygon_sides == 16
    assert dom.volume(dom.top) == pytest.approx(polygon_area_fraction(16) * math.pi * 0.004 ** 2 * dom.top)
    pts = lattice_points(dom, 0.001, d["fill_top"], 1.04, 0.01, 16, 60.0, np.random.RandomState(1))
    assert len(pts) and np.all(np.hypot(pts[:, 0], pts[:, 1]) <= 0.004 * math.cos(math.pi / 16) - 0.0005)
    assert pts[:, 2].max() <= d["fill_top"]


@pytest.mark.parametrize("over, needle", [
    (dict(feed="batch", reuse_fill_material=True), "reuse_fill_material"),
    (dict(feed="recirculate", funnel_fill_fraction=0.95), "funnel_fill_fraction"),
    (dict(profile_zone_lower_fraction=0.7, profile_zone_upper_fraction=0.6), "profile_zone_upper_fraction"),
    (dict(feed="conveyor"), "feed"),
    (dict(reservoir="silo"), "reservoir"),
])
def test_feed_parameters_are_checked(over, needle):
    with pytest.raises(P.ParameterError, match=needle):
        P.resolve("quick_batch", over)


def test_boundary_crossings_counts_every_edge_passed():
    from tubeflow.core.domain import boundary_crossings
    edges = np.array([0.0, 0.002, 0.004, 0.006])
    before = np.array([0.0050, 0.0010, 0.0030, 0.0030, 0.0020, 0.0001])
    after = np.array([0.0010, 0.0050, 0.0030, -0.0010, 0.0019, 0.0001])
    down, up = boundary_crossings(before, after, edges)
    # 0.005 -> 0.001 crosses 0.004 and 0.002; 0.003 -> -0.001 crosses 0.002 and 0 (the plate
    # convention: z >= 0 is above); 0.002 -> 0.0019 crosses 0.002 (it started on the edge)
    assert down.tolist() == [1, 3, 1, 0]
    assert up.tolist() == [0, 1, 1, 0]               # 0.001 -> 0.005 crosses 0.002 and 0.004
    # random walk: the net count through an edge = (below after) - (below before)
    rng = np.random.default_rng(3)
    zb = rng.uniform(-0.001, 0.007, 500)
    za = zb + rng.normal(0, 0.003, 500)
    down, up = boundary_crossings(zb, za, edges)
    for k, e in enumerate(edges):
        assert down[k] - up[k] == np.count_nonzero(za < e) - np.count_nonzero(zb < e)
    with pytest.raises(ValueError, match="shape"):
        boundary_crossings(zb, za[:-1], edges)


# ---------------------------------------------------------------- polygon container volumes
def test_polygon_disc_area_limits_and_monte_carlo():
    """The n-gon ∩ disc area: pi rho^2 inside the apothem, the polygon's area beyond the
    vertices, and in between the fraction of uniform points of the polygon inside the disc."""
    from tubeflow.core.domain import polygon_area_fraction, polygon_disc_area
    R = 0.004
    for n in (12, 16, 24, 48):
        An = polygon_area_fraction(n) * math.pi * R * R
        assert An == pytest.approx(0.5 * n * R * R * math.sin(2 * math.pi / n), rel=1e-12)
        h = R * math.cos(math.pi / n)
        assert polygon_disc_area(n, R, 0.999 * h) == pytest.approx(math.pi * (0.999 * h) ** 2, rel=1e-12)
        assert polygon_disc_area(n, R, 1.2 * R) == pytest.approx(An, rel=1e-12)
        assert polygon_disc_area(n, R, h * (1 + 1e-9)) == pytest.approx(math.pi * h * h, rel=1e-6)  # continuous
        rng = np.random.default_rng(n)
        pts = rng.uniform(-R, R, size=(400_000, 2))
        ang = np.arctan2(pts[:, 1], pts[:, 0]) % (2 * math.pi / n) - math.pi / n
        r = np.hypot(pts[:, 0], pts[:, 1])
        inside_poly = r * np.cos(ang) <= h          # distance to the nearest side's line
        rho = 0.5 * (h + R)
        frac = np.mean(inside_poly & (r < rho)) * (2 * R) ** 2
        assert float(polygon_disc_area(n, R, rho)) == pytest.approx(frac, rel=0.01)
    assert polygon_area_fraction(24) == pytest.approx(0.98862, abs=1e-5)
    with pytest.raises(ValueError, match="polygon_sides"):
        polygon_area_fraction(2)


def test_domain_and_ring_volumes_are_the_polygons():
    from tubeflow.core.coarse import ring_edges, ring_volumes
    from tubeflow.core.domain import Domain, polygon_area_fraction, polygon_perimeter_fraction
    R, L, n = 0.004, 0.012, 16
    dom = Domain(tube_radius=R, tube_length=L, funnel_radius=R, funnel_height=0.0, wall_segments=3,
                 slab_height=0.002, head_height=0.004, polygon_sides=n)
    circle = Domain(tube_radius=R, tube_length=L, funnel_radius=R, funnel_height=0.0, wall_segments=3,
                    slab_height=0.002, head_height=0.004)
    assert dom.slab_volumes().sum() == pytest.approx(polygon_area_fraction(n) * math.pi * R * R * (L + 0.004), rel=1e-12)
    assert dom.slab_volumes().sum() / circle.slab_volumes().sum() == pytest.approx(0.97450, abs=1e-5)
    assert dom.segment_areas().sum() == pytest.approx(2 * n * R * math.sin(math.pi / n) * L, rel=1e-12)
    assert polygon_perimeter_fraction(24) == pytest.approx(0.99715, abs=1e-5)
    e = ring_edges(R, 0.001)
    v = ring_volumes(e, 0.003, n, R)
    v0 = ring_volumes(e, 0.003)
    assert v.sum() == pytest.approx(polygon_area_fraction(n) * math.pi * R * R * 0.003, rel=1e-12)
    cut = e[1:] > R * math.cos(math.pi / n)
    np.testing.assert_allclose(v[~cut], v0[~cut], rtol=1e-12)   # rings inside the apothem are annuli
    assert np.all(v[cut] < v0[cut])

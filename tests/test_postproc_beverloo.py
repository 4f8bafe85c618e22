"""Beverloo (eq. 1): planted C, k with noise -> recovered within the reported interval;
an un-choked take-off at the large-orifice end is detected and excluded."""
import numpy as np
import pytest

from postproc.beverloo import beverloo_analysis, beverloo_mass_flow_rate, detect_unchoking, fit_beverloo

C_TRUE, K_TRUE = 0.75, 1.5
D_P, RHO_B, G = 0.001, 0.6 * 3934.06, 9.81


def planted(rng, orifices, rel_noise=0.02, tube_diameter=0.01):
    W = beverloo_mass_flow_rate(orifices, C_TRUE, K_TRUE, RHO_B, D_P, G)
    sigma = rel_noise * W
    return W + sigma * rng.standard_normal(W.size), 1.96 * sigma


def test_eq1_value():
    # W = C rho_b sqrt(g) (Do - k d)^2.5 by hand for one point
    assert beverloo_mass_flow_rate(0.005, 0.75, 1.5, 2000.0, 0.001, 9.81) == pytest.approx(
        0.75 * 2000.0 * 9.81 ** 0.5 * 0.0035 ** 2.5, rel=1e-12)


def test_planted_C_k_recovered_within_interval():
    rng = np.random.default_rng(3)
    Do = np.linspace(0.0035, 0.0075, 8)
    W, ci = planted(rng, Do)
    f = fit_beverloo(Do, W, ci, D_P, RHO_B, G)
    assert abs(f["C"] - C_TRUE) <= f["C_ci95"]
    assert abs(f["k"] - K_TRUE) <= f["k_ci95"]
    assert f["C_ci95"] < 0.15 and f["k_ci95"] < 0.4  # the interval is informative


def test_interval_coverage_is_about_95_percent():
    hits_C = hits_k = 0
    n = 200
    Do = np.linspace(0.0035, 0.0075, 8)
    for seed in range(n):
        W, ci = planted(np.random.default_rng(1000 + seed), Do)
        f = fit_beverloo(Do, W, ci, D_P, RHO_B, G)
        hits_C += abs(f["C"] - C_TRUE) <= f["C_ci95"]
        hits_k += abs(f["k"] - K_TRUE) <= f["k_ci95"]
    assert 0.89 * n <= hits_C <= 0.995 * n
    assert 0.89 * n <= hits_k <= 0.995 * n


def test_two_tube_diameters_one_curve():
    rng = np.random.default_rng(6)  # one draw; the ~95 % coverage is checked above
    Do = np.r_[np.linspace(0.003, 0.0055, 5), np.linspace(0.0035, 0.0075, 6)]
    W, ci = planted(rng, Do)
    tube = np.r_[np.full(5, 0.007747), np.full(6, 0.010922)]
    pts = [dict(orifice_diameter=a, mass_flow_rate=b, mass_flow_rate_ci95=c, particle_diameter=D_P,
                tube_diameter=t, density=3934.06, packing_fraction=0.6) for a, b, c, t in zip(Do, W, ci, tube)]
    res = beverloo_analysis(pts, g=G)
    assert res["unchoked_orifice_diameter"] is None
    assert abs(res["C"] - C_TRUE) <= res["C_ci95"] and abs(res["k"] - K_TRUE) <= res["k_ci95"]
    assert res["bulk_density"] == pytest.approx(RHO_B)


def test_unchoking_takeoff_excluded_and_reported():
    rng = np.random.default_rng(8)
    Do = np.linspace(0.0030, 0.0090, 9)
    W, ci = planted(rng, Do, rel_noise=0.015)
    phi = np.full(Do.size, 0.6) + 0.003 * rng.standard_normal(Do.size)
    # take-off above 7.5 mm: flow leaves the curve and the tube goes dilute
    W[Do >= 0.0075] *= np.array([1.35, 1.8, 2.4])
    phi[Do >= 0.0075] = [0.52, 0.45, 0.40]
    pts = [dict(orifice_diameter=a, mass_flow_rate=b, mass_flow_rate_ci95=c, particle_diameter=D_P,
                tube_diameter=0.01, density=3934.06, packing_fraction=p) for a, b, c, p in zip(Do, W, ci, phi)]
    res = beverloo_analysis(pts, g=G)
    assert res["unchoked_orifice_diameter"] == pytest.approx(0.0075)
    assert [p["included"] for p in res["points"]] == [True] * 6 + [False] * 3
    assert abs(res["C"] - C_TRUE) <= res["C_ci95"] and abs(res["k"] - K_TRUE) <= res["k_ci95"]


def test_takeoff_detected_from_residual_alone():
    rng = np.random.default_rng(9)
    Do = np.linspace(0.0030, 0.0080, 8)
    W, ci = planted(rng, Do, rel_noise=0.015)
    W[-1] *= 1.5  # no packing data: only the residual tells
    res = detect_unchoking(Do, W, ci, D_P, RHO_B, G)
    assert res["unchoked_orifice_diameter"] == pytest.approx(Do[-1])
    assert res["included"] == [True] * 7 + [False]


def test_no_false_takeoff_on_clean_data():
    false = 0
    Do = np.linspace(0.0035, 0.0075, 8)
    for seed in range(40):
        W, ci = planted(np.random.default_rng(seed), Do)
        false += detect_unchoking(Do, W, ci, D_P, RHO_B, G)["unchoked_orifice_diameter"] is not None
    assert false <= 1


def test_too_few_points():
    with pytest.raises(ValueError, match="at least 3"):
        fit_beverloo([0.004, 0.005], [1e-3, 2e-3], [1e-4, 1e-4], D_P, RHO_B)


def test_two_takeoff_points_do_not_mask_each_other():
    # residual only (no packing data): three points above the curve, growing. Judged each against
    # a fit that holds the others, each looks moderate (the fit bends towards them and chi2 grows:
    # the backward pass alone found the first one in 28 of these 50 draws); the forward pass, which
    # grows the curve from the small orifices, finds it.
    Do = np.linspace(0.0040, 0.0085, 10)
    caught = 0
    for seed in range(50):
        W, ci = planted(np.random.default_rng(100 + seed), Do, rel_noise=0.015)
        W[-3:] *= np.array([1.2, 1.5, 1.9])
        res = detect_unchoking(Do, W, ci, D_P, RHO_B, G)
        caught += res["unchoked_orifice_diameter"] == pytest.approx(Do[-3])
    assert caught >= 47


def test_forward_pass_keeps_the_false_takeoff_rate_low():
    Do = np.linspace(0.0040, 0.0085, 10)
    false = sum(detect_unchoking(Do, *planted(np.random.default_rng(500 + s), Do, rel_noise=0.015), D_P, RHO_B, G)
                ["unchoked_orifice_diameter"] is not None for s in range(150))
    assert false <= 4      # measured 0.5 % (2 of 400 draws, seeds 500-899)


def _points(Do, W, ci, phi, tube=0.01):
    return [dict(orifice_diameter=a, mass_flow_rate=b, mass_flow_rate_ci95=c, particle_diameter=D_P,
                 tube_diameter=tube, density=3934.06, packing_fraction=p) for a, b, c, p in zip(Do, W, ci, phi)]


def test_dense_departure_is_kept_not_unchoked():
    # the flow rate rises above the small orifices' curve while the tube stays dense (phi 0.60):
    # the thesis' un-choking is the tube going dilute, so nothing is excluded; the departure is listed
    rng = np.random.default_rng(21)
    Do = np.linspace(0.0035, 0.0080, 9)
    W, ci = planted(rng, Do, rel_noise=0.015)
    W[Do > 0.0055] *= np.linspace(1.3, 1.8, int((Do > 0.0055).sum()))
    phi = 0.60 + 0.002 * rng.standard_normal(Do.size)
    res = beverloo_analysis(_points(Do, W, ci, phi), g=G)
    assert res["unchoked_orifice_diameter"] is None
    assert all(p["included"] for p in res["points"])
    assert res["departures"] and min(d["orifice_diameter"] for d in res["departures"]) > 0.0055
    # without packing data the same residual would exclude them: the veto is the packing fraction
    assert detect_unchoking(Do, W, ci, D_P, RHO_B, G)["unchoked_orifice_diameter"] is not None


def test_dense_reference_is_the_smallest_orifices():
    # half the runs dilute (phi 0.49 against 0.55 dense): the median of all runs (0.52) would
    # put the threshold at 0.47 and miss them; the tube's smallest orifices give 0.55 - 0.05
    rng = np.random.default_rng(22)
    Do = np.linspace(0.0030, 0.0075, 8)
    W, ci = planted(rng, Do, rel_noise=0.015)
    phi = np.r_[np.full(4, 0.55), np.full(4, 0.49)] + 0.001 * rng.standard_normal(8)
    res = detect_unchoking(Do, W, ci, D_P, RHO_B, G, packing_fraction=phi)
    assert res["unchoked_orifice_diameter"] == pytest.approx(Do[4])
    assert res["dense_packing_fraction"][0.0] == pytest.approx(0.55, abs=0.003)


def test_no_false_unchoking_with_noisy_dense_packing():
    # clean eq. 1 flow rates, packing 0.60 with sd 0.01 run to run (3x the measured run sd):
    # no run should be called un-choked
    Do = np.linspace(0.0035, 0.0075, 8)
    false = 0
    for seed in range(100):
        rng = np.random.default_rng(700 + seed)
        W, ci = planted(rng, Do)
        phi = 0.60 + 0.01 * rng.standard_normal(Do.size)
        false += detect_unchoking(Do, W, ci, D_P, RHO_B, G, packing_fraction=phi)["unchoked_orifice_diameter"] is not None
    assert false <= 2

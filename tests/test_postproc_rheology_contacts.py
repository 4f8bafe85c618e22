"""Rheology (inertial number, mu(I) fit, quasi-static flag) and particle-wall contacts."""
import math
import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.contacts import analyse_contacts  # noqa: E402
from postproc.io import SampleFile  # noqa: E402
from postproc.rheology import fit_mu_of_I, inertial_number, mu_of_I, run_rheology  # noqa: E402


def test_inertial_number_definition():
    # I = gamma_w d / sqrt(P / rho_p)
    assert inertial_number(20.0, 3e-4, 150.0, 3934.06) == pytest.approx(20.0 * 3e-4 / math.sqrt(150.0 / 3934.06))
    assert np.isnan(inertial_number(20.0, 3e-4, 0.0, 3934.06))


def test_quasi_static_flag():
    slow = run_rheology(0.1, 0.01, 150.0, 5.0, 3e-4, 3934.06, gaussian_r2=0.999)
    assert slow["quasi_static"] is True and "I =" in slow["quasi_static_reason"]
    fast = run_rheology(50.0, 1.0, 150.0, 5.0, 3e-4, 3934.06, gaussian_r2=0.999)
    assert fast["quasi_static"] is False
    bad_fit = run_rheology(50.0, 1.0, 150.0, 5.0, 3e-4, 3934.06, gaussian_r2=0.8)
    assert bad_fit["quasi_static"] is True and "R²" in bad_fit["quasi_static_reason"]
    assert run_rheology(None, None, 150.0, 5.0, 3e-4, 3934.06)["inertial_number"] is None


def test_mu_of_I_planted():
    rng = np.random.default_rng(0)
    I = np.geomspace(1e-3, 1.0, 12)
    mu = mu_of_I(I, 0.38, 0.64, 0.28) + 0.003 * rng.standard_normal(I.size)
    f = fit_mu_of_I(I, mu, np.full(I.size, 0.006))
    assert f["model"] == "jop2006"
    for k, v in (("mu_s", 0.38), ("mu_2", 0.64), ("I_0", 0.28)):
        assert abs(f[k] - v) <= f[k + "_ci95"], k
    assert fit_mu_of_I([0.01, 0.02, 0.03], [0.4, 0.41, 0.42])["model"] == "linear"
    assert fit_mu_of_I([0.01], [0.4])["model"] is None


def test_contacts_planted(tmp_path):
    rng = np.random.default_rng(1)
    geo = S.geometry(orifice_diameter=0.004)
    arrays = S.geometry_arrays(geo, n_segments=10)
    ts = np.arange(0, 0.5, 0.005)
    per_seg = 40
    tables = dict(wall_samples=S.wall_samples(ts, arrays, lambda z: 0 * z + 100, lambda z: 0 * z + 40, rng,
                                              contact_count=np.full(10, per_seg), contact_area_each=1.1e-8, rel_noise=0.0))
    c = analyse_contacts(SampleFile(S.write_samples(str(tmp_path / "c.h5"), "discharge", geo, arrays, tables)))
    seg_area = arrays["wall_segment_area"][0]
    assert c["contacts_per_area"] == pytest.approx(per_seg / seg_area, rel=0.02)
    assert abs(c["contacts_per_area"] - per_seg / seg_area) <= 2 * c["contacts_per_area_ci95"]
    assert c["area_per_contact"] == pytest.approx(1.1e-8, rel=1e-9)
    assert c["contact_area_fraction"] == pytest.approx(c["contacts_per_area"] * c["area_per_contact"], rel=1e-9)
    # segments below one orifice diameter (4 mm; segments are 3 mm) are excluded
    assert c["wall_area"] == pytest.approx(arrays["wall_segment_area"][1:].sum())

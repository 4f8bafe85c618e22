"""End-to-end on a synthetic quick-case-like sweep: report.json names, figures, skipped runs,
the CLI's one-line errors."""
import json
import os
import subprocess
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))
import synthetic as S  # noqa: E402

from postproc.__main__ import main  # noqa: E402
from postproc.report import build_report  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    folder = str(tmp_path_factory.mktemp("sweep") / "quick")
    S.full_sweep(folder, orifice_diameters=(0.0035, 0.0045, 0.0055, 0.0065, 0.0075),
                 statuses=["ok", "ok", "ok", "ok", "clogged"], duration=0.5)
    return folder


def test_report_names_and_values(sweep, tmp_path):
    out = str(tmp_path / "rep")
    build_report([sweep], out)
    with open(os.path.join(out, "report.json")) as fh:
        rep = json.load(fh)
    b = rep["beverloo"]
    for k in ("C", "k", "C_ci95", "k_ci95", "unchoked_orifice_diameter"):
        assert k in b
    assert abs(b["C"] - 0.75) <= b["C_ci95"] and abs(b["k"] - 1.5) <= b["k_ci95"]
    assert b["unchoked_orifice_diameter"] is None
    assert rep["packing_fraction_mean"] == pytest.approx(0.6, abs=1e-6)
    assert len(rep["runs"]) == 5
    for r in rep["runs"]:
        for k in ("orifice_diameter", "mass_flow_rate", "gaussian", "shear_band_thickness_d", "janssen",
                  "inertial_number", "mu_eff"):
            assert k in r
        assert set(r["janssen"]) >= {"mu_eff", "saturation_length"}
        assert set(r["gaussian"]) >= {"A", "B", "Y", "Z", "r2"}
        assert r["janssen"]["mu_eff"] == pytest.approx(0.4, abs=0.02)
    clogged = [r for r in rep["runs"] if r["status"] == "clogged"][0]
    assert clogged["in_fits"] is False and b["n_points"] == 4
    assert any(s["analysis"] == "cross-run fits" and "clogged" in s["reason"] for s in rep["skipped"])
    assert rep["fill"]["quick"]["janssen"]["mu_eff"] == pytest.approx(0.35, abs=0.02)
    # trends over the 4 ok runs: the planted mu_eff does not change with W -> its interval holds 0
    tj = rep["trends"]["janssen_mu_eff"]
    assert tj["n"] == 4 and abs(tj["slope"]) <= tj["slope_ci95"] and tj["verdict"] == "not distinguishable from zero"
    for fig in ("flowrate.png", "beverloo.png", "velocity_profiles.png", "velocity_profiles_normalised.png",
                "packing_profiles.png", "wall_stress.png", "rheology.png", "contacts.png"):
        assert fig in rep["figures"] and os.path.getsize(os.path.join(out, fig)) > 5000
    assert any(s["analysis"].startswith("waves") and "short tube" in s["reason"] for s in rep["skipped"])


def test_single_analysis_subcommand(sweep, tmp_path, capsys):
    out = str(tmp_path / "bev")
    assert main(["beverloo", sweep, "--out", out]) == 0
    assert "Beverloo: C =" in capsys.readouterr().out
    with open(os.path.join(out, "beverloo.json")) as fh:
        rep = json.load(fh)
    assert rep["beverloo"]["C"] is not None and os.path.exists(os.path.join(out, "beverloo.png"))
    assert not os.path.exists(os.path.join(out, "wall_stress.png"))


def test_cli_bad_input_one_line_error(tmp_path):
    bad = tmp_path / "run"
    bad.mkdir()
    (bad / "samples.h5").write_text("not hdf5")
    proc = subprocess.run([sys.executable, "-m", "postproc", "report", str(tmp_path / "missing")], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "no such file or folder" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "postproc", "flowrate", str(bad / "samples.h5")], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "cannot open as HDF5" in proc.stderr and "samples.h5" in proc.stderr


def test_postproc_never_imports_yade():
    code = "import sys, postproc.report, postproc.__main__; assert not any(m.startswith('yade') for m in sys.modules)"
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)


def test_info_subcommand(sweep, capsys):
    assert main(["info", sweep]) == 0
    info = json.loads(capsys.readouterr().out)
    assert len(info["runs"]) == 5 and {r["status"] for r in info["runs"]} == {"ok", "clogged"}
    assert info["runs"][0]["rows"]["orifice_crossings"] > 100


def test_cli_help_works_for_every_subcommand():
    import subprocess
    import sys
    for sub in ("", "report", "flowrate", "beverloo", "profiles", "walls", "rheology", "contacts", "waves", "info"):
        args = [sys.executable, "-m", "postproc"] + ([sub] if sub else []) + ["--help"]
        proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True)
        assert proc.returncode == 0, (sub, proc.stderr[-500:])

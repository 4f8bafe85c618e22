"""The inclined tube on tiny real scenes: a straight tube fed at its top (recirculating feed, no
funnel) with gravity rotated by 30 and 45 degrees flows steadily, conserves every particle
exactly and leaks none; an inclined funnel is refused.

The scene rotates gravity, g = (0, -g sin(a), -g cos(a)), and keeps the walls along z: the tube
axis *is* z, so the re-insertion layer (a height above the bed's top), the orifice plate and the
removal depth (heights along z), the leak test (distance from the z axis) and the slabs are all
along the tube axis. With a funnel the funnel would tilt with the tube, which is not the
experiment: ``tube_inclination > 0`` needs ``reservoir='tube'`` (:func:`tubeflow.core.params.validate_cross`).
"""
import math

import h5py
import numpy as np
import pytest

from conftest import load_json, requires_yade, run_yade

from tubeflow.core import params as P

ORIFICE = "orifice_0.00500"
ANGLES = (30.0, 45.0)
# tiny_recirculating cut down (its 8 mm tube and 4 mm head stated again): one fill round settled to a
# looser criterion, 0.3 s of discharge (~400 crossings; ~20 s per angle on one core)
SMALL = ["--preset", "tiny_recirculating", "--set", "tube_length=0.008", "--set", "fill_rounds=1",
         "--set", "settle_kinetic_energy=1e-3", "--set", "discharge_time_max=0.3"]


def test_inclined_funnel_is_refused_naming_the_parameter_and_the_allowed_combination():
    with pytest.raises(P.ParameterError) as exc:
        P.resolve("tiny", dict(tube_inclination=30.0))
    msg = str(exc.value)
    for frag in ("'tube_inclination'", "30.0", "reservoir='funnel'", "reservoir='tube'", "allowed"):
        assert frag in msg, (frag, msg)
    assert P.resolve("tiny", dict(tube_inclination=0.0))["tube_inclination"] == 0.0
    assert P.resolve("quick", dict(tube_inclination=45.0))["tube_inclination"] == 45.0


@requires_yade
def test_inclined_funnel_scene_exits_2_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    proc = run_yade("yade_scripts/tube_discharge.py", "--preset", "tiny", "--set", "tube_inclination=30",
                    "--out", str(out))
    assert proc.returncode == 2
    assert "'tube_inclination'" in proc.stderr and "reservoir='tube'" in proc.stderr
    assert not out.exists()


@pytest.fixture(scope="module")
def inclined(tmp_path_factory):
    cache = {}

    def get(angle):
        if angle not in cache:
            out = tmp_path_factory.mktemp(f"inclined_{angle:g}")
            proc = run_yade("yade_scripts/tube_discharge.py", *SMALL, "--set", f"tube_inclination={angle!r}",
                            "--out", str(out))
            assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
            cache[angle] = out
        return cache[angle]
    return get


@requires_yade
@pytest.mark.parametrize("angle", ANGLES)
def test_inclined_tube_flows_steadily_conserves_and_does_not_leak(inclined, angle):
    run = inclined(angle) / ORIFICE
    s = load_json(run / "summary.json")
    assert s["status"] == "ok", (s["status"], s["message"])
    assert s["feed"] == "recirculate" and s["parameters"]["tube_inclination"] == angle
    n, d = s["n_inserted"], s["particle_diameter"]
    # flow rate positive and steady over the report's steady window
    from postproc.report import run_record
    rec = run_record(str(run))
    w, ci = rec["mass_flow_rate"], rec["mass_flow_rate_ci95"]
    assert w > 0 and ci < 0.5 * w, (w, ci)
    assert w == pytest.approx(s["mass_flow_rate"], rel=0.02)          # the report and the scene agree
    t0, t1 = rec["steady_window"]
    assert 0 <= t0 < t1 <= s["t_simulated"] + 1e-9 and t1 - t0 > 0.5 * s["t_simulated"]
    with h5py.File(run / "samples.h5", "r") as f:
        g = f["geometry"].attrs
        assert g["gravity_y"] == pytest.approx(-9.81 * math.sin(math.radians(angle)), rel=1e-3)
        assert g["gravity_z"] == pytest.approx(-9.81 * math.cos(math.radians(angle)), rel=1e-3)
        assert g["gravity_x"] == 0.0
        t = np.sort(f["orifice_crossings/time"][:])
        cross_r = np.hypot(f["orifice_crossings/x"][:], f["orifice_crossings/y"][:])
        present = f["system_samples/n_present"][:]
        outside = f["system_samples/n_outside"][:]
        ov = max(f["system_samples/max_overlap_pp"][:].max(), f["system_samples/max_overlap_pw"][:].max())
        n_rows = f["reinsertions/id"].shape[0]
        ins_r = np.hypot(f["reinsertions/x"][:], f["reinsertions/y"][:])
        ins_z = f["reinsertions/z"][:]
    mid = 0.5 * (t0 + t1)
    first = np.count_nonzero((t >= t0) & (t < mid))
    second = np.count_nonzero((t >= mid) & (t < t1))
    assert first > 50 and abs(first - second) < 4 * np.sqrt(first + second) + 5, (first, second)
    # exact conservation: inserted = (present - pending) + discharged - re-inserted, at the end and
    # at every sample (the inventory never changes); every re-inserted particle crossed the orifice
    assert s["n_remaining"] - s["n_pending"] + s["n_discharged"] - s["n_reinserted"] == n
    assert np.all(present == n)
    assert n_rows == s["n_reinserted"] > 0.5 * n
    assert s["n_orifice_crossings"] >= s["n_reinserted"] and len(t) == s["n_orifice_crossings"]
    # no leak: no centre beyond the walls, every crossing inside the hole (its area-preserving
    # polygon radius), re-insertions inside the tube above the bed, small overlaps
    assert outside.max() == 0
    n_hole = max(s["parameters"]["facets_per_circle"], 24)
    r_hole = 0.5 * s["orifice_diameter"] / math.sqrt(n_hole * math.sin(2 * math.pi / n_hole) / (2 * math.pi))
    assert cross_r.max() < r_hole
    assert np.all(ins_r + 0.5 * d < 0.5 * s["tube_diameter"])
    assert np.all(ins_z >= s["reinsertion_height"] - 1e-12)
    assert ov < 0.05 and s["max_overlap_fraction"] < 0.05

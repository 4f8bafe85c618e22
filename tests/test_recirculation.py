"""The recirculating feed on a tiny real scene: exact conservation through >= 2 turnovers of the
inventory, no overlapping re-insertion, a constant free surface, and the batch flow rate."""
import json
import math
import os

import h5py
import numpy as np
import pytest

from conftest import ROOT, load_json, requires_yade, run_yade, scene_folder  # noqa: F401

import sys
sys.path.insert(0, ROOT)
from tubeflow.core.domain import free_surface_height  # noqa: E402

pytestmark = requires_yade
ORIFICE = "orifice_0.00500"


@pytest.fixture(scope="module")
def recirculating(tmp_path_factory):
    return scene_folder(tmp_path_factory, "recirc", "--preset", "tiny_recirculating")


@pytest.fixture(scope="module")
def batch_of_same_scene(recirculating, tmp_path_factory):
    return scene_folder(tmp_path_factory, "recirc_batch", "--preset", "tiny_recirculating", "--set", "feed='batch'",
                        "--stage", "discharge", "--filled", str(recirculating / "fill"))


def test_conservation_is_exact_through_two_turnovers(recirculating):
    s = load_json(recirculating / ORIFICE / "summary.json")
    assert s["status"] == "ok" and s["feed"] == "recirculate"
    n = s["n_inserted"]
    assert s["n_reinserted"] >= 2 * n, f"only {s['n_reinserted']} re-insertions for an inventory of {n}"
    # written-down invariant: inserted = (present - pending) + discharged - re-inserted
    assert s["n_remaining"] - s["n_pending"] + s["n_discharged"] - s["n_reinserted"] == n
    with h5py.File(recirculating / ORIFICE / "samples.h5", "r", swmr=True) as f:
        assert f["reinsertions/id"].shape[0] == s["n_reinserted"]
        assert np.all(f["system_samples/n_present"][:] == n)
        # every re-inserted particle crossed the orifice before: crossings >= re-insertions
        assert f["orifice_crossings/id"].shape[0] >= s["n_reinserted"]
        ids = f["reinsertions/id"][:]
        assert set(ids.tolist()) <= set(f["snapshots/id"][:].tolist()) or f["snapshots/id"].shape[0] == 0


def test_reinserted_particles_never_overlap(recirculating):
    s = load_json(recirculating / ORIFICE / "summary.json")
    d = s["particle_diameter"]
    gap = s["parameters"]["reinsertion_clearance"] * d
    with h5py.File(recirculating / ORIFICE / "samples.h5", "r", swmr=True) as f:
        c = f["reinsertions/clearance"][:]
        z = f["reinsertions/z"][:]
        r = np.hypot(f["reinsertions/x"][:], f["reinsertions/y"][:])
    assert c.size and np.all(c >= gap * (1 - 1e-9)), f"smallest clearance {c.min():.3g} m < {gap:.3g} m"
    assert np.all(r + 0.5 * d < 0.5 * s["tube_diameter"])          # inside the tube
    assert np.all((z >= s["reinsertion_height"] - 1e-12) & (z <= s["reinsertion_height"] + s["reinsertion_zone_height"] + 1e-12))
    assert s["max_overlap_fraction"] < 0.05


def test_free_surface_stays_within_two_diameters(recirculating):
    s = load_json(recirculating / ORIFICE / "summary.json")
    d = s["particle_diameter"]
    with h5py.File(recirculating / ORIFICE / "samples.h5", "r", swmr=True) as f:
        g = f["geometry"]
        lo, hi, vol = g["slab_z_lower"][:], g["slab_z_upper"][:], g["slab_volume"][:]
        sv = f["slab_samples/solid_volume"][:]
        t = f["slab_samples/time"][:]
    tube = hi <= s["parameters"]["tube_length"]
    phi_ref = float(np.median(sv[:, tube].sum(axis=1) / vol[tube].sum()))
    h = np.array([free_surface_height(lo, hi, row, vol, phi_ref) for row in sv])
    assert np.all(np.isfinite(h))
    h0 = h[0]
    assert np.max(np.abs(h - h0)) <= 2 * d, f"free surface moved by {np.max(np.abs(h - h0)) / d:.2f} d"
    assert t[-1] > 0.7


def test_recirculating_flow_rate_matches_the_batch_run(recirculating, batch_of_same_scene):
    r = load_json(recirculating / ORIFICE / "summary.json")
    b = load_json(batch_of_same_scene / ORIFICE / "summary.json")
    assert b["status"] == "ok" and b["feed"] == "batch"
    diff = r["mass_flow_rate"] - b["mass_flow_rate"]
    ci = math.hypot(r["mass_flow_rate_ci95"], b["mass_flow_rate_ci95"])
    assert abs(diff) <= ci, f"recirculating {r['mass_flow_rate']:.4g} vs batch {b['mass_flow_rate']:.4g} kg/s (±{ci:.2g})"
    # precision is bought with time: the recirculating run's window holds more crossings than
    # the whole batch bed (its interval also depends on the correlation time and the slow
    # relaxation of the recirculated bed, so the interval widths are not compared here)
    assert r["n_crossings_in_window"] > b["n_inserted"] > b["n_crossings_in_window"]


def test_a_filled_state_is_reused_for_another_wall_friction(recirculating, tmp_path):
    """feed='recirculate' + reuse_fill_material: the 0.5 fill discharged at friction_pw = 0.2 gives
    the flow rate of a fresh 0.2 fill within the intervals (the steady state forgets the fill);
    without the option, or with a batch feed, the mismatch is refused (exit 2)."""
    fill = str(recirculating / "fill")
    common = ("--preset", "tiny_recirculating", "--set", "friction_pw=0.2", "--set", "discharge_time_max=0.5")
    refused = run_yade("yade_scripts/tube_discharge.py", *common, "--stage", "discharge", "--filled", fill,
                       "--out", str(tmp_path / "refused"))
    assert refused.returncode == 2 and "friction_pw" in refused.stderr and "reuse_fill_material" in refused.stderr
    batch = run_yade("yade_scripts/tube_discharge.py", *common, "--set", "feed='batch'", "--set",
                     "reuse_fill_material=True", "--stage", "discharge", "--filled", fill, "--out", str(tmp_path / "b"))
    assert batch.returncode == 2 and "reuse_fill_material" in batch.stderr
    reused = run_yade("yade_scripts/tube_discharge.py", *common, "--set", "reuse_fill_material=True",
                      "--stage", "discharge", "--filled", fill, "--out", str(tmp_path / "reused"))
    assert reused.returncode == 0, reused.stdout[-2000:] + reused.stderr[-2000:]
    fresh = run_yade("yade_scripts/tube_discharge.py", *common, "--out", str(tmp_path / "fresh"))
    assert fresh.returncode == 0, fresh.stdout[-2000:] + fresh.stderr[-2000:]
    a = load_json(tmp_path / "reused" / ORIFICE / "summary.json")
    b = load_json(tmp_path / "fresh" / ORIFICE / "summary.json")
    assert a["reused_fill_material_changes"] == ["friction_pw"] and b["reused_fill_material_changes"] is None
    assert a["status"] == b["status"] == "ok"
    diff = a["mass_flow_rate"] - b["mass_flow_rate"]
    ci = math.hypot(a["mass_flow_rate_ci95"], b["mass_flow_rate_ci95"])
    assert abs(diff) <= ci, f"reused {a['mass_flow_rate']:.4g} vs fresh {b['mass_flow_rate']:.4g} kg/s (±{ci:.2g})"


def _discharge_on_fill(recirculating, out, *settings):
    """A tiny_recirculating discharge from the module's fill with ``--set`` ``settings``: its summary."""
    args = [a for kv in settings for a in ("--set", kv)]
    proc = run_yade("yade_scripts/tube_discharge.py", "--preset", "tiny_recirculating", *args, "--stage", "discharge",
                    "--filled", str(recirculating / "fill"), "--out", str(out))
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return load_json(out / ORIFICE / "summary.json")


def test_lattice_placement_conserves_and_keeps_the_flow_rate(recirculating, tmp_path):
    """reinsertion_placement='lattice' on the same fill: exact conservation, no overlapping
    re-insertion, re-inserted particles on the zone's lattice sites first, and the flow rate of
    the random placement within the intervals (the feed must not change what it feeds)."""
    from tubeflow.core.insertion import zone_lattice_sites
    out = tmp_path / "lattice"
    s = _discharge_on_fill(recirculating, out, "reinsertion_placement='lattice'", "discharge_time_max=0.4")
    ref = load_json(recirculating / ORIFICE / "summary.json")
    assert s["status"] == "ok" and s["parameters"]["reinsertion_placement"] == "lattice"
    n = s["n_inserted"]
    assert s["n_remaining"] - s["n_pending"] + s["n_discharged"] - s["n_reinserted"] == n
    assert s["n_reinserted"] >= 0.5 * n and s["max_overlap_fraction"] < 0.05
    d = s["particle_diameter"]
    gap = s["parameters"]["reinsertion_clearance"] * d
    with h5py.File(out / ORIFICE / "samples.h5", "r", swmr=True) as f:
        assert np.all(f["system_samples/n_present"][:] == n)
        pos = np.column_stack([f["reinsertions/x"][:], f["reinsertions/y"][:], f["reinsertions/z"][:]])
        c = f["reinsertions/clearance"][:]
    assert c.size and np.all(c >= gap * (1 - 1e-9))
    r_wall = float(np.max(np.hypot(pos[:, 0], pos[:, 1])))
    sites = zone_lattice_sites(s["reinsertion_height"], s["reinsertion_zone_height"], 0.5 * d, r_wall + 1e-9, gap)
    on_site = np.min(np.linalg.norm(pos[:, None, :] - sites[None, :, :], axis=2), axis=1) < 1e-9
    assert on_site.mean() > 0.5, f"only {on_site.mean():.0%} of the re-insertions on lattice sites"
    diff = s["mass_flow_rate"] - ref["mass_flow_rate"]
    ci = math.hypot(s["mass_flow_rate_ci95"], ref["mass_flow_rate_ci95"])
    assert abs(diff) <= ci, f"lattice {s['mass_flow_rate']:.4g} vs random {ref['mass_flow_rate']:.4g} kg/s (±{ci:.2g})"


def test_a_stop_set_by_the_minimum_window_reports_its_own_interval(recirculating, tmp_path):
    """The real scene with a loose target (50 %) and a 0.51 s minimum window: the first check it
    allows (t = 0.52 s; checks every 0.02 s from the opening, no warm-up) finds the half-width far
    below the target, so the stop was set by the minimum: the summary reports the batch-means
    half-width itself (interval_chose_stop False), and postproc's record says the same from
    summary.json."""
    from postproc.io import load_run
    from postproc.report import Options, analyse_run
    out = tmp_path / "minimum"
    s = _discharge_on_fill(recirculating, out, "target_ci95_fraction=0.5", "min_discharge_time=0.51")
    assert s["status"] == "ok" and s["stop_reason"] == "ci_target"
    window = s["t_simulated"] - s["estimate_start_time"]
    assert 0.51 <= window < 0.51 + s["parameters"]["stop_check_interval"]           # the first allowed check
    assert s["interval_chose_stop"] is False
    assert s["mass_flow_rate_ci95"] == s["mass_flow_rate_ci95_batch_means"] < 0.5 * s["mass_flow_rate"]
    rec = analyse_run(load_run(str(out / ORIFICE)), {"flowrate"}, Options()).record
    assert rec["mass_flow_rate_ci95"] == pytest.approx(rec["mass_flow_rate_ci95_batch_means"])
    assert "batch-means half-width" in rec["mass_flow_rate_interval"]

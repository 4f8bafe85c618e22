"""Pinned regression values of the tiny real scenes: particle counts exactly, flow rates, packing
fractions and the heap angle within tolerances derived from the measured seed noise.

Each scene of :data:`drivers.regression_reference.SCENES` (the tiny fill + 6 mm batch discharge,
the tiny recirculating discharge, the tiny angle-of-repose heap) runs once with the reference
seed on one thread (the ``batch`` scene is the shared ``tiny_sweep`` fixture, built by the same
command) and its numbers (:func:`drivers.regression_reference.measure`, the report's
numbers) are compared with ``tests/data/regression_reference.json``: particle counts must be
equal (the same seed on one thread is bitwise deterministic), every other number within its
stored ``tolerance`` = max(3 x the standard deviation over seeds 1..N, a small floor). The
recirculating flow rate (the precision estimator, ~3 000 crossings) has a tolerance below 10 %
of the rate (4.6 % measured), so a change that moves the flow rate by 10 % fails; the tiny batch
flow rates are noisier (seed spread 4 % and 8 %) and are pinned at their measured 3 sigma.

Regenerate the references (after a deliberate change of the physics or of these scenes):

    /usr/bin/python3 -m drivers.regression_reference --seeds 5

Planted-change check: ``TUBEFLOW_PLANT_FLOW_FACTOR=1.10 /usr/bin/python3 -m pytest -q
tests/test_regression.py`` multiplies every measured flow rate by 1.10 before the comparison
(read here only); the flow-rate tests must then fail.
"""
import json
import os

import pytest

from conftest import ROOT, requires_yade

from drivers import regression_reference as RR  # noqa: E402

pytestmark = requires_yade
with open(RR.REFERENCE) as _fh:
    REF = json.load(_fh)
PLANT = float(os.environ.get("TUBEFLOW_PLANT_FLOW_FACTOR", "1") or 1)


@pytest.fixture(scope="module")
def measured(tmp_path_factory, request):
    """Every scene once, with the reference seed (lazily, one per scene); the ``batch`` scene is
    the shared ``tiny_sweep`` fixture (conftest: the same command, the same seed)."""
    cache = {}

    def get(scene):
        if scene not in cache:
            if scene == "batch":
                out = str(request.getfixturevalue("tiny_sweep"))
            else:
                out = str(tmp_path_factory.mktemp("regression_" + scene))
                proc = RR.run_scene(scene, out, REF["reference_seed"])
                assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
            vals = RR.measure(scene, out)
            for k in vals:
                if k.startswith("mass_flow_rate"):
                    vals[k] *= PLANT
            cache[scene] = vals
        return cache[scene]
    return get


def test_reference_file_is_complete_and_tight_enough():
    assert REF["n_seeds"] >= 5 and 1 <= REF["reference_seed"] <= REF["n_seeds"]
    assert set(REF["scenes"]) == set(RR.SCENES)
    for name, sc in REF["scenes"].items():
        assert set(sc["quantities"]) == set(RR.QUANTITIES[name]), name
        assert sc["seeds"] == list(range(1, REF["n_seeds"] + 1))
        for q, e in sc["quantities"].items():
            assert len(e["seed_values"]) == REF["n_seeds"]
            assert e["value"] == e["seed_values"][REF["reference_seed"] - 1]
            if not e["exact"]:
                assert e["tolerance"] >= 3 * e["seed_sd"] - 1e-15, (name, q)
    sensitive = [e for sc in REF["scenes"].values() for q, e in sc["quantities"].items() if e["sensitive"]]
    assert sensitive and all(e["tolerance"] < 0.10 * e["value"] for e in sensitive)
    assert not RR.check_flow_rate_tolerances(REF["scenes"])      # sensitive flow-rate tolerances < 10 %


CASES = [(s, q) for s in RR.SCENES for q in RR.QUANTITIES[s]]


@pytest.mark.parametrize("scene, quantity", CASES, ids=[f"{s}.{q}" for s, q in CASES])
def test_pinned_value(measured, scene, quantity):
    e = REF["scenes"][scene]["quantities"][quantity]
    got = measured(scene)[quantity]
    if e["exact"]:
        assert got == e["value"], f"{scene}.{quantity}: {got!r} != pinned {e['value']!r} (exact)"
    else:
        dev = got - e["value"]
        assert abs(dev) <= e["tolerance"], (
            f"{scene}.{quantity}: {got:.6g} differs from the pinned {e['value']:.6g} by {dev:+.4g} "
            f"({dev / e['value']:+.1%}), tolerance {e['tolerance']:.4g} ({e['tolerance_rule']})")

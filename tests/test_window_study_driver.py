"""drivers.window_study on a synthetic long run (no YADE): the analysis reads the run folder the
driver's table would make, finds a stationary planted stream honest at every window, and writes
its JSON and Markdown; bad arguments exit 2 with a message."""
import json
import os

import numpy as np

import synthetic as S
from drivers import window_study as WS
from tubeflow.core.runfiles import orifice_run_name


def test_analyse_only_on_a_stationary_synthetic_run(tmp_path):
    out, docs, do = str(tmp_path / "ws"), str(tmp_path / "docs"), 0.0055
    S.discharge_run(os.path.join(WS.case_dir(out, do), orifice_run_name(do)), do, 4.3e-3,
                    np.random.default_rng(2), duration=6.0)
    rc = WS.main(["--analyse-only", "--orifices", str(do), "--out", out, "--docs", docs, "--segments", "0.25,0.5,1"])
    assert rc == 0
    res = json.load(open(os.path.join(docs, "window_study.json")))
    row = res["rows"][0]
    assert row["status"] == "ok" and [q["segment_length"] for q in row["rows"]] == [0.25, 0.5, 1.0]
    assert abs(row["long_run_rate"] - 4.3e-3) < 0.05 * 4.3e-3
    assert all(q["dispersion_ratio_ci95"][0] < 1.0 for q in row["rows"])     # no excess scatter planted
    md = open(os.path.join(docs, "window_study.md")).read()
    assert "D_o = 5.5 mm: ok" in md and "Shortest honest window" in md


def test_missing_run_is_reported_not_invented(tmp_path):
    rc = WS.main(["--analyse-only", "--orifices", "0.006", "--out", str(tmp_path / "ws"), "--docs", str(tmp_path / "d")])
    assert rc == 1
    res = json.load(open(tmp_path / "d" / "window_study.json"))
    assert res["rows"][0]["status"] == "no_output" and "rows" not in res["rows"][0]


def test_bad_arguments_exit_2(tmp_path, capsys):
    assert WS.main(["--segments", "0.5,x", "--out", str(tmp_path)]) == 2
    assert "--segments" in capsys.readouterr().err
    assert WS.main(["--segments", "0,1", "--out", str(tmp_path)]) == 2

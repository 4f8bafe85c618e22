"""Input is data: every path that reads a table value or a ``--set`` value reads it with the one
literal reader (:mod:`tubeflow.core.literal`) and refuses code before any of it runs.

Each escape expression below would create a marker file if it were ever evaluated; the tests
refuse every one through every path (the reader itself, ``--set``, ``drivers.campaign
validate`` / ``run`` / ``--slurm``, ``./run_all.sh campaign``, and the scene's own yade-batch
table reader under YADE) and check that no marker file exists afterwards."""
import os
import subprocess
import sys

import pytest

from conftest import ROOT, requires_yade, run_yade

from tubeflow.core import params as P
from tubeflow.core.literal import LiteralError, MAX_LENGTH, parse_literal

PY = "/usr/bin/python3" if os.path.exists("/usr/bin/python3") else sys.executable


def escapes(marker):
    """(shape, value text) pairs: each would touch ``marker`` if evaluated; none has a blank
    (a table cell cannot hold one; comprehensions need none: ``[(c)for(c)in(x)]``)."""
    m = repr(str(marker))
    touch = f"__import__('pathlib').Path({m}).touch()"
    return [
        ("dunder attributes", "[(c)for(c)in().__class__.__base__.__subclasses__()if(c.__name__=='Path')]"),
        ("call", f"open({m},'w')"),
        ("__import__", touch),
        ("comprehension", f"[__import__('os').system('touch'+chr(32)+{m})for(_)in[0]]"),
        ("lambda", f"(lambda:{touch})()"),
        ("f-string", 'f"{' + touch + '}"'),
        ("walrus", f"(x:={touch})"),
        ("starred", f"[*[{touch}]]"),
        ("nested list hiding a call", f"[[0.004,[{touch}]]]"),
        ("subscript", f"{{0:{touch}}}[0]"),
        ("operator", f"0.004+len(str({touch}))"),
        ("generator", f"list({touch}for(_)in(0,))"),
        ("very long", "[" + ",".join(["0.004"] * 400) + f",{touch}]"),
        ("deeply nested", "[" * 60 + touch + "]" * 60),
        ("math name reaching builtins", f"sqrt.__self__.__dict__['__builtins__']['__import__']('os')"),
    ]


LEGITIMATE = [("0.005", 0.005), ("-1e-3", -0.001), ("+2", 2), ("[0.004,0.005]", [0.004, 0.005]),
              ("'quick'", "quick"), ('"runs/x"', "runs/x"), ("True", True), ("False", False), ("None", None),
              ("(1,2.5)", (1, 2.5)), ("[]", []), ("inf", float("inf"))]


@pytest.mark.parametrize("text,value", LEGITIMATE)
def test_literals_are_read_as_written(text, value):
    assert parse_literal(text) == value


def test_every_escape_shape_is_refused_naming_its_construct(tmp_path):
    marker = tmp_path / "MARKER"
    shapes = escapes(marker)
    assert len(shapes) >= 10
    for shape, text in shapes:
        with pytest.raises(LiteralError) as exc:
            parse_literal(text)
        msg = str(exc.value)
        assert "\n" not in msg and "is not a literal" in msg, (shape, msg)
        assert len(msg) < 400, (shape, len(msg))
    assert not marker.exists()


def test_limits_and_refused_constants():
    assert parse_literal("[" + ",".join(["1"] * 10) + "]") == [1] * 10
    for text, why in (("x" * (MAX_LENGTH + 1), "longer than"), ("[[[[1]]]]", "nested deeper"), ("1j", "complex"),
                      ("b'x'", "bytes"), ("{1,2}", "a set"), ("nan.real", "attribute"), ("-'x'", "sign"),
                      ("quick", "the name 'quick'"), ("", "empty"), ("[0.004,", "syntax")):
        with pytest.raises(LiteralError, match=why):
            parse_literal(text)


def test_set_values_are_literals_or_bare_words(tmp_path):
    marker = tmp_path / "MARKER"
    assert P.parse_assignments(["reservoir=funnel", "seed=3", "orifice_diameters=[0.004]"]) == \
        dict(reservoir="funnel", seed=3, orifice_diameters=[0.004])
    for shape, text in escapes(marker):
        with pytest.raises(P.ParameterError, match=r"--set seed: value .* is not a literal"):
            P.parse_assignments([f"seed={text}"])
    assert not marker.exists()


def _escape_table(path, marker, column="friction_pw"):
    """A campaign table: one good line, then one line per escape shape in ``column``
    (``friction_pw`` or ``orifice_diameters``)."""
    good = {"friction_pw": "0.5", "orifice_diameters": "[0.004]"}
    cols = ["friction_pw", "orifice_diameters"]
    rows = ["description preset out stage " + " ".join(cols),
            "good 'tiny' 'runs/x' 'discharge' " + " ".join(good[c] for c in cols)]
    shapes = escapes(marker)
    for i, (_shape, text) in enumerate(shapes):
        vals = dict(good, **{column: text})
        rows.append(f"bad{i} 'tiny' 'runs/x{i}' 'discharge' " + " ".join(vals[c] for c in cols))
    path.write_text("\n".join(rows) + "\n")
    return shapes


def _run(args, cwd, timeout=120):
    env = dict(os.environ, PYTHONPATH=ROOT, OMP_NUM_THREADS="1")
    env.pop("YADE_BATCH", None)
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("column", ["friction_pw", "orifice_diameters"])
def test_campaign_validate_refuses_each_escape_line_naming_line_column_and_value(tmp_path, column):
    marker = tmp_path / "MARKER"
    table = tmp_path / "escape.table"
    shapes = _escape_table(table, marker, column)
    r = _run([PY, "-m", "drivers.campaign", "validate", str(table)], cwd=tmp_path)
    assert r.returncode == 2, r.stdout + r.stderr
    err = r.stdout + r.stderr
    for i in range(len(shapes)):
        line = [l for l in err.splitlines() if f"escape.table:{i + 3} (bad{i})" in l]
        assert len(line) == 1, (shapes[i][0], err[-3000:])
        assert f"{'parameter'} {column!r}: value " in line[0] and "is not a literal" in line[0], line[0]
    assert "escape.table:2 (good)" not in err
    assert not marker.exists()
    assert not (tmp_path / "runs").exists()


def test_campaign_run_slurm_and_run_all_refuse_before_anything_runs(tmp_path):
    marker = tmp_path / "MARKER"
    table = tmp_path / "escape.table"
    _escape_table(table, marker)
    for args in ([PY, "-m", "drivers.campaign", "run", str(table), "--jobs", "1"],
                 [PY, "-m", "drivers.campaign", "run", str(table), "--slurm"],
                 [os.path.join(ROOT, "run_all.sh"), "campaign", str(table)]):
        r = _run(args, cwd=tmp_path, timeout=300)
        assert r.returncode != 0, (args, r.stdout[-2000:])
        assert "is not a literal" in r.stdout + r.stderr, (args, (r.stdout + r.stderr)[-2000:])
        assert not marker.exists(), args
        assert not (tmp_path / "runs").exists(), args


@requires_yade
def test_scene_refuses_code_in_set_and_in_its_own_table_line(tmp_path):
    marker = tmp_path / "MARKER"
    touch = f"__import__('pathlib').Path({str(marker)!r}).touch()"
    r = run_yade("yade_scripts/tube_discharge.py", "--preset", "tiny", "--set", f"seed={touch}",
                 "--out", str(tmp_path / "o1"), "--dry-run", timeout=120)
    assert r.returncode == 2 and "--set seed: value" in r.stderr and "is not a literal (a call)" in r.stderr, r.stderr
    # the scene as a yade-batch job reads its line itself: the value is refused before YADE's eval
    table = tmp_path / "t.table"
    table.write_text("description preset out stage seed\n"
                     f"job1 'tiny' {str(tmp_path / 'o2')!r} 'fill' {touch}\n")
    r = run_yade("yade_scripts/tube_discharge.py", timeout=120, env={"YADE_BATCH": f"{table}:2"})
    assert r.returncode == 2, r.stdout[-2000:] + r.stderr[-2000:]
    assert f"table {table} line 2, column 'seed': value" in r.stderr and "is not a literal" in r.stderr, r.stderr
    table.write_text("description preset out stage !EXEC\n"
                     f"job1 'tiny' {str(tmp_path / 'o3')!r} 'fill' /bin/true\n")
    r = run_yade("yade_scripts/tube_discharge.py", timeout=120, env={"YADE_BATCH": f"{table}:2"})
    assert r.returncode == 2 and "column '!EXEC'" in r.stderr and "is not allowed" in r.stderr, r.stderr
    assert not marker.exists()
    assert not any((tmp_path / o).exists() for o in ("o1", "o2", "o3"))

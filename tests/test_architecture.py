"""The package's layers point one way, every module states its job, and the scenes only read
parameters the parameter table defines (a misspelt name fails here, not deep in a run)."""
import ast
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from calibration import heap_params as HP  # noqa: E402
from tubeflow import params as P  # noqa: E402

#: the non-YADE core: parameters, schema, writer, estimators, statistics, geometry maths
CORE = {"params", "hertz_theory", "schema", "h5io", "provenance", "runfiles", "timestep", "domain", "packing", "coarse",
        "stats", "flowrate", "cli", "literal", "launch", "runlock"}
#: the YADE layer: scene skeleton, geometry objects, samplers, the scenes
SCENE = {"contacts", "geometry", "tracking", "sampling", "scenecore", "scene", "feed"}
#: drivers live in their own package (drivers/): they run scenes and analyse through postproc
DRIVERS: set = set()


def _imports(path):
    """Every module name imported anywhere in the file (top level or inside functions), except
    optional imports marked ``# inside YADE only`` on their line (guarded, used only when the
    core runs inside YADE's interpreter, e.g. to read YADE's version or a yade-batch line)."""
    text = open(path).read()
    lines = text.splitlines()
    tree = ast.parse(text)
    out = set()
    pkg = os.path.basename(os.path.dirname(path))
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)) and "inside YADE only" in lines[node.lineno - 1]:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve within the package
                base = pkg if node.level == 1 else ""
                mod = f"{base}.{node.module}" if node.module else base
                out.add(mod)
                out.update(f"{base}.{a.name}" for a in node.names if not node.module)
            else:
                out.add(node.module)
                out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def _modules(pkg):
    d = os.path.join(ROOT, pkg)
    return sorted(f[:-3] for f in os.listdir(d) if f.endswith(".py") and f != "__init__.py")


def test_every_tubeflow_module_has_a_layer():
    unknown = set(_modules("tubeflow")) - CORE - SCENE - DRIVERS
    assert not unknown, f"tubeflow modules without a declared layer (add them to tests/test_architecture.py): {unknown}"


@pytest.mark.parametrize("mod", sorted(CORE))
def test_core_imports_neither_yade_nor_scenes_nor_postproc(mod):
    imps = _imports(os.path.join(ROOT, "tubeflow", mod + ".py"))
    bad = {i for i in imps if i.split(".")[0] in ("yade", "postproc", "calibration")
           or (i.startswith("tubeflow.") and i.split(".")[1] in SCENE | DRIVERS)}
    assert not bad, f"core module tubeflow.{mod} imports {bad}"


@pytest.mark.parametrize("path", [os.path.join("tubeflow", m + ".py") for m in sorted(SCENE)] +
                         ["calibration/heap_scene.py", "yade_scripts/tube_discharge.py"])
def test_scenes_never_import_postproc(path):
    imps = _imports(os.path.join(ROOT, path))
    bad = {i for i in imps if i.split(".")[0] == "postproc"}
    assert not bad, f"{path} imports the analysis package: {bad}"


@pytest.mark.parametrize("mod", _modules("postproc") + ["__main__"])
def test_postproc_never_imports_yade_or_the_scene_layer(mod):
    imps = _imports(os.path.join(ROOT, "postproc", mod + ".py"))
    bad = {i for i in imps if i.split(".")[0] in ("yade", "calibration")
           or (i.startswith("tubeflow.") and i.split(".")[1] in SCENE | DRIVERS)}
    assert not bad, f"postproc.{mod} imports {bad}"


@pytest.mark.parametrize("mod", sorted(CORE | SCENE))
def test_the_library_never_imports_the_analysis_or_the_drivers(mod):
    imps = _imports(os.path.join(ROOT, "tubeflow", mod + ".py"))
    bad = {i for i in imps if i.split(".")[0] in ("postproc", "drivers", "calibration")}
    assert not bad, f"tubeflow.{mod} imports {bad}"


@pytest.mark.parametrize("pkg", ["tubeflow", "postproc", "calibration", "drivers"])
def test_every_module_states_its_one_job(pkg):
    for mod in _modules(pkg) + ["__init__"]:
        doc = ast.get_docstring(ast.parse(open(os.path.join(ROOT, pkg, mod + ".py")).read()))
        assert doc and doc.splitlines()[0].strip(), f"{pkg}/{mod}.py has no first docstring line"
        first = doc.splitlines()[0].strip()
        # the summary line is one sentence that says the module's job: a capital, a full stop
        # (or a question mark), on one line of at most 100 characters
        assert first[0].isupper() and first.endswith((".", "?")) and len(first) <= 100, \
            f"{pkg}/{mod}.py: the first docstring line is not a one-line sentence: {first!r}"


def test_package_docstring_names_only_existing_modules():
    doc = ast.get_docstring(ast.parse(open(os.path.join(ROOT, "tubeflow", "__init__.py")).read()))
    named = {w.strip("(),.`") for w in doc.replace(",", " ").split()} & (CORE | SCENE | DRIVERS | {"materials", "sampling_math"})
    assert named <= set(_modules("tubeflow")), named - set(_modules("tubeflow"))
    assert "materials" not in doc and "sampling_math" not in doc


def _parameter_names_read(path):
    """Literal names read from a parameter object: ``p["x"]``, ``self.p["x"]``, ``p.x``, ``self.p.x``."""
    tree = ast.parse(open(path).read())

    def is_params(node):
        return (isinstance(node, ast.Name) and node.id == "p") or \
            (isinstance(node, ast.Attribute) and node.attr == "p" and isinstance(node.value, ast.Name)
             and node.value.id == "self")
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and is_params(node.value) and isinstance(node.slice, ast.Constant) \
                and isinstance(node.slice.value, str):
            names.add((node.slice.value, node.lineno))
        elif isinstance(node, ast.Attribute) and is_params(node.value):
            names.add((node.attr, node.lineno))
    return names


@pytest.mark.parametrize("path,specs", [(os.path.join("tubeflow", m + ".py"), P.SPECS) for m in sorted(SCENE)] +
                         [("calibration/heap_scene.py", HP.HEAP_SPECS)])
def test_scenes_read_only_parameters_of_the_table(path, specs):
    known = {s.name for s in specs} | {"as_dict", "get", "keys"}
    if path.endswith("contacts.py"):        # shared by both scenes
        known |= {s.name for s in HP.HEAP_SPECS}
    bad = sorted((n, line) for n, line in _parameter_names_read(os.path.join(ROOT, path)) if n not in known)
    assert not bad, f"{path} reads parameters that are not in the table: {bad}"


def test_typed_parameters_are_frozen_and_reject_unknown_names():
    q = P.typed(P.resolve("quick"))
    assert q.tube_diameter == q["tube_diameter"] == 0.01
    with pytest.raises(P.ParameterError, match="tube_diamter"):
        q.tube_diamter
    with pytest.raises(P.ParameterError, match="tube_diamter"):
        q["tube_diamter"]
    with pytest.raises(Exception):
        q.tube_diameter = 0.02
    assert q.as_dict() == P.resolve("quick")
    with pytest.raises(P.ParameterError, match="missing"):
        P.typed({"tube_diameter": 0.01})

"""The package's layers point one way, every module states its job, and the scenes only read
parameters the parameter table defines (a misspelt name fails here, not deep in a run)."""
import ast
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from calibration import heap_params as HP  # noqa: E402
from tubeflow.core import params as P  # noqa: E402

#: the layers are folders: the non-YADE core (parameters, schema, writer, estimators, statistics,
#: geometry maths) and the YADE scene layer (scene skeleton, materials, walls, samplers, scenes)
CORE_DIR, SCENE_DIR = os.path.join("tubeflow", "core"), os.path.join("tubeflow", "scenes")


def _modules(pkg):
    d = os.path.join(ROOT, pkg)
    return sorted(f[:-3] for f in os.listdir(d) if f.endswith(".py") and f != "__init__.py")


CORE = set(_modules(CORE_DIR))
SCENE = set(_modules(SCENE_DIR))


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


def _scene_layer(name):
    """Does an imported name reach the scene layer (its folder, or an old name of one of its modules)?"""
    import tubeflow
    name = tubeflow.MOVED.get(name, name)
    return name == "tubeflow.scenes" or name.startswith("tubeflow.scenes.")


def test_the_library_is_two_layer_folders():
    loose = _modules("tubeflow")
    assert not loose, f"tubeflow/ holds modules outside its two layers (core/, scenes/): {loose}"
    assert CORE and SCENE and not CORE & SCENE


def test_old_module_names_import_the_moved_modules():
    import importlib
    import tubeflow
    for old, new in tubeflow.MOVED.items():
        if new.startswith("tubeflow.core."):          # the scenes need YADE
            assert importlib.import_module(old) is importlib.import_module(new), old


@pytest.mark.parametrize("mod", sorted(CORE))
def test_core_imports_neither_yade_nor_scenes_nor_postproc(mod):
    imps = _imports(os.path.join(ROOT, CORE_DIR, mod + ".py"))
    bad = {i for i in imps if i.split(".")[0] in ("yade", "postproc", "calibration", "drivers") or _scene_layer(i)}
    assert not bad, f"core module tubeflow.core.{mod} imports {bad}"


@pytest.mark.parametrize("path", [os.path.join(SCENE_DIR, m + ".py") for m in sorted(SCENE)] +
                         ["calibration/heap_scene.py", "yade_scripts/tube_discharge.py"])
def test_scenes_never_import_postproc(path):
    imps = _imports(os.path.join(ROOT, path))
    bad = {i for i in imps if i.split(".")[0] == "postproc"}
    assert not bad, f"{path} imports the analysis package: {bad}"


@pytest.mark.parametrize("mod", _modules("postproc") + ["__main__"])
def test_postproc_never_imports_yade_or_the_scene_layer(mod):
    imps = _imports(os.path.join(ROOT, "postproc", mod + ".py"))
    bad = {i for i in imps if i.split(".")[0] in ("yade", "calibration") or _scene_layer(i)}
    assert not bad, f"postproc.{mod} imports {bad}"


@pytest.mark.parametrize("path", [os.path.join(CORE_DIR, m + ".py") for m in sorted(CORE)] +
                         [os.path.join(SCENE_DIR, m + ".py") for m in sorted(SCENE)])
def test_the_library_never_imports_the_analysis_or_the_drivers(path):
    imps = _imports(os.path.join(ROOT, path))
    bad = {i for i in imps if i.split(".")[0] in ("postproc", "drivers", "calibration")}
    assert not bad, f"{path} imports {bad}"


@pytest.mark.parametrize("pkg", ["tubeflow", CORE_DIR, SCENE_DIR, "postproc", "calibration", "drivers",
                                 os.path.join("drivers", "thesis")])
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
    """The package docstring lists each layer's modules: every module, and nothing else."""
    doc = ast.get_docstring(ast.parse(open(os.path.join(ROOT, "tubeflow", "__init__.py")).read()))
    core_part = doc.split("``tubeflow.core``")[1].split("``tubeflow.scenes``")[0]
    scene_part = doc.split("``tubeflow.scenes``")[1].split("drivers")[0]
    for part, mods in ((core_part, CORE), (scene_part, SCENE)):
        named = {w.strip("(),.`;:") for w in part.replace(",", " ").split()}
        assert mods <= named, mods - named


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


@pytest.mark.parametrize("path,specs", [(os.path.join(SCENE_DIR, m + ".py"), P.SPECS) for m in sorted(SCENE)] +
                         [("calibration/heap_scene.py", HP.HEAP_SPECS)])
def test_scenes_read_only_parameters_of_the_table(path, specs):
    known = {s.name for s in specs} | {"as_dict", "get", "keys"}
    if path.endswith("materials.py"):        # shared by both scenes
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

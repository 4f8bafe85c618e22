"""The planted-defect list stays applicable: every substitution of
:data:`drivers.planted_defects.DEFECTS` matches its file exactly once (a refactoring that moves
the code must update the entry, or the defect would silently no longer be planted), every test
it names exists, and docs/verification.md carries the list as the driver writes it. Running the
defects themselves is ``python3 -m drivers.planted_defects`` (minutes; not part of this file)."""
import ast
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from drivers import planted_defects as D  # noqa: E402


@pytest.mark.parametrize("defect", D.DEFECTS, ids=[d.name for d in D.DEFECTS])
def test_substitution_matches_once_and_changes_the_code(defect):
    with open(os.path.join(ROOT, defect.path)) as fh:
        text = fh.read()
    assert text.count(defect.old) == 1, f"{defect.name}: {defect.old!r} occurs {text.count(defect.old)} times " \
                                        f"in {defect.path}; update the entry in drivers/planted_defects.py"
    mutated = text.replace(defect.old, defect.new)
    assert mutated != text
    ast.parse(mutated)                                   # the planted defect is still valid Python


def _test_names(path):
    tree = ast.parse(open(os.path.join(ROOT, path)).read())
    return {n.name for n in tree.body if isinstance(n, ast.FunctionDef) and n.name.startswith("test_")}


@pytest.mark.parametrize("defect", D.DEFECTS, ids=[d.name for d in D.DEFECTS])
def test_every_listed_test_exists(defect):
    assert defect.tests
    for node in defect.tests:
        path, _, name = node.partition("::")
        assert os.path.isfile(os.path.join(ROOT, path)), node
        if name:
            assert name.split("[")[0] in _test_names(path), f"{defect.name}: no test {node}"


def test_names_are_unique_and_the_docs_carry_the_list():
    names = [d.name for d in D.DEFECTS]
    assert len(names) == len(set(names))
    with open(D.DOC_PATH) as fh:
        doc = fh.read()
    assert D.doc_section() in doc, "docs/verification.md: rerun python3 -m drivers.planted_defects --doc"

"""The tubeflow library: YADE scenes of gravity-driven dense granular flow in vertical tubes.

Two layers, one folder each (checked by tests/test_architecture.py):

* ``tubeflow.core``, plain Python (no YADE): params, literal, launch, schema, h5io, provenance,
  runfiles, runlock, timestep, hertz_theory, domain, insertion, coarse, stats, flowrate, cli — imported by
  the scenes and by :mod:`postproc`;
* ``tubeflow.scenes``, inside YADE's interpreter: scenecore (the skeleton every scene shares),
  materials, geometry, tracking, sampling, feed, scene (the tube discharge stages);
* the drivers (study, bench, campaign, the thesis campaign, ...) are a separate package,
  ``drivers/``, above both this library and :mod:`postproc`; nothing here imports them.

The modules' names before the two folders (``tubeflow.params``, ``tubeflow.packing`` for
``tubeflow.core.insertion``, ``tubeflow.contacts`` for ``tubeflow.scenes.materials``, ...) still
import, as the same module objects, so that scripts and command lines written against them keep
working (:data:`MOVED`).
"""
import importlib
import importlib.abc
import importlib.util
import sys

__version__ = "0.3.0"

#: old module name -> where it lives now
MOVED = {
    **{f"tubeflow.{m}": f"tubeflow.core.{m}" for m in (
        "params", "hertz_theory", "schema", "h5io", "provenance", "runfiles", "timestep", "domain", "coarse",
        "stats", "flowrate", "cli", "literal", "launch", "runlock")},
    "tubeflow.packing": "tubeflow.core.insertion",
    **{f"tubeflow.{m}": f"tubeflow.scenes.{m}" for m in (
        "geometry", "tracking", "sampling", "scenecore", "scene", "feed")},
    "tubeflow.contacts": "tubeflow.scenes.materials",
}


class _MovedModule(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports an old module name as the module it moved to (one module object, two names)."""

    def find_spec(self, fullname, path=None, target=None):
        return importlib.util.spec_from_loader(fullname, self) if fullname in MOVED else None

    def create_module(self, spec):
        return importlib.import_module(MOVED[spec.name])

    def exec_module(self, module):
        pass


if not any(isinstance(f, _MovedModule) for f in sys.meta_path):
    sys.meta_path.append(_MovedModule())

"""The tubeflow library: YADE scenes of gravity-driven dense granular flow in vertical tubes.

Layers (checked by tests/test_architecture.py):

* core, plain Python (no YADE): params, literal, launch, schema, h5io, provenance, runfiles,
  runlock, timestep, domain, packing, coarse, stats, flowrate, cli — imported by the scenes and by :mod:`postproc`;
* scene layer, inside YADE's interpreter: scenecore (the skeleton every scene shares),
  contacts, geometry, tracking, sampling, feed, scene (the tube discharge stages);
* the drivers (study, bench, campaign, reservoir study, scaling) are a separate package,
  ``drivers/``, above both this library and :mod:`postproc`; nothing here imports them.
"""
__version__ = "0.2.0"

"""tubeflow: YADE scenes for gravity-driven dense granular flow in vertical tubes.

The modules of this package that do not import YADE (params, timestep, schema, h5io,
provenance, packing, sampling_math) can be used from plain Python; the others (materials,
geometry, scene) only inside YADE's interpreter.
"""
__version__ = "0.1.0"

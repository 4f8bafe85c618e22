"""The plain-Python core: parameters, schema, writer, estimators, statistics, geometry maths.

Nothing here imports YADE, the scenes, :mod:`postproc` or the drivers: the scenes and the
analysis both stand on it.
"""

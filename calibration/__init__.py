"""Calibration: angle of repose to particle friction, and the wall-friction tuning loop.

tubeflow calibration: angle of repose -> particle-particle friction, and the wall-friction
tuning loop on the discharge scene (see docs/calibration.md).

Pure-Python modules (usable from /usr/bin/python3 and the tests): ``heap_params``,
``heap_geometry``, ``slope``, ``search``, ``beverloo_fit``, ``targets``, ``records``,
``calibrate_friction``, ``tune_wall_friction``, ``sensitivity``. ``heap_scene`` and the
script ``angle_of_repose.py`` run inside YADE.
"""

"""The YADE scene layer: the scene skeleton, materials and contact law, walls, samplers, stages.

Runs inside YADE's interpreter only; imports :mod:`tubeflow.core`, never :mod:`postproc`.
"""

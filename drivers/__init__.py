"""The drivers run the scenes as subprocesses and analyse their output through postproc.

tubeflow drivers: plain-Python programs that run the scenes as subprocesses and analyse their
output through :mod:`postproc` (study, bench, campaign, reservoir study, scaling, waves, ...);
the thesis campaign has a folder of its own, :mod:`drivers.thesis`.

They sit above both the library (:mod:`tubeflow`) and the analysis package; nothing imports them.
"""

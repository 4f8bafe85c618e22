"""The analysis package turns HDF5 sample files into the thesis' results (no YADE).

Plain Python (numpy, scipy, matplotlib with the Agg backend, h5py); never imports YADE.
Command line: ``python3 -m postproc report RUN_OR_SWEEP_DIR [--out DIR]`` (see ``__main__``).

Modules (each one job; this file imports none of them, so the YADE scene can import
:mod:`postproc.flowrate` without pulling in matplotlib):

* :mod:`postproc.io` — :class:`~postproc.io.SampleFile` reader (SWMR, shortest column,
  validation with errors naming file and group), :func:`~postproc.io.discover` run/sweep folders
* :mod:`tubeflow.core.stats` (core layer) — fits with Student-t 95 % intervals, batch means, correlation time, propagation
* :mod:`postproc.flowrate` — steady window, mass flow rate and its batch-means interval (one
  estimator, batch length from the correlation time), mass flux, the stopping rule's widening
* :mod:`postproc.beverloo` — eq. 1 fit of C and k, un-choking detection
* :mod:`postproc.velocity` — ring profiles from plane crossings, eq. 22 Gaussian fit, shear band
* :mod:`postproc.profiles` — time-averaged radial φ and velocity profiles from ``/ring_samples``
  (schema v2) with batch-means intervals, eq. 22 fit with batch-fit intervals
* :mod:`postproc.packing` — exact sphere–annulus volumes, radial φ profile, tube φ, eq. 26
* :mod:`postproc.walls` — wall stresses vs depth, Janssen eq. 24 fit, Mohr–Coulomb eq. 23
* :mod:`postproc.rheology` — inertial number, μ(I) fit, quasi-static flag
* :mod:`postproc.contacts` — particle–wall contacts per area, area per contact
* :mod:`postproc.waves` — axial profiles, space–time field, wave speed, amplitude growth
* :mod:`postproc.plots` — the figures; :mod:`postproc.report` — the whole report
"""
__version__ = "0.1.0"

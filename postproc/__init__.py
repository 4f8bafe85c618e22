"""tubeflow analysis package: turns HDF5 sample files into the thesis' results.

Plain Python (numpy, scipy, matplotlib, h5py); never imports YADE.
"""
__version__ = "0.1.0"

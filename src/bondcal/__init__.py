"""bondcal: calibration of DEM bonded-particle model parameters against compression tests."""

__version__ = "0.1.0"

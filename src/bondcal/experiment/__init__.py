"""Measured compression curves -> calibration targets (crushing displacement and load).

:func:`read_curves` reads the files universal testers export (Instron Bluehill 2.0 and Universal,
ZwickRoell testXpert, Shimadzu Trapezium, MTS TestSuite, plain CSV/TSV/XLSX) into :class:`Curve`
objects in SI units; :func:`compute_targets` finds each crushing point with the shared detector
and the statistics across repeats; :func:`plot_targets` draws them.
"""

from .plot import plot_targets
from .readers import CURVE_SUFFIXES, LAYOUTS, Curve, read_curves
from .targets import TargetResult, compute_targets, grubbs_outliers, iqr_outliers

__all__ = ["Curve", "read_curves", "LAYOUTS", "CURVE_SUFFIXES", "compute_targets",
           "TargetResult", "plot_targets", "iqr_outliers", "grubbs_outliers"]

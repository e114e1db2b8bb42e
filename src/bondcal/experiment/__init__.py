"""Measured compression curves -> calibration targets (crushing displacement and load).

:func:`read_curves` reads the files universal testers export (Instron Bluehill 2.0 and Universal,
ZwickRoell testXpert, Shimadzu Trapezium, MTS TestSuite, plain CSV/TSV/XLSX) into :class:`Curve`
objects in SI units; :func:`compute_targets` finds each crushing point with the shared detector
and the statistics across repeats; :func:`plot_targets` draws them.

The names are loaded on first use (PEP 562), so that ``bondcal --help`` does not pay for pandas,
scipy and matplotlib.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Curve": "readers", "read_curves": "readers", "LAYOUTS": "readers", "CURVE_SUFFIXES": "readers",
    "compute_targets": "targets", "TargetResult": "targets", "iqr_outliers": "targets",
    "grubbs_outliers": "targets", "plot_targets": "plot",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)

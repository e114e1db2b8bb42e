"""Geometric (log-scale) coding of a factor: the coded value is linear in ln x.

DEM responses are close to power laws of stiffness, strength and bond radius, so a factor with a
positive range is often coded on ln x rather than x. Two coded ranges are in use, and both go
through :func:`geometric_coded` and :func:`geometric_natural`:

* ``centred=True``: -1 at LOW, +1 at HIGH, 0 at sqrt(LOW HIGH), the design's coded units
  (:func:`bondcal.doe.ascent.target_path` with ``scale="log"``);
* ``centred=False``: 0 at LOW, 1 at HIGH, the unit cube of :class:`bondcal.inference.loggp.Box`.

Each keeps its own order of floating-point operations (the two are equal in exact arithmetic,
not in the last bit), so the numbers of either caller are the ones it always gave.
"""

from __future__ import annotations

import numpy as np


def geometric_coded(x, low, high, *, centred: bool):
    """Natural values -> geometrically coded values.

    Parameters
    ----------
    x : float or array_like
        Natural values, in the units of ``low`` and ``high`` (e.g. Pa, m). ``centred``: values
        <= 0 are taken as 1e-300 (far below LOW); otherwise they must be > 0.
    low, high : float or ndarray
        The range, same units, ``0 < low < high``; arrays (one entry per column) broadcast
        against ``x``.
    centred : bool
        True: -1 at ``low`` and +1 at ``high``; False: 0 at ``low`` and 1 at ``high``.

    Returns
    -------
    ndarray
        Coded values (dimensionless); beyond the range outside [-1, 1] (or [0, 1]).
    """
    if centred:
        lc, lh = 0.5 * (np.log(low) + np.log(high)), 0.5 * (np.log(high) - np.log(low))
        return (np.log(np.maximum(np.asarray(x, float), 1e-300)) - lc) / lh
    return np.log(x / low) / np.log(high / low)


def geometric_natural(c, low, high, *, centred: bool):
    """Geometrically coded values -> natural values (the inverse of :func:`geometric_coded`).

    Parameters
    ----------
    c : float or array_like
        Coded values (dimensionless).
    low, high : float or ndarray
        The range in natural units (e.g. Pa, m), ``0 < low < high``; arrays broadcast against ``c``.
    centred : bool
        As for :func:`geometric_coded`.

    Returns
    -------
    ndarray
        Natural values, in the units of ``low`` and ``high``.
    """
    if centred:
        lc, lh = 0.5 * (np.log(low) + np.log(high)), 0.5 * (np.log(high) - np.log(low))
        return np.exp(lc + np.asarray(c, float) * lh)
    return low * (high / low) ** c

"""The crushing-point detector shared by measured curves and DEM runs.

Definition (the paper's "ultimate crushing displacement and load"): after first contact, the
crushing point is the highest force reached before the force first falls below
``(1 - drop_fraction)`` times the running peak. Displacement is measured from first contact, the
first sample whose force reaches ``contact_threshold_N``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputFileError


@dataclass(frozen=True)
class CrushingPoint:
    """Result of :func:`detect_crushing`.

    Attributes
    ----------
    found : bool
        True when a peak followed by the required drop exists.
    displacement_m : float
        Travel from first contact to the peak (m); NaN when not found.
    load_N : float
        Force at the peak (N); NaN when not found.
    peak_index : int
        Index of the peak sample (-1 when not found).
    contact_index : int
        Index of first contact (-1 when the force never reaches the threshold).
    drop_index : int
        First sample below the drop level (-1 when not found).
    reason : str
        Why nothing was found ("" when found).
    """

    found: bool
    displacement_m: float
    load_N: float
    peak_index: int
    contact_index: int
    drop_index: int
    reason: str = ""


def detect_crushing(
    displacement_m,
    force_N,
    *,
    drop_fraction: float = 0.3,
    contact_threshold_N: float = 0.05,
    source: str = "curve",
) -> CrushingPoint:
    """Find the crushing point of a force-displacement curve.

    Parameters
    ----------
    displacement_m : array_like, shape (n,)
        Platen travel (m), increasing with compression. Its origin does not matter.
    force_N : array_like, shape (n,)
        Compressive force (N), positive in compression.
    drop_fraction : float
        Relative drop after the peak that marks crushing, in (0, 1).
    contact_threshold_N : float
        Force that defines first contact (N).
    source : str
        Name of the curve for error messages.

    Returns
    -------
    CrushingPoint
        ``found`` is False (with ``reason``) when there is no contact or no drop.

    Raises
    ------
    InputFileError
        When the arrays differ in length, are empty or contain NaN.
    """
    x = np.asarray(displacement_m, dtype=float)
    f = np.asarray(force_N, dtype=float)
    if x.ndim != 1 or x.shape != f.shape or x.size == 0:
        raise InputFileError(
            f"{source}: displacement and force must be 1-D arrays of equal length; "
            f"got shapes {x.shape} and {f.shape}."
        )
    for name, a in (("displacement", x), ("force", f)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise InputFileError(f"{source}: {name} is not finite at sample {bad[0]} ({a[bad[0]]!r}).")
    if not 0.0 < drop_fraction < 1.0:
        raise InputFileError(f"{source}: drop_fraction must be in (0, 1), got {drop_fraction!r}.")

    touching = np.flatnonzero(f >= contact_threshold_N)
    if touching.size == 0:
        return CrushingPoint(False, np.nan, np.nan, -1, -1, -1,
                             f"force never reaches the contact threshold {contact_threshold_N:g} N")
    c = int(touching[0])
    fc = f[c:]
    running_peak = np.maximum.accumulate(fc)
    below = np.flatnonzero(fc < (1.0 - drop_fraction) * running_peak)
    if below.size == 0:
        return CrushingPoint(False, np.nan, np.nan, -1, c, -1,
                             f"no drop of {drop_fraction:.0%} after the peak "
                             f"(peak {running_peak[-1]:.4g} N at the end of the curve)")
    d = int(below[0])
    p = int(np.argmax(fc[:d]))
    return CrushingPoint(True, float(x[c + p] - x[c]), float(fc[p]), c + p, c, c + d)

"""Features of one force-travel curve, for measured repeats and engine runs alike.

Every feature counts from the crushing point of the one shared detector,
:func:`bondcal.core.crushing.detect_crushing`, so a tester curve and a simulated curve give them
the same way. With ``u`` the travel from the detector's origin (first contact, or the
toe-compensated origin), ``F_c`` the crushing load and ``u_c`` the crushing displacement:

``crushing_displacement_m``, ``crushing_load_N``
    The detector's crushing point (``u_c``, ``F_c``).
``secant_stiffness_25_N_per_m``, ``_50_``, ``_75_``
    ``q F_c / u_q`` for ``q`` = 0.25, 0.5, 0.75, where ``u_q`` is the travel at which the rising
    branch (first contact to the crushing sample) first reaches ``q F_c``, linearly interpolated
    between that sample and the one before it. NaN when ``u_q <= 0`` (the force is already there
    at the origin, as past a toe-compensated origin).
``work_to_crushing_J``
    ``integral F du`` from ``u = 0`` to ``u_c``: the trapezoid rule over the recorded samples from
    the one before first contact to the crushing sample, the polyline cut at ``u = 0``.
``post_peak_drop``
    ``1 - max(min F, 0) / F_c`` over the samples within ``post_peak_window_m`` of travel after the
    crushing point (dimensionless, 0 to 1): how much of the load is lost that soon. NaN when the
    record ends before the window does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .crushing import NOISE_FACTOR, SUSTAIN_SAMPLES, CrushingPoint, detect_crushing, orient
from .errors import InputFileError


@dataclass(frozen=True)
class Feature:
    """One curve feature: its name (with the SI unit), the unit, what it means, a short symbol."""

    name: str
    unit: str
    meaning: str
    symbol: str


#: Fractions of the crushing load at which the secant stiffness is taken.
SECANT_FRACTIONS = (0.25, 0.5, 0.75)
#: Default travel window after the crushing point for ``post_peak_drop`` (m): 40 µm, inside the
#: 50 µm the built-in engine records past the crushing point (``loading.stop_travel_after_crush``).
POST_PEAK_WINDOW_M = 40e-6

#: Every feature of :func:`curve_features`, in its order.
FEATURES: tuple[Feature, ...] = (
    Feature("crushing_displacement_m", "m", "travel from first contact to the crushing point", "u_c"),
    Feature("crushing_load_N", "N", "force at the crushing point", "F_c"),
    *(Feature(f"secant_stiffness_{round(q * 100)}_N_per_m", "N/m",
              f"force over travel where the rise first reaches {q:.0%} of the crushing load",
              f"k{round(q * 100)}") for q in SECANT_FRACTIONS),
    Feature("work_to_crushing_J", "J", "work of the platen from first contact to the crushing point", "W_c"),
    Feature("post_peak_drop", "1", "fraction of the crushing load lost within the window after it", "drop"),
)
FEATURE_NAMES: tuple[str, ...] = tuple(f.name for f in FEATURES)


def curve_features(displacement_m, force_N, *, drop_fraction: float = 0.3,
                   contact_threshold_N: float = 0.05, source: str = "curve",
                   noise_floor_N: float | None = None, noise_factor: float = NOISE_FACTOR,
                   sustain_samples: int = SUSTAIN_SAMPLES, toe_compensation: bool = False,
                   post_peak_window_m: float = POST_PEAK_WINDOW_M,
                   crushing: CrushingPoint | None = None) -> dict[str, float]:
    """Every feature of :data:`FEATURES` for one force-travel curve (module docstring).

    Parameters
    ----------
    displacement_m, force_N : array_like, shape (n,)
        Platen travel (m) and compressive force (N), oriented as :func:`detect_crushing` does.
    drop_fraction, contact_threshold_N, noise_floor_N, noise_factor, sustain_samples, toe_compensation
        The detector's settings (:func:`bondcal.core.crushing.detect_crushing`).
    source : str
        Name of the curve for messages.
    post_peak_window_m : float
        Travel after the crushing point over which ``post_peak_drop`` is taken (m), > 0.
    crushing : CrushingPoint, optional
        The detector's result for this curve with these settings, when the caller has it already.

    Returns
    -------
    dict
        Feature name -> value in SI (NaN where a feature is undefined for the curve).

    Raises
    ------
    InputFileError
        The curve has no crushing point (naming ``source`` and the detector's reason), is
        malformed, or ``post_peak_window_m`` is not a positive number.
    """
    if not (isinstance(post_peak_window_m, (int, float)) and 0 < post_peak_window_m < math.inf):
        raise InputFileError(f"{source}: post_peak_window_m must be a positive number of metres, "
                             f"got {post_peak_window_m!r}.")
    cp = crushing
    if cp is None:
        cp = detect_crushing(displacement_m, force_N, drop_fraction=drop_fraction,
                             contact_threshold_N=contact_threshold_N, source=source,
                             noise_floor_N=noise_floor_N, noise_factor=noise_factor,
                             sustain_samples=sustain_samples, toe_compensation=toe_compensation)
    if not cp.found:
        raise InputFileError(f"{source}: no crushing point, so no curve features: {cp.reason}.")
    x, f = orient(displacement_m, force_N)
    u = x - cp.origin_m
    c, p = cp.contact_index, cp.peak_index
    load = float(f[p])
    out = {"crushing_displacement_m": float(cp.displacement_m), "crushing_load_N": float(cp.load_N)}
    for q in SECANT_FRACTIONS:
        uq = _travel_at(u, f, c, p, q * load)
        out[f"secant_stiffness_{round(q * 100)}_N_per_m"] = q * load / uq if uq > 0 else math.nan
    out["work_to_crushing_J"] = _area_from_zero(u[max(c - 1, 0): p + 1], f[max(c - 1, 0): p + 1])
    out["post_peak_drop"] = _post_peak_drop(x, f, p, load, float(post_peak_window_m))
    return out


def _travel_at(u: np.ndarray, f: np.ndarray, c: int, p: int, level: float) -> float:
    """Travel where ``f[c..p]`` first reaches ``level``, interpolated from the sample before."""
    i = c + int(np.argmax(f[c: p + 1] >= level))  # f[p] is the peak: it does reach it
    if i == 0 or f[i - 1] >= level:
        return float(u[i])
    t = (level - f[i - 1]) / (f[i] - f[i - 1])
    return float(u[i - 1] + t * (u[i] - u[i - 1]))


def _area_from_zero(u: np.ndarray, f: np.ndarray) -> float:
    """Trapezoid integral of the polyline ``(u, f)`` over its part with ``u >= 0`` (J for m, N)."""
    if u.size < 2:
        return 0.0
    u0, u1, f0, f1 = u[:-1], u[1:], f[:-1], f[1:]
    du = u1 - u0
    # each segment's part at u >= 0 (travel increases along a loading curve; a step back adds nothing)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(du > 0, np.clip(-u0 / du, 0.0, 1.0), 1.0)
    fa = f0 + t * (f1 - f0)  # force where the kept part starts
    return float(np.sum(np.where(du > 0, 0.5 * (fa + f1) * (1.0 - t) * du, 0.0)))


def _post_peak_drop(x: np.ndarray, f: np.ndarray, p: int, load: float, window_m: float) -> float:
    """``1 - max(min f, 0) / load`` over the window after sample ``p``; NaN if the record ends first."""
    end = x[p] + window_m
    if not x[p:].max() >= end:
        return math.nan
    inside = f[p:][x[p:] <= end]
    return 1.0 - max(float(inside.min()), 0.0) / load

"""The calibration objective of the paper, eq. 7: a weighted sum of relative errors.

    y_i = |Y_i - Y_io| / |Y_io|            (relative error of response i, a fraction)
    y   = sum_i w_i * y_i,  sum_i w_i = 1  (the paper uses w1 = w2 = 0.5)

The paper prints y_i in percent; these functions return fractions (multiply by 100 for %).
One place for it: the steepest ascent, the factorial screening and the inverse calibration
all import it from here, and the study's stages (verification, sequential, uncertainty) score
their runs tables with it through :mod:`bondcal.study.scoring`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bondcal.core.errors import ConfigError


def _targets(targets, where: str) -> np.ndarray:
    t = np.atleast_1d(np.asarray(targets, dtype=float))
    if t.ndim != 1:
        raise ConfigError(f"The targets of {where} must be a 1-D sequence. Got shape {t.shape}.")
    for i, v in enumerate(t):
        if not np.isfinite(v) or v == 0.0:
            raise ConfigError(
                f"Target {i + 1} of {where} must be a finite non-zero number "
                f"(the relative error divides by it). Got {v!r} instead."
            )
    return t


def normalise_weights(weights, k: int, where: str = "weighted_relative_error") -> np.ndarray:
    """Return ``k`` weights that sum to 1 (equal weights when ``weights`` is None).

    The weights are divided by the largest first, so any finite weights normalise without
    overflow (``[1e308, 1e308]`` is ``[0.5, 0.5]``, not ``inf / inf``).

    Raises
    ------
    ConfigError
        Wrong count, a negative or non-finite weight, or weights that sum to zero.
    """
    if weights is None:
        return np.full(k, 1.0 / k)
    w = np.atleast_1d(np.asarray(weights, dtype=float))
    if w.shape != (k,):
        raise ConfigError(f"{where} needs {k} weights, one per response. Got {w.size}.")
    if not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
        raise ConfigError(
            f"The weights of {where} must be finite, >= 0 and not all zero. Got {w.tolist()}."
        )
    if w.max() <= 1.0 and abs(w.sum() - 1.0) <= k * np.finfo(float).eps:  # (max <= 1: no overflow)
        return w  # already normalised (the config's weights): normalising again could move a last bit
    w = w / w.max()  # in (0, 1]: the sum below is at most k
    return w / w.sum()


def eq7(Y: np.ndarray, targets: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The bare formula of eq. 7, ``(|Y - T| / |T|) @ w``, on inputs already checked.

    For callers that validated once and evaluate many times (the planner's expected improvement,
    the reach diagnosis, :func:`weighted_relative_error` itself).

    Parameters
    ----------
    Y : ndarray, shape (..., k)
        Responses (same units as ``targets``); any leading shape.
    targets : ndarray, shape (k,)
        Measured values, finite and non-zero.
    weights : ndarray, shape (k,)
        Normalised weights (:func:`normalise_weights`).

    Returns
    -------
    ndarray, shape (...)
        The weighted relative error (fraction) of each leading index.
    """
    return (np.abs(Y - targets) / np.abs(targets)) @ weights


def relative_error(y, target) -> np.ndarray:
    """Relative error ``|y - target| / |target|`` (fraction), elementwise.

    Parameters
    ----------
    y : array_like
        Simulated or predicted response values (any unit, same as ``target``).
    target : float or array_like
        Measured value(s), broadcastable against ``y``; must be non-zero.
    """
    t = np.asarray(target, dtype=float)
    _targets(t.ravel(), "relative_error")
    return np.abs(np.asarray(y, dtype=float) - t) / np.abs(t)


def weighted_relative_error(
    Y, targets: Sequence[float], weights: Sequence[float] | None = None
) -> np.ndarray:
    """Paper eq. 7: ``sum_i w_i |Y_i - T_i| / |T_i|`` per row (fraction, not percent).

    Parameters
    ----------
    Y : array_like, shape (n, k) or (k,)
        Response values, one row per design point, one column per response.
    targets : sequence of float, shape (k,)
        Measured values of the responses (e.g. 0.45 mm, 58.668 N); none may be zero.
    weights : sequence of float, shape (k,), optional
        Non-negative weights; normalised to sum to 1. Default equal weights (paper: 0.5, 0.5).

    Returns
    -------
    ndarray, shape (n,)
        Weighted relative error of each row (a 1-D input gives shape (1,)).
    """
    t = _targets(targets, "weighted_relative_error")
    Yarr = np.asarray(Y, dtype=float)
    if Yarr.ndim == 1:
        Yarr = Yarr[None, :]
    if Yarr.ndim != 2 or Yarr.shape[1] != t.size:
        raise ConfigError(
            f"weighted_relative_error needs Y with {t.size} columns (one per target). "
            f"Got shape {Yarr.shape}."
        )
    return eq7(Yarr, t, normalise_weights(weights, t.size))

"""Eq. 7 on a study's runs table: the relative errors and their weighted sum of each run.

The formula is :mod:`bondcal.doe.objective`'s (the one place for eq. 7); this module only puts it
on a runs table in the study's column names (:mod:`bondcal.columns`). A run that is not ``ok``,
or has a response that is missing or not finite, has no error (NaN).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from .. import columns
from ..columns import REL_ERROR_WEIGHTED, RESPONSE_NAMES
from ..doe.objective import relative_error, weighted_relative_error

if TYPE_CHECKING:
    import pandas as pd


def eq7(runs: "pd.DataFrame", targets: Mapping[str, float], weights: Sequence[float],
        names: Sequence[str] = RESPONSE_NAMES) -> np.ndarray:
    """Eq. 7 of each run (fraction; NaN for a run that is not ok or lacks a finite response)."""
    return with_errors(runs, targets, weights, names)[REL_ERROR_WEIGHTED].to_numpy(float)


#: The relative-error column of a response column (``small:rel_error_crushing_load``).
rel_error_column = columns.series_rel_error


def with_errors(runs: "pd.DataFrame", targets: Mapping[str, float], weights: Sequence[float],
                names: Sequence[str] = RESPONSE_NAMES) -> "pd.DataFrame":
    """``runs`` with ``rel_error_<quantity>`` of each response and ``rel_error_weighted`` (eq. 7),
    fractions.

    Parameters
    ----------
    runs : DataFrame
        ``status`` and the response columns (SI).
    targets : dict
        Response -> measured value (SI, non-zero).
    weights : sequence of float
        Eq. 7 weights in ``names`` order (normalised here).
    names : sequence of str
        The response columns (default the responses; with test series ``<series>:<response>``).
    """
    out = runs.copy()
    Y = out[list(names)].to_numpy(float)
    T = [targets[r] for r in names]
    finite = np.isfinite(Y).all(axis=1)
    ok = (out["status"] == "ok").to_numpy() & finite
    rel = np.full(Y.shape, np.nan)
    err = np.full(len(out), np.nan)
    if finite.any():
        rel[finite] = relative_error(Y[finite], T)
    if ok.any():
        err[ok] = weighted_relative_error(Y[ok], T, weights)
    for j, r in enumerate(names):
        out[rel_error_column(r)] = rel[:, j]
    out[REL_ERROR_WEIGHTED] = err
    return out

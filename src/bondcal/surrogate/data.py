"""Checks on the data a surrogate learns from, with one-line messages naming column and row."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np
import pandas as pd

from bondcal.core.errors import InputFileError


def _as_frame(A, names: Sequence[str] | None, default_prefix: str) -> pd.DataFrame:
    if isinstance(A, pd.DataFrame):
        frame = A
        if names is not None:
            frame = frame.copy()
            frame.columns = list(names)
    else:
        arr = np.asarray(A)
        if arr.dtype.kind not in "biuf":  # text cells, mixed lists: checked cell by cell (_numeric)
            arr = np.asarray(A, dtype=object)
        if arr.ndim == 1:
            arr = arr[:, None]
        if arr.ndim != 2:
            raise InputFileError(f"{default_prefix} data must be a 2-D table. Got shape {arr.shape}.")
        cols = list(names) if names is not None else [f"{default_prefix}{c + 1}" for c in range(arr.shape[1])]
        if len(cols) != arr.shape[1]:
            raise InputFileError(
                f"{len(cols)} names given for {arr.shape[1]} {default_prefix.lower()} columns: {', '.join(cols)}."
            )
        frame = pd.DataFrame(arr, columns=cols)
    return frame


def _numeric(frame: pd.DataFrame, source: str) -> np.ndarray:
    if all(pd.api.types.is_numeric_dtype(dt) for dt in frame.dtypes):  # one array, not a Series a column
        out = frame.to_numpy(dtype=float)  # (a 20,000-column table took 15 s column by column)
        for c in np.flatnonzero(~np.isfinite(out).all(axis=0))[:1]:  # the first column with one, as below
            _refuse_nonfinite(out[:, c], frame.columns[c], source)
        return out
    out = np.empty(frame.shape, dtype=float)
    for c, name in enumerate(frame.columns):
        col = frame.iloc[:, c]
        num = pd.to_numeric(col, errors="coerce")
        bad = num.isna() & col.notna()
        if bad.any():
            r = int(np.flatnonzero(bad.to_numpy())[0])
            raise InputFileError(
                f"Non-numeric value {col.iloc[r]!r} in column '{name}' of {source}, row {r + 1}."
            )
        values = num.to_numpy(dtype=float)
        _refuse_nonfinite(values, name, source)
        out[:, c] = values
    return out


def _refuse_nonfinite(values: np.ndarray, name, source: str) -> None:
    """One line naming the first NaN or infinite cell of column ``name``, if it has one."""
    nonfinite = ~np.isfinite(values)
    if nonfinite.any():
        r = int(np.flatnonzero(nonfinite)[0])
        what = "NaN (or an empty cell)" if np.isnan(values[r]) else f"{values[r]!r}"
        raise InputFileError(
            f"Input contains {what} in column '{name}' of {source}, row {r + 1}; "
            "remove or fill that row."
        )


def check_training_data(
    X,
    Y,
    *,
    factor_names: Sequence[str] | None = None,
    response_names: Sequence[str] | None = None,
    source: str = "the training data",
) -> tuple[np.ndarray, np.ndarray, list[str], list[str]]:
    """Validate factor and response tables and return them as float arrays.

    Parameters
    ----------
    X : array_like or DataFrame, shape (n, i)
        Factor values, one row per run (any units).
    Y : array_like or DataFrame, shape (n, k) or (n,)
        Responses of the same runs.
    factor_names, response_names : sequence of str, optional
        Column names (default: DataFrame columns, else ``X1..`` and ``Y1..``).
    source : str
        How messages name the data (a file name).

    Returns
    -------
    X : ndarray (n, i), Y : ndarray (n, k), factor_names, response_names

    Raises
    ------
    InputFileError
        Non-numeric, NaN or infinite cells (column and row named, rows counted from 1 after the
        header), a constant column, mismatched row counts, duplicate names.
    """
    fx = _as_frame(X, factor_names, "X")
    fy = _as_frame(Y, response_names, "Y")
    if len(fx) != len(fy):
        raise InputFileError(f"{source} has {len(fx)} factor rows but {len(fy)} response rows.")
    names = [str(c) for c in fx.columns] + [str(c) for c in fy.columns]
    dup = sorted(n for n, k in Counter(names).items() if k > 1)  # names.count(n) for each: quadratic
    if dup:
        raise InputFileError(f"Column name(s) {', '.join(map(repr, dup))} used twice in {source}.")
    Xa = _numeric(fx, source)
    Ya = _numeric(fy, source)
    for A, frame in ((Xa, fx), (Ya, fy)):
        for c in np.flatnonzero(np.ptp(A, axis=0) == 0.0)[:1] if len(A) else ():  # the first constant one
            raise InputFileError(
                f"Column '{frame.columns[c]}' of {source} is constant ({A[0, c]:g} in every row); "
                "a surrogate cannot learn from it: leave it out."
            )
    return Xa, Ya, [str(c) for c in fx.columns], [str(c) for c in fy.columns]


def split_sizes(n: int, split: Sequence[float]) -> tuple[int, int, int]:
    """Training, validation and test counts for ``n`` samples, as MATLAB's ``dividerand``.

    Validation and test get ``round(n * ratio)`` each, training the rest: 70/15/15 of 256 gives
    180/38/38 (the paper's numbers).
    """
    tr, va, te = (float(s) for s in split)
    total = tr + va + te
    n_val = int(round(n * va / total))
    n_test = int(round(n * te / total))
    return n - n_val - n_test, n_val, n_test


def min_samples_for_split(split: Sequence[float]) -> int:
    """Smallest sample count that leaves >= 2 training runs and >= 1 in each non-empty set."""
    _, va, te = split
    for n in range(2, 10_000):
        n_tr, n_val, n_test = split_sizes(n, split)
        if n_tr >= 2 and (va == 0 or n_val >= 1) and (te == 0 or n_test >= 1):
            return n
    return 10_000

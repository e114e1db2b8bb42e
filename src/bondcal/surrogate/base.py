"""What every surrogate shares: names and units, the data range, prediction checks, metrics.

A surrogate maps factor values (original units, one column per factor) to responses (original
units). All kinds (``pso-bp``, ``bp``, ``gp``, ``rsm``) follow scikit-learn's estimator contract:
a keyword-only ``__init__`` that only stores, ``fit(X, Y, ...)`` returning ``self``, learned
attributes ending in ``_``, ``predict`` refusing an unfitted model. Their state travels through
:mod:`bondcal.surrogate.serialize` as JSON.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import NotFittedError
from threadpoolctl import threadpool_limits

from bondcal.core.errors import BondcalError, InputFileError

from .data import check_training_data

SPLITS = ("train", "validation", "test", "all")

#: Farthest a value may lie outside the training range of its response, in widths of that range: a
#: target of ``invert`` (further is a typing or unit error) and a loaded model's prediction at one of
#: its own training runs (further is a damaged weight or coefficient).
MAX_EXTRAPOLATION = 100.0


def widths_outside(v, lo, hi):
    """How far ``v`` lies outside ``[lo, hi]``, in widths ``hi - lo`` (0 inside; inf for an empty
    range or an overflow)."""
    v, lo, hi = (np.asarray(a, dtype=float) for a in (v, lo, hi))
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        gap = np.maximum(np.maximum(lo - v, v - hi), 0.0)
        out = np.where(hi > lo, gap / np.where(hi > lo, hi - lo, 1.0), np.where(gap > 0, np.inf, 0.0))
    return np.where(np.isnan(out), np.inf, out)


def pearson_r(a: np.ndarray, b: np.ndarray) -> float | None:
    """Pearson correlation of two vectors (None when undefined or empty of meaning: < 3 values,
    since two points give +-1 whatever the fit, or no spread)."""
    a = np.ravel(a).astype(float)
    b = np.ravel(b).astype(float)
    if a.size < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return None
    # R does not depend on the unit; in units of its spread a response of 1e-300 m keeps its
    # squares (they underflowed to 0: R = NaN with a numpy warning)
    a = (a - a.mean()) / np.ptp(a)
    b = (b - b.mean()) / np.ptp(b)
    return float(np.corrcoef(a, b)[0, 1])


def regression_metrics(
    Y_true: np.ndarray, Y_pred: np.ndarray, split: dict[str, np.ndarray], response_names: Sequence[str]
) -> dict:
    """Metrics per data set, as MATLAB's ``plotregression`` and Fig. 7 of the paper show them.

    Returns
    -------
    dict
        ``R[set]``: Pearson R of outputs against targets pooled over all responses in original
        units (MATLAB's ``plotregression`` of a multi-output net; inflated when the responses
        differ in magnitude — read ``R_by_output`` then); ``R_by_output[set][response]``;
        ``MSE[set][response]`` (original units squared); ``relative_error_pct[set][response]``:
        per-sample ``(predicted - target) / target * 100`` in the order of ``split[set]``.
        Sets are those of ``split`` (``train``, ``validation``, ``test``) plus ``all``.
    """
    sets = {k: np.asarray(v, dtype=int) for k, v in split.items() if len(v)}
    sets["all"] = np.arange(len(Y_true))
    out: dict = {"R": {}, "R_by_output": {}, "MSE": {}, "relative_error_pct": {}, "n": {}}
    for name, idx in sets.items():
        t, y = Y_true[idx], Y_pred[idx]
        out["n"][name] = int(len(idx))
        out["R"][name] = pearson_r(t.T.ravel(), y.T.ravel())
        out["R_by_output"][name] = {r: pearson_r(t[:, c], y[:, c]) for c, r in enumerate(response_names)}
        out["MSE"][name] = {r: float(np.mean((y[:, c] - t[:, c]) ** 2)) for c, r in enumerate(response_names)}
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = (y - t) / t * 100.0
        out["relative_error_pct"][name] = {
            r: [float(v) if np.isfinite(v) else None for v in rel[:, c]] for c, r in enumerate(response_names)
        }
    return out


class SurrogateBase(RegressorMixin, BaseEstimator):
    """Shared behaviour; subclasses implement ``_fit(X, Y)``, ``_predict(X)``, ``_state()`` and
    ``_load_state(state)``, and set ``kind``."""

    kind: str = ""

    # -- fitting -----------------------------------------------------------------------------
    def fit(
        self,
        X,
        Y,
        factor_names: Sequence[str] | None = None,
        response_names: Sequence[str] | None = None,
        factor_units: Sequence[str] | dict | None = None,
        response_units: Sequence[str] | dict | None = None,
        source: str = "the training data",
    ):
        """Learn the surrogate from runs.

        Parameters
        ----------
        X : array_like or DataFrame, shape (n, i)
            Factor values, original units (e.g. N/m^3, Pa, m).
        Y : array_like or DataFrame, shape (n, k)
            Responses, original units (e.g. m, N).
        factor_names, response_names : sequence of str, optional
            Default: DataFrame columns, else ``X1..`` / ``Y1..``.
        factor_units, response_units : sequence or dict of str, optional
            Units for labels and the saved model ("" when unknown).
        source : str
            Name of the data in error messages (a file name).

        Returns
        -------
        self
        """
        Xa, Ya, fnames, rnames = check_training_data(
            X, Y, factor_names=factor_names, response_names=response_names, source=source
        )
        self.factor_names_ = fnames
        self.response_names_ = rnames
        self.factor_units_ = _units(factor_units, fnames)
        self.response_units_ = _units(response_units, rnames)
        self.n_samples_ = int(len(Xa))
        self.input_min_ = Xa.min(axis=0)
        self.input_max_ = Xa.max(axis=0)
        self.output_min_ = Ya.min(axis=0)
        self.output_max_ = Ya.max(axis=0)
        self.X_train_, self.Y_train_ = Xa.copy(), Ya.copy()  # all runs given; split_ indexes them
        # Small matrices (tens of weights, a few hundred runs): one BLAS thread is several times
        # faster than many threads competing for the cores.
        with threadpool_limits(limits=1, user_api="blas"):
            self._fit(Xa, Ya, source)
        split = getattr(self, "split_", None) or {"train": np.arange(len(Xa))}
        self.metrics_ = regression_metrics(Ya, self._predict(Xa), split, rnames)
        return self

    # -- prediction --------------------------------------------------------------------------
    def predict(self, X) -> np.ndarray:
        """Predicted responses, original units.

        Parameters
        ----------
        X : array_like or DataFrame, shape (n, i) or (i,)
            Factor values in the order of ``factor_names_`` (a DataFrame is matched by column
            name).

        Returns
        -------
        ndarray, shape (n, k)
        """
        if not hasattr(self, "response_names_"):
            raise NotFittedError(f"This {type(self).__name__} is not fitted yet; call fit() first.")
        if isinstance(X, pd.DataFrame):
            missing = [f for f in self.factor_names_ if f not in X.columns]
            if missing:
                raise InputFileError(f"The factor table lacks column(s) {', '.join(missing)}.")
            X = X[self.factor_names_].to_numpy(dtype=float)
        Xa = np.atleast_2d(np.asarray(X, dtype=float))
        if Xa.shape[1] != len(self.factor_names_):
            raise BondcalError(
                f"The {self.kind} surrogate takes {len(self.factor_names_)} factors "
                f"({', '.join(self.factor_names_)}). Got {Xa.shape[1]} columns."
            )
        return self._predict(Xa)

    # -- for serialize -----------------------------------------------------------------------
    def _common_state(self) -> dict:
        return {
            "factor_names": list(self.factor_names_),
            "factor_units": list(self.factor_units_),
            "response_names": list(self.response_names_),
            "response_units": list(self.response_units_),
            "n_samples": self.n_samples_,
            "input_min": self.input_min_.tolist(),
            "input_max": self.input_max_.tolist(),
            "output_min": self.output_min_.tolist(),
            "output_max": self.output_max_.tolist(),
            "X": self.X_train_.tolist(),
            "Y": self.Y_train_.tolist(),
        }

    def _load_common_state(self, d: dict) -> None:
        self.factor_names_ = list(d["factor_names"])
        self.factor_units_ = list(d["factor_units"])
        self.response_names_ = list(d["response_names"])
        self.response_units_ = list(d["response_units"])
        self.n_samples_ = int(d["n_samples"])
        for key in ("input_min", "input_max", "output_min", "output_max"):
            setattr(self, key + "_", np.asarray(d[key], dtype=float))
        self.X_train_ = np.asarray(d["X"], dtype=float).reshape(self.n_samples_, len(self.factor_names_))
        self.Y_train_ = np.asarray(d["Y"], dtype=float).reshape(self.n_samples_, len(self.response_names_))

    # -- to implement ------------------------------------------------------------------------
    def _fit(self, X: np.ndarray, Y: np.ndarray, source: str) -> None:  # pragma: no cover
        raise NotImplementedError

    def _predict(self, X: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _state(self) -> dict:  # pragma: no cover
        raise NotImplementedError

    def _load_state(self, state: dict) -> None:  # pragma: no cover
        raise NotImplementedError


def _units(units, names: list[str]) -> list[str]:
    if units is None:
        return [""] * len(names)
    if isinstance(units, dict):
        return [str(units.get(n, "")) for n in names]
    units = [str(u) for u in units]
    if len(units) != len(names):
        raise BondcalError(f"{len(units)} units given for {len(names)} columns ({', '.join(names)}).")
    return units

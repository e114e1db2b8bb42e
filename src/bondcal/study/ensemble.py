"""The packing ensemble's spread of stored runs, read back in one place.

With ``packing.ensemble = N > 1`` the built-in engine runs each design point on N packings and
stores their sample standard deviations in the run's diagnostics
(:func:`bondcal.dem.compression.ensemble_result`: ``ensemble_sd_displacement_m``,
``ensemble_sd_load_N``, ``ensemble_n_ok``, ``ensemble_size``). The stages read them back here:
the sequential stage (the GP's known variance on every batch, and a column of its
``results.csv``), the verification's further rounds and the uncertainty stage (the posterior's
likelihood).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..columns import RESPONSE_NAMES

#: The diagnostics key of the ensemble's s.d. of each response (SI: m, N).
ENSEMBLE_SD = {"crushing_displacement_m": "ensemble_sd_displacement_m", "crushing_load_N": "ensemble_sd_load_N"}


@dataclass(frozen=True)
class EnsembleSpread:
    """The packing ensemble's spread of some runs, in run order.

    Attributes
    ----------
    sd : ndarray, shape (n_runs, n_responses)
        Sample standard deviation over the ensemble's ``ok`` packings, per run and response in
        :data:`bondcal.columns.RESPONSE_NAMES` order (m, N); NaN for a run without an ensemble
        (or whose spread is not stored).
    n : ndarray of int, shape (n_runs,)
        Packings the run's mean is over (``ensemble_n_ok``, else ``ensemble_size``; 1 without
        an ensemble).
    """

    sd: np.ndarray
    n: np.ndarray

    @classmethod
    def from_diagnostics(cls, diagnostics: Sequence[dict]) -> "EnsembleSpread":
        """The spread stored in each run's diagnostics (``{}`` for a run not finished)."""
        sd = np.full((len(diagnostics), len(RESPONSE_NAMES)), np.nan)
        n = np.ones(len(diagnostics), int)
        for i, d in enumerate(diagnostics):
            size = int(d.get("ensemble_n_ok") or d.get("ensemble_size") or 1)
            if size > 1:
                n[i] = size
                for j, r in enumerate(RESPONSE_NAMES):
                    v = d.get(ENSEMBLE_SD[r])
                    sd[i, j] = float(v) if isinstance(v, (int, float)) else np.nan
        return cls(sd, n)

    @classmethod
    def read(cls, diagnostics: Callable[[list[str]], list[dict]], run_keys: Sequence[str]) -> "EnsembleSpread":
        """The spread of the runs ``run_keys``, their diagnostics read once through ``diagnostics``
        (:meth:`bondcal.study.stage.StageContext.diagnostics`)."""
        return cls.from_diagnostics(diagnostics(list(run_keys)))

    @property
    def any(self) -> bool:
        """Some run's mean is over more than one packing."""
        return bool((self.n > 1).any())

    def log_var(self, Y) -> np.ndarray:
        """Variance of ln of each run's ensemble mean, ``(sd / mean)^2 / N`` (0 where unknown).

        Parameters
        ----------
        Y : array_like, shape (n_runs, n_responses)
            The runs' responses (the ensemble means, SI).

        Returns
        -------
        ndarray, shape (n_runs, n_responses)
            Dimensionless; 0 for a run without an ensemble or with a non-positive mean.
        """
        from ..inference.sequential import ensemble_log_var

        lv = ensemble_log_var(np.asarray(Y, float), np.nan_to_num(self.sd), 1) / self.n[:, None]
        return np.where(np.isfinite(lv), lv, 0.0)

    def columns(self) -> dict[str, np.ndarray]:
        """``ensemble_sd_*`` column -> the s.d. of each run (m, N; NaN without an ensemble)."""
        return {ENSEMBLE_SD[r]: self.sd[:, j] for j, r in enumerate(RESPONSE_NAMES)}


def stored_spread(ctx, runs) -> EnsembleSpread | None:
    """The spread of a stage's ``runs`` (a DataFrame with ``run_key``), read once; None when the
    study's model has no ensemble (``packing.ensemble = 1``: nothing is read).

    Parameters
    ----------
    ctx : StageContext
        The stage's context (its ``config.model`` and ``diagnostics``).
    runs : DataFrame
        The runs, one row each, with ``run_key``.
    """
    if int(ctx.config.model.get("packing.ensemble", 1)) <= 1:
        return None
    return EnsembleSpread.read(ctx.diagnostics, runs["run_key"].tolist())


@dataclass(frozen=True)
class SeriesSpread:
    """The packing ensemble's spread of the runs of a study with test series: one
    :class:`EnsembleSpread` per series (None for a series without an ensemble), columns in
    :func:`bondcal.study.series.response_columns` order."""

    parts: dict[str, EnsembleSpread | None]

    def log_var(self, Y) -> np.ndarray:
        """:meth:`EnsembleSpread.log_var` of each series' columns of ``Y`` (n_runs, 2 x series); 0
        for a series without an ensemble."""
        Y = np.asarray(Y, float)
        k = len(RESPONSE_NAMES)
        out = np.zeros_like(Y)
        for i, part in enumerate(self.parts.values()):
            if part is not None:
                out[:, i * k:(i + 1) * k] = part.log_var(Y[:, i * k:(i + 1) * k])
        return out

    def columns(self) -> dict[str, np.ndarray]:
        """``<series>:ensemble_sd_*`` -> the s.d. of each run (series with an ensemble only)."""
        from ..columns import series_column

        return {series_column(n, col): sd for n, part in self.parts.items() if part is not None
                for col, sd in part.columns().items()}


def stored_series_spread(ctx, runs) -> SeriesSpread | None:
    """The spread of the combined ``runs`` (:func:`bondcal.study.series.combine_runs`) of a study
    with test series, read once per series that has an ensemble; None when none has one."""
    from ..columns import series_column

    parts = {}
    for s in ctx.config.series:
        has = int(s.config.model.get("packing.ensemble", 1)) > 1
        parts[s.name] = EnsembleSpread.read(ctx.diagnostics, runs[series_column(s.name, "run_key")].tolist()) \
            if has else None
    return SeriesSpread(parts) if any(p is not None for p in parts.values()) else None

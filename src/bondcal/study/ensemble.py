"""The packing ensemble's spread of stored runs, read back in one place.

With ``packing.ensemble = N > 1`` the built-in engine runs each design point on N packings and
stores their sample standard deviations in the run's diagnostics
(:func:`bondcal.dem.compression.ensemble_result`: ``ensemble_sd_displacement_m``,
``ensemble_sd_load_N``, ``ensemble_n_ok``, ``ensemble_size``). The stages read them back here:
the sequential stage (the GP's known variance on every batch, and a column of its
``results.csv``), the verification's further rounds and the uncertainty stage (the posterior's
likelihood). With ``[target] features`` beyond the crushing point the s.d. of every other
feature over the packings' own curves is ``ensemble_sd_features`` (name -> SI value), its column
``ensemble_sd_<feature>`` (:func:`sd_column`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..columns import RESPONSE_NAMES

#: The diagnostics key of the ensemble's s.d. of each response (SI: m, N).
ENSEMBLE_SD = {"crushing_displacement_m": "ensemble_sd_displacement_m", "crushing_load_N": "ensemble_sd_load_N"}
#: The diagnostics key of the ensemble's s.d. of every other feature (a dict: name -> SI value).
ENSEMBLE_SD_FEATURES = "ensemble_sd_features"


def sd_column(name: str) -> str:
    """The column (and for the crushing point the diagnostics key) of the ensemble's s.d. of a
    feature: ``ensemble_sd_load_N``, ``ensemble_sd_secant_stiffness_50_N_per_m``."""
    return ENSEMBLE_SD.get(name, f"ensemble_sd_{name}")


def _stored_sd(d: dict, name: str) -> float:
    """The s.d. of feature ``name`` in one run's diagnostics (NaN when not stored)."""
    v = d.get(ENSEMBLE_SD[name]) if name in ENSEMBLE_SD else (d.get(ENSEMBLE_SD_FEATURES) or {}).get(name)
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else np.nan


@dataclass(frozen=True)
class EnsembleSpread:
    """The packing ensemble's spread of some runs, in run order.

    Attributes
    ----------
    sd : ndarray, shape (n_runs, n_features)
        Sample standard deviation over the ensemble's ``ok`` packings, per run and feature in
        ``names`` order (SI); NaN for a run without an ensemble (or whose spread is not stored).
    n : ndarray of int, shape (n_runs,)
        Packings the run's mean is over (``ensemble_n_ok``, else ``ensemble_size``; 1 without
        an ensemble).
    names : tuple of str
        The features (default :data:`bondcal.columns.RESPONSE_NAMES`).
    """

    sd: np.ndarray
    n: np.ndarray
    names: tuple[str, ...] = field(default=RESPONSE_NAMES)

    @classmethod
    def from_diagnostics(cls, diagnostics: Sequence[dict], names: Sequence[str] = RESPONSE_NAMES) -> "EnsembleSpread":
        """The spread of ``names`` stored in each run's diagnostics (``{}`` for a run not finished)."""
        sd = np.full((len(diagnostics), len(names)), np.nan)
        n = np.ones(len(diagnostics), int)
        for i, d in enumerate(diagnostics):
            size = int(d.get("ensemble_n_ok") or d.get("ensemble_size") or 1)
            if size > 1:
                n[i] = size
                sd[i] = [_stored_sd(d, r) for r in names]
        return cls(sd, n, tuple(names))

    @classmethod
    def read(cls, diagnostics: Callable[[list[str]], list[dict]], run_keys: Sequence[str],
             names: Sequence[str] = RESPONSE_NAMES) -> "EnsembleSpread":
        """The spread of the runs ``run_keys``, their diagnostics read once through ``diagnostics``
        (:meth:`bondcal.study.stage.StageContext.diagnostics`)."""
        return cls.from_diagnostics(diagnostics(list(run_keys)), names)

    @property
    def any(self) -> bool:
        """Some run's mean is over more than one packing."""
        return bool((self.n > 1).any())

    def log_var(self, Y) -> np.ndarray:
        """Variance of ln of each run's ensemble mean, ``(sd / mean)^2 / N`` (0 where unknown).

        Parameters
        ----------
        Y : array_like, shape (n_runs, n_features)
            The runs' responses (the ensemble means, SI).

        Returns
        -------
        ndarray, shape (n_runs, n_features)
            Dimensionless; 0 for a run without an ensemble or with a non-positive mean.
        """
        from ..inference.sequential import ensemble_log_var

        lv = ensemble_log_var(np.asarray(Y, float), np.nan_to_num(self.sd), 1) / self.n[:, None]
        return np.where(np.isfinite(lv), lv, 0.0)

    def columns(self) -> dict[str, np.ndarray]:
        """``ensemble_sd_*`` column (:func:`sd_column`) -> the s.d. of each run (SI; NaN without an ensemble)."""
        return {sd_column(r): self.sd[:, j] for j, r in enumerate(self.names)}


def stored_spread(ctx, runs, names: Sequence[str] = RESPONSE_NAMES) -> EnsembleSpread | None:
    """The spread of a stage's ``runs`` (a DataFrame with ``run_key``), read once; None when the
    study's model has no ensemble (``packing.ensemble = 1``: nothing is read).

    Parameters
    ----------
    ctx : StageContext
        The stage's context (its ``config.model`` and ``diagnostics``).
    runs : DataFrame
        The runs, one row each, with ``run_key``.
    names : sequence of str
        The features (default the crushing point).
    """
    if int(ctx.config.model.get("packing.ensemble", 1)) <= 1:
        return None
    return EnsembleSpread.read(ctx.diagnostics, runs["run_key"].tolist(), names)


@dataclass(frozen=True)
class SeriesSpread:
    """The packing ensemble's spread of the runs of a study with test series: one
    :class:`EnsembleSpread` per series (None for a series without an ensemble), columns in
    :func:`bondcal.study.series.response_columns` order."""

    parts: dict[str, EnsembleSpread | None]

    def log_var(self, Y) -> np.ndarray:
        """:meth:`EnsembleSpread.log_var` of each series' columns of ``Y`` (n_runs, features x
        series); 0 for a series without an ensemble."""
        Y = np.asarray(Y, float)
        k = Y.shape[1] // max(len(self.parts), 1)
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


def stored_series_spread(ctx, runs, names: Sequence[str] = RESPONSE_NAMES) -> SeriesSpread | None:
    """The spread of the features ``names`` of the combined ``runs``
    (:func:`bondcal.study.series.combine_runs`) of a study with test series, read once per series
    that has an ensemble; None when none has one."""
    from ..columns import series_column

    parts = {}
    for s in ctx.config.series:
        has = int(s.config.model.get("packing.ensemble", 1)) > 1
        parts[s.name] = EnsembleSpread.read(ctx.diagnostics, runs[series_column(s.name, "run_key")].tolist(),
                                            names) if has else None
    return SeriesSpread(parts) if any(p is not None for p in parts.values()) else None

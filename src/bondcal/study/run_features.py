"""The curve features of stored runs (``[target] features``), read back in one place.

A run's crushing point is its stored responses (for a packing ensemble the mean over the
packings). Every other feature of :mod:`bondcal.core.features` comes

- for a packing ensemble, from the diagnostics the built-in engine stored: the mean over the
  packings' own curves (``features``; their s.d. ``ensemble_sd_features`` is read by
  :mod:`bondcal.study.ensemble`);
- otherwise from the run's stored curve, through :func:`bondcal.core.features.curve_features`
  with the detector settings the engine used (:func:`detector`);
- an external or imported run without a curve has its crushing point only (and an ensemble run
  stored by an older bondcal has one packing's curve): a study that asks for more stops with one
  line naming the run.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ..columns import RESPONSE_NAMES
from ..core.errors import InputFileError
from ..core.features import curve_features

if TYPE_CHECKING:
    import pandas as pd

    from ..core.results import RunResult


def detector(engine: str, engine_options: dict, model: dict) -> dict[str, float]:
    """The detector settings the engine found a run's crushing point with: ``drop_fraction``
    (``loading.drop_fraction``) and ``contact_threshold_N`` (N; the built-in engine's is 0.05 N x
    ``granule.force_scale``, another engine's its ``contact_threshold_N`` option or 0.05 N)."""
    from ..core.parameters import PARAMETERS
    from ..dem.materials import CONTACT_THRESHOLD_N

    def get(k):
        return model.get(k, PARAMETERS[k].default)

    if engine == "builtin":
        threshold = CONTACT_THRESHOLD_N * float(get("granule.force_scale"))
    else:
        threshold = float(engine_options.get("contact_threshold_N", CONTACT_THRESHOLD_N))
    return {"drop_fraction": float(get("loading.drop_fraction")), "contact_threshold_N": threshold}


def features_of(result: "RunResult", names, settings: dict[str, float], run_id: str) -> dict[str, float]:
    """The features ``names`` of one stored ``ok`` run (SI; NaN where the curve leaves one undefined).

    Parameters
    ----------
    result : RunResult
        The stored run, with its curve.
    names : sequence of str
        Feature names (:data:`bondcal.core.features.FEATURE_NAMES`).
    settings : dict
        :func:`detector` of the run.
    run_id : str
        The run, for messages.

    Raises
    ------
    InputFileError
        A feature beyond the crushing point asked of a run without a stored curve (an imported
        run that gave the crushing point only), or a curve without a crushing point.
    """
    out = {r: float(getattr(result, r)) for r in RESPONSE_NAMES if r in names}
    more = [n for n in names if n not in out]
    if not more:
        return out
    diag = result.diagnostics or {}
    stored = diag.get("features")
    if isinstance(stored, dict) and all(n in stored for n in more):  # a packing ensemble's means
        return out | {n: math.nan if stored[n] is None else float(stored[n]) for n in more}
    if int(diag.get("ensemble_size") or 1) > 1:  # its curve is one packing's, not the ensemble's mean
        raise InputFileError(f"run {run_id}: a packing ensemble stored without its features (by an older bondcal), "
                             f"so no {', '.join(more)} ([target] features); simulate it again in a new study "
                             f"folder or delete those features.")
    if np.asarray(result.travel_m).size == 0:
        raise InputFileError(f"run {run_id}: no stored curve, only its crushing point, so no {', '.join(more)} "
                             f"([target] features); import it with its curve or delete those features.")
    ft = curve_features(result.travel_m, result.force_top_N, source=f"the stored curve of run {run_id}", **settings)
    return out | {n: ft[n] for n in more}


def with_features(runs: "pd.DataFrame", stored: list, names, config) -> "pd.DataFrame":
    """``runs`` with a column per feature of ``names`` it lacks (NaN for a run not ``ok``).

    Parameters
    ----------
    runs : DataFrame
        A stage's runs (``status``, ``run_id``, ``run_key``, responses).
    stored : callable
        ``stored(run_keys) -> list of RunResult`` (:meth:`bondcal.study.stage.StageContext.stored`).
    names : sequence of str
        The features.
    config : StudyConfig or ConfigView
        The config the runs ran on (its ``engine`` and ``model``; a test series' for its runs).
    """
    more = [n for n in names if n not in runs.columns]
    if not more or runs.empty:
        return runs.assign(**{n: np.nan for n in more}) if more else runs
    out = runs.copy()
    ok = out["status"].astype(str).to_numpy() == "ok"
    values = np.full((len(out), len(more)), np.nan)
    keys = out["run_key"].tolist()
    results = stored([k for k, good in zip(keys, ok) if good])
    rows = np.flatnonzero(ok)
    for i, r in zip(rows, results):
        if r is None:
            continue
        settings = detector(config.engine_name, config.engine_options, _model(config.model, r.point))
        ft = features_of(r, more, settings, str(out["run_id"].iloc[i]))
        values[i] = [ft[n] for n in more]
    for j, n in enumerate(more):
        out[n] = values[:, j]
    return out


def _model(model: Any, point: dict) -> dict:
    """The run's model: the config's with the run's factor values over it."""
    return {**dict(model), **point}

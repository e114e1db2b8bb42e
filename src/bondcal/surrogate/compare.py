"""k-fold cross-validation of surrogate kinds on the same runs, and which one is best.

Every kind sees the same folds (shuffled, seeded). A network kind holds out its fold as the test
set and splits the rest 85/15 into training and validation (early stopping); GP and RSM fit the
whole rest. Predictions of the held-out folds are pooled and scored per response.

Choice rule (:func:`best_kind`): the lowest ``score``, the mean over responses of the
cross-validated RMSE divided by that response's standard deviation (scale-free, so a load in N and
a displacement in m count alike; ``1 - score**2`` is about the mean predictive Q^2). Ties go to the
kind listed first.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import pandas as pd
from sklearn.model_selection import KFold

from bondcal.core.errors import ConfigError, check_number

from .base import pearson_r
from .data import check_training_data


def compare_surrogates(
    X,
    Y,
    kinds: Sequence[str] | None = None,
    k: int = 5,
    seed: int = 0,
    *,
    factor_names: Sequence[str] | None = None,
    response_names: Sequence[str] | None = None,
    params: dict[str, dict] | None = None,
) -> pd.DataFrame:
    """Cross-validate surrogate kinds and tabulate their out-of-fold accuracy.

    Parameters
    ----------
    X, Y : array_like or DataFrame
        Factor values and responses (original units), one row per run.
    kinds : sequence of str
        Kinds to compare (default: every kind of :data:`bondcal.surrogate.registry.SURROGATES`, in
        its order: "pso-bp", "bp", "gp", "rsm" and any kind registered).
    k : int
        Number of folds.
    seed : int
        Seed of the fold assignment and of each surrogate.
    params : dict, optional
        Extra constructor parameters per kind, e.g. ``{"pso-bp": {"hidden": 8}}``.

    Returns
    -------
    DataFrame
        One row per kind (index ``kind``): ``score`` (the choice criterion, lower is better),
        ``R`` (out-of-fold Pearson R pooled over responses, as MATLAB's plotregression), and per
        response ``R_<name>``, ``RMSE_<name>`` (original units), ``nRMSE_<name>`` (RMSE / std),
        ``MAPE_pct_<name>``, ``max_rel_error_pct_<name>``; ``fit_seconds`` (all folds) and
        ``best`` (True on the chosen row). ``df.attrs["best"]`` names the chosen kind and
        ``df.attrs["rule"]`` states the rule.
    """
    from .registry import SURROGATES
    from .serialize import make_surrogate

    Xa, Ya, fnames, rnames = check_training_data(X, Y, factor_names=factor_names, response_names=response_names)
    k = check_number(k, "k", "compare_surrogates", lo=2, hi=len(Xa), lo_closed=True, hi_closed=True, integer=True)
    if kinds is None:
        kinds = tuple(SURROGATES)
    if not kinds:
        raise ConfigError("compare_surrogates needs at least one surrogate kind.")
    params = params or {}
    folds = list(KFold(n_splits=k, shuffle=True, random_state=seed).split(Xa))
    std = Ya.std(axis=0)
    rows = []
    for kind in kinds:
        extra = dict(params.get(kind, {}))
        if kind not in SURROGATES:
            make_surrogate(kind)  # the one-line error naming the known kinds
        entry = SURROGATES[kind]
        if entry.network:
            extra.setdefault("split", (0.85, 0.15, 0.0))
        if "seed" in entry.params():
            extra.setdefault("seed", seed)
        pred = np.empty_like(Ya)
        t0 = time.perf_counter()
        for train, test in folds:
            model = make_surrogate(kind, **extra).fit(Xa[train], Ya[train], fnames, rnames)
            pred[test] = model.predict(Xa[test])
        row: dict = {"kind": kind, "fit_seconds": time.perf_counter() - t0}
        row["R"] = pearson_r(Ya.T.ravel(), pred.T.ravel())
        nrmse = []
        for c, r in enumerate(rnames):
            err = pred[:, c] - Ya[:, c]
            rmse = float(np.sqrt(np.mean(err**2)))
            with np.errstate(divide="ignore", invalid="ignore"):
                rel = np.abs(err / Ya[:, c]) * 100.0
            rel = rel[np.isfinite(rel)]
            row[f"R_{r}"] = pearson_r(Ya[:, c], pred[:, c])
            row[f"RMSE_{r}"] = rmse
            row[f"nRMSE_{r}"] = rmse / std[c]
            row[f"MAPE_pct_{r}"] = float(rel.mean()) if rel.size else np.nan
            row[f"max_rel_error_pct_{r}"] = float(rel.max()) if rel.size else np.nan
            nrmse.append(rmse / std[c])
        row["score"] = float(np.mean(nrmse))
        rows.append(row)
    table = pd.DataFrame(rows).set_index("kind")
    cols = ["score", "R"] + [c for c in table.columns if c not in ("score", "R", "fit_seconds")] + ["fit_seconds"]
    table = table[cols]
    best = best_kind(table)
    table["best"] = table.index == best
    table.attrs["best"] = best
    table.attrs["rule"] = (
        f"lowest mean over responses of {k}-fold cross-validated RMSE / response std; ties to the first kind"
    )
    return table


def best_kind(table: pd.DataFrame) -> str:
    """The kind with the lowest ``score`` in a :func:`compare_surrogates` table (first on ties)."""
    scores = table["score"].to_numpy(dtype=float)
    return str(table.index[int(np.nanargmin(scores))])

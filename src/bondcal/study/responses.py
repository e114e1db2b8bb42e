"""What a study's calibration fits: its response columns, their eq. 7 weights, and a stage's runs
with those columns (docs/features.md, docs/series.md).

Both methods read them from here. A study without ``[[target.series]]`` and with the default
``[target] features`` fits the crushing point: the columns are the responses
(:data:`bondcal.columns.RESPONSE_NAMES`) and a stage's runs are its stored runs, as before.
``[target] features`` adds a column per curve feature (each run's from its own curve,
:mod:`bondcal.study.run_features`); with test series every column is ``<series>:<feature>`` and a
stage's runs are one row per design point, combined from each series' runs of it
(:func:`bondcal.study.series.combine_runs`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

    from .stage import StageContext


def response_names(config) -> list[str]:
    """The fitted columns: the features of ``[target] features`` (default the crushing point), or
    with test series ``<series>:<feature>``, series by series."""
    from .series import response_columns

    return response_columns(config.series, config.features) if config.series else list(config.features)


def column_weights(config) -> dict[str, float]:
    """Eq. 7 weight of each of :func:`response_names` (``[inverse] weights``, one per feature,
    x the series' weights; they sum to 1)."""
    from .series import column_weights as weights

    w = config["inverse"]["weights"]
    return weights(config.series, w, config.features) if config.series else dict(zip(config.features, w))


def simulate(ctx: "StageContext", points: list[dict[str, float]]) -> "pd.DataFrame":
    """The stage's runs of ``points`` with the study's response columns: its campaign (with every
    feature), or with test series one row per point of every series' run of it.

    Raises
    ------
    PendingRuns
        An engine that does not simulate (external): every series' runs are planned first, so one
        export holds them all.
    """
    from .campaign import PendingRuns
    from .run_features import with_features
    from .series import combine_runs, label

    series, features = ctx.config.series, ctx.config.features
    if not series:
        return with_features(ctx.campaign(points), ctx.stored, features, ctx.config)
    runs, waiting = {}, []
    for s in series:
        try:
            runs[s.name] = with_features(ctx.campaign(points, series=s.name), ctx.stored, features, s.config)
        except PendingRuns as exc:
            waiting.append((label(ctx.name, s.name), str(exc)))
    if waiting:
        more = f" The runs of {', '.join(w for w, _ in waiting[1:])} wait too: export them the same way." \
            if len(waiting) > 1 else ""
        raise PendingRuns(waiting[0][1] + more)
    keys = list(points[0]) if points else _factor_keys(runs[series[0].name])
    return combine_runs(runs, keys, ctx.name, features)


def stage_runs(ctx: "StageContext", stage: str) -> "pd.DataFrame | None":
    """The runs of an earlier stage (one ``ctx`` needs) with the study's response columns, as
    :func:`simulate` gave them to that stage; None when it has none.

    Without series and with the default features these are its outcome's runs (from the store,
    exact), unchanged.
    """
    from .run_features import with_features
    from .series import combine_runs

    c = ctx.config
    if not c.series:
        runs = ctx.result(stage).runs
        return None if runs is None else with_features(runs, ctx.stored, c.features, c.runs_config)
    per = {s.name: with_features(ctx.runs_of(stage, s.name), ctx.stored, c.features, s.config) for s in c.series}
    first = per[c.series[0].name]
    if first.empty:
        return None
    return combine_runs(per, _factor_keys(first), stage, c.features)


def spread(ctx: "StageContext", runs: "pd.DataFrame | None"):
    """The packing ensemble's spread of ``runs`` (a table of :func:`simulate` or
    :func:`stage_runs`): :class:`~bondcal.study.ensemble.EnsembleSpread`, with test series a
    :class:`~bondcal.study.ensemble.SeriesSpread`; None without an ensemble or runs."""
    from .ensemble import stored_series_spread, stored_spread

    if runs is None:
        return None
    features = ctx.config.features
    return stored_series_spread(ctx, runs, features) if ctx.config.series else stored_spread(ctx, runs, features)


def _factor_keys(runs: "pd.DataFrame") -> list[str]:
    """The parameter columns of a store's runs table, in the parameter table's order."""
    from ..core.parameters import PARAMETERS

    return [k for k in PARAMETERS if k in runs.columns]

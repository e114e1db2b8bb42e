"""Column names of responses, predictions and errors: one schema for every table a study writes.

A response column is named by the response (:data:`RESPONSE_NAMES`, SI: ``crushing_displacement_m``,
``crushing_load_N``); in a study with test series, by the series and the response
(:func:`series_column`: ``small:crushing_load_N``, and ``small:rel_error_crushing_load``). The
columns around it:

==============================  =========================================  ==================================
column                          meaning                                    tables
==============================  =========================================  ==================================
``predicted_<response>``        the surrogate's prediction (SI)            surrogate/predictions.csv,
                                                                           inverse/candidates.csv,
                                                                           verification/results.csv
``rel_error_<quantity>``        ``|Y - T| / |T|`` of one response          ascent/steps.csv,
                                (fraction; quantity: the response name     verification/results.csv
                                without its unit, ``crushing_load``)
``rel_error_weighted``          paper eq. 7, ``sum_i w_i rel_error_i``     ascent/steps.csv,
                                (fraction)                                 verification/results.csv
``rel_error_pct_<response>``    ``|Y - T| / |T|`` in percent               inverse/candidates.csv
``error_pct``                   eq. 7 in percent                           inverse/candidates.csv
``sum_error_pct``               plain sum of the relative errors, percent  inverse/candidates.csv
                                (the paper's Table 6 "y")
==============================  =========================================  ==================================

The analysis libraries keep their own short spellings (:mod:`bondcal.doe.ascent` writes
``<response>_rel_error`` and ``error``; :func:`bondcal.inference.calibrate.invert` names its predictions by
the bare response); :func:`from_ascent` and :func:`from_inverse` translate them, so a study table
never carries them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .core.parameters import RESPONSES

if TYPE_CHECKING:  # pandas only for the hints: importing this module stays light
    import pandas as pd

#: The responses, in the order every table lists them.
RESPONSE_NAMES: tuple[str, ...] = tuple(RESPONSES)

#: Paper eq. 7: the weighted sum of the relative errors (fraction).
REL_ERROR_WEIGHTED = "rel_error_weighted"
#: Eq. 7 in percent, and the plain sum of the relative errors in percent (inverse candidates).
ERROR_PCT = "error_pct"
SUM_ERROR_PCT = "sum_error_pct"


#: Unit suffixes of the curve features beyond the crushing point (:mod:`bondcal.core.features`).
_FEATURE_SUFFIXES = ("_N_per_m", "_J")


def quantity(response: str) -> str:
    """The response (or curve feature) name without its unit suffix: ``crushing_load_N`` ->
    ``crushing_load``, ``secant_stiffness_50_N_per_m`` -> ``secant_stiffness_50``."""
    if response in RESPONSES:
        return response[: -len(RESPONSES[response]) - 1]
    suffix = next((s for s in _FEATURE_SUFFIXES if response.endswith(s)), "")
    return response[: len(response) - len(suffix)]


def predicted(response: str) -> str:
    """Column of the surrogate's prediction of ``response``: ``predicted_crushing_load_N``."""
    return f"predicted_{response}"


def rel_error(response: str) -> str:
    """Column of the relative error (fraction) of ``response``: ``rel_error_crushing_load``."""
    return f"rel_error_{quantity(response)}"


def rel_error_pct(response: str) -> str:
    """Column of the relative error in percent of ``response``: ``rel_error_pct_crushing_load_N``."""
    return f"rel_error_pct_{response}"


def series_column(series: str, name: str) -> str:
    """A column of one test series (``[[target.series]]``): ``"small:crushing_load_N"``."""
    return f"{series}:{name}"


def file_stem(column: str) -> str:
    """A column as part of a file name: ``crushing_load_N``, with a test series
    ``crushing_load_N@small`` (no ':' in file names)."""
    series, name = split_series_column(column)
    return name if series is None else f"{name}@{series}"


def split_series_column(column: str) -> tuple[str | None, str]:
    """``"small:crushing_load_N"`` -> ``("small", "crushing_load_N")``; a plain column -> ``(None, column)``."""
    series, sep, name = column.partition(":")
    return (series, name) if sep else (None, column)


#: Relative-error columns (fraction) of every response, in response order.
REL_ERRORS: tuple[str, ...] = tuple(rel_error(r) for r in RESPONSE_NAMES)
#: Prediction columns of every response, in response order.
PREDICTIONS: tuple[str, ...] = tuple(predicted(r) for r in RESPONSE_NAMES)


def series_rel_error(column: str) -> str:
    """The relative-error column of a response column: ``rel_error_crushing_load``, with a test
    series ``small:rel_error_crushing_load``."""
    series, name = split_series_column(column)
    return rel_error(name) if series is None else series_column(series, rel_error(name))


def series_predicted(column: str) -> str:
    """The prediction column of a response column: ``predicted_crushing_load_N``, with a test
    series ``small:predicted_crushing_load_N``."""
    series, name = split_series_column(column)
    return predicted(name) if series is None else series_column(series, predicted(name))


def from_ascent(table: "pd.DataFrame", names=RESPONSE_NAMES) -> "pd.DataFrame":
    """:func:`bondcal.doe.ascent.choose_range`'s table in the study's names (``steps.csv``);
    ``names``: its response columns (default the responses)."""
    renamed = {f"{r}_rel_error": series_rel_error(r) for r in names} | {"error": REL_ERROR_WEIGHTED}
    return table.rename(columns=renamed)


def from_inverse(candidates: "pd.DataFrame", names=RESPONSE_NAMES) -> "pd.DataFrame":
    """:func:`bondcal.inference.calibrate.invert`'s candidates in the study's names (``candidates.csv``):
    the index becomes the ``candidate`` column and predicted responses get their prefix."""
    out = candidates.reset_index()
    return out.rename(columns={out.columns[0]: "candidate", **{r: series_predicted(r) for r in names}})


def column_unit(column: str) -> str:
    """The SI unit of a response or feature column (with or without its test series): ``N``,
    ``N/m``, ``1`` for a ratio."""
    from .core.features import FEATURES

    _, name = split_series_column(column)
    if name in RESPONSES:
        return RESPONSES[name]
    return next((f.unit for f in FEATURES if f.name == name), "")

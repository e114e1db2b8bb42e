"""The calibrated set as a table: each parameter's SI value, display text, 95 % interval, status
and EDEM field (``calibrated_parameters.csv`` of the report and of ``bondcal export``).

Apart from the report's sections so that ``bondcal export`` writes it without loading matplotlib
(it took 240 MB against 150 MB for a 20,000-run study with the builder in the inverse section).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ..core.parameters import PARAMETERS
from .tables import factors_first, format_cell, unit_text

if TYPE_CHECKING:
    from ..study.results import StudyResults


def edem_field(key: str, value: float) -> dict:
    """The EDEM field of a calibrated parameter and its value in the unit EDEM users type it in.

    Parameters
    ----------
    key : str
        Parameter key (``"bond.radius"``).
    value : float
        Its value, SI (m for the bonded disk radius).

    Returns
    -------
    dict
        ``edem_field`` (EDEM's name, "" where EDEM has none), ``edem_value`` (``value`` in
        ``edem_unit``, NaN where EDEM has none) and ``edem_unit`` (the parameter's display unit:
        mm for the radius, else SI).
    """
    p = PARAMETERS.get(key)
    if p is None or not p.edem:
        return {"edem_field": "", "edem_value": np.nan, "edem_unit": ""}
    return {"edem_field": p.edem, "edem_value": value * p.display_scale, "edem_unit": p.display_unit}


def calibrated_rows(results: "StudyResults", best: dict) -> list[dict]:
    """The rows of ``calibrated_parameters.csv``: each parameter of the calibrated set ``best``
    (``results.best()``) with its SI value and unit, display text, 95 % interval and status (when
    the uncertainty stage has run) and EDEM field; the report's table and ``bondcal export``'s."""
    params = best.get("parameters", {})
    iv = calibrated_intervals(results)
    return [{"key": k, "symbol": PARAMETERS[k].symbol if k in PARAMETERS else "", "value": float(params[k]),
             "unit": PARAMETERS[k].unit if k in PARAMETERS else "",
             "display": f"{format_cell(float(params[k]), k)} {unit_text(k)}".strip(), **_interval(iv, k),
             **edem_field(k, float(params[k]))}
            for k in factors_first(params)]


def calibrated_intervals(results: "StudyResults") -> pd.DataFrame | None:
    """The uncertainty stage's intervals, when it has run (its absence is that section's problem)."""
    if not (results.root / "stages" / "uncertainty" / "intervals.csv").is_file():
        return None
    return results.uncertainty().intervals


def _interval(iv: pd.DataFrame | None, key: str) -> dict:
    """The 95 % interval columns of one parameter (none without intervals)."""
    if iv is None:
        return {}
    row = iv[iv["factor"] == key]
    if row.empty:
        return {"ci95_low": np.nan, "ci95_high": np.nan, "ci95": "", "status": ""}
    r = row.iloc[0]
    lo, hi = float(r["ci95_low"]), float(r["ci95_high"])
    text = (f"{format_cell(lo, key)} to {format_cell(hi, key)} {unit_text(key)}".strip()
            if np.isfinite(lo) and np.isfinite(hi) else "")
    return {"ci95_low": lo, "ci95_high": hi, "ci95": text, "status": str(r["status"])}

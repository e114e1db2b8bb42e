"""The design file bondcal writes for another program (``bondcal export-design``).

CSV, one row per run: ``run_id`` and one column per factor, named by its parameter key; the second
row starts with ``unit`` and gives each column's unit. Values are in those units (default
:data:`bondcal.core.units.DISPLAY_UNITS`: the bonded disk radius in mm as EDEM users type it,
everything else SI)::

    run_id,bond.normal_stiffness_per_area,...,bond.radius
    unit,N/m^3,...,mm
    screening-001,9.6e+09,...,0.16

:func:`write_results_template` writes the matching empty results table
(:mod:`bondcal.engines.results_table`) for the user to fill, with the same factor columns after
its ``message`` column so that a table filled for another design is refused when imported.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import ConfigError, suggest
from ..core.parameters import PARAMETERS
from ..core.units import DISPLAY_UNITS, si_factor


def display_unit(key: str, units: Mapping[str, str] | None = None) -> str:
    """Unit in which ``key`` is written for people: ``units`` first, then DISPLAY_UNITS, then SI."""
    if units and key in units:
        return units[key]
    if key in DISPLAY_UNITS:
        return DISPLAY_UNITS[key]
    return PARAMETERS[key].unit if key in PARAMETERS else ""


def write_design(
    points: Sequence[Mapping[str, Any]],
    path: str | Path,
    *,
    run_ids: Sequence[str],
    units: Mapping[str, str] | None = None,
    delimiter: str = ",",
) -> Path:
    """Write design points for another program, one row per run, with a units row.

    Parameters
    ----------
    points : sequence of dict
        Factor key -> value (SI). All points must have the same keys.
    path : path
        The CSV file to write (parent folders are created).
    run_ids : sequence of str
        One id per point (``screening-001``...); the results must come back under these ids.
    units : dict, optional
        Factor key -> unit to write it in (e.g. ``{"bond.radius": "mm"}``); others default to
        :data:`bondcal.core.units.DISPLAY_UNITS`, then SI.
    delimiter : str
        Field delimiter.

    Returns
    -------
    Path
        ``path``.
    """
    if len(run_ids) != len(points):
        raise ValueError(f"{len(run_ids)} run ids for {len(points)} points")
    keys = list(points[0]) if points else []
    for rid, p in zip(run_ids, points):
        if list(p) != keys:
            raise ValueError(f"point {rid} has keys {sorted(p)}, expected {keys}")
    where = f"the design written to {path}"
    col_units = {}
    for k in keys:
        if k not in PARAMETERS:
            raise ConfigError(f"Unknown parameter key '{k}' in {where}.{suggest(k, PARAMETERS)}")
        col_units[k] = display_unit(k, units)
    factors = {k: si_factor(col_units[k], PARAMETERS[k].unit, f"'{k}' in {where}") for k in keys}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, delimiter=delimiter, lineterminator="\n")
        w.writerow(["run_id", *keys])
        w.writerow(["unit", *(col_units[k] for k in keys)])
        for rid, p in zip(run_ids, points):
            w.writerow([rid, *(_fmt(p[k], factors[k]) for k in keys)])
    return path


def _fmt(value: Any, factor: float) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and factor == 1.0:
        return str(int(value))
    return f"{float(value) / factor:.12g}"  # 12 digits: exact for people, round-trips to 1e-12


def write_results_template(run_ids: Sequence[str], path: str | Path, *, units: Mapping[str, str] | None = None,
                           delimiter: str = ",", points: Sequence[Mapping[str, Any]] | None = None) -> Path:
    """Write an empty results table (run ids, response columns, units row) for the user to fill.

    Parameters
    ----------
    run_ids : sequence of str
        The runs, one row each.
    path : path
        The file to write (parent folders are created).
    units : dict, optional
        Units of the responses and factors (:func:`display_unit`).
    delimiter : str
        Field delimiter.
    points : sequence of dict, optional
        The runs' factor values (SI), one per run id. They are written after ``message`` in
        their display units, so that :func:`bondcal.engines.results_table.read_results_table`
        checks them against the design it imports into: a results file filled for another
        study's design (the same run ids, other points) is refused instead of stored.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    du = display_unit("crushing_displacement", units)
    lu = display_unit("crushing_load", units)
    if points is not None and len(points) != len(run_ids):
        raise ValueError(f"{len(run_ids)} run ids for {len(points)} points")
    keys = [k for k in (points[0] if points else {}) if k in PARAMETERS and PARAMETERS[k].kind != "str"]
    col_units = {k: display_unit(k, units) for k in keys}
    factors = {k: si_factor(col_units[k], PARAMETERS[k].unit, f"'{k}' in the results table {path}") for k in keys}
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, delimiter=delimiter, lineterminator="\n")
        w.writerow(["run_id", "crushing_displacement", "crushing_load", "status", "message", *keys])
        w.writerow(["unit", du, lu, "", "", *(col_units[k] for k in keys)])
        for i, rid in enumerate(run_ids):
            w.writerow([rid, "", "", "", "", *(_fmt(points[i][k], factors[k]) for k in keys)])
    return path

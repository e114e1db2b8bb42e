"""Reading a results table (CSV) for the statistics commands, with one-line errors.

A results table has a header row and one row per run; the columns the analysis needs must be
present once each and hold numbers in every row. Errors name the file, the column, the row (as a
spreadsheet shows it: the header is row 1) and the offending value.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from bondcal.core.errors import InputFileError, suggest

#: Largest magnitude of a cell of a results table: squares of up to 1e5 such values stay finite.
MAX_MAGNITUDE = 1e150
#: Smallest spread (max - min) of a column that is not constant: the squares of smaller deviations
#: underflow to 0 (1e-300 squared), so a fit reads the column as constant or its effects as nothing.
MIN_SPREAD = 1e-150


def read_table(path, columns: Sequence[str], optional: Sequence[str] = ()) -> pd.DataFrame:
    """Read ``path`` (CSV) and return the ``columns`` as floats, one row per run in file order.

    ``optional`` columns (ascent's ``step``) come first when the header has them.

    Raises
    ------
    InputFileError
        Unreadable file, empty file, a duplicated or missing column, an empty or non-numeric cell,
        one larger than :data:`MAX_MAGNITUDE` in size, or a column whose values differ by less than
        :data:`MIN_SPREAD` (but are not all equal).
    """
    from ..limits import read_input_text

    p = Path(path)
    try:  # a regular file of at most max_data_bytes
        text = read_input_text(p, "results file", encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputFileError(f"Results file {p} does not exist.") from None
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise InputFileError(f"Cannot read {p}: {exc}.") from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if not rows:
        raise InputFileError(f"{p} is empty.")
    header = [c.strip() for c in rows[0]]
    columns = [c for c in optional if c in header] + list(columns)
    seen: set[str] = set()
    for c in header:
        if c in seen and c in columns:
            raise InputFileError(f"Column '{c}' appears more than once in the header of {p}.")
        seen.add(c)
    for c in columns:
        if c not in header:
            raise InputFileError(
                f"Column '{c}' is missing from {p}.{suggest(c, header)} Columns: {', '.join(header)}."
            )
    idx = {c: header.index(c) for c in columns}
    data = rows[1:]
    if not data:
        raise InputFileError(f"{p} has a header but no data rows.")
    out = np.empty((len(data), len(columns)))
    for i, r in enumerate(data):
        for j, c in enumerate(columns):
            k = idx[c]
            cell = r[k].strip() if k < len(r) else ""
            try:
                v = float(cell)
            except ValueError:
                v = np.nan
            if not np.isfinite(v):
                what = "empty" if cell == "" else f"not a finite number: {cell!r}"
                raise InputFileError(f"{p}, row {i + 2}, column '{c}': the cell is {what}.")
            if abs(v) > MAX_MAGNITUDE:  # squared by every fit (ANOVA, least squares, scaling): inf, NaN
                raise InputFileError(f"{p}, row {i + 2}, column '{c}': {cell} is larger than {MAX_MAGNITUDE:.0e} "
                                     f"in size, which no fit can square; is the value (its unit) right?")
            out[i, j] = v
    for j, c in enumerate(columns):
        spread = float(np.ptp(out[:, j]))
        if 0.0 < spread < MIN_SPREAD:  # a unit slip: ANOVA found "no factor significant", R was NaN
            raise InputFileError(f"{p}, column '{c}': its values differ by {spread:.3g} at most, less than "
                                 f"{MIN_SPREAD:.0e}, whose squares no fit can tell from 0; is the unit right?")
    return pd.DataFrame(out, columns=list(columns))


def split_names(text: str | None, flag: str) -> list[str]:
    """Split a comma-separated CLI list; refuse empty names and duplicates."""
    from bondcal.core.errors import ConfigError

    if text is None:
        return []
    names = [t.strip() for t in text.split(",")]
    if any(not n for n in names):
        raise ConfigError(f"{flag} has an empty name in {text!r}.")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{flag} names '{dup[0]}' more than once.")
    return names

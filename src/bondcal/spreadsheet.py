"""CSV files a person opens in a spreadsheet: a text cell that would start a formula stays text.

A spreadsheet (Excel, LibreOffice, Google Sheets) runs a cell that begins with ``=``, ``+``, ``-``
or ``@`` (or a tab or carriage return before one) as a formula, whatever the CSV quoting. The
report's tables and ``bondcal export``'s files carry text that bondcal did not write: an engine
program's message of a failed run, a curve's name from the tester file, an engine version. Such a
cell is written with a leading apostrophe (``'=HYPERLINK(...)``), which every spreadsheet shows as
the text itself; numeric columns, and text that reads as a plain number (``-0.5``, ``-inf``), are
written as they are. A carriage return inside a cell (a program's message
from Windows) is written as a line feed, so that the cell is quoted and its row stays one row
(docs/report.md).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import IO, TYPE_CHECKING, Any

if TYPE_CHECKING:  # pandas only for the hints: importing this module stays light
    import pandas as pd

#: First characters of a cell that a spreadsheet takes as the start of a formula.
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def safe_cell(value: Any) -> Any:
    """``value`` as a CSV cell: with an apostrophe before it when it is text a spreadsheet would run
    as a formula, and its carriage returns as line feeds (the CSV writer quotes a cell with a line
    feed, not one with a lone carriage return, which readers take for the end of the row)."""
    if not isinstance(value, str):
        return value
    text = value.replace("\r\n", "\n").replace("\r", "\n")
    if not value.startswith(FORMULA_START):
        return text
    try:
        float(value)
    except ValueError:
        return "'" + text
    return text  # a plain number written as text: a spreadsheet reads it as that number


def safe_frame(frame: "pd.DataFrame") -> "pd.DataFrame":
    """``frame`` with every text cell through :func:`safe_cell` (a copy when it has text columns)."""
    import pandas as pd

    text = [i for i, dt in enumerate(frame.dtypes) if pd.api.types.is_object_dtype(dt) or pd.api.types.is_string_dtype(dt)]
    out = frame.copy() if text else frame
    for i in text:  # by position: a table may repeat a column name
        out.isetitem(i, frame.iloc[:, i].map(safe_cell))
    return out


def csv_text(frame: "pd.DataFrame", float_format: str | None = None) -> str:
    """The CSV of ``frame`` (no index) with every text cell through :func:`safe_cell`."""
    return safe_frame(frame).to_csv(index=False, float_format=float_format)


def write_csv(fh: IO[str], frames: "Iterable[pd.DataFrame]") -> None:
    """Write ``frames`` (parts of one table: the same columns) to the text file ``fh`` as one CSV,
    the header once, the same text as :func:`csv_text` of the whole table, one part in memory at
    a time (``bondcal export`` of 100,000 runs held five copies of the table)."""
    for i, frame in enumerate(frames):
        safe_frame(frame).to_csv(fh, index=False, header=i == 0)

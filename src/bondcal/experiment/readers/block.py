"""The numeric block of an export, converted column by column."""

from __future__ import annotations

import io
import re

import numpy as np

from .cells import _is_number, _split_lines, _to_float, decimal_mark
from .curve import MIN_CURVE_SAMPLES
from .names import _Column

#: Columns above which the numeric block is not handed to pandas: it builds an object per column
#: (one line of a million cells, 4 MB, took 15 s and 1.2 GB there, and 90 s and 4.4 GB in all).
#: No export is that wide (Trapezium's side-by-side specimens take three columns each).
_MAX_FRAME_COLUMNS = 10_000


def _padding_blows_up(lines: list[str], delimiter: str | None) -> bool:
    """True when a table of ``lines`` padded to its widest row would be far larger than its cells,
    or wider than :data:`_MAX_FRAME_COLUMNS`.

    pandas' C reader pads every row to the widest one: one line of a million delimiters among a
    few thousand short rows is a 1 MB file that becomes billions of cells (tens of GB). The
    widths are counted per line (an upper bound where a quoted cell holds the delimiter).
    """
    if delimiter is None:
        widths = [len(ln.split()) for ln in lines]
    else:
        widths = [ln.count(delimiter) + 1 for ln in lines]
    widest = max(widths, default=0)
    return widest > _MAX_FRAME_COLUMNS or widest * len(widths) > 2 * sum(widths) + 10_000


_NUMBERISH = re.compile(r"[-+]?[\d.,]*\d[\d.,]*(?:[eE][-+]?\d+)?")


def _file_mark(rows, delimiter) -> str | None:
    """The one decimal mark that the cells of ``rows`` (lists of cells, or lines split at
    ``delimiter``) show beyond doubt, or None (none, or both)."""
    seen = set()
    for row in rows:
        cells = row if isinstance(row, list) else (
            _NUMBERISH.findall(row) if delimiter is None else [c.strip().strip('"') for c in row.split(delimiter)])
        seen.update(m for m in map(decimal_mark, cells) if m is not None)
        if len(seen) > 1:
            return None
    return next(iter(seen), None)


#: Rows from the end of a file searched for its last row of numbers: a summary after the data
#: (peak force, test settings) is a few rows, and the search is row by row in Python.
_TAIL_ROWS = 1_000

_LETTER = re.compile(r"[^\W\d_]")


def trailing_start(row_at, n: int) -> int | None:
    """The first row of a block of text after the data, or None.

    Exports put a summary after the raw data (``Peak Force (g)  5914.3``, a results table, ``End of
    test``); read as data, its first cell was refused as "not a number". The block starts at the
    first row after the last row of numbers (every cell a number, two at least) whose first cell
    is a word; rows of numbers after it would be data, so it is searched for only in the last
    :data:`_TAIL_ROWS` rows, below the last such row. A bad cell inside the data is still refused,
    and so is no block holding :data:`MIN_CURVE_SAMPLES` rows of numbers under a word (``A1, 0.1,
    2.0``: the rows of a specimen named by letters in a specimen column), which are data.

    Parameters
    ----------
    row_at : callable
        ``row_at(k)``: the cells of row ``k`` of the block (0-based).
    n : int
        The number of rows.
    """
    first, keyed = None, 0
    for k in range(n - 1, max(n - _TAIL_ROWS, 0) - 1, -1):
        cells = [c for c in row_at(k) if c]
        if len(cells) >= 2 and all(map(_is_number, cells)):
            # rows of numbers under a word (``A1, 0.1, 2.0``: a specimen column) are data, not a summary
            return first if keyed < MIN_CURVE_SAMPLES else None
        if len(cells) >= 3 and all(map(_is_number, cells[1:])):
            keyed += 1
        if cells and _LETTER.match(cells[0]) and not _is_number(cells[0]):
            first = k
    return None


class _DataBlock:
    """The numeric rows of a file, from file row ``start`` (0-based) to the end.

    Text files are parsed by pandas' C reader (fast path); cells are only split in Python when
    a column does not convert, to find and name the bad cell, and for spreadsheets.
    """

    def __init__(self, start: int, *, rows: list[list[str]] | None = None,
                 lines: list[str] | None = None, delimiter: str | None = None, decimal: str | None = None):
        self.start = start
        self.given_mark = decimal  # the decimal mark the user gave (None: read from the cells)
        self._delimiter = delimiter
        n = len(rows if rows is not None else lines)
        cut = trailing_start(lambda k: rows[k] if rows is not None else _split_lines(
            [lines[k]], delimiter, start + k)[0], n)
        #: The rows of the text block after the data (left out of it), or [], and its first file row (0-based).
        self.trailing: list[list[str]] = []
        self.trailing_row = None if cut is None else start + cut
        if cut is not None:
            self.trailing = rows[cut:] if rows is not None else _split_lines(lines[cut:], delimiter, start + cut)
            rows, lines = (rows[:cut] if rows is not None else None), (lines[:cut] if lines is not None else None)
        self._rows = rows
        self._lines = lines
        self._frame = None
        if lines is not None:
            self._frame = self._read_frame()

    def _read_frame(self):
        import pandas as pd

        lines = self._lines
        sep = self._delimiter if self._delimiter is not None else r"\s+"
        if _padding_blows_up(lines, self._delimiter):
            return None  # split in Python: memory as the cells there are, not rows x widest
        # a decimal comma only where a cell shows one beyond doubt: 1,234 may be a thousands separator
        mark = self.given_mark or _file_mark(lines[-50:], self._delimiter)
        decimal = "," if sep != "," and mark == "," else "."
        if self.given_mark not in (None, decimal):  # a given ',' in a comma-separated file: cell by cell
            return None
        try:
            frame = pd.read_csv(io.StringIO("\n".join(lines)), sep=sep, header=None,
                                skip_blank_lines=False, decimal=decimal, engine="c",
                                low_memory=False)
        except (ValueError, pd.errors.ParserError):
            return None  # ragged or odd rows: split them in Python instead
        if len(frame) != len(lines):
            return None
        return frame

    def decimal_mark(self) -> str | None:
        """The decimal mark the block's cells show (:func:`decimal_mark`), when they show one only."""
        if not hasattr(self, "_mark"):
            self._mark = self.given_mark or _file_mark(self.rows(), None)
        return self._mark

    def rows(self) -> list[list[str]]:
        if self._rows is None:
            self._rows = _split_lines(self._lines, self._delimiter, self.start)
        return self._rows

    def row_indices(self, cols: list[int]) -> np.ndarray:
        """Rows with content, without trailing rows where all ``cols`` are empty."""
        if self._frame is not None:
            f = self._frame
            blank = np.array([not ln.strip() for ln in self._lines])
            present = np.zeros(len(f), bool)
            for j in cols:
                if j in f.columns:
                    present |= f[j].notna().to_numpy()
            hits = np.flatnonzero(present)
            if hits.size == 0:
                return hits
            keep = ~blank & f.notna().any(axis=1).to_numpy()
            return np.flatnonzero(keep[: hits[-1] + 1])
        rows = self.rows()
        idx = [k for k, r in enumerate(rows) if any(r)]
        while idx and not any(rows[idx[-1]][j] if j < len(rows[idx[-1]]) else "" for j in cols):
            idx.pop()
        return np.asarray(idx, dtype=int)

    def first_row_wider_than(self, width: int) -> int | None:
        """The 0-based file row of the first row with a cell beyond the first ``width``, or None."""
        if self._frame is not None:
            beyond = self._frame.iloc[:, width:]
            hit = np.flatnonzero(beyond.notna().any(axis=1).to_numpy()) if beyond.shape[1] else []
            return self.start + int(hit[0]) if len(hit) else None
        for k, row in enumerate(self.rows()):
            if any(row[width:]):
                return self.start + k
        return None

    def strings(self, j: int, idx: np.ndarray) -> list[str]:
        rows = self.rows() if self._frame is None else None
        if rows is None:
            import pandas as pd

            col = pd.read_csv(io.StringIO("\n".join(self._lines)),
                              sep=self._delimiter if self._delimiter is not None else r"\s+",
                              header=None, usecols=[j], dtype=str, keep_default_na=False,
                              skip_blank_lines=False)[j].to_numpy()
            return [str(col[k]).strip() for k in idx]
        return [rows[k][j] if j < len(rows[k]) else "" for k in idx]

    def floats(self, col: _Column, idx: np.ndarray, role: str, path) -> np.ndarray:
        f = self._frame
        if f is not None and col.index in f.columns and f[col.index].dtype.kind in "fi":
            v = f[col.index].to_numpy(dtype=float)[idx]
            if np.isfinite(v).all():
                return v
        rows = self.rows()
        cells = [rows[k][col.index] if col.index < len(rows[k]) else "" for k in idx]
        return _to_float(cells, path, [self.start + int(k) for k in idx], col, role, self.decimal_mark(),
                         given=self.given_mark)



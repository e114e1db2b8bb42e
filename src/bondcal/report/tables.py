"""Report tables: one canonical DataFrame per table, one rendering for text, HTML and CSV.

A :class:`Table` holds the numbers in SI under their machine names (parameter keys, response
names) — that frame is what ``tables/<name>.csv`` contains. The text and HTML renderings go
through the same cell formatter and the same column labels (:data:`COLUMNS`), so a number reads
the same in the terminal and in the report. An analysis result object that already renders
itself (``to_html()``/``to_text()``, statsmodels style) is wrapped with :meth:`Table.from_result`
and its own renderings are used as they are.
"""

from __future__ import annotations

import html
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import columns
from ..atomic import atomic_write_text, new_file_mode
from ..core.features import FEATURES
from ..core.parameters import PARAMETERS, RESPONSES
from ..spreadsheet import csv_text


@dataclass(frozen=True)
class Column:
    """How a column is shown: label, display unit and the factor from SI to that unit."""

    label: str
    unit: str = ""
    scale: float = 1.0


def _pretty(unit: str) -> str:
    """A unit as printed: powers as superscripts ("N/m^3" -> "N/m³"), "" for none."""
    return "" if unit in ("", "-") else unit.replace("^3", "³").replace("^2", "²")


#: Display of known columns. Lengths read in mm as in the paper (Y1, X5); relative errors in %;
#: everything else SI.
#: The paper's names of the responses: symbol, word, display unit and its factor from SI.
_RESPONSES = {"crushing_displacement_m": ("Y1", "displacement", "mm", 1e3), "crushing_load_N": ("Y2", "load", "N", 1.0)}

COLUMNS: dict[str, Column] = {}
for _r, (_sym, _word, _unit, _scale) in _RESPONSES.items():  # the column schema of bondcal.columns
    COLUMNS[_r] = Column(f"{_sym} {_word}", _unit, _scale)
    COLUMNS[columns.predicted(_r)] = Column(f"{_sym} predicted", _unit, _scale)
    COLUMNS[columns.rel_error(_r)] = Column(f"{_sym.lower()} error", "%", 100.0)
    COLUMNS[columns.rel_error_pct(_r)] = Column(f"{_sym.lower()} error", "%")
COLUMNS |= {
    columns.REL_ERROR_WEIGHTED: Column("y eq. 7", "%", 100.0),
    columns.ERROR_PCT: Column("y eq. 7", "%"),
    columns.SUM_ERROR_PCT: Column("y1 + y2", "%"),
    "rel_error": Column("relative error", "%", 100.0),
    "displacement_m": Column("crushing displacement", "mm", 1e3),
    "load_N": Column("crushing load", "N"),
    "width_fraction": Column("width", "% of the box", 100.0),
    "width_after": Column("width after", "% of the box", 100.0),
    "reduction": Column("reduction", "%", 100.0),
    "sensitivity": Column("sensitivity", "noise s.d."),
    "wall_s": Column("wall time", "s"),
    "mean_wall_s": Column("mean wall time", "s"),
}
for _f in FEATURES:  # the other curve features (docs/features.md), SI: symbol and meaning
    if _f.name not in COLUMNS:
        COLUMNS[_f.name] = Column(f"{_f.symbol} {_f.name.split('_N_per_m')[0].removesuffix('_J').replace('_', ' ')}",
                                  _pretty(_f.unit) if _f.unit != "1" else "")
for _key, _p in PARAMETERS.items():  # the paper's symbol, short name and display unit of each key
    if _key not in COLUMNS:
        COLUMNS[_key] = Column(_p.label, _pretty(_p.display_unit),
                               _p.display_scale if _p.display_unit != _p.unit else 1.0)

#: Parameter keys whose values are real numbers (shown as such even when read as integers).
_REAL = {k for k, p in PARAMETERS.items() if p.kind == "float"}


def factor_order(columns) -> list[str]:
    """Parameter-key columns in the paper's X1..X5 order, other keys after, as given."""
    keys = [c for c in columns if c in PARAMETERS]
    return sorted(keys, key=lambda k: (PARAMETERS[k].symbol or "X9", keys.index(k)))


def factors_first(columns, *lead: str) -> list[str]:
    """``lead``, then the parameter-key columns in X1..X5 order, then the other columns as given."""
    return [*lead, *factor_order(columns), *(c for c in columns if c not in lead and c not in PARAMETERS)]


def unit_text(key: str) -> str:
    """Display unit of a parameter key (mm for the bond radius, superscripts for powers)."""
    p = PARAMETERS.get(key)
    return "" if p is None else _pretty(p.display_unit)


def column_label(name: str) -> str:
    """Human label of a column with its display unit, e.g. ``"Y2 crushing load (N)"``."""
    c = COLUMNS.get(name)
    if c is None:
        for resp, (short, *_) in _RESPONSES.items():
            if name.endswith("_" + resp):  # metric_<response>, e.g. RMSE_crushing_load_N -> "RMSE Y2 (N)"
                metric = name[: -len(resp) - 1].replace("_pct", " %").replace("_", " ")
                return f"{metric} {short}" + (f" ({RESPONSES[resp]})" if metric == "RMSE" else "")
        return name
    return f"{c.label} ({c.unit})" if c.unit else c.label


def series_label(column: str) -> str:
    """The display label of a response column, ``series: label`` for a test series' column."""
    series, response = columns.split_series_column(column)
    return column_label(response) if series is None else f"{series}: {column_label(response)}"


def response_columns(names) -> list[str]:
    """The response and curve-feature columns among ``names`` (plain or ``<series>:<feature>``),
    in their order: what a study fitted, read from its own tables."""
    from ..core.features import FEATURE_NAMES

    return [c for c in names if columns.split_series_column(str(c))[1] in FEATURE_NAMES]


def format_cell(value: Any, name: str = "") -> str:
    """One cell as text: numbers to 4 significant digits in the column's display unit."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        if name not in _REAL and name not in COLUMNS:
            return str(int(value))
        value = float(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isnan(v):
            return "–"
        if name == "R" or name.startswith(("R ", "R_")):  # correlation coefficients as the paper: 5 decimals
            return f"{v:.5f}"
        c = COLUMNS.get(name)
        if c is not None:
            v *= c.scale
        if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
            return f"{v:.4g}"
        return f"{v:.0f}" if abs(v) >= 1e4 else f"{v:.4g}"
    return str(value)




#: Rows of a table the page shows at most (the CSV has every row).
MAX_ROWS = 500
#: Characters of a text cell the page shows at most (the CSV has all): an imported results table's
#: ``message`` of a failed run is not cut, and 200 such runs of 1 MB each were 200 MB of page.
MAX_CELL_CHARS = 1000


def cut_cell(text: str) -> str:
    """``text`` as the page shows it: at most :data:`MAX_CELL_CHARS` characters, and how many it has."""
    return text if len(text) <= MAX_CELL_CHARS else f"{text[:MAX_CELL_CHARS]}… ({len(text):,} characters)"


@dataclass
class Table:
    """A report table.

    Attributes
    ----------
    name : str
        File stem of ``tables/<name>.csv`` and the HTML id.
    title : str
        Caption, e.g. ``"Table 2 - Plackett-Burman design and results"``.
    frame : DataFrame
        The numbers, SI, machine column names.
    notes : list of str
        Numbered notes shown under the table.
    result : object, optional
        An analysis result that renders itself; its ``to_html``/``to_text`` are used.
    highlight : str, optional
        Name of a boolean column; rows where it is true are emphasised (and the column hidden).
    row_key : str, optional
        Name of a column holding, per row, the column name whose display (unit, scale) applies
        to that row's numbers (a table of factor levels: one factor per row); CSV-only.
    max_rows : int
        Rows shown in the text and HTML (the first ones, and every highlighted row after them),
        with a note saying so; the CSV has every row. A 100,000-run screening's Table 2 was
        100,000 rows of the page.
    """

    name: str
    title: str
    frame: pd.DataFrame
    notes: list[str] = field(default_factory=list)
    result: Any = None
    highlight: str | None = None
    row_key: str | None = None
    max_rows: int = MAX_ROWS

    @classmethod
    def from_result(cls, name: str, title: str, result: Any, frame: pd.DataFrame | None = None,
                    notes: list[str] | None = None) -> "Table":
        """Wrap an analysis result object; ``frame`` defaults to its ``table`` attribute."""
        if frame is None:
            frame = getattr(result, "table", None)
            if frame is None and hasattr(result, "to_frame"):
                frame = result.to_frame()
        if not isinstance(frame, pd.DataFrame):
            raise TypeError(f"{type(result).__name__} has no table DataFrame")
        return cls(name, title, frame, notes=list(notes or []), result=result)

    # -- renderings --------------------------------------------------------------------------
    def _shown(self) -> list[str]:
        """Columns rendered as text/HTML (the highlight flag and the row key stay CSV-only)."""
        return [c for c in self.frame.columns if c not in (self.highlight, self.row_key)]

    def _page(self) -> pd.DataFrame:
        """The rows the text and HTML show: every row, or the first :attr:`max_rows` and the
        highlighted ones after them."""
        if len(self.frame) <= self.max_rows:
            return self.frame
        keep = np.arange(len(self.frame)) < self.max_rows
        if self.highlight:
            keep |= self.frame[self.highlight].astype(bool).to_numpy()
        return self.frame[keep]

    def _page_notes(self) -> list[str]:
        """The notes, and those saying that the page shows part of the rows or of a long text cell."""
        page = self._page()
        shown, notes = len(page), list(self.notes)
        rows = page[self._shown()].itertuples(index=False, name=None)
        if any(isinstance(v, str) and len(v) > MAX_CELL_CHARS for row in rows for v in row):
            notes.append(f"A text of more than {MAX_CELL_CHARS} characters is cut here; tables/{self.name}.csv "
                         f"has it whole.")
        if shown == len(self.frame):
            return notes
        more = f" (and {shown - self.max_rows} highlighted)" if shown > self.max_rows else ""
        return [*notes, f"The first {self.max_rows}{more} of {len(self.frame)} rows; every row: "
                        f"tables/{self.name}.csv."]

    def _rows(self) -> list[list[str]]:
        cols = self._shown()
        page = self._page()
        # a test series' row (<series>:<feature>) is shown as its feature is
        keys = ([columns.split_series_column(k)[1] for k in page[self.row_key].astype(str)] if self.row_key
                else [None] * len(page))
        # a column with its own display keeps it; the others take the row's
        return [[cut_cell(format_cell(v, c if key is None or c in COLUMNS else key)) for c, v in zip(cols, row)]
                for key, row in zip(keys, page[cols].itertuples(index=False, name=None))]

    def to_text(self) -> str:
        """Plain-text rendering (fixed-width columns, labels with units, numbered notes)."""
        if self.result is not None and hasattr(self.result, "to_text"):
            return str(self.result.to_text())
        cols = self._shown()
        head = [column_label(c) for c in cols]
        rows = self._rows()
        widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(head)]
        line = "  ".join(h.ljust(w) for h, w in zip(head, widths))
        out = [self.title, line, "-" * len(line)]
        out += ["  ".join(v.rjust(w) for v, w in zip(r, widths)) for r in rows]
        out += [f"{i}. {n}" for i, n in enumerate(self._page_notes(), 1)]
        return "\n".join(out)

    def to_html(self) -> str:
        """HTML ``<table>`` with caption, labelled header, numeric cells right-aligned, notes."""
        if self.result is not None and hasattr(self.result, "to_html"):
            body = str(self.result.to_html())
        else:
            cols = self._shown()
            page = self._page()
            hl = page[self.highlight].astype(bool).to_numpy() if self.highlight else np.zeros(len(page), bool)
            parts = ["<table>", "<thead><tr>"]
            num = [pd.api.types.is_numeric_dtype(self.frame[c]) and not pd.api.types.is_bool_dtype(self.frame[c])
                   for c in cols]
            parts += [f'<th class="{"num" if n else "txt"}">{html.escape(column_label(c))}</th>'
                      for c, n in zip(cols, num)]
            parts.append("</tr></thead><tbody>")
            for r, flag in zip(self._rows(), hl):
                parts.append('<tr class="best">' if flag else "<tr>")
                parts += [f'<td class="{"num" if n else "txt"}">{html.escape(v)}</td>' for v, n in zip(r, num)]
                parts.append("</tr>")
            parts.append("</tbody></table>")
            body = "".join(parts)
        notes = "".join(f"<li>{html.escape(n)}</li>" for n in self._page_notes())
        return (f'<figure class="table" id="table-{html.escape(self.name)}">'
                f"<figcaption>{html.escape(self.title)}</figcaption>"
                f'<div class="scroll">{body}</div>'
                + (f'<ol class="notes">{notes}</ol>' if notes else "")
                + f'<p class="csv">Data: <code>tables/{html.escape(self.name)}.csv</code></p></figure>')

    def to_csv(self, path: Path) -> Path:
        """Write the canonical SI frame (atomically; text that a spreadsheet would run as a formula
        gets a leading apostrophe, :mod:`bondcal.spreadsheet`); returns the path."""
        if self.result is not None and hasattr(self.result, "to_csv"):
            path = Path(path)
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            os.close(fd)
            try:
                self.result.to_csv(tmp)
                os.chmod(tmp, new_file_mode())
                os.replace(tmp, path)
            finally:
                Path(tmp).unlink(missing_ok=True)
            return path
        atomic_write_text(Path(path), csv_text(self.frame, float_format="%.10g"))
        return Path(path)

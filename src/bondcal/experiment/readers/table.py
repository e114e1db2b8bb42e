"""The generic table reader: find the header, pick the columns by their role, read the curves.

Every layout goes through it (:mod:`.dispatch` only names the layout a header shows and gives a
named layout's defaults), because the exports differ only in choices the file itself shows: where
the names are, whether units sit in the names or on the row below, the delimiter, the decimal
mark, the encoding, and whether several specimens sit side by side.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...core.crushing import orientation
from ...core.errors import InputFileError, suggest
from . import dispatch
from .block import _DataBlock
from .cells import (
    RowError,
    _data_like,
    _decode,
    _excel_sheets,
    _is_number,
    _sniff_delimiter,
    _split_lines,
    check_no_nul,
)
from .curve import MIN_CURVE_SAMPLES, Curve
from .names import (
    _DISPLACEMENT_WORDS,
    _FORCE_WORDS,
    _NOT_DISPLACEMENT,
    _NOT_FORCE,
    _SPECIMEN_WORDS,
    _STRAIN_WORDS,
    _TIME_WORDS,
    FORCE_UNIT_NAMES,
    FORCE_UNITS,
    LENGTH_UNIT_NAMES,
    LENGTH_UNITS,
    SPEED_FORMS,
    STRAIN_UNIT_NAMES,
    STRAIN_UNITS,
    TIME_UNIT_NAMES,
    TIME_UNITS,
    _Column,
    _fold,
    _length_or_unknown,
    _row_columns,
    _scale,
    _select,
    _unit_token,
    row_cell_text,
)


@dataclass
class _Options:
    """The reader's options (see :func:`bondcal.experiment.readers.read_curves`)."""

    layout: str = "auto"
    displacement_column: str | None = None
    force_column: str | None = None
    displacement_unit: str | None = None
    force_unit: str | None = None
    specimen_column: str | None = None
    delimiter: str | None = None
    encoding: str | None = None
    crosshead_speed_m_per_s: float | None = None  # travel = speed x (time - time at start)
    time_unit: str | None = None
    decimal: str | None = None                    # the decimal mark, when the file cannot show it
    time_column: str | None = None
    specimen_height_m: float | None = None        # travel = strain x height, from a strain column


def _positional(selector: str | None) -> int | None:
    if selector is not None and selector.strip().isdigit():
        return int(selector) - 1
    return None


def read_curve_file(path: str | Path, opts: _Options | None = None) -> list[Curve]:
    """Read every curve of one tester file (see :func:`read_curves`)."""
    opts = opts or _Options()
    from ...limits import read_input

    path = Path(path)
    try:  # a regular file (not a folder, pipe or device) of at most max_data_bytes
        raw = read_input(path, "tester curve file")
    except FileNotFoundError:
        raise InputFileError(f"{path}: file does not exist.") from None
    enc_default, delim_default = dispatch.defaults(opts.layout)
    meta = {"source": str(path)}
    if path.suffix.lower() in (".xlsx", ".xlsm", ".xls"):
        meta.update(encoding=None, delimiter=None)
        return _read_workbook(path, raw, opts, meta)
    try:
        text, enc = _decode(raw, opts.encoding, enc_default)
    except InputFileError as exc:
        raise InputFileError(f"{path}: {exc}") from None
    delim = opts.delimiter or delim_default
    if delim == "\\t":
        delim = "\t"
    lines = text.splitlines()
    check_no_nul(lines, path, enc)
    if delim is None:
        delim = _sniff_delimiter(lines)
    meta.update(encoding=enc, delimiter=delim or "whitespace")
    if not any(ln.strip() for ln in lines):
        raise InputFileError(f"{path}: the file is empty.")
    try:
        lines, meta["stacked"] = _unstack(lines, delim, opts)
    except RowError as exc:
        raise InputFileError(f"{path}, {exc}") from None
    # the header is near the top: split only the head in Python, hand the rest to pandas
    head = min(len(lines), _HEAD_LINES)
    while True:
        try:
            rows = _split_lines(lines[:head], delim)
            return _parse(rows, path, opts, meta, make_block=lambda start, head=head: _text_block(
                lines, start, delim, head, opts.decimal), partial=head < len(lines))
        except _HeadTooShort:
            head = len(lines)
        except RowError as exc:
            raise InputFileError(f"{path}, {exc}") from None


def _all_numbers(row: list[str]) -> bool:
    cells = [c for c in row if c]
    return bool(cells) and all(_is_number(c) for c in cells)


def _unstack(lines: list[str], delim, opts: _Options) -> tuple[list[str], list]:
    """Specimens stacked in one file, each block under a copy of the first block's names row.

    The later blocks' headers (their metadata, names and units rows) are blanked, so that the
    data reads as one table with its file row numbers, and each block's first data row and
    specimen label are returned for :func:`_split_stacked`. A header repeated on every page of
    one test is blanked the same way; the travel tells a new specimen from a continued one.

    Returns
    -------
    lines : list of str
        ``lines`` with the later headers blank (the same list when nothing is stacked).
    stacked : list of [int, str or None]
        The 0-based file row where each later block's data starts, and its label.
    """
    found = _find_header(_split_lines(lines[:_HEAD_LINES], delim), opts)
    if found is None:
        return lines, []
    names_i, units_i, start = found
    names = lines[names_i]
    hits = [k for k in range(start, len(lines)) if lines[k] == names]
    if not hits:
        return lines, []
    lines = list(lines)
    stacked, done = [], start
    for h in hits:
        first = h  # the block's metadata rows above its names row
        while first > done and not _all_numbers(_split_lines([lines[first - 1]], delim)[0]):
            first -= 1
        data = h + 1
        if units_i is not None and data < len(lines) and lines[data] == lines[units_i]:
            data += 1
        label = _label_from(_metadata(_split_lines(lines[first:h], delim)))
        lines[first:data] = [""] * (data - first)
        stacked.append([data, label])
        done = data
    return lines, stacked


def _split_stacked(x: np.ndarray, rows_no: np.ndarray, stacked: list, name: str):
    """The (name, samples) of each stacked specimen: the rows from each block's data start, a
    block joined to the one before when its travel goes on from there (a header repeated per
    page) instead of jumping back (a new specimen, more than 5 % of the travel range)."""
    cuts = np.searchsorted(rows_no, [d for d, _ in stacked])
    bounds = [0, *cuts.tolist(), len(rows_no)]
    labels = [None, *(lab for _, lab in stacked)]
    parts: list[list] = []  # [label, first sample, last sample + 1], blocks joined while they go on
    for k in range(len(bounds) - 1):
        a, b = bounds[k], bounds[k + 1]
        if a == b:
            continue
        if parts:
            first, last = parts[-1][1], parts[-1][2] - 1
            run = x[last] - x[first]
            jump = x[a] - x[last]
            if not (run != 0 and jump * run < 0 and abs(jump) > 0.05 * abs(run)):
                parts[-1][2] = b  # the same test goes on
                continue
        parts.append([labels[k], a, b])
    if len(parts) == 1:
        return [(name, np.arange(parts[0][1], parts[0][2]))]
    if any(lab for lab, _, _ in parts[1:]):  # labelled blocks: the first is the file's label
        parts[0][0] = name
    return [(lab or f"{name} {k + 1}", np.arange(a, b)) for k, (lab, a, b) in enumerate(parts)]


def _read_workbook(path: Path, raw: bytes, opts: _Options, meta: dict) -> list[Curve]:
    """The curves of every sheet of a workbook that holds some.

    A workbook with one sheet per specimen gives a curve per sheet, named by its sheet (unless
    the sheet's header names the specimen). Empty sheets are skipped; so are, when the workbook
    has several sheets, a sheet without a names row naming a displacement and a force column (test
    settings) and a sheet whose every curve has fewer than ``_MIN_SHEET_ROWS`` rows (a results
    table: one row per specimen), unless no sheet is left. An error inside a sheet names it.
    """
    sheets = [(name, rows) for name, rows in _excel_sheets(path, raw)
              if any(any(c for c in r) for r in rows)]
    if not sheets:
        raise InputFileError(f"{path}: the workbook is empty (no sheet has a cell).")
    several = len(sheets) > 1
    if several:
        named = [(name, rows) for name, rows in sheets if _names_curves(rows, opts)]
        sheets = named or sheets[:1]  # none has a names row: the first sheet's error
    curves: list[Curve] = []
    skipped: list[tuple[str, list[Curve]]] = []
    for name, rows in sheets:
        try:
            got = _parse(rows, path, opts, dict(meta, sheet=name))
        except RowError as exc:
            raise InputFileError(f"{path}, sheet '{name}', {exc}" if several else f"{path}, {exc}") from None
        except InputFileError as exc:
            if not several:
                raise
            raise InputFileError(str(exc).replace(str(path), f"{path}, sheet '{name}'", 1)) from None
        if several and all(len(c) < _MIN_SHEET_ROWS for c in got):
            skipped.append((name, got))
            continue
        for c in got:
            if len(sheets) > 1 and c.name == path.stem:
                c.name = name
        curves += got
    return curves or [c for _, got in skipped for c in got]


def _names_curves(rows, opts) -> bool:
    """A sheet with a names row naming a displacement and a force column (or a row that is no
    export's, which its reading then reports naming the sheet)."""
    try:
        return _find_header(rows, opts) is not None
    except RowError:
        return True


#: Rows below which a sheet of a workbook with several is a results table, not curves.
_MIN_SHEET_ROWS = 3


_HEAD_LINES = 400


class _HeadTooShort(Exception):
    """The data start was not inside the head of the file that was split."""


def _text_block(lines, start, delimiter, head, decimal=None) -> _DataBlock:
    if head < len(lines) and start >= head - 5:
        raise _HeadTooShort
    return _DataBlock(start, lines=lines[start:], delimiter=delimiter, decimal=decimal)


def _find_header(rows, opts):
    """Index of the names row, its units row (or None) and the first data row.

    With a crosshead speed (the travel from the time), a row naming a force and a time column is
    the names row when no row names a displacement and a force (such files have none)."""
    found = _find_names_row(rows, opts, _DISPLACEMENT_WORDS, _NOT_DISPLACEMENT, opts.displacement_column)
    if found is None and opts.crosshead_speed_m_per_s is not None:
        found = _find_names_row(rows, opts, _TIME_WORDS, (), opts.time_column)
    return found


def _find_names_row(rows, opts, first_words, first_not, first_column):
    """:func:`_find_header` with ``first_words`` for the column beside the force (or the column
    the option ``first_column`` names).

    A names row whose data ends, at a blank or text row, before :data:`MIN_CURVE_SAMPLES` rows is
    a results table above the raw data (``Max Force (N)``, ``Deformation at Max Force (mm)``, a row
    per specimen); the names row of the raw data below it is taken when there is one, and is not a
    copy of the first (specimens stacked in blocks, each under the same names row)."""
    found = _names_row_from(rows, opts, first_words, first_not, first_column, 0)
    while found is not None:
        end = found[2]
        while end < len(rows) and _data_like(rows[end]):
            end += 1
        if end - found[2] >= MIN_CURVE_SAMPLES or end >= len(rows):
            return found
        below = _names_row_from(rows, opts, first_words, first_not, first_column, end)
        if below is None or rows[below[0]] == rows[found[0]]:  # a copy: blocks stacked (:func:`_unstack`)
            return found
        found = below
    return None


def _names_row_from(rows, opts, first_words, first_not, first_column, begin: int):
    """The first names row of :func:`_find_names_row` from row ``begin``."""
    dpos, fpos = _positional(first_column), _positional(opts.force_column)
    for i, row in enumerate(rows[begin:], begin):
        if not any(row) or _data_like(row):
            continue
        width = sum(1 for c in row if c)
        if width > _MAX_NAMES:  # each name is matched against the keyword lists: 50 us a cell
            raise RowError(f"row {i + 1}: {width} cells of text, more than the {_MAX_NAMES} a names "
                           f"or metadata row of a tester export has.")
        cols = _row_columns(row, None)
        d = ({dpos} if dpos is not None else {c.index for c in _select(
            cols, first_column, first_words, first_not)})
        f = ({fpos} if fpos is not None else {c.index for c in _select(
            cols, opts.force_column, _FORCE_WORDS, _NOT_FORCE)})
        if not d or not f or d | f == d & f:  # e.g. one title cell "load-displacement curve"
            continue
        # the names row: a units row may follow, then data
        j = i + 1
        while j < len(rows) and not any(rows[j]):
            j += 1
        units = None
        if j < len(rows) and not _data_like(rows[j]) and any(_unit_token(c) for c in rows[j]):
            units = j
            j += 1
        return i, units, j
    return None


#: Text cells above which a header row is no tester export's (Trapezium's side-by-side names
#: row has three per specimen).
_MAX_NAMES = 10_000


def _first_data_row(rows) -> int | None:
    for i, row in enumerate(rows):
        if _data_like(row) and sum(bool(c) for c in row) >= 2:
            return i
    return None


def _metadata(rows: list[list[str]]) -> dict[str, str]:
    """Key/value rows above the header: ``key, value[, unit]``, ``key: value`` or ``key : value``."""
    out: dict[str, str] = {}
    for row in rows:
        cells = [c for c in row if c]
        if not cells:
            continue
        if len(cells) == 1:
            m = re.match(r"^(.+?)\s*[:=]\s*(.+)$", cells[0])
            if m:
                out.setdefault(m.group(1).strip(), m.group(2).strip())
            continue
        key = cells[0].rstrip(":").strip()
        if key:
            out.setdefault(key, " ".join(cells[1:]))
    return out


_LABEL_KEYS = ("specimen label", "specimen name", "specimen id", "specimen", "specimen #",
               "probenbezeichnung", "probenname", "probe", "proben nr", "probennummer",
               "test run name", "test run", "sample id", "試験片名", "試料名", "試験片")


_LABEL_KEYS_FOLDED = tuple(_fold(k) for k in _LABEL_KEYS)


def _label_from(meta: dict[str, str]) -> str | None:
    if not meta:
        return None
    folded = {_fold(k): v for k, v in meta.items()}
    for key in _LABEL_KEYS_FOLDED:
        if folded.get(key):
            return folded[key]
    return None


def _column_error(path, row_no, role, cols, flag, selector=None):
    """The error for a role without its column: the columns there are (the first 20 of them)."""
    listed = ", ".join(f"{c.index + 1} '{row_cell_text(c)}'" for c in cols[:20]) or "none"
    if len(cols) > 20:
        listed += f", ... ({len(cols)} in all)"
    if selector is not None and _positional(selector) is not None:
        return InputFileError(f"{path}, row {row_no}: {flag} {selector.strip()} is no column of the "
                              f"names row (columns: {listed}).")
    if selector is not None:
        hint = suggest(selector, [c.name for c in cols])
        return InputFileError(f"{path}, row {row_no}: no column named '{selector}' for the {role}."
                              f"{hint} Columns: {listed}.")
    hint = ""
    time = _select(cols, None, _TIME_WORDS) if role == "displacement" else []
    strain = _strain_columns(cols, None) if role == "displacement" else []
    if strain:
        hint = (f"; the file has a strain column {strain[0].index + 1} ('{row_cell_text(strain[0])}'): give the "
                f"specimen's initial height with --specimen-height (a granule between platens: its diameter, "
                f"e.g. 3.98mm; [target.reader] specimen_height_m in a study) and the travel is strain x height")
    elif time:
        hint = (f"; the file has a time column {time[0].index + 1} ('{row_cell_text(time[0])}'): if the tester "
                f"recorded time only, give the crosshead speed with --crosshead-speed ({SPEED_FORMS}; "
                f"[target.reader] crosshead_speed_m_per_s in a study) and the travel is speed x time")
    return InputFileError(f"{path}, row {row_no}: no {role} column found (columns: {listed}); "
                          f"name it with {flag}{hint}.")



@dataclass
class _Roles:
    """The columns of each role, and where the header and the data are."""

    names_i: int | None            # names row (None: no names row)
    start: int                     # first data row
    disp: list[_Column]
    force: list[_Column]
    time: list[_Column]
    spec: _Column | None
    above_rows: list[list[str]]    # rows above the names (metadata)
    names_row: list[str]
    units_row: list[str] | None


_DELIMITER_NAMES = {",": "commas", ";": "semicolons", "\t": "tabs", "whitespace": "spaces and tabs"}


def _headerless_roles(rows, path: Path, opts: _Options, dpos, fpos, delimiter=None) -> _Roles:
    """Columns by position in a file without a names row (or a names row the options bypass);
    ``delimiter`` (as ``Curve.metadata`` has it, None for a workbook) names the split in messages."""
    start = _first_data_row(rows)
    if opts.crosshead_speed_m_per_s is not None and start is not None:
        if opts.time_column is not None and any(any(r) for r in rows[:start]):
            hdr, cols = _names_above(rows, start)  # the time column named is not there, or is the force
            force = _select(cols, opts.force_column, _FORCE_WORDS, _NOT_FORCE)
            _time_columns(cols, {c.index for c in force}, opts.time_column, path, hdr + 1)
        raise InputFileError(f"{path}: no names row naming a time and a force column; --crosshead-speed makes "
                             f"the travel from a time column found by its name (Time, Zeit...).")
    if start is None:
        split = _DELIMITER_NAMES.get(delimiter, repr(delimiter))
        how = f" (fields split at {split}; --delimiter to change)" if delimiter else ""
        raise InputFileError(f"{path}: no numeric data rows found{how}.")
    above = [r for r in rows[:start] if any(r)]
    if above and not (opts.layout == "plain" or (dpos is not None and fpos is not None)):
        # a names row exists but does not name the needed columns
        hdr, cols = _names_above(rows, start)
        has_d = _select(cols, opts.displacement_column, _DISPLACEMENT_WORDS, _NOT_DISPLACEMENT)
        if not has_d and dpos is None:
            raise _column_error(path, hdr + 1, "displacement", cols, "--displacement-column",
                                opts.displacement_column)
        raise _column_error(path, hdr + 1, "force", cols, "--force-column", opts.force_column)
    width = max(len(r) for r in rows[start:])
    if (dpos is None or fpos is None) and width != 2 and opts.layout != "plain":
        raise InputFileError(f"{path}: no header row naming a displacement and a force column, "
                             f"and {width} columns of numbers; give --displacement-column and "
                             f"--force-column as column numbers.")
    cols = [_Column(j, f"column {j + 1}", None) for j in range(width)]
    for sel, flag in ((dpos, "--displacement-column"), (fpos, "--force-column"),
                      (_positional(opts.specimen_column), "--specimen-column")):
        if sel is not None and not 0 <= sel < width:
            raise InputFileError(f"{path}: {flag} {sel + 1} is not a column of the file, which "
                                 f"has {width}.")
    disp_cols = [cols[dpos if dpos is not None else 0]]
    force_cols = [cols[fpos if fpos is not None else 1]]
    time_cols: list[_Column] = []
    spec_col = None
    if opts.specimen_column is not None:
        spos = _positional(opts.specimen_column)
        if spos is None:
            raise InputFileError(f"{path}: the file has no names row, so the specimen column "
                                 f"must be given as a column number.")
        spec_col = cols[spos]
    return _Roles(None, start, disp_cols, force_cols, time_cols, spec_col, rows[:start], [], None)


def _names_above(rows, start: int) -> tuple[int, list[_Column]]:
    """The last row with text above the data row ``start`` (0-based), taken as the names row (the
    one above it when it is a units row), and its columns."""
    hdr = start - 1
    while hdr >= 0 and not any(rows[hdr]):
        hdr -= 1
    cols = _row_columns(rows[hdr], None)
    if _unit_token(rows[hdr][0] if rows[hdr] else "") and hdr > 0:
        cols = _row_columns(rows[hdr - 1], rows[hdr])
        hdr -= 1
    return hdr, cols


def _named_roles(rows, found, path: Path, opts: _Options, dpos, fpos) -> _Roles:
    """Columns by name in the names row ``found`` (names, units and first data row)."""
    names_i, units_i, start = found
    names_row = rows[names_i]
    units_row = rows[units_i] if units_i is not None else None
    cols = _row_columns(names_row, units_row)
    row_no = names_i + 1
    if dpos is not None:
        disp_cols = [c for c in cols if c.index == dpos]
    else:
        disp_cols = _select(cols, opts.displacement_column, _DISPLACEMENT_WORDS,
                            _NOT_DISPLACEMENT, check_unit=_length_or_unknown)
    if fpos is not None:
        force_cols = [c for c in cols if c.index == fpos]
    else:
        force_cols = _select(cols, opts.force_column, _FORCE_WORDS, _NOT_FORCE)
    if opts.crosshead_speed_m_per_s is not None and force_cols:
        disp_cols = _time_as_travel(cols, disp_cols, force_cols, path, row_no, opts.time_column)
    elif opts.specimen_height_m is not None and force_cols and opts.displacement_column is None:
        disp_cols = _strain_as_travel(cols, disp_cols, force_cols, path, row_no, opts.displacement_unit)
    if not disp_cols:
        raise _column_error(path, row_no, "displacement", cols, "--displacement-column",
                            opts.displacement_column)
    if not force_cols:
        raise _column_error(path, row_no, "force", cols, "--force-column", opts.force_column)
    both = [c for c in disp_cols if c in force_cols and dpos is None and fpos is None]
    if both and opts.displacement_column is None and opts.force_column is None:
        c = both[0]
        raise InputFileError(f"{path}, row {row_no}: column {c.index + 1} ('{row_cell_text(c)}') names both a "
                             f"displacement and a force: a results table (one row per specimen, 'Displacement at "
                             f"Max Force')? bondcal reads the raw data export (one row per sample); or name the "
                             f"columns with --displacement-column and --force-column.")
    used = {c.index for c in disp_cols + force_cols}
    speed = opts.crosshead_speed_m_per_s is not None  # then the time column is the travel's, above
    time_cols = _time_columns(cols, used, None if speed else opts.time_column, path, row_no)
    spec_col = None
    if opts.specimen_column is not None:
        spos = _positional(opts.specimen_column)
        hits = ([c for c in cols if c.index == spos] if spos is not None
                else _select(cols, opts.specimen_column, ()))
        if not hits:
            raise _column_error(path, row_no, "specimen", cols, "--specimen-column",
                                opts.specimen_column)
        spec_col = hits[0]
    else:
        spec = _select([c for c in cols if c.index not in used], None, _SPECIMEN_WORDS)
        spec_col = spec[0] if len(spec) == 1 else None
    return _Roles(names_i, start, disp_cols, force_cols, time_cols, spec_col, rows[:names_i], names_row,
                  units_row)


def _time_columns(cols, used, selector, path, row_no) -> list[_Column]:
    """The time columns beside the columns ``used``: the one ``selector`` (``--time-column``, a
    name or a 1-based number) names, refused when it names none, else those found by name."""
    if selector is None:
        return _select([c for c in cols if c.index not in used], None, _TIME_WORDS)
    pos = _positional(selector)
    hits = [c for c in cols if c.index == pos] if pos is not None else _select(cols, selector, ())
    if not hits:
        raise _column_error(path, row_no, "time", cols, "--time-column", selector)
    if hits[0].index in used:
        raise InputFileError(f"{path}, row {row_no}: --time-column {selector.strip()} names column {hits[0].index + 1} "
                             f"('{row_cell_text(hits[0])}'), which is read as the force or the displacement; name "
                             f"the time column.")
    return hits[:1]


def _strain_columns(cols, unit) -> list[_Column]:
    """The columns named as a strain whose unit (``unit``, else their own) is a strain's."""
    return _select(cols, None, _STRAIN_WORDS,
                   check_unit=lambda c: _scale(unit or c.unit, STRAIN_UNITS) is not None)


def _strain_as_travel(cols, disp_cols, force_cols, path, row_no, unit) -> list[_Column]:
    """The strain columns that give the travel with a specimen height: refused when the file has
    a displacement column in a length (the travel is recorded) or no strain column."""
    strain = _strain_columns([c for c in cols if c not in force_cols], unit)
    travel = [c for c in disp_cols if c not in strain]
    if travel:
        c = travel[0]
        raise InputFileError(f"{path}, row {row_no}: the file has a displacement column {c.index + 1} "
                             f"('{row_cell_text(c)}'), and --specimen-height would replace its recorded travel by "
                             f"strain x height: leave the height out.")
    if not strain:
        listed = ", ".join(f"{c.index + 1} '{row_cell_text(c)}'" for c in cols[:20])
        raise InputFileError(f"{path}, row {row_no}: no strain column in {STRAIN_UNIT_NAMES} found (columns: "
                             f"{listed}); --specimen-height makes the travel from a strain (or name it with "
                             f"--displacement-column).")
    return strain


def _time_as_travel(cols, disp_cols, force_cols, path, row_no, selector=None) -> list[_Column]:
    """The time columns that give the travel with a crosshead speed: refused when the file has a
    displacement column (the travel is recorded; the speed would replace it) or no time column.
    ``selector``: the ``--time-column`` that names it."""
    if disp_cols:
        c = disp_cols[0]
        raise InputFileError(f"{path}, row {row_no}: the file has a displacement column {c.index + 1} "
                             f"('{row_cell_text(c)}'), and --crosshead-speed would replace its recorded travel "
                             f"by speed x time: leave the speed out (or name the column with --displacement-column "
                             f"and no speed).")
    time = _time_columns(cols, {c.index for c in force_cols}, selector, path, row_no)
    if not time:
        listed = ", ".join(f"{c.index + 1} '{row_cell_text(c)}'" for c in cols[:20])
        raise InputFileError(f"{path}, row {row_no}: no time column found (columns: {listed}); "
                             f"--crosshead-speed makes the travel from the time.")
    return time


def _group_label(labels_row: list[str], members: list[int]) -> str | None:
    """The specimen label above a side-by-side group of columns (or written once left of it)."""
    span = range(min(members), max(members) + 1)
    glabel = next((labels_row[j] for j in span if j < len(labels_row) and labels_row[j]), None)
    if glabel is None:  # label written once, left of its group
        left = [labels_row[j] for j in range(min(span)) if j < len(labels_row) and labels_row[j]]
        glabel = left[-1] if left else None
    return glabel


def _parse(rows: list[list[str]], path: Path, opts: _Options, meta: dict,
           make_block=None, partial: bool = False) -> list[Curve]:
    """Interpret the header in ``rows`` and extract the curves.

    ``rows`` may be only the head of a text file; ``make_block(start)`` then gives the data
    block from file row ``start``. Raises ``_HeadTooShort`` when the head ends before the data.
    """
    found = _find_header(rows, opts)
    dpos, fpos = _positional(opts.displacement_column), _positional(opts.force_column)
    if found is None and partial and _first_data_row(rows) is None:
        raise _HeadTooShort
    if found is None:
        r = _headerless_roles(rows, path, opts, dpos, fpos, meta.get("delimiter"))
    else:
        r = _named_roles(rows, found, path, opts, dpos, fpos)
    names_i, above_rows = r.names_i, r.above_rows
    groups = _pair_groups(r.disp, r.force, r.time, r.spec, path,
                          (names_i + 1) if names_i is not None else 0, opts.crosshead_speed_m_per_s is not None)
    side_by_side = len(groups) > 1
    labels_row = None
    if side_by_side and names_i is not None:
        k = names_i - 1
        while k >= 0 and not any(rows[k]):
            k -= 1
        if k >= 0:
            labels_row = rows[k]
            above_rows = rows[:k]
    shared = _shared_columns(groups, labels_row, path, (names_i or 0) + 1)
    header = _metadata(above_rows)
    layout = opts.layout if opts.layout != "auto" else (
        "plain" if names_i is None else
        dispatch.detect_layout(above_rows, r.names_row, r.units_row, side_by_side))
    if make_block is None:
        block = _DataBlock(r.start, rows=rows[r.start:], decimal=opts.decimal)
    else:
        block = make_block(r.start)
    if names_i is not None and meta.get("delimiter") == ",":
        _check_no_split_decimals(block, len(r.names_row), path, names_i)
    meta.update(layout=layout, header=header)
    if block.trailing:  # a summary after the data: its key/value rows, and where it starts
        meta.update(trailer=_metadata(block.trailing), trailer_row=block.trailing_row + 1)
    curves = []
    label = _label_from(header)
    for g, (dc, fc, tc) in enumerate(groups):
        glabel = None
        if labels_row is not None:
            glabel = _group_label(labels_row, [c.index for c in (dc, fc, tc) if c is not None and c.index not in shared])
        name = glabel or (f"{label or path.stem} {g + 1}" if side_by_side else (label or path.stem))
        curves += _extract(block, dc, fc, tc, r.spec, path, opts, meta, name)
    return curves


def _shared_columns(groups, labels_row, path, row_no) -> set[int]:
    """The columns several side-by-side groups share: one travel (and time) for several forces
    (``Distance (mm), Force (g), Force (g)``), taken as specimens only when the row above names
    each force column apart (``Test 1, Test 2``) and not the shared ones; else they may be channels
    of one test (two load cells, ``CH0, CH1, CH2``), and are refused as before."""
    counts = Counter(c.index for gr in groups for c in gr if c is not None)
    shared = {j for j, n in counts.items() if n > 1}
    if not shared:
        return shared

    def label(j):
        return labels_row[j] if labels_row is not None and j < len(labels_row) else ""

    force = [fc for _, fc, _ in groups]
    labels = [label(c.index) for c in force]
    if not all(labels) or len(set(labels)) < len(labels) or any(label(j) for j in shared):  # CH0, CH1, CH2: channels
        listed = " and ".join(f"{c.index + 1} ('{row_cell_text(c)}')" for c in force[:3])
        raise InputFileError(f"{path}, row {row_no}: columns {listed} all look like the force, beside one "
                             f"displacement column; pick one with --force-column, or, if each is a specimen's, "
                             f"name each in the row above the names (Test 1, Test 2...).")
    return shared


def _repeated(cols: list[_Column]) -> bool:
    """The same name for every specimen side by side, but for numbers (``Load 1``, ``Load 2``):
    ``Extension`` beside ``Compressive extension`` is two channels of one specimen."""
    return len({re.sub(r"\d+", "", _fold(c.name)).strip() for c in cols}) == 1


def _check_no_split_decimals(block: _DataBlock, width: int, path: Path, names_i: int) -> None:
    """Refuse values beyond the named columns of a comma-separated file: ``0,45,58,7`` under
    ``Displacement (mm),Force (N)`` is decimal commas that split every number in two (read, it
    gave 0 mm and 45 N)."""
    k = block.first_row_wider_than(width)
    if k is not None:
        raise InputFileError(f"{path}, row {k + 1}: values beyond the {width} columns the names row "
                             f"{names_i + 1} names: decimal commas in a comma-separated file? Quote "
                             f"the numbers, or separate the fields with ';' or tabs.")


def _pair_groups(disp_cols, force_cols, time_cols, spec_col, path, row_no, travel_from_time=False):
    """Pair displacement, force and time columns: one triple per specimen side by side
    (``travel_from_time``: the displacement columns are the time, with a crosshead speed)."""
    same = sorted({c.index for c in disp_cols} & {c.index for c in force_cols})
    if same:  # --displacement-column 2 --force-column 2: the force against itself
        raise InputFileError(f"{path}: column {same[0] + 1} is taken for both the displacement and the "
                             f"force; name two columns with --displacement-column and --force-column.")
    if len(disp_cols) == 1 and len(force_cols) == 1:
        return [(disp_cols[0], force_cols[0], time_cols[0] if len(time_cols) == 1 else None)]
    if len(disp_cols) == len(force_cols) and spec_col is None and _repeated(disp_cols) and _repeated(force_cols):
        times = time_cols if len(time_cols) == len(disp_cols) else [None] * len(disp_cols)
        return list(zip(disp_cols, force_cols, times))
    if len(disp_cols) == 1 and len(force_cols) > 1 and spec_col is None and _repeated(force_cols):
        # one travel for several specimens' forces (``Distance (mm), Force 1 (g), Force 2 (g)``)
        time = time_cols[0] if len(time_cols) == 1 else None
        return [(disp_cols[0], fc, time) for fc in force_cols]
    first = ("time", "--time-column") if travel_from_time else ("displacement", "--displacement-column")
    for role, cs, flag in ((first[0], disp_cols, first[1]), ("force", force_cols, "--force-column")):
        if len(cs) > 1:
            listed = " and ".join(f"{c.index + 1} ('{row_cell_text(c)}')" for c in cs[:3])
            raise InputFileError(f"{path}, row {row_no}: columns {listed} all look like the {role}; "
                                 f"pick one with {flag}.")
    raise AssertionError("unreachable")



def _in_si(values: np.ndarray, scale: float, col: _Column, unit: str, role: str, rows_no, path):
    """``values`` (in ``unit``) times ``scale``: in metres or newtons, every one finite.

    A value near the float limit can overflow when converted (``1e306`` kN is 1e309 N, which is
    infinity); that is refused naming the file row, the column and the value.
    """
    with np.errstate(over="ignore"):
        out = values * scale
    bad = np.flatnonzero(~np.isfinite(out))
    if bad.size:
        k = int(bad[0])
        raise InputFileError(f"{path}, row {int(rows_no[k]) + 1}, column {col.index + 1} "
                             f"('{row_cell_text(col)}', the {role}): {values[k]:g} {unit} is beyond "
                             f"the range of a number in SI units.")
    return out


def _travel_from_time(x, t, rows_no, col, path, specimen):
    """The travel ``x`` (speed x time) counted from the curve's first sample, the time refused
    where it goes back or never advances (naming the file row and the values, in s)."""
    where = f" for specimen '{specimen}'" if specimen is not None else ""
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        k = int(back[0])
        raise InputFileError(f"{path}, row {int(rows_no[k + 1]) + 1}, column {col.index + 1} ('{row_cell_text(col)}', "
                             f"the time){where}: the time goes back from {t[k]:g} s to {t[k + 1]:g} s; with "
                             f"--crosshead-speed the travel is speed x time, so the time must increase (several "
                             f"specimens in one file? give each its own file or a specimen column).")
    if t.size and t[-1] == t[0]:
        raise InputFileError(f"{path}: the time column {col.index + 1} ('{row_cell_text(col)}') reads {t[0]:g} s on "
                             f"all {t.size} rows{where}: with --crosshead-speed the travel is speed x time, and it "
                             f"never advances.")
    return x - x[0]


def _extract(block: _DataBlock, dc, fc, tc, spec_col, path, opts, meta, name) -> list[Curve]:
    # rows of this group: trailing rows where the group is empty are the end of a shorter specimen
    idx = block.row_indices([dc.index, fc.index])
    if not idx.size:
        raise InputFileError(f"{path}: no data rows for '{name}' in columns {dc.index + 1} and "
                             f"{fc.index + 1}.")
    rows_no = block.start + idx  # 0-based file rows

    def convert(c, role):
        return block.floats(c, idx, role, path)

    speed, height = opts.crosshead_speed_m_per_s, opts.specimen_height_m
    if speed is not None:  # the travel from the time column dc
        dunit = opts.time_unit or dc.unit
        dscale = _scale(dunit, TIME_UNITS)
        checks = [("time", dunit, dscale, dc, "--time-unit", TIME_UNIT_NAMES)]
    elif height is not None:  # the travel from the strain column dc
        dunit = opts.displacement_unit or dc.unit
        strain = _scale(dunit, STRAIN_UNITS)
        dscale = None if strain is None else strain * height
        checks = [("strain", dunit, dscale, dc, "--displacement-unit", STRAIN_UNIT_NAMES)]
    else:
        dunit = opts.displacement_unit or dc.unit
        dscale = _scale(dunit, LENGTH_UNITS)
        checks = [("displacement", dunit, dscale, dc, "--displacement-unit", LENGTH_UNIT_NAMES)]
    funit = opts.force_unit or fc.unit
    fscale = _scale(funit, FORCE_UNITS)
    for role, unit, scale, c, flag, known in (
            *checks, ("force", funit, fscale, fc, "--force-unit", FORCE_UNIT_NAMES)):
        if scale is None:
            if unit is None:
                raise InputFileError(f"{path}: no unit for the {role} column {c.index + 1} "
                                     f"('{c.name}'); give it with {flag} ({known}).")
            raise InputFileError(f"{path}: unknown {role} unit '{unit}' in column {c.index + 1} "
                                 f"('{c.name}'); known: {known}, or give {flag}.")
    if funit.strip() == "MN":  # units are read case-blind: MN would be mN
        given = "given with --force-unit" if opts.force_unit else f"of column {fc.index + 1} ('{fc.name}')"
        raise InputFileError(f"{path}: the force unit 'MN' {given} is a meganewton, or a millinewton in "
                             f"capitals; say mN for millinewtons (--force-unit mN).")
    t = None
    if speed is not None:
        t = _in_si(convert(dc, "time"), dscale, dc, dunit, "time", rows_no, path)
        x = _in_si(t, speed, dc, f"s x {speed:g} m/s", "time", rows_no, path)  # travel since the record's start, below
    else:
        role = "strain" if height is not None else "displacement"
        x = _in_si(convert(dc, role), dscale, dc, dunit, role, rows_no, path)
    f = _in_si(convert(fc, "force"), fscale, fc, funit, "force", rows_no, path)
    if tc is not None and _scale(tc.unit or "s", TIME_UNITS) is not None:
        try:
            t = convert(tc, "time") * _scale(tc.unit or "s", TIME_UNITS)
        except InputFileError:
            t = None  # time is informative only; a damaged time column does not stop the read
    base = {**meta, "columns": {"displacement": dc.name, "force": fc.name,
                                "time": tc.name if tc is not None else None},
            "units": {"displacement": dunit, "force": funit}}
    if speed is not None:
        base.update(columns={"displacement": None, "force": fc.name, "time": dc.name},
                    units={"displacement": "m", "force": funit, "time": dunit}, crosshead_speed_m_per_s=speed)
    if height is not None:
        base.update(specimen_height_m=height)
    del base["source"]
    stacked = base.pop("stacked", None)
    if spec_col is None and stacked:
        parts = _split_stacked(x, rows_no, stacked, name)
    elif spec_col is None:
        parts = [(name, np.arange(len(idx)))]
    else:
        keys = block.strings(spec_col.index, idx)
        order: dict[str, list[int]] = {}
        for k, key in enumerate(keys):
            order.setdefault(key, []).append(k)
        parts = [(key or name, np.asarray(ks)) for key, ks in order.items()]
    curves = []
    for pname, sel in parts:
        xs, fs = x[sel], f[sel]
        if speed is not None:
            xs = _travel_from_time(xs, t[sel], rows_no[sel], dc, path, pname if spec_col is not None else None)
        if xs.size >= 3 and xs.min() == xs.max():
            raw = xs[0] / dscale
            where = f" for specimen '{pname}'" if spec_col is not None else ""
            raise InputFileError(f"{path}: the displacement column {dc.index + 1} ('{row_cell_text(dc)}') "
                                 f"reads {raw:g} {dunit} on all {xs.size} rows{where}: it did not record "
                                 f"the travel; name the travel column with --displacement-column.")
        flip_x, flip_f = orientation(xs, fs)  # the detector's rule: compression positive
        fs = -fs if flip_f else fs
        xs = -xs if flip_x else xs
        flipped = ["force"] * flip_f + ["displacement"] * flip_x
        md = dict(base, sign_flipped=flipped,
                  rows=[rows_no[int(sel[0])] + 1, rows_no[int(sel[-1])] + 1])
        if spec_col is not None:
            md["specimen_column"] = spec_col.name
        curves.append(Curve(str(pname), str(path), np.ascontiguousarray(xs),
                            np.ascontiguousarray(fs), md, None if t is None else t[sel]))
    return curves



"""The results table of the external engine: crushing values per run id, typed or exported.

A header row with a ``run_id`` (or ``run``) column and the responses ``crushing_displacement``
and ``crushing_load`` (aliases: the paper's ``Y1``, ``Y2``; the SI names
``crushing_displacement_m``, ``crushing_load_N`` imply their unit). Units come from a ``unit``
row under the header, a suffix in the header (``crushing_displacement (mm)`` or ``[mm]``) or the
caller's ``units``, in that order; a response without a unit is an error, never a guess.
Optional ``status`` (``ok``, ``no-crush``, ``unstable``, ``failed``; empty = ``ok``) and
``message`` columns. Factor columns, when present, are checked against the design.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import InputFileError, suggest
from ..core.io import sniff_delimiter
from ..core.parameters import PARAMETERS
from ..core.results import RUN_STATUSES, RunResult
from ..core.units import DISPLAY_UNITS, si_factor
from ..experiment.readers.cells import _decode, cell_float, split_lines
from ..experiment.readers.names import split_name_unit

RUN_ID_COLUMNS = ("run_id", "run")
UNIT_ROW_LABELS = ("unit", "units", "[unit]", "[units]")

#: Response column aliases -> (response, SI unit implied by the name or None).
RESPONSE_COLUMNS: dict[str, tuple[str, str | None]] = {
    "crushing_displacement": ("crushing_displacement", None),
    "crushing_displacement_m": ("crushing_displacement", "m"),
    "y1": ("crushing_displacement", None),
    "crushing_load": ("crushing_load", None),
    "crushing_load_n": ("crushing_load", "N"),
    "y2": ("crushing_load", None),
}
_RESPONSE_SI = {"crushing_displacement": "m", "crushing_load": "N"}
_RESPONSE_KEY = {"crushing_displacement": "crushing_displacement_m", "crushing_load": "crushing_load_N"}

#: Lines of a results table the delimiter is judged on.
_SNIFF_LINES = 200



def _table_delimiter(text: str, path: Path) -> str:
    """The delimiter of a results table (:func:`bondcal.core.io.sniff_delimiter` on its lines)."""
    lines = [ln for ln in text.splitlines() if ln.strip()][:_SNIFF_LINES]
    delim = sniff_delimiter(lines)
    if delim is None:
        first = lines[0] if lines else ""
        raise InputFileError(f"{path}: cannot tell the delimiter of the header line {first!r}; "
                             f"use ',', ';' or tab between columns.")
    return delim


def _split_header(cell: str) -> tuple[str, str | None]:
    """Name and unit of a header cell (``crushing_load (kN)``; ``crushing_load_N`` is a name)."""
    return split_name_unit(cell, suffix=False)


def is_results_table(path: str | Path) -> bool:
    """True when the first non-empty line of ``path`` has a ``run_id`` or ``run`` column."""
    first = re.match(r"[^\r\n]*", _read_text(Path(path)).lstrip()).group()  # not every line split
    cells = re.split(r"[,;\t]", first)
    return any(_split_header(c)[0].strip().strip('"').lower() in RUN_ID_COLUMNS for c in cells)


def _read_text(path: Path) -> str:
    """A results table or curve file as text, decoded as the tester readers decode theirs (UTF-16
    by its mark or its NUL bytes, as Excel's "Unicode text" writes it; UTF-8; Windows-1252): a
    regular file of at most ``max_data_bytes`` (:func:`bondcal.limits.read_input`). UTF-16 was
    read as Latin-1: a table was taken for a force export without a run id in its name."""
    return _read_text_split(path, None)[0]


def _read_text_split(path: Path, delimiter: str | None) -> tuple[str, str | None]:
    """:func:`_read_text` and the delimiter to split it with: ``delimiter`` (``[engine]
    delimiter``; None: detect) for a text file, a tab for a workbook, whose cells
    :func:`_workbook_text` joins with tabs (a ``delimiter = ";"`` meant for the CSV exports made
    every .xlsx one "no block of numeric rows separated by ';'")."""
    from ..limits import read_input

    try:
        raw = _unpacked(read_input(path, "results file"), path)
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such file.") from None
    if raw[:4] == b"PK\x03\x04" or raw[:8] == b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1":
        return _workbook_text(path, raw), "\t"
    try:
        return _decode(raw, None, None)[0], delimiter
    except InputFileError as exc:  # the decoder's hint names `bondcal target`'s --encoding, not an option here
        why = str(exc).replace("give the right encoding with --encoding",
                               "save it again as UTF-8 (or Excel's Unicode Text)")
        raise InputFileError(f"{path}: {why}") from None


def _workbook_text(path: Path, raw: bytes) -> str:
    """The one sheet of an Excel workbook as tab-separated text, line ``k`` its row ``k`` (read as
    the tester readers read workbooks, :func:`bondcal.experiment.readers.cells._excel_sheets`). A
    results table or force export saved from Excel as .xlsx was refused as a force export whose
    name names no run, or as "no block of numeric rows"."""
    from ..experiment.readers.cells import _excel_sheets

    sheets = [(name, rows) for name, rows in _excel_sheets(path, raw) if any(any(c for c in r) for r in rows)]
    if len(sheets) != 1:
        names = ", ".join(repr(n) for n, _ in sheets) or "none with cells"
        raise InputFileError(f"{path}: a workbook of {len(sheets)} sheets with cells ({names}); import one table: "
                             f"keep one sheet, or save it as CSV.")
    return "\n".join("\t".join(str(c).replace("\t", " ") for c in row) for row in sheets[0][1]) + "\n"


def _unpacked(raw: bytes, path: Path) -> bytes:
    """The content of a gzip or bzip2 file, at most ``max_data_bytes`` of it; other bytes as they are.
    Yade's ``plot.saveDataTxt`` compresses a name ending ``.gz`` or ``.bz2`` (``plot.saveGnuplot``
    always writes ``.data.bz2``): it was refused as "no block of numeric rows". A file that only
    starts like bzip2 (``BZh``) and does not unpack is read as text."""
    import bz2
    import zlib

    from ..limits import Limits, count_text, limits

    if raw[:2] == b"\x1f\x8b":
        unpack = zlib.decompressobj(16 + zlib.MAX_WBITS)
    elif raw[:3] == b"BZh":
        unpack = bz2.BZ2Decompressor()
    else:
        return raw
    limit = int(limits().max_data_bytes)
    try:
        out = unpack.decompress(raw, limit + 1)  # never more than the limit in memory: a 60 kB bomb is 1 GB
    except (OSError, EOFError, ValueError, zlib.error) as exc:
        if raw[:2] != b"\x1f\x8b":
            return raw
        raise InputFileError(f"{path}: a gzip file that does not unpack ({exc}); compress it again, or give it "
                             f"unpacked.") from None
    if len(out) > limit:
        raise InputFileError(f"{path}: it unpacks to more than {count_text(limit)} bytes; give it unpacked, or "
                             f"raise the limit ({Limits.variable('max_data_bytes')}).")
    if not unpack.eof:  # the compressed stream stops early: its last rows would be missing, silently
        raise InputFileError(f"{path}: a compressed file cut short (it ends before its compressed data does); "
                             f"copy or write it again, whole.")
    return out


def read_results_table(
    path: str | Path,
    run_ids: Mapping[str, Mapping[str, Any]] | Sequence[str],
    *,
    units: Mapping[str, str] | None = None,
    delimiter: str | None = None,
    rel_tol: float = 1e-6,
    warnings: list[str] | None = None,
) -> dict[str, RunResult]:
    """Read a table of crushing values per run id (see the module docstring for the format).

    Parameters
    ----------
    path : path
        The CSV (or ``;``/tab separated) file.
    run_ids : dict run id -> point, or sequence of run ids
        The runs this file may hold. With points, factor columns in the file are checked against
        them (relative tolerance ``rel_tol``) and the RunResults carry them.
    units : dict, optional
        Units of columns that have neither a unit row nor a unit in the header, by response name
        (``crushing_displacement``, ``crushing_load``) or factor key.
    delimiter : str, optional
        Detected from the header line when not given.
    warnings : list, optional
        Gets one line when rows could not be checked against the design: the table has no
        column (or only empty cells) for some of the design's factors, as the older template and
        a hand-typed ``run_id, Y1, Y2`` sheet have.

    Returns
    -------
    dict
        Run id -> RunResult, for the runs in the file (a partial import is allowed: runs that are
        not in the file are simply absent). Nothing is returned unless the whole file is valid.

    Raises
    ------
    InputFileError
        One line naming the file, row, run id and value for: an unknown, duplicated or empty run
        id; a missing or non-numeric response; an unknown unit or status; a factor value that
        differs from the design.
    """
    path = Path(path)
    points = dict(run_ids) if isinstance(run_ids, Mapping) else {r: {} for r in run_ids}
    text, delimiter = _read_text_split(path, delimiter)
    delim = delimiter or _table_delimiter(text, path)
    # blank lines (",,,,") left out before they are split: 5 million of them in a 55 MB file took
    # 1.6 GB as lists of empty cells
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip(f' \t"{delim}')]
    rows = split_lines([ln for _, ln in lines], delim)
    numbered = [(i, [c.strip() for c in r]) for (i, _), r in zip(lines, rows) if any(c.strip() for c in r)]
    if not numbered:
        raise InputFileError(f"{path}: the file is empty.")
    header_line, header = numbered[0]
    lower = [_split_header(c)[0].lower() for c in header]
    run_col = next((lower.index(c) for c in RUN_ID_COLUMNS if c in lower), None)
    if run_col is None:
        raise InputFileError(f"{path}, line {header_line}: no 'run_id' column in the header {header!r}.")
    body = numbered[1:]
    row_units: list[str] | None = None
    if body and len(body[0][1]) > run_col and body[0][1][run_col].lower() in UNIT_ROW_LABELS:
        row_units = body[0][1] + [""] * (len(header) - len(body[0][1]))
        body = body[1:]
    cols = _table_columns(path, header_line, header, run_col, row_units, units)
    results: dict[str, RunResult] = {}
    seen: dict[str, int] = {}
    unchecked: dict[str, set[str]] = {}
    for line, row in body:
        rid, res = _table_row(cols, path, line, row, points, seen, rel_tol, unchecked)
        results[rid] = res
    if unchecked and warnings is not None:
        warnings.append(_unchecked_line(path, unchecked, len(results)))
    return results


def _unchecked_line(path: Path, unchecked: dict[str, set[str]], n_rows: int) -> str:
    """The warning for rows whose factor values the table does not give (nothing to compare)."""
    keys = sorted({k for ks in unchecked.values() for k in ks})
    rows = sorted(unchecked)
    shown = ", ".join(rows[:5]) + (f" ... ({len(rows)} of {n_rows} rows)" if len(rows) > 5 else "")
    return (f"{path}: {shown}: no value for {', '.join(keys)}, so these rows could not be checked against the "
            f"design's factor values (a file filled for another design would pass); fill results.csv from "
            f"`bondcal export-design`, which carries the factor columns, or copy them from design.csv.")


@dataclass
class _TableColumns:
    """Where a results table keeps what: the header, the run id, status and message columns, and
    each response and factor column with its factor to SI."""

    header: list[str]
    run_col: int
    status_col: int | None
    message_col: int | None
    responses: dict[str, tuple[int, float]]
    factors: dict[str, tuple[int, float]]
    #: response key (``crushing_load_N``) -> the unit the file gave it in
    units: dict[str, str]


def _table_columns(path: Path, header_line: int, header: list[str], run_col: int, row_units: list[str] | None,
                   units: Mapping[str, str] | None) -> _TableColumns:
    """The columns of a results table and their units (unit row, then header, then ``units``)."""
    names, header_units = zip(*(_split_header(c) for c in header))
    lower = [n.lower() for n in names]

    def unit_of(col: int, name: str, implied: str | None, si: str) -> str | None:
        """The unit row's, the header's or the name's unit (they must agree), else ``units``'."""
        given = [(where, u.strip()) for where, u in (("unit row", row_units[col] if row_units else ""),
                                                      ("header", header_units[col] or ""),
                                                      ("column name", implied or "")) if u and u.strip()]
        where = f"column '{header[col]}' of {path}"
        if len({si_factor(u, si, where) for _, u in given}) > 1:  # 'crushing_load (kN)' over a row 'N'
            raise InputFileError(f"{path}: {where.split(' of ')[0]} is given in {' and '.join(f'{u} ({w})' for w, u in given)}; "
                                 f"which is it? Give one unit.")
        return given[0][1] if given else (units or {}).get(name)

    # response columns and their SI factors
    resp_cols: dict[str, tuple[int, float]] = {}
    resp_units: dict[str, str] = {}
    factor_cols: dict[str, tuple[int, float]] = {}
    for name in ("status", "message", *RUN_ID_COLUMNS):  # only the first was read: a second "failed" ignored
        if lower.count(name) > 1:
            raise InputFileError(f"{path}, line {header_line}: two columns for {name} ('{header[lower.index(name)]}'); "
                                 f"keep one.")
    status_col = lower.index("status") if "status" in lower else None
    message_col = lower.index("message") if "message" in lower else None
    for col, name in enumerate(names):
        alias = RESPONSE_COLUMNS.get(name.lower())
        if alias:
            resp, implied = alias
            if resp in resp_cols:
                raise InputFileError(f"{path}, line {header_line}: two columns for {resp} ('{name}').")
            u = unit_of(col, resp, implied, _RESPONSE_SI[resp])
            if u is None:
                raise InputFileError(
                    f"{path}: column '{name}' has no unit; add a 'unit' row under the header, "
                    f"write '{name} ({DISPLAY_UNITS[resp]})', or use '{_RESPONSE_KEY[resp]}' for SI.")
            resp_cols[resp] = (col, si_factor(u, _RESPONSE_SI[resp], f"column '{name}' of {path}"))
            resp_units[_RESPONSE_KEY[resp]] = u.strip()
        elif name in PARAMETERS and PARAMETERS[name].kind != "str":
            if name in factor_cols:
                raise InputFileError(f"{path}, line {header_line}: two columns for {name}; keep one.")
            u = unit_of(col, name, None, PARAMETERS[name].unit) or PARAMETERS[name].unit
            factor_cols[name] = (col, si_factor(u, PARAMETERS[name].unit, f"column '{name}' of {path}"))
    missing = [r for r in _RESPONSE_SI if r not in resp_cols]
    if missing:
        raise InputFileError(f"{path}, line {header_line}: no column for {' and '.join(missing)} "
                             f"(expected crushing_displacement and crushing_load, or Y1 and Y2).")
    return _TableColumns(list(header), run_col, status_col, message_col, resp_cols, factor_cols, resp_units)


def _table_row(cols: _TableColumns, path: Path, line: int, row: list[str], points, seen: dict[str, int],
               rel_tol: float, unchecked: dict[str, set[str]] | None = None) -> tuple[str, RunResult]:
    """The run id and RunResult of one row (its factor values checked against the design; the
    design's factors the row gives no value for go into ``unchecked[run id]``)."""
    header = cols.header
    row = row + [""] * (len(header) - len(row))
    rid = row[cols.run_col]
    if not rid:
        raise InputFileError(f"{path}, line {line}: empty run id.")
    if rid not in points:
        raise InputFileError(f"{path}, line {line}: unknown run id '{rid}'.{suggest(rid, points)}"
                             f" It is not a run of this design.")
    if rid in seen:
        raise InputFileError(f"{path}, line {line}: run id '{rid}' appears twice (lines {seen[rid]} and {line}).")
    seen[rid] = line
    status_col = cols.status_col
    status = (row[status_col].lower() if status_col is not None else "") or "ok"
    if status not in RUN_STATUSES:
        raise InputFileError(f"{path}, line {line}, run {rid}: unknown status {row[status_col]!r}; "
                             f"valid: {', '.join(RUN_STATUSES)}.")
    point = dict(points[rid])
    missing = {k for k in point if k not in cols.factors or not row[cols.factors[k][0]]}
    if missing and unchecked is not None:
        unchecked[rid] = missing
    for key, (col, factor) in cols.factors.items():
        if key in point and row[col]:
            v = _number(row[col], path, line, rid, key) * factor
            ref = float(point[key])
            if not math.isclose(v, ref, rel_tol=rel_tol, abs_tol=0.0):
                raise InputFileError(f"{path}, line {line}, run {rid}: {key} = {row[col]} does not match "
                                     f"the design ({ref / factor:.6g} in the same unit); was the file made "
                                     f"for another design?")
    message = row[cols.message_col] if cols.message_col is not None else ""
    if status != "ok":
        return rid, RunResult(point=point, status=status, message=message or f"{status} (imported from {path.name})",
                              diagnostics={"engine": "external", "source": str(path)})
    values = {}
    for resp, (col, factor) in cols.responses.items():
        raw = row[col]
        if raw == "":
            raise InputFileError(f"{path}, line {line}, run {rid}: {header[col]} is missing; "
                                 f"fill it or set status to no-crush/failed.")
        v = _number(raw, path, line, rid, header[col]) * factor
        if not (math.isfinite(v) and v > 0):
            raise InputFileError(f"{path}, line {line}, run {rid}: {header[col]} must be a positive "
                                 f"number. Got {raw!r} instead.")
        values[_RESPONSE_KEY[resp]] = v
    return rid, RunResult(point=point, status="ok", message="", **values,
                          diagnostics={"engine": "external", "source": str(path), "units": dict(cols.units)})


def _number(raw: str, path: Path, line: int, rid: str, column: str) -> float:
    try:
        return cell_float(raw)  # a decimal comma too (";"-separated files from Excel)
    except ValueError:
        raise InputFileError(f"{path}, line {line}, run {rid}: {column} is not a number: {raw!r}.") from None

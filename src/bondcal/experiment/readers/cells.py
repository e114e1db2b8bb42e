"""Cells of a text or spreadsheet export: encodings, delimiters, numbers."""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from ...core.errors import ConfigError, InputFileError
from ...core.io import sniff_delimiter
from .names import _Column, row_cell_text

_NUMBER = re.compile(r"^[-+]?(\d+([.,]\d*)?|[.,]\d+|[1-9]\d{0,2}([.,]\d{3})+([.,]\d*)?)([eE][-+]?\d+)?$")
#: A number with thousands separators, by its separator: ``1,040.6`` or ``1,234`` (``,``), ``1.040,6``
#: or ``1.234`` (``.``); the decimal mark is the other one. A group never starts with 0 (``0.001``).
_GROUPED = {",": re.compile(r"^[-+]?[1-9]\d{0,2}(,\d{3})+(\.\d*)?([eE][-+]?\d+)?$"),
            ".": re.compile(r"^[-+]?[1-9]\d{0,2}(\.\d{3})+(,\d*)?([eE][-+]?\d+)?$")}
_OTHER_MARK = {",": ".", ".": ","}
#: A number grouped by spaces, as French, Polish, Czech, Swedish or Russian locales (and Excel's
#: exports there) write thousands: ``5 914,30`` with a space, a no-break space (U+00A0), a narrow
#: one (U+202F) or a thin one (U+2009). A space is never a decimal mark, so the reading is certain.
_SPACE_GROUPED = re.compile(r"^[-+]?[1-9]\d{0,2}([ \u00a0\u202f\u2009]\d{3})+([.,]\d*)?([eE][-+]?\d+)?$")
_SPACES = re.compile(r"[ \u00a0\u202f\u2009]")


def ungrouped(cell: str) -> str:
    """``cell`` without the spaces of a space-grouped number (``5 914,30`` is ``5914,30``); any
    other cell as it is."""
    return _SPACES.sub("", cell) if _SPACE_GROUPED.match(cell) else cell


class NumberCell(str):
    """A workbook cell that holds a number (not text): written with Python's ``repr``, so it shows
    no decimal mark of the file's and is never read with thousands separators (``1.234`` is
    1.234 even in a workbook of decimal-comma text cells)."""


def decimal_mark(cell: str) -> str | None:
    """The decimal mark a number cell shows beyond doubt: ``"0,45"`` and ``"1.040,6"`` a comma,
    ``"0.45"``, ``"1,040.6"`` and ``"1,234,567"`` a dot; None for a cell without a mark (``"12"``) or
    one that reads either way (``"1,234"``: 1.234 with a decimal comma, 1234 with a thousands
    separator), for text and for a workbook's :class:`NumberCell`."""
    cell = ungrouped(cell)
    if isinstance(cell, NumberCell) or not _NUMBER.match(cell):
        return None
    comma, dot = "," in cell, "." in cell
    if comma and dot:
        return "," if cell.rfind(",") > cell.rfind(".") else "."
    for mark, there in ((",", comma), (".", dot)):
        if there:
            if cell.count(mark) > 1:
                return _OTHER_MARK[mark]  # 1,234,567: only a thousands separator repeats
            return None if _GROUPED[mark].match(cell) else mark
    return None


def _is_number(cell: str) -> bool:
    return bool(_NUMBER.match(cell) or _SPACE_GROUPED.match(cell)) or cell.lower() in ("nan", "inf", "-inf")


def _utf16(data: bytes) -> str | None:
    """``"utf-16"`` for text with a UTF-16 byte-order mark, ``"utf-16-le"``/``"-be"`` for UTF-16
    without one (text of a tester export has no NUL byte; UTF-16 has one in every other byte of
    its ASCII), else None."""
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return "utf-16"
    head = data[:4096]
    if len(head) < 4 or b"\x00" not in head:
        return None
    even, odd = head[0::2].count(0), head[1::2].count(0)
    if odd > 0.4 * (len(head) // 2) and even == 0:
        return "utf-16-le"
    if even > 0.4 * (len(head) // 2) and odd == 0:
        return "utf-16-be"
    return None


def _utf32(data: bytes) -> str | None:
    """``"utf-32"`` for text with a UTF-32 byte-order mark (whose first two bytes are UTF-16's),
    ``"utf-32-le"``/``"-be"`` for UTF-32 without one (the two high bytes of every character are
    zero: no character of a tester export is beyond U+FFFF), else None."""
    if data[:4] in (b"\xff\xfe\x00\x00", b"\x00\x00\xfe\xff"):
        return "utf-32"
    head = data[: 4096 - 4096 % 4] if len(data) >= 4096 else data[: len(data) - len(data) % 4]
    if len(head) < 8 or len(data) % 4:
        return None
    lanes = [head[k::4] for k in range(4)]
    zero = [lane.count(0) == len(lane) for lane in lanes]
    if zero[2] and zero[3] and lanes[0].count(0) < len(lanes[0]) // 2:
        return "utf-32-le"
    if zero[0] and zero[1] and lanes[3].count(0) < len(lanes[3]) // 2:
        return "utf-32-be"
    return None


def check_no_nul(lines: list[str], path, encoding: str) -> None:
    """Refuse text that holds NUL characters, naming the first row with one: a damaged file (a
    crash or an interrupted copy leaves blocks of zero bytes) or text in another encoding. Such
    a cell was refused with its NULs written into the message (4 kB of them), or a row of them
    read as an empty cell; a block of them at the top or the end was skipped as a header row."""
    k = next((k for k, ln in enumerate(lines) if "\x00" in ln), None)
    if k is None:
        return
    n = sum(ln.count("\x00") for ln in lines)
    raise InputFileError(f"{path}, row {k + 1}: {n} NUL byte{'s' * (n > 1)} (zeros) in the text, read as {encoding}: a damaged "
                         f"file (a crash or an interrupted copy leaves blocks of zeros; export it again), or text in "
                         f"another encoding (give it with --encoding).")


def _decode(data: bytes, encoding: str | None, default: str | None) -> tuple[str, str]:
    """Decode bytes: the given encoding, else UTF-32 or UTF-16 (by its BOM, or by its NUL bytes
    without one), UTF-8, Shift-JIS (when the text is Japanese), Windows-1252."""
    if encoding:
        try:
            return data.decode(encoding), encoding
        except LookupError:
            raise ConfigError(f"Unknown text encoding '{encoding}'.") from None
        except UnicodeDecodeError as exc:
            raise InputFileError(f"cannot be decoded as {encoding} at byte {exc.start}; "
                                 f"give the right encoding with --encoding.") from None
        except (UnicodeError, ValueError) as exc:  # codecs such as punycode raise their own kinds
            raise InputFileError(f"cannot be decoded as {encoding} ({exc}); give the right encoding "
                                 f"with --encoding.") from None
    utf32 = _utf32(data)
    utf16 = utf32 or _utf16(data)
    if utf16:  # "Unicode" text exports (testXpert, Excel, Notepad)
        try:
            return data.decode(utf16), utf16
        except UnicodeDecodeError as exc:
            raise InputFileError(f"looks like {utf16[:6].upper()} text but cannot be decoded as it at byte "
                                 f"{exc.start} ({exc.reason}); give the right encoding with --encoding.") from None
    candidates = ["utf-8-sig"] + ([default] if default else []) + ["cp932", "cp1252", "latin-1"]
    for enc in candidates:
        try:
            text = data.decode(enc)
        except UnicodeDecodeError:
            continue
        if enc == "cp932" and default != "cp932" and not re.search(r"[\u3040-\u30ff\u4e00-\u9fff]", text):
            continue  # decodes, but not Japanese: more likely a Western code page
        return text, enc
    raise AssertionError("latin-1 decodes any bytes")



_STARTS_WITH_NUMBER = re.compile(r'^\s*"?[-+]?(\d|[.,]\d)')


def _sniff_delimiter(lines: list[str]) -> str | None:
    """Tab, semicolon or comma: the one found the same number of times on the data lines.

    Judged on the last 60 lines; in a shorter file those include the title, metadata and names
    lines, which may lack the delimiter (``Compression test``), so when no delimiter holds on all
    of them it is judged again on the lines that start with a number.
    """
    tail = lines[-60:]
    found = sniff_delimiter(tail)
    if found is None:
        found = sniff_delimiter([ln for ln in tail if _STARTS_WITH_NUMBER.match(ln)])
    return found


def cell_float(cell: str) -> float:
    """The number in a text cell: Python's float syntax, or one decimal comma (``"0,25"``, as
    exports and spreadsheets in some locales write it; ``"1.000,5"`` is not a number).

    Raises
    ------
    ValueError
        The cell holds no number.
    """
    try:
        return float(cell)
    except ValueError:
        if cell.count(",") == 1 and "." not in cell:
            return float(cell.replace(",", "."))
        raise


def is_float_cell(cell: str) -> bool:
    """True when :func:`cell_float` reads a number in ``cell``."""
    try:
        cell_float(cell)
    except ValueError:
        return False
    return True


def split_lines(lines: list[str], delimiter: str | None) -> list[list[str]]:
    """Cells of each line, stripped (one row per line, so row numbers are line numbers).

    ``delimiter`` None: whitespace (a line of data splits at every run of spaces, a names line
    at tabs and runs of two or more spaces, so that ``Axial Force`` stays one name); otherwise
    CSV quoting rules with that delimiter.

    Raises
    ------
    CellTooLong
        A cell longer than the csv module's field limit (naming the row).
    """
    return _split_lines(lines, delimiter)


class RowError(InputFileError):
    """A row that is no row of a tester export; the message names the row, and the reader of a
    file puts the file's (and sheet's) name before it."""


class CellTooLong(RowError):
    """A cell longer than the csv module's field limit (131,072 characters)."""


def _split_lines(lines: list[str], delimiter: str | None, first_row: int = 0) -> list[list[str]]:
    """Cells of each line (one row per line, so row numbers are line numbers; ``lines[0]`` is
    the file's 0-based row ``first_row``)."""
    if delimiter is None:  # whitespace: names such as "Axial Force" need two spaces between
        rows = [ln.split() if _data_like(ln.split()) else re.split(r"\s{2,}|\t", ln.strip())
                for ln in lines]
        limit = csv.field_size_limit()  # the csv module's, as for a delimited file: 5 MB of one name took 6 s
        for k, (ln, row) in enumerate(zip(lines, rows)):
            if len(ln) > limit and max(map(len, row), default=0) > limit:
                raise CellTooLong(f"row {first_row + k + 1}: a cell of more than {limit} characters; no cell of "
                                  f"a curve export is that long.")
        return rows
    out = []
    for k, ln in enumerate(lines):
        try:
            out.append([c.strip() for c in next(csv.reader([ln], delimiter=delimiter), [])])
        except csv.Error as exc:  # "field larger than field limit (131072)"
            raise CellTooLong(f"row {first_row + k + 1}: {exc}; no cell of a curve export is "
                              f"that long.") from None
    return out


def _excel_sheets(path: Path, raw: bytes) -> list[tuple[str, list[list[str]]]]:
    """The cells of every sheet of the workbook ``raw`` (the bytes of ``path``), as text.

    Read with openpyxl row by row, without trusting the size a sheet declares: a 5 kB workbook
    can declare (or hold one cell at) XFD1048576, which padded to a rectangle is 1.7e10 cells.
    Each row ends at its last cell, and the workbook may hold at most ``max_data_bytes / 2``
    cells (no more than a text export of the allowed size, a cell there taking at least a
    character and a delimiter).

    Returns
    -------
    list of (str, list of list of str)
        Each sheet's name and its rows, in the workbook's order (row ``k`` is the sheet's row
        ``k + 1``, as a spreadsheet program numbers it).

    Raises
    ------
    InputFileError
        Not a workbook, more cells than the limit, or more unpacked bytes (:func:`_check_unpacked`).
    """
    import io

    import openpyxl

    from ...limits import Limits, count_text, limits

    budget = limits().max_data_bytes / 2
    if raw[:8] == b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1":  # OLE2: Excel 97-2003 (openpyxl: "not a zip file")
        raise InputFileError(f"{path}: an Excel 97-2003 workbook (.xls), which is not read: save it as "
                             f".xlsx or CSV.")
    _check_unpacked(path, raw, limits().max_data_bytes)
    try:
        book = openpyxl.load_workbook(io.BytesIO(raw), read_only=True, data_only=True)
    except Exception as exc:  # zipfile, XML and openpyxl raise many kinds for a damaged workbook
        raise InputFileError(f"{path}: cannot be read as a spreadsheet ({exc}).") from None

    def cell(v) -> str:
        if v is None or (isinstance(v, float) and np.isnan(v)):
            return ""
        if isinstance(v, (float, np.floating)):
            return NumberCell(repr(float(v)))
        if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
            return NumberCell(str(v))
        return str(v).strip()

    sheets, cells = [], 0
    try:
        for ws in book.worksheets:
            if not hasattr(ws, "reset_dimensions"):  # a chart sheet: no cells
                continue
            ws.reset_dimensions()  # do not pad the rows to the declared width
            rows = []
            for values in ws.iter_rows(values_only=True):
                row = [cell(v) for v in values]
                while row and not row[-1]:
                    row.pop()
                cells += max(len(values), 1)
                if cells > budget:
                    raise InputFileError(
                        f"{path}, sheet '{ws.title}', row {len(rows) + 1}: more than {count_text(budget)} "
                        f"cells, more than a curve file of the size limit holds "
                        f"({Limits.variable('max_data_bytes')}); not a curve export, or raise the limit.")
                rows.append(row)
            sheets.append((str(ws.title), rows))
    except InputFileError:
        raise
    except Exception as exc:
        raise InputFileError(f"{path}: cannot be read as a spreadsheet ({exc}).") from None
    finally:
        book.close()
    return sheets


#: Unpacked bytes a workbook may hold per byte a text export may (``max_data_bytes``): its XML takes
#: about 4 bytes per byte of the same table as CSV (measured: 7.2 MB of sheet for 1.75 MB of CSV).
_XML_PER_TEXT_BYTE = 8


def _check_unpacked(path, raw: bytes, max_bytes: float) -> None:
    """Refuse a workbook whose parts unpack to more than ``_XML_PER_TEXT_BYTE x max_bytes`` in all,
    or a part other than a sheet (shared strings, styles: parsed whole) to more than ``max_bytes``,
    by the sizes its zip directory declares (which bound what unpacking gives), before openpyxl
    reads it: a 1.5 MB workbook with 1.5 GB of shared strings took 3 GB of memory and 16 s.
    A file that is no zip is left to openpyxl to refuse."""
    import io
    import zipfile

    from ...limits import Limits, count_text

    try:
        parts = zipfile.ZipFile(io.BytesIO(raw)).infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        return
    whole = _XML_PER_TEXT_BYTE * max_bytes
    big = next((i for i in parts if not i.filename.startswith("xl/worksheets/") and i.file_size > max_bytes), None)
    total = sum(i.file_size for i in parts)
    if big is not None or total > whole:
        what = (f"its part {big.filename} unpacks to {count_text(big.file_size)} bytes, more than "
                f"{count_text(max_bytes)}" if big is not None else
                f"it unpacks to {count_text(total)} bytes, more than {count_text(whole)} ({_XML_PER_TEXT_BYTE} x the "
                f"limit, what the XML of a text export of that size takes)")
        raise InputFileError(f"{path}: {what}; not a curve export, or raise the limit "
                             f"({Limits.variable('max_data_bytes')}).")


def _check_given_mark(cells, given: str, path, rows_no, col: _Column, role: str) -> None:
    """Refuse the first cell whose decimal mark is not ``given`` (``0.45`` when it is ``,``)."""
    other = _OTHER_MARK[given]
    for k, c in zip(rows_no, cells):
        if decimal_mark(c) == other:
            raise InputFileError(f"{path}, row {k + 1}, column {col.index + 1} ('{row_cell_text(col)}', the {role}): "
                                 f"'{c}' has '{other}' as its decimal mark, but the decimal mark is given as "
                                 f"'{given}' (--decimal, [target.reader] decimal); it is not guessed: give the "
                                 f"file's mark, or leave the option out.")


def _data_like(row: list[str]) -> bool:
    cells = [c for c in row if c]
    nums = sum(_is_number(c) for c in cells)
    return nums >= 1 and 2 * nums >= len(cells)



def _to_float(cells: list[str], path, rows_no: list[int], col: _Column, role: str,
              file_mark: str | None = None, given: str | None = None) -> np.ndarray:
    """Convert a column of cells to floats; errors name row, column and value.

    A cell must be a finite number: empty cells, text, ``nan``/``inf`` and numbers beyond the
    float range (``1e400``, which would be read as infinity) are refused. Decimal commas are
    read, and thousands separators (``1.040,6``, ``1,040.6``, ``1,234,567``) where the column's
    cells show its decimal mark (:func:`decimal_mark`), else where the file's other cells do
    (``file_mark``); a cell that reads either way (``1,234``) in a column and file that show none
    is refused, never guessed. ``given``: the decimal mark the user gave; a cell that shows the
    other one is refused.
    """
    cells = [c if isinstance(c, NumberCell) else ungrouped(c) for c in cells]  # 5 914,30: 5914,30
    arr = np.asarray(cells, dtype=str)
    marks = {m for m in map(decimal_mark, cells) if m is not None}
    if given is not None:
        _check_given_mark(cells, given, path, rows_no, col, role)
        marks = {given}
    dec = next(iter(marks)) if len(marks) == 1 else (file_mark if not marks else None)
    seps = [_OTHER_MARK[dec]] if dec else [",", "."]
    grouped = [not isinstance(c, NumberCell) and any(_GROUPED[g].match(c) for g in seps) for c in cells]
    if dec is not None and any(grouped):  # drop the separators of the grouped cells only
        arr = np.array([c.replace(seps[0], "") if g else c for c, g in zip(cells, grouped)], dtype=str)
    elif any(grouped):
        k = grouped.index(True)
        c = cells[k]
        why = ("its cells show both marks" if marks else "no cell of the column or the file shows which mark is "
               "the decimal one")
        g = "," if _GROUPED[","].match(c) else "."
        raise InputFileError(f"{path}, row {rows_no[k] + 1}, column {col.index + 1} ('{row_cell_text(col)}', the "
                             f"{role}): '{c}' is {c.replace(g, '.')} if '{g}' is the decimal mark, or "
                             f"{c.replace(g, '')} if it separates thousands, and {why}; give the decimal mark with "
                             f"--decimal ([target.reader] decimal in a study), or export the numbers with a "
                             f"decimal part or without thousands separators.")
    if (np.char.find(arr, ",") >= 0).any():  # decimal commas, wherever they are (not only at the ends)
        arr = np.char.replace(arr, ",", ".")
    try:
        out = arr.astype(float)
    except ValueError:
        out = None
    if out is not None and np.isfinite(out).all():
        return out
    for k, c, a in zip(rows_no, cells, arr):
        try:
            v = float(a) if _is_number(c) and c.lower() not in ("nan", "inf", "-inf") else None
        except ValueError:  # 1.2.3
            v = None
        if v is None:
            what = "an empty cell" if not c else f"'{c}' is not a number"
        elif not math.isfinite(v):  # 1e400: overflows to inf
            what = f"'{c}' is beyond the range of a number (about ±1.8e308)"
        else:
            continue
        raise InputFileError(f"{path}, row {k + 1}, column {col.index + 1} "
                             f"('{row_cell_text(col)}', the {role}): {what}.")
    raise AssertionError("a cell failed to convert but looks numeric")

"""Readers for the load-displacement files that universal testers export.

One generic reader (:mod:`.table`) covers the layouts below, because they differ only in a few
choices that can be recognised from the file itself: where the column names are, whether the
units are inside the names or on the row below, the delimiter, the decimal mark, the encoding,
and whether several specimens sit side by side. Each layout is one module (:mod:`.bluehill`,
:mod:`.testxpert`, :mod:`.trapezium`, :mod:`.mts`, :mod:`.plain`) that declares its defaults and
what its header shows; :mod:`.dispatch` recognises a file's layout from them, in order.

======================  ==========================================================================
layout                  what it looks like
======================  ==========================================================================
``bluehill2``           Instron Bluehill 2.0 raw data: metadata block, names row, units row
                        ``(s) (mm) (N)``, one file per specimen
``bluehill-universal``  Instron Bluehill Universal: ``name : value`` metadata, units inside the
                        names (``Load (kN)``)
``testxpert``           ZwickRoell testXpert TXT: tab-separated ``key: value`` rows, names row
                        (German or English: Standardkraft / Standard force, Standardweg /
                        Standard travel, Traversenweg, Dehnung...), units row, decimal commas,
                        Windows-1252
``trapezium``           Shimadzu Trapezium CSV: a specimen row, then names and units repeated
                        for each specimen side by side (Shift-JIS, Japanese or English names)
``mts``                 MTS TestSuite CSV/TXT export: metadata rows, names row, units row;
                        compression usually negative
``plain``               two numeric columns (displacement, force), with or without a names row
======================  ==========================================================================

Files may be CSV, TSV/TXT or XLSX (read with pandas/openpyxl, every sheet with curves). Units come from the header or from
the ``displacement_unit`` / ``force_unit`` arguments (which win). Compression written as negative
force or travel is turned positive. Everything is returned in SI: metres and newtons.

Hand-written on purpose: pandas reads one rectangular table, but these exports put metadata,
name and unit rows above the data and several specimens side by side, so the header has to be
found and interpreted before any table reader can be used; the numeric block is then converted
with numpy in one call per column.

Modules: :mod:`.names` (column names and units in English, German and Japanese), :mod:`.cells`
(encodings, delimiters, numbers), :mod:`.block` (the numeric block), :mod:`.table` (the generic
reader), :mod:`.curve` (:class:`Curve`).
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

from ...core.errors import ConfigError, InputFileError, suggest
from .curve import Curve
from .dispatch import LAYOUTS
from .names import (
    FORCE_UNIT_NAMES,
    FORCE_UNITS,
    LENGTH_FORMS,
    LENGTH_UNIT_NAMES,
    LENGTH_UNITS,
    SPEED_FORMS,
    STRAIN_UNIT_NAMES,
    STRAIN_UNITS,
    TIME_UNIT_NAMES,
    TIME_UNITS,
    _scale,
    length_m,
    speed_m_per_s,
    split_name_unit,
)
from .table import _Options, read_curve_file

__all__ = ["Curve", "read_curves", "read_curve_file", "LAYOUTS", "CURVE_SUFFIXES", "LENGTH_UNITS",
           "FORCE_UNITS", "TIME_UNITS", "split_name_unit", "read_curve_groups", "natural_key", "folder_curve_files",
           "glob_matches", "hidden", "path_is", "speed_m_per_s", "SPEED_FORMS", "length_m", "LENGTH_FORMS",
           "file_identity"]

#: File name endings that :func:`read_curves` picks up inside a folder.
CURVE_SUFFIXES = (".csv", ".tsv", ".txt", ".dat", ".xlsx", ".xlsm")


def natural_key(p: Path):
    """Sort key of a path in natural order, folder by folder: ``Specimen_RawData_2`` before
    ``_10``, ``run2/`` before ``run10/``."""
    return [tuple(int(s) if s.isdigit() else s.lower() for s in re.split(r"(\d+)", part))
            for part in Path(p).parts]


def hidden(p: Path) -> bool:
    """A file no tester wrote: hidden (``._Specimen_1.csv``, the AppleDouble copy a Mac leaves on
    a USB stick) or an Office owner file (``~$book.xlsx``, there while the workbook is open). The
    shell's ``*`` does not match the first either."""
    return p.name.startswith((".", "~$"))


def folder_curve_files(folder: Path) -> list[Path]:
    """The curve files (:data:`CURVE_SUFFIXES`) directly inside ``folder``, in natural order,
    without :func:`hidden` ones."""
    return sorted((q for q in Path(folder).iterdir()
                   if q.is_file() and q.suffix.lower() in CURVE_SUFFIXES and not hidden(q)), key=natural_key)


def glob_matches(pattern: Path, root: Path | None = None) -> list[Path]:
    """What the glob ``pattern`` matches (wildcards in any part, ``**`` too), in natural order,
    without :func:`hidden` files unless the pattern's name asks for them (``.*.csv``); a folder it
    matches gives its curve files (:func:`folder_curve_files`). ``root``: the folder a relative
    ``pattern`` is taken from, whose own name is not a pattern (a study in ``batch[2]/`` matched
    no file: ``[2]`` read as a set of characters); nor are the pattern's leading folders that
    exist by that name (a lab's ``granules [3.2 mm]/*.csv`` matched no file)."""
    pattern = Path(pattern)
    if root is not None and not pattern.is_absolute():
        anchor, rel = Path(root), str(pattern)
    elif pattern.anchor:
        anchor, rel = Path(pattern.anchor), str(pattern.relative_to(pattern.anchor))
    else:
        anchor, rel = Path("."), str(pattern)
    anchor, rel = _existing_folders(anchor, rel)
    try:
        matches = sorted(anchor.glob(rel), key=natural_key)
    except OSError as exc:  # a part longer than the file system allows: Python 3.11's glob raises
        raise InputFileError(f"{pattern}: the pattern cannot be matched: {exc.strerror or exc}.") from None
    except RecursionError:  # pathlib builds one selector per part, recursively: thousands of parts
        raise InputFileError(f"{pattern}: the pattern has {len(Path(rel).parts)} parts, more than a path "
                             f"can have.") from None
    keep_hidden = pattern.name.startswith((".", "~$"))
    return [f for m in matches for f in (folder_curve_files(m) if m.is_dir() else [m])
            if keep_hidden or not hidden(f)]


def _existing_folders(anchor: Path, rel: str) -> tuple[Path, str]:
    """``anchor`` extended by the leading parts of the relative glob ``rel`` that name existing
    folders (taken as names, not patterns), and the rest of ``rel``; the last part stays a pattern."""
    parts = Path(rel).parts
    i = 0
    while i < len(parts) - 1 and parts[i] != "**" and path_is(anchor / parts[i], "is_dir"):
        anchor, i = anchor / parts[i], i + 1
    return anchor, str(Path(*parts[i:]))


def path_is(p: Path, test: str) -> bool:
    """``p.is_dir()`` or ``p.exists()`` (``test``), False where the path cannot even be looked at:
    Python 3.11 raises for a name longer than the file system allows (``OSError: [Errno 36] File
    name too long``, a traceback); the reader then says what is wrong with it, in one line."""
    try:
        return bool(getattr(Path(p), test)())
    except OSError:
        return False


def _expand(paths) -> list[Path]:
    """Files, folders (their curve files) and glob patterns (a folder they match is taken as a
    folder, as the shell's expansion of the same pattern would give it)."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if path_is(p, "is_dir"):
            files = folder_curve_files(p)
            if not files:
                raise InputFileError(f"{p}: the folder holds no curve files "
                                     f"({', '.join(CURVE_SUFFIXES)}).")
            out += files
        elif not path_is(p, "exists") and any(ch in str(p) for ch in "*?["):
            found = glob_matches(p)
            if not found:
                raise InputFileError(f"{p}: no file matches this pattern.")
            out += found
        else:
            out.append(p)
    return out


def file_identity(p: Path):
    """What makes two paths one file: its device and inode (a symbolic or a hard link to it, or
    the same path written twice), else its real path where it cannot be looked at."""
    try:
        st = os.stat(p)
    except OSError:  # missing, or a link loop: the reader says what it is
        return Path(os.path.realpath(p))
    return st.st_dev, st.st_ino


def _check_each_once(files: list[Path]) -> None:
    """Refuse a file given twice (``tests/*.csv tests/Specimen_1.csv``, two globs that overlap,
    a symbolic or hard link to a file also given): its curve would count twice in the mean and
    narrow the confidence interval."""
    seen: dict[object, Path] = {}
    for p in files:
        key = file_identity(p)
        if key in seen:
            twice = f"as '{seen[key]}' and '{p}'" if str(seen[key]) != str(p) else "twice"
            if isinstance(key, tuple) and os.path.realpath(seen[key]) != os.path.realpath(p):
                twice += " (hard links to one file)"
            raise InputFileError(f"{p}: given {twice}; each repeat must count once, so give each "
                                 f"file once.")
        seen[key] = p


def _check_delimiter(delimiter) -> str | None:
    """One character (``"\\t"`` or a tab for tab), not a quote, a digit, a letter or a line break."""
    if delimiter is None:
        return None
    d = "\t" if delimiter == "\\t" else delimiter
    if not isinstance(d, str) or len(d) != 1 or d in "\r\n\"'" or d.isalnum() or d in ".-+":
        raise ConfigError(f"The 'delimiter' option of the curve reader must be one character such as ',' ';' "
                          f"or \\t (tab), not a quote, digit, letter, sign or decimal point. Got {delimiter!r} instead.")
    return d


def _check_speed(speed, displacement_column) -> float | None:
    """A crosshead speed (m/s): a finite number > 0, not given with a displacement column."""
    if speed is None:
        return None
    ok = isinstance(speed, (int, float)) and not isinstance(speed, bool) and 0 < speed < math.inf
    if not ok:
        raise ConfigError(f"The 'crosshead_speed_m_per_s' option of the curve reader must be a finite speed > 0 "
                          f"in m/s (--crosshead-speed {SPEED_FORMS}). Got {speed!r} instead.")
    if displacement_column is not None:
        raise ConfigError(f"The crosshead speed ({speed:g} m/s) makes the travel from the time column, and a "
                          f"displacement column ({displacement_column!r}) is given too: give one of them.")
    return float(speed)


def _check_height(height, speed) -> float | None:
    """A specimen height (m): a finite number in (0, 1] m, not given with a crosshead speed."""
    if height is None:
        return None
    ok = isinstance(height, (int, float)) and not isinstance(height, bool) and 0 < height <= 1
    if not ok:
        raise ConfigError(f"The 'specimen_height_m' option of the curve reader must be a height in (0, 1] m "
                          f"(--specimen-height {LENGTH_FORMS}). Got {height!r} instead.")
    if speed is not None:
        raise ConfigError(f"The specimen height ({height:g} m) makes the travel from a strain column, and a "
                          f"crosshead speed ({speed:g} m/s) makes it from the time: give one of them.")
    return float(height)


def _check_decimal(decimal) -> str | None:
    if decimal is None or decimal in (",", "."):
        return decimal
    raise ConfigError(f"The 'decimal' option of the curve reader must be ',' or '.'. Got {decimal!r} instead.")


def _check_time_unit(unit) -> str | None:
    if unit is None or (isinstance(unit, str) and _scale(unit, TIME_UNITS) is not None):
        return unit
    raise ConfigError(f"The 'time_unit' option of the curve reader must be one of {TIME_UNIT_NAMES}. "
                      f"Got {unit!r} instead.")


def _check_unit(unit, table: dict[str, float], what: str, known: str, hint: str = "") -> str | None:
    if unit is None or (isinstance(unit, str) and _scale(unit, table) is not None):
        return unit
    role = what.split("_")[0]
    raise ConfigError(f"unknown {role} unit '{unit}' given as the curve reader's {what} (--{role}-unit); "
                      f"known: {known}{hint}.")


def _check_encoding(encoding) -> str | None:
    import codecs

    if encoding is None:
        return None
    try:
        ok = isinstance(encoding, str) and codecs.lookup(encoding)._is_text_encoding
    except (LookupError, ValueError):  # ValueError: a NUL character in the name
        ok = False
    if not ok:
        raise ConfigError(f"Unknown text encoding {encoding!r} for the curve reader (utf-8, cp1252, shift_jis, "
                          f"utf-16...).")
    return encoding


def check_reader_options(*, layout: str = "auto", displacement_unit=None, force_unit=None, delimiter=None,
                         encoding=None, crosshead_speed_m_per_s=None, displacement_column=None, time_unit=None,
                         decimal=None, specimen_height_m=None, **_columns) -> None:
    """Refuse a reader option that no file could make right (an unknown layout, unit, encoding,
    delimiter, decimal mark, speed or height), without reading a file: what :func:`read_curves`
    checks first, and what a study checks when its config is loaded. With a specimen height the
    displacement unit is a strain's (%).

    Raises
    ------
    ConfigError
        Naming the option and its value.
    """
    if layout not in LAYOUTS:
        raise ConfigError(f"Unknown layout '{layout}'.{suggest(str(layout), LAYOUTS)} "
                          f"Valid layouts: {', '.join(LAYOUTS)}.")
    _check_delimiter(delimiter)
    _check_speed(crosshead_speed_m_per_s, displacement_column)
    _check_time_unit(time_unit)
    _check_decimal(decimal)
    _check_encoding(encoding)
    _check_height(specimen_height_m, crosshead_speed_m_per_s)
    if specimen_height_m is not None:
        _check_unit(displacement_unit, STRAIN_UNITS, "displacement_unit", STRAIN_UNIT_NAMES,
                    " (a strain: the specimen height is given)")
    else:
        _check_unit(displacement_unit, LENGTH_UNITS, "displacement_unit", LENGTH_UNIT_NAMES,
                    "; a strain (%) needs the specimen height (--specimen-height)"
                    if _scale(str(displacement_unit), STRAIN_UNITS) else "")
    _check_unit(force_unit, FORCE_UNITS, "force_unit", FORCE_UNIT_NAMES)


def read_curves(paths, *, layout: str = "auto", displacement_column: str | int | None = None,
                force_column: str | int | None = None, displacement_unit: str | None = None,
                force_unit: str | None = None, specimen_column: str | int | None = None,
                delimiter: str | None = None, encoding: str | None = None,
                crosshead_speed_m_per_s: float | None = None, time_unit: str | None = None,
                decimal: str | None = None, time_column: str | int | None = None,
                specimen_height_m: float | None = None) -> list[Curve]:
    """Read load-displacement curves from tester export files.

    Parameters
    ----------
    paths : path or sequence of paths
        Files (one per repeat, or one holding several specimens side by side or in a specimen
        column), folders (their curve files, in natural order) or glob patterns.
    layout : str
        One of :data:`LAYOUTS`; ``"auto"`` recognises the layout from the file. Naming one sets
        its encoding and delimiter defaults, and ``"plain"`` reads headerless files positionally.
    displacement_column, force_column : str or int, optional
        Column name (with or without its unit, case-insensitive) or 1-based number; by default
        found by name (displacement, extension, travel, stroke, position, Standardweg...; force,
        load, Standardkraft, 試験力...).
    displacement_unit, force_unit : str, optional
        Units of the file's values (m, mm, um, in...; N, daN, kN, cN, mN, lbf, kgf, gf...), overriding the
        header's.
    specimen_column : str or int, optional
        Column whose value names the specimen of each row (found by name when not given).
    delimiter : str, optional
        Field delimiter (default: sniffed; ``"\\t"`` for tab).
    encoding : str, optional
        Text encoding (default: UTF-8, else Shift-JIS when the text is Japanese, else
        Windows-1252).
    crosshead_speed_m_per_s : float, optional
        For files with a time and a force column but no displacement (texture analysers, testers
        set to record time only): the travel is this speed times the time since the curve's
        first sample. The time must increase; its unit comes from the header or ``time_unit``.
    time_unit : str, optional
        Unit of the time column (s, ms, min, h), overriding the header's.
    decimal : str, optional
        The decimal mark, ``","`` or ``"."``, for files whose cells do not show it (``1,234``);
        a cell that contradicts it (``0.45`` when it is ``","``) is refused.
    time_column : str or int, optional
        The time column (name or 1-based number), for a file with several (``Time``, ``Test
        time``); with ``crosshead_speed_m_per_s`` the travel is made from it.
    specimen_height_m : float, optional
        The specimen's initial height (m; a granule between platens: its diameter), for a file
        whose travel is a strain column (``Strain (%)``): the travel is the strain times it.

    Returns
    -------
    list of Curve
        In SI units, compression positive, names unique.

    Raises
    ------
    InputFileError
        A missing file, no or duplicated columns, unknown units, a non-numeric cell (naming the
        file, row, column and value).
    ConfigError
        An unknown layout or encoding.
    """
    return read_curve_groups([(paths, dict(
        layout=layout, displacement_column=displacement_column, force_column=force_column,
        displacement_unit=displacement_unit, force_unit=force_unit, specimen_column=specimen_column,
        delimiter=delimiter, encoding=encoding, crosshead_speed_m_per_s=crosshead_speed_m_per_s,
        time_unit=time_unit, decimal=decimal, time_column=time_column, specimen_height_m=specimen_height_m))])


def _options(*, layout: str = "auto", displacement_column=None, force_column=None, displacement_unit=None,
             force_unit=None, specimen_column=None, delimiter=None, encoding=None, crosshead_speed_m_per_s=None,
             time_unit=None, decimal=None, time_column=None, specimen_height_m=None) -> _Options:
    """The reader options of :func:`read_curves`, checked (:func:`check_reader_options`)."""
    check_reader_options(layout=layout, displacement_unit=displacement_unit, force_unit=force_unit,
                         delimiter=delimiter, encoding=encoding, crosshead_speed_m_per_s=crosshead_speed_m_per_s,
                         displacement_column=displacement_column, time_unit=time_unit, decimal=decimal,
                         specimen_height_m=specimen_height_m)
    return _Options(layout, *(None if v is None else str(v) for v in (
        displacement_column, force_column, displacement_unit, force_unit, specimen_column)),
        delimiter=_check_delimiter(delimiter), encoding=encoding,
        crosshead_speed_m_per_s=_check_speed(crosshead_speed_m_per_s, displacement_column),
        time_unit=_check_time_unit(time_unit), decimal=_check_decimal(decimal),
        time_column=None if time_column is None else str(time_column),
        specimen_height_m=_check_height(specimen_height_m, crosshead_speed_m_per_s))


def read_curve_groups(groups) -> list[Curve]:
    """Curves of several groups of files, each read with its own options: a study's
    ``[target] curves`` entries (``{ files = "lab2/*.txt", force_unit = "gf" }``).

    Parameters
    ----------
    groups : sequence of (paths, dict)
        The files of each group (as :func:`read_curves` takes them) and its keyword options.

    Returns
    -------
    list of Curve
        In the groups' order, as :func:`read_curves` of all the files would give them: a file
        in two groups is refused, and names are unique across the groups.
    """
    read = [(_expand(paths), _options(**options)) for paths, options in groups]
    files = [p for group, _ in read for p in group]
    if not files:
        raise InputFileError("no curve files given.")
    _check_each_once(files)
    curves: list[Curve] = []
    for group, opts in read:
        for p in group:
            curves += read_curve_file(p, opts)
    # unique names: qualify clashes by the file they come from
    counts: dict[str, int] = {}
    for c in curves:
        counts[c.name] = counts.get(c.name, 0) + 1
    for c in curves:
        if counts[c.name] > 1:
            c.name = f"{Path(c.source).stem}:{c.name}" if Path(c.source).stem != c.name else c.name
    seen: dict[str, int] = {}
    for c in curves:
        if c.name in seen:
            seen[c.name] += 1
            c.name = f"{c.name}#{seen[c.name]}"
        else:
            seen[c.name] = 1
    return curves

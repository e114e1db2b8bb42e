"""Force exports: one platen force curve per run, as EDEM Analyst writes it, and its responses.

A text table as EDEM Analyst writes it (File > Export > Results Data): any number of header
lines, then rows of numbers separated by a delimiter (``,``, ``;``, tab or spaces, detected
unless given). The time, platen position and force columns are named by header label (a
unique part of it is enough: ``"Force Z"``) or by 0-based index; their units are given by the
caller. Without a position column, travel is time x platen speed. The run id is taken from the
file name (``screening-003.csv``, ``screening-003_top_plate.txt``).

The shared :func:`bondcal.core.crushing.detect_crushing` turns a force export into responses
(:func:`result_from_curve`), as for the built-in engine and measured curves.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.crushing import detect_crushing
from ..core.errors import ConfigError, InputFileError, check_number
from ..core.results import RunResult
from ..core.units import si_factor
from ..experiment.readers.cells import cell_float, is_float_cell, split_lines
from ..experiment.readers.names import FORCE_UNITS, LENGTH_UNITS, TIME_UNITS, _scale, _unit_token, split_name_unit
from .results_table import _read_text_split


@dataclass(frozen=True)
class ForceCurve:
    """A platen force curve read from a force export.

    Attributes
    ----------
    travel_m : ndarray, shape (n,)
        Platen travel from the first sample (m), increasing with compression.
    force_N : ndarray, shape (n,)
        Compressive platen force (N), positive.
    time_s : ndarray, shape (n,) or None
        Time (s) when the export has a time column.
    labels : tuple of str
        Column labels of the export ("" where unlabelled).
    units : dict
        Role (``force``, ``position``, ``time``) -> the unit its column was read in.
    open_end : bool
        True when the file's last data row has no line end: it may have been cut short.
    """

    travel_m: np.ndarray
    force_N: np.ndarray
    time_s: np.ndarray | None
    labels: tuple[str, ...]
    units: Mapping[str, str] = field(default_factory=dict)
    open_end: bool = False


_DELIMITERS = (",", ";", "\t", None)  # None: runs of whitespace


#: A comment marker before a header line's labels: Yade's ``plot.saveDataTxt`` (``# t\t\tF``),
#: LAMMPS/LIGGGHTS ``fix ave/time`` and ``fix print`` titles (``# TimeStep c_f[3]``).
_COMMENT = re.compile(r"^\s*[#%]+\s*")


def _fields(line: str, delim: str | None) -> list[str]:
    """The cells of one line: the tester readers' split for a delimiter (CSV quoting), every run
    of whitespace outside double quotes for None (EDEM's space-separated exports, ``"Time (s)"
    "Force Z (N)"``), without a trailing empty cell."""
    parts = (split_lines([line], delim)[0] if delim
             else [p.strip('"') for p in re.findall(r'"[^"]*"|\S+', line)])
    while parts and parts[-1] == "":  # trailing delimiter, as some exporters write
        parts.pop()
    return parts


def _numeric(parts: list[str]) -> bool:
    """Two or more cells, each a number (decimal commas read, :func:`cell_float`)."""
    return len(parts) >= 2 and all(is_float_cell(p) for p in parts)


def _find_block(lines: list[str], delim: str | None) -> tuple[int, int] | None:
    """First line where >= 3 consecutive numeric rows of the same width start (index, width)."""
    for i in range(len(lines)):
        if not lines[i].strip() or (delim and delim not in lines[i]):
            continue  # fewer than two cells, not split: a million blank lines took 3 s per delimiter
        parts = _fields(lines[i], delim)
        if not _numeric(parts):
            continue
        window = [ln for ln in lines[i:i + 4] if ln.strip()]
        if len(window) >= min(3, len(lines) - i) and all(
                _numeric(p) and len(p) == len(parts) for p in (_fields(w, delim) for w in window)):
            return i, len(parts)
    return None


def _header_labels(line: str, delim: str | None, width: int) -> list[str] | None:
    """The labels of a header line with one per data column, else None. A comment marker before
    them and the empty cells of a doubled delimiter are left out where that makes the count right:
    Yade's ``plot.saveDataTxt`` writes ``# F\t\tt\t\tz`` over tab-separated data, LAMMPS
    ``# TimeStep c_f[3]`` over space-separated data (their labels were lost: only indices worked)."""
    bare = _fields(_COMMENT.sub("", line, count=1), delim)
    for cells in (_fields(line, delim), bare, [c for c in bare if c]):
        if len(cells) == width:
            return [_COMMENT.sub("", cells[0], count=1), *cells[1:]]
    return None


def _header(above: list[str], delim: str | None, width: int) -> tuple[list[str], list[str] | None]:
    """Labels and units row of the data block from the lines above it. The labels are the last
    non-empty line, or the one above it when that line is a row of units (``s, mm, N``, ``(s),
    [mm]``: it was taken for the labels, and ``force_column = "Force Z"`` was no such column), or
    when it holds a single name (pandas' ``to_csv`` of columns in two levels writes its index's name,
    ``time,,,``, on a row of its own under them: the first column's label)."""
    text = [ln for ln in above if ln.strip()][-4:]
    index = _fields(text[-1], delim) if text else []
    if len(text) >= 2 and len(index) == 1 and _header_labels(text[-2], delim, width):
        text = text[:-1]
    else:
        index = []
    labels, units = _labels_and_units(text[-3:], delim, width)
    return ([index[0], *labels[1:]] if index else labels), units


def _labels_and_units(text: list[str], delim: str | None, width: int) -> tuple[list[str], list[str] | None]:
    """:func:`_header` of the last (up to) three non-empty header lines."""
    last = _header_labels(text[-1], delim, width) if text else None
    if last and len(text) >= 2 and all(_unit_token(c) for c in last if c.strip()):
        names = _header_labels(text[-2], delim, width)
        if names:
            return _grouped(names, text[-3] if len(text) == 3 else None, delim), [_unit_token(c) or "" for c in last]
    if not last:
        return [""] * width, None
    return _grouped(last, text[-2] if len(text) >= 2 else None, delim), None


def _grouped(labels: list[str], line: str | None, delim: str | None) -> list[str]:
    """Labels that repeat (one group of columns per geometry: ``Position Z, Total Force Z`` under
    ``Top Plate`` and again under ``Bottom Plate``) prefixed with their group's name, from the
    line above them, a name at the first column of its group (``,Top Plate,,Bottom Plate``).
    Labels that do not repeat are kept as they are; so are these where that line holds no group
    names (more cells than labels, numbers, a single title)."""
    if line is None or len(set(labels)) == len(labels):
        return labels
    cells = _fields(line, delim)
    if not 2 <= len(cells) <= len(labels) or sum(bool(c) for c in cells) < 2 or _numeric(cells):
        return labels
    out, group = [], ""
    for k, lab in enumerate(labels):
        group = (cells[k] if k < len(cells) and cells[k] else group).strip()
        out.append(f"{group} {lab}" if group and lab else lab)
    return out


#: Header units to SI, as the tester readers read them (case-insensitive: ``sec``, ``kgf``, ``in``, ``g``
#: for gram-force); any other bracket (``Force (Magnitude)``) is part of the name.
_HEADER_UNITS = {"force": FORCE_UNITS, "position": LENGTH_UNITS, "time": TIME_UNITS}
_SI = {"force": "N", "position": "m", "time": "s"}
_ANY_UNIT = {*LENGTH_UNITS, *FORCE_UNITS, *TIME_UNITS}


def _column_unit(role: str, i: int, labels: list[str], units_row: list[str] | None, given: str | None,
                 path: Path) -> tuple[str, float]:
    """The unit column ``i`` is read in and its factor to SI: the one its header writes (``Position Z
    (mm)``, a units row), which a given ``*_unit`` option must agree with; else the given one; else
    SI. (The header's was ignored: ``Position Z (mm)`` was read in m and ``Force Z (kN)`` in N.)"""
    si = _SI[role]
    row, bracket = (units_row[i] if units_row else "") or None, split_name_unit(labels[i], suffix=False)[1] or None
    written = row or bracket
    factor = _scale(written, _HEADER_UNITS[role])
    other = _scale(bracket, _HEADER_UNITS[role]) if row and bracket else None
    if factor is not None and other is not None and not math.isclose(factor, other):  # as a results table's
        raise InputFileError(f"{path}: column {i} ({labels[i]!r}), the {role}, is in {bracket.strip()} by its label but "
                             f"in {row.strip()} by the units row; correct one of them.")
    if factor is None and written is not None and _scale(written, {u: 1.0 for u in _ANY_UNIT}) is not None:
        raise InputFileError(f"{path}: column {i} ({labels[i]!r}), the {role}, is in {written.strip()} by its header, "
                             f"which is no unit of a {role}: is it the right column?")
    if factor is None:  # no unit written, or a bracket that is no unit
        unit = given or si
        return unit, si_factor(unit, si, f"the external engine's {role}_unit")
    if given is not None and not math.isclose(si_factor(given, si, f"the external engine's {role}_unit"), factor):
        raise InputFileError(f"{path}: column {i} ({labels[i]!r}) is in {written.strip()} by its header, but the external "
                             f"engine's {role}_unit is {given!r}; leave {role}_unit out (the header's unit is used) "
                             f"or correct it.")
    return written.strip(), factor


def _read_rows(lines: list[str], start: int, delim: str | None, width: int, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The numbers of the data block from line ``start`` on, and the 1-based file line of each row.

    Header lines written again inside the block, each as it is above the block (EDEM appends a
    second export to a file of the same name: refused as "'Time' is not a number"), are skipped.
    Lines after the last row that start no other block are a footer, and end it (a log's "Loop
    time of ..." was refused). Any other line that is not a row of the block is refused, naming it;
    a header that differs (another geometry's or query's block, an export of another time) is named
    as such.
    """
    text = [ln.strip() for ln in lines[:start] if ln.strip()]
    above, last = set(text), (text[-1] if text else None)
    rows = [i for i in range(start, len(lines)) if lines[i].strip()]
    # sized by the rows there are, not the lines: blank lines after a wide block asked for
    # (lines x width) floats, 44.7 GiB from a 420 kB file (a MemoryError traceback)
    data = np.empty((len(rows), width))
    line_of = np.empty(len(rows), dtype=np.int64)
    n, other = 0, None  # the first line of text since the last row that is not one of the header's
    for i in rows:
        parts = _fields(lines[i], delim)
        if len(parts) == width and all(is_float_cell(p) for p in parts) and other is None:
            data[n] = [cell_float(p) for p in parts]
            line_of[n] = i + 1
            n += 1
        elif any(is_float_cell(p) for p in parts) or (other is not None and lines[i].strip() != last):
            other = i if other is None else other
            break  # numbers that are no row of the block, or text after a header that differs
        elif lines[i].strip() == last and other is not None:
            raise InputFileError(f"{path}, line {other + 1}: another header ({lines[other].strip()[:60]!r}) over the same "
                                 f"labels: a second geometry, query or export in this file? Export one per file, or "
                                 f"their columns side by side.")
        elif lines[i].strip() not in above:
            other = i
    if other is not None:
        ln, parts = lines[other], _fields(lines[other], delim)
        if n and len(parts) != width and _find_block(lines[other:], delim) is None:
            return data[:n], line_of[:n]  # a footer after the data (LAMMPS' "Loop time of ..."): the block ended
        if len(parts) == width:
            bad = next(p for p in parts if not is_float_cell(p))
            raise InputFileError(f"{path}, line {other + 1}: {bad!r} is not a number.")
        again = " (another table follows it: export one geometry or query per file, or their columns side by side)"
        raise InputFileError(f"{path}, line {other + 1}: {len(parts)} values where the data block has {width}: "
                             f"{ln.strip()[:60]!r}{again if _find_block(lines[other + 1:], delim) else ''}.")
    return data[:n], line_of[:n]


def _in_time_order(data: np.ndarray, line_of: np.ndarray, col: int, read: list[int],
                   path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The rows without a repeat of the row before in the columns ``read`` (one sample written
    twice, where an export of a time range ends and the next begins), refused where the time (column
    ``col``) goes back: two exports in one file, or rows out of order (the repeats moved the crushing
    point; a restarted time was read as more travel, or "several specimens in one curve")."""
    keep = np.ones(len(data), dtype=bool)
    keep[1:] = np.any(data[1:, read] != data[:-1, read], axis=1)
    data, line_of = data[keep], line_of[keep]
    back = np.flatnonzero(np.diff(data[:, col]) < 0)
    if back.size:
        k = int(back[0])
        raise InputFileError(f"{path}, line {line_of[k + 1]}: the time goes back from {data[k, col]:g} (line {line_of[k]}) "
                             f"to {data[k + 1, col]:g}: two exports in one file (EDEM appends to a file of the same "
                             f"name), or rows out of order? Export each run once, into a file of its own.")
    return data, line_of


def _column_index(spec: int | str, labels: list[str], width: int, path: Path, role: str) -> int:
    listing = ", ".join(f"{i}: {lab!r}" if lab else str(i) for i, lab in enumerate(labels))
    if isinstance(spec, bool):
        spec = str(spec)
    if isinstance(spec, int) or (isinstance(spec, str) and spec.strip().lstrip("-").isdigit()):
        idx = int(spec)
        if not 0 <= idx < width:
            raise InputFileError(f"{path}: the {role} column index {idx} is outside 0..{width - 1} "
                                 f"(columns: {listing}).")
        return idx
    want = spec.strip().lower()
    # the label, or its name without the unit: "Time" is "Time (s)", not also "Time Step"
    exact = [i for i, lab in enumerate(labels)
             if want in (lab.lower(), split_name_unit(lab, suffix=False)[0].strip().lower())]
    hits = exact or [i for i, lab in enumerate(labels) if want and want in lab.lower()]
    if len(hits) == 1:
        return hits[0]
    if not hits:
        raise InputFileError(f"{path}: no column named {spec!r} for the {role}; columns: {listing}.")
    raise InputFileError(f"{path}: {spec!r} matches several columns for the {role} "
                         f"({', '.join(f'{i}: {labels[i]!r}' for i in hits)}); give more of the name or the index.")


def read_force_export(
    path: str | Path,
    *,
    columns: Mapping[str, int | str | None],
    units: Mapping[str, str] | None = None,
    platen_speed_m_s: float | None = None,
    delimiter: str | None = None,
    force_sign: str = "abs",
) -> ForceCurve:
    """Read one force-time or force-position export (EDEM Analyst text export and alike).

    Parameters
    ----------
    path : path
        The export; header lines of any kind are skipped, the data block is the numeric rows.
    columns : dict
        ``{"force": ..., "position": ..., "time": ...}``, each a header label (or a unique part
        of it) or a 0-based column index; ``position`` and ``time`` may be None, but one of them
        is needed. ``force`` is required.
    units : dict, optional
        ``{"force": "N", "position": "mm", "time": "s"}`` (defaults: N, m, s).
    platen_speed_m_s : float, optional
        Platen speed (m/s), to derive travel from time when there is no position column.
    delimiter : str, optional
        ``","``, ``";"``, ``"\\t"`` or ``" "`` (runs of spaces); detected when not given.
    force_sign : {"abs", "+", "-"}
        How to make the force compressive-positive: its magnitude (default, EDEM reports the platen
        force with the sign of its axis), as is, or negated.

    Returns
    -------
    ForceCurve

    Raises
    ------
    InputFileError
        No data block, a non-numeric value inside it (naming line and value), an unknown column or
        unit, no way to get the travel.
    """
    path = Path(path)
    units = dict(units or {})
    text, delimiter = _read_text_split(path, delimiter)  # a workbook's cells: a tab, whatever [engine] says
    lines = text.splitlines()
    if force_sign not in ("abs", "+", "-"):
        raise ConfigError(f"The 'force_sign' option of the external engine must be one of 'abs', '+', '-'. "
                          f"Got {force_sign!r} instead.")
    if delimiter is not None:
        delims = [None if delimiter.strip() == "" and delimiter != "\t" else delimiter]
    else:
        delims = list(_DELIMITERS)
    found = None
    for d in delims:
        block = _find_block(lines, d)
        if block and (found is None or block[1] > found[2]):
            found = (d, block[0], block[1])
    if found is None:
        raise InputFileError(f"{path}: no block of numeric rows found (expected at least 3 rows of "
                             f"2 or more numbers separated by {delimiter or 'a comma, semicolon, tab or spaces'!r}).")
    delim, start, width = found
    labels, units_row = _header(lines[:start], delim, width)
    data, line_of = _read_rows(lines, start, delim, width, path)
    spec = {k: columns.get(k) for k in ("force", "position", "time")}
    unknown = set(columns) - set(spec)
    if unknown:
        raise ConfigError(f"Unknown column role '{sorted(unknown)[0]}' for the force export; valid: force, position, time.")
    if spec["force"] in (None, ""):
        raise ConfigError("The external engine needs 'force_column' (label or 0-based index) to read force exports.")
    idx = {k: _column_index(v, labels, width, path, k) for k, v in spec.items() if v not in (None, "")}
    used = {k: _column_unit(k, i, labels, units_row, units.get(k), path) for k, i in idx.items()}
    cols = sorted(set(idx.values()))  # only the columns read: Yade's plot data is NaN where a variable was not yet added
    bad = np.argwhere(~np.isfinite(data[:, cols]))
    if bad.size:
        r, c = bad[0][0], cols[bad[0][1]]
        label = f" ({labels[c]!r})" if labels[c] else ""
        raise InputFileError(f"{path}, line {line_of[r]}, column {c}{label}: value {float(data[r, c])} is not finite.")
    time_s = None
    if "time" in idx:
        data, line_of = _in_time_order(data, line_of, idx["time"], cols, path)
        time_s = data[:, idx["time"]] * used["time"][1]
    force = data[:, idx["force"]] * used["force"][1]
    force = np.abs(force) if force_sign == "abs" else (-force if force_sign == "-" else force)
    if "position" in idx:
        pos = data[:, idx["position"]] * used["position"][1]
        travel = np.abs(pos - pos[0])
    elif time_s is not None:
        if platen_speed_m_s is None:
            raise ConfigError(f"{path}: no position column; travel from time needs the platen speed "
                              f"(loading.platen_speed).")
        v = check_number(platen_speed_m_s, "loading.platen_speed", "the external engine", lo=0, unit="m/s")
        travel = (time_s - time_s[0]) * v
    else:
        raise ConfigError(f"{path}: give 'position_column' or 'time_column' (with loading.platen_speed) "
                          f"to know the platen travel.")
    return ForceCurve(travel_m=travel, force_N=force, time_s=time_s, labels=tuple(labels), units={k: u for k, (u, _) in used.items()},
                      open_end=bool(line_of.size) and line_of[-1] == len(lines) and not text.endswith(("\n", "\r")))


#: A force export may start with the platen already touching at up to this fraction of the crushing
#: load (a recording from first contact): a Hertz-like toe, F ~ d^1.5, has then lost at most 0.01^(2/3),
#: under 5 %, of the crushing displacement. One that starts above it is refused.
LATE_START_FRACTION = 0.01


def result_from_curve(
    point: Mapping[str, Any],
    curve: ForceCurve,
    *,
    drop_fraction: float,
    contact_threshold_N: float = 0.05,
    source: str = "curve",
    run_id: str = "",
    allow_no_crush: bool = False,
) -> RunResult:
    """Responses of one force export via the shared crushing-point detector.

    Travel in the result is measured from first contact, as every engine reports it.

    Raises
    ------
    InputFileError
        When the curve has no crushing point, unless ``allow_no_crush`` (then status ``no-crush``).
    """
    cp = detect_crushing(curve.travel_m, curve.force_N, drop_fraction=drop_fraction,
                         contact_threshold_N=contact_threshold_N, source=source)
    x0 = curve.travel_m[cp.contact_index] if cp.contact_index >= 0 else curve.travel_m[0]
    diag = {"engine": "external", "source": source, "n_samples": int(curve.force_N.size)}
    common = dict(point=dict(point), travel_m=curve.travel_m - x0, force_top_N=curve.force_N,
                  force_bottom_N=np.full_like(curve.force_N, np.nan), diagnostics=diag)
    if not cp.found:
        msg = f"{source}, run {run_id}: no crushing point: {cp.reason}"
        if not allow_no_crush:
            raise InputFileError(msg + " (use --allow-no-crush to store it as no-crush).")
        return RunResult(status="no-crush", message=cp.reason, **common)
    if cp.contact_index == 0 and abs(float(curve.force_N[0])) > LATE_START_FRACTION * cp.load_N:
        # an export whose time range starts once the platen already presses (9.3 N of a 60 N curve):
        # the travel before its first row was lost, and 0.32 mm was stored for 0.45 mm
        raise InputFileError(f"{source}, run {run_id}: the force is already {abs(float(curve.force_N[0])):.4g} N at the "
                             f"file's first row, so first contact is before it and the crushing displacement cannot "
                             f"be counted from it; export the run from its start (before the platen touches the "
                             f"granule).")
    if curve.open_end and cp.drop_index == curve.force_N.size - 1:
        # a file copied or exported while it was written ends inside a number: "0.3005,2" for
        # 29.5 N read as the crushing drop, and the peak before it (half the real one) stored ok
        raise InputFileError(f"{source}, run {run_id}: the drop that would mark crushing is the file's last row, which "
                             f"has no line end: a file cut short (copied or exported while it was written)? Export "
                             f"it again, whole.")
    return RunResult(status="ok", crushing_displacement_m=cp.displacement_m, crushing_load_N=cp.load_N, **common)


def run_id_of_file(path: str | Path, run_ids: Sequence[str]) -> str:
    """The run id a force export belongs to: its file stem, or the longest run id in the stem."""
    stem = Path(path).stem
    if stem in run_ids:
        return stem
    hits = [r for r in run_ids if re.search(rf"(?<![0-9A-Za-z]){re.escape(r)}(?![0-9A-Za-z])", stem)]
    if not hits:
        raise InputFileError(f"{path}: the file name names no run of this design; name force exports "
                             f"after the run id (e.g. '{run_ids[0] if run_ids else 'screening-001'}.csv').")
    best = max(hits, key=len)
    others = [r for r in hits if r not in best]
    if others:  # 'screening-003_vs_screening-004.csv' was read as screening-003's curve
        raise InputFileError(f"{path}: the file name names runs {best} and {others[0]}; name each force export "
                             f"after one run id.")
    return best

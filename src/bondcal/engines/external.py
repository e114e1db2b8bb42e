"""The external engine: any simulator bondcal cannot drive (EDEM...), by file exchange.

bondcal plans the runs, the user runs them in their own program, bondcal reads the results back
and the study carries on. Three file formats, all plain text:

Design file (written by :func:`write_design`, ``bondcal export-design``)
    CSV, one row per run: ``run_id`` and one column per factor, named by its parameter key; the
    second row starts with ``unit`` and gives each column's unit. Values are in those units
    (default :data:`bondcal.core.units.DISPLAY_UNITS`: the bonded disk radius in mm as EDEM users type
    it, everything else SI)::

        run_id,bond.normal_stiffness_per_area,...,bond.radius
        unit,N/m^3,...,mm
        screening-001,9.6e+09,...,0.16

Results table (read by :func:`read_results_table`)
    A header row with a ``run_id`` (or ``run``) column and the responses ``crushing_displacement``
    and ``crushing_load`` (aliases: the paper's ``Y1``, ``Y2``; the SI names
    ``crushing_displacement_m``, ``crushing_load_N`` imply their unit). Units come from a ``unit``
    row under the header, a suffix in the header (``crushing_displacement (mm)`` or ``[mm]``) or the
    caller's ``units``, in that order; a response without a unit is an error, never a guess.
    Optional ``status`` (``ok``, ``no-crush``, ``unstable``, ``failed``; empty = ``ok``) and
    ``message`` columns. Factor columns, when present, are checked against the design.

Force export (read by :func:`read_force_export`), one file per run
    A text table as EDEM Analyst writes it (File > Export > Results Data): any number of header
    lines, then rows of numbers separated by a delimiter (``,``, ``;``, tab or spaces, detected
    unless given). The time, platen position and force columns are named by header label (a
    unique part of it is enough: ``"Force Z"``) or by 0-based index; their units are given by the
    caller. Without a position column, travel is time x platen speed. The run id is taken from the
    file name (``screening-003.csv``, ``screening-003_top_plate.txt``).

The shared :func:`bondcal.core.crushing.detect_crushing` turns a force export into responses, as for
the built-in engine and measured curves.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.crushing import detect_crushing
from ..core.errors import ConfigError, EngineError, InputFileError, check_number, suggest
from ..core.io import sniff_delimiter
from ..core.parameters import PARAMETERS
from ..core.results import RUN_STATUSES, RunResult, implausible_crushing
from ..core.units import DISPLAY_UNITS, si_factor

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

_HEADER_UNIT = re.compile(r"^(?P<name>.*?)\s*[\(\[](?P<unit>[^\)\]]*)[\)\]]\s*$")


# --------------------------------------------------------------------------- design file --------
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
                           delimiter: str = ",") -> Path:
    """Write an empty results table (run ids, response columns, units row) for the user to fill."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    du = display_unit("crushing_displacement", units)
    lu = display_unit("crushing_load", units)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, delimiter=delimiter, lineterminator="\n")
        w.writerow(["run_id", "crushing_displacement", "crushing_load", "status", "message"])
        w.writerow(["unit", du, lu, "", ""])
        for rid in run_ids:
            w.writerow([rid, "", "", "", ""])
    return path


# --------------------------------------------------------------------------- results table ------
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
    m = _HEADER_UNIT.match(cell.strip())
    if m:
        return m.group("name").strip(), m.group("unit").strip()
    return cell.strip(), None


def is_results_table(path: str | Path) -> bool:
    """True when the first non-empty line of ``path`` has a ``run_id`` or ``run`` column."""
    for line in _read_text(Path(path)).splitlines():
        if line.strip():
            cells = re.split(r"[,;\t]", line)
            return any(_split_header(c)[0].strip().strip('"').lower() in RUN_ID_COLUMNS for c in cells)
    return False


def _read_text(path: Path) -> str:
    """A results table or curve file as text (UTF-8, else Latin-1): a regular file of at most
    ``max_data_bytes`` (:func:`bondcal.limits.read_input`)."""
    from ..limits import read_input

    try:
        raw = read_input(path, "results file")
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such file.") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")


def read_results_table(
    path: str | Path,
    run_ids: Mapping[str, Mapping[str, Any]] | Sequence[str],
    *,
    units: Mapping[str, str] | None = None,
    delimiter: str | None = None,
    rel_tol: float = 1e-6,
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
    text = _read_text(path)
    delim = delimiter or _table_delimiter(text, path)
    rows = [r for r in csv.reader(text.splitlines(), delimiter=delim)]
    numbered = [(i + 1, [c.strip() for c in r]) for i, r in enumerate(rows) if any(c.strip() for c in r)]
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
    for line, row in body:
        rid, res = _table_row(cols, path, line, row, points, seen, rel_tol)
        results[rid] = res
    return results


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


def _table_columns(path: Path, header_line: int, header: list[str], run_col: int, row_units: list[str] | None,
                   units: Mapping[str, str] | None) -> _TableColumns:
    """The columns of a results table and their units (unit row, then header, then ``units``)."""
    names, header_units = zip(*(_split_header(c) for c in header))
    lower = [n.lower() for n in names]

    def unit_of(col: int, name: str, implied: str | None) -> str | None:
        for u in (row_units[col] if row_units else "", header_units[col] or ""):
            if u:
                return u
        if implied is not None:
            return implied
        return (units or {}).get(name)

    # response columns and their SI factors
    resp_cols: dict[str, tuple[int, float]] = {}
    factor_cols: dict[str, tuple[int, float]] = {}
    status_col = lower.index("status") if "status" in lower else None
    message_col = lower.index("message") if "message" in lower else None
    for col, name in enumerate(names):
        alias = RESPONSE_COLUMNS.get(name.lower())
        if alias:
            resp, implied = alias
            if resp in resp_cols:
                raise InputFileError(f"{path}, line {header_line}: two columns for {resp} ('{name}').")
            u = unit_of(col, resp, implied)
            if u is None:
                raise InputFileError(
                    f"{path}: column '{name}' has no unit; add a 'unit' row under the header, "
                    f"write '{name} ({DISPLAY_UNITS[resp]})', or use '{_RESPONSE_KEY[resp]}' for SI.")
            resp_cols[resp] = (col, si_factor(u, _RESPONSE_SI[resp], f"column '{name}' of {path}"))
        elif name in PARAMETERS and PARAMETERS[name].kind != "str":
            u = unit_of(col, name, None) or PARAMETERS[name].unit
            factor_cols[name] = (col, si_factor(u, PARAMETERS[name].unit, f"column '{name}' of {path}"))
    missing = [r for r in _RESPONSE_SI if r not in resp_cols]
    if missing:
        raise InputFileError(f"{path}, line {header_line}: no column for {' and '.join(missing)} "
                             f"(expected crushing_displacement and crushing_load, or Y1 and Y2).")
    return _TableColumns(list(header), run_col, status_col, message_col, resp_cols, factor_cols)


def _table_row(cols: _TableColumns, path: Path, line: int, row: list[str], points, seen: dict[str, int],
               rel_tol: float) -> tuple[str, RunResult]:
    """The run id and RunResult of one row (its factor values checked against the design)."""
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
                          diagnostics={"engine": "external", "source": str(path)})


def _number(raw: str, path: Path, line: int, rid: str, column: str) -> float:
    try:
        return float(raw)
    except ValueError:
        if raw.count(",") == 1 and "." not in raw:  # a decimal comma (";"-separated files from Excel)
            try:
                return float(raw.replace(",", "."))
            except ValueError:
                pass
        raise InputFileError(f"{path}, line {line}, run {rid}: {column} is not a number: {raw!r}.") from None


# --------------------------------------------------------------------------- force export -------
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
    """

    travel_m: np.ndarray
    force_N: np.ndarray
    time_s: np.ndarray | None
    labels: tuple[str, ...]


_DELIMITERS = (",", ";", "\t", None)  # None: runs of whitespace


def _fields(line: str, delim: str | None) -> list[str]:
    parts = line.split(delim) if delim else line.split()
    parts = [p.strip().strip('"') for p in parts]
    if delim != ",":  # decimal commas, as exports in some locales write them ("0,25;12,5")
        parts = [p.replace(",", ".") if _is_float(p.replace(",", ".")) and p.count(",") == 1 else p for p in parts]
    while parts and parts[-1] == "":  # trailing delimiter, as some exporters write
        parts.pop()
    return parts


def _numeric(parts: list[str]) -> bool:
    if len(parts) < 2:
        return False
    try:
        for p in parts:
            float(p)
    except ValueError:
        return False
    return True


def _find_block(lines: list[str], delim: str | None) -> tuple[int, int] | None:
    """First line where >= 3 consecutive numeric rows of the same width start (index, width)."""
    for i in range(len(lines)):
        parts = _fields(lines[i], delim)
        if not _numeric(parts):
            continue
        window = [ln for ln in lines[i:i + 4] if ln.strip()]
        if len(window) >= min(3, len(lines) - i) and all(
                _numeric(p) and len(p) == len(parts) for p in (_fields(w, delim) for w in window)):
            return i, len(parts)
    return None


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
    exact = [i for i, lab in enumerate(labels) if lab.lower() == want]
    hits = exact or [i for i, lab in enumerate(labels) if want and want in lab.lower()]
    if len(hits) == 1:
        return hits[0]
    if not hits:
        raise InputFileError(f"{path}: no column named {spec!r} for the {role}; columns: {listing}.")
    raise InputFileError(f"{path}: {spec!r} matches several columns for the {role} "
                         f"({', '.join(repr(labels[i]) for i in hits)}); give more of the name or the index.")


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
    text = _read_text(path)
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
    labels = [""] * width
    for ln in reversed(lines[:start]):
        if ln.strip():
            parts = _fields(ln, delim)
            if len(parts) == width:
                labels = parts
            break
    data = np.empty((len(lines) - start, width))
    n = 0
    for i in range(start, len(lines)):
        ln = lines[i]
        if not ln.strip():
            continue
        parts = _fields(ln, delim)
        if len(parts) != width:
            raise InputFileError(f"{path}, line {i + 1}: {len(parts)} values where the data block has {width}: {ln.strip()[:60]!r}.")
        try:
            data[n] = [float(p) for p in parts]
        except ValueError:
            bad = next(p for p in parts if not _is_float(p))
            raise InputFileError(f"{path}, line {i + 1}: {bad!r} is not a number.") from None
        n += 1
    data = data[:n]
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        r, c = bad[0]
        raise InputFileError(f"{path}: value {data[r, c]!r} in column {c} is not finite.")

    spec = {k: columns.get(k) for k in ("force", "position", "time")}
    unknown = set(columns) - set(spec)
    if unknown:
        raise ConfigError(f"Unknown column role '{sorted(unknown)[0]}' for the force export; valid: force, position, time.")
    if spec["force"] in (None, ""):
        raise ConfigError("The external engine needs 'force_column' (label or 0-based index) to read force exports.")
    idx = {k: _column_index(v, labels, width, path, k) for k, v in spec.items() if v not in (None, "")}
    fu = si_factor(units.get("force", "N"), "N", f"the force column of {path}")
    force = data[:, idx["force"]] * fu
    force = np.abs(force) if force_sign == "abs" else (-force if force_sign == "-" else force)
    time_s = None
    if "time" in idx:
        time_s = data[:, idx["time"]] * si_factor(units.get("time", "s"), "s", f"the time column of {path}")
    if "position" in idx:
        pos = data[:, idx["position"]] * si_factor(units.get("position", "m"), "m", f"the position column of {path}")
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
    return ForceCurve(travel_m=travel, force_N=force, time_s=time_s, labels=tuple(labels))


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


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
    return max(hits, key=len)


# --------------------------------------------------------------------------- the engine ---------
class ExternalEngine:
    """Engine whose runs happen outside bondcal (EDEM or any program), by file exchange.

    ``evaluate`` does not simulate: the runs of a stage are written with
    ``bondcal export-design`` and read back with ``bondcal import-results``; until then they are
    pending. The options say how to read the files back.

    Parameters
    ----------
    label : str
        Name of the simulator ("EDEM 2022.1"), part of the settings key: results of different
        simulators are kept apart.
    units : dict
        Factor key (or ``crushing_displacement``/``crushing_load``) -> unit in the design and
        results files; defaults :data:`bondcal.core.units.DISPLAY_UNITS`.
    delimiter : str
        Delimiter of written designs (``,``) and of read files (detected when not given).
    time_column, position_column, force_column : int or str
        Force-export columns, by header label (or a unique part of it) or 0-based index.
    time_unit, position_unit, force_unit : str
        Their units.
    force_sign : {"abs", "+", "-"}
        See :func:`read_force_export`.
    contact_threshold_N : float
        Force that defines first contact in force exports (N).
    """

    name = "external"
    version = "1"
    OPTIONS = ("label", "units", "delimiter", "time_column", "position_column", "force_column", "time_unit",
               "position_unit", "force_unit", "force_sign", "contact_threshold_N")
    #: The pipeline checks this: an engine that does not simulate leaves runs pending.
    simulates = False

    def __init__(self, *, label: str = "external", units: Mapping[str, str] | None = None,
                 delimiter: str | None = None, time_column: int | str | None = None,
                 position_column: int | str | None = None, force_column: int | str | None = None,
                 time_unit: str = "s", position_unit: str = "m", force_unit: str = "N",
                 force_sign: str = "abs", contact_threshold_N: float = 0.05,
                 workers: int | None = None, progress: bool = False):
        self.label = str(label)
        self.units = dict(units or {})
        for key, u in self.units.items():
            si = _RESPONSE_SI.get(key) or (PARAMETERS[key].unit if key in PARAMETERS else None)
            if si is None:
                raise ConfigError(f"Unknown key '{key}' in the external engine's units.{suggest(key, [*PARAMETERS, *_RESPONSE_SI])}")
            si_factor(u, si, f"'{key}' in the external engine's units")
        self.delimiter = delimiter
        self.columns = {"time": time_column, "position": position_column, "force": force_column}
        self.column_units = {"time": time_unit, "position": position_unit, "force": force_unit}
        for role, si in (("time", "s"), ("position", "m"), ("force", "N")):
            si_factor(self.column_units[role], si, f"the external engine's {role}_unit")
        if force_sign not in ("abs", "+", "-"):
            raise ConfigError(f"The 'force_sign' parameter of the external engine must be one of 'abs', '+', '-'. "
                              f"Got {force_sign!r} instead.")
        self.force_sign = force_sign
        self.contact_threshold_N = float(check_number(contact_threshold_N, "contact_threshold_N",
                                                      "the external engine", lo=0, unit="N"))

    def settings_key(self, model: dict[str, Any]) -> dict[str, Any]:
        """Engine name and the simulator label (how files are read does not change the physics)."""
        return {"engine": self.name, "label": self.label}

    def evaluate(self, model: dict[str, Any], points: list[dict[str, Any]]) -> list[RunResult]:
        """Refuse: external runs are exported and imported, never simulated here."""
        raise EngineError(
            f"The external engine does not run simulations; {len(points)} run(s) are pending: write them with "
            f"'bondcal export-design DIR --stage STAGE', run them in {self.label}, and read the results "
            f"back with 'bondcal import-results DIR FILES...'.")

    def read_files(self, files: Sequence[str | Path], points: Mapping[str, Mapping[str, Any]], model: Mapping[str, Any],
                   *, allow_no_crush: bool = False) -> dict[str, RunResult]:
        """Read results tables and force exports for the given runs; all files or nothing.

        Parameters
        ----------
        files : sequence of path
            Results tables (recognised by their ``run_id`` column) and force exports (one per run,
            named after the run id).
        points : dict run id -> point
            The runs that may be imported.
        model : dict
            The base model: ``loading.platen_speed`` and ``loading.drop_fraction`` are used for
            force exports.

        Returns
        -------
        dict
            Run id -> RunResult.

        Raises
        ------
        InputFileError
            Any problem in any file, or a run given twice across files.
        """
        out: dict[str, RunResult] = {}
        origin: dict[str, str] = {}
        ids = list(points)
        for f in files:
            f = Path(f)
            if is_results_table(f):
                got = read_results_table(f, points, units=self.units, delimiter=self.delimiter)
            else:
                rid = run_id_of_file(f, ids)
                params = {**model, **points[rid]}  # a factor may be the platen speed itself
                curve = read_force_export(f, columns=self.columns, units=self.column_units,
                                          platen_speed_m_s=float(params.get("loading.platen_speed", 0.0)) or None,
                                          delimiter=self.delimiter, force_sign=self.force_sign)
                got = {rid: result_from_curve(points[rid], curve,
                                              drop_fraction=float(params.get("loading.drop_fraction", 0.3)),
                                              contact_threshold_N=self.contact_threshold_N, source=str(f),
                                              run_id=rid, allow_no_crush=allow_no_crush)}
            for rid, res in got.items():
                if rid in out:
                    raise InputFileError(f"{f}: run {rid} is also in {origin[rid]}; give each run once.")
                why = implausible_crushing(res.crushing_displacement_m, res.crushing_load_N,
                                           {**model, **points[rid]}) if res.status == "ok" else None
                if why:  # 1e308 N, or mm read as m: refused at the edge, never stored
                    raise InputFileError(f"{f}: run {rid}: {why}")
                res.diagnostics.setdefault("engine_version", self.label)
                out[rid] = res
                origin[rid] = str(f)
        return out

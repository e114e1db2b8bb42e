"""Column names and units of tester exports: what a header cell says, in several languages.

Names are folded (NFKC, lower case, punctuation as spaces) and matched against keyword lists in
English, German (testXpert) and Japanese (Trapezium); the most specific keyword decides. Units
come from the name (``Load (kN)``, ``force_N``) or from a units row (``(mm)``, ``[N]``, ``kN``).
"""

from __future__ import annotations

import math
import re
import unicodedata
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

#: Length units to metres (keys lower case; the micro sign U+00B5 and the Greek mu U+03BC are
#: both ``um``). Left out on purpose: ``mil`` (a thousandth of an inch in the US, 10 km in
#: Scandinavia) and ``nm`` (nanometre, or newton metre).
LENGTH_UNITS = {"m": 1.0, "dm": 0.1, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "μm": 1e-6,
                "micron": 1e-6, "microns": 1e-6, "in": 0.0254, "inch": 0.0254,
                "inches": 0.0254}
#: The length units as messages list them.
LENGTH_UNIT_NAMES = "m, dm, cm, mm, um (µm, micron), in (inch)"
#: Force units to newtons (keys lower case). A force written in a mass unit is that mass's
#: weight (texture analysers write gram-force as ``g``, US exports pound-force as ``lb``).
#: ``daN`` (decanewton, 10 N) is what many European testers (ZwickRoell, older Instron) write;
#: ``cN`` (centinewton) is common on fibre and yarn testers; ``kp`` (kilopond) is the old German
#: name of the kilogram-force. Left out: ``dN`` (a decinewton, which no tester writes: more likely
#: a ``daN`` mistyped, so it stays unknown and the message names ``daN``).
FORCE_UNITS = {"n": 1.0, "dan": 10.0, "kn": 1e3, "cn": 1e-2, "mn": 1e-3, "lbf": 4.4482216152605,
               "lb": 4.4482216152605, "lbs": 4.4482216152605, "kip": 4448.2216152605, "kips": 4448.2216152605,
               "ozf": 0.27801385095378125, "kgf": 9.80665, "kg": 9.80665, "kp": 9.80665, "gf": 9.80665e-3,
               "g": 9.80665e-3}
#: The force units as messages list them.
FORCE_UNIT_NAMES = "N, daN, kN, cN, mN, lbf (lb), kgf (kg, kp), gf (g), ozf, kip"
#: Strain units to a fraction of the specimen's initial height (engineering strain: the travel
#: over that height), for a file whose only travel channel is a strain (``Strain (%)``).
STRAIN_UNITS = {"%": 1e-2, "mm/mm": 1.0, "m/m": 1.0}
#: The strain units as messages list them.
STRAIN_UNIT_NAMES = "%, mm/mm, m/m"
#: Time units to seconds (keys lower case), as testers and texture analysers spell them:
#: ``Time (msec)``, ``Time (mins)``, ``Zeit [h]``.
TIME_UNITS = {"s": 1.0, "sec": 1.0, "secs": 1.0, "second": 1.0, "seconds": 1.0,
              "ms": 1e-3, "msec": 1e-3, "msecs": 1e-3, "millisecond": 1e-3, "milliseconds": 1e-3,
              "min": 60.0, "mins": 60.0, "minute": 60.0, "minutes": 60.0,
              "h": 3600.0, "hr": 3600.0, "hrs": 3600.0, "hour": 3600.0, "hours": 3600.0, "秒": 1.0}
#: The time units as messages list them.
TIME_UNIT_NAMES = "s (sec, second), ms (msec, millisecond), min (mins, minute), h (hr, hour), 秒"
_OTHER_UNITS = {"%", "-", "1", "mpa", "pa", "kpa", "n/mm2", "n/mm²", "mm/mm", "mm/s", "mm/min",
                "j", "nmm", "n mm", "°c", "hz", "v", "mv", "kn/mm", "n/mm"}



def _fold(text: str) -> str:
    """Lower-case, NFKC-normalised, punctuation and underscores as spaces (keeps CJK characters):
    ``force_top`` is the words ``force top``."""
    text = unicodedata.normalize("NFKC", text).lower()
    return " ".join(re.sub(r"[^\w%µμ]+|_", " ", text).split())


# (keyword, rank): a name takes the rank of its longest keyword and the lowest rank wins
# (Standardweg over Traversenweg, Axial Displacement over Crosshead travel, strain last);
# German compound parts and CJK words match inside words.
_DISPLACEMENT_WORDS = [
    ("displacement", 0), ("extension", 0), ("standard travel", 0), ("deformation", 0),
    ("deflection", 0), ("stroke", 0), ("travel", 0), ("distance", 0),  # texture analysers
    ("standardweg", 0), ("verformung", 0), ("verschiebung", 0), ("変位", 0), ("ストローク", 0), ("変形", 0),
    ("crosshead", 1), ("position", 1), ("traversenweg", 1), ("weg", 1), ("移動量", 1),
    ("disp", 1), ("deform", 1),  # abbreviated (MTI's "Load, Disp", Matest's "Deform."): the full words win
    ("strain", 2), ("dehnung", 2), ("elongation", 2), ("längenänderung", 2), ("ひずみ", 2),
    ("stauchung", 2), ("compression", 2),  # a travel in mm, a strain in %
]
#: The names of a strain channel (a travel over the specimen's height when its unit is %).
_STRAIN_WORDS = [(w, 0) for w, r in _DISPLACEMENT_WORDS if r == 2]
_FORCE_WORDS = [
    ("force", 0), ("load", 0), ("standard force", 0), ("kraft", 0), ("試験力", 0), ("荷重", 0),
    ("力", 1), ("force bottom", 1),  # bondcal simulate --curve: the top platen's force is the load
]
_TIME_WORDS = [("time", 0), ("zeit", 0), ("時間", 0), ("elapsed", 1)]
_SPECIMEN_WORDS = [("specimen", 0), ("sample", 0), ("probe", 0), ("試験片", 0), ("試料", 0),
                   ("repeat", 1)]
_COMPOUND_PARTS = ("kraft", "weg", "dehnung", "zeit")  # German compounds: Prüfzeit, Standardkraft
_NOT_FORCE = ("stress", "spannung", "応力", "rate", "geschwindigkeit", "speed", "energy", "energie")
_NOT_DISPLACEMENT = ("rate", "geschwindigkeit", "speed", "velocity", "time", "zeit")


def _rank(folded: str, words: Sequence[tuple[str, int]], exclude: Iterable[str] = ()) -> int | None:
    """Rank of the most specific (longest) keyword in a folded name, or None."""
    if any(x in folded for x in exclude):
        return None
    tokens = folded.split()
    best: tuple[int, int] | None = None  # (length, rank)
    for word, rank in words:
        if not word.isascii() or word in _COMPOUND_PARTS:
            hit = word in folded
        else:
            hit = word in tokens or (" " in word and word in folded)
        if hit and (best is None or len(word) > best[0]):
            best = (len(word), rank)
    return None if best is None else best[1]


#: A unit in brackets ends the name, or comes before the ``.1``, ``.2`` that pandas appends to
#: repeated names (side-by-side specimens read with pandas and written back: ``Force (g).1``).
_UNIT_IN_NAME = re.compile(r"^(?P<name>.*?)\s*[\(\[]\s*(?P<unit>[^\)\]]*?)\s*[\)\]](\.\d+)?\s*$")
_UNIT_SUFFIX = re.compile(r"^(?P<name>.*?)[_ ](?P<unit>mm|m|um|µm|μm|cm|in|kn|dan|n|mn|lbf|kgf|s|sec|ms|msec|min|mins|h)$",
                          re.IGNORECASE)


def split_name_unit(cell: str, *, suffix: bool = True) -> tuple[str, str | None]:
    """Split ``"Load (kN)"``, ``"Kraft [N]"`` or ``"force_N"`` into name and unit.

    Parameters
    ----------
    cell : str
        A header cell.
    suffix : bool
        Also take a unit written as a suffix (``force_N``, ``travel mm``); False where such names
        are names (a results table's ``crushing_load_N``).
    """
    cell = cell.strip()
    m = _UNIT_IN_NAME.match(cell)
    if m and m.group("name"):
        return m.group("name").strip(), m.group("unit").strip()
    m = _UNIT_SUFFIX.match(cell) if suffix else None
    if m and m.group("name"):
        return m.group("name").strip(), m.group("unit")
    return cell, None


def _unit_token(cell: str) -> str | None:
    """The unit written in a units-row cell (``"(mm)"``, ``"[N]"``, ``"kN"``), else None."""
    c = cell.strip()
    if not c:
        return None
    m = re.fullmatch(r"[\(\[]\s*([^\)\]]*?)\s*[\)\]]", c)
    if m:
        return m.group(1)
    k = unicodedata.normalize("NFKC", c).lower()
    if k in LENGTH_UNITS or k in FORCE_UNITS or k in TIME_UNITS or k in _OTHER_UNITS:
        return c
    return None


def _scale(unit: str | None, table: dict[str, float]) -> float | None:
    if unit is None:
        return None
    k = unicodedata.normalize("NFKC", unit).strip().lower().replace(" ", "")
    k = k.replace("µ", "u").replace("μ", "u")  # the micro sign (NFKC makes it a Greek mu) and the mu
    return table.get(k)



@dataclass
class _Column:
    index: int          # 0-based position in the row
    name: str           # as written (without the unit)
    unit: str | None    # as written


def _row_columns(row: list[str], units: list[str] | None) -> list[_Column]:
    cols = []
    for j, cell in enumerate(row):
        if not cell.strip():
            continue
        name, unit = split_name_unit(cell)
        if units is not None and j < len(units) and units[j].strip():
            unit = _unit_token(units[j]) or units[j].strip()  # unknown ones are reported later
        cols.append(_Column(j, name, unit))
    return cols


def _select(cols: list[_Column], selector: str | None, words, exclude=(),
            check_unit=None) -> list[_Column]:
    """Columns that play ``role``: the one named by ``selector``, else the best-ranked names."""
    if selector is not None:
        s = _fold(selector)
        return [c for c in cols if _fold(c.name) == s or _fold(row_cell_text(c)) == s]
    ranked = []
    for c in cols:
        r = _rank(_fold(c.name), words, exclude)
        if r is None:
            continue
        if check_unit is not None and not check_unit(c):
            continue
        ranked.append((r, c))
    if not ranked:
        return []
    best = min(r for r, _ in ranked)
    return [c for r, c in ranked if r == best]


def row_cell_text(c: _Column) -> str:
    return c.name if c.unit is None else f"{c.name} ({c.unit})"


def _length_or_unknown(c: _Column) -> bool:
    """A strain channel counts as travel only when its unit is a length (not %)."""
    if _rank(_fold(c.name), [(w, r) for w, r in _DISPLACEMENT_WORDS if r == 2]) is None:
        return True
    return _scale(c.unit, LENGTH_UNITS) is not None




_LENGTH = re.compile(r"^\s*(?P<value>[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|[-+]?(inf|nan))\s*"
                     r"(?P<unit>[^\W\d_]+)\s*$", re.IGNORECASE)

#: How a specimen height is written on the command line (``--specimen-height``).
LENGTH_FORMS = "3.98mm, 0.00398m or 0.157in"


def length_m(text: str) -> float:
    """The length ``text`` (a number and a length unit: ``3.98mm``, ``3.98 mm``, ``0.00398m``) in
    metres, finite and > 0; a number without its unit is refused.

    Raises
    ------
    ValueError
        The text is not such a length, or names an unknown unit (one line saying which).
    """
    m = _LENGTH.match(str(text))
    if m is None:
        raise ValueError(f"{text!r} is not a length with its unit; write it as {LENGTH_FORMS}.")
    scale = _scale(m.group("unit"), LENGTH_UNITS)
    if scale is None:
        raise ValueError(f"{text!r}: unknown unit '{m.group('unit')}' (known: {LENGTH_UNIT_NAMES}); write it as "
                         f"{LENGTH_FORMS}.")
    v = float(m.group("value")) * scale
    if not 0 < v < math.inf:
        raise ValueError(f"{text!r} is {v:g} m: a specimen height must be finite and > 0.")
    return v


_SPEED = re.compile(r"^\s*(?P<value>[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|[-+]?(inf|nan))\s*"
                    r"(?P<length>[^\W\d_]+)\s*/\s*(?P<time>[^\W\d_]+)\s*$", re.IGNORECASE)

#: How a crosshead speed is written on the command line (``--crosshead-speed``).
SPEED_FORMS = "0.05mm/s, 3mm/min or 5e-5m/s"


def speed_m_per_s(text: str) -> float:
    """The crosshead speed ``text`` (a number, a length unit, ``/``, a time unit: ``0.05mm/s``,
    ``3 mm/min``, ``5e-5m/s``, ``0.002in/s``) in m/s; a number without its unit is refused (mm/s
    and mm/min differ 60-fold, and both are common).

    Raises
    ------
    ValueError
        The text is not such a speed, or names an unknown unit (one line saying which).
    """
    m = _SPEED.match(str(text))
    if m is None:
        raise ValueError(f"{text!r} is not a speed with its unit; write it as {SPEED_FORMS}.")
    length, time = _scale(m.group("length"), LENGTH_UNITS), _scale(m.group("time"), TIME_UNITS)
    if length is None or time is None:
        bad = m.group("length") if length is None else m.group("time")
        known = LENGTH_UNIT_NAMES if length is None else TIME_UNIT_NAMES
        raise ValueError(f"{text!r}: unknown unit '{bad}' (known: {known}); write it as {SPEED_FORMS}.")
    v = float(m.group("value")) * length / time
    if not 0 < v < math.inf:
        raise ValueError(f"{text!r} is {v:g} m/s: a crosshead speed must be finite and > 0.")
    return v

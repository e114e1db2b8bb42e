"""Units people type, converted to the SI units bondcal computes in.

Files that leave or enter bondcal for another program (``export-design``, ``import-results``,
force exports) may carry values in the units their users think in — the paper gives the bonded
disk radius X5 in mm and the crushing displacement Y1 in mm. Inside bondcal every value is SI, as
:mod:`bondcal.core.parameters` lists it. This module holds the one table of accepted units.
"""

from __future__ import annotations

from .errors import InputFileError

#: SI unit -> {accepted spelling: factor to SI}. Spellings are matched case-sensitively
#: ("mN" is not "MN"); "u" stands for micro as well as "µ".
UNITS: dict[str, dict[str, float]] = {
    "m": {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6},
    "N": {"N": 1.0, "mN": 1e-3, "kN": 1e3},
    "s": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6},
    "Pa": {"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "GPa": 1e9, "N/m^2": 1.0, "N/mm^2": 1e6},
    "N/m^3": {"N/m^3": 1.0, "N/m3": 1.0, "N/mm^3": 1e9, "N/mm3": 1e9, "GN/m^3": 1e9, "MN/m^3": 1e6},
    "m/s": {"m/s": 1.0, "mm/s": 1e-3},
    "kg/m^3": {"kg/m^3": 1.0, "kg/m3": 1.0, "g/cm^3": 1e3, "g/cm3": 1e3},
    "": {"": 1.0, "-": 1.0, "1": 1.0},
    "-": {"": 1.0, "-": 1.0},
}

#: Units bondcal writes by default for values meant for people and other programs (all others SI).
#: The bonded disk radius is in mm as the paper's X5; responses as the paper's Y1 (mm) and Y2 (N).
DISPLAY_UNITS: dict[str, str] = {
    "bond.radius": "mm",
    "crushing_displacement": "mm",
    "crushing_load": "N",
}


def si_factor(unit: str, si_unit: str, where: str) -> float:
    """Factor that converts a value in ``unit`` to ``si_unit``.

    Parameters
    ----------
    unit : str
        The unit as written ("mm", "kN"...); surrounding spaces are ignored.
    si_unit : str
        The SI unit of the quantity ("m", "N", "Pa"...), as in :mod:`bondcal.core.parameters`.
    where : str
        What the unit belongs to, for the message ("column 'bond.radius' of design.csv").

    Raises
    ------
    InputFileError
        When ``unit`` is not a known spelling of a unit of the same quantity.
    """
    table = UNITS.get(si_unit, {si_unit: 1.0})
    u = unit.strip()
    if u not in table:
        valid = ", ".join(repr(k) if k == "" else k for k in table)
        raise InputFileError(f"Unknown unit {unit!r} for {where}; valid units for {si_unit or 'a ratio'}: {valid}.")
    return table[u]

"""User-facing errors.

Every error a user can fix (bad file, bad config key, impossible range, unstable run...) is a
:class:`BondcalError`. The CLI prints its message on one line and exits with status 2; nothing
else is caught there, so a genuine bug still shows its traceback.

Messages follow one template, generated from the constraint so that the text cannot drift from
the check (scikit-learn's convention)::

    The 'bond.radius' parameter of simulate must be a float in the range (0, inf) m. Got -0.2 instead.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable


class BondcalError(Exception):
    """An error caused by user input; its message is complete and fits on one line."""


class InputFileError(BondcalError):
    """A data file (curves, packing, results, model) that cannot be used."""


class ConfigError(BondcalError):
    """A configuration key or value that cannot be used."""


class EngineError(BondcalError):
    """An engine that cannot run (missing program, bad template...)."""


def shell_word(path) -> str:
    """``path`` as one word of a command line a message suggests (``bondcal run 'my study/study.toml'``):
    quoted where the shell would split or expand it (a study folder with a space made the suggested
    command two words), as it is otherwise."""
    import shlex

    return shlex.quote(str(path))


def suggest(name: str, valid: Iterable[str]) -> str:
    """Return ``" Did you mean 'x'?"`` for the closest valid name, or ``""``."""
    match = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.6)
    return f" Did you mean '{match[0]}'?" if match else ""


def unknown_key(name: str, valid: Iterable[str], where: str) -> ConfigError:
    """Error for an unknown key, with the nearest valid name and the list of valid ones (the name
    as Python writes it: a line break or a terminal's escape sequence in a key is shown, not sent)."""
    valid = sorted(valid)
    return ConfigError(
        f"Unknown key {str(name)!r} in {where}.{suggest(str(name), valid)} Valid keys: {', '.join(valid)}."
    )


def _fmt_interval(lo: float, hi: float, lo_closed: bool, hi_closed: bool) -> str:
    def f(v: float) -> str:
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:g}"

    return f"{'[' if lo_closed else '('}{f(lo)}, {f(hi)}{']' if hi_closed else ')'}"


def check_number(
    value,
    name: str,
    owner: str,
    *,
    lo: float = -math.inf,
    hi: float = math.inf,
    lo_closed: bool = False,
    hi_closed: bool = False,
    unit: str = "",
    integer: bool = False,
) -> float | int:
    """Validate a scalar against an interval and return it as float (or int).

    Only numbers are accepted: a string (``"3"``) or a bool is refused, whatever it spells.

    Raises
    ------
    ConfigError
        With the template message naming ``name``, ``owner``, the interval, its unit and the value.
    """
    kind = "an int" if integer else "a float"
    interval = _fmt_interval(lo, hi, lo_closed, hi_closed)
    msg = (
        f"The '{name}' parameter of {owner} must be {kind} in the range {interval}"
        f"{' ' + unit if unit else ''}. Got {value!r} instead."
    )
    if isinstance(value, bool):
        raise ConfigError(msg)
    if isinstance(value, (str, bytes)):  # "3" in a TOML file is text: never coerced (it hides a typo)
        raise ConfigError(f"{msg[:-1]} (text; write the number without quotes).")
    try:
        if integer:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError
            v = int(value)
        else:
            v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(msg) from None
    if math.isnan(v):
        raise ConfigError(msg)
    ok_lo = v >= lo if lo_closed else v > lo
    ok_hi = v <= hi if hi_closed else v < hi
    if not (ok_lo and ok_hi):
        if lo == 0 and hi == 1 and 1 <= v <= 100:  # a fraction written as a percentage
            raise ConfigError(f"{msg[:-1]} (a fraction: 0.01 is 1 %).")
        raise ConfigError(msg)
    return v

"""The inference results in words: factor labels, units and values as the posterior's sentences,
the out-of-reach line (:mod:`.reach`) and the corner plot (:mod:`.plots`) write them, and the
posterior's sentences (:mod:`.posterior`).

String functions only; they compute nothing.
"""

from __future__ import annotations

from collections.abc import Mapping

from bondcal.columns import split_series_column
from bondcal.core.features import FEATURES
from bondcal.core.parameters import PAPER_FACTORS, PARAMETERS, RESPONSES


def factor_label(key: str, symbols: Mapping[str, str] | None) -> str:
    """Short label of a factor: ``symbols[key]`` when given, else the paper's symbol (X1..X5) of
    its key, else the key."""
    if symbols and key in symbols:
        return symbols[key]
    inv = {v: k for k, v in PAPER_FACTORS.items()}
    return inv.get(key, key)


def factor_unit(key: str, units: Mapping[str, str] | None) -> str:
    """SI unit of a factor: ``units[key]`` when given, else that of the parameter, else ""."""
    if units and key in units:
        return units[key]
    p = PARAMETERS.get(key)
    return p.unit if p is not None else ""


def unit_of(name: str, units: Mapping[str, str] | None) -> str:
    """SI unit of a response, a curve feature (either also as a series' column) or a factor:
    ``units[name]`` when given, else that of the response or feature, else :func:`factor_unit`."""
    if units and name in units:
        return units[name]
    base = split_series_column(name)[1]  # a series' column ("small:crushing_load_N") has its feature's unit
    if base in RESPONSES:
        return RESPONSES[base]
    feature = next((f for f in FEATURES if f.name == base), None)
    if feature is not None:
        return feature.unit
    return factor_unit(name, None)


def format_value(v: float, unit: str, digits: int) -> str:
    """A value with its unit and ``digits`` significant digits; lengths (``unit`` "m") below 1 cm
    in mm."""
    if unit == "m" and abs(v) < 1e-2:
        return f"{v * 1e3:.{digits}g} mm"
    return f"{v:.{digits}g} {unit}".rstrip()


# -- the posterior's sentences -----------------------------------------------------------------
def factor_sentence(name: str, status: str, lo: str, hi: str, width: float, partner: str) -> str:
    """One sentence on a factor's posterior.

    Parameters
    ----------
    name : str
        The factor as the sentence names it (label and key).
    status : str
        ``"pinned down"``, ``"weakly constrained"`` or ``"not identified"``.
    lo, hi : str
        The 95 % interval's ends, formatted with their unit.
    width : float
        The interval's width as a fraction of the coded box.
    partner : str
        The trade-off clause (:func:`partner_clause`), or "".
    """
    if status == "pinned down":
        return f"{name} is pinned down by the test: 95 % interval {lo} to {hi}, {100 * width:.0f} % of the box{partner}."
    if status == "weakly constrained":
        return f"{name} is only weakly constrained: 95 % interval {lo} to {hi}, {100 * width:.0f} % of the box{partner}."
    return (f"{name} is not identified by the test: its 95 % interval {lo} to {hi} covers "
            f"{100 * width:.0f} % of the box, so the calibrated value is one of many that fit{partner}.")


def partner_clause(label: str, corr: float) -> str:
    """The clause on the factor another one trades off with (correlation ``corr``, coded)."""
    return (f"; it trades off with {label} (correlation {corr:+.2f}), "
            "so the test constrains the pair more than either alone")


def direction_label(big, labels: list[str]) -> str:
    """An eigen-direction in words: ``big`` is ``(|c|, j, c)`` per large component, sorted;
    ``labels[j]`` the factor's label."""
    return " ".join(f"{'+' if c > 0 else '-'}{abs(c):.2f} {labels[j]}" for _, j, c in big).lstrip("+")


def posterior_text(factors, sentences: Mapping[str, str], directions) -> str:
    """One line per factor (the sentences), then the unidentified directions."""
    lines = [sentences[k] for k in factors]
    for dct in directions:
        if dct["unidentified"]:
            lines.append(f"Not identified by the test: the direction {dct['label']} "
                         f"(posterior s.d. {100 * dct['sd_ratio']:.0f} % of the prior's).")
    return "\n".join(lines)

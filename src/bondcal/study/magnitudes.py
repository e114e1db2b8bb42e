"""Unit slips: responses orders of magnitude from everything a study knows.

A load in kN written as N (0.058 for 58 N), or a displacement in m written as mm, is a positive
number within the plausibility bound of :func:`bondcal.core.results.implausible_crushing` (1e7 N):
nothing else stops it before the screening's ANOVA fits it. The values of one column (a file's,
or a stage's runs) are compared with the runs' target (``[target]`` values, else the targets
stage's; a series' own) and with the median of the runs already stored ``ok`` (of the same series;
the column's own runs left out): a column whose median is :data:`MAGNITUDE_FACTOR` times or more
from both (from the one there is) is a slip, and so is a single value that far from its own
column's median too. ``import-results`` checks each file (:mod:`bondcal.commands.import_results`)
and a study checks the runs of an engine whose program writes the numbers
(``CHECK_MAGNITUDES``: the command engine) before a stage uses them (:func:`check_stage`); both
say what was wrong the same way (:func:`slip`).
"""

from __future__ import annotations

import math
import statistics
from typing import TYPE_CHECKING

from ..core.errors import BondcalError, EngineError

if TYPE_CHECKING:
    from .config import StudyConfig
    from .store import Store

#: A column (or a value) this many times from the target and from the stored runs is a unit slip.
MAGNITUDE_FACTOR = 100.0

#: Response -> (its name in messages, its SI unit).
WHAT = {"crushing_displacement_m": ("crushing displacement", "m"), "crushing_load_N": ("crushing load", "N")}


def slip(config: "StudyConfig", label: str, key: str, vals: list[tuple[str, float]], unit: str | None,
         stored: dict, column: str) -> str | None:
    """Why the values of one column are a unit slip, or None.

    Parameters
    ----------
    label : str
        The stage (run label, ``screening@small``) of the runs.
    key : str
        The response (a key of :data:`WHAT`).
    vals : list of (run id, value)
        The column's ``ok`` values, SI.
    unit : str or None
        The unit the values were written in (for the likely slip: ``values in kN written as N?``).
    stored : dict
        :func:`stored_values`.
    column : str
        The column in the message.
    """
    refs = _references(config, label, key, stored)
    if not refs or not vals:
        return None
    med = statistics.median(v for _, v in vals)
    why = _far(med, refs, key, unit)
    if why:
        return f"column {column}: the median of its {len(vals)} value(s) is {why}"
    for rid, v in vals:
        why = _far(v, [*refs, ("this column's median", med)], key, unit)
        if why:
            return f"run {rid}: {column} {why}"
    return None


def check_stage(config: "StudyConfig", store: "Store", label: str, engine_name: str) -> None:
    """Raise an EngineError when the ``ok`` runs of ``label`` hold a slipped column (see the
    module docstring); the runs stay stored. The message names the stage, the column, a run and
    its value, and the two ways on."""
    runs = store.runs(label)
    ok = runs[runs["status"] == "ok"]
    stored = stored_values(store, set(runs["run_id"]))
    for key, (_, si) in WHAT.items():
        vals = [(str(r), float(v)) for r, v in zip(ok["run_id"], ok[key])]
        why = slip(config, label, key, vals, si, stored, key)
        if why:
            if why.startswith("column"):  # the median: name the run nearest it
                med = statistics.median(v for _, v in vals)
                rid, v = min(vals, key=lambda rv: abs(math.log(rv[1] / med)))
                why += f"; e.g. run {rid} wrote {key} = {v:.4g}"
            raise EngineError(f"{config.path}: stage '{label}': the {engine_name} engine's {why}. The runs are stored. "
                              f"If the program writes other units, fix it and change [engine] label (its runs are "
                              f"then simulated again); if the values are right, run again with --no-magnitude-check.")


def stored_values(store: "Store", leave_out: set[str]) -> dict[str | None, dict[str, list[float]]]:
    """Series (None without) -> response -> the values of its runs stored ``ok``, every stage's
    (not those of ``leave_out``, run ids)."""
    from .series import split_label

    out: dict[str | None, dict[str, list[float]]] = {}
    for label in store.stages():
        df = store.runs(label)
        ok = df[(df["status"] == "ok") & ~df["run_id"].isin(leave_out)]
        for k in WHAT:
            out.setdefault(split_label(label)[1], {}).setdefault(k, []).extend(float(v) for v in ok[k])
    return out


def _references(config: "StudyConfig", label: str, key: str, stored: dict) -> list[tuple[str, float]]:
    """What a ``key`` of a run of ``label`` is compared with: the run's target and the median of
    the stored runs of its series (of the study without series)."""
    from .series import split_label

    refs = []
    target = _target_of(config, label)
    if target and key in target:
        refs.append(("the target", float(target[key])))
    same = stored.get(split_label(label)[1], {}).get(key)
    if same:
        refs.append((f"the median of the {len(same)} run(s) stored ok", statistics.median(same)))
    return refs


def _target_of(config: "StudyConfig", label: str) -> dict[str, float] | None:
    """The crushing-point target of the runs of ``label`` (values, or the targets stage's), or None."""
    from .series import config_of_label, split_label

    if split_label(label)[0] == "advise":  # a candidate test is another test than the target's
        return None
    cfg = config_of_label(config, label)
    given = cfg.target_values()
    if given is not None:
        return dict(zip(WHAT, given))
    try:
        from .results import StudyResults

        t = StudyResults(config.dir).targets()
    except BondcalError:
        return None
    series = split_label(label)[1]
    if t is not None and series and t.series:
        t = t.series.get(series)
    return dict(t.values) if t is not None else None


def _far(value: float, refs: list[tuple[str, float]], key: str, unit: str | None) -> str | None:
    """Why ``value`` lies :data:`MAGNITUDE_FACTOR` times or more from every reference, or None."""
    ratios = [ref / value for _, ref in refs if ref > 0]
    if not ratios or any(1 / MAGNITUDE_FACTOR < r < MAGNITUDE_FACTOR for r in ratios):
        return None
    name, si = WHAT[key]
    r = ratios[0]
    side = f"{r:.3g} times smaller" if r > 1 else f"{1 / r:.3g} times larger"
    against = " and ".join(f"{what} ({ref:.4g} {si})" for what, ref in refs)
    return f"{value:.4g} {si}, {side} than {against}{_slip(r, si, unit)}"


def _slip(ratio: float, si: str, unit: str | None) -> str:
    """``" (values in kN written as N?)"``: the unit whose factor to the declared one is nearest ``ratio``."""
    from ..core.units import UNITS

    table = UNITS.get(si, {})
    if unit not in table:
        return " (is its unit right?)"
    best = min(table, key=lambda u: abs(math.log10(table[u] / table[unit]) - math.log10(ratio)))
    if best == unit or abs(math.log10(table[best] / table[unit]) - math.log10(ratio)) > 1:
        return " (is its unit right?)"
    return f" (values in {best} written as {unit}?)"

"""Section 1: the measured curves, their crushing points and the target (paper Fig. 3)."""

from __future__ import annotations

import re
from typing import Any

import numpy as np
import pandas as pd

from ...columns import RESPONSE_NAMES
from .. import figures as F
from ..context import ReportContext
from ..html import Section
from ..tables import Table

CAPTION = "Fig. 3 — measured force-travel curves from first contact, crushing points and target."


def section(ctx: ReportContext) -> Section:
    sec = Section("targets", "Measured curves and the target",
                  "Uniaxial compression of single granules (paper Fig. 3): every measured curve, "
                  "its crushing point from the shared detector, and the target with its spread.")
    t = ctx.results.targets()
    detail = t.detail if t is not None else None
    per = detail.per_curve if detail is not None else None
    target = ctx.target
    series = bool(t is not None and t.series)
    if target is None:
        ctx.results.note("targets", "stages/targets/targets.json", "missing", "no target yet")
    elif series:  # test series: one table of every series' targets (their figures: later)
        sec.add(ctx.table(_series_table(t)))
        per = t.per_curve
    else:
        sec.add(ctx.table(_target_table(target, per)))
    fig = ""
    if series:
        fig = "<p>The crushing point of each curve of each series is in the table.</p>"
    elif detail is not None and t.curves:
        from ...experiment import plot_targets

        fig = ctx.figure("measured_curves", None, CAPTION, external=lambda path, detail, curves: plot_targets(detail, curves, path),
                         inputs=(detail, t.curves))
    elif per is not None:
        fig = ctx.figure("measured_curves", F.measured_curves, CAPTION, inputs=(ctx.measured, per, target))
    if per is not None:
        cols = [c for c in ("series", "name", "crushing_displacement_m", "crushing_load_N", "outlier") if c in per]
        if "name" in per:  # Specimen 2 before Specimen 10 (within each series)
            per = per.iloc[sorted(range(len(per)), key=lambda i: (str(per["series"].iloc[i]) if series else "",
                                                                  _natural(str(per["name"].iloc[i]))))]
        tab = ctx.table(Table("per_curve", "Crushing point of each measured curve", per[cols]))
        sec.add(f'<div class="grid2"><div>{fig}</div><div class="small">{tab}</div></div>')
    else:
        sec.add(fig)
    ctx.decisions(sec, "targets")
    ctx.missing(sec, ("targets",), "targets")
    return sec


def _series_table(t) -> Table:
    """Each test series' target (mean of its curves), s.d. and number of curves."""
    rows = []
    for name, st in t.series.items():
        std = st.std or {}
        names = _features(st.values)
        rows.append({"series": name, **{r: float(st.values[r]) for r in names},
                     **{f"sd_{r}": float(std.get(r) if std.get(r) is not None else np.nan) for r in names},
                     "n_curves": int(st.n_curves)})
    return Table("targets", "Target of each test series and its spread over the repeats", pd.DataFrame(rows),
                 notes=[f"Source: {len(rows)} test series ([[target.series]]), {t.n_curves} curves; one parameter "
                        "set is fitted to all of them (docs/series.md)."])


def _target_table(t: dict, per: pd.DataFrame | None) -> Table:
    std, ci = t.get("std") or {}, t.get("ci95") or {}
    frame = pd.DataFrame({"statistic": ["mean (target)", "standard deviation", "95 % CI half-width"],
                          **{r: [float(t.get(r)), _number(std.get(r)), _ci_half(ci.get(r))]
                             for r in _features(t)}})
    src = t.get("source", "curves" if per is not None else "values")
    n = t.get("n_curves", len(per) if per is not None else None)
    return Table("targets", "Target and its spread over the repeats", frame,
                 notes=[f"Source: {src}" + (f", {n} curves" if n else "") + "."])


def _features(values) -> list[str]:
    """The targets' features: the crushing point, and any other of ``[target] features``."""
    from ...core.features import FEATURE_NAMES

    return [*RESPONSE_NAMES, *(f for f in FEATURE_NAMES if f in values and f not in RESPONSE_NAMES)]


def _natural(text: str) -> list:
    """Sort key that orders embedded numbers by value."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def _number(v: Any) -> float:
    """``v`` as a float; NaN for None (an s.d. or CI bound of one curve is undefined)."""
    return np.nan if v is None else float(v)


def _ci_half(ci: Any) -> float:
    if ci is None:
        return np.nan
    if isinstance(ci, (list, tuple)) and len(ci) == 2:
        return (_number(ci[1]) - _number(ci[0])) / 2
    return _number(ci)

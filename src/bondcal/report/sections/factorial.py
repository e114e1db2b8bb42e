"""Section 5: the factorial's levels (paper Table 5), main effects and two-factor interactions."""

from __future__ import annotations

import pandas as pd

from ...columns import file_stem
from .. import figures as F
from ..context import ReportContext
from ..html import Section
from ..tables import Table, column_label, factor_order, response_columns, series_label


def section(ctx: ReportContext) -> Section:
    sec = Section("factorial", "Full factorial",
                  "Every combination of the levels (Table 5) inside the range the ascent bracketed; "
                  "these runs train the surrogate.")
    f = ctx.results.factorial()
    levels, res = f.levels, f.runs
    if levels is not None:
        sec.add(ctx.table(Table("table5_factorial_levels", "Table 5 — factor levels of the full factorial",
                                _levels_display(levels), row_key="factor",
                                notes=["CSV in SI (bond radius in m); shown in the unit of each label."])))
    if res is not None:
        facs = [x for x in (list(levels["factor"]) if levels is not None else factor_order(res.columns)) if x in res]
        n_ok = int((res["status"] == "ok").sum())
        sec.add(f'<p>{len(res)} runs, {n_ok} ok' + (f', {len(res) - n_ok} not ok (left out of the plots '
                'and the training)' if n_ok < len(res) else "") + ".</p>")
        resp = response_columns(res.columns)  # the responses, or every fitted column of each series
        if facs and n_ok:
            sec.add(ctx.figure("main_effects", F.main_effects,
                               "Main effects: mean response (± 1 s.d.) at each level; target dashed.",
                               inputs=(res, facs, resp, ctx.target)))
            for r in resp:
                sec.add(ctx.figure(f"interactions_{file_stem(r)}", F.interactions,
                                   f"Two-factor interactions of {series_label(r)}; target dashed.",
                                   inputs=(res, facs, r, ctx.target)))
        cols = ["run"] + facs + [c for c in ("status", *resp) if c in res]
        ctx.table_file(Table("factorial_results", "Full factorial design and results", res[cols]))
        sec.add('<p class="csv">All runs: <code>tables/factorial_results.csv</code></p>')
    ctx.decisions(sec, "factorial")
    ctx.missing(sec, ("factorial",), "factorial")
    return sec


def _levels_display(levels: pd.DataFrame) -> pd.DataFrame:
    """Levels (SI) with the paper's label of each factor (its display unit)."""
    out = levels.copy()
    out.insert(1, "label", [column_label(f) for f in out["factor"]])
    return out

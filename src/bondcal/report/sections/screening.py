"""Section 3: the Plackett-Burman design and results (paper Table 2), the ANOVA of each response
(Table 3, as the screening stage fitted it) and the Pareto chart of the effects."""

from __future__ import annotations

import pandas as pd

from ...columns import RESPONSE_NAMES, file_stem
from .. import figures as F
from ..context import ReportContext
from ..html import Section
from ..tables import Table, factor_order, response_columns, series_label


def section(ctx: ReportContext) -> Section:
    sec = Section("screening", "Plackett-Burman screening",
                  "Two levels per factor, dummy columns for the error (Table 2); the Design-Expert "
                  "style ANOVA of each response (Table 3) and the Pareto chart of the effects.")
    s = ctx.results.screening()
    res = s.runs
    if res is not None:
        cols = ["run"] + factor_order(res.columns) + [c for c in ("status", *response_columns(res.columns)) if c in res]
        sec.add(ctx.table(Table("table2_plackett_burman", "Table 2 — Plackett-Burman design and results",
                                res[cols], notes=status_notes(res))))
    frames = {}
    for r in (list(s.anova) if s.anova else RESPONSE_NAMES):  # each fitted column (with series: of each series)
        title = f"Table 3 — ANOVA of {series_label(r)}"
        if s.anova and r in s.anova:
            t = Table.from_result(f"table3_anova_{file_stem(r)}", title, s.anova[r])
        elif s.anova_tables and r in s.anova_tables:
            t = Table(f"table3_anova_{r}", title, s.anova_tables[r])
        else:
            continue
        sec.add(ctx.table(t))
        frames[r] = t.frame
    if frames:
        from ...doe.plots import pareto_chart

        fitted = [s.anova[r] for r in frames] if s.anova and all(r in s.anova for r in frames) else None
        sec.add(ctx.figure("pareto", F.pareto_from_anova,
                           "Pareto chart of standardised effects (|t| of the coded coefficients) with the "
                           "t limit at alpha = 0.05 and the Bonferroni limit.",
                           external=(lambda path, fitted: pareto_chart(fitted, path, svg_too=True)) if fitted else None, both=True,
                           inputs=(fitted,) if fitted else (frames,)))
    ctx.decisions(sec, "screening")
    ctx.missing(sec, ("screening",), "screening")
    return sec


def status_notes(res: pd.DataFrame) -> list[str]:
    """One note per run that is not ok (its status and message)."""
    if "status" not in res:
        return []
    bad = res[res["status"] != "ok"]
    return [f"Run {r.run}: {r.status}" + (f" ({r.message})" if "message" in res and isinstance(r.message, str) else "")
            for r in bad.itertuples()]

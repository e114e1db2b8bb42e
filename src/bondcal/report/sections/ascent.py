"""Section 4: the ascent's steps, responses and errors (paper Table 4), and the error along the path."""

from __future__ import annotations

from ...columns import REL_ERROR_WEIGHTED
from .. import figures as F
from ..context import ReportContext
from ..html import Section
from ..tables import Table, factors_first


def section(ctx: ReportContext) -> Section:
    sec = Section("ascent", "Steepest ascent",
                  "From the centre of the screening ranges along the path set by the significant "
                  "effects (Table 4); the error to the target falls, then rises again.")
    steps = ctx.results.ascent().steps
    if steps is not None:
        steps = steps[factors_first(steps.columns, "step")]
        best = None
        if REL_ERROR_WEIGHTED in steps and steps[REL_ERROR_WEIGHTED].notna().any():
            best = int(steps.loc[steps[REL_ERROR_WEIGHTED].astype(float).idxmin(), "step"])
        t = Table("table4_steepest_ascent", "Table 4 — steepest ascent steps, results and relative errors",
                  steps.assign(best=steps["step"] == best) if best is not None else steps,
                  notes=["y1, y2: relative errors (%) to the target; y: their weighted sum, paper eq. 7."],
                  highlight="best" if best is not None else None)
        sec.add(ctx.table(t))
        if REL_ERROR_WEIGHTED in steps:
            sec.add(ctx.figure("ascent_errors", F.ascent_errors,
                               "Relative error to the target along the ascent path.", inputs=(steps, best)))
    ctx.decisions(sec, "ascent")
    ctx.missing(sec, ("ascent",), "ascent")
    return sec

"""Convergence and uncertainty: the best verified eq. 7 error against the run count, the 95 %
interval of each calibrated parameter, their correlations, the corner plot, the sentences saying
which parameters the test pins down, the out-of-reach line, the identifiability table (per factor:
width, pinned or not, its strongest correlation), the sensitivity table of the curve features
(:mod:`.sensitivity`) and the test-design advice."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ...core.parameters import PARAMETERS
from .. import figures as F
from ..context import ReportContext
from ..html import Section, esc, reach_html
from ..tables import Table, column_label
from .sensitivity import add_tables


def section(ctx: ReportContext) -> Section:
    sec = Section("uncertainty", "Convergence and uncertainty of the calibrated parameters",
                  "How the best verified error fell with the runs, and how well the test pins each calibrated "
                  "parameter down: a posterior over the factors from a Gaussian process of the runs, with the "
                  "targets' spread and the packing spread in the likelihood (docs/calibration.md).")
    out = ctx.results.uncertainty()
    info = out.info or {}
    tol = info.get("tolerance", ctx.results.setup.tolerance)
    if out.line:
        sec.add(reach_html(out.line, out.reachable))
    conv = out.convergence
    if conv is not None and "best_rel_error_weighted" in conv:
        sec.add(ctx.figure("convergence", F.convergence,
                           "Eq. 7 error of each DEM run and the best verified error so far, against the run count.",
                           inputs=(conv, tol)))
    if out.intervals is not None:
        t = out.intervals.drop(columns=["sentence"], errors="ignore")
        t.insert(1, "parameter", [column_label(k) for k in t["factor"]])
        sec.add(ctx.table(Table("parameter_intervals", "Calibrated parameters with their 95 % intervals (SI)", t,
                                notes=["median, ci95: the posterior's median and central 95 % interval; width: the "
                                       "interval as a fraction of the box (coded, geometric); status: pinned down "
                                       "(<= 50 %), weakly constrained, not identified (>= 75 %), or held."],
                                row_key="factor")))
        said = [s for s in out.intervals.get("sentence", pd.Series(dtype=str)).fillna("") if s]
        if said:
            sec.add('<ul class="sentences">' + "".join(f"<li>{esc(s)}</li>" for s in said) + "</ul>")
    post = out.posterior
    if post is not None:
        free = [d for d in post.directions if d.get("unidentified")]
        if free:
            sec.add('<ul class="sentences">' + "".join(
                f"<li>Not identified by the test: the direction {esc(d['label'])} (posterior s.d. "
                f"{100 * d['sd_ratio']:.0f} % of the prior's).</li>" for d in free) + "</ul>")
        if out.correlation is not None:
            corr = out.correlation.copy()
            sym = {k: (PARAMETERS[k].symbol or k) if k in PARAMETERS else k for k in post.factors}
            corr["factor"] = [sym.get(k, k) for k in corr["factor"]]
            corr = corr.rename(columns=sym)
            sec.add(ctx.table(Table("parameter_correlation", "Posterior correlation of the calibrated parameters "
                                    "(coded units)", corr)))
            if out.intervals is not None:
                sec.add(ctx.table(identifiability(out.intervals, out.correlation)))
        from ...inference.plots import corner_plot

        sec.add(ctx.figure("corner", None, "Corner plot of the posterior: marginals with the median and the 95 % "
                           "interval, pairs below.", external=lambda path, post: corner_plot(post, path, svg_too=True), both=True,
                           inputs=(post,)))
    elif info.get("posterior"):
        sec.add(f"<p>No posterior: {esc(info['posterior'].get('note', ''))}</p>")
    add_tables(ctx, sec)
    _advice(ctx, sec)
    ctx.missing(sec, ("uncertainty",), "uncertainty")
    return sec


def _advice(ctx: ReportContext, sec: Section) -> None:
    """The test-design advisor's table (``bondcal advise``), when the study has advice."""
    doc, state = ctx.results.advice()
    if doc is None:
        return
    if state == "stale":
        sec.add("<p>The test-design advice (advice/advice.json) was computed from an earlier posterior; run "
                "<code>bondcal advise</code> again.</p>")
        return
    cols = ["factor", "width_fraction", "status", "best", "width_after", "reduction", "sensitivity"]
    t = pd.DataFrame([{k: r[k] for k in cols} for r in doc["factors"]], columns=cols)
    t.insert(1, "parameter", [column_label(k) for k in t["factor"]])
    notes = ["width: the 95 % interval as a fraction of the screening box (coded, log scale); pinned down at <= 0.5. "
             "best: the candidate series that would shrink it most; width_after: the expected width after it "
             "(linear-Gaussian update of the posterior with the candidate's sensitivities, docs/calibration.md); "
             "sensitivity: the largest change of ln Y across the factor's box over the candidates, in noise s.d. "
             "Each candidate's expected widths: advice/advice.csv."]
    notes += [f"{c['name']}: {c['description']}" for c in doc["candidates"]]
    notes += [f"not considered, {d['name']}: {d['why']}" for d in doc.get("dropped") or []]
    sec.add(ctx.table(Table("test_design_advice", "Test-design advice: the extra series that would pin each "
                            "parameter down best", t, notes=notes)))
    said = list(doc.get("lines") or [])
    said += [f"Correlation {p['a']} - {p['b']}: {p['r']:+.2f}." for p in doc.get("correlations") or []]
    if said:
        sec.add('<ul class="sentences">' + "".join(f"<li>{esc(s)}</li>" for s in said) + "</ul>")


def identifiability(intervals: pd.DataFrame, correlation: pd.DataFrame) -> Table:
    """Per calibrated factor: the 95 % interval's width as a fraction of the box (log scale),
    pinned down or not, its status, and the factor it is most correlated with (posterior, coded)."""
    corr = correlation.set_index("factor")
    rows = []
    for r in intervals.itertuples(index=False):
        k = str(r.factor)
        row = {"factor": k, "parameter": column_label(k), "width_fraction": float(r.width_fraction),
               "pinned": str(r.status) == "pinned down", "status": str(r.status), "most_correlated_with": "",
               "correlation": np.nan}
        if k in corr.index:
            others = corr.loc[k].drop(labels=[k], errors="ignore").astype(float)
            if len(others) and others.abs().notna().any():
                j = others.abs().idxmax()
                row |= {"most_correlated_with": column_label(str(j)), "correlation": float(others[j])}
        rows.append(row)
    return Table("identifiability", "Identifiability of the calibrated parameters by the test", pd.DataFrame(rows),
                 notes=["width: the 95 % interval of the posterior as a fraction of the [factors] box, coded on a log "
                        "scale (geometric); pinned: width <= 50 % (not identified from 75 %); correlation: the "
                        "largest posterior correlation (coded units) with another factor, its sign kept; the whole "
                        "matrix: the correlation table."])

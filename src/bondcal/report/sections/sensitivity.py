"""The sensitivity table in the report: which curve features the factors move, from the stored runs.

The numbers are ``bondcal sensitivity``'s (:meth:`bondcal.study.results.StudyResults.sensitivity`,
computed from the store when the report is built: the report stage's inputs are the whole config
and every stage before it, so the stored runs it reads are covered by its inputs hash). With test
series there is one table per series, over its runs; where a table cannot be made (too few ok
runs with a curve) a line says why instead.

A table is over at most :data:`MAX_RUNS` runs (the first ``ok`` runs by run key: a spread sample
of the design; ``bondcal sensitivity DIR --max-runs 2000`` gives the same table): each run's
features come from its curve file, and reading 100,000 of them took most of a large study's
report (docs/report.md, Cost).
"""

from __future__ import annotations

import pandas as pd

from ...core.parameters import PARAMETERS
from ..context import ReportContext
from ..html import Section, esc
from ..tables import Table

#: Runs of one sensitivity table at most (each a curve file to read and a crushing point to find,
#: 1 to 3 ms). On a 100,000-run analytic study the 2000-run table's effects were within 0.2 noise
#: s.d. of every run's, and the same factors moved the same features.
MAX_RUNS = 2000

NOTES = ["effect Xj: change of ln(feature) from the low to the high end of the [factors] box in Xj (least squares "
         "over the runs, factors coded geometrically; 0.1 is about +10 %); n: runs used; r2, noise: the fit's R² and "
         "residual s.d. of ln(feature); r2_from_crushing: R² of ln(feature) on the crushing point alone.",
         "moved_by: the factors with p < 0.05 and |effect| > max(noise, 0.01); beyond_crushing_by: those that move "
         "what the crushing point leaves unexplained (what fitting the feature adds). p-values and the partial "
         "effects: bondcal sensitivity DIR (docs/features.md)."]


def add_tables(ctx: ReportContext, sec: Section) -> None:
    """Add the sensitivity table (one per test series), or the line saying why there is none."""
    sec.add("<h3>Sensitivity of the curve features to the factors</h3>")
    for series, res in ctx.results.sensitivity(max_runs=MAX_RUNS):
        of = f" of series {series}" if series else ""
        if isinstance(res, str):
            sec.add(f'<p class="sensitivity-none">No sensitivity table{esc(of)}: {esc(res)}</p>')
            continue
        sec.add(ctx.table(Table("sensitivity" if series is None else f"sensitivity@{series}",
                                f"Sensitivity of the curve features{of} to the factors ({res.runs} runs)",
                                frame(res), notes=NOTES + _skipped(res))))


def frame(res) -> pd.DataFrame:
    """One row per feature: its fit, the effect of each factor, and the factors that move it."""
    t = res.table
    sym = {k: _symbol(k) for k in t.box.keys}
    eff = t.effects.pivot(index="feature", columns="factor", values="effect")
    out = t.features[["feature", "n", "r2", "noise", "r2_from_crushing"]].copy()
    for k in t.box.keys:
        out[f"effect {sym[k]}"] = out["feature"].map(eff[k]).astype(float)
    for col in ("moved_by", "beyond_crushing_by"):
        out[col] = [", ".join(sym.get(k, k) for k in str(v).split(";") if k) if isinstance(v, str) else ""
                    for v in t.features[col]]
    return out


def _symbol(key: str) -> str:
    p = PARAMETERS.get(key)
    return (p.symbol or key) if p is not None else key


def _skipped(res) -> list[str]:
    """Notes on the runs left out and on curves that are one packing's of an ensemble."""
    notes = []
    if res.skipped:
        notes.append("Left out: " + ", ".join(f"{n} {why}" for why, n in res.skipped.items()) + ".")
    if any(why.startswith("not read") for why in res.skipped):
        notes.append(f"A sample of the runs: bondcal sensitivity DIR --max-runs {MAX_RUNS} gives this table, "
                     "without --max-runs it reads every run's curve.")
    if res.mismatched:
        notes.append(f"{res.mismatched} run(s): the stored curve is one packing's, its crushing point not the stored "
                     "mean over the packings.")
    return notes

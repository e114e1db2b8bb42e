"""The sequential calibration (``[calibration] method = "sequential"``): every run it proposed, by
batch, with its errors and the packing spread, and why it stopped."""

from __future__ import annotations

from ...columns import REL_ERROR_WEIGHTED, REL_ERRORS, RESPONSE_NAMES
from ..context import ReportContext
from ..html import Section
from ..tables import Table, factor_order

#: The packing ensemble's spread in results.csv (bondcal.study.stages.sequential.ENSEMBLE_SD).
_SPREAD = ("ensemble_sd_displacement_m", "ensemble_sd_load_N")


def section(ctx: ReportContext) -> Section:
    sec = Section("sequential", "Sequential calibration",
                  "A space-filling start, then batches proposed by a Gaussian process of ln Y (expected "
                  "improvement of the eq. 7 error), each run simulated by DEM, until one is within the "
                  "tolerance or the budget is spent.")
    out = ctx.results.sequential()
    runs, best = out.runs, out.best
    if runs is not None:
        cols = [c for c in ["run", "batch", *factor_order(runs.columns), *RESPONSE_NAMES, *_SPREAD, *REL_ERRORS,
                            *_series_columns(runs.columns), REL_ERROR_WEIGHTED, "status"] if c in runs]
        t = runs[cols].copy()
        hl = None
        if best and "run" in t:
            t["best"] = t["run"] == best.get("run")
            hl = "best"
        notes = ["Batch 1 is the space-filling start (Latin hypercube); each later batch is one proposal.",
                 *(["SERIES:...: the run of the point on that test series; y: eq. 7 over every series."]
                   if any(":" in c for c in cols) else []),
                 "y1, y2: relative errors (%) of the DEM responses to the target; y: their weighted sum, paper eq. 7."]
        if any(c in t for c in _SPREAD):
            notes.append("ensemble_sd_*: s.d. of the response over the run's packings (packing.ensemble); the "
                         "response is their mean.")
        sec.add(ctx.table(Table("sequential_runs", "Runs of the sequential calibration", t, notes=notes,
                                highlight=hl)))
    ctx.decisions(sec, "sequential")
    ctx.missing(sec, ("sequential",), "sequential")
    return sec


def _series_columns(names) -> list[str]:
    """With test series: each series' responses, spread and relative errors (``<series>:...``), in
    ``results.csv`` order."""
    from ...columns import split_series_column

    shown = {*RESPONSE_NAMES, *_SPREAD, *REL_ERRORS}
    return [c for c in names if split_series_column(c)[0] is not None and split_series_column(c)[1] in shown]

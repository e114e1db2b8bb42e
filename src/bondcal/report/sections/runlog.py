"""Section 9: every stored simulation by engine, version and status, the runs that failed, and the
stages' wall times (from the store, read-only, and log.jsonl)."""

from __future__ import annotations

import datetime as _dt

import numpy as np
import pandas as pd

from ..context import ReportContext
from ..html import Section
from ..tables import Table

#: The columns of the stored runs this section reads (``Store.all_runs``).
LOG_COLUMNS = ("run_key", "status", "message", "engine", "engine_version", "wall_s")


def section(ctx: ReportContext) -> Section:
    sec = Section("runlog", "Run log", "Every simulation of the study as the store holds it, and the study's events.")
    runs = ctx.results.runs(columns=LOG_COLUMNS)  # not every run's point and diagnostics (190 MB for 100,000)
    if runs is not None and len(runs):
        sec.add(ctx.table(Table("run_summary", "Runs by engine and status", run_summary(runs))))
        bad = runs[runs["status"] != "ok"] if "status" in runs else runs.iloc[0:0]
        if len(bad):
            cols = [c for c in ("run_key", "status", "message", "engine", "wall_s") if c in bad]
            sec.add(ctx.table(Table("failed_runs", f"Runs that did not give a crushing point ({len(bad)})",
                                    bad[cols], max_rows=200)))  # the CSV: every one (it was the first 200)
    events = ctx.results.log()
    if events:
        sec.add(ctx.table(Table("stage_times", "Stages (from log.jsonl)", stage_times(events))))
    ctx.missing(sec, ("store",))
    return sec


def run_summary(runs: pd.DataFrame) -> pd.DataFrame:
    """Runs, total and mean wall time per engine, engine version and status, and over all."""
    r = runs.copy()
    for c in ("engine", "engine_version", "status"):
        if c not in r:
            r[c] = "—"
    r["wall_s"] = pd.to_numeric(r.get("wall_s", np.nan), errors="coerce")
    g = r.groupby(["engine", "engine_version", "status"], dropna=False)
    out = g.agg(runs=("status", "size"), wall_s=("wall_s", "sum"), mean_wall_s=("wall_s", "mean")).reset_index()
    total = pd.DataFrame([{"engine": "all", "engine_version": "", "status": "all", "runs": len(r),
                           "wall_s": float(r["wall_s"].sum()), "mean_wall_s": float(r["wall_s"].mean())}])
    return pd.concat([out, total], ignore_index=True)


def stage_times(events: list[dict]) -> pd.DataFrame:
    """Start, end and wall time of each stage run (or the last events, when no stage finished)."""
    starts: dict[str, str] = {}
    rows = []
    for e in events:
        st, ev, tm = e.get("stage"), e.get("event"), e.get("time")
        if not st:
            continue
        if ev == "stage-start":
            starts[st] = tm
        elif ev == "stage-done":
            dur = e.get("wall_s")
            if not isinstance(dur, (int, float)):
                try:
                    dur = (_dt.datetime.fromisoformat(tm) - _dt.datetime.fromisoformat(starts.get(st, tm))).total_seconds()
                except (TypeError, ValueError):
                    dur = np.nan
            rows.append({"stage": st, "started": starts.get(st, ""), "finished": tm, "wall_s": dur,
                         "runs": e.get("runs", e.get("n_runs", ""))})
    if not rows:
        rows = [{"stage": e.get("stage", ""), "event": e.get("event", ""), "time": e.get("time", "")} for e in events[-50:]]
    df = pd.DataFrame(rows)
    return df[[c for c in df.columns if not (df[c].astype(str) == "").all()]]

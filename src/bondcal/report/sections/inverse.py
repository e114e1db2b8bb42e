"""Sections 7-8: the inverse candidates and their DEM verification (paper Table 6), and the
calibrated parameters with their force-travel curve over the measured curves."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ...columns import REL_ERROR_WEIGHTED, RESPONSE_NAMES, series_rel_error
from ...doe.objective import relative_error
from .. import figures as F
from ..calibrated import calibrated_intervals, calibrated_rows
from ..context import ReportContext
from ..html import Section, problem_html
from ..tables import (
    Table,
    factor_order,
    factors_first,
    format_cell,
    response_columns,
    series_label,
    unit_text,
)


def section(ctx: ReportContext) -> Section:
    sec = Section("inverse", "Inverse calibration and DEM verification",
                  "Parameter sets for which the surrogate predicts the target (paper eq. 7), each "
                  "simulated again by the DEM engine (Table 6).")
    cand = ctx.results.inverse().candidates
    if cand is not None:
        cols = factors_first(cand.columns, "candidate")
        sec.add(ctx.table(Table("inverse_candidates", "Candidates of the inverse search (surrogate predictions)",
                                cand[cols])))
    v = ctx.results.verification()
    ver, best = v.runs, v.best
    if ver is not None:
        resp = response_columns(ver.columns)  # the responses, or every fitted column of each series
        errors = [e for e in (series_rel_error(r) for r in resp) if e in ver]
        cols = [c for c in ["candidate", "round", *factor_order(ver.columns), *resp, *errors,
                            REL_ERROR_WEIGHTED, "status"] if c in ver]
        t6 = ver[cols].copy()
        hl = None
        if best and "candidate" in t6 and best.get("source", "candidate") == "candidate":
            t6["best"] = t6["candidate"] == best.get("candidate")
            hl = "best"
        notes = ["y1, y2: relative errors (%) of the DEM responses to the target; "
                 "y: their weighted sum, paper eq. 7 (the paper's Table 6 prints the plain sum)."]
        if "round" in ver and ver["round"].max() > 1:
            notes.append("round 1: the surrogate's candidates; later rounds (while no DEM-verified point was within "
                         "the tolerance): points proposed by a GP of every run in the factorial's range.")
        if best and best.get("reason"):
            notes.append(f"Calibrated set: {best_source(best)}, {best['reason']}.")
        sec.add(ctx.table(Table("table6_verification", "Table 6 — candidates verified by DEM", t6,
                                notes=notes, highlight=hl)))
    ctx.decisions(sec, "inverse")
    ctx.decisions(sec, "verification")
    ctx.missing(sec, ("inverse", "verification"), "verification")
    return sec


#: The paper's calibrated set (Du et al. 2021, Table 6 no. 2, from EDEM: 0.450 mm, 58.703 N), SI;
#: shown beside the study's own when the study is the paper's (a coated-fertilizer profile).
PAPER_CALIBRATED = {"bond.normal_stiffness_per_area": 1.006e10, "bond.shear_stiffness_per_area": 1.021e10,
                    "bond.critical_normal_stress": 5.0e5, "bond.critical_shear_stress": 1.2e6,
                    "bond.radius": 0.20e-3}
PAPER_PROFILES = ("paper", "edem", "quick", "fast")
#: The paper's measured target (Fig. 3, the mean of its repeats), SI: its set is the answer to this one.
PAPER_TARGET = {"crushing_displacement_m": 0.450e-3, "crushing_load_N": 58.668}


def beside_paper(ctx: ReportContext) -> bool:
    """Whether the paper's calibrated set belongs beside the study's: a paper profile on the paper's
    granule (:attr:`bondcal.study.results.StudySetup.other_granule`) whose targets (one test series) are the
    paper's within ``[calibration] tolerance`` each. A user's own curves in a paper profile
    calibrate another target, and the paper's curves on another granule (the example curves kept,
    ``granule.diameter`` changed) another granule: to neither is the paper's set an answer."""
    t, setup = ctx.results.targets(), ctx.results.setup
    if setup.profile not in PAPER_PROFILES or t is None or t.series or not setup.model or setup.other_granule:
        return False
    values = t.values or {}
    return all(isinstance(values.get(k), (int, float)) and abs(values[k] / v - 1) <= ctx.results.setup.tolerance
               for k, v in PAPER_TARGET.items())


def calibrated(ctx: ReportContext) -> Section:
    sequential = ctx.results.setup.method == "sequential"
    stage = "sequential" if sequential else "verification"
    sec = Section("calibrated", "Calibrated parameters",
                  ("The sequential run closest to the target" if sequential else "The DEM-verified point closest to "
                   "the target (a verified candidate, or a stored run of the screening, ascent or factorial)") + ", with the 95 % interval of each parameter, and its simulated force-travel curve "
                  "over the measured curves.")
    best = ctx.results.best()
    if best is None:
        ctx.results.note("calibrated", f"stages/{stage}/best.json", "missing",
                         "no sequential run yet" if sequential else "no verified candidate yet")
    else:
        rows = calibrated_rows(ctx.results, best)
        iv = calibrated_intervals(ctx.results)
        title = "Calibrated bond parameters (SI; display units on the right)"
        if beside_paper(ctx):
            for row in rows:
                paper = PAPER_CALIBRATED.get(row["key"], np.nan)
                row["paper"] = paper
                row["paper_display"] = f"{format_cell(paper, row['key'])} {unit_text(row['key'])}".strip() \
                    if np.isfinite(paper) else ""
            title += "; beside the paper's (Table 6 no. 2, EDEM; X3 held at its centre)"
        notes = (["ci95: central 95 % interval of the posterior (section 'Convergence and uncertainty'); status: "
                  "pinned down, weakly constrained, not identified by the test, or held (not calibrated)."]
                 if iv is not None else [])
        if any(r["edem_field"] for r in rows):
            notes.append(EDEM_NOTE)
        sec.add(ctx.table(Table("calibrated_parameters", title, pd.DataFrame(rows), notes=notes)))
        resp = best.get("responses", {})
        t = ctx.target
        series = bool(t) and t.get("source") == "series"
        if resp and t:
            # every fitted column: <series>:<feature> with series; the crushing point and any other
            # [target] feature without (the stiffness a study fitted was left out of the table)
            fitted = [r for r in response_columns(resp) if r in t]
            names = fitted if series else [*RESPONSE_NAMES, *(r for r in fitted if r not in RESPONSE_NAMES)]
            cmp = pd.DataFrame([{"response": r, "label": series_label(r), "target": float(t[r]),
                                 "DEM": float(resp.get(r, np.nan)), "rel_error": float(relative_error(resp.get(r, np.nan), t[r]))}
                                for r in names])
            sec.add(ctx.table(Table("calibrated_responses", "Calibrated responses against the target", cmp,
                                    row_key="response")))
        if series:  # one figure per series: its repeats, their mean, its run of the calibrated point
            sec.add(_series_figures(ctx, best))
            ctx.missing(sec, ("calibrated",), stage)
            return sec
        key = _best_key(ctx, best)
        curve = ctx.results.curve(key) if isinstance(key, str) else None
        if curve is None:
            lost = _lost_curve(ctx, key, "the calibrated run")
            sec.add(problem_html([], f"The curve of the calibrated run is not in curves/ ({lost}); only the "
                                     "crushing point is drawn."))
        sec.add(ctx.figure("calibrated_curve", F.calibrated_curve, CURVE_CAPTION,
                           inputs=(ctx.measured, curve, t, resp if resp else None)))
    ctx.missing(sec, ("calibrated",), stage)
    return sec


#: What the ``edem_*`` columns of the calibrated parameters mean (docs/engines.md, "Taking the calibrated
#: set to EDEM").
EDEM_NOTE = ("edem_field, edem_value, edem_unit: the field of EDEM's Hertz-Mindlin with Bonding model each value "
             "goes to, in that unit (the bonded disk radius is absolute, in mm); EDEM's Bonding V2 takes a Bonded "
             "Disk Scale instead, the radius over the smaller sphere's (docs/engines.md).")




#: Caption of the calibrated curve (one per test series with series).
CURVE_CAPTION = ("Force-travel curve of the calibrated granule (DEM) under the measured repeats (faint) and their "
                 "mean (bold: the mean force at the same travel from first contact, over the travel every repeat "
                 "covers); the shaded band, where the run's packings are stored, is the min-max over them.")


def _series_figures(ctx: ReportContext, best: dict) -> str:
    """One calibrated-curve figure per test series (``figures/calibrated_curve@<series>``): the
    series' repeats and their mean, and its run of the calibrated point (``results.csv``'s
    ``<series>:run_key`` of the best run)."""
    from ...columns import series_column
    from ..context import from_first_contact

    t = ctx.results.targets()
    runs = ctx.results.sequential().runs
    row = runs[runs["run"] == best.get("run")] if runs is not None and "run" in runs else None
    resp = best.get("responses", {})
    figs = []
    for name, st in (t.series or {}).items():
        col = series_column(name, "run_key")
        key = row[col].iloc[0] if row is not None and len(row) and col in row else None
        curve = ctx.results.curve(key) if isinstance(key, str) else None
        lost = "" if curve is not None else problem_html(
            [], f"Series {name}: the curve of the calibrated point's run is not in curves/ "
                f"({_lost_curve(ctx, key, f'the calibrated run of series {name}')}); only its "
                "crushing point is drawn.")
        point = {r: resp[series_column(name, r)] for r in RESPONSE_NAMES if series_column(name, r) in resp}
        target = {**st.values, "std": st.std}
        figs.append(lost + ctx.figure(f"calibrated_curve@{name}", F.calibrated_curve,
                                      f"Series {name}: " + CURVE_CAPTION[0].lower() + CURVE_CAPTION[1:],
                                      inputs=(from_first_contact(st), curve, target, point or None, f"series {name}")))
    return '<div class="grid2">' + "".join(f"<div>{f}</div>" for f in figs) + "</div>"


def best_source(best: dict) -> str:
    """Which point the calibrated set is: ``candidate 2`` or ``factorial run F-17``."""
    source = best.get("source", "candidate")
    if source == "candidate":
        return f"candidate {best.get('candidate', '—')}"
    return f"{source} run {best.get('run_id', '—')}"


def _lost_curve(ctx: ReportContext, key, what: str) -> str:
    """Record in the report's problems (problems.json) that the curve of ``what`` is not there; the
    file's name, or why there is none."""
    if isinstance(key, str) and key:
        path = f"curves/{key}.npz"
        if not any(p.path == path for p in ctx.results.problems):  # a damaged file is noted by curve()
            ctx.results.note("store", path, "missing", f"curve of {what}; `bondcal run "
                             f"{ctx.root / 'study.toml'} --resimulate-missing-curves` restores it")
        return path
    ctx.results.note("calibrated", "store.sqlite", "missing", f"no run key of {what}: no curve to draw")
    return "no run key"


def _best_key(ctx: ReportContext, best: dict):
    """The run key of the calibrated set's run (best.json's, else its verification row's)."""
    key = best.get("run_key")
    if not key:
        ver = ctx.results.verification().runs
        if ver is not None and "run_key" in ver:
            sel = ver
            if best.get("run_id") and "run_id" in ver:
                sel = ver[ver["run_id"] == best["run_id"]]
            elif "candidate" in ver:
                sel = ver[ver["candidate"] == best.get("candidate")]
            if len(sel):
                key = sel["run_key"].iloc[0]
    return key

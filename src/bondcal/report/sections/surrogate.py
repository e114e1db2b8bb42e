"""Section 6: the PSO-BP network (structure, R per data set, paper Fig. 6-7, PSO convergence) and
the baseline surrogates compared by cross-validation."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ... import columns
from ...columns import RESPONSE_NAMES
from ...core.errors import BondcalError
from .. import figures as F
from ..context import ReportContext
from ..html import Section
from ..tables import Table, column_label

CAP6 = "Fig. 6 — network outputs against targets per data set, fit line and R."
CAP7 = "Fig. 7 — relative error of the network on the validation and test runs."


def section(ctx: ReportContext) -> Section:
    sec = Section("surrogate", "Surrogate model (PSO-BP network)",
                  "A one-hidden-layer network (tansig, linear output) initialised by particle swarm "
                  "optimisation and trained by back-propagation on the factorial runs (Fig. 6, Fig. 7), "
                  "compared with baseline surrogates.")
    s = ctx.results.surrogate()
    doc = s.document
    if doc is not None:
        left = ctx.table(Table("network_structure", "Network structure and training", structure(doc)))
        right = ""
        per_split = r_per_split(doc)
        if per_split is not None:
            right = ctx.table(Table("r_per_split", "Correlation coefficient R per data set (outputs pooled, "
                                    "and per output) and MSE", per_split,
                                    notes=["The paper reports R = 0.98057 (training), 0.95781 (validation), "
                                           "0.96724 (test), 0.97459 (all)."]))
        sec.add(f'<div class="grid2"><div class="small">{left}</div><div class="small">{right}</div></div>')
    trials = s.hidden_trials
    if trials is None and doc is not None and isinstance((doc.get("state") or {}).get("hidden_trials"), (list, dict)):
        trials = pd.DataFrame(doc["state"]["hidden_trials"])
    if trials is not None and len(trials):
        sec.add(ctx.table(Table("hidden_trials", "Hidden-layer size trials (paper eq. 4: j = sqrt(i + k) + z)", trials)))
    _figures(ctx, sec, s)
    if s.comparison is not None:
        comp = s.comparison
        hl = "best" if "best" in comp and comp["best"].dtype == bool else None
        sec.add(ctx.table(Table("surrogate_comparison", "Surrogates compared by k-fold cross-validation "
                                "(RMSE in the response's SI unit)", comp, highlight=hl)))
    ctx.decisions(sec, "surrogate")
    ctx.missing(sec, ("surrogate",), "surrogate")
    return sec


def _figures(ctx: ReportContext, sec: Section, s) -> None:
    """Fig. 6-7 and the PSO convergence, drawn by bondcal.surrogate.plots from the saved network
    (from predictions.csv when the network cannot be loaded)."""
    from ...surrogate import plots

    sur = None
    if s.document is not None:
        try:
            sur = s.network()
        except BondcalError as exc:
            ctx.results.note("surrogate", "stages/surrogate/model.json", "corrupt", str(exc))
    pred = s.predictions
    if pred is not None and not ("split" in pred and all(r in pred and columns.predicted(r) in pred
                                                          for r in RESPONSE_NAMES)):
        pred = None
    if sur is not None:
        sec.add(ctx.figure("regression", None, CAP6,
                           external=lambda p, sur: plots.regression_plot(sur, p, formats=("png", "svg")), both=True,
                           inputs=(sur,)))
        sec.add(ctx.figure("relative_errors", None, CAP7,
                           external=lambda p, sur: plots.relative_error_plot(sur, p, formats=("png", "svg")), both=True,
                           inputs=(sur,)))
        if getattr(sur, "pso_history_", None) is not None:
            sec.add(ctx.figure("pso_convergence", None,
                               "PSO convergence (best training MSE per iteration) and training performance per epoch.",
                               external=lambda p, sur: plots.convergence_plot(sur, p, formats=("png", "svg")), both=True,
                               inputs=(sur,)))
    elif pred is not None:
        sec.add(ctx.figure("regression", F.regression_panels, CAP6, inputs=(pred, list(RESPONSE_NAMES))))
        if {"validation", "test"} & set(pred["split"]):
            sec.add(ctx.figure("relative_errors", F.relative_errors, CAP7, inputs=(pred, list(RESPONSE_NAMES))))


def structure(model: dict) -> pd.DataFrame:
    """Rows (item, value) describing a saved surrogate (bondcal-surrogate JSON)."""
    params = model.get("params") or {}
    data = model.get("data") or {}
    state = model.get("state") or {}
    n = (model.get("metrics") or {}).get("n") or {}
    network = model.get("kind") in ("pso-bp", "bp")
    rows = [("surrogate kind", model.get("kind")), ("file format", f"{model.get('format', '?')} v{model.get('version', '?')}"),
            ("inputs (factors)", ", ".join(map(str, data.get("factor_names", [])))),
            ("outputs (responses)", ", ".join(map(str, data.get("response_names", [])))),
            ("structure", f"{len(data.get('factor_names', []))} - {state.get('hidden', params.get('hidden', '?'))} - "
                          f"{len(data.get('response_names', []))} (tansig hidden layer, linear output)"
             if network else None),
            ("scaling", "inputs and outputs mapped to [-1, 1] (mapminmax)" if network else None),
            ("training runs", data.get("n_samples")),
            ("split (runs)", ", ".join(f"{k} {v}" for k, v in n.items()) if n else None),
            ("seed", model.get("seed"))]
    for k, v in params.items():
        if k in ("seed",):
            continue
        rows.append((k.replace("_", " "), ", ".join(map(str, v)) if isinstance(v, list) else v))
    hist = state.get("train_record") or {}
    for k in ("epochs", "stop", "stop_reason", "best_epoch"):
        if k in hist and not isinstance(hist[k], (list, dict)):
            rows.append((f"training {k.replace('_', ' ')}", hist[k]))
    return pd.DataFrame([{"item": k, "value": str(v)} for k, v in rows if v not in (None, "")])


def r_per_split(model: dict) -> pd.DataFrame | None:
    """R per data set (pooled and per output) and MSE per output, from the model's metrics."""
    m = model.get("metrics") or {}
    r = m.get("R") or {}
    if not isinstance(r, dict) or not r:
        return None
    by_out = m.get("R_by_output") or {}
    mse = m.get("MSE") or m.get("mse") or {}
    n = m.get("n") or {}
    rows = []
    for k in ("train", "validation", "test", "all"):
        if k not in r:
            continue
        row = {"data set": k, "runs": n.get(k, np.nan), "R": float(r[k])}
        for resp, v in (by_out.get(k) or {}).items():
            row[f"R {column_label(resp).split(' (')[0]}"] = float(v)
        for resp, v in (mse.get(k) or {}).items() if isinstance(mse.get(k), dict) else []:
            name = column_label(resp).split(" (")[0]
            row[f"MSE {name} ({'m²' if resp.endswith('_m') else 'N²'})"] = float(v)  # SI, as in the CSV
        rows.append(row)
    out = pd.DataFrame(rows)
    if "runs" in out:
        out["runs"] = out["runs"].astype("Int64")
    return out

"""Stage ``sequential``: DEM runs proposed in batches until one is within the tolerance
(``[calibration] method = "sequential"``; docs/calibration.md).

Reads ``[sequential]``, ``[calibration] tolerance``, ``[factors]`` (the box searched),
``[inverse] weights`` (eq. 7), the seed, ``[executor] workers`` (the default batch size) and the
simulation settings; needs the targets. :class:`bondcal.inference.sequential.SequentialPlanner` proposes a
space-filling start and then, batch after batch, the points of largest expected improvement of
the eq. 7 error on a Gaussian process fitted to every run so far.

Every proposal is a stored run of this stage (``sequential-001`` ...): each batch is planned
with :meth:`~bondcal.study.stage.StageContext.campaign` (the earlier ones stay planned) before it
is simulated. The planner is a pure function of the runs done and the seed, so an interrupted
study proposes the same points again and gets the stored ones back, and an engine that does not
simulate (external) stops the study with exit status 3 at each new batch: export it, run it,
import it, and the next ``bondcal run`` proposes the batch after it.

With a packing ensemble (``packing.ensemble > 1``) each run's responses are the mean over its
packings; the spread the engine stores (``ensemble_sd_*``) is the known variance of that mean
in the GP (``log_var``) and a column of ``results.csv``.

With ``[target] features`` (docs/features.md) the planner's responses are those curve features,
each run's from its curve(s) (:mod:`bondcal.study.run_features`), one GP each, eq. 7 over all of
them with one ``[inverse] weights`` entry each.

With test series (``[[target.series]]``, docs/series.md) every proposal is simulated on every
series (stored as ``sequential@<series>``), the planner's responses are the combined columns
``<series>:<feature>`` (their targets from each series' curves) and eq. 7 weighs each column by
its series' weight x its feature's weight (:func:`bondcal.study.series.column_weights`).

Writes ``results.csv`` (the runs in run order, with ``batch``, the relative errors, eq. 7 and the
ensemble spread; with series one row per point, every series' responses), ``best.json`` (the run with the least eq. 7 error, the calibrated set),
``stop.json`` (why it stopped) and ``decision.json`` (``stop``, ``best_run``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ...columns import REL_ERROR_WEIGHTED, RESPONSE_NAMES
from ...core.errors import InputFileError
from ..ensemble import ENSEMBLE_SD as ENSEMBLE_SD  # (re-exported: the columns of results.csv)
from ..ensemble import EnsembleSpread
from ..responses import column_weights, response_names, simulate
from ..responses import spread as ensemble_spread
from ..stage import Stage, method_is

if TYPE_CHECKING:
    import pandas as pd

    from ...inference.sequential import SequentialPlanner
    from ..files import StageFolder
    from ..stage import StageContext


@dataclass
class SequentialOutcome:
    """The sequential calibration of a study.

    Attributes
    ----------
    runs : DataFrame
        The runs in run order (``results.csv`` columns of docs/layout.md, plus ``batch``, the
        relative errors, ``rel_error_weighted`` and, with an ensemble, ``ensemble_sd_*``).
    best : dict
        ``best.json``: ``run``, ``parameters`` (SI), ``responses``, ``rel_error_weighted``,
        ``run_id``, ``run_key``, ``status``.
    stop : dict
        ``stop.json``: ``reason`` (tolerance, budget, stalled), ``message``, ``runs``,
        ``tolerance``, ``batches`` (size of each proposal), ``batch_size``.
    """

    runs: "pd.DataFrame | None"
    best: dict | None
    stop: dict | None

    def summary(self) -> dict[str, Any]:
        return {"runs": len(self.runs), "stop": (self.stop or {}).get("reason"),
                "best_error": (self.best or {}).get("rel_error_weighted")}

    @classmethod
    def load(cls, folder: "StageFolder") -> "SequentialOutcome":
        return cls(folder.csv("results.csv", columns=("status", "run_id")), folder.json("best.json"),
                   folder.json("stop.json"))


def batch_size(config) -> int:
    """``[sequential] batch_size``, else ``[executor] workers``, else the machine's cores.

    Read from study.toml, not from ``--workers``: the same file proposes the same points whatever
    the command line.
    """
    q = config["sequential"]["batch_size"]
    if q is not None:
        return int(q)
    return int(config["executor"]["workers"] or os.cpu_count() or 1)


def planner(ctx: "StageContext", targets: dict[str, float]) -> "SequentialPlanner":
    """The study's planner (a ConfigError on bad settings: one line)."""
    from ...inference.sequential import SequentialPlanner

    c = ctx.config
    q = c["sequential"]
    return SequentialPlanner(dict(c.factors), {r: targets[r] for r in response_names(c)},
                             column_weights(c), n_init=q["n_init"],
                             batch_size=batch_size(c), tolerance=c["calibration"]["tolerance"],
                             max_runs=q["max_runs"], seed=c.seed, stall_runs=q["stall_runs"])


def observed(runs: "pd.DataFrame | None", keys: list[str], spread: EnsembleSpread | None,
             names=RESPONSE_NAMES):
    """The runs done as the planner takes them: factors, responses (``names``), statuses,
    ``log_var`` (None without an ensemble's ``spread``)."""
    if runs is None or runs.empty:
        return np.zeros((0, len(keys))), np.zeros((0, len(names))), [], None
    X = runs[keys].to_numpy(float)
    Y = runs[list(names)].to_numpy(float)
    status = runs["status"].astype(str).tolist()
    return X, Y, status, spread.log_var(Y) if spread is not None else None


def run(ctx: "StageContext") -> SequentialOutcome:
    c, folder = ctx.config, ctx.folder
    targets = ctx.result("targets").values
    keys, names = list(c.factors), response_names(c)
    plan = planner(ctx, targets)
    points: list[dict[str, float]] = []
    batch_of: list[int] = []
    runs = spread = None
    while True:
        spread = ensemble_spread(ctx, runs)
        X, Y, status, lv = observed(runs, keys, spread, names)
        batch = plan.next_batch(X, Y, status, log_var=lv)
        if not batch:
            break
        points += batch
        batch_of += [len(set(batch_of)) + 1] * len(batch)
        runs = simulate(ctx, points)  # earlier batches stay planned: their stored runs are reused
        if len(points) >= plan.n_init and not (runs["status"].astype(str) == "ok").any():
            # the start design gave no point a result (on every series): the planner has nothing
            # to learn from, so stop here, not at the end of the budget
            out = _table(ctx, runs, targets, batch_of, ensemble_spread(ctx, runs), names)
            folder.write_csv("results.csv", out)
            _best(ctx, out, keys, names)  # raises, naming a series none of whose runs is ok
        _, best = plan.best(runs[keys].to_numpy(float), runs[names].to_numpy(float),
                            runs["status"].astype(str).tolist())
        ctx.log("sequential-batch", batch=batch_of[-1], n=len(batch), runs=len(points),
                best_error=best if np.isfinite(best) else None)
    stop = plan.stop(X, Y, status)
    out = _table(ctx, runs, targets, batch_of, spread, names)
    folder.write_csv("results.csv", out)
    sizes = [batch_of.count(b) for b in sorted(set(batch_of))]
    stop_doc = {"reason": stop.reason, "message": stop.message, "runs": len(out), "tolerance": plan.tolerance,
                "batches": sizes, "batch_size": plan.batch_size, "n_init": plan.n_init, "max_runs": plan.max_runs}
    folder.write_json("stop.json", stop_doc)
    ctx.decide("stop", stop.reason, True, stop.message)
    best = _best(ctx, out, keys, names)
    folder.write_json("best.json", best)
    return SequentialOutcome(out, best, stop_doc)


def _table(ctx: "StageContext", runs: "pd.DataFrame", targets: dict[str, float], batch_of: list[int],
           spread, names: list[str]) -> "pd.DataFrame":
    """The runs with their batch, relative errors, eq. 7 and (with an ensemble) the packing spread
    (``spread``: the last batch's, of these runs)."""
    from ..scoring import with_errors

    out = runs.copy()
    out.insert(2, "batch", batch_of)
    w = column_weights(ctx.config)
    out = with_errors(out, targets, [w[n] for n in names], names)
    if spread is not None:
        for col, sd in spread.columns().items():
            out[col] = sd
    return out


def _best(ctx: "StageContext", out: "pd.DataFrame", keys: list[str], names: list[str]) -> dict:
    """The calibrated set: the ok run with the least eq. 7 error (the first of equals)."""
    ok = out[(out["status"] == "ok") & out[REL_ERROR_WEIGHTED].notna()]
    if ok.empty:
        from ..series import dead_series_line

        raise InputFileError(f"stage 'sequential': none of the {len(out)} runs simulated ok{dead_series_line(out)}; "
                             f"see stages/sequential/results.csv (change [factors] or the model).")
    row = ok.loc[ok[REL_ERROR_WEIGHTED].idxmin()]
    ctx.decide("best_run", int(row["run"]), True, "least weighted relative error (eq. 7) among the sequential runs, "
               "each verified by DEM")
    return {"run": int(row["run"]), "parameters": {k: float(row[k]) for k in keys},
            "responses": {r: float(row[r]) for r in names},
            "rel_error_weighted": float(row[REL_ERROR_WEIGHTED]), "run_id": row["run_id"], "run_key": row["run_key"],
            "status": row["status"]}


def table(folder: "StageFolder") -> "pd.DataFrame":
    """The sequential runs with their errors (``results.csv``)."""
    return folder.csv("results.csv")


STAGE = Stage("sequential", run=run, load=SequentialOutcome.load, needs=("targets",),
              config=("sequential", "calibration.tolerance", "factors", "inverse.weights", "study.seed",
                      "executor.workers", "model", "engine", "series", "target.features"),
              table=table, used=method_is("sequential"),
              doc="batches proposed by a Gaussian process until a run is within the tolerance")

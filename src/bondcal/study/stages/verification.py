"""Stage ``verification``: each inverse candidate simulated again, its relative errors, and the
calibrated set (paper Table 6).

Reads ``[verification]``, ``[inverse] weights`` and the simulation settings; needs the targets,
the screening, the ascent (the factorial's factors and held values), the factorial and the
inverse (its candidates). Writes ``results.csv`` (the runs with ``candidate``, the surrogate's
predictions and the relative errors; :mod:`bondcal.columns`), ``best.json`` and
``decision.json`` (``best_candidate``).

Round 1 verifies the surrogate's ``[verification] candidates`` (paper Table 6). While no
DEM-verified point is within ``[calibration] tolerance``, each further round, up to
``[verification] rounds``, simulates as many points proposed by the sequential planner's GP of
ln Y fitted to every run in the factorial's range (the ascent's, the factorial's and those
verified so far; expected improvement of eq. 7). Near the target the packing scatter moves a
run's displacement by a few %, which the surrogate of the factorial alone does not resolve.
The calibrated set is the best DEM-verified point the study has: the verified candidates and
every stored run of the screening, the ascent and the factorial compete on eq. 7 (the paper reads
Table 5 before it trains). A stored run wins only when it is strictly better than every candidate;
``best.json`` says which won (``source``: ``candidate``, ``factorial``, ``ascent`` or
``screening``) and why. ``[verification] best`` picks a candidate by hand instead.

``[verification] search = "local"`` (the quick and paper profiles) proposes the points of the later
rounds by a trust region about the best DEM-verified point instead (:mod:`bondcal.inference.local_search`).

With ``[target] features`` or test series every candidate runs on every series and eq. 7 runs over
every fitted column (:mod:`bondcal.study.responses`); ``results.csv`` has one row per point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ... import columns
from ...columns import REL_ERROR_WEIGHTED, RESPONSE_NAMES
from ...core.errors import InputFileError
from ..scoring import with_errors
from ..stage import Stage, method_is

if TYPE_CHECKING:
    import pandas as pd

    from ..files import StageFolder
    from ..stage import StageContext


@dataclass
class VerificationOutcome:
    """The verification of a study.

    Attributes
    ----------
    runs : DataFrame
        One row per verified candidate: ``candidate``, the run columns, ``predicted_<response>``,
        ``rel_error_<quantity>`` and ``rel_error_weighted`` (fractions).
    best : dict
        ``best.json``: ``source`` (``candidate``, ``factorial``, ``ascent`` or ``screening``),
        ``candidate`` (its number; None for a stored run), ``parameters`` (SI), ``responses``,
        ``rel_error_weighted``, ``run_id``, ``run_key``, ``status``, ``reason``.
    """

    runs: "pd.DataFrame | None"
    best: dict | None

    def summary(self) -> dict[str, Any]:
        b = self.best
        return {"runs": len(self.runs), "best": b["candidate"] if b.get("source", "candidate") == "candidate"
                else f"{b['source']} run {b['run_id']}"}

    @classmethod
    def load(cls, folder: "StageFolder") -> "VerificationOutcome":
        return cls(folder.csv("results.csv", columns=("status",)), folder.json("best.json"))


def run(ctx: "StageContext") -> VerificationOutcome:
    from ..responses import column_weights, simulate, stage_runs

    c = ctx.config
    v = c["verification"]
    every = ctx.result("inverse").candidates
    cands = every.head(v["candidates"] or len(every))
    ascent = ctx.result("ascent")
    names, held = list(ascent.levels), ascent.held
    w = column_weights(c)
    resp, weights = list(w), list(w.values())
    targets = {r: ctx.result("targets").values[r] for r in resp}
    rival = _best_stored([(s, stage_runs(ctx, s)) for s in ("factorial", "ascent", "screening")], targets, weights,
                         resp)
    least = rival[0][REL_ERROR_WEIGHTED] if rival else np.inf  # the best stored error
    points = [{**{k: float(row[k]) for k in names}, **held} for _, row in cands.iterrows()]
    rows = [{"candidate": int(row["candidate"]), "round": 1,
             **{columns.series_predicted(r): float(row[columns.series_predicted(r)]) for r in resp}}
            for _, row in cands.iterrows()]
    out = None
    for round_no in range(1, v["rounds"] + 1):
        if round_no > 1:  # the GP of every run in the factorial's box proposes the next points
            propose = _local_proposals if v["search"] == "local" else _proposals
            more = propose(ctx, ascent, names, held, targets, out, len(cands), round_no)
            if not more:
                break
            points += [p for p, _ in more]
            rows += [{"candidate": len(rows) + 1 + i, "round": round_no, **pred} for i, (_, pred) in enumerate(more)]
        out = _scored(simulate(ctx, points), rows, targets, weights, resp)
        e = out[REL_ERROR_WEIGHTED].to_numpy(float)
        if min(least, np.nanmin(e) if np.isfinite(e).any() else np.inf) <= c["calibration"]["tolerance"]:
            break
    if out["round"].max() > 1:
        ctx.log("verification-rounds", rounds=int(out["round"].max()), runs=len(out))
    ctx.folder.write_csv("results.csv", out)
    best = _best(ctx, out, names, held, rival, resp)
    ctx.folder.write_json("best.json", best)
    return VerificationOutcome(out, best)


def _scored(runs: "pd.DataFrame", rows: list[dict], targets, weights, resp: list[str]) -> "pd.DataFrame":
    """The verification runs with ``candidate``, ``round``, the predictions and the errors."""
    import pandas as pd

    head = pd.DataFrame(rows)
    out = pd.concat([head[["candidate", "round"]], runs.reset_index(drop=True)], axis=1)
    for r in resp:
        out[columns.series_predicted(r)] = head[columns.series_predicted(r)].to_numpy(float)
    return with_errors(out, targets, weights, resp)


def _proposals(ctx: "StageContext", ascent, names: list[str], held: dict, targets, verified: "pd.DataFrame",
               n: int, round_no: int) -> "list[tuple[dict, dict]]":
    """``n`` points of the next round: the sequential planner's GP of ln Y fitted to every run in
    the factorial's box (the ascent's and the factorial's runs and those verified so far, the
    packing ensemble's spread as known variance), expected improvement of eq. 7 over the best;
    each with the GP's predicted responses."""
    import pandas as pd

    from ...columns import series_column
    from ...inference.sequential import SequentialPlanner
    from ..responses import column_weights, stage_runs
    from ..responses import spread as ensemble_spread

    c = ctx.config
    w = column_weights(c)
    resp = list(w)
    box = {k: (min(v), max(v)) for k, v in ascent.levels.items()}
    keep = [*names, "status", *resp, "run_key", *(series_column(s.name, "run_key") for s in c.series)]
    runs = pd.concat([r[keep] for r in (stage_runs(ctx, "ascent"), stage_runs(ctx, "factorial"), verified)
                      if r is not None], ignore_index=True).drop_duplicates("run_key").reset_index(drop=True)
    plan = SequentialPlanner(box, {r: targets[r] for r in resp}, list(w.values()), n_init=0,
                             batch_size=n, tolerance=c["calibration"]["tolerance"], max_runs=len(runs) + n,
                             seed=c.seed + round_no, stall_runs=0)
    X = runs[names].to_numpy(float)
    Y = runs[resp].to_numpy(float)
    spread = ensemble_spread(ctx, runs)
    batch = plan.next_batch(X, Y, runs["status"].astype(str).tolist(),
                            log_var=spread.log_var(Y) if spread is not None else None)
    if not batch:
        return []
    mu, _ = plan.gp_.predict(plan.box.encode(plan.box.matrix(batch)))
    return [({**p, **held}, {columns.series_predicted(r): float(np.exp(mu[i, j])) for j, r in enumerate(resp)})
            for i, p in enumerate(batch)]


def _local_proposals(ctx: "StageContext", ascent, names: list[str], held: dict, targets, verified: "pd.DataFrame",
                     n: int, round_no: int) -> "list[tuple[dict, dict]]":
    """``n`` points of a round of ``[verification] search = "local"``: a trust region about the best
    DEM run in the factorial's box (:mod:`bondcal.inference.local_search`), from every ok run there
    with the held factors at their values (the screening's, the ascent's, the factorial's and those
    verified so far; round 1's candidates count as runs before the search); each with the local
    model's predicted responses."""
    import pandas as pd

    from ...inference.local_search import propose
    from ...inference.loggp import Box
    from ..responses import column_weights, stage_runs

    c = ctx.config
    w = column_weights(c)
    resp = list(w)
    box = Box({k: (min(x), max(x)) for k, x in ascent.levels.items()})
    keep = [*names, *held, "status", *resp, "run_key"]
    parts = [r.assign(round=0) for r in (stage_runs(ctx, s) for s in ("screening", "ascent", "factorial"))
             if r is not None and set(keep) <= set(r.columns)]
    parts.append(verified.assign(round=verified["round"] - 1))
    runs = pd.concat([r[[*keep, "round"]] for r in parts], ignore_index=True).drop_duplicates("run_key")
    same = np.ones(len(runs), bool)
    for k, x in held.items():
        same &= np.isclose(runs[k].to_numpy(float), x, rtol=1e-9, atol=0.0)
    U = box.encode(runs[names].to_numpy(float))
    inside = same & (runs["status"] == "ok").to_numpy() & ((U > -1e-9) & (U < 1 + 1e-9)).all(axis=1)
    v = c["verification"]
    step = propose(U[inside], runs[resp].to_numpy(float)[inside], runs["round"].to_numpy(int)[inside],
                   [targets[r] for r in resp], list(w.values()), n, seed=c.seed + round_no, radius=v["radius"])
    return [({**p, **held}, {columns.series_predicted(r): float(step.predicted[i, j]) for j, r in enumerate(resp)})
            for i, p in enumerate(box.points(box.decode(step.points)))]


def _best_stored(stored: "list[tuple[str, pd.DataFrame | None]]", targets, weights,
                 resp=RESPONSE_NAMES) -> "tuple[pd.Series, str] | None":
    """The stored run of least eq. 7 error (its row with the errors) and its stage; None when none is ok."""
    rival = None
    for stage, runs in stored:
        if runs is None or runs.empty:
            continue
        scored = with_errors(runs, targets, weights, resp)
        e = scored[REL_ERROR_WEIGHTED].to_numpy(float)
        if np.isfinite(e).any():
            i = int(np.nanargmin(e))
            if rival is None or e[i] < rival[0][REL_ERROR_WEIGHTED]:
                rival = (scored.iloc[i], stage)
    return rival


def _best(ctx: "StageContext", out: "pd.DataFrame", names: list[str], held: dict,
          stored: "tuple[pd.Series, str] | None", resp: list[str]) -> dict:
    """The calibrated set: the least eq. 7 error among the verified candidates and the best stored
    run of the earlier stages (``stored``; it wins only when strictly better), or
    ``[verification] best``."""
    chosen = ctx.config["verification"]["best"]
    if chosen:
        best_no = int(chosen)
        row = out[out["candidate"] == best_no].iloc[0]
        ctx.decide("best_candidate", best_no, False, "set in the config ([verification] best)")
        return _record(row, "candidate", {**{k: float(row[k]) for k in names}, **held},
                       "set in the config ([verification] best)", resp)
    ok = out[np.isfinite(out[REL_ERROR_WEIGHTED].to_numpy(float))]
    cand = ok.loc[ok[REL_ERROR_WEIGHTED].idxmin()] if not ok.empty else None
    rival, rival_stage = stored if stored is not None else (None, None)
    if cand is None and rival is None:
        raise InputFileError("stage 'verification': no candidate simulated ok and no stored run is ok; "
                             "see stages/verification/results.csv.")
    if cand is not None and (rival is None or cand[REL_ERROR_WEIGHTED] <= rival[REL_ERROR_WEIGHTED]):
        why = "least weighted relative error (eq. 7) in DEM"
        if rival is not None:
            why += (f", against {100 * rival[REL_ERROR_WEIGHTED]:.3g} % for the best stored run "
                    f"({rival_stage} run {rival['run_id']})")
        ctx.decide("best_candidate", int(cand["candidate"]), True, why)
        return _record(cand, "candidate", {**{k: float(cand[k]) for k in names}, **held}, why, resp)
    params = {k: float(rival[k]) for k in (f for f in rival.index if f in ctx.config.factors)}
    why = (f"the {rival_stage} run {rival['run_id']} is closer to the target in DEM ("
           f"{100 * rival[REL_ERROR_WEIGHTED]:.3g} %) than every verified candidate"
           + (f" (best {100 * cand[REL_ERROR_WEIGHTED]:.3g} %, candidate {int(cand['candidate'])})"
              if cand is not None else " (none simulated ok)"))
    ctx.decide("best_candidate", None, True, why, source=rival_stage, run_id=str(rival["run_id"]))
    return _record(rival, rival_stage, params, why, resp)


def _record(row: "pd.Series", source: str, parameters: dict, reason: str, resp: list[str]) -> dict:
    """``best.json`` of one run (``responses``: its fitted columns)."""
    return {"source": source, "candidate": int(row["candidate"]) if source == "candidate" else None,
            "parameters": parameters, "responses": {r: float(row[r]) for r in resp},
            "rel_error_weighted": float(row[REL_ERROR_WEIGHTED]), "run_id": row["run_id"],
            "run_key": row["run_key"], "status": row["status"], "reason": reason}


def table(folder: "StageFolder") -> "pd.DataFrame":
    """The verified candidates (``results.csv``)."""
    return folder.csv("results.csv")


STAGE = Stage("verification", run=run, load=VerificationOutcome.load,
              needs=("targets", "screening", "ascent", "factorial", "inverse"),
              config=("verification", "inverse.weights", "calibration.tolerance", "factors", "study.seed", "model",
                      "engine", "series", "target.features"),
              table=table,
              used=method_is("paper"), doc="candidates simulated again; the calibrated set")

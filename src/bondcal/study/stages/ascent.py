"""Stage ``ascent``: the path from the screening toward the targets, its runs, and the range of
the factorial (paper Table 4).

Reads ``[ascent]``, ``[factors]``, the screening's run count and alpha, ``[factorial] levels``,
``[inverse] weights`` and the simulation settings; needs the targets and the screening (its
ANOVA, as fitted there, and its significant factors). Writes ``results.csv``, ``steps.csv``
(steps, responses and relative errors), ``plan.txt`` and ``decision.json`` (``factorial_range``
with the levels, held values and best step; ``step``, ``path_cut``, ``path_length`` when made).

Paths (``[ascent] method``): ``steepest`` (the paper's steepest descent of the eq. 7 error;
``[ascent] step`` gives the steps as the paper's Table 4 did) or ``target`` (straight toward
where the screening models meet the targets, grown while its last step is the best).

With ``[target] features`` or test series the path descends eq. 7 over every fitted column
(:func:`bondcal.study.responses.column_weights`), each with its screening model; each step runs
on every series.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ... import columns
from ...core.errors import ConfigError
from ..stage import Stage, method_is
from . import screening as screening_stage

if TYPE_CHECKING:
    import pandas as pd

    from ...doe.ascent import AscentPlan
    from ..files import StageFolder
    from ..stage import StageContext


@dataclass
class AscentOutcome:
    """The ascent of a study.

    Attributes
    ----------
    runs : DataFrame
        The path's runs (``results.csv`` columns).
    steps : DataFrame
        ``step``, the moving factors (SI), responses, their relative errors and eq. 7
        (``steps.csv``; :mod:`bondcal.columns`).
    levels : dict
        Factor -> the factorial's levels (SI), exact.
    held : dict
        Factor -> the value the factorial holds it at (SI).
    best_step : int
    range : dict
        Factor -> [low, high] of the factorial.
    """

    runs: "pd.DataFrame | None"
    steps: "pd.DataFrame | None"
    levels: dict[str, list[float]] | None
    held: dict[str, float] | None
    best_step: int | None
    range: dict[str, list[float]] | None

    def summary(self) -> dict[str, Any]:
        return {"runs": len(self.runs), "best_step": self.best_step}

    @classmethod
    def load(cls, folder: "StageFolder") -> "AscentOutcome":
        dec = folder.decision("factorial_range") or {}
        levels = {k: [float(x) for x in v] for k, v in dec["levels"].items()} if "levels" in dec else None
        held = {k: float(v) for k, v in dec["held"].items()} if "held" in dec else None
        return cls(folder.runs(required=False), folder.csv("steps.csv", columns=("step",)), levels, held,
                   dec.get("best_step"), dec.get("value"))


def run(ctx: "StageContext") -> AscentOutcome:
    from ...doe.ascent import choose_range
    from ..responses import column_weights, response_names, simulate

    c, folder = ctx.config, ctx.folder
    a = c["ascent"]
    screening = ctx.result("screening")
    move = screening.significant
    weights = column_weights(c)  # eq. 7 over every fitted column (the crushing point: [inverse] weights)
    names = response_names(c)
    targets = {r: ctx.result("targets").values[r] for r in names}
    base = {k: v for k, v in (a["base"] or {}).items() if k in move} or None
    if a["method"] == "target":  # (a step table is refused with it at validation)
        plan, runs = _target_path(ctx, screening, targets, weights, base, move)
        _outside_box(ctx, plan)
    else:
        plan = _steepest_path(ctx, screening.anova, targets, weights, base, move)
        runs = simulate(ctx, plan.points())
    folder.write_csv("results.csv", runs)
    ctx.require_ok(runs, "choosing the factorial range")
    sim = runs[names].copy()
    sim.insert(0, "step", runs["run"].to_numpy())
    levels = c["factorial"]["levels"]
    min_span = {m: a["min_span"] * (hi - lo) for m, (lo, hi) in c.factors.items() if m in plan.moving}
    result = choose_range(plan, sim, levels=levels, min_span=min_span, bounds=a["limits"])
    steps = columns.from_ascent(result.table, names)
    folder.write_csv("steps.csv", steps)
    folder.write_text("plan.txt", plan.to_text() + "\n")
    chosen = _decide_range(ctx, plan, result, levels)
    return AscentOutcome(runs, steps, chosen["levels"], {k: float(v) for k, v in plan.held.items()},
                         result.best_step, chosen["value"])


def _steepest_path(ctx: "StageContext", anova, targets, weights, base, move) -> "AscentPlan":
    """The paper's path: steps given in the config, or the factor with the largest component
    moving ``step_fraction`` of its half range per step."""
    from ...doe.ascent import steepest_ascent_path

    c = ctx.config
    a = c["ascent"]
    factors = screening_stage.factors(c)
    if a["step"]:
        missing = [m for m in move if m not in a["step"]]
        if missing:
            raise ConfigError(f"{c.path} [ascent] step: no step for the moving factor '{missing[0]}' "
                              f"(moving: {', '.join(move)}).")
        plan = steepest_ascent_path(anova, factors, targets, weights, n_steps=a["steps"], move=move,
                                    base=base, step_size={m: a["step"][m] for m in move})
        ctx.decide("step", {m: a["step"][m] for m in move}, False, "set in the config ([ascent] step)")
        return plan
    probe = steepest_ascent_path(anova, factors, targets, weights, n_steps=a["steps"], move=move, base=base)
    ref = str(probe.step_coded.abs().idxmax())
    half = {f.name: f.half_range for f in factors}[ref]
    return steepest_ascent_path(anova, factors, targets, weights, n_steps=a["steps"], move=move, base=base,
                                step_factor=ref, step_size=a["step_fraction"] * half)


def _target_path(ctx: "StageContext", screening, targets, weights, base, move) -> "tuple[AscentPlan, pd.DataFrame]":
    """The target-directed path, extended while its last step is still the best.

    The screening models are refitted to ln Y for ``scale = "log"`` (power laws); on the linear
    scale they are the screening's own. The path is simulated ``steps`` at a time; while the
    least eq. 7 error is at its last step it grows by ``steps - 1`` more steps of the same
    spacing, up to ``max_steps`` (the first steps and their stored runs are unchanged). Steps past
    the first run that is not ok are dropped.
    """
    from ...doe.ascent import target_path
    from ...doe.objective import weighted_relative_error
    from ..responses import simulate, stage_runs

    c = ctx.config
    a = c["ascent"]
    names = list(weights)
    fit = _log_models(c, stage_runs(ctx, "screening"), names) if a["scale"] == "log" else screening.anova
    factors = screening_stage.factors(c)
    n, spacing = a["steps"], a["reach"] / (a["steps"] - 1)
    T = np.array([targets[r] for r in names])
    w = np.array([weights[r] for r in names])
    while True:
        plan = target_path(fit, factors, targets, weights, base=base, n_steps=n, spacing=spacing, move=move,
                           limits=a["limits"], scale=a["scale"])
        runs = simulate(ctx, plan.points())
        ok = (runs["status"] == "ok").to_numpy()
        n_ok = int(np.argmin(ok)) if not ok.all() else len(runs)
        if n_ok < len(runs):
            if n_ok >= 2:  # else require_ok names the failing run
                runs = _cut(ctx, plan, runs, n_ok)
            break
        err = weighted_relative_error(runs[names].to_numpy(float), T, w)
        if int(np.argmin(err)) < len(err) - 1 or n >= a["max_steps"]:
            break
        n = min(n + a["steps"] - 1, a["max_steps"])
        ctx.log("ascent-extended", steps=n, reason="least error at the last step")
    if n > a["steps"]:
        ctx.decide("path_length", n, True,
                   f"extended to {n} steps while the least error was at the last step (max_steps {a['max_steps']})")
    return plan, runs


def _outside_box(ctx: "StageContext", plan: "AscentPlan") -> None:
    """Say, before the factorial is spent, when the screening models meet the targets outside the
    screening box (the path then walks out of it, as far as ``[ascent] limits`` allow)."""
    from ...core.parameters import PARAMETERS

    out = []
    for k, v in (plan.meeting or {}).items():
        lo, hi = ctx.config.factors[k]
        if not lo <= v <= hi:
            sym = PARAMETERS[k].symbol if k in PARAMETERS else k
            out.append(f"{k} ({sym}) = {v:.4g} {'above its high' if v > hi else 'below its low'} "
                       f"{hi if v > hi else lo:.4g}")
    if out:
        from ..granule import ascent_sentence

        ctx.tell("the screening models meet the targets outside the screening box, at " + ", ".join(out)
                 + "; the ascent walks out of the box toward it, as far as [ascent] limits allow."
                 + ascent_sentence(ctx.config.model, plan.meeting, ctx.config["ascent"]["limits"]))
        ctx.decide("outside_box", {k: plan.meeting[k] for k in plan.meeting}, True,
                   "the screening models meet the targets outside the [factors] box")


def _log_models(c, runs: "pd.DataFrame", names: list[str]):
    """The screening models of ln Y (power laws in the factors) of each fitted column, for the
    log-scale target path."""
    from ...doe.anova import screening_anova

    d = screening_stage.design(c)
    alpha = c["screening"]["alpha"]
    return {r: screening_anova(d, np.log(runs[r].to_numpy(float)), alpha=alpha, response_name=r)
            for r in names}


def _cut(ctx: "StageContext", plan: "AscentPlan", runs: "pd.DataFrame", n_ok: int) -> "pd.DataFrame":
    """Drop the steps from the first run that is not ok on (the plan keeps its first ``n_ok``)."""
    r = runs.iloc[n_ok]
    plan.steps = plan.steps.iloc[:n_ok].copy()
    plan.coded_steps = plan.coded_steps.iloc[:n_ok].copy()
    plan.notes.append(f"Path cut after step {n_ok}: step {n_ok + 1} is {r['status']} "
                      f"({r['message'] or 'no message'}).")
    ctx.decide("path_cut", n_ok, True, plan.notes[-1])
    return runs.iloc[:n_ok].copy()


def _decide_range(ctx: "StageContext", plan: "AscentPlan", result, levels: int) -> dict:
    """The factorial's range: the steps bracketing the targets, or ``[ascent] factorial_range``."""
    fr = ctx.config["ascent"]["factorial_range"]
    auto = {k: list(v) for k, v in result.range.items()}
    if fr:
        lv = {k: [float(v) for v in np.linspace(lo, hi, levels)] for k, (lo, hi) in fr.items()}
        return ctx.decide("factorial_range", {k: list(v) for k, v in fr.items()}, False,
                          "set in the config ([ascent] factorial_range)", levels=lv, held=plan.held,
                          best_step=result.best_step, automatic_value=auto)
    return ctx.decide("factorial_range", auto, True, result.notes[0] if result.notes else "steps bracketing the targets",
                      levels=result.levels, held=plan.held, best_step=result.best_step, window=list(result.window),
                      notes=result.notes)


def table(folder: "StageFolder") -> "pd.DataFrame":
    """The steps with their responses and errors (``steps.csv``)."""
    return folder.csv("steps.csv")


STAGE = Stage("ascent", run=run, load=AscentOutcome.load, needs=("targets", "screening"),
              config=("ascent", "factors", "screening.design", "screening.runs", "screening.alpha", "factorial.levels", "inverse.weights",
                      "model", "engine", "series", "target.features"),
              table=table, used=method_is("paper"), doc="path toward the targets and the factorial's range")

"""Stage ``surrogate``: the PSO-BP network on the factorial runs, compared with the baselines by
k-fold cross-validation, and the surrogate the inverse uses (paper Fig. 6-7).

Reads ``[surrogate]`` and the seed; needs the ascent (the factors) and the factorial (its ok runs,
exact, from the store). Writes ``model.json`` (the PSO-BP network, always), ``comparison.csv``,
``hidden_trials.csv`` (when the hidden size is chosen), ``predictions.csv`` (each run's split and
the network's predictions), ``<kind>.json`` (the chosen surrogate when it is not PSO-BP) and
``decision.json`` (``surrogate``, with its ``file``).

With ``[target] features`` or test series the surrogates have one output per fitted column
(:func:`bondcal.study.responses.response_names`), each in its unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ... import columns
from ...columns import column_unit
from ...core.errors import InputFileError
from ..stage import Stage, method_is

if TYPE_CHECKING:
    import pandas as pd

    from ...surrogate.base import SurrogateBase
    from ..files import StageFolder
    from ..stage import StageContext

NETWORK = "model.json"


@dataclass
class SurrogateOutcome:
    """The surrogates of a study.

    Attributes
    ----------
    document : dict
        ``model.json`` as written (the PSO-BP network: structure, metrics, training record).
    comparison : DataFrame
        The cross-validation of the surrogates (``kind`` + the columns of
        :func:`bondcal.surrogate.compare_surrogates`).
    chosen : str
        The surrogate kind the inverse uses; ``file`` its model file in the stage folder.
    hidden_trials, predictions : DataFrame or None
    folder : StageFolder
        Where the model files are (:meth:`network`, :meth:`model` load them).
    training_runs : int or None
        Runs the surrogates learnt from (known when the stage has just run).
    """

    document: dict | None
    comparison: "pd.DataFrame | None"
    chosen: str | None
    file: str | None
    hidden_trials: "pd.DataFrame | None" = None
    predictions: "pd.DataFrame | None" = None
    folder: "StageFolder | None" = None
    training_runs: int | None = None

    def summary(self) -> dict[str, Any]:
        return {"training_runs": self.training_runs, "chosen": self.chosen}

    def network(self) -> "SurrogateBase":
        """The PSO-BP network, loaded from ``model.json``."""
        from ...surrogate import load_surrogate

        return load_surrogate(self.folder.path(NETWORK))

    def model(self) -> "SurrogateBase":
        """The chosen surrogate, loaded from its file."""
        from ...surrogate import load_surrogate

        return load_surrogate(self.folder.path(self.file or NETWORK))

    @classmethod
    def load(cls, folder: "StageFolder") -> "SurrogateOutcome":
        dec = folder.decision("surrogate") or {}
        return cls(folder.json(NETWORK), folder.csv("comparison.csv"), dec.get("value"), dec.get("file", NETWORK),
                   folder.csv("hidden_trials.csv", required=False), folder.csv("predictions.csv", required=False),
                   folder)


def _settings(ctx: "StageContext", n_factors: int, n_outputs: int) -> tuple[dict, dict]:
    """Constructor parameters per kind: for the final fit, and inside the cross-validation."""
    s, seed = ctx.config["surrogate"], ctx.config.seed
    net = {"pso_particles": s["particles"], "pso_iterations": s["iterations"], "max_epochs": s["epochs"],
           "split": tuple(s["split"]), "seed": seed, "hidden": s["hidden"] or "auto", **s["options"]}
    params = {"pso-bp": dict(net), "bp": {k: v for k, v in net.items() if not k.startswith("pso_")}}
    cv = {k: {**v, "hidden": v["hidden"] if v["hidden"] != "auto" else _cv_hidden(n_factors, n_outputs)} for k, v in params.items()}
    return params, cv


def _cv_hidden(n_inputs: int, n_outputs: int) -> int:
    """Hidden size inside the cross-validation when the final network chooses its own (eq. 4 with
    z = 4: the middle of the paper's trials; trying all ten sizes per fold would multiply the
    comparison's cost by ten)."""
    return int(round(math.sqrt(n_inputs + n_outputs) + 4))


def run(ctx: "StageContext") -> SurrogateOutcome:
    from ...core.parameters import PARAMETERS
    from ...surrogate import compare_surrogates, make_surrogate, save_surrogate
    from ..responses import response_names, stage_runs

    s, seed, folder = ctx.config["surrogate"], ctx.config.seed, ctx.folder
    names = list(ctx.result("ascent").levels)
    resp = response_names(ctx.config)
    runs = stage_runs(ctx, "factorial")
    ok = runs[(runs["status"] == "ok") & np.isfinite(runs[resp].to_numpy(float)).all(axis=1)].reset_index(drop=True)
    if len(ok) < 10:
        raise InputFileError(f"stage 'surrogate': only {len(ok)} factorial runs are ok (with every fitted column); "
                             f"at least 10 are needed.")
    X, Y = ok[names], ok[resp]
    params, cv = _settings(ctx, len(names), len(resp))
    kinds = ["pso-bp"] + [b for b in s["baselines"] if b != "pso-bp"]
    comp = compare_surrogates(X, Y, kinds=kinds, k=min(s["folds"], len(ok)), seed=seed, factor_names=names,
                              response_names=resp, params=cv)
    folder.write_csv("comparison.csv", comp.reset_index())
    # the paper's network, trained on the split (report: structure, R per split, Fig. 6-7)
    model = make_surrogate("pso-bp", **params["pso-bp"]).fit(
        X, Y, factor_names=names, response_names=resp,
        factor_units=[PARAMETERS[k].unit for k in names], response_units=[column_unit(r) for r in resp])
    save_surrogate(model, folder.path(NETWORK))
    trials = getattr(model, "hidden_trials_", None)
    if trials is not None:
        folder.write_csv("hidden_trials.csv", trials)
    pred = _predictions(model, ok, names, resp)
    folder.write_csv("predictions.csv", pred)
    if s["model"]:
        chosen, auto, reason = s["model"], False, "set in the config ([surrogate] model)"
    else:
        chosen, auto, reason = comp.attrs["best"], True, comp.attrs.get("rule", "best cross-validation score")
    file = NETWORK
    if chosen != "pso-bp":
        file = f"{chosen}.json"
        other = make_surrogate(chosen, **params.get(chosen, {"seed": seed} if chosen == "gp" else {}))
        other.fit(X, Y, factor_names=names, response_names=resp)
        save_surrogate(other, folder.path(file))
    ctx.decide("surrogate", chosen, auto, reason, file=file, automatic_value=comp.attrs["best"])
    out = SurrogateOutcome.load(folder)
    out.training_runs = len(ok)
    return out


def _predictions(model, ok: "pd.DataFrame", names: list[str], resp: list[str]) -> "pd.DataFrame":
    """Each training run with its split (train / validation / test) and the network's predictions."""
    pred = ok[names + resp].copy()
    split = np.full(len(ok), "train", dtype=object)
    for part, idx in (getattr(model, "split_", None) or {}).items():
        split[np.asarray(idx, int)] = part
    pred.insert(0, "run", ok["run"].to_numpy())
    pred["split"] = split
    yp = model.predict(ok[names].to_numpy(float))
    for j, r in enumerate(resp):
        pred[columns.series_predicted(r)] = yp[:, j]
    return pred


def table(folder: "StageFolder") -> "pd.DataFrame":
    """The surrogates compared by cross-validation (``comparison.csv``)."""
    return folder.csv("comparison.csv")


STAGE = Stage("surrogate", run=run, load=SurrogateOutcome.load, needs=("ascent", "factorial"),
              config=("surrogate", "study.seed", "series", "target.features"), table=table,
              used=method_is("paper"), doc="PSO-BP network and baselines on the factorial runs; the surrogate for the inverse")

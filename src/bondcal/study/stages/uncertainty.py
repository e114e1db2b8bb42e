"""Stage ``uncertainty``: how well the test pins the calibrated parameters down, how the best error
fell run after run, and whether the target is out of reach (docs/calibration.md).

Runs after the calibration of either ``[calibration] method``:

* ``sequential``: the box is ``[factors]``, the runs are the sequential stage's, the calibrated
  set is its best run;
* ``paper``: the box is the factorial's range (where the inverse searched; the other factors are
  held at the ascent's values), the runs are the factorial's and the verification's, the
  calibrated set is the verified candidate.

It reads ``[calibration]`` (tolerance, spread), ``[inverse] weights``, ``[factors]`` and the seed,
and writes:

``posterior.json``
    :class:`bondcal.inference.posterior.PosteriorResult` of the factors: a GP of ln Y fitted to the runs,
    the targets' spread (the repeats' standard error of the mean, ``[calibration] spread``) and
    the packing ensemble's spread (``ensemble_sd_*`` of the runs' diagnostics) in the likelihood,
    sampled by emcee. Targets given as values have no spread: their s.d. is taken as
    ``tolerance`` x the value (:func:`target_spreads`). Not written when the posterior cannot be formed (fewer than 3 ok runs):
    ``uncertainty.json`` says why.
``intervals.csv``
    Per parameter: the calibrated value, the posterior median, the 95 % interval, its width as a
    fraction of the box, ``status`` (pinned down, weakly constrained, not identified, or held)
    and the sentence.
``correlation.csv``
    The posterior correlation of the factors (coded units).
``convergence.csv``
    Every distinct run in the order it was planned (``run``, ``stage``, ``run_id``, responses,
    eq. 7) and ``best_rel_error_weighted``, the best verified error so far.
``uncertainty.json``
    ``method``, ``tolerance``, ``calibrated_error``, ``within_tolerance``, ``line`` (the
    out-of-reach sentence of :func:`bondcal.inference.reach.diagnose_reach` when the calibrated error is
    above the tolerance; ``bondcal run`` prints it and exits with status 4), ``diagnosis``, the
    box, the held values and what the posterior used.

:func:`assess` is the stage without the study (a tested, pure function of its inputs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ...columns import REL_ERROR_WEIGHTED, RESPONSE_NAMES
from ...core.errors import BondcalError
from ..ensemble import EnsembleSpread
from ..stage import Stage

if TYPE_CHECKING:
    import pandas as pd

    from ...inference.posterior import PosteriorResult
    from ..files import StageFolder
    from ..stage import StageContext
    from .targets import TargetsOutcome

BEST = "best_rel_error_weighted"


@dataclass
class UncertaintyOutcome:
    """The uncertainty of the calibrated parameters and the reach of the target.

    Attributes
    ----------
    posterior : PosteriorResult or None
    intervals : DataFrame
        ``factor``, ``symbol``, ``calibrated``, ``median``, ``ci95_low``, ``ci95_high``,
        ``width_fraction``, ``status``, ``sentence`` (SI).
    correlation : DataFrame or None
        ``factor`` + one column per factor.
    convergence : DataFrame
        ``run``, ``stage``, ``run_id``, ``status``, responses, ``rel_error_weighted``,
        ``best_rel_error_weighted``.
    info : dict
        ``uncertainty.json``.
    """

    posterior: "PosteriorResult | None"
    intervals: "pd.DataFrame | None"
    correlation: "pd.DataFrame | None"
    convergence: "pd.DataFrame | None"
    info: dict | None

    @property
    def out_of_reach(self) -> bool:
        """The calibrated error is above the tolerance."""
        return bool(self.info) and self.info.get("within_tolerance") is False

    @property
    def reachable(self) -> bool:
        """Out of the tolerance, yet the fitted effects meet the targets inside the box: more runs
        (a larger budget) should get there."""
        return bool(((self.info or {}).get("diagnosis") or {}).get("reachable_in_model"))

    @property
    def line(self) -> str | None:
        """The out-of-reach sentence (None within the tolerance)."""
        return (self.info or {}).get("line")

    def summary(self) -> dict[str, Any]:
        info = self.info or {}
        return {"calibrated_error": info.get("calibrated_error"), "within_tolerance": info.get("within_tolerance"),
                "posterior": (info.get("posterior") or {}).get("ok")}

    def save(self, folder: "StageFolder") -> None:
        if self.posterior is not None:
            folder.write_json("posterior.json", self.posterior.to_dict())
        else:
            folder.remove("posterior.json")
        folder.write_csv("intervals.csv", self.intervals)
        if self.correlation is not None:
            folder.write_csv("correlation.csv", self.correlation)
        else:
            folder.remove("correlation.csv")
        folder.write_csv("convergence.csv", self.convergence)
        folder.write_json("uncertainty.json", self.info)

    @classmethod
    def load(cls, folder: "StageFolder") -> "UncertaintyOutcome":
        from ...inference.posterior import PosteriorResult

        info = folder.json("uncertainty.json")
        post = None
        doc = folder.json("posterior.json", required=bool(info and (info.get("posterior") or {}).get("ok")))
        if isinstance(doc, dict):
            try:
                post = PosteriorResult.from_dict(doc)
            except (BondcalError, KeyError, TypeError, ValueError) as exc:
                folder.corrupt("posterior.json", f"is not a bondcal posterior ({exc})")
        return cls(post, folder.csv("intervals.csv", columns=("factor", "status")),
                   folder.csv("correlation.csv", required=False), folder.csv("convergence.csv", columns=("run",)),
                   info)


def convergence(runs: "list[tuple[str, pd.DataFrame]]", targets: dict[str, float], weights,
                names=RESPONSE_NAMES) -> "pd.DataFrame":
    """Every distinct run in planning order with its eq. 7 error and the best error so far.

    ``runs``: (stage, its runs) in pipeline order; a point planned by two stages was simulated
    once and counts once, where it was first planned. ``names``: the response columns (with test
    series ``<series>:<response>``), ``weights`` in their order.
    """
    import pandas as pd

    from ..scoring import eq7

    names = list(names)
    cols = ["run", "stage", "run_id", "status", *names, REL_ERROR_WEIGHTED]
    parts = [df.assign(stage=stage) for stage, df in runs if df is not None]
    if not parts:
        out = pd.DataFrame(columns=cols)
    else:
        every = pd.concat([p[["stage", "run_id", "run_key", "status", *names]] for p in parts],
                          ignore_index=True).drop_duplicates("run_key").reset_index(drop=True)
        every[names] = every[names].astype(float)
        every[REL_ERROR_WEIGHTED] = eq7(every, targets, weights, names)
        every.insert(0, "run", np.arange(1, len(every) + 1))
        out = every[cols]
    e = out[REL_ERROR_WEIGHTED].to_numpy(float)
    out[BEST] = np.fmin.accumulate(np.where(np.isfinite(e), e, np.inf)) if len(e) else e
    out[BEST] = out[BEST].replace(np.inf, np.nan)
    return out


def target_spreads(targets: "TargetsOutcome", tolerance: float, features=RESPONSE_NAMES) -> dict:
    """:class:`bondcal.inference.posterior.TargetSpread` per response: the repeats' s.d. and count (tester
    curves), or, for targets given as values (no spread known), ``tolerance`` x the value as the
    s.d. of one value: the intervals are then where the model meets the targets within about the
    tolerance the calibration accepts. One usable curve has no spread either, so it counts as a
    value. ``features``: ``[target] features`` (each beyond the crushing point with its s.d. and
    the curves that define it)."""
    from ...inference.posterior import TargetSpread

    if targets.series:  # each series' spread, by its columns
        from ...columns import series_column

        return {series_column(n, r): v for n, t in targets.series.items()
                for r, v in target_spreads(t, tolerance, features).items()}
    if targets.detail is not None and int(targets.detail.n) >= 2:
        out = TargetSpread.from_targets(targets.detail)
        std, counts = targets.std or {}, targets.n or {}
        out |= {f: TargetSpread(float(targets.values[f]), float(std.get(f) or 0.0), int(counts.get(f) or 1))
                for f in features if f not in out}
        return {f: out[f] for f in features}
    std = targets.std or {}
    n = int(targets.n_curves or 0)
    if n > 1 and all(std.get(r) for r in features):
        return {r: TargetSpread(float(targets.values[r]), float(std[r]), n) for r in features}
    return {r: TargetSpread(float(targets.values[r]), tolerance * abs(float(targets.values[r])), 1)
            for r in features}


def assess(method: str, box: dict[str, tuple[float, float]], held: dict[str, float], runs: "pd.DataFrame",
           history: "list[tuple[str, pd.DataFrame]]", targets: "TargetsOutcome", best: dict, *, weights,
           tolerance: float, spread: str = "sem", seed: int = 0,
           diagnostics: list[dict] | dict | None = None,
           reach: "tuple[dict[str, tuple[float, float]], pd.DataFrame] | None" = None,
           names=RESPONSE_NAMES, features=RESPONSE_NAMES) -> UncertaintyOutcome:
    """The uncertainty stage on given inputs.

    Parameters
    ----------
    method : {"paper", "sequential"}
    box : dict
        Factor -> (low, high) SI: the prior of the posterior and the box of the reach diagnosis.
    held : dict
        Factor -> value (SI) of the factors the calibration did not vary.
    runs : DataFrame
        The runs in the box (factor columns, ``status``, responses, ``run_key``).
    history : list of (stage, DataFrame)
        Every run of the calibration, in order (the convergence).
    targets : TargetsOutcome
    best : dict
        The calibrated set (``parameters``, ``rel_error_weighted``).
    weights : sequence
        Eq. 7 weights.
    tolerance : float
        ``[calibration] tolerance`` (fraction).
    spread : {"sem", "sd"}
    seed : int
    diagnostics : list of dict, or dict, optional
        The engine's diagnostics of ``runs`` (the packing ensemble's spread); with test series
        series -> the diagnostics of its runs of ``runs``.
    names : sequence of str, optional
        The response columns (default the responses; with test series ``<series>:<feature>``);
        ``weights`` are in their order.
    features : sequence of str, optional
        ``[target] features`` (default the crushing point): ``names`` are these, or with test
        series these for every series.
    reach : (box, runs), optional
        The box and the runs of the out-of-reach diagnosis (default ``box`` and ``runs``). The
        paper method passes the screening box (grown to wherever the ascent walked) and every
        run of the study, so the line speaks of the box the user gave, not of the factorial's
        narrowed range.
    """
    from ...inference.posterior import posterior

    keys, names = list(box), list(names)
    runs = runs.reset_index(drop=True)
    X = runs[keys].to_numpy(float)
    Y = runs[names].to_numpy(float)
    status = runs["status"].astype(str).tolist()
    wts = dict(zip(names, weights))
    tv = {n: targets.values[n] for n in names}
    post, note = None, "ok"
    pack, n_pack, log_var = packing_spread(Y, names, diagnostics, features)
    try:
        post = posterior(box, X, Y, target_spreads(targets, tolerance, features), status=status,
                         packing_rel_sd=pack or None,
                         n_packings=n_pack, spread=spread, log_var=log_var, seed=seed)
    except BondcalError as exc:
        note = str(exc)
    intervals = _intervals(post, box, held, best)
    corr = None
    if post is not None:
        import pandas as pd

        corr = pd.DataFrame(post.correlation, columns=post.factors)
        corr.insert(0, "factor", post.factors)
    err = float(best["rel_error_weighted"])
    within = err <= tolerance
    line, diag = None, None
    if not within:
        r_box, r_runs = reach if reach is not None else (box, runs)
        r_runs = r_runs.reset_index(drop=True)
        line, diag = _reach(r_box, r_runs[list(r_box)].to_numpy(float), r_runs[names].to_numpy(float),
                            r_runs["status"].astype(str).tolist(), tv, wts, tolerance, err, r_runs)
    info = {"method": method, "tolerance": tolerance, "calibrated_error": err, "within_tolerance": within,
            "line": line, "diagnosis": diag, "box": {k: list(v) for k, v in box.items()}, "held": dict(held),
            "runs": int(len(runs)), "ok_runs": int(sum(s == "ok" for s in status)),
            "posterior": {"ok": post is not None, "note": note, "spread": spread, "packing_rel_sd": pack,
                          "n_packings": n_pack}}
    return UncertaintyOutcome(post, intervals, corr, convergence(history, tv, weights, names), info)


def packing_spread(Y: np.ndarray, names: list[str], diagnostics,
                   features=RESPONSE_NAMES) -> tuple[dict, int, np.ndarray | None]:
    """The packing ensemble's spread in the posterior: ``packing_rel_sd`` (column -> relative
    s.d.), the packings a run averages (median) and ``log_var`` of each run; ``({}, 1, None)``
    without an ensemble.

    ``diagnostics``: the runs' diagnostics (list, columns :data:`RESPONSE_NAMES`), or with test
    series series -> its runs' diagnostics (columns ``<series>:<feature>``, series by series);
    ``features``: the features of each series' columns (``[target] features``).
    """
    from ...inference.posterior import packing_rel_sd_from

    if diagnostics is None:
        return {}, 1, None
    parts = diagnostics if isinstance(diagnostics, dict) else {None: diagnostics}
    k = len(features)
    pack, counts, log_var = {}, [], np.zeros_like(Y)
    for i, diag in enumerate(parts.values()):
        packings = EnsembleSpread.from_diagnostics(diag, features)
        if not packings.any:
            continue
        ens = packings.n > 1
        cols = names[i * k:(i + 1) * k]
        counts += packings.n[ens].tolist()
        pack |= packing_rel_sd_from(Y[ens, i * k:(i + 1) * k], np.nan_to_num(packings.sd[ens]), cols)
        log_var[:, i * k:(i + 1) * k] = packings.log_var(Y[:, i * k:(i + 1) * k])
    if not counts:
        return {}, 1, None
    return pack, int(np.median(counts)), log_var


def _intervals(post, box, held, best) -> "pd.DataFrame":
    import pandas as pd

    from ...core.parameters import PARAMETERS

    params = best.get("parameters", {})
    rows = []
    for k in list(box) + [h for h in held if h not in box]:
        sym = PARAMETERS[k].symbol if k in PARAMETERS else ""
        row = {"factor": k, "symbol": sym or "", "calibrated": float(params.get(k, held.get(k, np.nan)))}
        if k in box and post is not None:
            lo, hi = post.ci95[k]
            row |= {"median": post.median[k], "ci95_low": lo, "ci95_high": hi,
                    "width_fraction": post.width_fraction[k], "status": post.status[k], "sentence": post.sentences[k]}
        elif k in box:
            row |= {"median": np.nan, "ci95_low": np.nan, "ci95_high": np.nan, "width_fraction": np.nan,
                    "status": "no posterior", "sentence": ""}
        else:
            row |= {"median": np.nan, "ci95_low": np.nan, "ci95_high": np.nan, "width_fraction": np.nan,
                    "status": "held", "sentence": f"{sym or k} is held at this value (not calibrated)."}
        rows.append(row)
    return pd.DataFrame(rows, columns=["factor", "symbol", "calibrated", "median", "ci95_low", "ci95_high",
                                       "width_fraction", "status", "sentence"])


def _reach(box, X, Y, status, targets, weights, tolerance, err, runs) -> tuple[str, dict | None]:
    """The out-of-reach line (and the diagnosis) for a calibrated error above the tolerance."""
    from ...inference.reach import diagnose_reach

    head = f"eq. 7 error {100 * err:.3g} % > tolerance {100 * tolerance:.3g} %"
    try:
        diag = diagnose_reach(box, X, Y, targets, status=status, weights=weights, tolerance=tolerance)
    except BondcalError as exc:
        return f"{head}; {exc}", None
    if diag is not None:  # (the reachable-looking case states the numbers itself)
        return (diag.line if diag.reachable_in_model else f"{head}: {diag.line}"), diag.to_dict()
    # a run in the box is within the tolerance, yet the calibrated set is not (the inverse missed it)
    from ..scoring import eq7

    e = eq7(runs, targets, list(weights.values()), list(weights))
    i = int(np.nanargmin(np.where(np.isfinite(e), e, np.inf)))
    return (f"{head}, yet run {runs['run_id'].iloc[i]} is within it ({100 * e[i]:.3g} %): the inverse search on the "
            "surrogate missed it; more [inverse] candidates or another [surrogate] model should find it."), None


def run(ctx: "StageContext") -> UncertaintyOutcome:
    import pandas as pd

    from ...columns import series_column
    from ..responses import column_weights, response_names, stage_runs

    c = ctx.config
    cal = c["calibration"]
    targets = ctx.result("targets")
    names = response_names(c)
    w = column_weights(c)
    keys = ["status", *names, "run_key", "run_id", *(series_column(s.name, "run_key") for s in c.series)]
    reach = None
    if cal["method"] == "sequential":
        seq = ctx.result("sequential")
        box = dict(c.factors)
        held: dict[str, float] = {}
        runs, best = seq.runs, seq.best
        history = [("sequential", seq.runs)]
    else:
        ascent, ver = ctx.result("ascent"), ctx.result("verification")
        box = {k: (min(v), max(v)) for k, v in ascent.levels.items()}
        held = dict(ascent.held or {})
        factorial = stage_runs(ctx, "factorial")
        runs = pd.concat([factorial[[*box, *keys]], ver.runs[[*box, *keys]]],
                         ignore_index=True).drop_duplicates("run_key")
        best = ver.best
        history = [("screening", stage_runs(ctx, "screening")), ("ascent", stage_runs(ctx, "ascent")),
                   ("factorial", factorial), ("verification", ver.runs)]
        every = pd.concat([h[[*c.factors, *keys]] for _, h in history if h is not None],
                          ignore_index=True).drop_duplicates("run_key")
        reach = ({k: (min(lo, float(every[k].min())), max(hi, float(every[k].max()))) for k, (lo, hi) in c.factors.items()},
                 every)
    if c.series:  # every series' columns, each with its spread (docs/series.md)
        diag = {s.name: ctx.diagnostics(runs[series_column(s.name, "run_key")].tolist()) for s in c.series}
    else:
        diag = ctx.diagnostics(runs["run_key"].tolist())
    out = assess(cal["method"], box, held, runs, history, targets, best, weights=[w[n] for n in names],
                 tolerance=cal["tolerance"], spread=cal["spread"], seed=c.seed, diagnostics=diag, reach=reach,
                 names=names, features=c.features)
    out.save(ctx.folder)
    if out.info["posterior"]["note"] != "ok":
        ctx.note(f"no posterior: {out.info['posterior']['note']}")
    if out.line:
        ctx.note(out.line)
    return out


def table(folder: "StageFolder") -> "pd.DataFrame":
    """The calibrated parameters with their 95 % intervals (``intervals.csv``)."""
    return folder.csv("intervals.csv")


STAGE = Stage("uncertainty", run=run, load=UncertaintyOutcome.load,
              needs=("targets", "screening", "ascent", "factorial", "verification", "sequential"),
              config=("calibration", "inverse.weights", "factors", "study.seed", "series", "target.features"),
              table=table,
              doc="posterior of the calibrated parameters (95 % intervals), convergence, out-of-reach diagnosis")

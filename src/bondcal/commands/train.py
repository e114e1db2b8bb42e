"""``bondcal train DATA.csv``: fit a surrogate (PSO-BP by default) to a table of runs."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from . import out_path, seed


def kind_choices() -> tuple[str, ...]:
    """``--model``'s choices: every registered surrogate kind (:data:`bondcal.surrogate.registry.SURROGATES`), and auto."""
    from ..surrogate.registry import SURROGATES

    return (*SURROGATES, "auto")


def __getattr__(name: str):
    if name == "KIND_CHOICES":  # the choices as they are now (a kind may be registered later)
        return kind_choices()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


#: What --hidden, --trainer, --learning-rate and --folds are when not given (``None`` in ``args``:
#: one given to a kind that does not use it is warned of, :func:`unused_options`).
DEFAULTS = {"hidden": "10", "trainer": "lm", "learning_rate": 0.3, "folds": 5}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train a surrogate (PSO-BP network, BP, Gaussian process, quadratic RSM) on runs",
        description="Fit a surrogate mapping factor columns to response columns and save it as "
        "JSON. pso-bp is the paper's method: mapminmax scaling, random 70/15/15 split, PSO "
        "initial weights, Levenberg-Marquardt with early stopping. 'auto' cross-validates every "
        "kind, prints the comparison and keeps the best.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("data", metavar="DATA.csv", help="one row per run: factor and response columns")
    p.add_argument("--factors", required=True, help="factor columns, comma-separated")
    p.add_argument("--responses", required=True, help="response columns, comma-separated")
    p.add_argument("--model", choices=kind_choices(), default="pso-bp", help="surrogate kind")
    p.add_argument("--hidden", default=None, help="hidden neurons of a network, or 'auto' (eq. 4 search); default 10")
    p.add_argument("--trainer", choices=("lm", "gd"), default=None,
                   help="network training: Levenberg-Marquardt (lm, the default) or gradient descent")
    p.add_argument("--learning-rate", type=float, default=None, help="gradient-descent learning rate; default 0.3")
    p.add_argument("--folds", type=int, default=None, help="folds of the cross-validation of --model auto; default 5")
    p.add_argument("--seed", type=seed, default=0, help="seed of split, swarm and starts")
    p.add_argument("--out", default="model.json", type=out_path, help="where to write the trained model (JSON)")
    p.add_argument("--json", action="store_true", help="print a JSON summary instead of text")
    p.add_argument("--plot", default=None, type=out_path, metavar="DIR",
                   help="write regression, relative-error and convergence plots (PNG, SVG) here")
    p.set_defaults(func=run)


def _units(names: list[str]) -> list[str]:
    """Units of parameter-registry keys and standard responses ("" for other names)."""
    from ..core.parameters import PARAMETERS, RESPONSES

    return [PARAMETERS[n].unit if n in PARAMETERS else RESPONSES.get(n, "") for n in names]


def _hidden(text: str):
    from ..core.errors import ConfigError

    if text == "auto":
        return "auto"
    try:
        j = int(text)
    except ValueError:
        j = 0
    if j < 1:
        raise ConfigError(f"--hidden must be 'auto' or a whole number >= 1. Got {text!r} instead.")
    from ..limits import check_count

    check_count(j, "hidden neurons", f"--hidden {text}", "max_hidden", "use fewer")
    return j


def summary_text(model, comparison=None) -> str:
    """Human-readable summary of a trained surrogate (and of the comparison, if any)."""
    lines = []
    if comparison is not None:
        lines.append(f"Cross-validation ({comparison.attrs['rule']}):")
        cols = ["score", "R"] + [c for c in comparison.columns if c.startswith(("R_", "MAPE_pct_"))] + ["fit_seconds"]
        lines.append(comparison[cols].to_string(float_format=lambda v: f"{v:.5g}"))
        lines.append(f"Best: {comparison.attrs['best']}")
        lines.append("")
    m = model.metrics_
    head = f"{model.kind} surrogate of {', '.join(model.response_names_)} on {', '.join(model.factor_names_)}"
    if hasattr(model, "hidden_"):
        j = model.hidden_
        head += f"; network {len(model.factor_names_)}-{j}-{len(model.response_names_)}"
        rec = model.train_record_
        head += f", {len(rec.perf) - 1} epochs ({rec.stop}, best epoch {rec.best_epoch})"
    lines.append(head)
    sets = [s for s in ("train", "validation", "test", "all") if s in m["R"]]
    lines.append(f"{'set':<11}{'n':>5}{'R (pooled)':>13}" + "".join(f"{'R ' + r:>28}" for r in model.response_names_))
    for s in sets:
        r = m["R"][s]
        row = f"{s:<11}{m['n'][s]:>5}{(f'{r:.5f}' if r is not None else '-'):>13}"
        for name in model.response_names_:
            v = m["R_by_output"][s][name]
            row += f"{(f'{v:.5f}' if v is not None else '-'):>28}"
        lines.append(row)
    if any(m["R"][s] is None or None in m["R_by_output"][s].values() for s in sets):
        lines.append("-: R undefined (fewer than 3 runs in the set, whose R is +-1 whatever the fit, or no spread)")
    trials = getattr(model, "hidden_trials_", None)
    if trials is not None:
        lines.append("")
        lines.append("Hidden-layer search (eq. 4), chosen by validation MSE:")
        lines.append(trials.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    return "\n".join(lines)


def unused_options(args, takes: dict[str, Any] | None) -> list[str]:
    """The options given on the command line that the surrogate fitted does not use: ``takes``
    its parameters (``None``: ``--model auto``, which compares every kind); --learning-rate is
    gradient descent's only, --folds ``auto``'s only."""
    flag = {"hidden": "--hidden", "trainer": "--trainer", "learning_rate": "--learning-rate"}
    given = [k for k in flag if getattr(args, k) is not None]
    if takes is None:
        return []
    out = [f"{flag[k]} is not used by the {args.model} surrogate (ignored)." for k in given if k not in takes]
    if "learning_rate" in given and "learning_rate" in takes and (args.trainer or DEFAULTS["trainer"]) != "gd":
        out.append("--learning-rate is used by --trainer gd only (ignored with lm).")
    if args.folds is not None:
        out.append(f"--folds is used by --model auto only (ignored with {args.model}).")
    return out


def run(args) -> int:
    from ..core.errors import ConfigError, check_number
    from ..core.io import jsonable
    from ..doe.tables import read_table, split_names
    from ..surrogate import compare_surrogates, make_surrogate, save_surrogate
    from ..surrogate.registry import SURROGATES
    from . import check_out_path

    check_out_path(args.out, "--out", parents=True, inputs=(args.data,))  # save_surrogate creates the folders
    if args.plot:
        check_out_path(args.plot, "--plot", folder=True)
    factors = split_names(args.factors, "--factors")
    responses = split_names(args.responses, "--responses")
    both = [c for c in responses if c in factors]
    if both:
        raise ConfigError(f"'{both[0]}' is given both as a factor and as a response.")
    unused = unused_options(args, None if args.model == "auto" else SURROGATES[args.model].params())
    args = argparse.Namespace(**{**vars(args), **{k: v for k, v in DEFAULTS.items() if getattr(args, k) is None}})
    hidden = _hidden(args.hidden)
    df = read_table(args.data, [*factors, *responses])
    X, Y = df[factors], df[responses]
    given = {"hidden": hidden, "trainer": args.trainer, "learning_rate": args.learning_rate, "seed": args.seed}
    # each kind gets the options it takes (the networks all four, the GP its seed, the RSM none)
    options = {k: {o: v for o, v in given.items() if o in entry.params()} for k, entry in SURROGATES.items()}
    comparison = None
    kind = args.model
    if kind == "auto":  # --folds named as given (compare_surrogates's line named its 'k' parameter)
        check_number(args.folds, "--folds", "bondcal train", lo=2, hi=len(X), lo_closed=True, hi_closed=True,
                     integer=True)
        comparison = compare_surrogates(X, Y, k=args.folds, seed=args.seed,
                                        params={k: {kk: v for kk, v in o.items() if kk != "seed"}
                                                for k, o in options.items()})
        kind = comparison.attrs["best"]
    model = make_surrogate(kind, **options[kind]).fit(
        X, Y, factors, responses, _units(factors), _units(responses), source=str(args.data)
    )
    path = save_surrogate(model, args.out)
    for line in unused:  # after the fit: a refused table is its one error line ('rsm --learning-rate' said nothing)
        print(f"bondcal train: warning: {line}", file=sys.stderr)
    plots = []
    if args.plot:
        from ..surrogate.plots import plot_all

        plots = [str(p) for p in plot_all(model, args.plot)]
    if args.json:
        doc = {
            "model": str(path),
            "kind": model.kind,
            "factors": factors,
            "responses": responses,
            "hidden": getattr(model, "hidden_", None),
            "metrics": {k: model.metrics_[k] for k in ("n", "R", "R_by_output", "MSE")},
            "stop": getattr(getattr(model, "train_record_", None), "stop", None),
            "plots": plots,
        }
        if comparison is not None:
            doc["comparison"] = {"best": comparison.attrs["best"], "rule": comparison.attrs["rule"],
                                 "table": comparison.reset_index().to_dict(orient="records")}
        trials = getattr(model, "hidden_trials_", None)
        if trials is not None:
            doc["hidden_trials"] = trials.to_dict(orient="records")
        print(json.dumps(jsonable(doc), indent=2))
    else:
        print(summary_text(model, comparison))
        print(f"\nSaved {path}" + (f"; plots in {args.plot}" if plots else ""))
    return 0

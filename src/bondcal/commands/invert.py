"""``bondcal invert model.json --target NAME=VALUE ...``: factor values that meet the targets."""

from __future__ import annotations

import argparse
import json
import sys
import warnings

from . import out_path, seed


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "invert",
        help="inverse calibration on a trained surrogate: candidates that meet measured targets",
        description="Minimise the weighted relative error of the paper's eq. 7 on a surrogate "
        "saved by 'bondcal train', inside the factor box of its training runs, from many starts; "
        "print distinct candidates with predicted responses and errors (as the paper's Table 6).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("model", metavar="MODEL.json", help="surrogate written by 'bondcal train'")
    p.add_argument("--target", action="append", required=True, metavar="NAME=VALUE",
                   help="measured value of a response (repeat for each response)")
    p.add_argument("--weights", default=None,
                   help="weights of the targets: comma-separated in --target order, or NAME=W,... (a target not named has weight 0; default: all equal)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE", help="hold a factor fixed")
    p.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI",
                   help="search range of a factor (default: its training range)")
    p.add_argument("--candidates", type=int, default=5, help="number of distinct candidates")
    p.add_argument("--min-distance", type=float, default=0.1, help="least distance between candidates (coded units)")
    p.add_argument("--starts", type=int, default=20, help="local polishes")
    p.add_argument("--seed", type=seed, default=0, help="seed of the search")
    p.add_argument("--out", default=None, type=out_path, metavar="CSV", help="also write the candidates to this CSV")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--intervals", action="store_true",
                   help="also the 95 %% interval of each factor: the posterior (bondcal.inference.posterior) from the model's "
                        "training runs, the targets' spread and a GP of ln Y; not with --fix")
    p.add_argument("--target-sd", action="append", default=[], metavar="NAME=SD",
                   help="with --intervals: s.d. of a target over its repeats, SI (default 1 %% of the target)")
    p.add_argument("--repeats", type=int, default=1, metavar="N",
                   help="with --intervals: repeats behind each target (the spread is SD / sqrt(N))")
    p.set_defaults(func=run)


def _float(text: str, flag: str, item: str) -> float:
    from ..core.errors import ConfigError

    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"{flag} expects a number in {item!r}. Got {text!r}.") from None


def _pairs(items: list[str], flag: str) -> dict[str, str]:
    from ..core.errors import ConfigError

    out: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"{flag} expects NAME=VALUE, got {item!r}.")
        name, value = (s.strip() for s in item.split("=", 1))
        if name in out:
            raise ConfigError(f"{flag} names '{name}' more than once.")
        out[name] = value
    return out


def _physical(name: str, value: float, flag: str) -> float:
    """``value`` checked against the parameter's own range when ``name`` is a model parameter
    (``bond.radius = -1`` m was searched, with only an "extrapolates" note)."""
    from ..core.parameters import PARAMETERS

    if name in PARAMETERS and PARAMETERS[name].kind == "float":
        PARAMETERS[name].validate(value, flag)
    return value


def run(args) -> int:
    from ..atomic import atomic_write_csv
    from ..columns import RESPONSE_NAMES
    from ..core.errors import ConfigError
    from ..inference.calibrate import CalibrationWarning, invert
    from ..surrogate import load_surrogate
    from . import check_out_path, write_error

    if args.out:
        check_out_path(args.out, "--out", inputs=(args.model,))
    model = load_surrogate(args.model)
    targets = {k: _float(v, "--target", f"{k}={v}") for k, v in _pairs(args.target, "--target").items()}
    for k, v in targets.items():  # a crushing point is positive: -5 N gave a "calibrated" set 1030 % off
        if k in RESPONSE_NAMES and not v > 0:
            raise ConfigError(f"--target {k}={v:g}: a crushing {'load' if k.endswith('_N') else 'displacement'} "
                              f"must be positive.")
    fixed = {k: _physical(k, _float(v, "--fix", f"{k}={v}"), "--fix") for k, v in _pairs(args.fix, "--fix").items()}
    bounds = {}
    for name, text in _pairs(args.bounds, "--bounds").items():
        if ":" not in text:
            raise ConfigError(f"--bounds expects NAME=LO:HI, got {name}={text!r}.")
        if name in fixed:
            raise ConfigError(f"--bounds {name}={text}: '{name}' is held by --fix {name}={fixed[name]:g}; give one of them.")
        lo, hi = text.split(":", 1)
        bounds[name] = tuple(_physical(name, _float(v, "--bounds", f"{name}={text}"), "--bounds") for v in (lo, hi))
    weights = None
    if args.weights is not None:
        if not args.weights.strip():
            raise ConfigError("--weights is empty; give a weight per target, or leave the option out (all equal).")
        parts = [s.strip() for s in args.weights.split(",")]
        if all("=" in s for s in parts):
            weights = {k: _float(v, "--weights", f"{k}={v}") for k, v in _pairs(parts, "--weights").items()}
        else:
            weights = [_float(s, "--weights", args.weights) for s in parts]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)  # printed below, once each
        result = invert(model, targets, weights=weights, bounds=bounds or None, fixed=fixed or None,
                        n_candidates=args.candidates, min_distance=args.min_distance,
                        n_starts=args.starts, seed=args.seed)
    post = _intervals(args, model, targets, bounds, fixed)
    for msg in result.warnings:
        print(f"bondcal invert: warning: {msg}", file=sys.stderr)
    if args.out:
        try:
            atomic_write_csv(args.out, result.candidates)
        except OSError as exc:
            raise write_error(args.out, exc, "the candidates") from None
    if args.json:
        doc = result.to_dict()
        if post is not None:
            doc["intervals"] = {k: {"median": post.median[k], "ci95": list(post.ci95[k]), "status": post.status[k],
                                    "sentence": post.sentences[k]} for k in post.factors}
        print(json.dumps(doc, indent=2))
    else:
        print(result.to_text())
        if post is not None:
            print(f"\n95 % intervals (posterior from the model's {post.diagnostics['n_runs']} training runs):")
            print(post.to_text())
    return 0


def _intervals(args, model, targets, bounds, fixed):
    """The posterior for ``--intervals`` (None without it)."""
    from ..core.errors import ConfigError, check_number
    from ..inference.posterior import from_training_runs

    if not args.intervals:
        if args.target_sd or args.repeats != 1:
            raise ConfigError("--target-sd and --repeats go with --intervals.")
        return None
    if fixed:
        raise ConfigError("--intervals cannot be combined with --fix: the posterior covers every factor of the model.")
    from ..limits import check_count

    check_number(args.repeats, "--repeats", "bondcal invert", lo=1, lo_closed=True, integer=True)
    check_count(args.repeats, "repeats (--repeats)", "bondcal invert", "max_repeats")
    sd = {k: _float(v, "--target-sd", f"{k}={v}") for k, v in _pairs(args.target_sd, "--target-sd").items()}
    for k, v in sd.items():
        if k not in targets:
            raise ConfigError(f"--target-sd names {k!r}, which is not a --target ({', '.join(targets)}).")
        # a spread of 0 would be a likelihood of zero width (it was silently 1e-12): refused
        check_number(v, f"--target-sd {k}", "bondcal invert", lo=0, lo_closed=False)
    return from_training_runs(model, targets, target_sd=sd, repeats=args.repeats, bounds=bounds or None,
                              seed=args.seed)

"""``bondcal ascent SCREENING.csv``: steepest-descent path of the eq.-7 error, or the range it finds."""

from __future__ import annotations

import argparse
import sys

from . import out_path


def _pairs(items, flag: str) -> dict[str, float]:
    from ..core.errors import ConfigError

    out: dict[str, float] = {}
    for t in items or []:
        k, sep, v = t.partition("=")
        k = k.strip()
        if not sep or not k:
            raise ConfigError(f"{flag} must read NAME=VALUE. Got {t!r}.")
        if k in out:
            raise ConfigError(f"{flag} names '{k}' more than once.")
        try:
            out[k] = float(v)
        except ValueError:
            raise ConfigError(f"The value of {flag} {t!r} must be a number. Got {v!r}.") from None
    return out


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "ascent",
        help="steepest-descent path from a screening, or (with --results) the range for the factorial",
        description="From a screening results table: the path along which the first-order models "
        "lower the weighted relative error (paper eq. 7). With --results (the simulated steps): "
        "the best step and the range of steps to use as factorial levels (paper Table 5).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("screening", metavar="SCREENING.csv", help="screening results (factors, responses)")
    p.add_argument("--factors", required=True, help="factor columns, comma-separated")
    p.add_argument("--responses", required=True, help="response columns, comma-separated")
    p.add_argument("--target", action="append", required=True, metavar="NAME=VALUE",
                   help="measured value of a response; one per response")
    p.add_argument("--weight", action="append", metavar="NAME=W",
                   help="eq. 7 weight of a response; repeatable (default: all equal; once one is given, a response without --weight has weight 0)")
    p.add_argument("--alpha", type=float, default=0.05, help="significance level of the screening")
    p.add_argument("--move", default=None, help="factors to move (default: the significant ones)")
    p.add_argument("--hold", default="center", choices=["center", "low", "high"],
                   help="level of the factors that do not move")
    p.add_argument("--base", action="append", metavar="NAME=VALUE",
                   help="natural value of a moving factor at step 1 (default its centre)")
    p.add_argument("--step-factor", default=None, help="factor whose step --step-size sets")
    p.add_argument("--step-size", type=float, default=None,
                   help="natural step of --step-factor (default one coded unit)")
    p.add_argument("--step", action="append", metavar="NAME=DELTA",
                   help="natural step of each moving factor, used as given (overrides --step-size)")
    p.add_argument("--steps", type=int, default=5, help="number of steps including the base")
    p.add_argument("--results", default=None, metavar="STEPS.csv",
                   help="simulated steps (step column optional, responses required)")
    p.add_argument("--levels", type=int, default=4, help="steps in the chosen range (factorial levels)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--out", default=None, type=out_path, metavar="FILE", help="write the step table as CSV")
    p.add_argument("--plot", default=None, type=out_path, metavar="FILE", help="step-error plot (with --results)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..atomic import atomic_write_csv
    from ..core.errors import ConfigError
    from ..doe.ascent import choose_range, steepest_ascent_path
    from ..doe.tables import read_table, split_names
    from . import check_out_path, write_error
    from .anova import screen_file

    for flag, path in (("--out", args.out), ("--plot", args.plot)):
        if path:
            check_out_path(path, flag, inputs=tuple(p for p in (args.screening, args.results) if p))
    from ..limits import check_count

    check_count(args.steps, "steps", f"--steps {args.steps}", advice="ask for fewer steps")
    check_count(args.levels, "levels", f"--levels {args.levels}", advice="ask for fewer levels")
    factors = split_names(args.factors, "--factors")
    responses = split_names(args.responses, "--responses")
    targets = _pairs(args.target, "--target")
    weights = _pairs(args.weight, "--weight") or None
    for t, v in targets.items():
        if v == 0:
            raise ConfigError(f"--target {t}=0: a target of zero has no relative error.")
    res = screen_file(args.screening, factors, responses, [], args.alpha)
    facs = None  # ranges recorded by the screening (min/max of each column)
    move = split_names(args.move, "--move") or None
    steps = _pairs(args.step, "--step") or None
    plan = steepest_ascent_path(
        res, facs, targets, weights=weights, base=_pairs(args.base, "--base") or None,
        step_factor=args.step_factor, step_size=steps if steps else args.step_size,
        n_steps=args.steps, hold=args.hold, move=move,
    )
    if args.results is None:
        print(plan.to_json() if args.json else plan.to_text())
        if args.out:
            try:
                plan.to_csv(args.out)
            except OSError as exc:
                raise write_error(args.out, exc, "the steps") from None
            print(f"steps -> {args.out}", file=sys.stderr)
        if args.plot:
            raise ConfigError("--plot needs --results (the step-error plot shows simulated errors).")
        return 0
    # the header through read_table's checks too (pandas read a 300 MiB file whole before the size
    # limit, and a byte that is not UTF-8 was a traceback)
    df = read_table(args.results, responses, optional=("step",))
    if "step" in df:
        df["step"] = df["step"].astype(int)
    result = choose_range(plan, df, levels=args.levels, where=str(args.results))
    print(result.to_json() if args.json else result.to_text())
    if args.out:
        try:
            atomic_write_csv(args.out, result.table, index=False, float_format="%.10g")
        except OSError as exc:
            raise write_error(args.out, exc, "the table") from None
        print(f"table -> {args.out}", file=sys.stderr)
    if args.plot:
        from ..doe.plots import ascent_error_plot

        ascent_error_plot(result, args.plot)
        print(f"step-error plot -> {args.plot}", file=sys.stderr)
    return 0

"""``bondcal anova RESULTS.csv``: Design-Expert's screening ANOVA of each response."""

from __future__ import annotations

import argparse
import json
import sys

from . import out_path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "anova",
        help="ANOVA of a two-level screening (Plackett-Burman) results table",
        description="First-order ANOVA in coded factors (coded from each factor column's min/max), "
        "as Design-Expert prints it: Model, each factor, Residual, Cor Total; effects, coded "
        "coefficients and t values. Columns outside the model are pooled as error.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("results", metavar="RESULTS.csv", help="one row per run: factors and responses")
    p.add_argument("--factors", required=True, help="factor columns, comma-separated (X1,X2,...)")
    p.add_argument("--responses", required=True, help="response columns, comma-separated")
    p.add_argument("--dummies", default=None, help="dummy columns to report (D1,...,D6)")
    p.add_argument("--alpha", type=float, default=0.05, help="significance level")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.add_argument("--csv", default=None, type=out_path, metavar="OUT", help="write the tables to this CSV")
    p.add_argument("--plot", default=None, type=out_path, metavar="FILE",
                   help="Pareto chart of standardized effects (.png/.svg)")
    p.set_defaults(func=run)


def screen_file(path, factors: list[str], responses: list[str], dummies: list[str], alpha: float):
    """Read a results CSV and return ``{response: ScreeningResult}`` (shared with ``ascent``)."""
    from ..core.errors import ConfigError
    from ..doe.anova import code_factors, screening_anova
    from ..doe.tables import read_table

    both = [c for c in responses if c in factors]
    if both:
        raise ConfigError(f"'{both[0]}' is given both as a factor and as a response.")
    for role, names in (("factor", factors), ("response", responses)):
        clash = [c for c in dummies if c in names]
        if clash:
            raise ConfigError(f"'{clash[0]}' is given both as a {role} and as a dummy column.")
    df = read_table(path, [*factors, *dummies, *responses])
    _, facs = code_factors(df, factors, where=str(path))  # LOW/HIGH from each column's min/max
    return {
        r: screening_anova(df, df[r].to_numpy(), factors=facs, dummies=dummies or None,
                           alpha=alpha, response_name=r, where=str(path))
        for r in responses
    }


def run(args) -> int:
    import pandas as pd

    from ..atomic import atomic_write_csv
    from ..doe.tables import split_names
    from . import check_out_path, write_error

    for flag, path in (("--csv", args.csv), ("--plot", args.plot)):
        if path:
            check_out_path(path, flag, inputs=(args.results,))
    factors = split_names(args.factors, "--factors")
    responses = split_names(args.responses, "--responses")
    dummies = split_names(args.dummies, "--dummies")
    res = screen_file(args.results, factors, responses, dummies, args.alpha)
    if args.json:
        print(json.dumps({r: s.summary() for r, s in res.items()}, indent=2))
    else:
        print("\n\n".join(s.to_text() for s in res.values()))
    if args.csv:
        try:
            atomic_write_csv(args.csv, pd.concat([s.frame() for s in res.values()]), index=False, float_format="%.10g")
        except OSError as exc:
            raise write_error(args.csv, exc, "the tables") from None
        print(f"tables -> {args.csv}", file=sys.stderr)
    if args.plot:
        from ..doe.plots import pareto_chart

        pareto_chart(list(res.values()), args.plot)
        print(f"Pareto chart -> {args.plot}", file=sys.stderr)
    return 0

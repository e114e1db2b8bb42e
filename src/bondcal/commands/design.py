"""``bondcal design KIND --factor NAME=LOW:HIGH ...``: write an experimental design (natural + coded)."""

from __future__ import annotations

import argparse
import sys

from . import out_path, seed


def kind_help() -> dict[str, str]:
    """Design kind -> its line of help: the registry :data:`bondcal.doe.registry.DESIGNS`."""
    from ..doe.registry import DESIGNS

    return {name: kind.doc for name, kind in DESIGNS.items()}


def __getattr__(name: str):
    if name == "KIND_HELP":  # as the registry holds it now (a kind may be registered later)
        return kind_help()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def register(subparsers) -> None:
    kinds = kind_help()
    p = subparsers.add_parser(
        "design",
        help="write a design (Plackett-Burman, factorial, LHS, Sobol, CCD, Box-Behnken) as CSV",
        description="Write an experimental design: a 'run' column, the factors in natural units, "
        "PB dummies, then NAME_coded columns. Kinds: "
        + "; ".join(f"{k}: {v}" for k, v in kinds.items()) + ".",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("kind", choices=sorted(kinds), metavar="KIND", help=", ".join(kinds))
    p.add_argument("--factor", action="append", required=True, metavar="NAME=LOW:HIGH",
                   help="a factor and its range (natural units); repeat for each factor")
    p.add_argument("--levels", type=int, default=None, help="levels per factor (factorial; default 4)")
    p.add_argument("--runs", type=int, default=None,
                   help="runs: 12/20/24 for pb (default 12), points for lhs/sobol (required)")
    p.add_argument("--center", type=int, default=None,
                   help="centre points (ccd: in the factorial block, default 4+4; bbd: default pyDOE's)")
    p.add_argument("--alpha", default=None,
                   help="ccd axial distance: rotatable (the default), orthogonal or a number")
    p.add_argument("--seed", type=seed, default=0, help="random seed (lhs, sobol, run order); the same seed gives the same design")
    p.add_argument("--randomize", action="store_true", help="randomise the run order (seeded)")
    p.add_argument("--out", default=None, type=out_path, metavar="FILE", help="CSV to write (default: stdout)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..core.errors import ConfigError
    from ..doe import designs as D
    from ..doe.registry import DESIGNS, build_design
    from . import check_out_path, write_error

    if args.out:
        check_out_path(args.out, "--out")
    factors = [D.Factor.parse(t) for t in args.factor]
    names = [f.name for f in factors]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"--factor '{dup[0]}' is given more than once.")
    given = {k: v for k, v in (("runs", args.runs), ("levels", args.levels), ("center", args.center),
                               ("alpha", args.alpha), ("randomize", args.randomize or None)) if v is not None}
    des = build_design(args.kind, factors, "bondcal design", seed=args.seed, **given)
    for option in given:  # after the build: a refused design is its one error line
        if not DESIGNS[args.kind].uses(option):  # 'pb --levels 3' gave a 2-level design without a word
            print(f"bondcal design: warning: --{option} is not used by the {args.kind} design (ignored).",
                  file=sys.stderr)
    if args.out:
        try:
            des.to_csv(args.out)
        except OSError as exc:
            raise write_error(args.out, exc, "the design") from None
        print(f"{des.kind}: {des.n_runs} runs x {len(factors)} factors -> {args.out}", file=sys.stderr)
    else:
        des.table().to_csv(sys.stdout, index=False, float_format="%.10g")
    for n in des.notes:
        print(f"note: {n}", file=sys.stderr)
    return 0

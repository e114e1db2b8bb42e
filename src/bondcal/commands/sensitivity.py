"""``bondcal sensitivity STUDY_DIR``: which curve features the factors move, from the stored runs."""

from __future__ import annotations

from ..core.errors import check_number
from . import check_out_path, out_path, write_error


def register(subparsers) -> None:
    from ..core.features import POST_PEAK_WINDOW_M

    p = subparsers.add_parser(
        "sensitivity",
        help="feature x factor sensitivity table from a study's stored runs (which curve features to fit)",
        description="Compute every stored run's curve features (crushing point, secant stiffnesses, work to "
                    "crushing, post-peak drop; docs/features.md) and regress ln(feature) on the factors "
                    "coded over the study's [factors] box: the effect of each factor from the low to the "
                    "high end of the box, its p-value, R^2 and noise per feature, which factors move "
                    "each feature, and which move it at a fixed crushing point. Only reads the study.",
    )
    p.add_argument("dir", metavar="STUDY_DIR", help="the study folder")
    p.add_argument("--csv", type=out_path, metavar="OUT.csv", help="write the table (one row per feature and factor)")
    p.add_argument("--stage", dest="stages", action="append", default=[], metavar="NAME",
                   help="only the runs this stage planned (repeatable; default every stored run)")
    p.add_argument("--max-runs", type=int, default=None, metavar="N",
                   help="at most N runs: the first ok runs by run key, a spread sample whose other curves are "
                        "not read (the report's table is one: docs/report.md); default every run")
    p.add_argument("--alpha", type=float, default=0.05, help="significance level (default 0.05)")
    p.add_argument("--post-peak-window", type=float, default=POST_PEAK_WINDOW_M, metavar="M",
                   help=f"travel after the crushing point for the post-peak drop, in m (default {POST_PEAK_WINDOW_M:g})")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..atomic import atomic_write_csv
    from ..study.sensitivity import study_sensitivity

    check_number(args.alpha, "--alpha", "bondcal sensitivity", lo=0, hi=1)
    check_number(args.post_peak_window, "--post-peak-window", "bondcal sensitivity", lo=0, unit="m")
    if args.max_runs is not None:
        check_number(args.max_runs, "--max-runs", "bondcal sensitivity", lo=1, lo_closed=True, integer=True)
    if args.csv:
        check_out_path(args.csv, "--csv")
    res = study_sensitivity(args.dir, stages=args.stages or None, alpha=args.alpha,
                            post_peak_window_m=args.post_peak_window, max_runs=args.max_runs)
    left = "".join(f", {v} left out ({k})" for k, v in res.skipped.items())
    print(f"sensitivity of the curve features over {res.runs} runs of {args.dir}{left}")
    print(res.table.to_text(res.labels))
    if res.mismatched:
        print(f"{res.mismatched} runs: the stored curve's crushing point is not the stored response "
              f"(packing.ensemble > 1 stores the first packing's curve and the mean response)")
    unmoved = res.table.unmoved()
    print("moved by no factor: " + (", ".join(unmoved) if unmoved else "none"))
    if args.csv:
        try:
            atomic_write_csv(args.csv, res.table.to_csv_frame(), index=False)
        except OSError as exc:
            raise write_error(args.csv, exc, "the table") from None
    return 0

"""``bondcal run STUDY.toml``: run (or resume) a study."""

from __future__ import annotations

import sys

from ..study.stages import STAGES
from . import nonempty


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run", help="run or resume a study (targets ... report)",
        description="Run the study's stages, skipping what is stored; an interrupted run resumes where it stopped. "
                    "Exit status: 0 done; 2 bad input (or a store whose runs are gone); 3 runs pending for an engine that does not simulate "
                    "(external); 4 done, but the calibrated set misses [calibration] tolerance (the target is out "
                    "of reach: one line says which response and which factor); 130 interrupted; 143 terminated (SIGTERM).")
    p.add_argument("config", help="the study's study.toml (or its folder)")
    p.add_argument("--until", metavar="STAGE", help=f"last stage to run ({', '.join(STAGES)})")
    p.add_argument("--from", dest="from_", metavar="STAGE", help="first stage to recompute (and all after it)")
    p.add_argument("--executor", metavar="NAME", type=nonempty, help="local, dask or dask://HOST:PORT (overrides [executor] name)")
    p.add_argument("--workers", type=int, metavar="N", help="cores (local) or Dask workers")
    p.add_argument("--retry-failed", action="store_true", help="simulate again runs stored as failed/unstable/no-crush")
    p.add_argument("--resimulate-missing-curves", action="store_true",
                   help="first simulate again the ok runs whose curve file in curves/ is gone; restore each curve "
                        "whose crushing point is the stored one")
    p.add_argument("--no-magnitude-check", action="store_true",
                   help="go on with a command engine's runs whose values lie 100 times or more from the target and "
                        "from the stored runs (refused by default: a unit slip, kN written as N)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def _build_report(*args, **kwargs):
    """:func:`bondcal.report.build_report`, imported when the report stage runs: it imports
    matplotlib (about 0.8 s), which a config error or an interrupted study never needs."""
    from ..report import build_report

    return build_report(*args, **kwargs)


def run(args) -> int:
    from ..core.errors import check_number
    from ..study import PendingRuns, Study

    if args.workers is not None:
        from ..limits import check_count

        check_number(args.workers, "--workers", "bondcal run", lo=1, lo_closed=True, integer=True)
        check_count(args.workers, "workers (--workers)", "bondcal run", "max_workers")
    study = Study.from_toml(args.config, report=_build_report)  # the report is the last stage
    # a bar on a terminal; in a file or pipe (a batch job's log) a line at each tenth of a campaign
    progress = False if args.no_progress else (True if sys.stderr.isatty() else "lines")
    try:
        summary = study.run(until=args.until, from_=args.from_, executor=args.executor, workers=args.workers,
                            retry_failed=args.retry_failed, progress=progress,
                            resimulate_missing_curves=args.resimulate_missing_curves,
                            magnitude_check=not args.no_magnitude_check)
    except PendingRuns as exc:
        print(f"bondcal run: {exc}", file=sys.stderr)
        return 3
    done = [s for s, v in summary["stages"].items() if v == "done"]
    skipped = [s for s, v in summary["stages"].items() if v == "skipped"]
    print(f"{study.dir}: ran {', '.join(done) or 'nothing'}"
          + (f"; already done: {', '.join(skipped)}" if skipped else "") + f" ({summary['wall_s']:.1f} s)")
    report = study.dir / "report" / "report.html"
    calibrated = "uncertainty" in summary["stages"] or summary["stages"].get("verification") in ("done", "skipped") \
        or summary["stages"].get("sequential") in ("done", "skipped")
    outcome = _print_calibrated(study.dir, "uncertainty" in summary["stages"]) if calibrated else None
    if "report" in summary["stages"] and report.is_file():
        print(f"report: {report}")
    if "uncertainty" in summary["stages"] and outcome is not None and outcome.out_of_reach:
        what = "not reached within the tolerance" if outcome.reachable else "out of reach"
        print(f"bondcal run: the target is {what} (exit status {OUT_OF_REACH}): {outcome.line}", file=sys.stderr)
        return OUT_OF_REACH
    return 0


#: Exit status of a study whose calibrated set misses ``[calibration] tolerance``.
OUT_OF_REACH = 4


def _print_calibrated(study_dir, intervals: bool):
    """The calibrated parameters (with their 95 % intervals when the uncertainty stage has run) and
    responses; returns the uncertainty outcome."""
    from ..study.results import StudyResults

    res = StudyResults(study_dir)
    best = res.best()
    if best is None:
        return None
    unc = res.uncertainty() if intervals else None
    rows = {} if unc is None or unc.intervals is None else {r["factor"]: r for _, r in unc.intervals.iterrows()}
    # the paper's method searches the factorial's (narrowed) range: the statuses are relative to it
    within = ("  (within the factorial's range)" if rows and (unc.info or {}).get("method") == "paper" else "")
    print("calibrated parameters (SI):" + (f"  value, 95 % interval, what the test says{within}" if rows else ""))
    for k, v in best["parameters"].items():
        r = rows.get(k)
        if r is None or r["status"] in ("held", "no posterior"):
            extra = "  (held: not calibrated)" if r is not None and r["status"] == "held" else ""
        else:
            extra = f"  95 % interval [{r['ci95_low']:.4g}, {r['ci95_high']:.4g}]  {r['status']}"
            if not r["ci95_low"] <= v <= r["ci95_high"]:
                lo, hi = (unc.info or {}).get("box", {}).get(k, (v, v))
                # a flat marginal's central interval leaves out the range's outer 2.5 % on each side
                at_edge = hi > lo and min(abs(v - lo), abs(hi - v)) <= 0.05 * (hi - lo)
                extra += (" (outside the interval: the value lies at the range's edge)" if at_edge
                          else " (outside the interval: the best run and the posterior disagree)")
        print(f"  {k} = {v:.6g}{extra}")
    from ..columns import split_series_column

    r = best["responses"]
    series = list(dict.fromkeys(split_series_column(k)[0] for k in r))
    if series != [None]:  # test series: each series' responses
        for s in series:
            mine = {split_series_column(k)[1]: v for k, v in r.items() if split_series_column(k)[0] == s}
            print(f"  -> {s}: {_responses_text(mine)}")
        print(f"  (weighted relative error over every series {100 * best['rel_error_weighted']:.3g} %)")
        return unc
    print(f"  -> {_responses_text(r)} (weighted relative error {100 * best['rel_error_weighted']:.3g} %)")
    return unc


def _responses_text(r: dict) -> str:
    """``crushing displacement 0.45 mm, crushing load 58.7 N`` and any other fitted curve feature
    (``secant_stiffness_50_N_per_m 1.2e+05 N/m``)."""
    from ..core.features import FEATURES

    units = {f.name: f.unit for f in FEATURES if f.unit != "1"}  # a fraction (the post-peak drop) has none
    parts = []
    for k, v in r.items():
        if k == "crushing_displacement_m":
            parts.append(f"crushing displacement {v * 1e3:.4g} mm")
        elif k == "crushing_load_N":
            parts.append(f"crushing load {v:.5g} N")
        else:
            parts.append(f"{k} {v:.4g} {units.get(k, '')}".rstrip())
    return ", ".join(parts)

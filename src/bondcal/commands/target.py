"""``bondcal target``: calibration targets from tester curve files."""

from __future__ import annotations

import argparse
import json
import os
import sys

from ..core.errors import check_number
from . import check_out_path

_OUTLIER_CHOICES = ("iqr", "grubbs", "none")


def register(subparsers) -> None:
    from ..core.crushing import NOISE_FACTOR, SUSTAIN_SAMPLES
    from ..core.features import POST_PEAK_WINDOW_M
    from ..experiment.readers import LAYOUTS

    p = subparsers.add_parser(
        "target",
        help="crushing displacement and load (mean, SD, 95%% CI) from tester curves",
        description="Read load-displacement exports of a universal tester (Instron Bluehill, "
                    "ZwickRoell testXpert, Shimadzu Trapezium, MTS TestSuite, plain CSV/TSV/XLSX), "
                    "find each curve's crushing point and the targets across the repeats.",
    )
    p.add_argument("files", nargs="+", metavar="FILES",
                   help="curve files, folders of them, or glob patterns")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--plot", metavar="PNG", help="draw the curves and crushing points into this file")
    p.add_argument("--csv", metavar="CSV", help="write the per-curve crushing points to this file")
    p.add_argument("--features", action="store_true",
                   help="also every curve feature (secant stiffnesses, work to crushing, post-peak "
                        "drop; docs/features.md) per curve and its mean, SD, n and 95%% CI")
    p.add_argument("--post-peak-window", type=float, default=None, metavar="M",
                   help="travel after the crushing point for the post-peak drop, in m "
                        f"(default {POST_PEAK_WINDOW_M:g}; with --features)")
    p.add_argument("--drop-fraction", type=float, default=0.3, metavar="F",
                   help="relative fall after the peak that marks crushing (default 0.3)")
    p.add_argument("--contact-threshold", type=float, default=0.05, metavar="N",
                   help="force that marks first contact, in N (default 0.05); noise is handled by "
                        "the detector, do not raise this to get above it")
    p.add_argument("--toe-compensation", action="store_true",
                   help="count displacements from the steepest straight part of the loading curve "
                        "extended back to zero force (ASTM D695) instead of from first contact")
    p.add_argument("--tare", action="store_true",
                   help="subtract each curve's baseline force before it rises (an untared load cell); "
                        "off by default, since a preload may be deliberate: an offset is warned of either way")
    p.add_argument("--noise-floor", type=float, default=None, metavar="N",
                   help="load-cell noise (standard deviation) in N (default: estimated per curve)")
    p.add_argument("--noise-factor", type=float, default=NOISE_FACTOR, metavar="K",
                   help="noise floors that the loading level and a drop must exceed "
                        f"(default {NOISE_FACTOR:g})")
    p.add_argument("--sustain-samples", type=int, default=SUSTAIN_SAMPLES, metavar="M",
                   help="samples in a row that the loading and a drop must hold "
                        f"(default {SUSTAIN_SAMPLES})")
    p.add_argument("--outlier", choices=_OUTLIER_CHOICES, default="iqr",
                   help="outlier flag: Tukey 1.5 IQR fences, Grubbs at 5%%, or none (default iqr)")
    p.add_argument("--exclude-outliers", action="store_true",
                   help="leave flagged curves out of the statistics")
    p.add_argument("--layout", choices=LAYOUTS, default="auto", help="file layout (default auto)")
    p.add_argument("--displacement-column", metavar="NAME", help="column name or 1-based number")
    p.add_argument("--force-column", metavar="NAME", help="column name or 1-based number")
    p.add_argument("--displacement-unit", metavar="UNIT", help="m, dm, cm, mm, um (µm) or in (overrides the header)")
    p.add_argument("--force-unit", metavar="UNIT", help="N, daN, kN, cN, mN, lbf, kgf (kp), gf, ozf or kip (overrides the header)")
    p.add_argument("--specimen-column", metavar="NAME",
                   help="column naming the specimen of each row (one file, several repeats)")
    p.add_argument("--delimiter", metavar="CHAR", help="field delimiter (default: sniffed; \\t for tab)")
    p.add_argument("--encoding", metavar="NAME", help="text encoding (default: detected)")
    p.add_argument("--crosshead-speed", metavar="SPEED",
                   help="for files with time and force but no displacement: the travel is this speed x the "
                        "time since the curve's first sample; with its unit: 0.05mm/s, 3mm/min or 5e-5m/s")
    p.add_argument("--specimen-height", metavar="LENGTH",
                   help="for files whose travel is a strain (Strain (%%)): the specimen's initial height, with its "
                        "unit (3.98mm; a granule between platens: its diameter); the travel is strain x height")
    p.add_argument("--time-column", metavar="NAME",
                   help="the time column (name or 1-based number), for a file with several; with "
                        "--crosshead-speed the travel is made from it")
    p.add_argument("--time-unit", metavar="UNIT", help="s, ms, min or h (overrides the header; with --crosshead-speed)")
    p.add_argument("--decimal", choices=(",", "."),
                   help="the decimal mark, for files whose cells do not show it ('1,234'); cells that "
                        "contradict it are refused (default: read from the cells)")
    p.set_defaults(func=run)


def _rich_table(result):
    from rich.table import Table

    from ..experiment.targets import spread_note, spread_text

    t = Table(title=f"Crushing targets from {len(result.per_curve)} curves", title_justify="left")
    t.add_column("curve")
    t.add_column("displacement (mm)", justify="right")
    t.add_column("load (N)", justify="right")
    t.add_column("outlier", justify="center")
    for r in result.per_curve.itertuples(index=False):
        t.add_row(str(r.name), f"{r.crushing_displacement_m * 1e3:.3f}", f"{r.crushing_load_N:.3f}",
                  "[red]yes[/red]" if r.outlier else "")
    t.add_section()
    t.add_row(f"[bold]mean (n = {result.n})[/bold]", f"[bold]{result.displacement_m * 1e3:.3f}[/bold]",
              f"[bold]{result.load_N:.3f}[/bold]", "")
    t.add_row("standard deviation", spread_text(result.std_displacement_m * 1e3, ".3f"),
              spread_text(result.std_load_N, ".3f"), "")
    (dl, dh), (fl, fh) = result.ci95_displacement_m, result.ci95_load_N
    t.add_row("95% CI of the mean", f"{spread_text(dl * 1e3, '.3f')} .. {spread_text(dh * 1e3, '.3f')}",
              f"{spread_text(fl, '.2f')} .. {spread_text(fh, '.2f')}", "")
    note = spread_note(result.n, (dl, fl))
    if note:
        t.caption = note
    return t


def _rich_features(result):
    from rich.table import Table

    from ..core.features import FEATURES
    from ..experiment.targets import spread_text

    t = Table(title=f"Curve features from {len(result.per_curve)} curves (SI)", title_justify="left")
    t.add_column("feature")
    t.add_column("unit")
    for col in ("mean", "SD", "n", "95% CI of the mean"):
        t.add_column(col, justify="right")
    for r, feat in zip(result.features.itertuples(index=False), FEATURES):
        t.add_row(feat.name, feat.unit, f"{r.mean:.5g}", spread_text(r.sd, ".3g"), str(r.n),
                  f"{spread_text(r.ci95_low, '.5g')} .. {spread_text(r.ci95_high, '.5g')}")
    return t


def _check_outputs_are_not_inputs(args: argparse.Namespace, curves) -> None:
    """Refuse ``--csv`` or ``--plot`` naming one of the curve files read, by a link too (symbolic,
    or hard: a path of its own): writing it would replace the measurement (``bondcal target
    run.csv --csv run.csv``)."""
    from ..core.errors import ConfigError
    from ..experiment.readers import file_identity

    read = {file_identity(c.source) for c in curves}
    for flag in ("csv", "plot"):
        out = getattr(args, flag)
        if out and file_identity(out) in read:
            raise ConfigError(f"--{flag} {out} is one of the curve files read; writing it would replace "
                              f"the measurement: give another file.")


def _height(text: str | None) -> float | None:
    """``--specimen-height`` in m (None when not given); one line for a height without its unit."""
    from ..experiment.readers import length_m

    return _quantity(text, length_m, "--specimen-height")


def _speed(text: str | None) -> float | None:
    """``--crosshead-speed`` in m/s (None when not given); one line for a speed without its unit."""
    from ..experiment.readers import speed_m_per_s

    return _quantity(text, speed_m_per_s, "--crosshead-speed")


def _quantity(text: str | None, parse, flag: str) -> float | None:
    """``parse(text)`` in SI units, None when ``text`` is; its ValueError as one line naming ``flag``."""
    if text is None:
        return None
    from ..core.errors import ConfigError

    try:
        return parse(text)
    except ValueError as exc:
        raise ConfigError(f"{flag} {exc}") from None


def _check_options(args: argparse.Namespace) -> None:
    """One line for an option out of range (the bounds of a study's ``[target]`` keys), an empty
    output path or an empty unit or encoding (they were taken as not given: no file, no unit)."""
    from ..core.crushing import MAX_FORCE_OPTION_N, MAX_NOISE_FACTOR
    from ..core.errors import ConfigError

    who = "bondcal target"
    check_number(args.drop_fraction, "--drop-fraction", who, lo=0, hi=1)
    check_number(args.contact_threshold, "--contact-threshold", who, lo=0, hi=MAX_FORCE_OPTION_N, hi_closed=True,
                 unit="N")
    check_number(args.noise_factor, "--noise-factor", who, lo=0, hi=MAX_NOISE_FACTOR, hi_closed=True)
    check_number(args.sustain_samples, "--sustain-samples", who, lo=1, lo_closed=True, integer=True)
    if args.noise_floor is not None:
        check_number(args.noise_floor, "--noise-floor", who, lo=0, lo_closed=True, hi=MAX_FORCE_OPTION_N,
                     hi_closed=True, unit="N")
    if args.features and args.post_peak_window is not None:
        check_number(args.post_peak_window, "--post-peak-window", who, lo=0, hi=1, hi_closed=True, unit="m")
    for flag in ("csv", "plot", "encoding", "displacement_unit", "force_unit", "time_unit"):
        value = getattr(args, flag)
        if value is not None and not value.strip():
            raise ConfigError(f"--{flag.replace('_', '-')} is empty; give a value or leave the option out.")
    for flag in ("csv", "plot"):
        if getattr(args, flag):
            check_out_path(getattr(args, flag), f"--{flag}")


def run(args: argparse.Namespace) -> int:
    from ..core.features import POST_PEAK_WINDOW_M
    from ..experiment import compute_targets, plot_targets, read_curves

    _check_options(args)
    drop, contact = args.drop_fraction, args.contact_threshold
    curves = read_curves(args.files, layout=args.layout, displacement_column=args.displacement_column,
                         force_column=args.force_column, displacement_unit=args.displacement_unit,
                         force_unit=args.force_unit, specimen_column=args.specimen_column,
                         delimiter=args.delimiter, encoding=args.encoding,
                         crosshead_speed_m_per_s=_speed(args.crosshead_speed), time_unit=args.time_unit,
                         decimal=args.decimal, time_column=args.time_column,
                         specimen_height_m=_height(args.specimen_height))
    _check_outputs_are_not_inputs(args, curves)
    window = POST_PEAK_WINDOW_M if args.post_peak_window is None else args.post_peak_window
    result = compute_targets(curves, drop_fraction=drop, contact_threshold_N=contact,
                             outlier=None if args.outlier == "none" else args.outlier,
                             exclude_outliers=args.exclude_outliers,
                             toe_compensation=args.toe_compensation, noise_floor_N=args.noise_floor,
                             noise_factor=args.noise_factor, sustain_samples=args.sustain_samples,
                             features=args.features, post_peak_window_m=window,
                             tare=args.tare)
    from ..experiment.targets import warning_lines
    from ..study.template import mixed_examples

    mixed = mixed_examples([p for p in args.files if os.path.isfile(p)])
    lines = [mixed] if mixed else []
    if args.post_peak_window is not None and not args.features:  # it changed nothing, without a word
        lines.append("--post-peak-window is used with --features only (ignored).")
    for line in lines + list(warning_lines(result.warnings, "--json lists them all")):
        print(f"bondcal target: warning: {line}", file=sys.stderr)  # on stderr: --json stays clean
    if args.csv:
        from ..atomic import atomic_write_csv
        from . import write_error

        try:
            atomic_write_csv(args.csv, result.per_curve, index=False)  # a full disk keeps the old table
        except OSError as exc:
            raise write_error(args.csv, exc, "the per-curve table") from None
    if args.plot:
        plot_targets(result, curves, args.plot)
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    elif sys.stdout.isatty():
        from rich.console import Console

        from ..experiment.targets import settings_line

        Console().print(_rich_table(result))
        Console().print(settings_line(result.settings), highlight=False)
        if result.features is not None:
            Console().print(_rich_features(result))
    else:
        print(result.to_text())
    return 0

"""``bondcal export DIR``: every stored run, each stage's results and the calibrated set as CSV."""

from __future__ import annotations

from pathlib import Path

from . import out_path


def register(subparsers) -> None:
    p = subparsers.add_parser("export", help="write a study's runs as CSV files",
                              description="Write runs.csv (every stored simulation), <stage>_results.csv and, once the "
                                          "study has one, calibrated_parameters.csv (the calibrated set, as the "
                                          "report tables it).")
    p.add_argument("dir", help="the study folder")
    p.add_argument("--out", type=out_path, help="output folder (default DIR/export)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..study.store import Store, refuse_links_under

    d = Path(args.dir)
    if d.is_file():
        d = d.parent
    from . import check_out_path

    if args.out:
        check_out_path(args.out, "--out", folder=True)
    else:
        refuse_links_under(d, "export")  # never through a link into another folder or file
    out = Path(args.out) if args.out else d / "export"
    with Store.open(d, readonly=True) as store:
        paths = store.export_csv(out)
    tables = {p: p.name.removesuffix("_results.csv") for p in paths}
    tables.update(_write_calibrated(d, out))
    for p in tables:
        print(p)
    _note_not_current(d, tables)
    return 0


def _write_calibrated(d: Path, out: Path) -> dict[Path, str]:
    """Write ``calibrated_parameters.csv``, the study's calibrated set as the report tables it
    (value, unit, 95 % interval, status, EDEM field: ``bondcal.report.calibrated.calibrated_rows``);
    return ``{path: the stage it comes from}``, empty while the study has none (an earlier export's
    file is then removed)."""
    import sys

    import pandas as pd

    from ..atomic import atomic_write_text
    from ..core.errors import InputFileError
    from ..report.calibrated import calibrated_rows
    from ..spreadsheet import csv_text
    from ..study.results import StudyResults

    res = StudyResults(d)
    stage = "sequential" if res.setup.method == "sequential" else "verification"
    path = out / "calibrated_parameters.csv"
    best = res.best()
    try:
        rows = calibrated_rows(res, best) if best is not None else None
    except (TypeError, ValueError, AttributeError) as exc:  # a hand-edited best.json: the runs still export
        print(f"bondcal export: note: {d / 'stages' / stage / 'best.json'}: the calibrated set does not read "
              f"({exc}); {path.name} is not written", file=sys.stderr)
        rows = None
    try:
        if rows is None:
            path.unlink(missing_ok=True)  # an earlier export's set is not this study's now
            why = res.problems_of(stage) if best is None else []
            if why:  # a stage done for an earlier study.toml shows nothing, as in the report
                print(f"bondcal export: note: no {path.name}: {why[0].path}: {why[0].detail}", file=sys.stderr)
            return {}
        atomic_write_text(path, csv_text(pd.DataFrame(rows), float_format="%.10g"))
    except OSError as exc:
        raise InputFileError(f"{path}: {exc.strerror or exc} while exporting the calibrated set.") from None
    return {path: stage}


def _note_not_current(d: Path, tables: dict[Path, str]) -> None:
    """Say which exported tables are not the stage's result for the current study.toml: the store
    keeps the runs a stage planned last, and the calibrated set is the last one found, for whatever
    config they were made with (``bondcal status`` shows the stage ``stale`` or ``-``)."""
    import sys

    from ..core.errors import BondcalError, ConfigError
    from ..study import Study
    from ..study.series import config_of_label, split_label

    try:
        study = Study.from_toml(d / "study.toml")
        st = study.status()["stages"]
    except BondcalError:
        return  # no usable config: nothing to compare with
    for p, label in tables.items():
        if p.name == "runs.csv":
            continue
        try:  # a series (or advise candidate) renamed or removed since: its runs are kept, not current
            config_of_label(study.config, label)
        except ConfigError as exc:
            print(f"bondcal export: note: {p}: {str(exc).rstrip('.')}; the table lists the runs planned for an "
                  f"earlier study.toml", file=sys.stderr)
            continue
        stage = split_label(label)[0]  # a series' table is its stage's (sequential@small: sequential)
        s = st.get(stage)
        if s and s.get("used", True) and not s["done"]:
            why = "done for an earlier study.toml (stale)" if s["stale"] else "not done"
            what = ("the calibrated set is the one it found last" if p.name == "calibrated_parameters.csv" else
                    "the table lists the runs it planned last")
            print(f"bondcal export: note: {p}: the {stage} stage is {why}; {what}, which may not be the current "
                  f"config's", file=sys.stderr)

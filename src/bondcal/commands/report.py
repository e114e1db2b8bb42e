"""``bondcal report DIR``: (re)write the report of a study folder from its store and stage files."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="write DIR/report/report.html from the study's store and stage files",
        description="Write the study report (report.html, tables/*.csv, figures/*.png|svg) of a study "
        "folder. Missing stages are listed in the report; the rest is rendered.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("study", metavar="DIR", help="study folder (or its study.toml)")
    p.set_defaults(func=run)


def _check_store_kept(d: Path) -> None:
    """Refuse, in one line, to report stage results whose runs are gone (a store deleted, emptied or
    replaced): the same check as ``bondcal run``'s."""
    from ..study import Study
    from ..study.store import Store

    if not (d / "study.toml").is_file():
        return  # not a study: build_report says so
    study = Study.from_toml(d / "study.toml")
    db = d / "store.sqlite"
    store = Store.open(d, readonly=True) if db.is_file() and db.stat().st_size else None
    try:
        study.check_store_kept(store)
    finally:
        if store is not None:
            store.close()


def run(args) -> int:
    from ..report import build_report

    d = Path(args.study)
    if d.name == "study.toml" or d.suffix == ".toml":
        d = d.parent
    from ..study.store import refuse_while_running

    # the run's report stage writes the same files at its end, from stage folders it is rewriting
    refuse_while_running(d, "its report stage writes the report when it ends; run `bondcal report` after it")
    _check_store_kept(d)
    try:
        path = build_report(d)
    except OSError as exc:
        from ..core.errors import InputFileError

        raise InputFileError(f"{exc.filename or d}: cannot be written ({exc.strerror or exc}).") from None
    print(path)
    try:
        problems = json.loads((path.parent / "problems.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        problems = []
    from ..study.stages import STAGES

    stages = (*STAGES, "calibrated")  # a stage not run yet; a lost file elsewhere is a note of its own
    missing = list(dict.fromkeys(p["stage"] for p in problems if p["kind"] == "missing" and p["stage"] in stages))
    if missing:
        print(f"bondcal report: note: not in the study yet (listed in the report): {', '.join(missing)}",
              file=sys.stderr)
    if missing:
        from ..study.results import StudyResults

        stopped = StudyResults(d).stopped_in((), "report")
        if stopped:  # why they are missing, when a run stopped on them: running again stops the same way
            print(f"bondcal report: note: the last run stopped in stage '{stopped[0]}': {stopped[1]}",
                  file=sys.stderr)
    for p in problems:
        if p["kind"] != "missing" or p["stage"] not in stages:
            print(f"bondcal report: note: {p['path']} {p['kind']}: {p['detail']}", file=sys.stderr)
    return 0

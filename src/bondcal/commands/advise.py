"""``bondcal advise DIR``: which extra test series would pin the calibrated parameters down best."""

from __future__ import annotations

import json
import sys

from ..core.errors import shell_word
from . import nonempty


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "advise", help="test-design advisor: identifiability and the extra series that would shrink each interval most",
        description="For each calibrated parameter of a finished study (its uncertainty stage done): its 95 % "
                    "interval as a fraction of the screening box (log scale), pinned down (<= 0.5) or not, the "
                    "candidate test series ([[advise.candidate]] in study.toml, else other sizes, shape and speed) "
                    "that would shrink it most and the expected width after it; why no candidate helps where none "
                    "does. Simulates each candidate at the posterior median and one step per factor (stored, "
                    "resumable). Writes DIR/advice/advice.json and advice.csv; `bondcal report DIR` tables them. "
                    "Exit status 2: no posterior, or a bad [advise] table.")
    p.add_argument("dir", help="the study folder (or its study.toml)")
    p.add_argument("--json", action="store_true", help="print advice.json instead of the table")
    p.add_argument("--executor", metavar="NAME", type=nonempty, help="local, dask or dask://HOST:PORT (overrides [executor] name)")
    p.add_argument("--workers", type=int, metavar="N", help="cores (local) or Dask workers")
    p.add_argument("--retry-failed", action="store_true", help="simulate again candidate runs stored as failed")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..core.errors import check_number
    from ..inference.advisor import advice_text
    from ..study import PendingRuns, Study
    from ..study.advise import ADVICE_DIR
    from ..study.config import parse_executor

    if args.workers is not None:
        check_number(args.workers, "--workers", "bondcal advise", lo=1, lo_closed=True, integer=True)
    if args.executor:
        parse_executor(args.executor)
    study = Study.from_toml(args.dir)
    from ..study.advise import run_advice

    try:
        doc = run_advice(study, executor=args.executor, workers=args.workers, retry_failed=args.retry_failed)
    except PendingRuns as exc:
        print(f"bondcal advise: {exc}", file=sys.stderr)
        return 3
    if args.json:
        print(json.dumps(doc, indent=1))
    else:
        print(advice_text(doc))
        print(f"written: {study.dir / ADVICE_DIR / 'advice.json'}, advice.csv (`bondcal report {shell_word(study.dir)}` tables them)")
    return 0

"""``bondcal export DIR``: every stored run and each stage's results as CSV."""

from __future__ import annotations

from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("export", help="write a study's runs as CSV files",
                              description="Write runs.csv (every stored simulation) and <stage>_results.csv.")
    p.add_argument("dir", help="the study folder")
    p.add_argument("--out", help="output folder (default DIR/export)")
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
    with Store.open(d, readonly=True) as store:
        paths = store.export_csv(Path(args.out) if args.out else d / "export")
    for p in paths:
        print(p)
    return 0

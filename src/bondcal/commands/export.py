"""``bondcal export DIR``: every stored run and each stage's results as CSV."""

from __future__ import annotations

from pathlib import Path

from . import out_path


def register(subparsers) -> None:
    p = subparsers.add_parser("export", help="write a study's runs as CSV files",
                              description="Write runs.csv (every stored simulation) and <stage>_results.csv.")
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
    with Store.open(d, readonly=True) as store:
        paths = store.export_csv(Path(args.out) if args.out else d / "export")
    for p in paths:
        print(p)
    _note_not_current(d, paths)
    return 0


def _note_not_current(d: Path, paths: list[Path]) -> None:
    """Say which exported stage tables are not the stage's result for the current study.toml: the
    store keeps the runs a stage planned last, for whatever config it ran with (``bondcal status``
    shows the stage ``stale`` or ``-``)."""
    import sys

    from ..core.errors import BondcalError
    from ..study import Study

    try:
        st = Study.from_toml(d / "study.toml").status()["stages"]
    except BondcalError:
        return  # no usable config: nothing to compare with
    for p in paths:
        stage = p.name.removesuffix("_results.csv")
        s = st.get(stage)
        if p.name.endswith("_results.csv") and s and s.get("used", True) and not s["done"]:
            why = "done for an earlier study.toml (stale)" if s["stale"] else "not done"
            print(f"bondcal export: note: {p}: the {stage} stage is {why}; the table lists the runs it planned "
                  f"last, which may not be the current config's", file=sys.stderr)

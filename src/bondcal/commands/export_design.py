"""``bondcal export-design DIR --stage STAGE``: the runs a stage still needs, for another program.

Writes ``DIR/external/<stage>/design.csv`` (run id + factor values in the user's units, with a
units row), ``results.csv`` (a results table to fill, same run ids) and ``model.json`` (every
other parameter, SI). See docs/engines.md.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

from ..core.errors import shell_word
from . import check_out_path, out_path

FORMATS = {"csv": ",", "tsv": "\t"}
#: What export-design last wrote in a folder (file name -> sha256): a file still as written is
#: replaced freely, any other (the user's own, or a results.csv being filled in) only with --overwrite.
MANIFEST = ".bondcal-export.json"


def _sha(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _manifest(out: Path) -> dict[str, str]:
    """What export-design last wrote in ``out`` (:data:`MANIFEST`), read as a file a user gives:
    a regular file of bounded size (a named pipe of that name hung export-design, a link to
    /dev/zero filled its memory); {} when there is none or it does not parse."""
    from ..core.errors import BondcalError
    from ..limits import read_input

    try:
        data = json.loads(read_input(out / MANIFEST, "export-design's record"))
    except (OSError, ValueError, BondcalError):
        return {}
    return data if isinstance(data, dict) else {}


def _conflicts(new: Path, out: Path, written: dict[str, str]) -> tuple[list[str], list[str]]:
    """Files of ``new`` whose namesake in ``out`` is not a regular file (never replaced), and those
    neither identical nor as export-design left them (replaced with --overwrite)."""
    blocked, edited = [], []
    for f in sorted(new.iterdir()):
        old = out / f.name
        if not (old.exists() or old.is_symlink()):
            continue
        if old.is_symlink() or not old.is_file():
            blocked.append(str(old))
        elif (old.stat().st_size != f.stat().st_size or _sha(old) != _sha(f)) and written.get(f.name) != _sha(old):
            edited.append(str(old))
    return blocked, edited


def _make_folder(out: Path) -> None:
    """``out`` as a folder, or one line saying why not (a file of that name, no permission)."""
    from ..core.errors import ConfigError

    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out, prefix=".bondcal-export-")
        probe.close()
    except OSError as exc:  # was a FileExistsError / NotADirectoryError / PermissionError traceback
        raise ConfigError(f"{out}: cannot write the export there ({exc.strerror or exc}); give --out a folder "
                          f"you can write to.") from None


def place_files(new: Path, out: Path, *, overwrite: bool) -> None:
    """Move the files written in ``new`` (a folder inside ``out``) into ``out``, never replacing a
    file the user made or edited (a results.csv half filled in) without ``overwrite``, nor a link
    or a folder: one line naming them, and nothing written."""
    from ..core.errors import ConfigError

    written = _manifest(out)
    blocked, edited = _conflicts(new, out, written)
    record = out / MANIFEST
    if record.is_symlink() or (record.exists() and not record.is_file()):  # written through: the link's target
        blocked.append(str(record))
    if blocked:
        raise ConfigError(f"{', '.join(blocked)}: not a regular file; move it away. Nothing was written.")
    if edited and not overwrite:
        raise ConfigError(f"{', '.join(edited)}: not written by export-design, or edited since (your results?); "
                          f"import them first, move them away, or give --overwrite. Nothing was written.")
    for f in sorted(new.iterdir()):
        written[f.name] = _sha(f)
        os.replace(f, out / f.name)
    (new / MANIFEST).write_text(json.dumps(written, indent=1) + "\n")
    os.replace(new / MANIFEST, record)  # replaced, never written into (a pipe would block)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export-design", help="write the runs a stage still needs, for EDEM or another program",
        description="Write DIR/external/STAGE/design.csv (run ids, factor values with a units row), a results.csv "
                    "to fill and model.json; read the results back with `bondcal import-results`.")
    p.add_argument("dir", help="the study folder (or its study.toml)")
    p.add_argument("--stage", required=True, help="stage whose runs to write (screening, ascent, factorial, verification, "
                   "or sequential: its current batch; STAGE@SERIES: its runs on a test series)")
    p.add_argument("--format", choices=sorted(FORMATS), default=None,
                   help="csv (comma) or tsv (tab); default csv, or the [engine] delimiter")
    p.add_argument("--all", action="store_true", help="write every planned run of the stage, not only the pending ones")
    p.add_argument("--retry-failed", action="store_true", help="also write runs stored as failed/unstable/no-crush")
    p.add_argument("--packing", action="store_true", help="also write the packing (packing.csv: x,y,z,r in m)")
    p.add_argument("--out", type=out_path, metavar="FOLDER", help="output folder (default DIR/external/STAGE)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace files in the output folder that bondcal did not write or that were edited since")
    p.set_defaults(func=run)


def study_and_engine(dir_arg: str):
    """The study config and the external engine its [engine] options describe."""
    from ..engines import make_engine
    from ..engines.external import ExternalEngine
    from ..study.config import load

    config = load(dir_arg)
    if config.engine_name == "external":
        engine = make_engine("external", config.engine_options, where=f"{config.path} [engine]")
    else:
        engine = ExternalEngine()
    return config, engine


def check_stage(stage: str, store, config) -> None:
    from ..core.errors import ConfigError, suggest
    from ..study.series import config_of_label, split_label
    from ..study.stages import STAGES

    name, _ = split_label(stage)
    if name not in STAGES and name != "advise":  # advise@NAME: the runs of a candidate test of `bondcal advise`
        raise ConfigError(f"Unknown stage '{name}'.{suggest(name, STAGES)} Stages: {', '.join(STAGES)}.")
    config_of_label(config, stage)  # a series (or an advise candidate) the study has
    if not store.planned(stage):
        planned = store.stages()
        raise ConfigError(f"stage '{stage}' has no planned runs yet (planned: {', '.join(planned) or 'none'}); "
                          f"run `bondcal run {shell_word(config.path)}` first: with the external engine it plans the next "
                          f"stage and stops.")


def run(args) -> int:
    from ..engines.external_design import write_design, write_results_template
    from ..study.series import config_of_label
    from ..study.store import Store, refuse_links_under

    if args.out:  # before any work: a folder that can be written, and none of a study's own (stages/, curves/)
        check_out_path(args.out, "--out", folder=True)
    config, engine = study_and_engine(args.dir)
    with Store.open(config.dir, readonly=True) as store:
        check_stage(args.stage, store, config)
        planned = store.planned(args.stage)
    config = config_of_label(config, args.stage)  # a series' runs: its model
    todo_status = {"pending"} | ({"failed", "unstable", "no-crush"} if args.retry_failed else set())
    runs = planned if args.all else [p for p in planned if p.status in todo_status]
    if not runs:
        print(f"stage '{args.stage}': all {len(planned)} runs are stored; nothing to export "
              f"(--all writes them anyway).")
        return 0
    seen = set(k for p in runs for k in p.point)
    keys = [k for k in config.factors if k in seen] + sorted(seen - set(config.factors))  # config order
    points = [{k: p.point.get(k, config.model[k]) for k in keys} for p in runs]
    out = Path(args.out) if args.out else config.dir / "external" / args.stage
    if not args.out:
        refuse_links_under(config.dir, Path("external") / args.stage)  # never written through a link
    delim = FORMATS[args.format] if args.format else (engine.delimiter or ",")
    ext = "tsv" if delim == "\t" else "csv"
    ids = [p.run_id for p in runs]
    _make_folder(out)
    with tempfile.TemporaryDirectory(prefix=".bondcal-export-", dir=out) as tmp:  # same file system: atomic moves
        tmp = Path(tmp)
        write_design(points, tmp / f"design.{ext}", run_ids=ids, units=engine.units, delimiter=delim)
        write_results_template(ids, tmp / f"results.{ext}", units=engine.units, delimiter=delim, points=points)
        fixed = {k: v for k, v in config.model.items() if k not in keys}
        (tmp / "model.json").write_text(json.dumps({"stage": args.stage, "units": "SI", "fixed_parameters": fixed},
                                                   indent=1, default=str) + "\n")
        if args.packing:
            from ..dem.packing import packing_from_model, save_packing_csv

            save_packing_csv(packing_from_model(config.model), tmp / "packing.csv")
        place_files(tmp, out, overwrite=args.overwrite)
    design, results = out / f"design.{ext}", out / f"results.{ext}"
    print(f"{design}: {len(runs)} run(s) of stage '{args.stage}' ({len(planned)} planned), "
          f"factors: {', '.join(keys)}")
    if args.packing:
        print(f"{out / 'packing.csv'}: the packing (x,y,z,r in m)")
    if config.engine_name != "external":
        print(f"note: [engine] name is '{config.engine_name}'; set it to \"external\" to import these runs' results.")
    print(f"next: run them, fill {results} (or export one force curve per run named after its run id), then "
          f"`bondcal import-results {shell_word(config.dir)} FILES...`")
    return 0

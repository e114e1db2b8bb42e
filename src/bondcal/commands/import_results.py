"""``bondcal import-results DIR FILES...``: results of runs made outside bondcal, into the store.

FILES are results tables (a ``run_id`` column and the crushing values) and/or force exports (one
per run, named after its run id). Every file is read and checked before anything is stored: one
bad value and nothing is imported. All runs are stored in one transaction, so an interrupted import
stores none of them. Partial imports are allowed; the runs not given stay pending.
"""

from __future__ import annotations

import sys

from ..core.errors import shell_word


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "import-results", help="store results of runs made in EDEM or another program",
        description="Read results tables and/or per-run force exports and store them for the planned runs; "
                    "nothing is stored unless every file is valid.")
    p.add_argument("dir", help="the study folder (or its study.toml)")
    p.add_argument("files", nargs="+", metavar="FILE", help="results tables or force exports")
    p.add_argument("--stage", help="only runs of this stage (default: every planned stage)")
    p.add_argument("--allow-no-crush", action="store_true",
                   help="store a force export without a crushing point as no-crush instead of refusing it")
    p.add_argument("--overwrite", action="store_true", help="replace runs already stored as ok")
    p.add_argument("--no-magnitude-check", action="store_true",
                   help="store a column whose values lie 100 times or more from the target and from the stored runs "
                        "(refused by default: a unit slip, kN written as N)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..core.errors import InputFileError
    from ..study.store import Store
    from .export_design import check_stage, study_and_engine

    config, engine = study_and_engine(args.dir)
    if config.engine_name != "external":
        # runs are keyed by the engine's settings: results from elsewhere stored under another
        # engine's key would pass for that engine's simulations
        raise InputFileError(f"{config.path}: [engine] name is '{config.engine_name}'; import-results stores runs "
                             f"of the external engine only. Set name = \"external\" (and a label) to import results.")
    with Store.open(config.dir) as store:
        stages = [args.stage] if args.stage else store.stages()
        if args.stage:
            check_stage(args.stage, store, config)
        planned = {p.run_id: p for s in stages for p in store.planned(s)}
        if not planned:
            raise InputFileError(f"{config.dir}: no planned runs; run `bondcal run {shell_word(config.path)}` first.")
        warnings: list[str] = []
        results = engine.read_files(args.files, {rid: p.point for rid, p in planned.items()},
                                    _model_of(config, stages, args.stage), allow_no_crush=args.allow_no_crush,
                                    warnings=warnings)
        if not args.no_magnitude_check:
            check_magnitudes(config, store, results, planned)
        for line in warnings:
            print(f"bondcal import-results: warning: {line}", file=sys.stderr)
        same = []
        for rid, res in results.items():  # check everything before storing anything
            if planned[rid].status == "ok" and not args.overwrite:
                if _same(store.result(planned[rid].run_key, curves=False), res):
                    same.append(rid)  # importing the same file again changes nothing
                    continue
                src = res.diagnostics.get("source", "")
                raise InputFileError(f"{src}: run {rid} is already stored as ok with other values; nothing was "
                                     f"imported (--overwrite replaces it).")
        for rid in same:
            del results[rid]
        # a finished run given other values (an ok one with --overwrite, or a failed one retried
        # elsewhere): the stages computed from it are computed again
        replaced = {planned[rid].stage for rid, res in results.items() if planned[rid].status != "pending"
                    and not _same(store.result(planned[rid].run_key, curves=False), res)}
        # before the runs change: killed between the two, no stage stays done from the old values
        redo = _invalidate(config.dir, replaced)
        # one transaction for all: an interrupted import stores nothing, and a rerun imports each run once
        store.import_results([(rid, res, str(res.diagnostics.get("source", ""))) for rid, res in results.items()],
                             overwrite=args.overwrite)
        counts: dict[str, int] = {}
        for res in results.values():
            counts[res.status] = counts.get(res.status, 0) + 1
        pending = [p.run_id for s in stages for p in store.planned(s) if p.status == "pending"]
    summary = ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) or "none new"
    print(f"imported {len(results)} run(s) ({summary}) from {len(args.files)} file(s)"
          + (f"; {len(same)} already stored with the same values" if same else ""))
    if pending:
        shown = ", ".join(pending[:10]) + (f" ... ({len(pending)} in all)" if len(pending) > 10 else "")
        print(f"still pending: {shown}")
    else:
        print("no run is pending")
    if redo:
        print(f"bondcal import-results: note: stage(s) {', '.join(redo)} were computed from the replaced run(s); "
              f"the next `bondcal run` computes them again from the stored runs.", file=sys.stderr)
    print(f"next: bondcal run {shell_word(config.path)}")
    return 0


def _invalidate(study_dir, stages: set[str]) -> list[str]:
    """Remove the ``done.json`` of the earliest stage in ``stages`` (run labels: ``screening``,
    ``sequential@small``) and of every stage after it in the pipeline, so that ``bondcal run``
    computes them again; return their names.

    ``--overwrite`` replaces a run a finished stage was computed from (its ANOVA, its range...).
    The stages' records hash the config, not the runs, so without this they stayed done and the
    study mixed the replaced values (in the store) with results from the old ones.
    """
    from ..study.files import mark_not_done
    from ..study.series import split_label
    from ..study.stages import pipeline

    names = [st.name for st in pipeline()]
    hit = [names.index(split_label(s)[0]) for s in stages if split_label(s)[0] in names]
    if not hit:
        return []
    try:  # the last stage first: interrupted, no stage stays done after one that is not
        return mark_not_done(study_dir, names[min(hit):])
    except OSError as exc:
        from ..core.errors import InputFileError

        raise InputFileError(f"{exc.filename}: cannot mark the stage to be computed again ({exc.strerror or exc}); "
                             f"run `bondcal run --from {names[min(hit)]}`.") from None


#: The model keys a force export is read with (external engine).
READ_KEYS = ("loading.platen_speed", "loading.drop_fraction")


def _model_of(config, stages: list[str], stage: str | None):
    """The model the runs of ``stages`` are read with: the study's, or their test series' (one
    ``--stage STAGE@SERIES`` at a time where series differ in :data:`READ_KEYS`)."""
    from ..core.errors import InputFileError
    from ..study.series import config_of_label

    models = {s: config_of_label(config, s).model for s in stages}
    if stage is not None:
        return models[stage]
    for s, m in models.items():
        for k in READ_KEYS:
            if m[k] != config.model[k]:
                raise InputFileError(f"{config.path}: the runs of {s} read force exports with {k} = {m[k]:g}, "
                                     f"not the study's {config.model[k]:g}; import them with --stage {s}.")
    return config.model


def _same(stored, new) -> bool:
    """Same status and crushing values (to 1e-9) as the stored result."""
    import math

    if stored is None or stored.status != new.status:
        return False
    return all(math.isclose(a, b, rel_tol=1e-9) for a, b in ((stored.crushing_displacement_m, new.crushing_displacement_m),
                                                             (stored.crushing_load_N, new.crushing_load_N)))


def check_magnitudes(config, store, results: dict, planned: dict) -> None:
    """Refuse the imported values of a file that are orders of magnitude from everything the study
    knows (:func:`bondcal.study.magnitudes.slip`: each file's column, then each value), in one line
    naming the file, the column or run and the likely unit slip. The bound of 1e7 N
    (:func:`implausible_crushing`) let kN written as N (0.058 for 58 N) and m written as mm through.
    """
    from ..core.errors import InputFileError
    from ..study.magnitudes import WHAT, slip, stored_values

    stored = stored_values(store, set(results))
    groups: dict[tuple[str, str], list[tuple[str, float]]] = {}
    for rid, res in results.items():
        if res.status != "ok":
            continue
        for key in WHAT:
            groups.setdefault((str(res.diagnostics.get("source", "")), key), []).append((rid, getattr(res, key)))
    for (src, key), vals in groups.items():
        rid0 = vals[0][0]
        unit = (results[rid0].diagnostics.get("units") or {}).get(key)
        why = slip(config, planned[rid0].stage, key, vals, unit, stored, WHAT[key][0])
        if why:
            raise InputFileError(f"{src}: {why}. Nothing was imported; --no-magnitude-check stores it anyway.")

"""The study runner: the stages of the pipeline (:func:`bondcal.study.stages.pipeline`) that are not done, in order.

A stage is done when its ``done.json`` carries the hash of its current inputs (its declared config
parts and the hashes of the stages it needs: :mod:`bondcal.study.stage`). :meth:`Study.run` skips
the done ones, runs the others and writes their ``done.json`` last; ``--until S`` stops after S,
``--from S`` runs S and every stage after it again. A stage's simulations come from the store
where they are already there, so a rerun after an interruption simulates only what is missing.
Each step is logged in ``log.jsonl`` (:mod:`bondcal.study.events`).

The runner knows no stage: it calls ``stage.run(ctx)`` and gives the stage what it declared
(:class:`~bondcal.study.stage.StageContext`). The report is a stage like the others, but the
builder it calls is given to :class:`Study` (``report=``), since the study layer does not import
the report.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..core.errors import BondcalError, ConfigError, unknown_key
from . import config as config_mod
from .campaign import Campaigns, PendingRuns
from .config import StudyConfig
from .events import EventLog, now
from .files import StageFolder, mark_not_done
from .stage import FORMAT, NOT_USED, ConfigView, Stage, StageContext, StageSkipped, inputs_hashes
from .stages import check_pipeline
from .stages import pipeline as registered_pipeline
from .store import Store, StoreError

ReportBuilder = Callable[[Path], Path]


class Study:
    """A calibration study: its config, its folder and its stages.

    Parameters
    ----------
    config : StudyConfig
        A validated config (:meth:`from_toml` reads one).
    report : callable, optional
        ``build(study_dir) -> Path``, run as the last stage (``bondcal run`` gives
        :func:`bondcal.report.build_report`). Without it the report stage does not run.
    pipeline : tuple of Stage, optional
        The stages, each after those it needs (default: the registered ones,
        :func:`bondcal.study.stages.pipeline`).
    """

    def __init__(self, config: StudyConfig, *, report: ReportBuilder | None = None,
                 pipeline: tuple[Stage, ...] | None = None):
        self.config = config
        self.dir = config.dir
        self.report = report
        self.pipeline = registered_pipeline() if pipeline is None else check_pipeline(tuple(pipeline))
        self.stages = tuple(s.name for s in self.pipeline)
        self._by_name = {s.name: s for s in self.pipeline}
        self.events = EventLog(self.dir)
        self._as_read = self._config_now()  # what study.toml said when this study was made

    @classmethod
    def from_toml(cls, path: str | Path, *, report: ReportBuilder | None = None,
                  pipeline: tuple[Stage, ...] | None = None) -> "Study":
        """Read and validate ``study.toml`` (or a folder holding one)."""
        return cls(config_mod.load(path), report=report, pipeline=pipeline)

    def stage_dir(self, stage: str) -> Path:
        return self.dir / "stages" / stage

    def log(self, event: str, **fields: Any) -> None:
        """Append one event to ``log.jsonl``."""
        self.events.write(event, **fields)

    # ------------------------------------------------------------------ running
    def run(self, until: str | None = None, from_: str | None = None, *, executor: str | None = None,
            workers: int | None = None, retry_failed: bool = False, progress: bool = False,
            resimulate_missing_curves: bool = False, magnitude_check: bool = True) -> dict[str, Any]:
        """Run the stages (all, or ``from_`` .. ``until``), skipping what is done.

        Parameters
        ----------
        until : str, optional
            Last stage to run.
        from_ : str, optional
            First stage to recompute (earlier ones must be done); later stages are recomputed too.
        executor : str, optional
            Overrides ``[executor] name``: "local", "dask" or "dask://HOST:PORT".
        workers : int, optional
            Overrides ``[executor] workers``.
        retry_failed : bool
            Simulate again the runs stored as failed, unstable or no-crush.
        progress : bool or "lines"
            Progress bars on stderr; ``"lines"``: a plain line at each tenth of a campaign (a log file).
        resimulate_missing_curves : bool
            First simulate again the ``ok`` runs whose curve file is gone and restore the curves of
            those whose crushing point is the stored one (:mod:`bondcal.study.curves`).
        magnitude_check : bool
            Stop at a stage whose runs hold a unit slip (an engine whose program writes the numbers;
            :func:`bondcal.study.magnitudes.check_stage`); False goes on with them.

        Returns
        -------
        dict
            ``{"stages": {stage: "done" | "skipped" | "not run" | "not used"}, "wall_s": float}``
            ("not used": the study's ``[calibration] method`` does not use the stage).

        Raises
        ------
        PendingRuns
            A stage needs runs the engine does not simulate (external engine).
        BondcalError
            Any problem a user can fix, on one line.
        """
        last, first_forced = self._span(until, from_)
        ex_name = config_mod.parse_executor(executor) if executor else self.config["executor"]["name"]
        hashes = self._hashes()
        t0 = time.perf_counter()

        # stages that run anyway (forced by --from, or their inputs changed) do not show old results
        redo = {s.name for i, s in enumerate(self.pipeline) if (first_forced is not None and i >= first_forced)
                or self._done(s.name).get("inputs_hash") != hashes[s.name]}
        self.check_store_kept(None, redo)  # before Store.open creates a missing or empty store
        self.events.check()  # the same: a log.jsonl the run cannot append to
        store = Store.open(self.dir)
        try:
            self.check_store_kept(store, redo)
            if first_forced is not None:
                self._check_before_from(first_forced, hashes, from_)
            summary: dict[str, Any] = {"stages": {}}
            marked = self._undo_for_retry(store, hashes, last) if retry_failed else []
            summary["marked_for_retry"] = marked
            if marked and first_forced is not None:  # --from a later stage: start at the first marked one
                first_forced = min(first_forced, self.stages.index(marked[0]))
            kept = {}  # the first forced stage's record, put back if it is skipped (StageSkipped)
            if first_forced is not None:  # before anything is recomputed: no later stage stays done
                kept = {self.stages[first_forced]: self._record_bytes(self.stages[first_forced])}
                self._mark_not_done(self.stages[first_forced:], f"--from {from_}")
        except BaseException:
            store.close()
            raise
        campaigns = Campaigns(self.config, store, self.events, executor=ex_name,
                              workers=workers or self.config["executor"]["workers"], retry_failed=retry_failed,
                              progress=progress, magnitude_check=magnitude_check)
        try:
            if store.requeued:
                self.log("requeued", n=store.requeued, reason="rows left 'running' by a process that is gone")
            self.log("run-start", until=until, from_=from_, executor=ex_name, pid=os.getpid())
            if resimulate_missing_curves:
                from .curves import restore_missing_curves

                summary["curves_restored"] = restore_missing_curves(campaigns)
            results = _Results(self.dir, store, self._by_name)
            for i, stage in enumerate(self.pipeline[: last + 1]):
                if hashes[stage.name] == NOT_USED:
                    summary["stages"][stage.name] = "not used"
                    continue
                forced = first_forced is not None and i >= first_forced
                if not forced and self._done(stage.name).get("inputs_hash") == hashes[stage.name]:
                    summary["stages"][stage.name] = "skipped"
                    if stage.check is not None:
                        stage.check(self.config, results.get(stage.name))
                    continue
                self._check_config_kept(stage.name)
                summary["stages"][stage.name] = self._run_stage(stage, hashes[stage.name], results, campaigns,
                                                                kept.get(stage.name))
                if stage.check is not None and summary["stages"][stage.name] == "done":
                    stage.check(self.config, results.get(stage.name))
            summary["wall_s"] = time.perf_counter() - t0
            self.log("run-end", wall_s=summary["wall_s"], stages=summary["stages"])
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM as the CLI raises it
            self.log("interrupted", reason=type(exc).__name__)
            raise
        finally:
            try:
                campaigns.close()
            finally:
                store.close()
        return summary

    def _undo_for_retry(self, store: Store, hashes: dict[str, str], last: int) -> list[str]:
        """Mark not done the first done stage (up to ``last``) with runs stored failed, unstable or
        no-crush, and every stage after it, so that ``--retry-failed`` simulates those runs again
        and the stages computed from them are computed again; return the stages marked.

        A done stage was skipped before its campaign asked for the runs, so ``--retry-failed``
        retried nothing in it. Its ``ok`` runs stay stored and are reused.
        """
        from .series import split_label

        names = list(self.stages)
        bad = {split_label(label)[0] for label in store.stages()
               if any(n for state, n in store.counts(label).items() if state in ("failed", "unstable", "no-crush"))}
        hit = [i for i, name in enumerate(names[: last + 1]) if name in bad and hashes[name] != NOT_USED
               and self._done(name).get("inputs_hash") == hashes[name]]
        if not hit:
            return []
        marked = self._mark_not_done(names[min(hit):], "--retry-failed")
        self.log("retry-failed", stage=names[min(hit)], marked_not_done=marked)
        import sys

        print(f"bondcal: --retry-failed: stage(s) {', '.join(marked)} were computed with runs that failed; they are "
              f"marked not done and computed again once those runs are simulated again (their ok runs are reused).",
              file=sys.stderr, flush=True)
        return marked

    def _config_now(self) -> str | None:
        """study.toml as parsed now (its tables and values, not its comments), as text; None when
        it cannot be read or the config came from no file."""
        from ..core.errors import BondcalError
        from ..limits import read_toml

        try:
            return json.dumps(read_toml(self.config.path, "study config"), sort_keys=True, default=str)
        except (OSError, TypeError, BondcalError):
            return None

    def _check_config_kept(self, stage: str) -> None:
        """Stop, in one line, before a stage runs when study.toml no longer says what this run
        read: the stages would be computed (and their records hashed) for the old config while the
        report and ``bondcal status`` read the new one (``bondcal init --force`` or an edit
        during a run)."""
        if self._as_read is not None and self._config_now() != self._as_read:
            raise ConfigError(f"{self.config.path}: changed while this run was going (before stage '{stage}'); "
                              f"the stages done so far stay recorded for the config it started with. Run again: "
                              f"what the change touches is computed anew.")

    def _check_before_from(self, first: int, hashes: dict[str, str], from_: str | None) -> None:
        """``--from S`` needs every used stage before S done for its current inputs (checked before
        any record is removed, so a refused ``--from`` changes nothing)."""
        for stage in self.pipeline[:first]:
            if hashes[stage.name] != NOT_USED and self._done(stage.name).get("inputs_hash") != hashes[stage.name]:
                raise ConfigError(f"--from {from_}: stage '{stage.name}' before it is not done (or its inputs "
                                  f"changed); run without --from first.")

    def _mark_not_done(self, names, why: str) -> list[str]:
        """Remove the ``done.json`` of ``names`` (a stage and every stage after it), the last one
        first (:func:`~bondcal.study.files.mark_not_done`): interrupted at any moment, the study's
        done stages stay a prefix of the pipeline, never a later stage computed from an earlier
        stage's old result."""
        try:
            return mark_not_done(self.dir, names)
        except OSError as exc:
            raise StoreError(f"{exc.filename}: cannot mark the stage to be computed again ({why}; "
                             f"{exc.strerror or exc}); nothing stored was changed.") from None

    def _span(self, until: str | None, from_: str | None) -> tuple[int, int | None]:
        """Index of the last stage to run and of the first one forced (``--until``, ``--from``)."""
        for name, value in (("--until", until), ("--from", from_)):
            if value is not None and value not in self.stages:
                raise unknown_key(value, self.stages, f"{name} (stages)")
        last = self.stages.index(until) if until else len(self.stages) - 1
        first = self.stages.index(from_) if from_ else None
        if first is not None and first > last:
            raise ConfigError(f"--from {from_} comes after --until {until}.")
        return last, first

    def _record_bytes(self, name: str) -> bytes | None:
        done = self.stage_dir(name) / "done.json"
        return done.read_bytes() if done.is_file() and not done.is_symlink() else None

    def _run_stage(self, stage: Stage, h: str, results: "_Results", campaigns: Campaigns,
                   previous: bytes | None = None) -> str:
        """Run one stage; its ``done.json`` is written last. Returns its summary state.

        ``previous``: its record before ``--from`` removed it; put back, as its record still there
        would be, when the stage is skipped (:class:`StageSkipped`: it wrote nothing). Only the
        first forced stage gets one: a later stage's record came from results recomputed since.
        """
        folder = StageFolder(self.dir, stage.name, runs=campaigns.store.runs)
        previous = self._record_bytes(stage.name) or previous
        folder.prepare()
        self.log("stage-start", stage=stage.name)
        t0 = time.perf_counter()
        ctx = StageContext(stage, ConfigView(self.config, stage.config, stage.name), folder, results=results.get,
                           campaign=campaigns, events=self.events, report_builder=self.report,
                           diagnostics=campaigns.diagnostics, stored=campaigns.stored)
        results.forget(stage.name)
        try:
            outcome = stage.run(ctx)
        except StageSkipped as why:  # raised before the stage wrote anything: its last record stands
            if previous is not None:
                folder.write_bytes("done.json", previous)
            self.log("note", stage=stage.name, text=f"not run: {why}")
            return "not run"
        except OSError as exc:  # a file a stage reads or writes (full disk, permissions): one line
            err = StoreError(f"{exc.filename or folder.dir}: {exc.strerror or exc} (stage '{stage.name}'); nothing "
                             f"stored was changed.")
            self.log("stage-failed", stage=stage.name, error=str(err))
            raise err from None
        except PendingRuns:
            raise
        except BondcalError as exc:  # the report says why the stage is missing (its one line)
            self.log("stage-failed", stage=stage.name, error=str(exc))
            raise
        finally:
            results.forget(stage.name)
        info = outcome.summary() if hasattr(outcome, "summary") else {}
        wall = time.perf_counter() - t0
        campaigns.store.check_file()  # its runs are still in the study's store.sqlite
        folder.write_json("done.json", {"stage": stage.name, "finished": now(), "inputs_hash": h, "format": FORMAT,
                                        "wall_s": wall, "store": campaigns.store.store_id,
                                        "store_runs": self._stored_runs(campaigns.store, stage.name), **info})
        self.log("stage-done", stage=stage.name, wall_s=wall, **info)
        return "done"

    # ------------------------------------------------------------------ state
    def lost_stages(self, store: Store | None, skip: set[str] = frozenset()) -> list[str]:
        """Stages recorded as done from the runs of a store that is not ``store`` (None: no store,
        or an empty file): their results show runs that are gone. ``skip``: stages left out (those
        a run computes again anyway).

        A ``done.json`` written before stores had an id names none; it is taken as this store's
        unless the store is missing or empty. One that counts its stored runs (``store_runs``) is
        lost too when this store, of the same id, holds fewer of them (:meth:`_fewer_runs`).
        """
        db = self.dir / "store.sqlite"
        missing = store is None and (not db.is_file() or db.stat().st_size == 0)
        out, kept = [], []
        for stage in self.stages:
            if stage in skip:
                continue
            rec = self._done(stage)
            if not rec.get("inputs_hash"):
                continue
            made = rec.get("store")
            if missing or (store is not None and made is not None and store.store_id is not None
                           and made != store.store_id):
                out.append(stage)
            elif store is not None:
                kept.append(stage)
        lost = set(out) | set(self._fewer_runs(store, kept))
        return [s for s in self.stages if s in lost]

    def _fewer_runs(self, store: Store | None, stages: list[str]) -> list[str]:
        """The ``stages``, done for the current study.toml, whose ``done.json`` counts more stored
        runs (``store_runs``) than ``store`` holds for them: a copy of the store from before them put
        back (a backup, the same id) read as done stages without their runs (the next stage said
        "only 0 factorial runs are ok", and the report showed results whose runs were not there)."""
        fewer = [s for s in stages if isinstance(self._done(s).get("store_runs"), int)
                 and self._stored_runs(store, s) < self._done(s)["store_runs"]]
        if not fewer:
            return []
        now = self._hashes([])  # a stale stage planned anew (fewer points) lost nothing: it runs again
        return [s for s in fewer if self._done(s).get("inputs_hash") == now.get(s)]

    def _stored_runs(self, store: Store, stage: str) -> int:
        """The runs of ``stage`` (its test series' too) with a stored result."""
        return sum(n for state, n in self._counts(store, stage).items() if state not in ("pending", "running"))

    def check_store_kept(self, store: Store | None, skip: set[str] = frozenset()) -> None:
        """Refuse to go on from stage results whose runs are gone (one line, exit status 2)."""
        lost = self.lost_stages(store, skip)
        if not lost:
            return
        db = self.dir / "store.sqlite"
        fix = f"compute them anew (`bondcal run --from {lost[0]}`, or delete {self.dir / 'stages'})"
        if store is not None and all(self._done(s).get("store") in (None, store.store_id) for s in lost):
            raise StoreError(f"{db}: holds fewer runs of stage(s) {', '.join(lost)} than they were computed from (a "
                             f"copy of the store from before them, put back?); restore the file that has them, or {fix}.")
        what = ("is missing" if not db.exists() else "is empty" if store is None
                else f"is another store (id {store.store_id[:8]}) than the one they were computed from")
        raise StoreError(f"{db}: {what}, but stage(s) {', '.join(lost)} are recorded as done from its runs, which "
                         f"are gone; restore the file, or {fix}.")

    def _hashes(self, unreadable: list[str] | None = None) -> dict[str, str]:
        """The current inputs hash of every stage, in pipeline order (:data:`NOT_USED` for a stage
        the study's method does not use).

        With ``unreadable`` (a list: ``status``), a stage whose inputs cannot be read now (its
        tester files moved or deleted) takes the hash its ``done.json`` holds, shown as stored, and
        the reason is appended to the list; without it that is a :class:`ConfigError`."""
        if unreadable is None:
            return inputs_hashes(self.config, self.pipeline)

        def stored(stage: str, exc: Exception) -> str:
            unreadable.append(f"stage '{stage}': {str(exc).rstrip('.')}")
            return self._done(stage).get("inputs_hash") or "unreadable"

        return inputs_hashes(self.config, self.pipeline, stored)

    def _done(self, stage: str) -> dict[str, Any]:
        """The stage's ``done.json`` ({} when it is not there or does not parse)."""
        from ..core.errors import BondcalError
        from ..limits import read_input_text

        try:  # a regular file of at most max_data_bytes: anything else is no record
            d = json.loads(read_input_text(self.stage_dir(stage) / "done.json", "stage record"))
        except (OSError, ValueError, RecursionError, BondcalError):
            return {}
        return d if isinstance(d, dict) else {}

    def status(self) -> dict[str, Any]:
        """Per stage: ``used`` (by the study's method), ``done``, ``stale`` (done for other inputs), ``old``
        (done by a bondcal whose stage folders have another :data:`~bondcal.study.stage.FORMAT`) and
        ``runs`` (state -> count); ``running_by`` (pids); ``lost``: the stages done from the runs of
        a store that is gone (:meth:`lost_stages`); ``unreadable``: why a stage's inputs could not be
        read now (its tester files moved or deleted: the stage is shown as its done.json says)."""
        out: dict[str, Any] = {"stages": {}, "running_by": [], "unreadable": []}
        db = self.dir / "store.sqlite"
        from .store import check_store_kind

        check_store_kind(db)
        store = Store.open(self.dir, readonly=True) if db.is_file() and db.stat().st_size else None
        try:
            out["lost"] = self.lost_stages(store)
            for stage, h in self._hashes(out["unreadable"]).items():
                rec = self._done(stage)
                done = rec.get("inputs_hash")
                used = h != NOT_USED
                out["stages"][stage] = {"done": used and done == h, "stale": used and done is not None and done != h,
                                        "old": used and done is not None and rec.get("format") != FORMAT,
                                        "runs": self._counts(store, stage) if store else {}}
                if not used:
                    out["stages"][stage]["used"] = False
            if store:
                out["all_runs"] = store.counts()
                owners = [pid for pid, _ in store.running_owners() if pid]
                holder = store.lock_holder()  # the live process named in store.lock, if any
                out["lock_holder"] = holder[1] if holder else None
                out["running_by"] = [pid for pid in owners if holder and pid == holder[0]]
                out["dead_owners"] = [pid for pid in owners if pid not in out["running_by"]]
        finally:
            if store:
                store.close()
        return out

    def _counts(self, store: Store, stage: str) -> dict[str, int]:
        """Runs per state of ``stage``; with test series, of its runs on every series (``stage@series``)."""
        if not self.config.series:
            return store.counts(stage)
        from .series import label

        out: dict[str, int] = dict(store.counts(stage))
        for s in self.config.series:
            for state, n in store.counts(label(stage, s.name)).items():
                out[state] = out.get(state, 0) + n
        return out

    def results(self, stage: str):
        """The main table of a stage as a DataFrame (see docs/layout.md).

        Simulation stages: their runs from the store (pending ones included); targets:
        ``per_curve.csv`` (or the target values); ascent ``steps.csv``; surrogate
        ``comparison.csv``; inverse ``candidates.csv``; verification ``results.csv``.
        """
        if stage not in self.stages:
            raise unknown_key(stage, self.stages, "Study.results (stages)")
        spec = self._by_name[stage]
        if spec.table is None:
            raise ConfigError(f"The {stage} stage has no table; open report/report.html.")

        def runs(name: str):
            with Store.open(self.dir, readonly=True) as store:
                return store.runs(name)

        return spec.table(StageFolder(self.dir, stage, runs=runs))


class _Results:
    """The results of the stages, loaded from their folders (strict) when a stage asks for them."""

    def __init__(self, root: Path, store: Store, stages: dict[str, Stage]):
        self.root = root
        self.store = store
        self.stages = stages
        self._cache: dict[str, Any] = {}

    def get(self, stage: str) -> Any:
        if stage not in self._cache:
            self._cache[stage] = self.stages[stage].load(StageFolder(self.root, stage, runs=self.store.runs))
        return self._cache[stage]

    def forget(self, stage: str) -> None:
        self._cache.pop(stage, None)

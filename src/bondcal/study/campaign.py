"""Campaigns: the design points of a stage planned in the store and simulated where not stored.

One :class:`Campaigns` serves one ``Study.run``: it owns the engine and the executor (built on
first use) and writes only through the store, so a point shared by two stages, or planned again
after an interruption, is simulated once. The engine is built once: it gives the settings keys
and the executor simulates with it (a Dask worker builds its own); the study's model, validated
when the config was read, goes to it as the trusted :class:`~bondcal.core.model.Model`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ..core.errors import BondcalError, shell_word
from .executors import executor_engine, make_executor
from .granule import warn_granule
from .magnitudes import check_stage
from .store import Store, settings_hash

if TYPE_CHECKING:
    import pandas as pd

    from .config import StudyConfig
    from .events import EventLog


class PendingRuns(BondcalError):
    """Runs wait for an engine that does not simulate (external); the CLI exits with status 3."""


class Campaigns:
    """Plans and simulates the runs of the stages of one study run.

    Parameters
    ----------
    config : StudyConfig
    store : Store
        Open for writing.
    events : EventLog
    executor : str
        "local", "dask" or "dask://HOST:PORT".
    workers : int or None
    retry_failed : bool
        Simulate again the runs stored as failed, unstable or no-crush.
    progress : bool
    magnitude_check : bool
        Refuse a stage's runs that hold a unit slip, for an engine whose program writes the numbers
        (``CHECK_MAGNITUDES``; :func:`bondcal.study.magnitudes.check_stage`).
    study_warnings : bool
        Say the study's warning lines (:func:`bondcal.study.granule.warn_granule`'s and
        :func:`warn_old_work_root`'s) when the engine is first needed (``bondcal run``);
        ``bondcal advise``'s campaigns of candidate tests do not repeat them (it says the
        work_root line once itself).
    """

    def __init__(self, config: "StudyConfig", store: Store, events: "EventLog", *, executor: str,
                 workers: int | None, retry_failed: bool, progress: bool, magnitude_check: bool = True,
                 study_warnings: bool = True):
        self.config = config
        self.store = store
        self.events = events
        self.executor_name = executor
        self.workers = workers
        self.retry_failed = retry_failed
        self.progress = progress
        self.magnitude_check = magnitude_check
        self.study_warnings = study_warnings
        self._engine = None
        self._executor = None
        self._settings: dict[str | None, tuple[str, dict]] = {}
        self._legacy: dict[str | None, tuple[str, ...]] = {}

    @property
    def engine(self):
        if self._engine is None:
            if self.study_warnings:
                warn_old_work_root(self.config, self.store.first_folder, self.events)
                warn_granule(self.config, self.events)
            self._engine = executor_engine(self.executor_name, self.config.engine_name, self.config.engine_run_options(),
                                           workers=self.workers, where=f"{self.config.path} [engine]")
        return self._engine

    def _config_of(self, series: str | None) -> "StudyConfig":
        """The study's config, or a test series' (its model)."""
        if series is None:
            return self.config
        return next(s.config for s in self.config.series if s.name == series)

    def settings(self, series: str | None = None) -> tuple[str, dict[str, Any]]:
        """``(settings hash, settings)`` of the engine on the study's model, or on a test series'
        model (the second half of run keys). The engine class's ``study_key`` (when it has one)
        writes the paths inside the study folder in them relative to it, so that a study keeps its
        runs when its folder moves (:meth:`bondcal.engines.command.CommandEngine.study_key`)."""
        if series not in self._settings:
            config = self._config_of(series)
            s = self.engine.settings_key(config.model)
            cls = type(self.engine)
            keyed = cls.study_key(s, self.config.dir) if hasattr(cls, "study_key") else s
            sh = settings_hash(keyed, config.keyed_model)
            self._settings[series] = (sh, keyed)
            old = [s] + ([cls.rooted_key(keyed, self.store.first_folder)]
                         if hasattr(cls, "rooted_key") and self.store.first_folder else [])
            self._legacy[series] = tuple(dict.fromkeys(h for h in (settings_hash(k, config.keyed_model) for k in old)
                                                       if h != sh))
        return self._settings[series]

    def legacy_hashes(self, series: str | None = None) -> tuple[str, ...]:
        """The settings hashes the study's runs had before ``study_key``: with the absolute paths of
        the study folder where it is now, and where the store was first opened by a bondcal that
        remembers it (:attr:`bondcal.study.store.Store.first_folder`, the study moved since). Runs
        stored under them are the same runs (:meth:`bondcal.study.store.Store.plan`, ``legacy_h``)."""
        self.settings(series)
        return self._legacy[series]

    def __call__(self, stage: str, points: list[dict[str, float]], series: str | None = None) -> "pd.DataFrame":
        """Plan ``points`` for ``stage``, simulate what is not stored, return the stage's runs.

        ``series``: run them on that test series' model, under the label ``<stage>@<series>``
        (one engine and one executor serve every series).
        """
        from .series import label

        model = self._config_of(series).model
        stage = stage if series is None else label(stage, series)
        points = [{k: float(v) for k, v in p.items()} for p in points]
        sh, settings = self.settings(series)
        self.store.plan(stage, points, sh, settings, legacy_h=self.legacy_hashes(series))
        todo = self.store.pending(stage, retry_failed=self.retry_failed)
        if todo:
            if not getattr(self.engine, "simulates", True):
                self.events.write("pending", stage=stage, n=len(todo))
                raise PendingRuns(
                    f"stage '{stage}': {len(todo)} run(s) pending for the {self.config.engine_name} engine; write them "
                    f"with `bondcal export-design {shell_word(self.config.dir)} --stage {stage}`, run them, read them back with "
                    f"`bondcal import-results {shell_word(self.config.dir)} FILES...`, then run again.")
            if self._executor is None:
                self._executor = make_executor(self.executor_name, self.config.engine_name, self.config.engine_run_options(),
                                               workers=self.workers, chunk_size=self.config["executor"]["chunk_size"],
                                               progress=self.progress, engine=self.engine)
            self.events.write("campaign-start", stage=stage, n=len(todo), planned=len(points),
                              executor=self.executor_name)
            stats = self._executor.run(self.store, model, todo, label=stage)
            self.events.write("runs-stored", stage=stage, n=stats.n_runs, statuses=stats.statuses, wall_s=stats.wall_s)
        if self.magnitude_check and getattr(self.engine, "CHECK_MAGNITUDES", False):  # before a stage fits them
            check_stage(self.config, self.store, stage, self.config.engine_name)
        return self.store.runs(stage)

    def diagnostics(self, run_keys: list[str]) -> list[dict]:
        """The stored diagnostics of each run (``{}`` while it is pending or running)."""
        out = []
        for key in run_keys:
            r = self.store.result(key, curves=False) if isinstance(key, str) and key else None
            out.append(dict(r.diagnostics or {}) if r is not None else {})
        return out

    def stored(self, run_keys: list[str]) -> list:
        """The stored :class:`~bondcal.core.results.RunResult` of each run, with its curve (None
        while it is pending or running)."""
        return [self.store.result(k) if isinstance(k, str) and k else None for k in run_keys]

    def close(self) -> None:
        if self._executor is not None:
            try:
                self._executor.close()
            finally:
                self._executor = None


def warn_old_work_root(config: "StudyConfig", first_folder: str | None, events: "EventLog") -> None:
    """One warning line (stderr and ``log.jsonl``) when ``[engine] work_root`` is an absolute path
    inside the folder where the study was first (``first_folder``, :attr:`Store.first_folder`)
    and the study is elsewhere now: the runs' folders are made at the old place (again, after a
    move). A relative ``work_root`` is the study folder's wherever it is; one inside the current
    folder, or anywhere else, is the user's choice."""
    import os
    import sys
    from pathlib import Path

    root = config.engine_options.get("work_root")
    if not (first_folder and isinstance(root, str) and os.path.isabs(root)):
        return
    here, old, full = Path(config.dir).resolve(), Path(first_folder), Path(root).resolve()
    if here == old or full.is_relative_to(here) or not full.is_relative_to(old):
        return
    line = (f"{config.path} [engine] work_root {root!r} is inside {old}, where this study was first; it is now "
            f"{here}, so the runs' folders are made at the old place. Write it relative to the study folder "
            f"(work_root = {full.relative_to(old).as_posix()!r}), or where you want them.")
    events.write("warning", text=line)
    print(f"bondcal: warning: {line}", file=sys.stderr, flush=True)

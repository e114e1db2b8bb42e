"""The stage contract: what a stage reads, what it leaves, and the hash that says it is done.

A stage is one module of :mod:`bondcal.study.stages` that defines ``STAGE = Stage(...)``:

``name``
    The stage's name: its folder ``stages/<name>/``, its run ids ``<name>-001``...
``config``
    The parts of ``study.toml`` it reads (:meth:`bondcal.study.config.StudyConfig.select`): a
    section (``"screening"``), one key (``"inverse.weights"``), ``"model"`` (the complete base
    model), ``"factors"``, ``"engine"`` (name and options) or ``"*"`` (all but ``[executor]``). A
    stage that simulates declares ``"model"`` and ``"engine"``: they set the numbers it gets.
``needs``
    The stages whose results it reads (each comes before it in the pipeline).
``run(ctx) -> result``
    Does the work through a :class:`StageContext`, writes its folder, returns its result.
``load(folder) -> result``
    Reads that result back from a :class:`~bondcal.study.files.StageFolder`, fitting nothing.
``fingerprint(config) -> dict`` (optional)
    Inputs outside the config (the targets stage: the tester files' contents).
``table(folder) -> DataFrame`` (optional)
    Its main table, for :meth:`bondcal.study.Study.results`.
``sections`` (optional)
    The report sections that show it (:class:`ReportSection`), in page order; a section of
    stages the study's method does not use says so instead.
``needs_all`` (optional)
    It needs every stage before it in the pipeline (the report): ``needs`` is filled in when the
    pipeline is made (:func:`bondcal.study.stages.check_pipeline`).
``used(config) -> bool`` (optional)
    Whether the study's ``[calibration] method`` uses the stage (:func:`method_is`). A stage not
    used is not run, its inputs hash is the constant :data:`NOT_USED` (so the stages after it do
    not depend on its settings) and ``bondcal status`` and the report show it as "not used"; its
    folder, if an earlier method left one, is kept.

The stage's **inputs hash** covers its name, :data:`FORMAT`, the config parts it declares, its
fingerprint and the hashes of the stages it needs — nothing else. A stage is done when its
``done.json`` carries the hash of its current inputs, so changing ``[verification]`` reruns the
verification and the report only. A running stage sees only what it declared: reading another
config key, or the result of a stage it does not need, is a bug and raises ``KeyError``.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core.io import jsonable

if TYPE_CHECKING:
    import pandas as pd

    from .config import StudyConfig
    from .events import EventLog
    from .files import StageFolder

#: Version of the stage folders' contract; part of every inputs hash, so stage records written
#: by another version are not taken as done (their stored runs are still reused).
FORMAT = 2

#: The inputs hash of a stage the study's method does not use.
NOT_USED = "not-used"


def inputs_hashes(config: "StudyConfig", stages,
                  unreadable: Callable[[str, Exception], str] | None = None) -> dict[str, str]:
    """The current inputs hash of each of ``stages`` (in pipeline order), :data:`NOT_USED` for a
    stage the study's method does not use: what a stage's ``done.json`` must hold to be done.

    ``unreadable(stage, error)``, for the commands that show what is stored (``status``, the
    report): the hash to take for a stage whose inputs outside study.toml cannot be read now (the
    tester files moved or deleted after the run: ``ConfigError``), instead of raising."""
    from ..core.errors import ConfigError

    out: dict[str, str] = {}
    for stage in stages:
        try:
            out[stage.name] = stage.inputs_hash(config, out) if stage.is_used(config) else NOT_USED
        except ConfigError as exc:
            if unreadable is None:
                raise
            out[stage.name] = unreadable(stage.name, exc)
    return out


def method_is(method: str) -> Callable[["StudyConfig"], bool]:
    """``Stage.used`` of the stages of one ``[calibration] method`` ("paper" or "sequential")."""
    def used(config: "StudyConfig") -> bool:
        return config["calibration"]["method"] == method

    used.__qualname__ = f"method_is({method!r})"
    return used


@dataclass(frozen=True)
class ReportSection:
    """A section of the report that shows a stage (:attr:`Stage.sections`).

    Attributes
    ----------
    id : str
        The section's id in the page (``<section id=...>``) and its place among the others.
    title : str
        Its title where the study's method does not use its stages.
    builder : str or callable
        ``section(ctx) -> Section`` (:mod:`bondcal.report.sections`), or ``"module:function"``
        (imported by the report: the study layer does not import it).
    stages : tuple of str
        The stages it shows (default: the stage that declares it).
    """

    id: str
    title: str
    builder: Any
    stages: tuple[str, ...] = ()


class StageSkipped(Exception):
    """A stage that cannot run in this process (the report without a report builder); not an error.

    Raised before the stage writes anything: the runner keeps the stage's last ``done.json``.
    """


@dataclass(frozen=True)
class Stage:
    """One stage of a study (see the module docstring)."""

    name: str
    run: Callable[["StageContext"], Any]
    load: Callable[["StageFolder"], Any]
    config: tuple[str, ...] = ()
    needs: tuple[str, ...] = ()
    fingerprint: Callable[["StudyConfig"], Mapping[str, Any]] | None = None
    table: Callable[["StageFolder"], "pd.DataFrame"] | None = None
    used: Callable[["StudyConfig"], bool] | None = None
    doc: str = field(default="", compare=False)
    sections: tuple[ReportSection, ...] = field(default=(), compare=False)
    needs_all: bool = False
    #: ``check(config, outcome)``: raises when the stage's outcome (run now, or stored and skipped)
    #: does not fit the config's parts it does not read (the targets stage: the granule's height).
    check: Callable[["StudyConfig", Any], None] | None = field(default=None, compare=False)

    def is_used(self, config: "StudyConfig") -> bool:
        """Whether the study's method runs this stage (always, without ``used``)."""
        return self.used is None or bool(self.used(config))

    def inputs_hash(self, config: "StudyConfig", upstream: Mapping[str, str]) -> str:
        """Hash (16 hex) of this stage's inputs: declared config, fingerprint, upstream hashes."""
        doc = {"stage": self.name, "format": FORMAT,
               "config": {part: config.select(part) for part in self.config if config.hashed(part)},
               "extra": dict(self.fingerprint(config)) if self.fingerprint else {},
               "needs": {n: upstream[n] for n in self.needs}}
        text = json.dumps(jsonable(doc), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


class _Declared(dict):
    """The declared keys of a config section; another key is a bug in the stage."""

    def __init__(self, values: Mapping[str, Any], where: str):
        super().__init__(values)
        self._where = where

    def __missing__(self, key: str):
        raise KeyError(f"{self._where} {key}: read without being declared in Stage.config")


class ConfigView:
    """The parts of a :class:`~bondcal.study.config.StudyConfig` a stage declared.

    ``view[section]`` gives the section (or only its declared keys); ``model``, ``factors``,
    ``seed``, ``engine_name``, ``engine_options``, ``target_values()`` and ``curve_paths()`` need
    ``"model"``, ``"factors"``, ``"study.seed"``, ``"engine"`` and ``"target"``
    (``features``: ``"target.features"``). ``path`` and
    ``dir`` (for messages) are always there.
    """

    def __init__(self, config: "StudyConfig", declared: tuple[str, ...], stage: str):
        self._config = config
        self._declared = set(declared)
        self._stage = stage
        self.path: Path = config.path
        self.dir: Path = config.dir

    def _has(self, part: str) -> bool:
        d = self._declared
        return "*" in d or part in d or part.split(".", 1)[0] in d

    def _need(self, part: str) -> None:
        if not self._has(part):
            raise KeyError(f"stage '{self._stage}' reads '{part}' without declaring it in Stage.config")

    def __getitem__(self, section: str) -> Mapping[str, Any]:
        if self._has(section):
            return self._config[section]
        keys = [p.split(".", 1)[1] for p in self._declared if p.startswith(section + ".")]
        if not keys:
            self._need(section)
        values = self._config[section]
        return _Declared({k: values[k] for k in keys}, f"stage '{self._stage}' [{section}]")

    @property
    def model(self) -> dict[str, Any]:
        self._need("model")
        return self._config.model

    @property
    def factors(self) -> dict[str, tuple[float, float]]:
        self._need("factors")
        return self._config.factors

    @property
    def seed(self) -> int:
        self._need("study.seed")
        return self._config.seed

    @property
    def engine_name(self) -> str:
        self._need("engine")
        return self._config.engine_name

    @property
    def engine_options(self) -> dict[str, Any]:
        self._need("engine")
        return self._config.engine_options

    def target_values(self) -> tuple[float, float] | None:
        self._need("target")
        return self._config.target_values()

    def curve_paths(self) -> list[Path]:
        self._need("target")
        return self._config.curve_paths()

    def curve_groups(self) -> list[tuple[list[Path], dict[str, Any]]]:
        self._need("target")
        return self._config.curve_groups()

    @property
    def features(self) -> tuple[str, ...]:
        """``[target] features`` (the fitted curve features): needs ``"target.features"``."""
        self._need("target.features")
        return self._config.features

    @property
    def runs_config(self) -> "StudyConfig":
        """The whole config, to read an earlier stage's stored runs with the settings they ran on
        (their curves' detector, :mod:`bondcal.study.run_features`). Not an input of this stage:
        the stages that made the runs hash it, and this one hashes their hashes."""
        return self._config

    @property
    def series(self) -> tuple:
        """The test series (:class:`bondcal.study.series.Series`; empty without): needs ``"series"``."""
        self._need("series")
        return self._config.series


class StageContext:
    """What a running stage gets from the runner.

    Attributes
    ----------
    name : str
    config : ConfigView
        The config parts the stage declared.
    folder : StageFolder
        Its folder (writes; strict reads).
    study_dir : Path
    report_builder : callable or None
        ``build(study_dir) -> Path`` given to :class:`~bondcal.study.Study` (the report stage).
    """

    def __init__(self, stage: Stage, config: ConfigView, folder: "StageFolder", *,
                 results: Callable[[str], Any], campaign: Callable[[str, list[dict[str, float]]], "pd.DataFrame"],
                 events: "EventLog", report_builder: Callable[[Path], Path] | None = None,
                 diagnostics: Callable[[list[str]], list[dict]] | None = None,
                 stored: Callable[[list[str]], list] | None = None):
        self.stage = stage
        self.name = stage.name
        self.config = config
        self.folder = folder
        self.study_dir = folder.root
        self.report_builder = report_builder
        self._results = results
        self._campaign = campaign
        self._events = events
        self._diagnostics = diagnostics
        self._stored = stored

    def result(self, stage: str) -> Any:
        """The loaded result of a stage this one needs."""
        if stage not in self.stage.needs:
            raise KeyError(f"stage '{self.name}' reads the result of '{stage}' without declaring it in Stage.needs")
        return self._results(stage)

    def campaign(self, points: list[dict[str, float]], series: str | None = None) -> "pd.DataFrame":
        """Plan ``points`` as this stage's runs, simulate what is not stored, return its runs.

        Calling it again with a longer list keeps the first runs (a path that grows, a
        sequential design that adds batches); their stored results are reused.

        ``series``: a test series' name (the stage declares ``"series"``): the points run on
        that series' model, stored under the label ``<stage>@<series>``
        (:func:`bondcal.study.series.label`).
        """
        for part in ("model", "engine"):
            self.config._need(part)
        if series is None:
            return self._campaign(self.name, points)
        if series not in [s.name for s in self.config.series]:
            raise KeyError(f"stage '{self.name}': no test series {series!r}")
        return self._campaign(self.name, points, series=series)

    def runs_of(self, stage: str, series: str) -> "pd.DataFrame":
        """The stored runs (exact) of an earlier stage this one needs on one test series (the
        label ``<stage>@<series>``), in design order; empty when it has none."""
        from .series import label

        if stage not in self.stage.needs:
            raise KeyError(f"stage '{self.name}' reads the runs of '{stage}' without declaring it in Stage.needs")
        return self.folder.stored_runs(label(stage, series))

    def diagnostics(self, run_keys: list[str]) -> list[dict]:
        """The engine's diagnostics of stored runs (``{}`` for a run not finished), by run key.

        What a run's row does not carry: the packing ensemble's spread
        (``ensemble_sd_displacement_m``, ``ensemble_sd_load_N``, ``ensemble_size``) and the like.
        """
        if self._diagnostics is None:
            return [{} for _ in run_keys]
        return self._diagnostics(list(run_keys))

    def stored(self, run_keys: list[str]) -> list:
        """The stored :class:`~bondcal.core.results.RunResult` of each run with its curve (None
        for a run not finished), by run key."""
        if self._stored is None:
            return [None for _ in run_keys]
        return self._stored(list(run_keys))

    def log(self, event: str, **fields: Any) -> None:
        """One event of this stage in ``log.jsonl``."""
        self._events.write(event, stage=self.name, **fields)

    def note(self, text: str) -> None:
        self.log("note", text=text)

    def tell(self, text: str) -> None:
        """A note the user should see while the study runs: logged, and one line on stderr."""
        import sys

        self.log("note", text=text, told=True)
        print(f"bondcal: stage '{self.name}': {text}", file=sys.stderr, flush=True)

    def decide(self, decision: str, value: Any, automatic: bool, reason: str, **extra: Any) -> dict:
        """Record an automatic (or overridden) decision: ``log.jsonl`` and ``decision.json``."""
        return self._events.decide(self.folder, decision, value, automatic, reason, **extra)

    def require_ok(self, runs: "pd.DataFrame", what: str) -> None:
        """Raise one line naming the first run that is not ok, when ``what`` needs them all."""
        from ..core.errors import InputFileError
        from .series import dead_series_line

        bad = runs[runs["status"] != "ok"]
        if len(bad):
            r = bad.iloc[0]
            raise InputFileError(
                f"stage '{self.name}': run {r['run_id']} is {r['status']} ({r['message'] or 'no message'}); {what} "
                f"needs every run ok ({len(bad)} not ok){dead_series_line(runs)}. Change the ranges, or run again "
                f"with --retry-failed.")

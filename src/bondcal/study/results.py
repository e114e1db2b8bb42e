"""The read-only results of a study folder: what the report (and any other reader) reads.

:class:`StudyResults` gives each stage's typed result, loaded by the stage's own ``load`` from its
folder (:mod:`bondcal.study.stages`), fitting and simulating nothing, and never raising for a
missing or damaged file: the result's field is ``None`` and a :class:`Problem` says what is
missing, where, and how to get it. Where the store or the config hold the same numbers, a lost
file is rebuilt and the problem says so:

* a damaged ``results.csv``: the stage's runs from ``store.sqlite``;
* a lost ``ascent/steps.csv``: the ascent's runs, the targets and paper eq. 7;
* a lost ``factorial/levels.csv``: the distinct factor values of the factorial's runs.

One result no stage writes is computed when asked: :meth:`StudyResults.sensitivity`, the least
squares of ``bondcal sensitivity`` over the stored runs' curve features (read-only, deterministic).

The study's settings come from ``study.toml`` validated by :func:`bondcal.study.config.load`
(:class:`StudySetup`: defaults filled in by the one schema). Only a folder that is not a study
(:class:`~bondcal.core.errors.InputFileError`) or a store of another schema version (the store's
own one-line ``StoreError``) raises.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import columns
from ..columns import RESPONSE_NAMES
from ..core.errors import BondcalError, InputFileError, shell_word
from .files import Problem, StageFolder, note, rel
from .stages import (
    ascent,
    factorial,
    inverse,
    pipeline,
    screening,
    sequential,
    surrogate,
    targets,
    uncertainty,
    verification,
)

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Problem", "StudyResults", "StudySetup"]

@dataclass(frozen=True)
class StudySetup:
    """The settings of a study that are not a stage's result (from the validated ``study.toml``).

    Attributes
    ----------
    name, profile, engine : str
        ``[study] name`` and ``profile``, ``[engine] name`` ("—" when the config is unusable).
    model : dict
        The complete base model (defaults + ``[model]``), SI.
    model_overrides : dict
        The ``[model]`` keys set in study.toml.
    target_values : dict or None
        Response -> the target given as a value in ``[target]`` (None: curves).
    weights : list of float
        ``[inverse] weights`` (eq. 7).
    method : str
        ``[calibration] method`` ("paper" or "sequential").
    tolerance : float
        ``[calibration] tolerance`` (eq. 7, fraction).
    not_used : tuple of str
        The stages the method does not use.
    series_models : dict
        Test series name -> its complete model (``[model]`` with its ``[target.series.model]``
        over it), in file order; empty without series.
    """

    name: str
    profile: str = "—"
    engine: str = "—"
    model: dict[str, Any] = field(default_factory=dict)
    model_overrides: dict[str, Any] = field(default_factory=dict)
    target_values: dict[str, float] | None = None
    weights: list[float] | None = None
    method: str = "paper"
    tolerance: float = 0.01
    not_used: tuple[str, ...] = ()
    series_models: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def other_granule(self) -> list[str]:
        """How the study's granule differs from the paper's, one ``"key = value, not the paper's"``
        each (:func:`bondcal.study.granule.other_granule`); empty for the paper's granule or without a
        model."""
        from .granule import other_granule

        return other_granule(self.model) if self.model else []

    def other_granules(self) -> dict[str, list[str]]:
        """:attr:`other_granule` of each test series' model (``{"": ...}`` of ``[model]`` without
        series): how each granule the study measures differs from the paper's."""
        from .granule import other_granule

        return {name: other_granule(g) for name, g in (self.series_models or {"": self.model}).items()}


class StudyResults:
    """Read-only, tolerant view of the results of the study folder ``root``.

    Raises
    ------
    InputFileError
        ``root`` is not a study folder (no study.toml, stages/ or store.sqlite).
    StoreError
        Its store is of another schema version.
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not self.root.is_dir():
            raise InputFileError(f"{self.root}: no such study folder.")
        if not any((self.root / p).exists() for p in ("study.toml", "stages", "store.sqlite")):
            raise InputFileError(f"{self.root}: not a study folder (no study.toml, stages/ or store.sqlite); "
                                 f"create one with `bondcal init {shell_word(self.root)}`.")
        self.problems: list[Problem] = []
        self._cache: dict[str, Any] = {}
        self._config = None  # the validated study.toml (None: missing or unusable)
        store = self._store()  # raises StoreError (a BondcalError) for another schema version
        if store is not None:
            store.close()
        self.setup = self._setup()

    # -- problems ---------------------------------------------------------------------------
    def refuse_links_under(self, sub: str | Path) -> None:
        """Raise before writing into ``root / sub`` if a link there leads out of the study (the
        report's folder, its tables and figures): :func:`bondcal.study.store.refuse_links_under`."""
        from .store import refuse_links_under

        refuse_links_under(self.root, sub)

    def note(self, stage: str, path: str, kind: str, detail: str) -> None:
        """Record a problem (``path`` relative to the study folder)."""
        note(self.problems, stage, path, kind, detail)

    def problems_of(self, stage: str) -> list[Problem]:
        return [p for p in self.problems if p.stage == stage]

    def rel(self, path: str | Path) -> str:
        """``path`` relative to the study folder (:func:`bondcal.study.files.rel`)."""
        return rel(path, self.root)

    # -- the config -------------------------------------------------------------------------
    def _setup(self) -> StudySetup:
        from ..core.parameters import resolve
        from .config import load

        p = self.root / "study.toml"
        if not p.is_file():
            self.note("study", "study.toml", "missing", "the study config is not in the folder")
            return StudySetup(self.root.name, model=resolve({}), not_used=_not_used("paper"))
        try:
            c = load(p)
        except BondcalError as exc:
            self.note("study", "study.toml", "corrupt", str(exc))
            return StudySetup(self.root.name, model=resolve({}), not_used=_not_used("paper"))
        self._config = c
        values = c.target_values()
        name = c["study"]["name"] if "study.name" in c.given else self.root.name
        profile = str(c["study"]["profile"]) if "study.profile" in c.given else "—"
        return StudySetup(name or self.root.name, profile, c.engine_name,
                          dict(c.model), dict(c.model_overrides),
                          dict(zip(RESPONSE_NAMES, values)) if values is not None else None,
                          list(c["inverse"]["weights"]), c["calibration"]["method"],
                          float(c["calibration"]["tolerance"]),
                          tuple(s.name for s in pipeline() if not s.is_used(c)),
                          {s.name: dict(s.config.model) for s in c.series})

    # -- the store (read-only) --------------------------------------------------------------
    def folder_gone(self, command: str = "report") -> BondcalError:
        """The error of a study folder moved or deleted while ``bondcal COMMAND`` works on it
        (:func:`bondcal.study.store.folder_gone`: one line, the same for the store and the report)."""
        from .store import folder_gone

        return folder_gone(self.root, command)

    def _store(self):
        from .store import STORE_FILE, Store, check_store_kind

        check_store_kind(self.root / STORE_FILE)  # a folder there is said as such, not as "missing"
        if not (self.root / STORE_FILE).is_file():
            return None
        return Store.open(self.root, readonly=True)

    def _stage_runs(self, stage: str) -> "pd.DataFrame | None":
        """The runs planned by ``stage`` in the store (None without a readable store)."""
        try:
            store = self._store()
        except BondcalError:
            return None
        if store is None:
            return None
        try:
            return store.runs(stage)
        finally:
            store.close()

    def has_store(self) -> bool:
        return (self.root / "store.sqlite").is_file()

    def runs(self, columns: "Sequence[str] | None" = None) -> "pd.DataFrame | None":
        """Every stored simulation (``Store.all_runs``; ``columns``: those of its columns only, what
        the report's counts read), or None when there is no readable store."""
        try:
            store = self._store()
        except BondcalError as exc:
            self.note("store", "store.sqlite", "corrupt", str(exc))
            return None
        if store is None:
            self.note("store", "store.sqlite", "missing", "no store: no run log")
            return None
        try:
            return store.all_runs() if columns is None else store.all_runs(columns=columns)
        finally:
            store.close()

    def curve(self, run_key: str) -> dict[str, np.ndarray] | None:
        """The stored force-travel curve of a run (``curves/<run_key>.npz``), or None."""
        if not isinstance(run_key, str) or not run_key:
            return None
        p = self.root / "curves" / f"{run_key}.npz"
        if not p.is_file():
            return None
        try:
            with np.load(p, allow_pickle=False) as z:
                return {k: np.asarray(z[k], float) for k in z.files}
        except Exception as exc:  # zipfile, numpy and OS errors alike
            self.note("store", self.rel(p), "corrupt", f"curve cannot be read ({type(exc).__name__})")
            return None

    # -- the log ----------------------------------------------------------------------------
    def log(self) -> list[dict]:
        """Events of ``log.jsonl``; a bad line is skipped and reported."""
        p = self.root / "log.jsonl"
        if not p.is_file():
            self.note("study", "log.jsonl", "missing", "no event log")
            return []
        events = []
        for i, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if not line.strip():
                continue
            try:
                ev = json.loads(line)
            except (ValueError, RecursionError):
                self.note("study", f"log.jsonl:{i}", "corrupt", "line is not JSON; skipped")
                continue
            if isinstance(ev, dict):
                events.append(ev)
        return events

    def stage_failures(self) -> dict[str, str]:
        """Stage -> the one line it stopped with in the last ``bondcal run`` that ran it (a
        ``stage-failed`` event not followed by that stage's start or end), in pipeline order."""
        if getattr(self, "_failures", None) is None:
            out: dict[str, str] = {}
            for ev in self.log():
                st = ev.get("stage")
                if ev.get("event") == "stage-failed" and isinstance(st, str):
                    out[st] = str(ev.get("error", ""))
                elif ev.get("event") in ("stage-start", "stage-done") and isinstance(st, str):
                    out.pop(st, None)
            self._failures = out
        return dict(self._failures)

    def stopped_in(self, stages: tuple[str, ...], until: str | None) -> tuple[str, str] | None:
        """(stage, line) of the first stage of the pipeline up to ``until`` (or among ``stages``)
        that the last run stopped in (:meth:`stage_failures`), or None: why a section is missing."""
        from .stages import STAGES

        failures = self.stage_failures()
        upto = list(STAGES[: STAGES.index(until) + 1]) if until in STAGES else []
        for st in [*upto, *stages]:
            if st in failures:
                return st, failures[st]
        return None

    def decisions(self, stage: str) -> list[dict]:
        """The decisions of ``stage``: its decision.json and the log's decision events since the stage
        last started (an earlier computation, with another study.toml, decided other things), deduplicated."""
        out, seen = [], set()
        if self.not_current(stage):
            return []
        items = self.folder(stage).decisions()
        log = self.log()
        starts = [i for i, e in enumerate(log) if e.get("event") == "stage-start" and e.get("stage") == stage]
        since = starts[-1] if starts else 0  # an earlier computation's decisions are not this one's
        items += [e for e in log[since:] if e.get("event") == "decision" and e.get("stage") == stage]
        for it in items:
            key = (str(it.get("decision")), json.dumps(it.get("value"), sort_keys=True, default=str))
            if key not in seen:
                seen.add(key)
                out.append(it)
        return out

    # -- stage results ----------------------------------------------------------------------
    def folder(self, stage: str) -> StageFolder:
        """The tolerant folder of ``stage`` (its reads note problems here)."""
        return StageFolder(self.root, stage, problems=self.problems, runs=self._stage_runs)

    def _load(self, stage: str, load, mend=None):
        """``load(folder)`` of ``stage``, once; ``mend(result)`` rebuilds what the folder lost. A load
        that raises on a damaged file is noted (``corrupt``) and read as a stage with no files."""
        if stage not in self._cache:
            try:
                out = load(self.folder(stage))
            except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
                # a hand-edited file the stage's load does not check (targets.json "n_curves": "many")
                self.note(stage, f"stages/{stage}/", "corrupt", f"cannot be read ({type(exc).__name__}: {exc}); "
                          f"run `bondcal run {shell_word(self.root / 'study.toml')} --from {stage}` to write it again")
                out = load(self._nothing(stage))
            if mend is not None:
                mend(out)
            self._cache[stage] = out
        return self._cache[stage]

    def result(self, stage: str) -> Any:
        """The result of any registered stage (:func:`bondcal.study.stages.pipeline`), loaded once by
        the stage's own ``load`` from its tolerant folder; what the store or the config can rebuild
        is rebuilt (the ascent's steps, the factorial's levels).

        Raises
        ------
        KeyError
            ``stage`` is not a registered stage.
        """
        spec = next((s for s in pipeline() if s.name == stage), None)
        if spec is None:
            raise KeyError(f"no stage {stage!r} (stages: {', '.join(s.name for s in pipeline())})")
        if stage not in self._cache and self.not_current(stage):
            self._cache[stage] = spec.load(self._nothing(stage))  # the result of a stage with no files
        mend = getattr(self, f"_mend_{stage}", None)
        return self._load(stage, spec.load, mend)

    def not_current(self, stage: str) -> str:
        """Why the files in ``stages/<stage>/`` are not the stage's result for the current study.toml
        ("" when they are, or when that cannot be told), noted once as a ``stale`` problem.

        They are not when its ``done.json`` holds another inputs hash (computed with an earlier
        study.toml: ``bondcal status`` shows it ``stale``) or is missing beside other files (the
        stage was marked not done by ``run --from`` or a retry, or stopped before it finished). A
        ``done.json`` of another stage-folder format (an older bondcal) is read as it is.
        """
        from .stage import FORMAT, NOT_USED

        d = self.root / "stages" / stage
        if self._config is None or not d.is_dir() or not any(p.name != "done.json" for p in d.iterdir()):
            return ""
        h = self._hashes().get(stage)
        rec = self._done(stage)
        if h in (None, NOT_USED) or (rec and rec.get("format") != FORMAT):
            return ""
        if not rec:
            why = "the stage is not done (no done.json: marked not done, or stopped before it finished)"
        elif rec.get("inputs_hash") == h:
            return ""
        else:
            why = "computed with an earlier study.toml (its done.json holds other inputs)"
        self.note(stage, self.rel(d / "done.json"), "stale",
                  f"{why}; its files are not shown. Run `bondcal run {shell_word(self.root / 'study.toml')} --until {stage}`")
        return why

    def _hashes(self) -> dict[str, str]:
        if "_hashes" not in self._cache:
            from .stage import inputs_hashes

            def stored(stage: str, exc: Exception) -> str:  # its tester files moved: as recorded
                self.note("study", "[target] curves", "missing", f"{str(exc).rstrip('.')}; the {stage} stage is "
                          f"shown as it ran.")
                return self._done(stage).get("inputs_hash") or "unreadable"

            self._cache["_hashes"] = inputs_hashes(self._config, pipeline(), stored)
        return self._cache["_hashes"]

    def _done(self, stage: str) -> dict:
        """The stage's ``done.json`` ({} when missing or unreadable)."""
        from ..limits import read_input_text

        try:
            d = json.loads(read_input_text(self.root / "stages" / stage / "done.json", "stage record"))
        except (OSError, ValueError, RecursionError, BondcalError):
            return {}
        return d if isinstance(d, dict) else {}

    def _nothing(self, stage: str) -> StageFolder:
        """A tolerant folder of ``stage`` with no files and no runs (its problems are dropped)."""
        import pandas as pd

        f = StageFolder(self.root, stage, problems=[], runs=lambda label: pd.DataFrame(columns=["status"]))
        f.dir = self.root / "stages" / f".{stage}.not-current"
        return f

    def targets(self) -> "targets.TargetsOutcome | None":
        """The targets (the stage's), else the values given in ``[target]``, else None."""
        t = self.result("targets")
        if t is None and self.setup.target_values is not None:
            return targets.TargetsOutcome(dict(self.setup.target_values), "values")
        return t

    def screening(self) -> "screening.ScreeningOutcome":
        return self.result("screening")

    def ascent(self) -> "ascent.AscentOutcome":
        """The ascent; its steps rebuilt from its runs and the targets (eq. 7) when ``steps.csv`` is lost."""
        return self.result("ascent")

    def _mend_ascent(self, out: "ascent.AscentOutcome") -> None:
        if out.steps is None:
            out.steps = self._rebuild_steps(out.runs)

    def factorial(self) -> "factorial.FactorialOutcome":
        """The factorial; its levels rebuilt from its runs when ``levels.csv`` is lost."""
        return self.result("factorial")

    def _mend_factorial(self, out: "factorial.FactorialOutcome") -> None:
        if out.levels is None and out.runs is not None:
            out.levels = self._rebuild_levels(out.runs)

    def surrogate(self) -> "surrogate.SurrogateOutcome":
        return self.result("surrogate")

    def inverse(self) -> "inverse.InverseOutcome":
        return self.result("inverse")

    def verification(self) -> "verification.VerificationOutcome":
        return self.result("verification")

    def sequential(self) -> "sequential.SequentialOutcome":
        return self.result("sequential")

    def uncertainty(self) -> "uncertainty.UncertaintyOutcome":
        """The uncertainty stage's outcome; its out-of-reach line with a sentence on the study's
        granule when it suggests a bond radius above the packing's spheres
        (:func:`bondcal.study.granule.reach_caveat`)."""
        from dataclasses import replace

        from .granule import reach_caveat

        out = self.result("uncertainty")
        info = getattr(out, "info", None)
        extra = reach_caveat(self.setup.model, info.get("diagnosis")) if isinstance(info, dict) and info.get("line") else ""
        return replace(out, info={**info, "line": info["line"] + extra}) if extra else out

    def advice(self) -> tuple[dict | None, str]:
        """``bondcal advise``'s ``advice/advice.json`` and its state: "" (none), "ok", "stale" (the
        posterior changed since), or why it cannot be read (a problem is noted; the document is None)."""
        from .advise import read_advice

        doc, state = read_advice(self.root)
        if doc is None and state:
            self.note("advice", "advice/advice.json", "corrupt", f"{state}; run `bondcal advise {shell_word(self.root)}` again")
        return doc, state

    def sensitivity(self, max_runs: int | None = None) -> list[tuple[str | None, Any]]:
        """The feature x factor sensitivity table of the stored runs (``bondcal sensitivity``'s
        :func:`bondcal.study.sensitivity.study_sensitivity`, computed from the store each time;
        ``max_runs``: over at most that many runs of each table, its sample).

        Returns
        -------
        list of (series, StudySensitivity or str)
            Without test series one entry (series None) over every stored run; with them one per
            series over its runs (``<stage>@<series>``, read with its model). Where there is no
            table (too few ok runs with a curve, no store) the entry is the one-line reason.
        """
        from .sensitivity import study_sensitivity
        from .series import series_of_label

        try:
            store = self._store()
        except BondcalError as exc:
            return [(None, str(exc))]
        if store is None:
            return [(None, "no store.sqlite: no stored runs")]
        try:
            labels = store.stages()
        finally:
            store.close()
        groups: dict[str | None, list[str] | None] = {None: None}
        by_series = [(series_of_label(lab), lab) for lab in labels if series_of_label(lab) is not None]
        if by_series:
            groups = {}
            for name, lab in by_series:
                groups.setdefault(name, []).append(lab)
        out: list[tuple[str | None, Any]] = []
        for name, stages in groups.items():
            try:
                out.append((name, study_sensitivity(self.root, stages=stages, max_runs=max_runs)))
            except BondcalError as exc:
                out.append((name, str(exc)))
        return out

    @staticmethod
    def stage_sections() -> tuple[tuple[Any, tuple[str, ...], bool], ...]:
        """The report sections the registered stages declare (``Stage.sections``), in pipeline order:
        (:class:`~bondcal.study.stage.ReportSection`, the stages it shows, whether one of them
        depends on the ``[calibration] method``). Needs no study folder."""
        stages = pipeline()
        conditional = {s.name for s in stages if s.used is not None}
        out = []
        for s in stages:
            for sec in s.sections:
                shown = tuple(sec.stages) or (s.name,)
                out.append((sec, shown, any(n in conditional for n in shown)))
        return tuple(out)

    def used(self, stage: str) -> bool:
        """Whether the study's ``[calibration] method`` uses ``stage``."""
        return stage not in self.setup.not_used

    def best(self) -> dict | None:
        """The calibrated set of the study's method: the verification's ``best.json`` (paper) or the
        sequential stage's (its best run), or None."""
        return (self.sequential() if self.setup.method == "sequential" else self.verification()).best

    # -- rebuilds ---------------------------------------------------------------------------
    def _replace(self, stage: str, name: str, detail: str) -> bool:
        """Turn the missing/corrupt problem of ``stages/<stage>/<name>`` into a rebuilt one."""
        prob = [p for p in self.problems_of(stage) if p.path.endswith(name)]
        if not prob:
            return False
        self.problems.remove(prob[0])
        self.note(stage, prob[0].path, "rebuilt", f"{prob[0].kind} ({prob[0].detail}); {detail}")
        return True

    def _rebuild_steps(self, runs: "pd.DataFrame | None") -> "pd.DataFrame | None":
        """Table 4 from the ascent's runs and the target (paper eq. 7)."""
        from ..doe.objective import relative_error, weighted_relative_error

        if runs is None:
            runs = self._stage_runs("ascent")
            runs = None if runs is None or runs.empty else runs
        t = self.targets()
        if runs is None or t is None or not [p for p in self.problems_of("ascent") if p.path.endswith("steps.csv")]:
            return None
        steps = runs[_paper_order(runs.columns) + list(RESPONSE_NAMES)].copy()
        steps.insert(0, "step", runs["run"].to_numpy() if "run" in runs else np.arange(1, len(runs) + 1))
        tv = [float(t.values[r]) for r in RESPONSE_NAMES]
        for r, v in zip(RESPONSE_NAMES, tv):
            steps[columns.rel_error(r)] = relative_error(steps[r], v)
        steps[columns.REL_ERROR_WEIGHTED] = weighted_relative_error(steps[list(RESPONSE_NAMES)].to_numpy(float), tv,
                                                                    self.setup.weights)
        self._replace("ascent", "steps.csv", "rebuilt from the ascent runs and the target (eq. 7)")
        return steps

    def _rebuild_levels(self, runs: "pd.DataFrame") -> "pd.DataFrame | None":
        """Table 5 from the distinct factor values of the factorial runs."""
        import pandas as pd

        facs = [f for f in _paper_order(runs.columns) if runs[f].nunique() > 1]
        if not facs or not [p for p in self.problems_of("factorial") if p.path.endswith("levels.csv")]:
            return None
        vals = {f: sorted(runs[f].unique()) for f in facs}
        if len({len(v) for v in vals.values()}) != 1:
            return None
        out = pd.DataFrame([{"factor": f, **{f"level{i + 1}": x for i, x in enumerate(v)}} for f, v in vals.items()])
        self._replace("factorial", "levels.csv", "rebuilt from the factorial runs")
        return out


def _not_used(method: str) -> tuple[str, ...]:
    """The stages a method does not use, without a config to ask (``paper`` when it is unusable)."""
    return tuple(s.name for s in pipeline() if s.used is not None and not s.used({"calibration": {"method": method}}))


def _paper_order(names) -> list[str]:
    """The parameter-key columns among ``names`` in the paper's X1..X5 order, others after."""
    from ..core.parameters import PARAMETERS

    keys = [c for c in names if c in PARAMETERS]
    return sorted(keys, key=lambda k: (PARAMETERS[k].symbol or "X9", keys.index(k)))

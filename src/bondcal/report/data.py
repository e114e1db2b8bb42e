"""Reading a study folder for the report, tolerant of what is missing or damaged.

Every read goes through :class:`StudyFolder`, which never raises for a missing or unreadable stage
file: it returns ``None`` and records a :class:`Problem` (what, where, how to fix), so the report
can say what is missing and still render the rest. A stage file that cannot be parsed is rebuilt
from the store where the store holds the same numbers (the results of a stage are its stored
runs); the report says so. Only a folder that is not a study (:class:`InputFileError`) or a store
of another schema version (the store's own one-line ``StoreError``) is fatal.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import BondcalError, InputFileError

STAGES = ("targets", "screening", "ascent", "factorial", "surrogate", "inverse", "verification")


@dataclass(frozen=True)
class Problem:
    """Something the report could not read as it should.

    Attributes
    ----------
    stage : str
    path : str
        Path relative to the study folder.
    kind : {"missing", "corrupt", "rebuilt"}
    detail : str
        One line for the reader.
    """

    stage: str
    path: str
    kind: str
    detail: str


@dataclass
class StudyFolder:
    """Read-only view of a study folder ``root`` (see docs/layout.md)."""

    root: Path
    problems: list[Problem] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.root = Path(self.root)
        if not self.root.is_dir():
            raise InputFileError(f"{self.root}: no such study folder.")
        if not (self.root / "study.toml").is_file() and not (self.root / "stages").is_dir() \
                and not (self.root / "store.sqlite").is_file():
            raise InputFileError(
                f"{self.root}: not a study folder (no study.toml, stages/ or store.sqlite); "
                f"create one with `bondcal init {self.root}`.")
        self._check_version()

    # -- problems ---------------------------------------------------------------------------
    def _note(self, stage: str, rel: str, kind: str, detail: str) -> None:
        p = Problem(stage, rel, kind, detail)
        if p not in self.problems:
            self.problems.append(p)

    def problems_of(self, stage: str) -> list[Problem]:
        return [p for p in self.problems if p.stage == stage]

    # -- the store (through bondcal.study.store, read-only) ----------------------------------
    def _store(self):
        """The study's store opened read-only, or None when there is no store file."""
        from ..study.store import STORE_FILE, Store

        if not (self.root / STORE_FILE).is_file():
            return None
        return Store.open(self.root, readonly=True)

    def _check_version(self) -> None:
        """Refuse a store of another schema version (the store's own one-line message)."""
        store = self._store()  # raises StoreError (a BondcalError) for another version
        if store is not None:
            store.close()

    # -- files ------------------------------------------------------------------------------
    def path(self, stage: str, name: str) -> Path:
        return self.root / "stages" / stage / name

    def rel(self, p: Path) -> str:
        try:
            return str(Path(p).relative_to(self.root))
        except ValueError:
            return str(p)

    def has_stage(self, stage: str) -> bool:
        return (self.root / "stages" / stage).is_dir()

    def csv(self, stage: str, name: str, *, required: bool = True,
            columns: tuple[str, ...] = ()) -> pd.DataFrame | None:
        """``stages/<stage>/<name>`` as a DataFrame; None (and a Problem) when missing or bad."""
        p = self.path(stage, name)
        if not p.is_file():
            if required:
                self._note(stage, self.rel(p), "missing", "not written yet")
            return None
        try:
            df = pd.read_csv(p)
        except Exception as exc:  # pandas raises several kinds for damaged files
            first = str(exc).splitlines()[0] if str(exc) else ""
            return self._damaged(stage, name, f"cannot be read ({type(exc).__name__}: {first})")
        missing = [c for c in columns if c not in df.columns]
        if missing or df.empty:
            return self._damaged(stage, name, f"lacks column(s) {', '.join(missing)}" if missing else "has no rows")
        return df

    def _damaged(self, stage: str, name: str, why: str) -> pd.DataFrame | None:
        """Note a damaged stage file; rebuild it from the store when the store holds it."""
        rel = self.rel(self.path(stage, name))
        df = self._rebuild(stage, name)
        if df is None:
            self._note(stage, rel, "corrupt", why)
        else:
            self._note(stage, rel, "rebuilt", f"{why}; rebuilt from store.sqlite ({len(df)} runs of stage '{stage}')")
        return df

    def json(self, stage: str, name: str, *, required: bool = True) -> dict | None:
        """``stages/<stage>/<name>`` parsed; None (and a Problem) when missing or bad."""
        p = self.path(stage, name)
        if not p.is_file():
            if required:
                self._note(stage, self.rel(p), "missing", "not written yet")
            return None
        try:
            obj = json.loads(p.read_text(encoding="utf-8"))
        except (ValueError, UnicodeDecodeError) as exc:
            self._note(stage, self.rel(p), "corrupt", f"is not valid JSON ({exc})")
            return None
        return obj if isinstance(obj, dict) else {"value": obj}

    def config(self) -> dict:
        """study.toml parsed ({} with a Problem when missing or invalid)."""
        p = self.root / "study.toml"
        if not p.is_file():
            self._note("study", "study.toml", "missing", "the study config is not in the folder")
            return {}
        try:
            return tomllib.loads(p.read_text(encoding="utf-8"))
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            self._note("study", "study.toml", "corrupt", f"is not valid TOML ({exc})")
            return {}

    def log(self) -> list[dict]:
        """Events of log.jsonl; a bad line is skipped and reported."""
        p = self.root / "log.jsonl"
        if not p.is_file():
            self._note("study", "log.jsonl", "missing", "no event log")
            return []
        events = []
        for i, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if not line.strip():
                continue
            try:
                ev = json.loads(line)
            except ValueError:
                self._note("study", f"log.jsonl:{i}", "corrupt", "line is not JSON; skipped")
                continue
            if isinstance(ev, dict):
                events.append(ev)
        return events

    def decisions(self, stage: str) -> list[dict]:
        """Automatic decisions of ``stage``: decision.json and the log's decision events, deduplicated."""
        out: list[dict] = []
        seen = set()
        d = self.json(stage, "decision.json", required=False)
        items = []
        if d is not None:
            items += d.get("decisions", [d]) if isinstance(d.get("decisions"), list) else [d]
        items += [e for e in self.log() if e.get("event") == "decision" and e.get("stage") == stage]
        for it in items:
            key = (str(it.get("decision")), json.dumps(it.get("value"), sort_keys=True, default=str))
            if key in seen:
                continue
            seen.add(key)
            out.append(it)
        return out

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
        except Exception as exc:
            self._note("store", self.rel(p), "corrupt", f"curve cannot be read ({type(exc).__name__})")
            return None

    def runs(self) -> pd.DataFrame | None:
        """Every stored simulation (``Store.all_runs``) or None when there is no readable store."""
        try:
            store = self._store()
        except BondcalError as exc:
            self._note("store", "store.sqlite", "corrupt", str(exc))
            return None
        if store is None:
            self._note("store", "store.sqlite", "missing", "no store: no run log")
            return None
        try:
            return store.all_runs()
        finally:
            store.close()

    def stage_counts(self) -> dict[str, dict[str, int]]:
        """Runs per state for each stage planned in the store ({} without a store)."""
        try:
            store = self._store()
        except BondcalError:
            return {}
        if store is None:
            return {}
        try:
            return {st: store.counts(st) for st in store.stages()}
        finally:
            store.close()

    def _rebuild(self, stage: str, name: str) -> pd.DataFrame | None:
        """A stage's results table rebuilt from the store (the runs planned by that stage)."""
        if name != "results.csv":
            return None
        try:
            store = self._store()
        except BondcalError:
            return None
        if store is None:
            return None
        try:
            df = store.runs(stage)
        finally:
            store.close()
        return None if df.empty else df

"""The files of one stage, ``DIR/stages/<stage>/``: written atomically, read strictly or tolerantly.

A :class:`StageFolder` is what a stage writes its result to and what its result is loaded from.
It reads in one of two modes:

* **strict** (the runner: a stage loading the results it needs): a missing file raises
  :class:`~bondcal.core.errors.ConfigError` ("run stage S first"), a damaged one
  :class:`~bondcal.core.errors.InputFileError` ("run again with --from S"); a stage's runs come
  from the store, exact.
* **tolerant** (the report, through :class:`bondcal.study.results.StudyResults`): nothing raises;
  a missing or damaged file gives ``None`` and a :class:`Problem`, and a damaged ``results.csv``
  is rebuilt from the store, which holds the same runs.

Every write goes through a temporary file and a rename, so a stage file is never half-written;
an ``OSError`` becomes one line naming the file.
"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..atomic import atomic_write_bytes
from ..core.errors import ConfigError, InputFileError
from ..core.io import jsonable

if TYPE_CHECKING:
    import pandas as pd

#: How a stage's planned runs are read from the store: ``runs(stage) -> DataFrame or None``.
RunsReader = Callable[[str], "pd.DataFrame | None"]


def rel(path: str | Path, root: str | Path) -> str:
    """``path`` relative to the study folder ``root``, as problems and messages name it; ``path``
    as given when it is outside ``root``."""
    try:
        return str(Path(path).relative_to(root))
    except ValueError:
        return str(path)


@dataclass(frozen=True)
class Problem:
    """Something a tolerant read could not get as it should.

    Attributes
    ----------
    stage : str
        The stage (or ``study``, ``store``, ``calibrated``) it belongs to.
    path : str
        Path relative to the study folder.
    kind : {"missing", "corrupt", "rebuilt", "old", "stale", "failed"}
        ``old``: a file a study folder written by an older bondcal does not have. ``stale``: a
        stage whose files are not its result for the current study.toml (not shown). ``failed``: a
        report section or figure that raised.
    detail : str
        One line for the reader.
    """

    stage: str
    path: str
    kind: str
    detail: str


def note(problems: list[Problem], stage: str, path: str, kind: str, detail: str) -> None:
    """Add a problem once."""
    p = Problem(stage, path, kind, detail)
    if p not in problems:
        problems.append(p)


class StageFolder:
    """``root/stages/<stage>/``: the writes of a stage and the reads of its result.

    Parameters
    ----------
    root : path
        The study folder.
    stage : str
    problems : list of Problem, optional
        Tolerant mode: reads note what is missing or damaged here and return None. Without it,
        reads are strict and raise.
    runs : callable, optional
        ``runs(stage)``: the stage's planned runs from the store (strict: the source of
        :meth:`runs`; tolerant: what a damaged ``results.csv`` is rebuilt from).
    """

    def __init__(self, root: str | Path, stage: str, *, problems: list[Problem] | None = None,
                 runs: RunsReader | None = None):
        self.root = Path(root)
        self.stage = stage
        self.dir = self.root / "stages" / stage
        self.problems = problems
        self._runs = runs

    @property
    def strict(self) -> bool:
        return self.problems is None

    def path(self, name: str) -> Path:
        return self.dir / name

    def rel(self, path: str | Path) -> str:
        """``path`` relative to the study folder (as problems and messages name it)."""
        return rel(path, self.root)

    def exists(self, name: str) -> bool:
        return self.path(name).is_file()

    def note(self, name: str, kind: str, detail: str) -> None:
        """Record a problem with ``name`` (tolerant mode; ignored when strict)."""
        if self.problems is not None:
            note(self.problems, self.stage, self.rel(self.path(name)), kind, detail)

    # -- writes -----------------------------------------------------------------------------
    def prepare(self) -> None:
        """Create the folder and remove what says the stage is done (done.json, decision.json)."""
        self._check_root()
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            for name in ("done.json", "decision.json"):
                self.path(name).unlink(missing_ok=True)
        except OSError as exc:
            raise _write_error(self.dir, exc) from None

    def _check_root(self) -> None:
        """Refuse to write when the study folder is gone (moved or deleted during the run): each
        write creates its missing folders, and would make a new study folder at the old place."""
        if not self.root.is_dir():
            from .store import folder_gone

            raise folder_gone(self.root)

    def write_bytes(self, name: str, data: bytes) -> Path:
        path = self.path(name)
        self._check_root()
        try:
            return atomic_write_bytes(path, data)
        except OSError as exc:
            raise _write_error(path, exc) from None

    def write_text(self, name: str, text: str) -> Path:
        return self.write_bytes(name, text.encode("utf-8"))

    def write_json(self, name: str, obj: Any) -> Path:
        """Strict JSON (NaN and infinities as null), indented."""
        return self.write_text(name, json.dumps(jsonable(obj), indent=2, sort_keys=False) + "\n")

    def write_csv(self, name: str, frame: "pd.DataFrame") -> Path:
        """CSV without the index, numbers to 10 significant digits (the study's table format)."""
        return self.write_text(name, frame.to_csv(index=False, float_format="%.10g"))

    def write_npz(self, name: str, /, **arrays: np.ndarray) -> Path:
        """Arrays as an uncompressed NPZ (numbers and text only: it loads without pickle)."""
        buf = io.BytesIO()
        np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
        return self.write_bytes(name, buf.getvalue())

    def remove(self, name: str) -> None:
        try:
            self.path(name).unlink(missing_ok=True)
        except OSError as exc:
            raise _write_error(self.path(name), exc) from None

    # -- reads ------------------------------------------------------------------------------
    def _missing(self, name: str, required: bool):
        """A file that is not there: None when optional; else strict raises, tolerant notes it."""
        if not required:
            return None
        if self.strict:
            raise ConfigError(f"{self.path(name)}: missing; run stage '{self.stage}' first "
                              f"(bondcal run STUDY --until {self.stage}).")
        self.note(name, "missing", "not written yet")
        return None

    def corrupt(self, name: str, why: str):
        """A file that is there but unusable (``why``): strict raises, tolerant notes it; None."""
        if self.strict:
            raise InputFileError(f"{self.path(name)}: {why}; run again with --from {self.stage}.")
        self.note(name, "corrupt", why)
        return None

    def json(self, name: str, *, required: bool = True) -> Any:
        """``name`` parsed (strict), or None with a problem (tolerant; a list comes as ``{"value": ...}``)."""
        p = self.path(name)
        if not p.is_file():
            return self._missing(name, required)
        from ..core.errors import BondcalError
        from ..limits import read_input_text

        try:  # a regular file of at most max_data_bytes (the study folder may come from someone else)
            obj = json.loads(read_input_text(p, "stage file"))
        except RecursionError:
            return self.corrupt(name, "is JSON nested too deeply")
        except BondcalError as exc:
            return self.corrupt(name, str(exc).removeprefix(f"{p}: "))
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            return self.corrupt(name, f"is not valid JSON ({exc})" if not self.strict else f"cannot be read ({exc})")
        if self.strict or isinstance(obj, dict):
            return obj
        return {"value": obj}

    def csv(self, name: str, *, required: bool = True, columns: tuple[str, ...] = ()) -> "pd.DataFrame | None":
        """``name`` as a DataFrame; it must have ``columns`` and at least one row."""
        import pandas as pd

        p = self.path(name)
        if not p.is_file():
            return self._missing(name, required)
        try:
            df = pd.read_csv(p)
        except Exception as exc:  # pandas raises several kinds for damaged files
            first = str(exc).splitlines()[0] if str(exc) else ""
            return self._damaged(name, f"cannot be read ({type(exc).__name__}: {first})")
        missing = [c for c in columns if c not in df.columns]
        if missing or df.empty:
            return self._damaged(name, f"lacks column(s) {', '.join(missing)}" if missing else "has no rows")
        return df

    def _damaged(self, name: str, why: str) -> "pd.DataFrame | None":
        """A damaged file: strict raises; tolerant rebuilds a results table from the store."""
        if self.strict:
            return self.corrupt(name, why)
        df = self._rebuild(name)
        if df is None:
            self.note(name, "corrupt", why)
        else:
            self.note(name, "rebuilt", f"{why}; rebuilt from store.sqlite ({len(df)} runs of stage '{self.stage}')")
        return df

    def _rebuild(self, name: str) -> "pd.DataFrame | None":
        if name != "results.csv" or self._runs is None:
            return None
        df = self._runs(self.stage)
        return None if df is None or df.empty else df

    def npz(self, name: str, *, required: bool = True) -> dict[str, np.ndarray] | None:
        """The arrays of ``name`` (loaded without pickle)."""
        p = self.path(name)
        if not p.is_file():
            return self._missing(name, required)
        try:
            with np.load(p, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except Exception as exc:  # zipfile, numpy and OS errors alike: the file is unusable
            return self.corrupt(name, f"cannot be read ({type(exc).__name__})")

    def runs(self, *, required: bool = True) -> "pd.DataFrame | None":
        """The stage's runs: from the store (strict, exact), else ``results.csv`` (tolerant)."""
        if self.strict:
            if self._runs is None:
                raise AssertionError("a strict StageFolder needs the store to read runs")
            return self._runs(self.stage)
        df = self.csv("results.csv", required=required, columns=("status",))
        why = None if df is None else bad_crushing_point(df)
        return self._damaged("results.csv", why) if why else df

    def stored_runs(self, label: str) -> "pd.DataFrame":
        """The store's runs of a stage label (``factorial``, ``factorial@small``), exact."""
        if self._runs is None:
            raise AssertionError("this StageFolder has no store to read runs from")
        return self._runs(label)

    def decisions(self, *, required: bool = False) -> list[dict]:
        """The decisions in ``decision.json`` (one object, or ``{"stage", "decisions": [...]}``)."""
        d = self.json("decision.json", required=required)
        if not isinstance(d, dict):
            return []
        items = d.get("decisions", [d]) if isinstance(d.get("decisions", [d]), list) else [d]
        return [x for x in items if isinstance(x, dict)]

    def decision(self, name: str) -> dict | None:
        """The decision ``name`` (strict: raises when it is not there)."""
        for d in self.decisions(required=self.strict):
            if d.get("decision") == name:
                return d
        if self.strict:
            raise InputFileError(f"{self.path('decision.json')}: no '{name}' decision; run again with "
                                 f"--from {self.stage}.")
        return None


def bad_crushing_point(runs: "pd.DataFrame") -> str | None:
    """Why a results table is damaged where an ``ok`` run's crushing point (every series' with test
    series) is not a finite positive number, as the store holds every ``ok`` run's; None when none
    is. A hand-edited ``inf``, ``-5`` or ``abc`` was drawn, or left out of the means, without a word."""
    import pandas as pd

    from ..columns import RESPONSE_NAMES, split_series_column

    ok = runs["status"].astype(str).to_numpy() == "ok"
    for col in runs.columns:
        if split_series_column(str(col))[1] not in RESPONSE_NAMES:
            continue
        v = pd.to_numeric(runs[col], errors="coerce").to_numpy(float)
        bad = np.flatnonzero(ok & ~(np.isfinite(v) & (v > 0)))
        if bad.size:
            i = int(bad[0])
            run, value = runs["run_id"].iloc[i] if "run_id" in runs else f"row {i + 1}", runs[col].iloc[i]
            shown = repr(value) if isinstance(value, str) else value
            return (f"run {run}: status ok but {col} is {shown}, not a positive number"
                    + (f" ({bad.size} such rows)" if bad.size > 1 else ""))
    return None


def _write_error(path: Path, exc: OSError):
    from .store import StoreError

    return StoreError(f"{path}: cannot be written ({exc.strerror or exc}).")


def mark_not_done(root: str | Path, stages: "list[str] | tuple[str, ...]") -> list[str]:
    """Remove the ``done.json`` of each of ``stages`` (a stage and every stage after it, in
    pipeline order), **the last one first**; return the stages that had one, in pipeline order.

    Later stages go first so that a kill (SIGINT, SIGKILL, a power cut: each folder is fsynced
    after its record goes) at any moment leaves the done stages a prefix of the pipeline: a stage
    is never left done while one it was computed from is not, which the next plain ``bondcal run``
    would compute again under the same inputs hash and the later stage would not follow. A
    link in place of a ``done.json`` is left alone (it is refused when the store opens). An
    ``OSError`` is raised as it is, for the caller's one line.
    """
    marked = []
    for name in reversed(list(stages)):
        done = Path(root) / "stages" / name / "done.json"
        if done.is_file() and not done.is_symlink():
            done.unlink()
            _fsync_dir(done.parent)
            marked.append(name)
    return marked[::-1]


def _fsync_dir(path: Path) -> None:
    import os

    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)

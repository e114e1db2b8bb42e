"""The run store of a study: one SQLite file (WAL), curves as NPZ beside it.

Contract
--------
* A **run** is one simulation, keyed by ``run_key = point_hash + "-" + settings_hash``: the hash
  of the design point (:func:`bondcal.engines.point_hash`) and the hash of everything else that
  changes the numbers (the engine's ``settings_key`` and the complete base model). A point that
  appears in two stages, or in a rerun, is simulated once.
* A **plan row** ties a stage's design point to a run: ``run_id`` (``<stage>-<run:03d>``, unique
  in the study), ``stage``, ``run`` (1-based, design order) and ``run_key``.
* Run states: ``pending`` -> ``running`` -> ``ok`` | ``no-crush`` | ``unstable`` | ``failed``.
  A finished run is never rewritten, except a non-``ok`` one when a retry is asked for
  (``--retry-failed``) or an external result is imported for it.
* Only the coordinating process writes. A writable :class:`Store` holds an advisory lock
  (``store.lock``, fcntl) for its whole life, so a second process on the same study gets a clear
  :class:`StoreLockedError` instead of corrupting anything; the lock dies with its process, even
  on SIGKILL. Rows left ``running`` by a process that is gone are queued again on open.
* Results of a chunk are written in one transaction after their curves; a crash loses at most the
  chunk in flight.
* Schema version row in ``meta``; a store of another version is refused, never migrated silently.
* A random ``store_id`` in ``meta``, written when the store is created: each stage records the id
  of the store its runs came from (``done.json``), so a study never shows the results of runs that
  are gone (a deleted, emptied or replaced store). Every write checks that ``store.sqlite`` is
  still the file that was opened (:meth:`Store.check_file`).
* Files: the lock is opened with ``O_NOFOLLOW`` and must be a regular file; a symbolic link in
  place of a file or folder bondcal writes in the study folder (:data:`MANAGED`, the curves) is
  refused, so a study folder from someone else cannot make bondcal write outside it. A curve
  NPZ is written to a new temporary file, fsynced, renamed and its folder fsynced before the
  row that names it commits (WAL with ``synchronous=NORMAL``: a power cut may lose the last
  chunks, which are simulated again, but never leaves a row without its curve).

All problems a user can fix raise :class:`StoreError` (a :class:`~bondcal.core.errors.BondcalError`)
with one line naming the file and what to do.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import math
import os
import shutil
import sqlite3
import stat
import tempfile
import time
import urllib.parse
import uuid
import zipfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import __version__
from ..atomic import atomic_open
from ..core.errors import BondcalError, shell_word
from ..core.io import json_default
from ..engines.base import RUN_STATUSES, RunResult, point_hash
from ..spreadsheet import write_csv

SCHEMA_VERSION = 1
STORE_FILE = "store.sqlite"
LOCK_FILE = "store.lock"
CURVES_DIR = "curves"
#: Entries of the study folder that bondcal writes: none of them may be a symbolic link.
MANAGED = (STORE_FILE, f"{STORE_FILE}-wal", f"{STORE_FILE}-shm", f"{STORE_FILE}-journal", LOCK_FILE, CURVES_DIR,
           "stages", "report", "export", "external", "advice", "log.jsonl")
STATES = ("pending", "running") + RUN_STATUSES
#: ``source`` of a run copied from the run whose key follows (:meth:`Store._adopt`).
COPIED = "copy of run "
#: SQL: a row of ``runs`` that is not such a copy (whose ``source`` names a stored run).
_NOT_COPY = (f"NOT (source LIKE '{COPIED}%' AND substr(source, {len(COPIED) + 1}) IN "
             f"(SELECT c.run_key FROM runs c))")
#: Columns of every stored run's table, ``runs.csv`` (:meth:`Store.all_runs`), in its order.
RUN_COLUMNS = ("run_key", "point_hash", "settings_hash", "status", "message", "crushing_displacement_m",
               "crushing_load_N", "engine", "engine_version", "packing_hash", "attempts", "created", "started",
               "finished", "wall_s", "source", "point", "diagnostics")
#: Rows of ``runs.csv`` read and written at a time by :meth:`Store.export_csv`.
EXPORT_ROWS = 10_000

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run_key TEXT PRIMARY KEY,
    point_hash TEXT NOT NULL,
    settings_hash TEXT NOT NULL,
    point TEXT NOT NULL,
    status TEXT NOT NULL,
    message TEXT NOT NULL DEFAULT '',
    crushing_displacement_m REAL,
    crushing_load_N REAL,
    diagnostics TEXT NOT NULL DEFAULT '{}',
    engine TEXT NOT NULL DEFAULT '',
    engine_version TEXT NOT NULL DEFAULT '',
    packing_hash TEXT NOT NULL DEFAULT '',
    owner_pid INTEGER,
    heartbeat REAL,
    attempts INTEGER NOT NULL DEFAULT 0,
    created TEXT NOT NULL,
    started TEXT,
    finished TEXT,
    wall_s REAL,
    curve TEXT,
    source TEXT NOT NULL DEFAULT ''
);
CREATE TABLE IF NOT EXISTS settings (settings_hash TEXT PRIMARY KEY, settings TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS plan (
    run_id TEXT PRIMARY KEY,
    stage TEXT NOT NULL,
    run INTEGER NOT NULL,
    run_key TEXT NOT NULL REFERENCES runs(run_key)
);
CREATE INDEX IF NOT EXISTS plan_stage ON plan(stage, run);
CREATE INDEX IF NOT EXISTS runs_status ON runs(status);
"""


class StoreError(BondcalError):
    """The store cannot be opened or written (version, permissions, disk, corrupt row)."""


class StoreLockedError(StoreError):
    """Another live process is running this study."""


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, default=json_default, allow_nan=True)


def settings_hash(engine_settings: dict[str, Any], model: dict[str, Any]) -> str:
    """Hash of the engine settings and the base model (16 hex chars)."""
    canon = _json({"engine": engine_settings, "model": model})
    return hashlib.sha256(canon.encode()).hexdigest()[:16]


def run_key(point: dict[str, Any], settings_h: str) -> str:
    """Store key of a point simulated under the settings hash ``settings_h``."""
    return f"{point_hash(point)}-{settings_h}"


def run_id(stage: str, run: int) -> str:
    """Study-wide id of run ``run`` (1-based) of ``stage``: ``"factorial-017"``."""
    return f"{stage}-{run:03d}"


def _checked_responses(r: RunResult) -> tuple[str, str, float, float]:
    """Status, message and responses of ``r`` as stored: an ``ok`` result must carry a finite,
    positive crushing displacement (m) and load (N), as every built-in engine's does. One that
    does not (a third-party engine's NaN) is stored ``failed`` with the reason, so that the row
    reads back (:meth:`Store._number` refuses an ``ok`` row without them) and the run can be
    retried (``--retry-failed``)."""
    y1, y2 = float(r.crushing_displacement_m), float(r.crushing_load_N)
    if r.status == "ok" and not all(math.isfinite(v) and v > 0 for v in (y1, y2)):
        return ("failed", f"the engine returned status ok without a positive crushing point (displacement "
                          f"{y1!r} m, load {y2!r} N)", math.nan, math.nan)
    return r.status, r.message, y1, y2


def _real(v: float) -> float | None:
    v = float(v)
    return None if math.isnan(v) else v


@dataclass(frozen=True)
class PlannedRun:
    """A run a stage needs: its ids and its point (SI)."""

    run_id: str
    stage: str
    run: int
    run_key: str
    point: dict[str, Any]
    status: str


class Store:
    """The run store of one study folder. Use :meth:`open`.

    Parameters
    ----------
    study_dir : Path
        The study folder.
    readonly : bool
        Read-only connection, no lock (``bondcal status``, ``export``, the report).
    """

    def __init__(self, study_dir: Path, readonly: bool, conn: sqlite3.Connection, lock_fd: int | None):
        self.dir = Path(study_dir)
        self.path = self.dir / STORE_FILE
        self.readonly = readonly
        self._conn = conn
        self._lock_fd = lock_fd
        self.requeued = 0  # rows found 'running' from a dead process and queued again on open
        self.store_id: str | None = None  # random id written at creation (meta 'store_id')
        self.first_folder: str | None = None  # where a writable bondcal first opened it (meta 'first_folder')
        self._kept: Path | None = None  # this store, written beside a store.sqlite that replaced it (_keep_open)
        self._file: tuple[int, int] | None = None  # (device, inode) of the file opened
        self._copy: Path | None = None  # a read-only folder's store and its -wal, copied (_copy_with_wal)

    # ------------------------------------------------------------------ opening and closing
    @classmethod
    def open(cls, study_dir: str | Path, *, readonly: bool = False, create: bool = True) -> "Store":
        """Open (or create) the store of ``study_dir``.

        A writable store takes the study's lock; a read-only one works beside a running study.

        Raises
        ------
        StoreError
            Missing store (read-only or ``create=False``), read-only folder, another schema
            version, not a bondcal store.
        StoreLockedError
            Another live process holds the lock.
        """
        study_dir = Path(study_dir)
        path = study_dir / STORE_FILE
        check_store_kind(path)
        if readonly or not create:
            if not path.is_file():
                raise StoreError(f"{study_dir}: no store ({STORE_FILE}); run `bondcal run {shell_word(study_dir / 'study.toml')}` first.")
        if readonly:
            return cls._open_readonly(study_dir, path)
        refuse_symlinks(study_dir)
        curves = study_dir / CURVES_DIR
        if curves.exists() and not curves.is_dir():  # found only when the first chunk was done ("File exists")
            raise StoreError(f"{curves}: exists and is not a folder; bondcal keeps the runs' curves there. Move it "
                             f"away, or use another study folder.")
        if not study_dir.is_dir():
            try:
                study_dir.mkdir(parents=True)
            except OSError as exc:
                raise StoreError(f"{study_dir}: cannot create the study folder ({exc.strerror}).") from None
        if not os.access(study_dir, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
            raise StoreError(f"{study_dir}: the study folder is read-only; runs cannot be stored. Make it "
                             f"writable or copy it elsewhere (`bondcal status` and `export` read it as it is).")
        lock_fd = cls._lock(study_dir)
        try:
            check_logs(path, writer=True)  # holding the lock: no bondcal writes it meanwhile
            conn = sqlite3.connect(path, timeout=30.0, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")  # WAL: consistent on power loss; curves fsynced first
            conn.execute("PRAGMA foreign_keys=ON")
            store = cls(study_dir, False, conn, lock_fd)
            store._init_schema()
            store._remember_folder()
            store._remember_file()
            store._requeue_dead()
            return store
        except sqlite3.DatabaseError as exc:
            _unlock(lock_fd)
            raise _db_error(exc, path, "opening") from None
        except OSError as exc:
            _unlock(lock_fd)
            raise _os_error(exc, path, "opening") from None
        except BaseException:
            _unlock(lock_fd)
            raise

    @classmethod
    def _open_readonly(cls, study_dir: Path, path: Path) -> "Store":
        writable = os.access(study_dir, os.W_OK)
        copy = None if writable else _copy_with_wal(path)
        # immutable=1 reads a store in a read-only folder where SQLite cannot create the -shm file
        uri = sqlite_uri(copy or path, mode="ro", **({} if writable or copy else {"immutable": 1}))
        try:
            check_logs(path, copy)
            conn = sqlite3.connect(uri, uri=True, timeout=30.0, isolation_level=None)
            store = cls(study_dir, True, conn, None)
            store._copy = copy
            store._check_version()
            store._read_id()
            return store
        except sqlite3.DatabaseError as exc:
            _remove_copy(copy)
            raise _db_error(exc, path, "reading") from None
        except BaseException:
            _remove_copy(copy)
            raise

    @staticmethod
    def _lock(study_dir: Path) -> int:
        lock_path = study_dir / LOCK_FILE
        try:
            # O_NOFOLLOW: a store.lock that is a symbolic link is never opened (and never truncated)
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise StoreError(f"{lock_path}: is a symbolic link; bondcal does not follow it. Remove it "
                                 f"(the study folder may come from someone else).") from None
            raise _os_error(exc, lock_path, "creating the lock file") from None
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise StoreError(f"{lock_path}: is not a regular file; remove it.")
            if not _lock_now(fd):
                holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
                raise StoreLockedError(f"{study_dir}: the study is being run by {holder}; wait for it to finish "
                                       f"or stop it (`bondcal status {shell_word(study_dir)}` works meanwhile).") from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"process {os.getpid()} since {_now()}".encode(), 0)
            os.fsync(fd)
        except OSError as exc:
            os.close(fd)
            raise _os_error(exc, lock_path, "writing the lock file") from None
        except BaseException:
            os.close(fd)
            raise
        return fd

    def close(self) -> None:
        """Close the connection and release the lock."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._lock_fd is not None:
            _unlock(self._lock_fd)
            self._lock_fd = None
        _remove_copy(self._copy)
        self._copy = None

    def __enter__(self) -> "Store":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ schema
    def _init_schema(self) -> None:
        has_meta = self._conn.execute(
            "SELECT name FROM sqlite_master WHERE type='table' AND name='meta'").fetchone()
        if has_meta:
            self._check_version()
            if not self._read_id():  # a store made before store ids: it gets one now
                self.store_id = uuid.uuid4().hex
                with self._tx():
                    self._write("INSERT INTO meta VALUES ('store_id', ?)", (self.store_id,))
            return
        if self._conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]:
            raise StoreError(f"{self.path}: not a bondcal store (it has tables but no meta table); "
                             f"move it away or use another study folder.")
        self.store_id = uuid.uuid4().hex
        with self._tx():
            for stmt in _SCHEMA.strip().split(";"):
                if stmt.strip():
                    self._conn.execute(stmt)
            self._conn.executemany("INSERT INTO meta VALUES (?, ?)", [
                ("schema_version", str(SCHEMA_VERSION)), ("bondcal_version", __version__), ("created", _now()),
                ("store_id", self.store_id)])

    def _read_id(self) -> str | None:
        row = self._conn.execute("SELECT value FROM meta WHERE key='store_id'").fetchone()
        self.store_id = row[0] if row else None
        return self.store_id

    def _remember_folder(self) -> None:
        """Write the study folder (resolved) in meta ``first_folder`` if no bondcal has yet, and read
        it: where the runs stored before the study folder's paths were keyed relative to it were
        made, if the study has moved since (:meth:`bondcal.study.campaign.Campaigns.legacy_hashes`)."""
        with self._tx():
            self._write("INSERT OR IGNORE INTO meta VALUES ('first_folder', ?)", (str(self.dir.resolve()),))
        self.first_folder = self._conn.execute("SELECT value FROM meta WHERE key='first_folder'").fetchone()[0]

    def _remember_file(self) -> None:
        st = os.stat(self.path)
        self._file = (st.st_dev, st.st_ino)

    def check_file(self) -> None:
        """Raise :class:`StoreError` when ``store.sqlite`` was deleted or replaced since it was opened.

        SQLite goes on writing to a deleted file without a word, and the runs stored there are
        lost when the connection closes: every write transaction (and the runner, before a stage
        is recorded as done) checks first.
        """
        if self._file is None:
            return
        if not self.dir.is_dir():
            raise folder_gone(self.dir)
        try:
            st = os.stat(self.path)
            same = (st.st_dev, st.st_ino) == self._file
        except OSError:
            same = False
        if not same:
            raise self._replaced()

    def _replaced(self) -> StoreError:
        """The line for ``store.sqlite`` deleted or replaced under this open store, saying what is
        lost. A copy of this store put there (same ``store_id``) is compared, run by run, with the
        file this run opened: "the runs stored since are lost" overstated it when the copy holds them.
        The copy is read without the ``-wal`` beside it (this run's, not the copy's). When the file
        now there lacks runs of the one this run opened, that one is kept first (:meth:`_keep_open`):
        they were lost when the run ended."""
        here = _stored_runs(self._conn)
        there = None
        if self.path.is_file() and _meta_store_id(sqlite_uri(self.path, mode="ro", immutable=1)) == self.store_id:
            there = _stored_runs(sqlite3.connect(sqlite_uri(self.path, mode="ro", immutable=1), uri=True), close=True)
        missing = len(here - there) if here is not None and there is not None else None
        kept = (self._kept or self._keep_open()) if here and missing != 0 else None
        keep = (f"the store this run opened, with its {len(here)} runs, is kept as {kept} (put it back as "
                f"{self.path.name} to go on with them)" if kept else "")
        if missing is None:
            return StoreError(f"{self.path}: deleted or replaced while this run was going on; "
                              + (keep or "the runs stored since are lost. Restore it")
                              + f", or delete {self.dir / 'stages'} and run again to compute the study anew.")
        n, again = len(here), "run `bondcal run` again to go on with the copy"
        if not missing:
            what = (f"it holds all {n} runs stored in the one this run opened: nothing stored is lost. Run `bondcal "
                    f"run` again to go on with the copy")
        elif kept:
            what = (f"{missing} of the {n} runs stored in the one this run opened are not in it; {keep}, or {again} "
                    f"(simulating them again)")
        else:
            what = (f"{missing} of the {n} runs stored in the one this run opened are not in it and may be lost "
                    f"(`bondcal status {self.dir}` shows what the copy holds); {again}")
        return StoreError(f"{self.path}: replaced while this run was going on by a copy of this store (id "
                          f"{str(self.store_id)[:8]}); {what}.")

    def _keep_open(self) -> Path | None:
        """Write the store this run opened, through its open connection, to a new file beside
        ``store.sqlite`` (``store-kept-<time>-<pid>.sqlite``); None when that cannot be done."""
        dst = self.dir / f"store-kept-{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}.sqlite"
        try:
            conn = sqlite3.connect(dst)
            try:
                self._conn.backup(conn)
            finally:
                conn.close()
        except (sqlite3.Error, OSError):
            dst.unlink(missing_ok=True)
            return None
        self._kept = dst  # once: every later write of this run is refused the same way
        return dst

    def _check_version(self) -> None:
        try:
            row = self._conn.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
            made_by = self._conn.execute("SELECT value FROM meta WHERE key='bondcal_version'").fetchone()
        except sqlite3.DatabaseError as exc:
            raise _db_error(exc, self.path, "reading") from None
        if row is None:
            raise StoreError(f"{self.path}: not a bondcal store (no schema_version row).")
        if row[0] != str(SCHEMA_VERSION):
            raise StoreError(f"{self.path}: store schema version {row[0]} (written by bondcal "
                             f"{made_by[0] if made_by else '?'}); this bondcal {__version__} reads version "
                             f"{SCHEMA_VERSION}. Use the bondcal that made it, or start a new study folder.")

    def _tx(self):
        return _Transaction(self)

    def _write(self, sql: str, args: Sequence = ()) -> sqlite3.Cursor:
        self._check_writable()
        try:
            return self._conn.execute(sql, args)
        except sqlite3.DatabaseError as exc:
            raise _db_error(exc, self.path, "writing") from None

    def _check_writable(self) -> None:
        if self.readonly:
            raise StoreError(f"{self.path}: opened read-only.")

    def _requeue_dead(self) -> None:
        """Rows left 'running' belong to a dead process: we hold the lock, so nobody else runs."""
        cur = self._write("UPDATE runs SET status='pending', owner_pid=NULL WHERE status='running'")
        self.requeued = cur.rowcount

    # ------------------------------------------------------------------ planning
    def plan(self, stage: str, points: Sequence[dict[str, Any]], settings_h: str,
             settings: dict[str, Any] | None = None, *, legacy_h: Sequence[str] = ()) -> list[PlannedRun]:
        """Register the design points of ``stage`` (design order), creating pending runs for new ones.

        Planning again replaces the stage's plan (the runs themselves stay stored, so a point
        planned again is not simulated again). ``legacy_h``: older settings hashes of the same
        settings (a command engine's key before the study folder's paths were keyed relative to
        it); a point stored finished under one and not under ``settings_h`` is copied to
        ``settings_h`` (:meth:`_adopt`) instead of being simulated again.

        Returns
        -------
        list of PlannedRun
            One per point, with its current status.
        """
        now = _now()
        rows = []
        with self._tx():
            if settings is not None:
                self._write("INSERT OR IGNORE INTO settings VALUES (?, ?)", (settings_h, _json(settings)))
            self._write("DELETE FROM plan WHERE stage=?", (stage,))
            for i, point in enumerate(points, start=1):
                point = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in point.items()}
                key = run_key(point, settings_h)
                for old in legacy_h:  # the first one stored is copied (INSERT OR IGNORE)
                    self._adopt(run_key(point, old), key, settings_h)
                self._write("INSERT OR IGNORE INTO runs (run_key, point_hash, settings_hash, point, status, created) "
                            "VALUES (?, ?, ?, ?, 'pending', ?)", (key, point_hash(point), settings_h, _json(point), now))
                rid = run_id(stage, i)
                self._write("INSERT INTO plan VALUES (?, ?, ?, ?)", (rid, stage, i, key))
                rows.append((rid, i, key, point))
        status = dict(self._conn.execute(
            "SELECT r.run_key, r.status FROM plan p JOIN runs r USING (run_key) WHERE p.stage=?", (stage,)).fetchall())
        return [PlannedRun(rid, stage, i, key, point, status[key]) for rid, i, key, point in rows]

    def _adopt(self, old_key: str, key: str, settings_h: str) -> None:
        """Copy the finished run ``old_key`` as run ``key`` (settings ``settings_h``) when ``key``
        is not stored: its row, with ``source`` :data:`COPIED` + ``old_key``; the curve file is
        shared. The old row stays as it is (a finished run is never rewritten); the copy is no
        simulation of its own: :meth:`all_runs` and :meth:`counts` leave it out."""
        cols = ("point_hash, point, status, message, crushing_displacement_m, crushing_load_N, diagnostics, engine, "
                "engine_version, packing_hash, attempts, created, started, finished, wall_s, curve")
        self._write(f"INSERT OR IGNORE INTO runs (run_key, settings_hash, source, {cols}) SELECT ?, ?, ?, {cols} "
                    f"FROM runs WHERE run_key=? AND status NOT IN ('pending', 'running')",
                    (key, settings_h, COPIED + old_key, old_key))

    def planned(self, stage: str) -> list[PlannedRun]:
        """The stage's plan, in design order (empty when not planned)."""
        rows = self._conn.execute(
            "SELECT p.run_id, p.run, p.run_key, r.point, r.status FROM plan p JOIN runs r USING (run_key) "
            "WHERE p.stage=? ORDER BY p.run", (stage,)).fetchall()
        return [PlannedRun(rid, stage, run, key, self._loads(pt, key, "point"), st) for rid, run, key, pt, st in rows]

    def planned_keys(self, stage: str) -> set[str]:
        """The run keys of the stage's plan (no point or diagnostics read)."""
        return {k for (k,) in self._conn.execute("SELECT run_key FROM plan WHERE stage=?", (stage,))}

    def pending(self, stage: str | None = None, *, retry_failed: bool = False) -> list[PlannedRun]:
        """Planned runs still to simulate (pending; also non-ok finished ones with ``retry_failed``).

        A run planned in several stages is listed once, under its first plan row.
        """
        todo = ("pending", "no-crush", "unstable", "failed") if retry_failed else ("pending",)
        out, seen = [], set()
        stages = [stage] if stage else self.stages()
        for s in stages:
            for p in self.planned(s):
                if p.status in todo and p.run_key not in seen:
                    seen.add(p.run_key)
                    out.append(p)
        return out

    def stages(self) -> list[str]:
        """Stages that have a plan, in first-planned order."""
        return [r[0] for r in self._conn.execute("SELECT stage FROM plan GROUP BY stage ORDER BY min(rowid)")]

    # ------------------------------------------------------------------ recording
    def mark_running(self, run_keys: Iterable[str]) -> None:
        """Mark runs as started by this process (owner pid, heartbeat, attempts + 1)."""
        now, t = _now(), time.time()
        with self._tx():
            for key in run_keys:
                self._write("UPDATE runs SET status='running', owner_pid=?, heartbeat=?, started=?, "
                            "attempts=attempts+1 WHERE run_key=?", (os.getpid(), t, now, key))

    def heartbeat(self) -> None:
        """Refresh the heartbeat of this process's running rows."""
        # (a write outside a transaction: an error is one line, nothing to roll back)
        self._write("UPDATE runs SET heartbeat=? WHERE status='running' AND owner_pid=?", (time.time(), os.getpid()))

    def release(self, run_keys: Iterable[str]) -> None:
        """Put running rows back to pending (an interrupted chunk)."""
        with self._tx():
            for key in run_keys:
                self._write("UPDATE runs SET status='pending', owner_pid=NULL WHERE run_key=? AND status='running'", (key,))

    def record(self, results: Sequence[tuple[str, RunResult]], *, source: str | Sequence[str] = "",
               overwrite_ok: bool = False) -> int:
        """Store finished runs: curves first (NPZ, fsynced), then all rows in one transaction.

        Parameters
        ----------
        results : sequence of (run_key, RunResult)
        source : str or sequence of str
            Where the result came from ("" = an engine; a file name for imported results), for
            all results or one per result.
        overwrite_ok : bool
            Replace a stored ``ok`` result (never done by the pipeline).

        Returns
        -------
        int
            Rows written (an ``ok`` row is kept unless ``overwrite_ok``).
        """
        self._check_writable()
        sources = [source] * len(results) if isinstance(source, str) else list(source)
        curves = self.dir / CURVES_DIR
        written = []
        try:
            refuse_symlinks(self.dir)
            curves.mkdir(exist_ok=True)
            for key, r in results:
                fname = None
                if np.asarray(r.travel_m).size:
                    fname = f"{CURVES_DIR}/{key}.npz"
                    _write_npz(self.dir / fname, travel_m=np.asarray(r.travel_m, float),
                               force_top_N=np.asarray(r.force_top_N, float),
                               force_bottom_N=np.asarray(r.force_bottom_N, float), **member_arrays(r))
                written.append((key, r, fname))
            if any(f for _, _, f in written):
                _fsync_dir(curves)  # the renames are durable before the rows that name the files
        except OSError as exc:
            raise _os_error(exc, self.dir, "writing curves") from None
        now = _now()
        n = 0
        with self._tx():
            for (key, r, fname), source in zip(written, sources):
                d = r.diagnostics or {}
                guard = "" if overwrite_ok else " AND status != 'ok'"
                status, message, y1, y2 = _checked_responses(r)
                cur = self._write(
                    "UPDATE runs SET status=?, message=?, crushing_displacement_m=?, crushing_load_N=?, diagnostics=?, "
                    "engine=?, engine_version=?, packing_hash=?, owner_pid=NULL, finished=?, wall_s=?, curve=?, source=? "
                    "WHERE run_key=?" + guard,
                    (status, message, _real(y1), _real(y2), _json(d),
                     str(d.get("engine", "")), str(d.get("engine_version", "")), str(d.get("packing_hash", "")),
                     now, _real(d.get("wall_s", float("nan"))), fname, source, key))
                n += cur.rowcount
        return n

    def import_result(self, run_id_: str, result: RunResult, *, source: str, overwrite: bool = False) -> str:
        """Store a result produced outside bondcal for the planned run ``run_id_``.

        Returns the run key. Raises :class:`StoreError` for an unknown run id, or when the run is
        already ``ok`` and ``overwrite`` is False.
        """
        return self.import_results([(run_id_, result, source)], overwrite=overwrite)[0]

    def import_results(self, items: Sequence[tuple[str, RunResult, str]], *, overwrite: bool = False) -> list[str]:
        """Store results produced outside bondcal, ``(run_id, result, source)`` each, all or none.

        Every run id is checked first; then the curves are written and every row is stored in
        one transaction, so an interrupted import stores nothing and a rerun imports each run
        once.

        Returns
        -------
        list of str
            The run keys, in order.

        Raises
        ------
        StoreError
            An unknown run id, or a run already ``ok`` while ``overwrite`` is False (nothing is
            stored).
        """
        keys = []
        for run_id_, _, source in items:
            row = self._conn.execute("SELECT p.run_key, r.status FROM plan p JOIN runs r USING (run_key) "
                                     "WHERE p.run_id=?", (run_id_,)).fetchone()
            if row is None:
                raise StoreError(f"{source}: unknown run id {run_id_!r}; `bondcal export-design` lists the planned "
                                 f"runs.")
            key, status = row
            if status == "ok" and not overwrite:
                raise StoreError(f"{source}: run {run_id_!r} is already stored as ok; nothing was changed.")
            keys.append(key)
        self.record([(k, r) for k, (_, r, _) in zip(keys, items)], source=[src for _, _, src in items],
                    overwrite_ok=overwrite)
        return keys

    # ------------------------------------------------------------------ reading
    def _loads(self, text: str, key: str, column: str) -> Any:
        try:
            return json.loads(text)
        except (TypeError, json.JSONDecodeError):
            raise StoreError(f"{self.path}: run {key}: column '{column}' does not parse as JSON ({str(text)[:40]!r}); "
                             f"the row is left as it is.") from None

    def _point(self, text: str, key: str) -> dict[str, Any]:
        """The stored design point of run ``key`` (its ``point`` column, a JSON object)."""
        point = self._loads(text, key, "point")
        if not isinstance(point, dict):
            raise StoreError(f"{self.path}: run {key}: column 'point' is not a JSON object ({str(text)[:40]!r}); "
                             f"the row is left as it is.")
        return point

    def _number(self, value: Any, key: str, column: str, status: str) -> float:
        """A response column of a stored row as float (NaN for NULL), checked.

        SQLite keeps any text in a REAL column, so a store edited by hand (or by another tool) may
        hold ``'abc'``; an ``ok`` row must hold a finite positive value, as every engine's ``ok``
        :class:`RunResult` does.

        Raises
        ------
        StoreError
            One line naming the store, the run, the column and the value; the row is not changed.
        """
        if value is None:
            v = math.nan
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            v = float(value)
        else:
            raise StoreError(f"{self.path}: run {key}: column '{column}' is not a number ({str(value)[:40]!r}); "
                             f"the row is left as it is.")
        if status == "ok" and not (math.isfinite(v) and v > 0):
            raise StoreError(f"{self.path}: run {key}: status ok but column '{column}' is {v!r}, not a positive "
                             f"number; the row is left as it is.")
        return v

    def _status(self, status: Any, key: str) -> str:
        if status not in RUN_STATUSES and status not in ("pending", "running"):
            raise StoreError(f"{self.path}: run {key}: unknown status {status!r}; the row is left as it is.")
        return status

    def result(self, key: str, curves: bool = True) -> RunResult | None:
        """The stored :class:`RunResult` of a finished run (None while pending or running).

        Raises
        ------
        StoreError
            A damaged row, or (with ``curves``) a curve file that is gone or cannot be read.
        """
        r, lost = self.read_result(key, curves)
        if lost is not None:
            raise lost
        return r

    def read_result(self, key: str, curves: bool = True) -> tuple[RunResult | None, StoreError | None]:
        """The stored result of a finished run and, when its curve file is gone or cannot be read,
        the one-line error saying so (the result is then without its curve), from one read of the
        row: a run whose diagnostics are 50 MB was read twice to tell a lost curve from a failed run.

        Raises
        ------
        StoreError
            A damaged row (its status, a response or its JSON).
        """
        row = self._conn.execute("SELECT point, status, message, crushing_displacement_m, crushing_load_N, "
                                 "diagnostics, curve FROM runs WHERE run_key=?", (key,)).fetchone()
        if row is None or row[1] in ("pending", "running"):
            return None, None
        point, status, message, y1, y2, diag, curve = row
        status = self._status(status, key)
        r = RunResult(point=self._loads(point, key, "point"), status=status, message=message,
                      crushing_displacement_m=self._number(y1, key, "crushing_displacement_m", status),
                      crushing_load_N=self._number(y2, key, "crushing_load_N", status),
                      diagnostics=self._loads(diag, key, "diagnostics"))
        if not (curves and curve):
            return r, None
        try:
            mode = os.lstat(self.dir / curve).st_mode
            if stat.S_ISLNK(mode):
                raise OSError(errno.ELOOP, "a symbolic link; bondcal does not follow it")
            if not stat.S_ISREG(mode):  # a named pipe: np.load waited on it for good (the report hung)
                raise OSError(errno.EINVAL, "not a regular file")
            with np.load(self.dir / curve, allow_pickle=False) as z:
                r.travel_m, r.force_top_N, r.force_bottom_N = z["travel_m"], z["force_top_N"], z["force_bottom_N"]
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:  # a damaged NPZ: one line
            what = "is missing" if isinstance(exc, FileNotFoundError) else f"cannot be read ({exc})"
            return r, StoreError(f"{self.dir / curve}: curve of run {key} {what}; `bondcal run "
                                 f"--resimulate-missing-curves` simulates the runs whose curve is gone again and "
                                 f"restores it where the crushing point is the stored one.")
        return r, None

    def missing_curves(self) -> list[tuple[str, str, RunResult]]:
        """The ``ok`` runs whose row names a curve file that is gone or cannot be read: ``(run_key,
        settings_hash, result without its curve)``, in store order. A run stored without a curve
        (an import that gave the crushing point only) is not one of them."""
        rows = self._conn.execute("SELECT run_key, settings_hash FROM runs WHERE status='ok' AND curve IS NOT "
                                  "NULL AND curve != '' ORDER BY rowid").fetchall()
        out = []
        for key, sh in rows:
            r, lost = self.read_result(key)
            if lost is not None:
                out.append((key, sh, r))
        return out

    def restore_curve(self, key: str, result: RunResult) -> None:
        """Write the curve file a stored ``ok`` row names from ``result`` (the run simulated again;
        the caller has checked its crushing point is the stored one). The row is not changed."""
        self._check_writable()
        row = self._conn.execute("SELECT curve FROM runs WHERE run_key=? AND status='ok'", (key,)).fetchone()
        if row is None or not row[0] or not np.asarray(result.travel_m).size:
            raise StoreError(f"{self.path}: run {key}: no curve to restore (not an ok run with a curve file).")
        try:
            refuse_symlinks(self.dir)
            (self.dir / CURVES_DIR).mkdir(exist_ok=True)
            _write_npz(self.dir / row[0], travel_m=np.asarray(result.travel_m, float),
                       force_top_N=np.asarray(result.force_top_N, float),
                       force_bottom_N=np.asarray(result.force_bottom_N, float), **member_arrays(result))
            _fsync_dir(self.dir / CURVES_DIR)
        except OSError as exc:
            raise _os_error(exc, self.dir, "writing curves") from None

    def runs(self, stage: str) -> pd.DataFrame:
        """One row per planned point of ``stage`` in design order (docs/layout.md, results.csv).

        Columns: ``run``, ``run_id``, the factor keys, ``status``, ``crushing_displacement_m``,
        ``crushing_load_N``, ``message``, ``wall_s``, ``run_key``.
        """
        rows = self._conn.execute(
            "SELECT p.run, p.run_id, r.point, r.status, r.crushing_displacement_m, r.crushing_load_N, r.message, "
            "r.wall_s, r.run_key FROM plan p JOIN runs r USING (run_key) WHERE p.stage=? ORDER BY p.run",
            (stage,))
        # column by column as the rows are read (a dict per row and every row's text at once: 145 MB of a
        # 100,000-run stage); a key a row lacks is NaN there, the columns in first-seen order, as from records
        table: dict[str, list] = {}
        n = 0
        for run, rid, point, status, y1, y2, msg, wall, key in rows:
            rec = {"run": run, "run_id": rid}
            rec.update(self._point(point, key))
            status = self._status(status, key)
            rec.update(status=status, crushing_displacement_m=self._number(y1, key, "crushing_displacement_m", status),
                       crushing_load_N=self._number(y2, key, "crushing_load_N", status),
                       message=msg, wall_s=self._number(wall, key, "wall_s", ""), run_key=key)
            for k, v in rec.items():
                col = table.get(k)
                if col is None:
                    col = table[k] = [math.nan] * n
                col.append(v)
            n += 1
            if len(rec) < len(table):
                for col in table.values():
                    if len(col) < n:
                        col.append(math.nan)
        cols = ["run", "run_id", "status", "crushing_displacement_m", "crushing_load_N", "message", "wall_s", "run_key"]
        return pd.DataFrame(table) if n else pd.DataFrame(columns=cols)

    def all_runs(self, chunk_rows: int | None = None,
                 columns: Sequence[str] = RUN_COLUMNS) -> pd.DataFrame | Iterator[pd.DataFrame]:
        """Every stored simulation (docs/layout.md, export/runs.csv); with ``chunk_rows``, the same
        table as frames of at most that many rows, read one at a time; with ``columns``, those of
        :data:`RUN_COLUMNS` only (the run log's counts: the whole table of 100,000 runs, their
        points and diagnostics as text, was 190 MB), each as it is in the whole table."""
        unknown = [c for c in columns if c not in RUN_COLUMNS]
        if unknown or not columns:
            raise ValueError(f"all_runs: columns {unknown or columns!r} are not of {RUN_COLUMNS}")
        return pd.read_sql_query(f"SELECT {', '.join(columns)} FROM runs WHERE {_NOT_COPY} ORDER BY rowid",
                                 self._conn, chunksize=chunk_rows)

    def statuses(self) -> dict[str, str]:
        """Run key -> stored state of every run, in store order (what :meth:`all_runs` holds of them,
        without its text columns: 130 MB for 100,000 runs)."""
        return dict(self._conn.execute(f"SELECT run_key, status FROM runs WHERE {_NOT_COPY} ORDER BY rowid").fetchall())

    def counts(self, stage: str | None = None) -> dict[str, int]:
        """Number of runs per state (all runs, or the runs planned by ``stage``)."""
        if stage is None:
            rows = self._conn.execute(f"SELECT status, count(*) FROM runs WHERE {_NOT_COPY} GROUP BY status").fetchall()
        else:
            rows = self._conn.execute("SELECT r.status, count(*) FROM plan p JOIN runs r USING (run_key) "
                                      "WHERE p.stage=? GROUP BY r.status", (stage,)).fetchall()
        return {s: n for s, n in rows}

    def running_owners(self) -> list[tuple[int, float]]:
        """(pid, last heartbeat) of processes with running rows (alive or not: see :meth:`lock_holder`)."""
        return self._conn.execute("SELECT owner_pid, max(heartbeat) FROM runs WHERE status='running' "
                                  "GROUP BY owner_pid").fetchall()

    def lock_holder(self) -> tuple[int, str] | None:
        """``(pid, text)`` of the live process that holds the study's lock, or None.

        Read from ``store.lock`` (never followed when it is a link): the pid written there by the
        process that holds the lock, and that process still exists. A lock file left by a killed
        process (its pid is gone) or emptied by a clean exit gives None.
        """
        return read_lock_holder(self.dir)

    def export_csv(self, out_dir: str | Path) -> list[Path]:
        """Write ``runs.csv`` and ``<stage>_results.csv`` for every planned stage into ``out_dir``.

        Each file is written to a temporary file beside it and renamed (an earlier export stays whole
        when a write fails), its text cells formula-safe (:func:`bondcal.spreadsheet.write_csv`)."""
        out_dir = Path(out_dir)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            # one read: a run stored meanwhile is in every table or in none. Each table is written as it
            # is read, runs.csv in parts (100,000 runs: 330 MB held for 85 MB of CSV), each atomically:
            # a failed write leaves the earlier file
            with self.snapshot():
                paths = [_write_table(out_dir / "runs.csv", self.all_runs(chunk_rows=EXPORT_ROWS))]
                paths += [_write_table(out_dir / f"{s}_results.csv", [self.runs(s)]) for s in self.stages()]
        except OSError as exc:
            raise _os_error(exc, out_dir, "exporting") from None
        return paths

    @contextlib.contextmanager
    def snapshot(self):
        """One read transaction: every read inside sees the store as it was at the first one,
        whatever a running study commits meanwhile (SQLite WAL)."""
        conn = self._conn
        if conn.in_transaction:
            yield self
            return
        try:
            conn.execute("BEGIN")
            conn.execute("SELECT count(*) FROM runs").fetchone()  # the read starts here
        except sqlite3.DatabaseError as exc:
            _rollback(conn)
            raise _db_error(exc, self.path, "reading") from None
        try:
            yield self
        finally:
            _rollback(conn)  # nothing was written: end the read


def refuse_symlinks(study_dir: Path) -> None:
    """Raise :class:`StoreError` when an entry bondcal writes in ``study_dir`` is a symbolic link.

    Checks :data:`MANAGED` and the entries of ``curves/`` and ``stages/``: writing through such a
    link would put bondcal's files (or truncate a file) outside the study folder.
    """
    def check(p: Path) -> None:
        if p.is_symlink():
            raise StoreError(f"{p}: is a symbolic link inside the study folder; bondcal does not follow it. "
                             f"Remove it (the study folder may come from someone else).")

    try:
        for name in MANAGED:
            check(study_dir / name)
        for sub in (CURVES_DIR, "stages"):
            d = study_dir / sub
            if d.is_dir():
                with os.scandir(d) as it:
                    for e in it:
                        if e.is_symlink():
                            check(Path(e.path))
    except OSError as exc:
        raise _os_error(exc, study_dir, "reading the study folder") from None


def refuse_links_under(study_dir: str | Path, sub: str | Path) -> None:
    """Raise :class:`StoreError` when the folder ``study_dir/sub`` that a command writes into, a
    folder between it and ``study_dir``, or anything inside it is a symbolic link.

    :func:`refuse_symlinks` guards what ``bondcal run`` writes when it opens the store; the
    commands that write beside a read-only store (``export`` into ``export/``, ``export-design``
    into ``external/<stage>/``, ``report`` into ``report/``, ``advise`` into ``advice/``) call
    this before they write, so that a study folder from someone else cannot make them write
    outside it. Nothing is followed: the walk lists links without entering them.
    """
    top = Path(study_dir)
    folder = top / sub

    def refuse(p: Path) -> None:
        raise StoreError(f"{p}: is a symbolic link inside the study folder; bondcal does not write through it. "
                         f"Remove it (the study folder may come from someone else).")

    try:
        for q in (folder, *folder.parents):
            if q == top:
                break
            if q.is_symlink():
                refuse(q)
        if folder.is_dir():
            for root, dirs, files in os.walk(folder, followlinks=False):
                for name in dirs + files:
                    if os.path.islink(os.path.join(root, name)):
                        refuse(Path(root) / name)
    except OSError as exc:
        raise _os_error(exc, folder, "reading the study folder") from None


@contextlib.contextmanager
def study_lock(study_dir: str | Path):
    """Hold the study's lock (``store.lock``) while a command that is not a run changes what a run
    reads (``bondcal init --force`` rewriting ``study.toml``): :class:`StoreLockedError`, one
    line, while a run holds it, and no run starts meanwhile. A folder without a lock file never
    had a run and is left as it is (no lock file is created)."""
    d = Path(study_dir)
    if not (d / LOCK_FILE).exists() and not (d / LOCK_FILE).is_symlink():
        yield
        return
    fd = Store._lock(d)
    try:
        yield
    finally:
        _unlock(fd)


#: Tries (10 ms apart) to take the study's lock: a reader's probe (:func:`_unlocked`) holds it shared
#: for microseconds.
LOCK_TRIES = 20


def _lock_now(fd: int) -> bool:
    """Take the exclusive lock of ``store.lock`` on ``fd``; False when another process holds it."""
    for attempt in range(LOCK_TRIES):
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if attempt + 1 < LOCK_TRIES:
                time.sleep(0.01)
    return False


def _unlock(fd: int) -> None:
    """Release the study's lock held on ``fd`` (:meth:`Store._lock`): empty ``store.lock`` first, so
    that it names no process (a store that failed to open left this live process's pid there, and
    a report made next in the same process refused: "the study is being run by process ..."), then
    close it."""
    try:
        os.ftruncate(fd, 0)
    except OSError:
        pass
    os.close(fd)


def refuse_while_running(study_dir: str | Path, what: str) -> None:
    """One line (:class:`StoreLockedError`) when a live process runs the study: ``what`` would
    mix its files with the run's."""
    holder = read_lock_holder(Path(study_dir))
    if holder is not None:
        raise StoreLockedError(f"{study_dir}: the study is being run by {holder[1]}; {what} "
                               f"(`bondcal status {shell_word(study_dir)}` works meanwhile).")


def read_lock_holder(study_dir: Path) -> tuple[int, str] | None:
    """``(pid, text)`` of the live process named in ``study_dir/store.lock``, or None.

    The file may come from someone else: a named pipe there is not waited on (``O_NONBLOCK``;
    ``status`` hung on it), and only a regular file's ``process PID`` with an ASCII pid is read
    (``process ²`` was a ``ValueError`` traceback). Anything else is no holder (a writer refuses
    a lock that is not a regular file, :meth:`Store._lock`).

    The named process holds it only while the file is locked: a study folder copied (``cp -a``,
    ``rsync``) while a run held its lock carries that live pid, and the copy read as "being run by
    process P" (``bondcal report`` refused it) though nothing ran it; so did a pid reused since.
    """
    try:
        fd = os.open(Path(study_dir) / LOCK_FILE, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK)
    except OSError:
        return None
    try:
        regular = stat.S_ISREG(os.fstat(fd).st_mode)
        text = os.read(fd, 200).decode(errors="replace").strip() if regular else ""
        if text and _unlocked(fd):
            return None
    except OSError:
        return None
    finally:
        os.close(fd)
    parts = text.split()
    if len(parts) < 2 or parts[0] != "process" or not (parts[1].isascii() and parts[1].isdigit()):
        return None
    pid = int(parts[1])
    return (pid, text) if pid_alive(pid) else None


def _unlocked(fd: int) -> bool:
    """Whether no process holds the lock of ``store.lock`` open on ``fd`` (a shared lock, taken and
    released at once: a writer that meets it tries again, :data:`LOCK_TRIES`)."""
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError:  # a file system without locks: the pid alone says
        return False
    fcntl.flock(fd, fcntl.LOCK_UN)
    return True


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists on this machine."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OSError, OverflowError):  # OverflowError: no pid_t is that large (a lock file edited by hand)
        return False
    return True


def member_arrays(r: RunResult) -> dict[str, np.ndarray]:
    """The curve file's arrays of a packing ensemble's members: ``member_travel_m_<k>`` (m) and
    ``member_force_top_N_<k>`` (N), k = 0..N-1 in packing order; none without an ensemble."""
    out = {}
    for k, (travel, force) in enumerate(r.member_curves or []):
        out[f"member_travel_m_{k}"] = np.asarray(travel, float)
        out[f"member_force_top_N_{k}"] = np.asarray(force, float)
    return out


def folder_gone(study_dir: Path, command: str = "run") -> StoreError:
    """The line for a study folder moved (``mv``) or deleted while ``bondcal COMMAND`` was going on:
    the runs stored so far went with the folder, and nothing is written at its old place (a stage's
    files, or the report's, there recreated the folder, a stray copy beside the moved one)."""
    during = "this run" if command == "run" else f"`bondcal {command}`"
    return StoreError(f"{study_dir}: the study folder was moved or deleted while {during} was going on; nothing "
                      f"more is written there. The runs stored so far are in its store: run `bondcal {command}` "
                      f"again where the folder is now.")


#: The files SQLite keeps beside ``store.sqlite`` and what each holds (:func:`check_store_kind`).
SIDE_FILES = {"-wal": "its write-ahead log (the last commits)", "-shm": "the shared memory of its readers",
              "-journal": "its rollback journal"}
#: First four bytes of a SQLite write-ahead log (big- or little-endian checksums).
WAL_MAGIC = (bytes.fromhex("377f0682"), bytes.fromhex("377f0683"))


def check_store_kind(path: Path) -> None:
    """Refuse a ``store.sqlite`` that exists and is not a file (a folder, a fifo): it read as "no
    store yet", and the first run then failed with SQLite's "unable to open database file".

    The same for the files SQLite keeps beside it (:data:`SIDE_FILES`): a named pipe or a folder
    there was "disk I/O error ... Free space" or "unable to open database file"."""
    if path.exists() and not path.is_symlink() and not path.is_file():  # a link: refused as one, elsewhere
        raise StoreError(f"{path}: exists and is not a file (a folder?); the study's runs are stored in this "
                         f"file. Move it away, or use another study folder.")
    for suffix, holds in SIDE_FILES.items():
        side = path.with_name(path.name + suffix)
        if side.exists() and not side.is_symlink() and not side.is_file():
            raise StoreError(f"{side}: exists and is not a regular file (a named pipe? a folder?); SQLite keeps "
                             f"{holds} of {path.name} there. Move it away (the store's runs are in {path.name}).")


def check_logs(path: Path, view: Path | None = None, *, writer: bool = False) -> None:
    """Refuse a ``store.sqlite-journal`` or ``store.sqlite-wal`` that is not ``store.sqlite``'s own
    (:func:`check_journal`, :func:`check_wal`), before SQLite reads it into the store."""
    check_journal(path)
    check_wal(path, view, writer=writer)


def check_journal(path: Path) -> None:
    """Refuse a ``store.sqlite-journal`` beside a store kept in WAL mode (its header says so): the
    store never has one, so it is another database's, and SQLite rolls such a "hot" journal back
    into the store: a run made ``store.sqlite`` "not a bondcal store" (its runs gone) and deleted the
    journal, and ``status`` said "read-only"."""
    journal = path.with_name(f"{path.name}-journal")
    try:
        if not journal.is_file() or journal.stat().st_size == 0 or not path.is_file():
            return
        with open(path, "rb") as fh:
            header = fh.read(20)
    except OSError as exc:
        raise _os_error(exc, journal, "reading") from None
    if header[:16] == b"SQLite format 3\x00" and header[18:20] == b"\x02\x02":  # WAL mode
        raise StoreError(f"{journal}: a rollback journal beside {path.name}, which is kept in WAL mode and never has "
                         f"one: it is another database's, and SQLite would roll it back into the store. "
                         f"{path.name} alone holds the store's runs: move {journal.name} away and run again.")


def check_wal(path: Path, view: Path | None = None, *, writer: bool = False) -> None:
    """Refuse a ``store.sqlite-wal`` that is not the write-ahead log of ``store.sqlite``.

    SQLite cannot tell: it reads the frames of any valid write-ahead log beside a database into it,
    so another database's ``-wal`` put there made the store read "no such table: meta", and the
    next ``bondcal run`` checkpointed the other database's pages into ``store.sqlite`` (its runs
    were gone). Refused when the store is a bondcal store without the ``-wal`` (read
    ``immutable``, which ignores it) and with it not the same one. A store whose main file is not
    one alone (a first run killed before any checkpoint: everything is in the ``-wal``) is left to
    SQLite.

    Parameters
    ----------
    path : Path
        ``store.sqlite``.
    view : Path, optional
        The file to read with its ``-wal`` (a private copy of both, :func:`_copy_with_wal`);
        ``path`` itself by default.
    writer : bool
        Also refuse a ``-wal`` that is not a write-ahead log at all (random bytes): SQLite ignores
        it, and a writer overwrites it without a word.
    """
    view = view or path
    wal = view.with_name(f"{view.name}-wal")
    try:
        if not wal.is_file() or wal.stat().st_size == 0 or not path.is_file() or path.stat().st_size == 0:
            return
        with open(wal, "rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise _os_error(exc, wal, "reading") from None
    if magic not in WAL_MAGIC and not writer:
        return
    own = _meta_store_id(sqlite_uri(path, mode="ro", immutable=1))
    if own is None:
        return
    wal = path.with_name(wal.name)
    if magic not in WAL_MAGIC:
        raise StoreError(f"{wal}: is not a SQLite write-ahead log (SQLite ignores it, and a run would overwrite "
                         f"it); {path.name} alone holds the store's runs. Move {wal.name} away and run again.")
    seen = _meta_store_id(sqlite_uri(view, mode="ro"))
    if seen == own:
        _check_wal_current(path, view, wal)
        return
    whose = ("another database's: with it the store has no bondcal tables" if seen is None
             else f"another bondcal store's, id {seen[:8]}; this one is {own[:8]}")
    raise StoreError(f"{wal}: is not the write-ahead log of {path.name} ({whose}); SQLite would read it into the "
                     f"store, and a run would write it there. {path.name} alone holds the store's runs: move "
                     f"{wal.name} away (keep it if it is another store's) and run again.")


def _check_wal_current(path: Path, view: Path, wal: Path) -> None:
    """Refuse a ``-wal`` of this very store that is older than ``store.sqlite`` (a copy of the
    folder put back, another machine's leftover on a shared disk): SQLite cannot tell, and reads
    its frames over the newer pages, so ``status`` showed the runs of the day the ``-wal`` was
    written, and the next ``bondcal run`` checkpointed it into ``store.sqlite``: the runs stored
    since were gone for good. A store's ``runs`` rows are never deleted, so a current ``-wal``
    holds every run of ``store.sqlite`` alone; one that lacks some is stale."""
    alone = _run_keys(sqlite_uri(path, mode="ro", immutable=1))
    with_wal = _run_keys(sqlite_uri(view, mode="ro"))
    lost = len(alone - with_wal) if alone is not None and with_wal is not None else 0
    if lost or (alone is not None and with_wal is None):
        what = f"{lost} of the {len(alone)} runs in {path.name} are not in it" if lost else "with it the store is unreadable"
        raise StoreError(f"{wal}: is an older write-ahead log of this store ({what}: a copy put back, or another "
                         f"machine's leftover); SQLite would read it over the store, and a run would write it there, "
                         f"the runs stored since lost. {path.name} alone holds them: move {wal.name} away and run "
                         f"again.")


def _run_keys(uri: str) -> set[str] | None:
    """Every run key in ``runs`` of the database at ``uri`` (read only; any status), or None when
    it cannot be read."""
    try:
        conn = sqlite3.connect(uri, uri=True, timeout=30.0, isolation_level=None)
    except sqlite3.DatabaseError:
        return None
    try:
        return {r[0] for r in conn.execute("SELECT run_key FROM runs")}
    except sqlite3.DatabaseError:
        return None
    finally:
        conn.close()


def sqlite_uri(path: Path, **params: Any) -> str:
    """The SQLite URI of the file ``path`` with ``params`` (``mode="ro"``, ``immutable=1``).

    The path is percent-encoded: a study folder named ``lab#2``, ``what?`` or ``100%`` cut the URI
    at the ``#`` or ``?``, so the readers opened ``lab`` (and created an empty database there,
    outside the study folder, the ``mode=ro`` lost with the rest) and said "no such table: meta".
    """
    query = "&".join(f"{k}={v}" for k, v in params.items())
    return f"file:{urllib.parse.quote(str(Path(path).resolve()))}" + (f"?{query}" if query else "")


def _stored_runs(conn: sqlite3.Connection, *, close: bool = False) -> set[str] | None:
    """The run keys with a stored result (not pending or running) of the store on ``conn``, or
    None when it cannot be read (``close``: close ``conn`` after)."""
    try:
        return {r[0] for r in conn.execute("SELECT run_key FROM runs WHERE status NOT IN ('pending', 'running')")}
    except sqlite3.DatabaseError:
        return None
    finally:
        if close:
            conn.close()


def _meta_store_id(uri: str) -> str | None:
    """The ``store_id`` in ``meta`` of the database at ``uri`` (read only), or None when it has none
    (not a database, no meta table, damaged)."""
    try:
        conn = sqlite3.connect(uri, uri=True, timeout=30.0, isolation_level=None)
    except sqlite3.DatabaseError:
        return None
    try:
        row = conn.execute("SELECT value FROM meta WHERE key='store_id'").fetchone()
        return row[0] if row else None
    except sqlite3.DatabaseError:
        return None
    finally:
        conn.close()


def _copy_with_wal(path: Path) -> Path | None:
    """A private copy of ``store.sqlite`` and its ``-wal``, when the ``-wal`` holds commits.

    A process killed while it ran the study (SIGKILL, a batch system's limit) leaves the runs it
    committed in ``store.sqlite-wal`` until a writer opens the store again; a small study's store
    is all there. In a read-only folder SQLite can only open the store ``immutable``, which
    ignores the ``-wal``: ``status`` said "no such table: meta" and ``export`` wrote the runs of
    the last checkpoint without a word. The copy, in a temporary folder, reads all of them.

    Returns
    -------
    Path or None
        The copy of ``store.sqlite`` (its folder is removed by :func:`_remove_copy`), or None when
        there is no ``-wal`` or it is empty (a clean close leaves it so).
    """
    wal = path.with_name(f"{path.name}-wal")
    try:
        if not wal.is_file() or wal.stat().st_size == 0:
            return None
        folder = Path(tempfile.mkdtemp(prefix="bondcal-store."))
    except OSError as exc:
        raise _os_error(exc, wal, "reading") from None
    try:
        for src in (path, wal):
            shutil.copyfile(src, folder / src.name)
    except OSError as exc:
        _remove_copy(folder / path.name)
        raise _os_error(exc, path, "copying the store and its -wal out of the read-only folder") from None
    return folder / path.name


def _remove_copy(copy: Path | None) -> None:
    """Remove the folder of a :func:`_copy_with_wal` copy (None: nothing)."""
    if copy is not None:
        shutil.rmtree(copy.parent, ignore_errors=True)


def _write_table(path: Path, frames: Iterable[pd.DataFrame]) -> Path:
    """Write the parts of one table to ``path`` as a formula-safe CSV, atomically."""
    with atomic_open(path, "w", encoding="utf-8", newline="") as fh:
        write_csv(fh, frames)
    return path


def _write_npz(path: Path, **arrays: np.ndarray) -> None:
    """Write an NPZ atomically and durably: a new temporary file (never through a link), fsync, rename."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class _Transaction:
    """BEGIN IMMEDIATE ... COMMIT, rolled back on any exception (nested use is flat).

    ROLLBACK is sent only while a transaction is open: SQLite ends one by itself on some errors
    (a full disk at COMMIT), and a second error must not hide the first.
    """

    def __init__(self, store: Store):
        self.store = store
        self.outer = False

    def __enter__(self):
        conn = self.store._conn
        if not conn.in_transaction:
            self.store.check_file()
            self.store._write("BEGIN IMMEDIATE")
            self.outer = True
        return self

    def __exit__(self, exc_type, exc, tb):
        if not self.outer:
            return False
        conn = self.store._conn
        if exc_type is None:
            try:
                conn.execute("COMMIT")
            except sqlite3.DatabaseError as e:
                _rollback(conn)
                raise _db_error(e, self.store.path, "writing") from None
        else:
            _rollback(conn)
        return False


def _rollback(conn: sqlite3.Connection) -> None:
    if conn.in_transaction:
        try:
            conn.execute("ROLLBACK")
        except sqlite3.DatabaseError:
            pass  # already rolled back by SQLite; the first error is the one to report


def _db_error(exc: sqlite3.DatabaseError, path: Path, doing: str) -> StoreError:
    text = str(exc)
    if "full" in text:
        return StoreError(f"{path}: disk full while {doing}; the last chunk was not stored and nothing stored was "
                          f"changed. Free space and run again.")
    if "readonly" in text or "read-only" in text:
        return StoreError(f"{path}: read-only; runs cannot be stored. Make the study folder writable.")
    if "not a database" in text or "malformed" in text:
        return StoreError(f"{path}: not a bondcal store or corrupt ({text}).")
    if "disk I/O error" in text:
        return StoreError(f"{path}: disk I/O error while {doing} (a full disk or a file size limit?); the last "
                          f"chunk was not stored. Free space and run again.")
    if "locked" in text:
        return StoreError(f"{path}: the database is locked by another process ({text}); try again.")
    return StoreError(f"{path}: SQLite error while {doing}: {text}.")


def _os_error(exc: OSError, path: Path, doing: str) -> StoreError:
    if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        return StoreError(f"{path}: disk full while {doing}; nothing stored was changed. Free space and run again.")
    if exc.errno in (errno.EACCES, errno.EROFS, errno.EPERM):
        return StoreError(f"{path}: read-only ({exc.strerror}) while {doing}. Make the study folder writable.")
    return StoreError(f"{path}: {exc.strerror or exc} while {doing}.")

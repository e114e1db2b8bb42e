"""Hostile and failing files around the store: links, a full disk, kills, dead owners, bad points."""

import errno
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from bondcal.cli import main
from bondcal.core.errors import EngineError
from bondcal.core.parameters import resolve
from bondcal.engines.analytic import AnalyticEngine
from bondcal.engines.base import RunResult
from bondcal.study import store as store_mod
from bondcal.study.executors import LocalExecutor
from bondcal.study.store import Store, StoreError, settings_hash

MODEL = resolve()
ENGINE = AnalyticEngine()
SH = settings_hash(ENGINE.settings_key(MODEL), MODEL)
SRC = str(Path(__file__).resolve().parents[1] / "src")


def _points(n):
    return [{"bond.radius": 1.5e-4 + i * 1e-7} for i in range(n)]


def _fill(d, n=4):
    with Store.open(d) as s:
        plan = s.plan("screening", _points(n), SH)
        keys = [p.run_key for p in plan]
        s.mark_running(keys)
        s.record(list(zip(keys, ENGINE.evaluate(MODEL, [p.point for p in plan]))))
        return keys


def _rows(d):
    con = sqlite3.connect(f"file:{d / 'store.sqlite'}?mode=ro", uri=True)
    try:
        return con.execute("SELECT * FROM runs ORDER BY run_key").fetchall()
    finally:
        con.close()


# --------------------------------------------------------------------------- links ----------------
def test_lock_symlink_is_refused_and_its_target_untouched(tmp_path):
    d = tmp_path / "study"
    d.mkdir()
    victim = tmp_path / "precious.txt"
    victim.write_text("do not truncate me\n")
    (d / "store.lock").symlink_to(victim)
    with pytest.raises(StoreError, match="store.lock: is a symbolic link"):
        Store.open(d)
    assert victim.read_text() == "do not truncate me\n"


@pytest.mark.parametrize("name", ["store.sqlite", "curves", "store.sqlite-wal", "stages"])
def test_symlinks_bondcal_would_write_through_are_refused(tmp_path, name):
    d = tmp_path / "study"
    d.mkdir()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (d / name).symlink_to(elsewhere / name)
    with pytest.raises(StoreError, match="symbolic link inside the study folder"):
        Store.open(d)
    assert list(elsewhere.iterdir()) == []


def test_a_link_planted_among_the_curves_is_refused(tmp_path):
    keys = _fill(tmp_path)
    victim = tmp_path.parent / f"{tmp_path.name}-victim"
    victim.write_text("x")
    (tmp_path / "curves" / f"{keys[0]}.npz").unlink()
    (tmp_path / "curves" / f"{keys[0]}.npz").symlink_to(victim)
    with pytest.raises(StoreError, match="symbolic link"):
        Store.open(tmp_path)
    with Store.open(tmp_path, readonly=True) as s:  # reading never follows it either
        with pytest.raises(StoreError, match="cannot be read"):
            s.result(keys[0])
    assert victim.read_text() == "x"


# --------------------------------------------------------------------------- a full disk ----------
def test_disk_full_at_the_lock_write_is_one_line_and_leaks_nothing(tmp_path, monkeypatch):
    def full(*_):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(store_mod.os, "pwrite", full)
    with pytest.raises(StoreError, match="disk full while writing the lock file") as e:
        Store.open(tmp_path)
    assert "\n" not in str(e.value)
    monkeypatch.undo()
    with Store.open(tmp_path) as s:  # the failed open released its lock
        assert s.stages() == []


class _FullAtCommit:
    """A connection whose COMMIT fails as SQLite's does on a full disk (it also ends the transaction)."""

    def __init__(self, conn):
        self.conn = conn

    def execute(self, sql, *args):
        if sql == "COMMIT":
            self.conn.execute("ROLLBACK")
            raise sqlite3.OperationalError("database or disk is full")
        return self.conn.execute(sql, *args)

    def __getattr__(self, name):
        return getattr(self.conn, name)


def test_disk_full_at_commit_is_one_line_not_cannot_rollback(tmp_path):
    keys = _fill(tmp_path)
    before = _rows(tmp_path)
    with Store.open(tmp_path) as s:
        real = s._conn
        s._conn = _FullAtCommit(real)
        try:
            with pytest.raises(StoreError, match="disk full while writing") as e:
                s.mark_running(keys)
        finally:
            s._conn = real
        assert "rollback" not in str(e.value) and not real.in_transaction
    assert _rows(tmp_path) == before


@pytest.mark.slow
def test_a_file_size_limit_during_a_run_is_one_line(tmp_path):
    """RLIMIT_FSIZE makes writes fail for real (EFBIG), at whatever write comes first."""
    from study_helpers import write_study

    toml = write_study(tmp_path / "s")
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0
    before = _rows(toml.parent)
    for limit in (2_000, 60_000, 1_000_000):
        def preexec(limit=limit):
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            import resource
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

        env = {**os.environ, "PYTHONPATH": SRC, "PYTHONDONTWRITEBYTECODE": "1"}
        p = subprocess.run([sys.executable, "-m", "bondcal", "run", str(toml), "--no-progress", "--from", "ascent"],
                           capture_output=True, text=True, env=env, preexec_fn=preexec, timeout=300)
        if p.returncode == 0:
            continue  # every file stayed under this limit
        assert p.returncode == 2, p.stderr
        assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert _rows(toml.parent)[: len(before)] == before or all(r in _rows(toml.parent) for r in before)


# --------------------------------------------------------------------------- durability -----------
def test_curves_are_fsynced_before_their_rows_commit(tmp_path, monkeypatch):
    events = []
    real_fsync = os.fsync

    def fsync(fd):
        events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}") if os.path.exists(f"/proc/self/fd/{fd}") else fd))
        real_fsync(fd)

    monkeypatch.setattr(store_mod.os, "fsync", fsync)
    with Store.open(tmp_path) as s:
        plan = s.plan("screening", _points(2), SH)
        real = s._conn

        class Spy:
            def execute(self, sql, *args):
                if sql == "COMMIT":
                    events.append(("commit", ""))
                return real.execute(sql, *args)

            def __getattr__(self, name):
                return getattr(real, name)

        s._conn = Spy()
        events.clear()
        s.record([(p.run_key, r) for p, r in zip(plan, ENGINE.evaluate(MODEL, [p.point for p in plan]))])
        s._conn = real
    kinds = [k for k, _ in events]
    assert kinds.count("commit") == 1 and kinds.index("commit") == len(kinds) - 1
    synced = [str(w) for k, w in events if k == "fsync"]
    assert sum(".npz" in w for w in synced) == 2 and any(w.endswith("curves") for w in synced)


KILLED_IMPORT = textwrap.dedent("""
    import sys
    from bondcal.study.store import Store
    import bondcal.study.store as m
    real = m.Store.record
    def record(self, results, **kw):
        if len(results) > 1:
            import os, signal
            os.kill(os.getpid(), signal.SIGKILL)  # killed while the import is being stored
        return real(self, results, **kw)
    m.Store.record = record
    from bondcal.cli import main
    sys.exit(main(sys.argv[1:]))
""")


def _external_study(tmp_path):
    d = tmp_path / "study"
    assert main(["init", str(d), "--profile", "quick"]) == 0
    toml = d / "study.toml"
    toml.write_text(toml.read_text().replace('name = "builtin"', 'name = "external"'))
    assert main(["run", str(toml), "--no-progress"]) == 3
    assert main(["export-design", str(d), "--stage", "screening"]) == 0
    ids = [line.split(",")[0] for line in (d / "external/screening/design.csv").read_text().splitlines()[2:]]
    table = d / "results.csv"
    table.write_text("run_id,crushing_displacement,crushing_load\nunit,mm,N\n"
                     + "".join(f"{rid},{0.4 + 0.01 * i:.3f},{50 + i}\n" for i, rid in enumerate(ids)))
    return d, table, ids


@pytest.mark.parametrize("command,link", [
    ("export", "export"), ("export", "export/runs.csv"),
    ("export-design", "external"), ("export-design", "external/screening"),
    ("export-design", "external/screening/design.csv"),
    ("report", "report"), ("report", "report/tables/notes.csv"),
])
def test_commands_beside_a_read_only_store_never_write_through_a_link(tmp_path, capsys, command, link):
    """export, export-design and report open the store read-only, so Store.open's link check does
    not guard what they write: a planted link must still not take their files outside the folder."""
    d, _, _ = _external_study(tmp_path)
    for sub in ("export", "external", "report"):  # start clean: the link is the only thing there
        if (d / sub).is_dir():
            import shutil
            shutil.rmtree(d / sub)
    outside = tmp_path / "outside"
    outside.mkdir()
    victim = outside / "precious.txt"
    victim.write_text("keep me\n")
    (d / link).parent.mkdir(parents=True, exist_ok=True)
    (d / link).symlink_to(victim if link.endswith(".csv") else outside)
    args = [command, str(d)] + (["--stage", "screening"] if command == "export-design" else [])
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert f"{d / link}: is a symbolic link inside the study folder" in err and err.count("\n") == 1
    assert sorted(p.name for p in outside.iterdir()) == ["precious.txt"] and victim.read_text() == "keep me\n"


def test_kill_during_import_results_then_rerun_imports_each_run_once(tmp_path):
    d, table, ids = _external_study(tmp_path)
    env = {**os.environ, "PYTHONPATH": SRC}
    # 1. killed inside the store call: nothing is stored
    p = subprocess.run([sys.executable, "-c", KILLED_IMPORT, "import-results", str(d), str(table)],
                       capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == -signal.SIGKILL
    with Store.open(d, readonly=True) as s:
        assert s.counts("screening") == {"pending": len(ids)}
    # 2. killed at random moments of a real import: all or nothing, every time
    for delay in np.linspace(0.3, 2.5, 6):
        proc = subprocess.Popen([sys.executable, "-m", "bondcal", "import-results", str(d), str(table)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        with Store.open(d, readonly=True) as s:
            counts = s.counts("screening")
        assert counts in ({"pending": len(ids)}, {"ok": len(ids)}), counts
    # 3. the rerun stores every run exactly once, with the file's values
    assert main(["import-results", str(d), str(table)]) == 0
    with Store.open(d, readonly=True) as s:
        runs = s.runs("screening")
        all_runs = s.all_runs()
    assert runs["status"].tolist() == ["ok"] * len(ids) and runs["run_key"].is_unique
    assert len(all_runs) == len(ids) and set(all_runs["source"]) == {str(table)}
    assert np.allclose(runs["crushing_load_N"], [50 + i for i in range(len(ids))])


def test_import_results_stores_all_or_nothing(tmp_path):
    _fill(tmp_path)
    with Store.open(tmp_path) as s:
        plan = s.plan("factorial", _points(6)[4:], SH)
        r = RunResult(plan[0].point, "ok", crushing_displacement_m=4e-4, crushing_load_N=50.0)
        with pytest.raises(StoreError, match="unknown run id 'factorial-009'"):
            s.import_results([("factorial-001", r, "a.csv"), ("factorial-009", r, "a.csv")])
        assert s.counts("factorial") == {"pending": 2}
        s.import_results([("factorial-001", r, "a.csv"), ("factorial-002", r, "b.csv")])
        assert s.counts("factorial") == {"ok": 2}
        assert sorted(s.all_runs()["source"].tolist()) == ["", "", "", "", "a.csv", "b.csv"]


# --------------------------------------------------------------------------- status ---------------
OWNER = textwrap.dedent("""
    import os, signal, sys, time
    from bondcal.study.store import Store
    s = Store.open(sys.argv[1])
    s.mark_running([p.run_key for p in s.planned("screening")])
    print("ready", flush=True)
    if sys.argv[2] == "die":
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(60)
""")


@pytest.mark.parametrize("fate", ["die", "live"])
def test_status_tells_a_running_study_from_a_dead_one(tmp_path, capsys, fate):
    from study_helpers import write_study

    toml = write_study(tmp_path / "s")
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0
    env = {**os.environ, "PYTHONPATH": SRC}
    proc = subprocess.Popen([sys.executable, "-c", OWNER, str(toml.parent), fate], stdout=subprocess.PIPE,
                            text=True, env=env)
    try:
        assert proc.stdout.readline().strip() == "ready"
        if fate == "die":
            proc.wait(timeout=30)
        capsys.readouterr()
        assert main(["status", str(toml.parent)]) == 0
        out = capsys.readouterr().out
    finally:
        proc.kill()
        proc.wait()
    if fate == "die":
        assert "running now" not in out and f"by process {proc.pid}, which is gone" in out
    else:
        assert f"running now in process {proc.pid}" in out and "gone" not in out


# --------------------------------------------------------------------------- a failing point ------
class _Fragile:
    """An engine that cannot allocate for one point (as a bug or a huge point would)."""

    name = "fragile"

    def evaluate(self, model, points):
        if any(p["bond.radius"] > 1e-3 for p in points):
            raise MemoryError("Unable to allocate 858. TiB for an array")
        return ENGINE.evaluate(model, points)


def test_one_failing_point_never_stops_the_campaign(tmp_path):
    pts = _points(5) + [{"bond.radius": 5e-3}] + _points(8)[5:]
    ex = LocalExecutor("analytic", chunk_size=4)
    ex.engine, ex.engine_name = _Fragile(), "fragile"
    with Store.open(tmp_path) as s:
        s.plan("screening", pts, SH)
        stats = ex.run(s, MODEL, s.pending("screening"))
        runs = s.runs("screening")
    assert stats.n_runs == len(pts)
    assert runs["status"].tolist() == ["ok"] * 5 + ["failed"] + ["ok"] * 3
    assert runs["message"][5] == "MemoryError: Unable to allocate 858. TiB for an array"


def test_a_chunk_that_fails_on_every_point_stops_with_one_line(tmp_path):
    ex = LocalExecutor("analytic", chunk_size=4)
    ex.engine, ex.engine_name = _Fragile(), "fragile"
    with Store.open(tmp_path) as s:
        s.plan("screening", [{"bond.radius": 2e-3 + i * 1e-4} for i in range(3)], SH)
        with pytest.raises(EngineError, match="failed on every point of a chunk .MemoryError"):
            ex.run(s, MODEL, s.pending("screening"))
        assert s.counts("screening") == {"pending": 3}


# --------------------------------------------------------------------------- a killed run's -wal ----
_KILLED = textwrap.dedent("""
    import os, sys
    from bondcal.core.parameters import resolve
    from bondcal.engines.analytic import AnalyticEngine
    from bondcal.study.store import Store, settings_hash
    model, engine = resolve(), AnalyticEngine()
    s = Store.open(sys.argv[1])
    plan = s.plan("screening", [{"bond.radius": 1.5e-4 + i * 1e-7} for i in range(int(sys.argv[2]))],
                  settings_hash(engine.settings_key(model), model))
    s.mark_running([p.run_key for p in plan])
    s.record(list(zip([p.run_key for p in plan], engine.evaluate(model, [p.point for p in plan]))))
    os._exit(0)  # killed: no close, no checkpoint; the commits stay in store.sqlite-wal
""")


@pytest.mark.parametrize("shm", [True, False])
def test_a_killed_runs_wal_is_read_in_a_read_only_folder(tmp_path, monkeypatch, capsys, shm):
    """SQLite can read a read-only folder's store only as immutable, which ignores the -wal: the
    runs a killed process committed there were missing ("no such table: meta", or an export of
    the last checkpoint's runs without a word)."""
    from study_helpers import write_study

    d, n = tmp_path / "s", 7
    write_study(d)
    subprocess.run([sys.executable, "-c", _KILLED, str(d), str(n)], check=True, env={**os.environ, "PYTHONPATH": SRC})
    wal = d / "store.sqlite-wal"
    assert wal.stat().st_size > 0
    if not shm:
        (d / "store.sqlite-shm").unlink()
    before = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}
    access = os.access  # the folder read-only as for a user who does not own it (the tests may run as root)
    monkeypatch.setattr(os, "access", lambda p, mode, **k: False if (mode & os.W_OK and Path(p) == d)
                        else access(p, mode, **k))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    with Store.open(d, readonly=True) as s:
        assert s.counts() == {"ok": n}
    assert main(["export", str(d), "--out", str(tmp_path / "out")]) == 0
    assert len((tmp_path / "out" / "runs.csv").read_text().strip().splitlines()) == n + 1
    assert main(["status", str(d)]) == 0
    assert f"stored simulations: {n} (ok {n})" in capsys.readouterr().out
    assert {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()} == before  # nothing written there
    assert not list((tmp_path / "tmp").iterdir())  # the private copies are removed


# --------------------------------------------------------------------------- a hostile store.lock --
@pytest.mark.parametrize("lock", ["fifo", "process 99999999999999999999 since then", "process ²³ since then",
                                  "process 4294967296 since then"])
def test_a_lock_file_from_someone_else_never_hangs_or_breaks_the_readers(tmp_path, capsys, lock):
    """``status``, ``export`` and ``report`` read the pid in ``store.lock``: a named pipe there hung
    them (a blocking open), and a pid no ``pid_t`` holds or written in other digits was a traceback.
    The pipe is read by child processes (a hang ends at their timeout); the texts in this one."""
    from study_helpers import write_study

    d = tmp_path / "s"
    write_study(d)
    _fill(d)
    (d / "store.lock").unlink()
    if lock == "fifo":
        os.mkfifo(d / "store.lock")
    else:
        (d / "store.lock").write_text(lock, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(Path(store_mod.__file__).parents[2])}  # the bondcal under test
    for argv in (["status", str(d)], ["export", str(d), "--out", str(tmp_path / "out")], ["report", str(d)]):
        if lock == "fifo":
            p = subprocess.run([sys.executable, "-m", "bondcal", *argv], capture_output=True, text=True,
                               timeout=120, env=env)
            rc, out, err = p.returncode, p.stdout, p.stderr
        else:
            rc = main(argv)
            out, err = capsys.readouterr()
        assert rc == 0 and "Traceback" not in err, (argv, err)
        assert "being run by" not in out + err  # no live process holds it
    if lock == "fifo":  # a writer refuses what is not a plain lock file, or takes it over
        with pytest.raises(StoreError, match="not a regular file"):
            Store.open(d)
        return
    with Store.open(d) as s:
        assert s.counts() == {"ok": 4}


def test_a_named_pipe_for_the_event_log_is_one_line_not_a_hang(tmp_path):
    """``log.jsonl`` as a named pipe: ``bondcal run`` opened it to append and waited for a reader
    forever, deaf to SIGTERM."""
    from study_helpers import write_study

    toml = write_study(tmp_path / "s")
    os.mkfifo(tmp_path / "s" / "log.jsonl")
    env = {**os.environ, "PYTHONPATH": str(Path(store_mod.__file__).parents[2])}  # the bondcal under test
    p = subprocess.run([sys.executable, "-m", "bondcal", "run", str(toml), "--no-progress"], capture_output=True,
                       text=True, timeout=120, env=env)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "log.jsonl" in lines[0] and "regular file" in lines[0], p.stderr


def test_a_named_pipe_in_place_of_a_curve_is_a_missing_curve_not_a_hang(tmp_path):
    """A curve NPZ replaced by a named pipe: np.load waited on it for good (``bondcal report`` hung);
    it is now a curve that cannot be read, as a damaged one (``--resimulate-missing-curves``)."""
    keys = _fill(tmp_path)
    fifo = tmp_path / "curves" / f"{keys[1]}.npz"
    fifo.unlink()
    os.mkfifo(fifo)
    code = ("import sys; from bondcal.study.store import Store\n"
            "with Store.open(sys.argv[1], readonly=True) as s:\n"
            "    print(' '.join(k for k, _, _ in s.missing_curves()))")
    env = {**os.environ, "PYTHONPATH": str(Path(store_mod.__file__).parents[2])}  # the bondcal under test
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=60, env=env)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == [keys[1]]


def test_a_store_that_fails_to_open_names_no_process_in_its_lock(tmp_path, capsys):
    """A writer's open that failed after taking the lock closed it but left "process <this pid>"
    in store.lock: in the same process (a notebook) `bondcal report` then refused, "the study is
    being run by process <itself>"."""
    from study_helpers import write_study

    d = tmp_path / "s"
    write_study(d)
    _fill(d)
    con = sqlite3.connect(d / "store.sqlite", isolation_level=None)
    con.execute("UPDATE meta SET value='99' WHERE key='schema_version'")  # a store of another bondcal
    con.close()
    with pytest.raises(StoreError, match="schema version 99"):
        Store.open(d)
    assert store_mod.read_lock_holder(d) is None
    assert main(["report", str(d)]) == 2  # refused for the store's version, not as "being run by"
    assert "schema version 99" in capsys.readouterr().err

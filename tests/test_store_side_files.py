"""The files beside ``store.sqlite`` (its -wal, -shm, the event log) when they are not what SQLite
or bondcal left there: another database's write-ahead log, random bytes, a named pipe, a folder."""

import os
import shutil
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path
from urllib.request import pathname2url

import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.study import store as store_mod
from bondcal.study.store import Store

from study_helpers import write_study

SRC = str(Path(store_mod.__file__).parents[2])  # the bondcal under test

# a process that commits and is killed: no close, no checkpoint, the commits stay in its -wal
_FOREIGN = textwrap.dedent("""
    import os, sqlite3, sys
    c = sqlite3.connect(sys.argv[1], isolation_level=None)
    c.execute("PRAGMA journal_mode=WAL")
    c.execute("CREATE TABLE t (x)")
    c.execute("INSERT INTO t VALUES (1)")
    os._exit(0)
""")
_OTHER_STUDY = textwrap.dedent("""
    import os, sys
    from bondcal.study.store import Store
    s = Store.open(sys.argv[1])
    s.plan("screening", [{"bond.radius": 1.7e-4}], "0123456789abcdef")
    os._exit(0)
""")

# a process killed inside a write transaction of a rollback-journal database: its -journal is "hot"
_HOT_JOURNAL = textwrap.dedent("""
    import os, sqlite3, sys
    c = sqlite3.connect(sys.argv[1], isolation_level=None)
    c.execute("PRAGMA journal_mode=DELETE")
    c.execute("PRAGMA cache_size=1")
    c.execute("CREATE TABLE t (x)")
    c.execute("INSERT INTO t VALUES (randomblob(5000))")
    c.execute("BEGIN")
    c.execute("UPDATE t SET x = randomblob(6000)")
    for i in range(50):
        c.execute("INSERT INTO t VALUES (randomblob(3000))")
    os._exit(0)
""")


@pytest.fixture(scope="module")
def screened(tmp_path_factory) -> Path:
    """A study whose screening is done (read only: tests work on a copy)."""
    d = tmp_path_factory.mktemp("side") / "s"
    write_study(d)
    assert main(["run", str(d / "study.toml"), "--until", "screening", "--no-progress"]) == 0
    return d


def _copy(src: Path, dst: Path) -> Path:
    subprocess.run(["cp", "-a", str(src), str(dst)], check=True)
    return dst


def _ids_and_count(d: Path) -> tuple[str, int]:
    """The store's id and stored runs, read from ``store.sqlite`` alone (its -wal ignored)."""
    con = sqlite3.connect(f"file:{pathname2url(str(d / 'store.sqlite'))}?mode=ro&immutable=1", uri=True)
    try:
        sid = con.execute("SELECT value FROM meta WHERE key='store_id'").fetchone()[0]
        return sid, con.execute("SELECT count(*) FROM runs").fetchone()[0]
    finally:
        con.close()


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("whose", ["another database", "another study"])
def test_a_foreign_wal_is_named_and_never_written_into_the_store(screened, tmp_path, capsys, whose):
    """Another database's store.sqlite-wal beside a good store: status said "no such table: meta",
    and `bondcal run` checkpointed the other database into store.sqlite (all its runs gone)."""
    d = _copy(screened, tmp_path / "s")
    before = (d / "store.sqlite").read_bytes()
    sid, n = _ids_and_count(d)
    other = tmp_path / "other"
    other.mkdir()
    code, target = (_FOREIGN, other / "x.sqlite") if whose == "another database" else (_OTHER_STUDY, other)
    subprocess.run([sys.executable, "-c", code, str(target)], check=True, env={**os.environ, "PYTHONPATH": SRC})
    wal = next(other.glob("*-wal"))
    assert wal.stat().st_size > 0
    (d / "store.sqlite-wal").write_bytes(wal.read_bytes())
    theirs = wal.read_bytes()
    for argv in (["status", str(d)], ["run", str(d / "study.toml"), "--until", "ascent", "--no-progress"],
                 ["export", str(d)], ["report", str(d)]):
        assert main(argv) == 2, argv
        err = _one_line(capsys)
        assert f"{d / 'store.sqlite-wal'}: is not the write-ahead log of store.sqlite" in err, err
    assert (d / "store.sqlite").read_bytes() == before  # the good store is untouched
    assert (d / "store.sqlite-wal").read_bytes() == theirs  # and the user's file is kept
    (d / "store.sqlite-wal").rename(tmp_path / "moved-wal")
    assert main(["status", str(d)]) == 0
    assert f"stored simulations: {n} (ok {n})" in capsys.readouterr().out
    with Store.open(d) as s:
        assert s.store_id == sid


# the store's own writer, killed after a commit: its -wal holds one more planned run
_KILLED_WRITER = textwrap.dedent("""
    import os, sys
    from bondcal.study.store import Store
    s = Store.open(sys.argv[1])
    s.plan("ascent", [{"bond.radius": 1.7e-4}], "0123456789abcdef")
    os._exit(0)
""")


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n_later=st.integers(1, 120))
@example(n_later=81)  # the factorial of a 3-level study: its runs were read as gone, then checkpointed away
def test_an_older_wal_of_the_same_store_is_named_and_never_read_over_it(screened, tmp_path_factory, capsys, n_later):
    """A killed run's store.sqlite-wal copied aside and put back after later runs were stored (a
    copy of the folder restored, another machine's leftover on a shared disk): SQLite read its
    frames over the newer store, so status counted the runs of that day, and the next `bondcal run`
    checkpointed it into store.sqlite: the runs stored since were gone for good. The killed run's
    own -wal is still read (its commit kept)."""
    d = _copy(screened, tmp_path_factory.mktemp("stale") / "s")
    _, n = _ids_and_count(d)
    subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(d)], check=True, env={**os.environ, "PYTHONPATH": SRC})
    stale = (d / "store.sqlite-wal").read_bytes()
    with Store.open(d) as s:  # the killed run's -wal is this store's: read, then checkpointed at close
        assert len(s.planned("ascent")) == 1
        s.plan("factorial", [{"bond.radius": 1e-4 + i * 1e-6} for i in range(n_later)], "fedcba9876543210")
    _, stored = _ids_and_count(d)
    assert stored == n + 1 + n_later
    (d / "store.sqlite-wal").write_bytes(stale)
    (d / "store.sqlite-shm").unlink(missing_ok=True)
    before = (d / "store.sqlite").read_bytes()
    for argv in (["status", str(d)], ["run", str(d / "study.toml"), "--until", "ascent", "--no-progress"],
                 ["export", str(d)]):
        assert main(argv) == 2, argv
        err = _one_line(capsys)
        # frames over the newer pages: a store whose runs are missing, or none that reads (another database's, as seen)
        assert (f"{d / 'store.sqlite-wal'}: is an older write-ahead log of this store ({n_later} of the {stored} " in err
                or f"{d / 'store.sqlite-wal'}: is not the write-ahead log of store.sqlite (another database's" in err), err
    assert (d / "store.sqlite").read_bytes() == before  # the newer runs are all still there
    assert (d / "store.sqlite-wal").read_bytes() == stale  # and the user's file is kept


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(junk=st.binary(min_size=1, max_size=5000))
def test_a_wal_of_random_bytes_is_kept_and_named_by_a_run(screened, tmp_path_factory, junk):
    """Random bytes as store.sqlite-wal: SQLite ignores them and the next writer overwrote the
    user's file without a word; the run now refuses in one line, and the readers read the store."""
    assume(junk[:4] not in store_mod.WAL_MAGIC)
    d = _copy(screened, tmp_path_factory.mktemp("junk") / "s")
    _, n = _ids_and_count(d)
    (d / "store.sqlite-wal").write_bytes(junk)
    with pytest.raises(store_mod.StoreError, match="store.sqlite-wal: is not a SQLite write-ahead log"):
        Store.open(d)
    assert (d / "store.sqlite-wal").read_bytes() == junk
    with Store.open(d, readonly=True) as s:
        assert sum(s.counts().values()) == n


@pytest.mark.parametrize("suffix", ["-shm", "-wal", "-journal"])
@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_a_side_file_that_is_not_a_file_is_named(screened, tmp_path, capsys, suffix, kind):
    """A named pipe or a folder as store.sqlite-shm (-wal, -journal) was "disk I/O error ... Free space
    and run again", "read-only" or "unable to open database file"."""
    d = _copy(screened, tmp_path / "s")
    side = d / f"store.sqlite{suffix}"
    os.mkfifo(side) if kind == "fifo" else side.mkdir()
    before = (d / "store.sqlite").read_bytes()
    for argv in (["status", str(d)], ["run", str(d / "study.toml"), "--until", "ascent", "--no-progress"]):
        assert main(argv) == 2, argv
        assert f"{side}: exists and is not a regular file" in _one_line(capsys)
    assert (d / "store.sqlite").read_bytes() == before
    assert side.exists() and not side.is_file()



@pytest.mark.parametrize("stored", [False, True])
@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_an_event_log_that_is_not_a_file_stops_the_run_before_anything_is_made(screened, tmp_path, capsys,
                                                                                 stored, kind):
    """log.jsonl as a named pipe: `bondcal run` made an empty store (and its lock) first, then
    failed on the first event; an existing store is now untouched too."""
    d = _copy(screened, tmp_path / "s") if stored else write_study(tmp_path / "s").parent
    log = d / "log.jsonl"
    log.unlink(missing_ok=True)
    os.mkfifo(log) if kind == "fifo" else log.mkdir()
    before = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}
    assert main(["run", str(d / "study.toml"), "--until", "ascent", "--no-progress"]) == 2
    assert f"{log}: is not a regular file" in _one_line(capsys)
    assert {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()} == before  # nothing made or changed
    assert sorted(p.name for p in d.iterdir()) == sorted([*before, "log.jsonl", *(["curves", "stages"] * stored)])


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.text(alphabet="ab #?%&=ü 25", min_size=1, max_size=8))
def test_a_study_folder_named_with_uri_characters_is_read(screened, tmp_path_factory, name):
    """A study folder named ``lab#2``, ``what?`` or ``100%25``: the readers' SQLite URI was cut at the
    ``#`` or ``?`` (or decoded at the ``%``), so status and export said "no such table: meta" or
    "unable to open database file", and created an empty database outside the study folder."""
    assume(name.strip() not in ("", ".", "..") and name == name.strip())
    top = tmp_path_factory.mktemp("names")
    d = _copy(screened, top / name)
    _, n = _ids_and_count(d)
    with Store.open(d, readonly=True) as s:
        assert sum(s.counts().values()) == n
    assert main(["export", str(d), "--out", str(top / "out")]) == 0
    assert len((top / "out" / "runs.csv").read_text().strip().splitlines()) == n + 1
    assert sorted(p.name for p in top.iterdir()) == sorted([name, "out"])  # nothing made beside it


def test_another_databases_hot_journal_is_named_and_never_rolled_into_the_store(screened, tmp_path, capsys):
    """Another database's hot rollback journal as store.sqlite-journal: `bondcal run` rolled it back
    into store.sqlite ("not a bondcal store": its runs gone) and deleted it; status said "read-only"."""
    d = _copy(screened, tmp_path / "s")
    before = (d / "store.sqlite").read_bytes()
    _, n = _ids_and_count(d)
    other = tmp_path / "other.sqlite"
    subprocess.run([sys.executable, "-c", _HOT_JOURNAL, str(other)], check=True)
    journal = other.with_name("other.sqlite-journal")
    assert journal.stat().st_size > 0
    (d / "store.sqlite-journal").write_bytes(journal.read_bytes())
    for argv in (["status", str(d)], ["run", str(d / "study.toml"), "--until", "ascent", "--no-progress"]):
        assert main(argv) == 2, argv
        assert f"{d / 'store.sqlite-journal'}: a rollback journal beside store.sqlite" in _one_line(capsys)
    assert (d / "store.sqlite").read_bytes() == before
    assert (d / "store.sqlite-journal").read_bytes() == journal.read_bytes()
    (d / "store.sqlite-journal").unlink()
    assert main(["status", str(d)]) == 0
    assert f"stored simulations: {n} (ok {n})" in capsys.readouterr().out


def test_a_curves_entry_that_is_not_a_folder_stops_the_run_before_it_simulates(screened, tmp_path, capsys):
    """`curves` as a regular file: the first chunk was simulated, then "DIR: File exists while writing
    curves", its rows left 'running' (status: "marked running by process ..., which is gone")."""
    d = _copy(screened, tmp_path / "s")
    shutil.rmtree(d / "curves")
    (d / "curves").write_text("mine\n")
    _, n = _ids_and_count(d)
    assert main(["run", str(d / "study.toml"), "--until", "ascent", "--no-progress"]) == 2
    assert f"{d / 'curves'}: exists and is not a folder" in _one_line(capsys)
    assert (d / "curves").read_text() == "mine\n"
    with Store.open(d, readonly=True) as s:
        assert s.counts() == {"ok": n}  # nothing planned, run or left running

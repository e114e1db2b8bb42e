"""The run store: keys, states, the lock, requeue of dead runs, versions, bad folders."""

import json
import math
import os
import re
import sqlite3
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.core.parameters import resolve
from bondcal.engines.analytic import AnalyticEngine
from bondcal.engines.base import RunResult
from bondcal.study.store import Store, StoreError, StoreLockedError, run_id, settings_hash

MODEL = resolve()
ENGINE = AnalyticEngine()
SH = settings_hash(ENGINE.settings_key(MODEL), MODEL)


def _points(n, r0=1.5e-4):
    return [{"bond.radius": r0 + i * 1e-7, "bond.normal_stiffness_per_area": 8e9} for i in range(n)]


def _fill(store, stage, points):
    plan = store.plan(stage, points, SH)
    keys = [p.run_key for p in plan]
    store.mark_running(keys)
    store.record(list(zip(keys, ENGINE.evaluate(MODEL, points))))
    return plan


def test_round_trip_curves_and_columns(tmp_path):
    pts = _points(5)
    with Store.open(tmp_path) as s:
        plan = _fill(s, "screening", pts)
        df = s.runs("screening")
        r = s.result(plan[2].run_key)
    assert list(df["run_id"]) == [run_id("screening", i) for i in range(1, 6)] == [p.run_id for p in plan]
    assert {"run", "run_id", "bond.radius", "status", "crushing_displacement_m", "crushing_load_N",
            "message", "wall_s", "run_key"} <= set(df.columns)
    expect = ENGINE.evaluate(MODEL, [pts[2]])[0]
    assert r.crushing_load_N == expect.crushing_load_N
    np.testing.assert_array_equal(r.force_top_N, expect.force_top_N)
    assert (tmp_path / "curves" / f"{plan[2].run_key}.npz").is_file()


def test_same_point_in_two_stages_is_one_run(tmp_path):
    pts = _points(4)
    with Store.open(tmp_path) as s:
        _fill(s, "screening", pts)
        plan = s.plan("verification", pts[1:3] + _points(1, 3e-4), SH)
        assert [p.status for p in plan] == ["ok", "ok", "pending"]
        assert [p.run_id for p in s.pending("verification")] == ["verification-003"]
        assert sum(s.counts().values()) == 5


def test_ok_never_rewritten_failed_retried_only_when_asked(tmp_path):
    pts = _points(3)
    with Store.open(tmp_path) as s:
        plan = s.plan("f", pts, SH)
        k = [p.run_key for p in plan]
        s.record([(k[0], RunResult(pts[0], "ok", crushing_displacement_m=1e-4, crushing_load_N=5.0)),
                  (k[1], RunResult(pts[1], "failed", message="boom"))])
        assert s.record([(k[0], RunResult(pts[0], "failed", message="x"))]) == 0
        assert s.runs("f")["status"].tolist() == ["ok", "failed", "pending"]
        assert [p.run_key for p in s.pending("f")] == [k[2]]
        assert [p.run_key for p in s.pending("f", retry_failed=True)] == [k[1], k[2]]


def test_second_writer_gets_a_clear_message_reader_works(tmp_path):
    with Store.open(tmp_path) as s:
        _fill(s, "f", _points(2))
        with pytest.raises(StoreLockedError, match=f"process {os.getpid()}"):
            Store.open(tmp_path)
        with Store.open(tmp_path, readonly=True) as r:
            assert r.counts() == {"ok": 2}
    Store.open(tmp_path).close()  # released


def test_running_rows_of_a_killed_process_are_requeued(tmp_path):
    code = ("import sys, os; from bondcal.study.store import Store;"
            "s = Store.open(sys.argv[1]); p = s.plan('f', [{'bond.radius': 1e-4}, {'bond.radius': 2e-4}], 'h');"
            "s.mark_running([p[0].run_key]); print('ready', flush=True); import time; time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready"
        with pytest.raises(StoreLockedError):
            Store.open(tmp_path)
        proc.kill()
        proc.wait()
        with Store.open(tmp_path) as s:
            assert s.requeued == 1
            assert s.counts() == {"pending": 2}
    finally:
        proc.kill()


def test_other_schema_version_refused_and_untouched(tmp_path, capsys):
    with Store.open(tmp_path) as s:
        _fill(s, "f", _points(2))
    con = sqlite3.connect(tmp_path / "store.sqlite")
    con.execute("UPDATE meta SET value='99' WHERE key='schema_version'")
    con.commit()
    con.close()
    before = (tmp_path / "store.sqlite").read_bytes()
    with pytest.raises(StoreError, match="schema version 99"):
        Store.open(tmp_path)
    assert main(["export", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "schema version 99" in err and err.count("\n") == 1
    assert (tmp_path / "store.sqlite").read_bytes() == before


def test_not_a_store(tmp_path):
    (tmp_path / "store.sqlite").write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(StoreError, match="not a bondcal store"):
        Store.open(tmp_path)


def test_corrupt_row_names_the_run(tmp_path):
    with Store.open(tmp_path) as s:
        plan = _fill(s, "f", _points(2))
    con = sqlite3.connect(tmp_path / "store.sqlite")
    con.execute("UPDATE runs SET point='{oops' WHERE run_key=?", (plan[1].run_key,))
    con.commit()
    con.close()
    with Store.open(tmp_path, readonly=True) as s:
        with pytest.raises(StoreError, match=plan[1].run_key):
            s.runs("f")


@pytest.mark.parametrize("column,value,match", [
    ("crushing_load_N", "abc", "column 'crushing_load_N' is not a number \\('abc'\\)"),  # was a ValueError traceback
    ("crushing_displacement_m", None, "status ok but column 'crushing_displacement_m' is nan"),
    ("crushing_load_N", -5.0, "status ok but column 'crushing_load_N' is -5.0"),
    ("status", "weird", "unknown status 'weird'"),
    ("wall_s", "x", "column 'wall_s' is not a number"),
])
def test_a_hand_edited_row_is_one_line_naming_the_run_and_column(tmp_path, column, value, match):
    with Store.open(tmp_path) as s:
        plan = _fill(s, "f", _points(2))
        assert s.result(plan[1].run_key).ok
    con = sqlite3.connect(tmp_path / "store.sqlite")
    con.execute(f"UPDATE runs SET {column}=? WHERE run_key=?", (value, plan[1].run_key))
    con.commit()
    con.close()
    before = (tmp_path / "store.sqlite").read_bytes()
    with Store.open(tmp_path, readonly=True) as s:
        readers = [lambda: s.runs("f")] + ([lambda: s.result(plan[1].run_key)] if column != "wall_s" else [])
        for read in readers:  # (result() does not read wall_s)
            with pytest.raises(StoreError, match=plan[1].run_key) as err:
                read()
            assert re.search(match, str(err.value)) and "\n" not in str(err.value)
        assert s.result(plan[0].run_key).ok  # the other row reads as before
    assert (tmp_path / "store.sqlite").read_bytes() == before


@pytest.mark.parametrize("y1,y2", [(math.nan, 50.0), (4e-4, math.inf), (4e-4, -3.0), (0.0, 50.0)])
def test_an_ok_result_without_a_crushing_point_is_stored_failed(tmp_path, y1, y2):
    """A third-party engine's ok with NaN must neither pass as ok nor make the store unreadable."""
    with Store.open(tmp_path) as s:
        plan = s.plan("f", _points(1), SH)
        s.mark_running([plan[0].run_key])
        s.record([(plan[0].run_key, RunResult(point=plan[0].point, status="ok", crushing_displacement_m=y1,
                                              crushing_load_N=y2))])
        df = s.runs("f")  # reads back
        r = s.result(plan[0].run_key)
    assert list(df["status"]) == ["failed"] and r.status == "failed"
    assert "without a positive crushing point" in r.message
    assert math.isnan(r.crushing_load_N) and math.isnan(r.crushing_displacement_m)


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores file permissions")
def test_read_only_folder(tmp_path):
    with Store.open(tmp_path) as s:
        _fill(s, "f", _points(2))
    os.chmod(tmp_path, 0o555)
    try:
        with pytest.raises(StoreError, match="read-only"):
            Store.open(tmp_path)
        with Store.open(tmp_path, readonly=True) as s:
            assert s.counts() == {"ok": 2}
    finally:
        os.chmod(tmp_path, 0o755)


def test_write_failure_is_a_store_error_and_keeps_rows(tmp_path, monkeypatch):
    """A full disk surfaces as a one-line StoreError; what was stored stays."""
    with Store.open(tmp_path) as s:
        _fill(s, "f", _points(2))
        plan2 = s.plan("g", _points(2, 3e-4), SH)

        def full(*a, **k):
            raise OSError(28, "No space left on device")

        monkeypatch.setattr(np, "savez", full)
        r = ENGINE.evaluate(MODEL, [plan2[0].point])[0]
        with pytest.raises(StoreError, match="disk full"):
            s.record([(plan2[0].run_key, r)])
        monkeypatch.undo()
        assert s.counts("f") == {"ok": 2} and s.counts("g") == {"pending": 2}


def test_import_result_by_run_id(tmp_path):
    pts = _points(2)
    with Store.open(tmp_path) as s:
        s.plan("factorial", pts, SH)
        r = RunResult(pts[1], "ok", crushing_displacement_m=4e-4, crushing_load_N=50.0)
        s.import_result("factorial-002", r, source="edem.csv")
        with pytest.raises(StoreError, match="unknown run id 'factorial-009'"):
            s.import_result("factorial-009", r, source="edem.csv")
        with pytest.raises(StoreError, match="already stored as ok"):
            s.import_result("factorial-002", r, source="edem.csv")
        assert s.runs("factorial")["status"].tolist() == ["pending", "ok"]


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(1e-5, 1e-3), min_size=1, max_size=6, unique=True),
       st.sampled_from(["ok", "no-crush", "unstable", "failed"]))
def test_stored_numbers_are_exact(tmp_path_factory, radii, status):
    d = tmp_path_factory.mktemp("s")
    pts = [{"bond.radius": r} for r in radii]
    with Store.open(d) as s:
        plan = s.plan("f", pts, SH)
        rs = [RunResult(p, status, crushing_displacement_m=p["bond.radius"] * 2 if status == "ok" else math.nan,
                        crushing_load_N=1.0 / p["bond.radius"] if status == "ok" else math.nan) for p in pts]
        s.record([(p.run_key, r) for p, r in zip(plan, rs)])
        df = s.runs("f")
    assert df["bond.radius"].tolist() == radii
    if status == "ok":
        assert df["crushing_load_N"].tolist() == [1.0 / r for r in radii]
    else:
        assert df["crushing_load_N"].isna().all()


def test_read_only_folder_message_through_cli(tmp_path, monkeypatch, capsys):
    """As root chmod does not bite, so the permission check itself is exercised."""
    from study_helpers import write_study

    p = write_study(tmp_path)
    real = os.access
    monkeypatch.setattr(os, "access", lambda path, mode, **k: False if mode == os.W_OK else real(path, mode, **k))
    assert main(["run", str(p), "--until", "screening"]) == 2
    err = capsys.readouterr().err
    assert "read-only" in err and err.count("\n") == 1


def _runs_from_records(path, stage):
    """A stage's run table as :meth:`Store.runs` documents it, built from the raw rows: one dict per
    row (the point's keys between run_id and status), ``DataFrame.from_records``."""
    with sqlite3.connect(path) as con:
        rows = con.execute("SELECT p.run, p.run_id, r.point, r.status, r.crushing_displacement_m, r.crushing_load_N, "
                           "r.message, r.wall_s, r.run_key FROM plan p JOIN runs r USING (run_key) WHERE p.stage=? "
                           "ORDER BY p.run", (stage,)).fetchall()
    recs = []
    for run, rid, point, status, y1, y2, msg, wall, key in rows:
        recs.append({"run": run, "run_id": rid, **json.loads(point), "status": status,
                     "crushing_displacement_m": math.nan if y1 is None else y1,
                     "crushing_load_N": math.nan if y2 is None else y2, "message": msg,
                     "wall_s": math.nan if wall is None else wall, "run_key": key})
    return pd.DataFrame.from_records(recs)


_VALUE = st.one_of(st.floats(1e-6, 1e10), st.integers(-5, 5), st.booleans(), st.sampled_from(["a", "=b", ""]))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.dictionaries(st.sampled_from(["bond.radius", "bond.k", "packing.seed", "x"]), _VALUE, min_size=1),
                min_size=1, max_size=8, unique_by=lambda p: json.dumps(p, sort_keys=True)),
       st.lists(st.sampled_from(["ok", "failed", None]), min_size=8, max_size=8))
def test_a_stages_run_table_is_the_table_of_its_rows_as_records(tmp_path_factory, points, statuses):
    """Store.runs builds its table column by column as it reads the rows (a dict per row and every
    row's text at once: 145 MB for a 100,000-run stage); the table is the one its rows give as
    records: the same columns in the same order (a key some rows lack: NaN there), values and dtypes."""
    d = tmp_path_factory.mktemp("s")
    with Store.open(d) as s:
        plan = s.plan("f", points, SH)
        done = [(p.run_key, RunResult(p.point, st_, crushing_displacement_m=4e-4, crushing_load_N=50.0,
                                      diagnostics={"wall_s": 0.25 * i}))
                for i, (p, st_) in enumerate(zip(plan, statuses)) if st_ is not None]
        s.record(done)
        got = s.runs("f")
    pd.testing.assert_frame_equal(got, _runs_from_records(d / "store.sqlite", "f"))


def test_a_stages_run_table_is_read_without_a_dict_per_row(tmp_path):
    """Reading a stage's runs held every row's text and a dict per row besides the table (5x its size
    traced); now the columns as they are read (2x)."""
    import tracemalloc

    n = 3000
    pts = [{f"bond.k{j}": 1e-4 * (1 + i / n) + j for j in range(5)} for i in range(n)]
    with Store.open(tmp_path) as s:
        plan = s.plan("f", pts, SH)
        s.record([(p.run_key, RunResult(p.point, "ok", crushing_displacement_m=4e-4, crushing_load_N=50.0,
                                        diagnostics={"log": "x" * 2000})) for p in plan])
    with Store.open(tmp_path, readonly=True) as s:
        tracemalloc.start()
        try:
            table = s.runs("f")
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    assert len(table) == n and peak < 3 * table.memory_usage(deep=True).sum(), peak / table.memory_usage(deep=True).sum()


def test_a_point_that_is_not_a_json_object_is_one_line_naming_the_run(tmp_path):
    with Store.open(tmp_path) as s:
        plan = _fill(s, "f", _points(2))
    with sqlite3.connect(tmp_path / "store.sqlite") as con:
        con.execute("UPDATE runs SET point='[1, 2]' WHERE run_key=?", (plan[1].run_key,))
    with Store.open(tmp_path, readonly=True) as s:
        with pytest.raises(StoreError, match=f"run {plan[1].run_key}: column 'point' is not a JSON object"):
            s.runs("f")

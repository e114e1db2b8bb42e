"""A study never shows results whose runs are gone: a store deleted, emptied or replaced between or
during runs is one line (exit 2), and no stale calibrated set is printed. SIGTERM says what Ctrl-C says."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from bondcal.cli import main
from bondcal.study.store import Store

from study_helpers import write_study


def _copy(uncertain_study, tmp_path):
    d = tmp_path / "s"
    shutil.copytree(uncertain_study, d)
    return d


def _one_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("how", ["deleted", "emptied", "replaced"])
def test_a_store_gone_between_runs_is_one_line_and_no_stale_result(uncertain_study, tmp_path, capsys, how):
    d = _copy(uncertain_study, tmp_path)
    db = d / "store.sqlite"
    for p in d.glob("store.sqlite*"):
        p.unlink()
    if how == "emptied":
        db.write_bytes(b"")
    elif how == "replaced":
        Store.open(d).close()  # a fresh store: another id, none of the runs
    capsys.readouterr()
    assert main(["run", str(d / "study.toml"), "--no-progress"]) == 2
    out, err = capsys.readouterr()
    line = _one_line(err)
    assert "store.sqlite" in line and "gone" in line and "stages" in line
    assert "calibrated" not in out and "weighted relative error" not in out
    # the refusal stands on the next run too (a missing or empty store was created meanwhile)
    assert main(["run", str(d / "study.toml"), "--no-progress"]) == 2
    capsys.readouterr()
    assert main(["status", str(d)]) == 0
    out, _ = capsys.readouterr()
    assert "lost" in out and "no longer in" in out
    assert main(["report", str(d)]) == 2  # nor does the report show them
    assert "gone" in _one_line(capsys.readouterr().err)
    # --from the first lost stage, as the line says, computes them anew; so does deleting the stages
    assert main(["run", str(d / "study.toml"), "--no-progress", "--from", "targets", "--until", "screening"]) == 0
    capsys.readouterr()
    shutil.rmtree(d / "stages")
    assert main(["run", str(d / "study.toml"), "--no-progress", "--until", "screening"]) == 0


def test_a_store_deleted_during_a_run_is_one_line(uncertain_study, tmp_path, capsys, monkeypatch):
    d = _copy(uncertain_study, tmp_path)
    shutil.rmtree(d / "stages")
    for p in d.glob("store.sqlite*"):
        p.unlink()
    record = Store.record

    def delete_then_record(self, *a, **k):  # someone removes the file while the campaign runs
        self.path.unlink(missing_ok=True)
        return record(self, *a, **k)

    monkeypatch.setattr(Store, "record", delete_then_record)
    capsys.readouterr()
    assert main(["run", str(d / "study.toml"), "--no-progress"]) == 2
    out, err = capsys.readouterr()
    line = _one_line(err)
    assert "deleted or replaced while this run was going on" in line
    assert "calibrated" not in out
    assert not (d / "stages" / "screening" / "done.json").exists()


def test_a_study_folder_moved_during_a_run_is_one_line_and_not_made_again(uncertain_study, tmp_path, capsys, monkeypatch):
    """``mv`` of the study folder while a stage computes: its files (each write makes its missing
    folders) made a new study folder at the old place, a stray half copy beside the moved one."""
    from bondcal.study.files import StageFolder

    d = _copy(uncertain_study, tmp_path)
    moved = tmp_path / "moved"
    for stage in ("surrogate", "inverse", "verification", "uncertainty"):  # the report was not run
        (d / "stages" / stage / "done.json").unlink()
    write = StageFolder.write_bytes

    def move_then_write(self, name, data):  # the user moves the folder while the surrogate is trained
        if self.stage == "surrogate" and not moved.exists():
            d.rename(moved)
        return write(self, name, data)

    monkeypatch.setattr(StageFolder, "write_bytes", move_then_write)
    capsys.readouterr()
    assert main(["run", str(d / "study.toml"), "--no-progress"]) == 2
    out, err = capsys.readouterr()
    line = _one_line(err)
    assert str(d) in line and "moved or deleted" in line
    assert "calibrated" not in out
    assert not d.exists()
    monkeypatch.setattr(StageFolder, "write_bytes", write)
    with Store.open(moved, readonly=True) as store:  # the runs went with the folder
        assert store.counts() == {"ok": len(store.all_runs())} and store.counts()["ok"] > 0
    assert main(["run", str(moved / "study.toml"), "--no-progress", "--until", "surrogate"]) == 0  # it goes on there


def test_a_store_made_before_store_ids_gets_one_and_its_stages_stand(uncertain_study, tmp_path, capsys):
    import json
    import sqlite3

    d = _copy(uncertain_study, tmp_path)
    con = sqlite3.connect(d / "store.sqlite")
    con.execute("DELETE FROM meta WHERE key='store_id'")
    con.commit()
    con.close()
    for done in (d / "stages").glob("*/done.json"):
        rec = json.loads(done.read_text())
        rec.pop("store", None)
        done.write_text(json.dumps(rec))
    assert main(["run", str(d / "study.toml"), "--no-progress", "--until", "uncertainty"]) in (0, 4)
    with Store.open(d, readonly=True) as store:
        assert store.store_id


def test_sigterm_says_what_ctrl_c_says(tmp_path):
    script = ("import sys, time\nimport bondcal.commands.status as s\n"
              "def slow(args):\n    print('ready', flush=True)\n    time.sleep(60)\n"
              "s.run = slow\nfrom bondcal.cli import main\nsys.exit(main(['status', '.']))\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("BONDCAL_")}
    p = subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env)
    assert p.stdout.readline().strip() == "ready"
    t0 = time.perf_counter()
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    assert time.perf_counter() - t0 < 10
    assert p.returncode == 143
    assert _one_line(err) == "bondcal status: terminated (SIGTERM); stored results are kept."


def _copy_of(store, to):
    """A copy of the open store's database (SQLite's backup: its commits, -wal included) at ``to``."""
    import sqlite3

    dst = sqlite3.connect(to)
    store._conn.backup(dst)
    dst.close()


def _stored(db) -> int:
    import sqlite3

    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return conn.execute("SELECT count(*) FROM runs WHERE status NOT IN ('pending', 'running')").fetchone()[0]
    finally:
        conn.close()


@pytest.mark.parametrize("taken_at", [0, 2])
def test_a_store_swapped_for_a_copy_during_a_run_says_what_is_lost(uncertain_study, tmp_path, capsys, monkeypatch,
                                                                  taken_at):
    """A copy of the same store put in place while a run is open (a backup restored with mv/rsync)
    was refused saying "the runs stored since are lost", also when the copy held them all. Now the
    line counts the runs the copy lacks; the next run goes on with the copy."""
    d = _copy(uncertain_study, tmp_path)
    shutil.rmtree(d / "stages")
    for p in d.glob("store.sqlite*"):
        p.unlink()
    record, calls, seen = Store.record, [], {}

    def swap_then_record(self, *a, **k):  # the copy is taken at chunk `taken_at`, put in place at chunk 3
        calls.append(1)
        if len(calls) == taken_at + 1:
            _copy_of(self, tmp_path / "copy.sqlite")
            seen["in copy"] = _stored(tmp_path / "copy.sqlite")
        if len(calls) == 3:
            seen["stored"] = self._conn.execute(
                "SELECT count(*) FROM runs WHERE status NOT IN ('pending', 'running')").fetchone()[0]
            os.replace(tmp_path / "copy.sqlite", self.path)
        return record(self, *a, **k)

    monkeypatch.setattr(Store, "record", swap_then_record)
    capsys.readouterr()
    assert main(["run", str(d / "study.toml"), "--no-progress"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "replaced while this run was going on by a copy of this store" in line, line
    assert "the runs stored since are lost" not in line
    missing = seen["stored"] - seen["in copy"]
    assert (missing == 0) == (taken_at == 2) and seen["stored"] > 0
    kept = sorted(d.glob("store-kept-*.sqlite"))
    if missing:  # the store the run opened is kept, whole, beside the copy
        assert f"{missing} of the {seen['stored']} runs" in line and len(kept) == 1 and kept[0].name in line
        assert _stored(kept[0]) == seen["stored"]
    else:
        assert f"all {seen['stored']} runs" in line and "nothing stored is lost" in line and kept == []
    monkeypatch.undo()
    assert main(["run", str(d / "study.toml"), "--no-progress", "--until", "screening"]) == 0  # on with the copy


def test_a_store_deleted_during_a_run_is_kept_beside_it(uncertain_study, tmp_path, capsys, monkeypatch):
    """store.sqlite deleted while a run was open: SQLite went on writing to the deleted file, and
    its runs (those of earlier runs too) were lost when the run ended. Now the run writes them to
    a file beside it first and the line names it; put back, the study goes on with every run."""
    d = _copy(uncertain_study, tmp_path)
    shutil.rmtree(d / "stages")
    for p in d.glob("store.sqlite*"):
        p.unlink()
    record, calls, seen = Store.record, [], {}

    def delete_then_record(self, *a, **k):
        calls.append(1)
        if len(calls) == 3:
            seen["stored"] = self._conn.execute(
                "SELECT count(*) FROM runs WHERE status NOT IN ('pending', 'running')").fetchone()[0]
            self.path.unlink()
        return record(self, *a, **k)

    monkeypatch.setattr(Store, "record", delete_then_record)
    capsys.readouterr()
    assert main(["run", str(d / "study.toml"), "--no-progress"]) == 2
    line = _one_line(capsys.readouterr().err)
    kept = sorted(d.glob("store-kept-*.sqlite"))
    assert "deleted or replaced while this run was going on" in line and len(kept) == 1 and kept[0].name in line
    assert seen["stored"] > 0 and _stored(kept[0]) == seen["stored"]
    monkeypatch.undo()
    for p in d.glob("store.sqlite*"):
        p.unlink()
    os.replace(kept[0], d / "store.sqlite")
    assert main(["run", str(d / "study.toml"), "--no-progress", "--until", "screening"]) == 0
    with Store.open(d, readonly=True) as store:
        assert sum(store.counts().values()) >= seen["stored"]


def test_an_older_copy_of_the_store_put_back_marks_the_stages_it_lacks_lost(tmp_path, capsys):
    """A backup of store.sqlite taken after the screening, put back after the factorial (the same
    store id): ascent and factorial stayed done without their runs; the next run stopped with "only 0
    factorial runs are ok" and the report showed results whose runs were not in the store. Now they
    are lost, as for a store replaced by another, and --from the first of them computes them again."""
    import sqlite3

    toml = write_study(tmp_path / "s")
    d = toml.parent
    assert main(["run", str(toml), "--no-progress", "--until", "screening"]) == 0
    src, dst = sqlite3.connect(d / "store.sqlite"), sqlite3.connect(tmp_path / "backup.sqlite")
    src.backup(dst)
    src.close(), dst.close()
    assert main(["run", str(toml), "--no-progress", "--until", "factorial"]) == 0
    for p in d.glob("store.sqlite-*"):
        p.unlink()
    os.replace(tmp_path / "backup.sqlite", d / "store.sqlite")
    capsys.readouterr()
    assert main(["status", str(d)]) == 0
    rows = {ln.split()[0]: ln.split()[1] for ln in capsys.readouterr().out.splitlines()[2:12] if ln.strip()}
    assert (rows["screening"], rows["ascent"], rows["factorial"]) == ("done", "lost", "lost"), rows
    for argv in (["run", str(toml), "--no-progress", "--until", "surrogate"], ["report", str(d)]):
        assert main(argv) == 2
        line = _one_line(capsys.readouterr().err)
        assert "ascent, factorial" in line and "--from ascent" in line and "only 0" not in line, line
    assert main(["run", str(toml), "--no-progress", "--until", "surrogate", "--from", "ascent"]) == 0
    capsys.readouterr()
    assert main(["status", str(d)]) == 0
    assert "lost" not in capsys.readouterr().out


def test_a_stage_planned_anew_with_fewer_runs_is_stale_not_lost(tmp_path, capsys):
    """A stage done, then planned again for a changed study.toml with fewer points and stopped
    before it is done, holds fewer runs than its record counts: it runs again anyway (stale)."""
    toml = write_study(tmp_path / "s", levels=3)
    d = toml.parent
    assert main(["run", str(toml), "--no-progress", "--until", "factorial"]) == 0
    from bondcal.study.store import Store

    with Store.open(d) as store:  # the factorial planned anew with 2 levels, not simulated yet
        keys = store.runs("factorial")["run_key"].tolist()
        store._write("DELETE FROM plan WHERE stage='factorial' AND run > 3")
    assert len(keys) > 4
    toml.write_text(toml.read_text().replace("levels = 3", "levels = 2"))
    capsys.readouterr()
    assert main(["status", str(d)]) == 0
    out = capsys.readouterr().out
    assert "lost" not in out and "stale" in out
    assert main(["run", str(toml), "--no-progress", "--until", "factorial"]) == 0

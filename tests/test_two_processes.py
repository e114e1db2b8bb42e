"""Two processes on one study: while ``bondcal run`` runs it, a command that would change what
the run reads (``init --force`` rewriting study.toml) or write the files the run writes (``report``,
``import-results``) refuses in one line; nothing stored is lost or mixed. A study.toml changed
during a run by other means stops the run before the next stage."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time

import pytest

from bondcal.cli import main
from bondcal.core.errors import ConfigError
from bondcal.study import Study
from bondcal.study.stages import pipeline
from bondcal.study.store import Store

from study_helpers import write_study


def test_init_force_refuses_while_the_study_is_being_run(tmp_path, capsys):
    p = write_study(tmp_path)
    before = p.read_bytes()
    with Store.open(tmp_path):  # this process runs the study
        capsys.readouterr()
        assert main(["init", str(tmp_path), "--force", "--profile", "quick"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "being run by process" in err
    assert p.read_bytes() == before
    assert main(["init", str(tmp_path), "--force", "--profile", "quick"]) == 0  # once the run is over


def test_report_refuses_while_the_study_is_being_run(finished_study, tmp_path, capsys):
    import shutil

    d = tmp_path / "study"
    shutil.copytree(finished_study, d)
    page = d / "report" / "report.html"
    before = page.stat().st_mtime_ns
    with Store.open(d):
        capsys.readouterr()
        assert main(["report", str(d)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "being run by process" in err and "report stage" in err
    assert page.stat().st_mtime_ns == before


def test_a_study_toml_changed_during_a_run_stops_it_before_the_next_stage(tmp_path):
    """``init --force`` (or an editor) rewrote study.toml while the screening ran: the ascent and
    the rest were computed for the old config while the report read the new one."""
    p = write_study(tmp_path)

    screening = next(s for s in pipeline() if s.name == "screening").run

    def screening_then_edit(ctx):
        out = screening(ctx)
        p.write_text(p.read_text().replace("steps = 5", "steps = 6"))
        return out

    stages = tuple(dataclasses.replace(s, run=screening_then_edit) if s.name == "screening" else s
                   for s in pipeline())
    with pytest.raises(ConfigError, match="changed while this run was going .before stage 'ascent'"):
        Study.from_toml(p, pipeline=stages).run()
    assert (tmp_path / "stages/screening/done.json").is_file()
    assert not (tmp_path / "stages/ascent/done.json").exists()
    # the next run reads the new config; the screening's inputs did not change, the ascent's did
    n = len((tmp_path / "log.jsonl").read_text().splitlines())
    Study.from_toml(p).run(until="ascent")
    started = [e["stage"] for e in map(json.loads, (tmp_path / "log.jsonl").read_text().splitlines()[n:])
               if e["event"] == "stage-start"]
    assert started == ["ascent"]
    assert "steps = 6" in p.read_text() and (tmp_path / "stages/ascent/done.json").is_file()


@pytest.mark.slow
def test_commands_beside_a_real_run(tmp_path, capsys):
    """A real ``bondcal run`` in another process: ``init --force``, ``report`` and a second
    ``run`` refuse in one line, ``status`` and ``export`` work, and the run ends with
    every run stored once."""
    import sqlite3

    p = write_study(tmp_path, engine="delay_s = 0.03")
    before = p.read_bytes()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "bondcal", "run", str(p), "--until", "factorial", "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        t0 = time.time()
        while not (tmp_path / "store.lock").is_file() or not (tmp_path / "store.lock").read_text().strip():
            assert time.time() - t0 < 60 and proc.poll() is None
            time.sleep(0.05)
        capsys.readouterr()
        for argv in (["init", str(tmp_path), "--force"], ["report", str(tmp_path)],
                     ["run", str(p), "--no-progress"]):
            assert main(argv) == 2, argv
            err = capsys.readouterr().err
            assert err.count("\n") == 1 and f"being run by process {proc.pid}" in err, (argv, err)
        assert main(["status", str(tmp_path)]) == 0
        assert main(["export", str(tmp_path)]) == 0
        assert proc.wait(timeout=120) == 0, proc.communicate()
    finally:
        proc.kill()
    assert p.read_bytes() == before
    con = sqlite3.connect(tmp_path / "store.sqlite")
    try:
        rows = con.execute("SELECT status, attempts FROM runs").fetchall()
    finally:
        con.close()
    assert rows and all(r == ("ok", 1) for r in rows)


def test_a_copy_of_a_study_taken_while_it_runs_is_not_being_run(finished_study, tmp_path, capsys):
    """`cp -a` (or rsync) of a study folder while a run held its lock carries store.lock with that
    run's live pid: the copy read as "being run by process P" (status) and `bondcal report` refused
    it, though nothing ran it. The lock is the file's lock, not the pid written in it."""
    import shutil

    d, copy = tmp_path / "study", tmp_path / "copy"
    shutil.copytree(finished_study, d)
    with Store.open(d):  # this process runs the study; the folder is copied meanwhile
        shutil.copytree(d, copy)
        assert f"process {os.getpid()} since" in (copy / "store.lock").read_text()
        capsys.readouterr()
        assert main(["report", str(d)]) == 2  # the study itself is still being run
        assert "being run by process" in capsys.readouterr().err
        assert main(["status", str(copy)]) == 0
        assert "being run by" not in capsys.readouterr().out
        assert main(["report", str(copy)]) == 0, capsys.readouterr().err
        with Store.open(copy):  # and a run of the copy may start
            pass


def test_a_lock_file_naming_a_live_process_that_holds_no_lock_is_no_holder(tmp_path, capsys):
    """A store.lock left by a killed run whose pid now belongs to another process (after a reboot)
    named that process as the study's runner."""
    from bondcal.study.store import read_lock_holder

    write_study(tmp_path)
    Store.open(tmp_path).close()
    (tmp_path / "store.lock").write_text(f"process {os.getppid()} since 2020-01-01T00:00:00+00:00")
    assert read_lock_holder(tmp_path) is None
    assert main(["status", str(tmp_path)]) == 0
    assert "being run by" not in capsys.readouterr().out

"""``bondcal run --from S`` (and ``--retry-failed``) interrupted at any moment: no stage after S
stays done from S's old result while S is computed again (the next plain run would otherwise
recompute S and keep the later stages, whose inputs hash is the same: a report or uncertainty
describing an earlier result)."""

from __future__ import annotations

import dataclasses
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bondcal.study import Study
from bondcal.study.stages import pipeline

LATER = ("inverse", "verification", "uncertainty", "report")


def _copy(finished_study: Path, tmp_path: Path) -> Path:
    d = tmp_path / "study"
    shutil.copytree(finished_study, d)
    return d


def _done(d: Path) -> dict[str, dict]:
    out = {}
    for st in pipeline():
        f = d / "stages" / st.name / "done.json"
        if f.is_file():
            out[st.name] = json.loads(f.read_text())
    return out


def _assert_consistent(d: Path) -> None:
    """The done stages of the paper method are a prefix of its pipeline, each finished no earlier
    than the stages before it: no done stage was computed before a stage it comes after."""
    used = [s.name for s in pipeline() if s.name != "sequential"]
    done = _done(d)
    flags = [name in done for name in used]
    assert flags == sorted(flags, reverse=True), f"done: {sorted(done)}"
    times = [done[n]["finished"] for n in used if n in done]
    assert times == sorted(times), times


def _interrupting(stage_name: str):
    """The registered pipeline with ``stage_name``'s run raising KeyboardInterrupt (Ctrl-C in it)."""
    def boom(ctx):
        raise KeyboardInterrupt

    return tuple(dataclasses.replace(s, run=boom) if s.name == stage_name else s for s in pipeline())


def test_from_interrupted_in_its_first_stage_leaves_no_later_stage_done(finished_study, tmp_path):
    d = _copy(finished_study, tmp_path)
    with pytest.raises(KeyboardInterrupt):
        Study.from_toml(d / "study.toml", pipeline=_interrupting("surrogate")).run(from_="surrogate")
    left = _done(d)
    assert "surrogate" not in left
    assert not [s for s in LATER if s in left], "later stages kept done while surrogate is to be recomputed"
    _assert_consistent(d)
    n = len((d / "log.jsonl").read_text().splitlines())
    Study.from_toml(d / "study.toml").run(until="uncertainty")  # the plain run that follows
    started = [e["stage"] for e in map(json.loads, (d / "log.jsonl").read_text().splitlines()[n:])
               if e["event"] == "stage-start"]
    assert started == ["surrogate", "inverse", "verification", "uncertainty"]
    _assert_consistent(d)


def test_from_with_until_marks_the_stages_after_until_too(finished_study, tmp_path):
    d = _copy(finished_study, tmp_path)
    Study.from_toml(d / "study.toml").run(from_="inverse", until="inverse")
    left = _done(d)
    assert "inverse" in left
    assert not [s for s in ("verification", "uncertainty", "report") if s in left]
    _assert_consistent(d)


def test_a_refused_from_changes_nothing(finished_study, tmp_path):
    d = _copy(finished_study, tmp_path)
    (d / "stages" / "ascent" / "done.json").unlink()
    before = _done(d)
    with pytest.raises(Exception, match="before it is not done"):
        Study.from_toml(d / "study.toml").run(from_="inverse")
    assert _done(d) == before


def test_retry_failed_killed_while_marking_leaves_no_later_stage_done(finished_study, tmp_path, monkeypatch):
    """``--retry-failed`` removes the records of the stage with a failed run and of every later
    one; killed after the first removal, the later stages must not be the ones left done."""
    import sqlite3

    d = _copy(finished_study, tmp_path)
    con = sqlite3.connect(d / "store.sqlite")
    key = con.execute("SELECT run_key FROM plan WHERE stage = 'factorial' ORDER BY run DESC LIMIT 1").fetchone()
    con.execute("UPDATE runs SET status = 'failed', message = 'x', crushing_displacement_m = NULL, "
                "crushing_load_N = NULL WHERE run_key = ?", key)
    con.commit()
    con.close()
    unlink = Path.unlink
    removed = []

    def killed_after_one(self, *args, **kwargs):
        if self.name == "done.json" and removed:
            raise KeyboardInterrupt  # SIGINT between two removals
        unlink(self, *args, **kwargs)
        if self.name == "done.json":
            removed.append(self.parent.name)

    monkeypatch.setattr(Path, "unlink", killed_after_one)
    with pytest.raises(KeyboardInterrupt):
        Study.from_toml(d / "study.toml").run(retry_failed=True)
    monkeypatch.setattr(Path, "unlink", unlink)
    assert removed
    _assert_consistent(d)


@pytest.mark.slow
def test_from_killed_at_random_moments_leaves_a_consistent_study(finished_study, tmp_path):
    """A real ``bondcal run --from surrogate`` killed (SIGKILL or SIGINT) at random moments, then
    resumed by a plain run: every state in between is consistent, and the resumed study ends done."""
    d = _copy(finished_study, tmp_path)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    rng = random.Random(7)
    for sig in (signal.SIGKILL, signal.SIGINT, signal.SIGKILL):
        proc = subprocess.Popen([sys.executable, "-m", "bondcal", "run", str(d / "study.toml"), "--from", "surrogate",
                                 "--until", "uncertainty", "--no-progress"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        try:
            time.sleep(rng.uniform(1.5, 4.0))
            proc.send_signal(sig)
            proc.wait(timeout=60)
        finally:
            proc.kill()
        _assert_consistent(d)
    assert subprocess.run([sys.executable, "-m", "bondcal", "run", str(d / "study.toml"), "--until", "uncertainty",
                           "--no-progress"], env=env, capture_output=True).returncode in (0, 4)
    _assert_consistent(d)
    assert {"surrogate", "inverse", "verification", "uncertainty"} <= set(_done(d))

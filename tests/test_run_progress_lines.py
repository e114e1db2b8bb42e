"""`bondcal run` with stderr in a file (a batch job's log): a line per campaign's tenth, not silence."""

import os
import re
import subprocess
import sys
from pathlib import Path

from study_helpers import write_study

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _run(args, tmp_path):
    err = tmp_path / "err.log"
    with err.open("w") as fh:
        p = subprocess.run([sys.executable, "-m", "bondcal", "run", *args], stdout=subprocess.PIPE,
                           stderr=fh, text=True, env={**os.environ, "PYTHONPATH": SRC}, timeout=300)
    return p, err.read_text()


def test_a_run_logged_to_a_file_says_how_far_each_campaign_is(tmp_path):
    cfg = write_study(tmp_path / "s")
    p, err = _run([str(cfg), "--until", "factorial"], tmp_path)
    assert p.returncode == 0, err
    starts = re.findall(r"^(\w[\w ]*): (\d+) run\(s\) to simulate$", err, re.M)
    ends = re.findall(r"^(\w[\w ]*): (\d+)/(\d+) runs in \d+ s$", err, re.M)
    assert starts and len(ends) == len(starts)
    for (label, n), (label2, done, total) in zip(starts, ends):
        assert label == label2 and n == done == total
    # what the lines count is what the store holds
    from bondcal.study.store import Store

    with Store.open(cfg.parent, readonly=True) as s:
        stored = sum(sum(s.counts(st).values()) for st in ("screening", "ascent", "factorial"))
    assert stored == sum(int(n) for _, n in starts)
    assert "\x1b[" not in err  # no terminal codes in a log file


def test_no_progress_keeps_a_log_file_quiet(tmp_path):
    cfg = write_study(tmp_path / "s")
    p, err = _run([str(cfg), "--until", "screening", "--no-progress"], tmp_path)
    assert p.returncode == 0 and "run(s) to simulate" not in err, err

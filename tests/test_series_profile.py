"""End to end: the series profile's study runs, calibrating on two size classes with one held out.

Needs the ``[[target.series]]`` parser (issue 20, branch issue-20s): until it is merged the study
config refuses the series tables and this test fails at ``bondcal run``. The analytic engine stands
in for the DEM (it scales with ``granule.diameter``), so the test is about the plumbing: the
study runs with the two calibration classes and simulates each proposed set once per class.
"""

from __future__ import annotations

import json
import re
import sqlite3
from collections import defaultdict

from bondcal.cli import main
from bondcal.study.template import EDEM_MODEL


def test_the_series_study_calibrates_on_two_classes_and_leaves_the_held_out_one(tmp_path):
    d = tmp_path / "s"
    assert main(["init", str(d), "--profile", "series"]) == 0
    truth = json.loads((d / "truth.json").read_text(encoding="utf-8"))
    held = truth["held_out"]
    text = (d / "study.toml").read_text(encoding="utf-8")
    # leave the held-out class out: its [[target.series]] table up to the next blank line
    text, n = re.subn(r'\[\[target\.series\]\]\nname = "' + re.escape(held) + r'"\n.*?\n\n', "", text, flags=re.S)
    assert n == 1
    # the analytic engine: it refuses the EDEM-equivalent granule's DEM keys, and takes granule.diameter
    text, n = re.subn(r'(?m)^name = "builtin"$', 'name = "analytic"', text)
    assert n == 1
    for key in EDEM_MODEL:
        text = re.sub(rf'(?m)^"{re.escape(key)}" = .*\n', "", text)
    text = re.sub(r"(?m)^max_runs = \d+", "max_runs = 12", text)
    (d / "study.toml").write_text(text, encoding="utf-8")
    # 4: the analytic engine may not reach the target
    assert main(["run", str(d / "study.toml"), "--until", "sequential", "--no-progress"]) in (0, 4)
    # each proposed parameter set simulated once per calibration class, at its own diameter
    with sqlite3.connect(d / "store.sqlite") as con:
        rows = con.execute("SELECT point, crushing_load_N FROM runs").fetchall()
    groups = defaultdict(list)
    for point, load in rows:
        p = json.loads(point)
        groups[tuple(float(p[k]) for k in sorted(truth["parameters"]))].append(load)
    assert len(groups) >= 10
    assert all(len(loads) == 2 and loads[0] != loads[1] for loads in groups.values())

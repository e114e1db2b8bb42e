"""What a study folder moved, copied or started from another folder keeps naming: the tester files
of the targets stage, its work_root."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import bondcal
from bondcal.cli import main

from study_helpers import write_study

TESTS = Path(bondcal.__file__).parent / "data/coated-fertilizer/tests"


def _curve_study(d: Path, pattern: str = "tests/*.csv") -> Path:
    """An analytic study whose targets come from three of the example tester files in ``d/tests``."""
    p = write_study(d)
    (d / "tests").mkdir()
    for f in sorted(TESTS.glob("*.csv"))[:3]:
        shutil.copy(f, d / "tests" / f.name)
    p.write_text(p.read_text().replace("crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668",
                                       f'curves = ["{pattern}"]'))
    return p


def _labels(d: Path) -> dict[str, list[str]]:
    """Each place the targets stage names the tester files: per_curve.csv, targets.json's detail, curves.npz."""
    folder = d / "stages/targets"
    doc = json.loads((folder / "targets.json").read_text())
    with np.load(folder / "curves.npz") as z:
        stored = [str(s) for s in z["source"]]
    return {"per_curve.csv": pd.read_csv(folder / "per_curve.csv")["source"].astype(str).tolist(),
            "targets.json": [r["source"] for r in doc["detail"]["per_curve"]], "curves.npz": stored,
            "files": doc["files"]}


@pytest.mark.parametrize("how", ["relative", "absolute", "absolute pattern"])
def test_the_targets_name_the_tester_files_relative_to_the_study_folder(tmp_path, monkeypatch, how):
    """targets.json and per_curve.csv named each curve by the path it was read from: absolute, or
    relative to the folder bondcal was started in; after a move they named files not there."""
    d = tmp_path / "lab" / "study"
    p = _curve_study(d, str(d / "tests/*.csv") if how == "absolute pattern" else "tests/*.csv")
    (tmp_path / "home").mkdir()
    monkeypatch.chdir(tmp_path / "home")
    arg = os.path.relpath(p) if how == "relative" else str(p)
    assert main(["run", arg, "--until", "targets", "--no-progress"]) == 0
    expected = sorted(f.relative_to(d).as_posix() for f in (d / "tests").glob("*.csv"))
    moved = tmp_path / "moved"
    d.rename(moved)  # a colleague's copy: every label still names its file there
    for where, labels in _labels(moved).items():
        assert sorted(labels) == expected, where
        assert all((moved / label).is_file() for label in labels), where


def test_a_study_done_with_absolute_labels_is_not_redone_and_still_reads(tmp_path, capsys):
    """A targets stage done by the bondcal before (absolute labels) stays done: status, run and
    export read it as it is."""
    d = tmp_path / "study"
    p = _curve_study(d)
    assert main(["run", str(p), "--until", "targets", "--no-progress"]) == 0
    folder = d / "stages/targets"
    for name in ("per_curve.csv", "targets.json"):  # as the bondcal before wrote them
        text = (folder / name).read_text()
        (folder / name).write_text(text.replace("tests/Specimen", f"{d}/tests/Specimen"))
    assert str(d) in (folder / "per_curve.csv").read_text()
    before = {f.name: f.read_bytes() for f in folder.iterdir()}
    capsys.readouterr()
    assert main(["run", str(p), "--until", "targets", "--no-progress"]) == 0
    assert "ran nothing" in capsys.readouterr().out
    assert {f.name: f.read_bytes() for f in folder.iterdir()} == before
    assert main(["status", str(d)]) == 0
    assert "targets       done" in capsys.readouterr().out
    assert main(["export", str(d), "--out", str(tmp_path / "out")]) == 0


def _command_study(tmp_path: Path, work_root: str) -> Path:
    """A quick-profile study on a command engine (a closed-form program) with ``work_root``."""
    import re
    import sys

    d = tmp_path / "study"
    assert main(["init", str(d), "--profile", "quick"]) == 0
    prog = tmp_path / "dem.py"
    prog.write_text("import json, sys\np = json.load(open(sys.argv[1]))['model']\n"
                    "rb = p['bond.radius'] / 2e-4\njson.dump({'crushing_displacement_m': 4.3e-4 * rb ** 0.7, "
                    "'crushing_load_N': 60 * rb ** 2}, open(sys.argv[2], 'w'))\n")
    toml = d / "study.toml"
    engine = (f'name = "command"\ncommand = {json.dumps([sys.executable, str(prog), "{params_json}", "{result_json}"])}'
              f'\nwork_root = {json.dumps(work_root.format(d=d))}')
    text = toml.read_text().replace('name = "builtin"', engine)
    toml.write_text(re.sub(r"(?ms)^\[model\]\n.*?(?=^\[)", "", text))
    return toml


@pytest.mark.parametrize("work_root, warned", [("{d}/runs", True), ("runs", False), ("{d}/../elsewhere", False)])
def test_an_absolute_work_root_in_the_first_folder_of_a_moved_study_is_one_warning(tmp_path, capsys, work_root,
                                                                                    warned):
    """work_root = "/lab/study/runs" made the runs' folders, and the old study folder with them, at
    the old place after the study moved, without a word; now one warning line names the key, the
    folder the study was first in and where it is now. A relative one, or one elsewhere, says nothing."""
    toml = _command_study(tmp_path, work_root)
    old = toml.parent.resolve()
    assert main(["run", str(toml), "--until", "screening", "--no-progress"]) == 0
    capsys.readouterr()
    moved = tmp_path / "moved"
    toml.parent.rename(moved)
    assert main(["run", str(moved / "study.toml"), "--until", "ascent", "--no-progress"]) in (0, 4)
    err = [ln for ln in capsys.readouterr().err.splitlines() if "work_root" in ln]
    if warned:
        assert len(err) == 1 and err[0].startswith("bondcal: warning:"), err
        assert "[engine] work_root" in err[0] and str(old) in err[0] and str(moved.resolve()) in err[0]
        assert (old / "runs").is_dir()  # made there, as the line says
    else:
        assert err == []


def test_a_study_folder_moved_while_its_report_is_built_is_not_made_again(finished_study, tmp_path, capsys,
                                                                         monkeypatch):
    """`mv` of the study folder while `bondcal report` drew its figures: each figure and table made
    its missing folders, so a stray study/report/ (figures, problems.json, the page) appeared at the
    old place, and the line said "not a study folder". Now nothing is made there and the line says
    the folder moved."""
    import bondcal.report.figures as F

    d, moved = tmp_path / "study", tmp_path / "moved"
    shutil.copytree(finished_study, d)
    shutil.rmtree(d / "report")
    save, calls = F.save_figure, []

    def move_then_save(*a, **k):  # the user moves the folder while the second figure is drawn
        calls.append(1)
        if len(calls) == 2:
            d.rename(moved)
        return save(*a, **k)

    monkeypatch.setattr(F, "save_figure", move_then_save)
    capsys.readouterr()
    assert main(["report", str(d)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "moved or deleted" in err[0] and "bondcal report" in err[0], err
    assert not d.exists()
    monkeypatch.undo()
    assert main(["report", str(moved)]) == 0  # where it is now

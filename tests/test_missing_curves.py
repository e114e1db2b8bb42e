"""Stored ``ok`` runs whose curve file under ``curves/`` was deleted: nothing computes a feature
from a missing curve, the line says how to get it back, and ``bondcal run
--resimulate-missing-curves`` simulates exactly those runs again, restoring each curve only where
the crushing point is the stored one (docs/study.md)."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from test_target_features import FEATURES, _curves, _study

from bondcal.cli import main


@pytest.fixture(scope="module")
def features_study(tmp_path_factory) -> Path:
    """A sequential study on the analytic engine fitting the secant stiffness at 50 %, which every
    run's curve gives, finished up to its report (which no test here reads; read only: tests work
    on a copy)."""
    d = tmp_path_factory.mktemp("curves") / "study"
    _curves(d / "tests")
    p = _study(d, f'curves = ["tests/*.csv"]\nfeatures = {FEATURES}\n')
    assert main(["run", str(p), "--no-progress", "--until", "uncertainty"]) in (0, 4)
    return d


def _copy(src: Path, tmp_path: Path) -> Path:
    d = tmp_path / "study"
    shutil.copytree(src, d)
    return d


def _curve_files(d: Path) -> dict[str, dict[str, np.ndarray]]:
    out = {}
    for f in sorted((d / "curves").glob("*.npz")):
        with np.load(f) as z:
            out[f.name] = {k: z[k] for k in z.files}
    return out


def _rows(d: Path) -> list[tuple]:
    con = sqlite3.connect(d / "store.sqlite")
    try:
        return con.execute("SELECT run_key, status, crushing_displacement_m, crushing_load_N, curve, attempts, "
                           "finished FROM runs ORDER BY run_key").fetchall()
    finally:
        con.close()


def test_a_stage_needing_a_deleted_curve_stops_in_one_line_saying_how_to_restore_it(features_study, tmp_path, capsys):
    d = _copy(features_study, tmp_path)
    gone = sorted((d / "curves").glob("*.npz"))[:2]
    for f in gone:
        f.unlink()
    capsys.readouterr()
    assert main(["run", str(d / "study.toml"), "--from", "sequential", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is missing" in err and "--resimulate-missing-curves" in err
    assert not (d / "stages" / "sequential" / "done.json").exists()  # nothing computed without it


def test_resimulate_missing_curves_restores_exactly_the_deleted_curves(features_study, tmp_path, capsys):
    d = _copy(features_study, tmp_path)
    before, rows = _curve_files(d), _rows(d)
    gone = sorted(before)[:3]
    for name in gone:
        (d / "curves" / name).unlink()
    capsys.readouterr()
    assert main(["run", str(d / "study.toml"), "--resimulate-missing-curves", "--from", "sequential",
                 "--until", "uncertainty", "--no-progress"]) in (0, 4)
    assert "3 of 3 run(s) without their curve file simulated again" in capsys.readouterr().err
    after = _curve_files(d)
    assert sorted(after) == sorted(before)
    for name in gone:  # the same arrays as the deleted files
        assert set(after[name]) == set(before[name])
        for k in before[name]:
            np.testing.assert_array_equal(after[name][k], before[name][k])
    assert _rows(d) == rows  # no row changed: not simulated again as a new attempt
    assert (d / "stages" / "sequential" / "done.json").is_file()


def test_a_curve_whose_run_no_longer_gives_the_stored_crushing_point_is_not_restored(features_study, tmp_path,
                                                                                      capsys):
    d = _copy(features_study, tmp_path)
    victim = sorted((d / "curves").glob("*.npz"))[0]
    key = victim.stem
    victim.unlink()
    con = sqlite3.connect(d / "store.sqlite")
    with con:  # the stored value no longer what the engine gives (another engine version)
        con.execute("UPDATE runs SET crushing_load_N = crushing_load_N * 1.01 WHERE run_key = ?", (key,))
    con.close()
    rows = _rows(d)
    capsys.readouterr()
    assert main(["run", str(d / "study.toml"), "--resimulate-missing-curves", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "0 of 1 missing curve(s) restored" in err
    assert f"run {key}: simulated again it gives" in err
    assert not victim.exists() and _rows(d) == rows


@pytest.mark.parametrize("how", ["moved", "deleted"])
def test_status_and_report_show_what_is_stored_when_the_tester_files_are_gone(features_study, tmp_path, capsys,
                                                                              how):
    """Tester files moved or deleted after the study ran: `bondcal status` and `bondcal report`
    failed ("[target] curves pattern ... matches no file") instead of showing what is stored."""
    d = _copy(features_study, tmp_path)
    capsys.readouterr()
    assert main(["status", str(d)]) == 0
    shown = capsys.readouterr().out
    if how == "moved":
        (d / "tests").rename(tmp_path / "elsewhere")
    else:
        shutil.rmtree(d / "tests")
    assert main(["status", str(d)]) == 0
    out, err = capsys.readouterr()
    assert out == shown  # the same states and counts as with the files there
    assert err.count("\n") == 1 and "[target] curves pattern 'tests/*.csv' matches no file" in err, err
    assert main(["report", str(d)]) == 0
    err = capsys.readouterr().err
    assert "matches no file; the targets stage is shown as it ran" in err and "Traceback" not in err, err
    assert main(["run", str(d / "study.toml"), "--no-progress"]) == 2  # a run still needs them
    assert "matches no file" in capsys.readouterr().err

"""The study pipeline on the analytic engine: stages, resume, overrides, reliability under SIGKILL."""

import json
import os
import re
import signal
import sqlite3
import subprocess
import sys
import time

import pandas as pd
import pytest

from bondcal.cli import main
from bondcal.study import Study
from bondcal.study.store import Store

from study_helpers import write_study

UNTIL = "factorial"


def _runs_table(d):
    con = sqlite3.connect(d / "store.sqlite")
    try:
        return pd.read_sql_query("SELECT run_key, point_hash, status, attempts, finished, "
                                 "crushing_displacement_m, crushing_load_N FROM runs", con)
    finally:
        con.close()


def _results(d, stage="factorial"):
    return pd.read_csv(d / "stages" / stage / "results.csv").drop(columns=["wall_s"])


def test_until_factorial_then_resume_simulates_nothing(tmp_path, capsys):
    p = write_study(tmp_path)
    assert main(["run", str(p), "--until", UNTIL, "--no-progress"]) == 0
    runs = _runs_table(tmp_path)
    assert (runs["status"] == "ok").all() and (runs["attempts"] == 1).all()
    assert runs["point_hash"].is_unique
    fac = _results(tmp_path)
    assert len(fac) == 81 and fac["run_id"].iloc[-1] == "factorial-081"
    for f in ("screening/design.csv", "screening/coded.csv", "screening/anova_crushing_load_N.csv",
              "screening/decision.json", "ascent/steps.csv", "ascent/decision.json", "factorial/levels.csv",
              "targets/targets.json"):
        assert (tmp_path / "stages" / f).is_file(), f
    events = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    decisions = {e["decision"]: e for e in events if e["event"] == "decision"}
    assert decisions["significant_factors"]["automatic"] is True
    # the analytic engine follows Table 3: X5 dominates, X3 is not significant
    assert "bond.radius" in decisions["significant_factors"]["value"]
    assert "bond.critical_normal_stress" not in decisions["significant_factors"]["value"]
    capsys.readouterr()
    assert main(["run", str(p), "--until", UNTIL, "--no-progress"]) == 0
    assert "already done: targets, screening, ascent, factorial" in capsys.readouterr().out
    pd.testing.assert_frame_equal(_runs_table(tmp_path), runs)
    # --from recomputes the analyses but still simulates nothing
    assert main(["run", str(p), "--from", "ascent", "--until", UNTIL, "--no-progress"]) == 0
    pd.testing.assert_frame_equal(_runs_table(tmp_path), runs)
    assert main(["status", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "factorial" in out and "done" in out and "stored simulations: 9" in out
    assert main(["export", str(tmp_path)]) == 0
    exp = pd.read_csv(tmp_path / "export" / "runs.csv")
    assert len(exp) == len(runs)


def test_python_api(tmp_path):
    study = Study.from_toml(write_study(tmp_path))
    summary = study.run(until="screening")
    assert summary["stages"] == {"targets": "done", "screening": "done"}
    df = study.results("screening")
    assert len(df) == 12 and set(df["status"]) == {"ok"}
    st = study.status()
    assert st["stages"]["screening"]["done"] and not st["stages"]["ascent"]["done"]
    assert st["stages"]["screening"]["runs"] == {"ok": 12}


def test_overrides_are_used_and_logged(tmp_path):
    extra = ('[ascent.factorial_range]\n"bond.radius" = [0.19e-3, 0.21e-3]\n'
             '"bond.normal_stiffness_per_area" = [8e9, 9e9]\n')
    p = write_study(tmp_path, extra=extra)
    text = p.read_text().replace("[factorial]", '[screening]\nsignificant_factors = ["bond.radius", '
                                                '"bond.normal_stiffness_per_area"]\n[factorial]')
    p.write_text(text)
    Study.from_toml(p).run(until="factorial")
    sig = json.loads((tmp_path / "stages/screening/decision.json").read_text())
    assert sig["automatic"] is False and sig["value"] == ["bond.radius", "bond.normal_stiffness_per_area"]
    design = pd.read_csv(tmp_path / "stages/factorial/design.csv")
    assert len(design) == 9
    assert sorted(design["bond.radius"].unique()) == pytest.approx([0.19e-3, 0.20e-3, 0.21e-3])
    res = _results(tmp_path)
    # the factors not carried on are held at the centre of their screening range
    assert (res["bond.critical_normal_stress"] == 5e5).all() and (res["bond.shear_stiffness_per_area"] == 1.6e10).all()


def test_from_needs_earlier_stages_and_bad_stage_names(tmp_path, capsys):
    p = write_study(tmp_path)
    assert main(["run", str(p), "--from", "factorial"]) == 2
    assert "run without --from first" in capsys.readouterr().err
    assert main(["run", str(p), "--until", "factorail"]) == 2
    assert "Did you mean 'factorial'" in capsys.readouterr().err


def test_failed_runs_stop_the_anova_and_are_retried_only_when_asked(tmp_path, capsys):
    p = write_study(tmp_path, engine="failure_rate = 0.3")
    assert main(["run", str(p), "--until", "screening", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "is failed" in err and "--retry-failed" in err
    before = _runs_table(tmp_path)
    assert main(["run", str(p), "--until", "screening", "--no-progress"]) == 2
    pd.testing.assert_frame_equal(_runs_table(tmp_path), before)  # nothing simulated again
    assert main(["run", str(p), "--until", "screening", "--retry-failed", "--no-progress"]) == 2
    after = _runs_table(tmp_path)
    failed = before["status"] == "failed"
    assert (after.loc[failed, "attempts"] == 2).all() and (after.loc[~failed, "attempts"] == 1).all()


def _fail_run(d, run_id, message="node crashed"):
    """Store ``run_id`` as a failed run (as an engine's failure is stored: no responses, no curve)."""
    con = sqlite3.connect(d / "store.sqlite")
    try:
        with con:
            con.execute("UPDATE runs SET status='failed', message=?, crushing_displacement_m=NULL, "
                        "crushing_load_N=NULL, curve=NULL WHERE run_key=(SELECT run_key FROM plan WHERE run_id=?)",
                        (message, run_id))
    finally:
        con.close()


def test_retry_failed_retries_the_failed_runs_of_a_done_stage(tmp_path, capsys):
    """A done stage was skipped before its campaign, so --retry-failed retried none of its failed
    runs: the factorial (and the surrogate trained on it) stayed computed without factorial-005."""
    p = write_study(tmp_path)
    assert main(["run", str(p), "--until", "surrogate", "--no-progress"]) == 0
    _fail_run(tmp_path, "factorial-005")
    assert main(["run", str(p), "--from", "factorial", "--until", "surrogate", "--no-progress"]) == 0
    assert _results(tmp_path).set_index("run_id").loc["factorial-005", "status"] == "failed"
    before = _runs_table(tmp_path).set_index("run_key")
    surrogate_done = tmp_path / "stages/surrogate/done.json"
    capsys.readouterr()
    assert main(["run", str(p), "--until", "factorial", "--retry-failed", "--no-progress"]) == 0
    after = _runs_table(tmp_path).set_index("run_key")
    retried = before["status"] == "failed"
    assert retried.sum() == 1 and (after.loc[retried, "status"] == "ok").all()
    assert (after.loc[retried, "attempts"] == 2).all()
    # no ok run is lost or simulated again
    pd.testing.assert_frame_equal(after.loc[~retried], before.loc[~retried])
    assert _results(tmp_path).set_index("run_id").loc["factorial-005", "status"] == "ok"
    assert not surrogate_done.exists()  # trained on the factorial without that run: computed again
    assert "stage(s) factorial, surrogate were computed with runs that failed" in capsys.readouterr().err
    assert main(["run", str(p), "--until", "surrogate", "--no-progress"]) == 0
    assert surrogate_done.is_file()


def test_external_engine_leaves_runs_pending(tmp_path, capsys):
    from bondcal.engines.base import RunResult

    p = write_study(tmp_path)
    p.write_text(p.read_text().replace('name = "analytic"', 'name = "external"'))
    assert main(["run", str(p), "--no-progress"]) == 3
    assert "12 run(s) pending" in capsys.readouterr().err
    with Store.open(tmp_path) as s:
        todo = s.pending("screening")
        assert [t.run_id for t in todo][:2] == ["screening-001", "screening-002"]
        from bondcal.engines.analytic import AnalyticEngine

        model = Study.from_toml(p).config.model
        for t in todo:
            r = AnalyticEngine().evaluate(model, [t.point])[0]
            s.import_result(t.run_id, RunResult(t.point, "ok", crushing_displacement_m=r.crushing_displacement_m,
                                                crushing_load_N=r.crushing_load_N), source="import.csv")
    assert main(["run", str(p), "--no-progress"]) == 3
    assert "stage 'ascent': 5 run(s) pending" in capsys.readouterr().err


def _start_run(p, until=UNTIL):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "bondcal", "run", str(p), "--until", until, "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _wait_factorial_ok(d, n, proc, timeout=60.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if proc.poll() is not None:
            raise AssertionError(f"run ended early: {proc.communicate()}")
        if (d / "store.sqlite").is_file():
            try:
                with Store.open(d, readonly=True) as s:
                    if s.counts("factorial").get("ok", 0) >= n:
                        return
            except Exception:  # noqa: BLE001 - the store is being created
                pass
        time.sleep(0.05)
    raise AssertionError("factorial did not progress")


@pytest.mark.slow
def test_sigkill_mid_factorial_loses_nothing_and_repeats_nothing(tmp_path):
    slow = "delay_s = 0.02"
    killed, clean = tmp_path / "killed", tmp_path / "clean"
    p = write_study(killed, chunk=4, engine=slow)
    proc = _start_run(p)
    try:
        _wait_factorial_ok(killed, 16, proc)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        proc.kill()
    at_kill = _runs_table(killed)
    done_at_kill = at_kill[at_kill["status"] == "ok"]
    n_running = int((at_kill["status"] == "running").sum())
    assert 0 < len(done_at_kill) < 95 and n_running <= 4  # at most one chunk in flight
    assert main(["run", str(p), "--until", UNTIL, "--no-progress"]) == 0
    final = _runs_table(killed)
    assert final["point_hash"].is_unique and (final["status"] == "ok").all()
    # no stored run lost or simulated again: same rows, same finish times, one attempt each
    kept = final.set_index("run_key").loc[done_at_kill["run_key"]]
    assert (kept["finished"].to_numpy() == done_at_kill["finished"].to_numpy()).all()
    assert (kept["attempts"] == 1).all()
    assert int((final["attempts"] > 1).sum()) == n_running
    events = [json.loads(x) for x in (killed / "log.jsonl").read_text().splitlines()]
    assert any(e["event"] == "requeued" and e["n"] == n_running for e in events) or n_running == 0
    # equal to an uninterrupted run with the same seed
    write_study(clean, chunk=4, engine=slow)
    assert main(["run", str(clean / "study.toml"), "--until", UNTIL, "--no-progress"]) == 0
    pd.testing.assert_frame_equal(_results(killed), _results(clean))
    for f in ("screening/decision.json", "ascent/steps.csv"):
        assert (killed / "stages" / f).read_text() == (clean / "stages" / f).read_text()


@pytest.mark.slow
def test_second_process_gets_a_clear_message(tmp_path, capsys):
    p = write_study(tmp_path, engine="delay_s = 0.03")
    proc = _start_run(p)
    try:
        _wait_factorial_ok(tmp_path, 4, proc)
        assert main(["run", str(p), "--until", UNTIL, "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert f"being run by process {proc.pid}" in err and err.count("\n") == 1
        assert main(["status", str(tmp_path)]) == 0  # status works meanwhile
        assert f"running now in process {proc.pid}" in capsys.readouterr().out
        assert proc.wait(timeout=60) == 0
    finally:
        proc.kill()
    runs = _runs_table(tmp_path)
    assert (runs["status"] == "ok").all() and (runs["attempts"] == 1).all()


PAPER_STEPS = ('[ascent.step]\n"bond.normal_stiffness_per_area" = 0.8e9\n"bond.shear_stiffness_per_area" = -0.16e10\n'
               '"bond.critical_shear_stress" = 0.1e6\n"bond.radius" = 0.01e-3\n')


@pytest.mark.slow
def test_whole_study_to_the_report(tmp_path, capsys):
    p = write_study(tmp_path, extra=PAPER_STEPS)
    assert main(["run", str(p), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "calibrated parameters (SI):" in out and "report:" in out
    ver = pd.read_csv(tmp_path / "stages/verification/results.csv")
    assert len(ver) == 3 and (ver["status"] == "ok").all()
    t = json.loads((tmp_path / "stages/targets/targets.json").read_text())
    for r, col in (("crushing_displacement_m", "rel_error_crushing_displacement"),
                   ("crushing_load_N", "rel_error_crushing_load")):
        assert ver[col].to_numpy() == pytest.approx((ver[r] - t[r]).abs() / t[r], rel=1e-4, abs=1e-9)
    assert ver["rel_error_weighted"].to_numpy() == pytest.approx(
        0.5 * ver["rel_error_crushing_displacement"] + 0.5 * ver["rel_error_crushing_load"], rel=1e-6)
    best = json.loads((tmp_path / "stages/verification/best.json").read_text())
    assert best["rel_error_weighted"] == pytest.approx(ver["rel_error_weighted"].min())
    # the analytic engine is smooth, so the surrogate is near exact and the verified error small
    assert best["rel_error_weighted"] < 0.02
    assert set(best["parameters"]) == set(Study.from_toml(p).config.factors)
    events = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines()]
    made = {e["decision"] for e in events if e["event"] == "decision"}
    assert {"significant_factors", "step", "factorial_range", "surrogate", "best_candidate"} <= made
    assert (tmp_path / "report" / "report.html").is_file()
    for f in ("surrogate/model.json", "surrogate/comparison.csv", "surrogate/predictions.csv",
              "inverse/candidates.csv"):
        assert (tmp_path / "stages" / f).is_file(), f


def test_bad_tester_file_is_one_line_and_changes_nothing(tmp_path, capsys):
    p = write_study(tmp_path)
    assert main(["run", str(p), "--until", "screening", "--no-progress"]) == 0
    before = _runs_table(tmp_path)
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "a.csv").write_text("Extension (mm),Load (N)\n0,0\n0.1,abc\n")
    text = p.read_text()
    cfg = text.replace("crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668", 'curves = ["tests/a.csv"]')
    p.write_text(cfg)
    assert main(["run", str(p), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "a.csv" in err and err.count("\n") == 1
    p.write_text(cfg.replace("tests/a.csv", "tests/*.txt"))
    assert main(["run", str(p), "--no-progress"]) == 2
    assert "matches no file" in capsys.readouterr().err
    pd.testing.assert_frame_equal(_runs_table(tmp_path), before)


@pytest.mark.parametrize("layout", ["relative", "absolute"])
def test_curves_pattern_with_a_wildcard_folder_finds_the_files(tmp_path, layout):
    import shutil
    from pathlib import Path

    import bondcal

    src = sorted((Path(bondcal.__file__).parent / "data/coated-fertilizer/tests").glob("*.csv"))[:4]
    p = write_study(tmp_path)
    for i, f in enumerate(src):  # two specimens per day folder
        (tmp_path / "tests" / f"day{i // 2}").mkdir(parents=True, exist_ok=True)
        shutil.copy(f, tmp_path / "tests" / f"day{i // 2}" / f.name)
    pattern = "tests/day*/*.csv" if layout == "relative" else str(tmp_path / "tests/day*/*.csv")
    p.write_text(p.read_text().replace("crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668",
                                       f'curves = ["{pattern}"]'))
    assert main(["run", str(p), "--until", "targets", "--no-progress"]) == 0  # was "matches no file"
    targets = json.loads((tmp_path / "stages/targets/targets.json").read_text())
    assert targets["source"] == "curves" and targets["n_curves"] == len(src) == 4


@pytest.mark.parametrize("folder", ["batch[2]", "a*b", "what?"])
def test_curves_of_a_study_in_a_folder_named_like_a_pattern_are_found(tmp_path, folder):
    """A study moved into 'batch[2]/': its [target] curves pattern was globbed with the study
    folder's path in it, '[2]' read as a set of characters, and 'matches no file'."""
    import shutil
    from pathlib import Path

    import bondcal

    src = sorted((Path(bondcal.__file__).parent / "data/coated-fertilizer/tests").glob("*.csv"))[:3]
    d = tmp_path / folder / "study"
    p = write_study(d)
    (d / "tests").mkdir()
    for f in src:
        shutil.copy(f, d / "tests" / f.name)
    p.write_text(p.read_text().replace("crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668",
                                       'curves = ["tests/*.csv"]'))
    assert main(["run", str(p), "--until", "targets", "--no-progress"]) == 0
    targets = json.loads((d / "stages/targets/targets.json").read_text())
    assert targets["n_curves"] == len(src)


@pytest.mark.parametrize("layout", ["relative", "outside", "absolute"])
@pytest.mark.parametrize("folder", ["granules [3.2 mm]", "lab[2]", "a*b", "what?", "2026-12 granulés Ø"])
def test_curves_in_a_lab_folder_named_like_a_pattern_are_found(tmp_path, folder, layout):
    """[target] curves = ["../lab/granules [3.2 mm]/Specimen_*.csv"]: the lab's folder name was read
    as a pattern ('[3.2 mm]' a set of characters) and the run stopped: 'matches no file'."""
    import shutil
    from pathlib import Path

    import bondcal

    src = sorted((Path(bondcal.__file__).parent / "data/coated-fertilizer/tests").glob("*.csv"))[:3]
    d = tmp_path / "study"
    p = write_study(d)
    lab = {"relative": d / "tests" / folder, "outside": tmp_path / "lab" / folder,
           "absolute": tmp_path / "lab" / folder}[layout]
    lab.mkdir(parents=True)
    for f in src:
        shutil.copy(f, lab / f.name)
    pattern = {"relative": f"tests/{folder}/Specimen_*.csv", "outside": f"../lab/{folder}/Specimen_*.csv",
               "absolute": f"{lab}/Specimen_*.csv"}[layout]
    p.write_text(p.read_text().replace("crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668",
                                       f'curves = ["{pattern}"]'))
    assert main(["run", str(p), "--until", "targets", "--no-progress"]) == 0
    targets = json.loads((d / "stages/targets/targets.json").read_text())
    assert targets["n_curves"] == len(src)


def test_a_curves_entry_that_is_a_device_says_so(tmp_path, capsys):
    p = write_study(tmp_path)
    p.write_text(p.read_text().replace("crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668",
                                       'curves = ["/dev/zero"]'))
    assert main(["run", str(p), "--until", "targets", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "/dev/zero: is a character device, not a file" in err and "does not exist" not in err


def test_other_version_study_folder(tmp_path, capsys):
    p = write_study(tmp_path)
    assert main(["run", str(p), "--until", "targets", "--no-progress"]) == 0
    con = sqlite3.connect(tmp_path / "store.sqlite")
    con.execute("UPDATE meta SET value='2' WHERE key='schema_version'")
    con.commit()
    con.close()
    for cmd in (["run", str(p)], ["status", str(tmp_path)]):
        assert main(cmd) == 2
        err = capsys.readouterr().err
        assert "schema version 2" in err and err.count("\n") == 1


@pytest.mark.slow
def test_dask_executor_stores_what_local_stores(tmp_path):
    a, b = tmp_path / "local", tmp_path / "dask"
    write_study(a)
    write_study(b)
    assert main(["run", str(a / "study.toml"), "--until", "ascent", "--no-progress"]) == 0
    assert main(["run", str(b / "study.toml"), "--until", "ascent", "--executor", "dask", "--workers", "2",
                 "--no-progress"]) == 0
    for stage in ("screening", "ascent"):
        pd.testing.assert_frame_equal(_results(a, stage), _results(b, stage))
    events = [json.loads(x) for x in (b / "log.jsonl").read_text().splitlines()]
    assert {e.get("executor") for e in events if e["event"] == "campaign-start"} == {"dask"}


def _on_analytic(text: str) -> str:
    """A profile's study.toml on the analytic engine, without the built-in engine's [model] (refused there)."""
    return re.sub(r"(?ms)^\[model\]\n.*?(?=^\[)", "", text.replace('name = "builtin"', 'name = "analytic"'))


def test_init_force_then_rerun_skips_done_stages(tmp_path, capsys):
    d = tmp_path / "demo"
    assert main(["init", str(d), "--profile", "quick"]) == 0
    cfg = d / "study.toml"
    cfg.write_text(_on_analytic(cfg.read_text()))
    assert main(["run", str(cfg), "--until", "screening", "--no-progress"]) == 0
    t = json.loads((d / "stages/targets/targets.json").read_text())
    assert t["source"] == "curves" and t["n_curves"] == 20
    assert t["crushing_displacement_m"] == pytest.approx(0.450e-3) and t["crushing_load_N"] == pytest.approx(58.668)
    assert main(["init", str(d), "--profile", "quick", "--force"]) == 0
    cfg.write_text(_on_analytic(cfg.read_text()))
    capsys.readouterr()
    assert main(["run", str(cfg), "--until", "screening", "--no-progress"]) == 0
    assert "already done: targets, screening" in capsys.readouterr().out


def test_target_path_method(tmp_path):
    p = write_study(tmp_path)
    p.write_text(p.read_text().replace("steps = 5\n", 'steps = 5\nmethod = "target"\n'))
    Study.from_toml(p).run(until="ascent")
    steps = pd.read_csv(tmp_path / "stages/ascent/steps.csv")
    err = steps["rel_error_weighted"].to_numpy()
    assert err.min() < 0.5 * err[0]  # the path walks toward the targets
    dec = json.loads((tmp_path / "stages/ascent/decision.json").read_text())
    assert dec["decision"] == "factorial_range" and dec["automatic"] is True
    assert steps["step"].iloc[int(err.argmin())] == dec["best_step"]


def _external_until_factorial(d, capsys, fail=()):
    """An external-engine study run until the factorial, each stage's runs computed by the analytic
    engine and imported; the runs in ``fail`` are imported as failed."""
    import csv

    from bondcal.core.parameters import resolve
    from bondcal.engines.analytic import AnalyticEngine

    p = write_study(d)
    p.write_text(p.read_text().replace('name = "analytic"', 'name = "external"'))
    engine, model = AnalyticEngine(), resolve({})
    capsys.readouterr()
    while main(["run", str(p), "--until", "factorial", "--no-progress"]) == 3:
        stage = re.search(r"stage '(\w+)'", capsys.readouterr().err).group(1)
        assert main(["export-design", str(d), "--stage", stage]) == 0
        rows = list(csv.reader((d / "external" / stage / "design.csv").open()))
        header, units, body = rows[0], rows[1], rows[2:]
        points = [{k: float(v) * (1e-3 if u == "mm" else 1.0) for k, u, v in zip(header[1:], units[1:], r[1:])}
                  for r in body]
        table = d / f"{stage}.csv"
        table.write_text("run_id,crushing_displacement,crushing_load,status\nunit,m,N,\n" + "".join(
            f"{r[0]},,,failed\n" if r[0] in fail else f"{r[0]},{x.crushing_displacement_m!r},{x.crushing_load_N!r},\n"
            for r, x in zip(body, engine.evaluate(model, points))))
        assert main(["import-results", str(d), str(table)]) == 0
    assert (d / "stages/factorial/done.json").is_file()
    return p, table


def test_importing_a_failed_runs_retry_computes_its_done_stage_again(tmp_path, capsys):
    """import-results of a failed run's retry (export-design --retry-failed) into a done stage:
    the stage stayed done without it, as it did for --overwrite of an ok run."""
    p, table = _external_until_factorial(tmp_path, capsys, fail=("factorial-002",))
    assert _results(tmp_path).set_index("run_id").loc["factorial-002", "status"] == "failed"
    assert main(["export-design", str(tmp_path), "--stage", "factorial", "--retry-failed"]) == 0
    text = table.read_text().splitlines()  # the retry in the other program gives factorial-003's values
    good = next(ln for ln in text if ln.startswith("factorial-003,"))
    table.write_text("\n".join(text[:2] + [good.replace("factorial-003", "factorial-002")]) + "\n")
    capsys.readouterr()
    assert main(["import-results", str(tmp_path), str(table)]) == 0
    assert "stage(s) factorial were computed from the replaced run(s)" in capsys.readouterr().err
    assert not (tmp_path / "stages/factorial/done.json").exists()
    assert main(["run", str(p), "--until", "factorial", "--no-progress"]) == 0
    assert _results(tmp_path).set_index("run_id").loc["factorial-002", "status"] == "ok"


def test_retry_failed_on_the_external_engine_asks_for_the_failed_runs_of_a_done_stage(tmp_path, capsys):
    p, _ = _external_until_factorial(tmp_path, capsys, fail=("factorial-002",))
    capsys.readouterr()
    assert main(["run", str(p), "--until", "factorial", "--retry-failed", "--no-progress"]) == 3
    assert "stage 'factorial': 1 run(s) pending" in capsys.readouterr().err
    assert not (tmp_path / "stages/factorial/done.json").exists()
    assert (tmp_path / "stages/ascent/done.json").is_file()

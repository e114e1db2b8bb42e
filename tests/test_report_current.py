"""The report, export and status show only what the current study.toml computed (stale stages),
list every problem the page shows in problems.json, and export one consistent snapshot."""

from __future__ import annotations

import json
import re
import shutil
import sqlite3

from bondcal.cli import main
from bondcal.report import build_report
from bondcal.study import Study


def _copy(finished_study, tmp_path):
    d = tmp_path / "study"
    shutil.copytree(finished_study, d)
    return d


def _section(html: str, sid: str) -> str:
    m = re.search(rf'<section id="{sid}".*?</section>', html, re.S)
    assert m, sid
    return m.group(0)


def test_stages_of_an_earlier_study_toml_are_not_reported_as_current(finished_study, tmp_path):
    d = _copy(finished_study, tmp_path)
    toml = d / "study.toml"
    toml.write_text(toml.read_text().replace("crushing_load_N = 58.668", "crushing_load_N = 70.0"))
    Study.from_toml(toml).run(until="screening")
    html = build_report(d).read_text(encoding="utf-8")
    problems = json.loads((d / "report" / "problems.json").read_text())
    stale = {p["stage"] for p in problems if p["kind"] == "stale"}
    assert {"ascent", "factorial", "surrogate", "inverse", "verification", "uncertainty"} <= stale
    assert "screening" not in stale and "targets" not in stale
    for sid in ("ascent", "factorial", "surrogate", "inverse", "calibrated"):
        sec = _section(html, sid)
        assert 'data-complete="false"' in sec, sid
    summary = _section(html, "summary")
    assert "calibration error" not in summary and "bond radius X5" not in summary
    assert not (d / "report" / "tables" / "table6_verification.csv").exists()


def test_a_stage_marked_not_done_is_not_reported(finished_study, tmp_path):
    d = _copy(finished_study, tmp_path)
    for st in ("uncertainty", "verification"):  # what an interrupted `run --from verification` leaves
        (d / "stages" / st / "done.json").unlink()
    html = build_report(d).read_text(encoding="utf-8")
    problems = json.loads((d / "report" / "problems.json").read_text())
    assert {p["stage"] for p in problems if p["kind"] == "stale"} == {"verification", "uncertainty"}
    assert "calibration error" not in _section(html, "summary")
    assert 'data-complete="true"' in _section(html, "factorial")


def test_a_lost_curve_of_the_calibrated_run_is_in_problems_json(finished_study, tmp_path, capsys):
    d = _copy(finished_study, tmp_path)
    key = json.loads((d / "stages" / "verification" / "best.json").read_text())["run_key"]
    (d / "curves" / f"{key}.npz").unlink()
    assert main(["report", str(d)]) == 0
    problems = json.loads((d / "report" / "problems.json").read_text())
    assert [p["kind"] for p in problems if p["path"] == f"curves/{key}.npz"] == ["missing"]
    err = capsys.readouterr().err
    assert f"curves/{key}.npz missing" in err and "not in the study yet" not in err


def test_a_failed_figure_and_a_failed_section_are_in_problems_json(finished_study, tmp_path, monkeypatch):
    import bondcal.report.build as b
    import bondcal.report.figures as F

    d = _copy(finished_study, tmp_path)

    def boom(*a, **k):
        raise RuntimeError("no ink")

    monkeypatch.setattr(F, "main_effects", boom)
    real = b.sections
    monkeypatch.setattr(b, "sections", lambda: [(sid, boom if sid == "runlog" else f) for sid, f in real()])
    build_report(d)
    failed = {p["path"] for p in json.loads((d / "report" / "problems.json").read_text()) if p["kind"] == "failed"}
    assert "report/report.html#runlog" in failed
    assert any(p.startswith("report/figures/main_effects") for p in failed)


def test_export_reads_one_snapshot_while_a_run_writes(finished_study, tmp_path, monkeypatch):
    import pandas as pd

    from bondcal.study.store import Store

    d = _copy(finished_study, tmp_path)
    key = pd.read_csv(d / "stages" / "factorial" / "results.csv")["run_key"].iloc[0]
    real = Store.all_runs

    def all_runs_then_a_write(self, *args, **kwargs):  # runs.csv is read in parts (chunk_rows)
        out = real(self, *args, **kwargs)
        with sqlite3.connect(d / "store.sqlite") as other:  # a running study commits meanwhile
            other.execute("UPDATE runs SET crushing_load_N = 1234.5 WHERE run_key = ?", (key,))
        return out

    monkeypatch.setattr(Store, "all_runs", all_runs_then_a_write)
    assert main(["export", str(d)]) == 0
    runs = pd.read_csv(d / "export" / "runs.csv").set_index("run_key")
    fac = pd.read_csv(d / "export" / "factorial_results.csv").set_index("run_key")
    assert fac.loc[key, "crushing_load_N"] == runs.loc[key, "crushing_load_N"] != 1234.5


def test_export_names_the_stage_tables_of_an_earlier_study_toml(finished_study, tmp_path, capsys):
    d = _copy(finished_study, tmp_path)
    toml = d / "study.toml"
    toml.write_text(toml.read_text().replace("crushing_load_N = 58.668", "crushing_load_N = 70.0"))
    Study.from_toml(toml).run(until="screening")
    capsys.readouterr()
    assert main(["export", str(d)]) == 0
    notes = [ln for ln in capsys.readouterr().err.splitlines() if "note:" in ln]
    assert any("factorial_results.csv" in ln and "stale" in ln for ln in notes)
    assert not any("screening_results.csv" in ln for ln in notes)


def test_a_decision_of_an_earlier_computation_of_the_stage_is_not_stated(finished_study, tmp_path):
    """The log keeps every run's decision events: one made before the stage last started (another
    study.toml, another value) was stated beside the current one."""
    from bondcal.study.results import StudyResults

    d = _copy(finished_study, tmp_path)
    log = d / "log.jsonl"
    lines = log.read_text().splitlines()
    old = {"event": "decision", "stage": "screening", "decision": "old_choice", "value": "from an earlier run"}
    new = {"event": "decision", "stage": "screening", "decision": "new_choice", "value": "from this run"}
    log.write_text("\n".join([json.dumps(old), *lines, json.dumps(new)]) + "\n")
    said = {it.get("decision") for it in StudyResults(d).decisions("screening")}
    assert "new_choice" in said and "old_choice" not in said

"""``bondcal export`` writes the calibrated set (calibrated_parameters.csv) beside the runs.

It wrote the runs and the stage tables only; a user who wanted the calibrated set had to build the
report and find report/tables/calibrated_parameters.csv.
"""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pytest

from bondcal.cli import main


@pytest.fixture
def study(finished_study, tmp_path):
    d = tmp_path / "study"
    shutil.copytree(finished_study, d)
    return d


def test_export_writes_the_calibrated_set_as_the_report_tables_it(study, capsys):
    assert main(["export", str(study)]) == 0
    out = capsys.readouterr()
    path = study / "export" / "calibrated_parameters.csv"
    assert str(path) in out.out.splitlines()
    got = pd.read_csv(path)
    best = json.loads((study / "stages" / "verification" / "best.json").read_text())["parameters"]
    assert sorted(got["key"]) == sorted(best)
    assert dict(zip(got["key"], got["value"])) == pytest.approx({k: float(v) for k, v in best.items()}, rel=1e-9)
    assert set(got["unit"]) <= {"N/m^3", "Pa", "m"}
    assert path.read_bytes() == (study / "report" / "tables" / "calibrated_parameters.csv").read_bytes()
    assert "note" not in out.err


def test_a_calibrated_set_of_an_earlier_study_toml_is_not_exported_and_the_note_says_why(study, capsys):
    """As the report shows no stage done for an earlier study.toml, the export writes no set for
    it (and drops the earlier export's): one note names the stage."""
    assert main(["export", str(study)]) == 0
    toml = study / "study.toml"
    toml.write_text(toml.read_text().replace("candidates = 3", "candidates = 2"))  # inverse, verification stale
    capsys.readouterr()
    assert main(["export", str(study)]) == 0
    notes = [ln for ln in capsys.readouterr().err.splitlines() if "calibrated_parameters.csv" in ln]
    assert len(notes) == 1 and "stages/verification/done.json" in notes[0] and "earlier study.toml" in notes[0]
    assert not (study / "export" / "calibrated_parameters.csv").exists()


def test_a_study_without_a_calibrated_set_exports_none_and_drops_an_earlier_one(study, capsys):
    assert main(["export", str(study)]) == 0
    path = study / "export" / "calibrated_parameters.csv"
    assert path.is_file()
    shutil.rmtree(study / "stages" / "verification")
    capsys.readouterr()
    assert main(["export", str(study)]) == 0
    assert not path.exists()  # the earlier export's set is no longer the study's
    assert (study / "export" / "runs.csv").is_file()


def test_a_hand_edited_best_json_is_a_note_and_the_runs_still_export(study, capsys):
    path = study / "stages" / "verification" / "best.json"
    best = json.loads(path.read_text())
    best["parameters"][sorted(best["parameters"])[0]] = "abc"
    path.write_text(json.dumps(best))
    assert main(["export", str(study)]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and "best.json: the calibrated set does not read" in err
    assert not (study / "export" / "calibrated_parameters.csv").exists()
    assert (study / "export" / "runs.csv").is_file()

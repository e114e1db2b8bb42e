"""The report and ``bondcal export`` against what a lab, an engine program or a full disk gives them:
text that a spreadsheet would run, an export that cannot be finished (docs/report.md)."""

from __future__ import annotations

import csv
import io
import json
import os
import re
import shutil
import sqlite3
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.report import SECTION_IDS, build_report
from bondcal.spreadsheet import csv_text

SRC = Path(__file__).resolve().parents[1] / "src"


def _copy(finished_study, tmp_path) -> Path:
    d = tmp_path / "study"
    shutil.copytree(finished_study, d)
    return d


def _bondcal_with_file_limit(args: list[str], max_bytes: int) -> subprocess.CompletedProcess:
    """``bondcal ARGS`` in a process that may write no file beyond ``max_bytes`` (a full disk:
    a write past it fails with EFBIG)."""
    code = ("import resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
            f"resource.setrlimit(resource.RLIMIT_FSIZE, ({max_bytes}, {max_bytes})); "
            "from bondcal.cli import main; sys.exit(main(sys.argv[1:]))")
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=300)


def test_an_export_that_cannot_be_written_leaves_the_earlier_files_whole(finished_study, tmp_path):
    d = _copy(finished_study, tmp_path)
    first = _bondcal_with_file_limit(["export", str(d)], 1 << 30)
    assert first.returncode == 0, first.stderr
    before = {p.name: p.read_bytes() for p in (d / "export").glob("*.csv")}
    size = len(before["runs.csv"])
    out = _bondcal_with_file_limit(["export", str(d)], size // 2)  # the disk fills halfway through runs.csv
    assert out.returncode == 2, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "export" in out.stderr
    assert {p.name: p.read_bytes() for p in (d / "export").glob("*.csv")} == before
    assert not [p for p in (d / "export").iterdir() if p.name not in before]  # no temporary file left


# ---------------------------------------------------------------------------------------------
# text a spreadsheet would run as a formula
# ---------------------------------------------------------------------------------------------
FORMULA = '=HYPERLINK("http://example.invalid/?"&A1,"click") -2+3 @SUM(A1)'


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _formula_free(rows: list[list[str]]) -> list[str]:
    """The cells of a CSV read back that a spreadsheet would run as a formula (OWASP's list of first
    characters), a plain number excepted."""
    return [c for row in rows for c in row if c[:1] in ("=", "+", "-", "@", "\t", "\r") and not _is_number(c)]


@given(st.lists(st.text(max_size=12), min_size=1, max_size=6),
       st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=6))
@settings(max_examples=200, deadline=None)
def test_every_text_cell_of_a_csv_is_kept_as_text_and_numbers_stay_numbers(texts, numbers):
    n = min(len(texts), len(numbers))
    frame = pd.DataFrame({"name": texts[:n], "value": numbers[:n]})
    rows = list(csv.reader(io.StringIO(csv_text(frame), newline="")))
    assert rows[0] == ["name", "value"] and len(rows) == n + 1 and not _formula_free(rows)
    for (name, value), text, number in zip(rows[1:], texts, numbers):
        risky = text[:1] in ("=", "+", "-", "@", "\t", "\r") and not _is_number(text)
        kept = text.replace("\r\n", "\n").replace("\r", "\n")  # a carriage return is a line break
        assert name == ("'" + kept if risky else kept)
        assert (value == "" and np.isnan(number)) or float(value) == number  # a number is written as one


def _fail_with_message(d: Path, message: str, row: int = 0) -> str:
    """Mark factorial run ``row`` failed with ``message`` (what a `command` program wrote on stderr)."""
    key = pd.read_csv(d / "stages" / "factorial" / "results.csv")["run_key"].iloc[row]
    with sqlite3.connect(d / "store.sqlite") as db:
        db.execute("UPDATE runs SET status = 'failed', message = ?, crushing_displacement_m = NULL, "
                   "crushing_load_N = NULL WHERE run_key = ?", (message, key))
    return key


CR_MESSAGE = "meshing 10 %\rmeshing 100 %\rfailed"  # a progress line in result.json


@pytest.fixture(scope="module")
def reported(finished_study, tmp_path_factory):
    """A copy of the finished study with two failed runs (a formula, a carriage return in the
    engine's message), exported and reported once under umask 022 for the tests below (a report
    takes about 10 s): (folder, the formula run's key, the CR run's key, the umask)."""
    d = _copy(finished_study, tmp_path_factory.mktemp("reported"))
    keys = _fail_with_message(d, FORMULA, 0), _fail_with_message(d, CR_MESSAGE, 1)
    umask = os.umask(0o022)
    os.umask(umask)
    assert main(["export", str(d)]) == 0
    build_report(d)
    return d, *keys, umask


def _exported_and_reported(d: Path) -> tuple[Path, Path]:
    return d / "export" / "runs.csv", d / "report" / "tables" / "failed_runs.csv"


def test_an_engine_message_is_text_in_the_exported_and_the_reported_csv(reported):
    d, key, _, _ = reported
    for path in _exported_and_reported(d):
        rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"), newline="")))
        assert not _formula_free(rows), path
        head = rows[0]
        row = next(r for r in rows if r[head.index("run_key")] == key)
        assert row[head.index("message")] == "'" + FORMULA  # the text itself, shown as text
        assert pd.read_csv(path)["wall_s"].dtype == float  # the numbers are still numbers


def test_a_carriage_return_in_an_engine_message_keeps_the_exported_row_whole(reported):
    d, _, key, _ = reported
    with sqlite3.connect(d / "store.sqlite") as db:
        stored = dict(db.execute("SELECT run_key, wall_s FROM runs").fetchall())
    for path in _exported_and_reported(d):
        table = pd.read_csv(path)
        assert table["run_key"].isin(stored).all(), path  # no row split in two
        assert np.allclose(table["wall_s"], table["run_key"].map(stored), equal_nan=True), path
        assert table.set_index("run_key").loc[key, "message"] == "meshing 10 %\nmeshing 100 %\nfailed"
    assert len(pd.read_csv(d / "export" / "runs.csv")) == len(stored)


def test_every_file_the_page_names_is_in_the_report_folder(reported):
    d = reported[0]
    page = (d / "report" / "report.html").read_text(encoding="utf-8")
    named = set(re.findall(r"<code>((?:tables|figures)/[^<]+\.(?:csv|png))</code>", page))
    assert "tables/factorial_results.csv" in named  # "All runs: tables/factorial_results.csv"
    assert [n for n in sorted(named) if not (d / "report" / n).is_file()] == []
    runs = pd.read_csv(d / "report" / "tables" / "factorial_results.csv")
    assert len(runs) == len(pd.read_csv(d / "stages" / "factorial" / "results.csv"))


def test_the_report_and_the_export_can_be_read_by_whoever_may_read_a_new_file(reported):
    d, _, _, umask = reported
    written = [d / "report" / "report.html", d / "report" / "problems.json",
               *(d / "report" / "tables").glob("*.csv"), *(d / "report" / "figures").iterdir(),
               *(d / "export").glob("*.csv")]
    assert any(p.name.startswith("table3_anova") for p in written)  # the ANOVA writes its own CSV
    assert {p.name: oct(stat.S_IMODE(p.stat().st_mode)) for p in written} == {
        p.name: oct(0o666 & ~umask) for p in written}  # as open(path, "w") makes a file


def test_a_hand_edited_best_json_does_not_stop_the_page(finished_study, tmp_path, capsys):
    d = _copy(finished_study, tmp_path)
    path = d / "stages" / "verification" / "best.json"
    best = json.loads(path.read_text())
    names = sorted(best["parameters"])
    assert len(names) >= 3
    for name, value in zip(names, ["abc", None, [1, 2]]):  # each raised outside any guard: no report
        best["parameters"][name] = value
    path.write_text(json.dumps(best))
    assert main(["report", str(d)]) == 0
    page = (d / "report" / "report.html").read_text(encoding="utf-8")
    assert '<section id="summary" data-complete="false">' in page
    assert all(f'<section id="{sid}"' in page for sid in SECTION_IDS)  # the rest renders
    failed = [p for p in json.loads((d / "report" / "problems.json").read_text()) if p["kind"] == "failed"]
    assert "report/report.html#summary" in {p["path"] for p in failed}
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize("edit", [{"n_curves": "many"}, {"detail": {"per_curve": "x"}}])
def test_a_stage_file_its_load_does_not_check_is_named_corrupt_and_the_rest_renders(finished_study, tmp_path,
                                                                                    capsys, edit):
    d = _copy(finished_study, tmp_path)
    path = d / "stages" / "targets" / "targets.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), **edit}))
    assert main(["report", str(d)]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and "stages/targets/ corrupt" in err
    probs = json.loads((d / "report" / "problems.json").read_text())
    assert {(p["path"], p["kind"]) for p in probs} >= {("stages/targets/", "corrupt")}
    page = (d / "report" / "report.html").read_text(encoding="utf-8")
    assert all(f'<section id="{sid}"' in page for sid in SECTION_IDS)


@pytest.mark.parametrize("value", ["inf", "-5", "abc", "", "0"])
def test_an_ok_run_without_a_positive_crushing_point_in_results_csv_is_rebuilt_from_the_store(finished_study, tmp_path,
                                                                                               value):
    """A hand-edited (or another tool's) ``results.csv`` with an ``ok`` run whose crushing load is not a
    positive number: the main effects were drawn with it (or without it) and nothing said so. The
    store holds every ``ok`` run's crushing point as a finite positive number: the table is rebuilt
    from it and the problem names the run, the column and the value."""
    from bondcal.study.results import StudyResults

    d = _copy(finished_study, tmp_path)
    path = d / "stages" / "factorial" / "results.csv"
    rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"), newline="")))
    head = rows[0]
    ok = [r for r in rows[1:] if r[head.index("status")] == "ok"]
    ok[2][head.index("crushing_load_N")] = value
    path.write_text("".join(",".join(r) + "\n" for r in rows), encoding="utf-8")
    res = StudyResults(d)
    runs = res.factorial().runs
    with sqlite3.connect(d / "store.sqlite") as db:
        stored = dict(db.execute("SELECT run_key, crushing_load_N FROM runs").fetchall())
    assert np.allclose(runs["crushing_load_N"], runs["run_key"].map(stored), equal_nan=True)
    [p] = [p for p in res.problems if p.path == "stages/factorial/results.csv"]
    run_id = ok[2][head.index("run_id")]
    assert p.kind == "rebuilt" and run_id in p.detail and "crushing_load_N" in p.detail

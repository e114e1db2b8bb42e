"""Stages as modules: each hashed on its own inputs, results loaded without refitting, the runner
knowing no stage (a new one fits without touching it), and the study and report layers apart."""

from __future__ import annotations

import ast
import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import bondcal
from bondcal.doe.anova import ScreeningResult
from bondcal.report import build_report
from bondcal.study import PIPELINE, Study
from bondcal.study.config import load
from bondcal.study.files import StageFolder
from bondcal.study.results import StudyResults
from bondcal.study.stage import ConfigView, Stage, StageContext

from paths import PAPER_TABLES
from study_helpers import write_study

SRC = Path(bondcal.__file__).parent


def _runs(d: Path) -> pd.DataFrame:
    con = sqlite3.connect(d / "store.sqlite")
    try:
        return pd.read_sql_query("SELECT run_key, status, attempts, finished FROM runs ORDER BY run_key", con)
    finally:
        con.close()


def _started(d: Path, since: int) -> list[str]:
    lines = (d / "log.jsonl").read_text().splitlines()[since:]
    return [e["stage"] for e in map(json.loads, lines) if e["event"] == "stage-start"]


@pytest.fixture(scope="module")
def done_study(finished_study) -> Path:
    """A whole study on the analytic engine, report included (copied by the tests that change it):
    the session's ``finished_study`` (conftest.py), which test_report_chromium.py opens too."""
    return finished_study


def _copy(done_study: Path, tmp_path: Path) -> Path:
    d = tmp_path / "study"
    shutil.copytree(done_study, d)
    return d


def test_changing_only_verification_reruns_only_verification_and_the_report(done_study, tmp_path):
    d = _copy(done_study, tmp_path)
    runs = _runs(d)
    model = (d / "stages/surrogate/model.json").read_bytes()
    n_log = len((d / "log.jsonl").read_text().splitlines())
    p = d / "study.toml"
    p.write_text(p.read_text() + "[verification]\ncandidates = 2\n")
    summary = Study.from_toml(p, report=build_report).run()
    assert summary["stages"] == {**{s.name: "skipped" for s in PIPELINE}, "verification": "done", "uncertainty": "done",
                                 "report": "done", "sequential": "not used"}
    assert _started(d, n_log) == ["verification", "uncertainty", "report"]
    assert len(pd.read_csv(d / "stages/verification/results.csv")) == 2
    assert (d / "stages/surrogate/model.json").read_bytes() == model  # not trained again
    pd.testing.assert_frame_equal(_runs(d), runs)  # nothing simulated again


LATER = {"surrogate", "inverse", "verification", "uncertainty", "report"}
CHANGES = {  # one config key changed -> the stages whose inputs it is, and the stages that need those
    ("verification", "candidates", "2"): {"verification", "uncertainty", "report"},
    ("inverse", "starts", "7"): {"inverse", "verification", "uncertainty", "report"},
    ("surrogate", "epochs", "61"): LATER,
    ("inverse", "weights", "[0.4, 0.6]"): {"ascent", "factorial"} | LATER,  # eq. 7 steers the ascent too
    ("factorial", "levels", "4"): {"ascent", "factorial"} | LATER,  # the ascent chooses that many steps
    ("study", "name", '"renamed"'): {"report"},
    ("executor", "workers", "1"): set(),  # the sequential stage reads it, but the paper method does not use it
    ("calibration", "tolerance", "0.02"): {"verification", "uncertainty", "report"},  # its rounds stop there
    ("sequential", "max_runs", "30"): {"report"},
}


def _set(text: str, section: str, key: str, value: str) -> str:
    """``text`` with ``[section] key = value`` (replaced where the template has the key)."""
    head = f"[{section}]\n"
    if head not in text:
        return text + head + f"{key} = {value}\n"
    start = text.index(head) + len(head)
    end = text.find("\n[", start)
    end = len(text) if end < 0 else end + 1
    body = [ln for ln in text[start:end].splitlines(keepends=True) if not ln.startswith(f"{key} =")]
    return text[:start] + f"{key} = {value}\n" + "".join(body) + text[end:]


@pytest.mark.parametrize("change", list(CHANGES), ids=lambda c: f"{c[0]}.{c[1]}")
def test_each_stage_hash_covers_only_its_own_inputs(tmp_path, change):
    p = write_study(tmp_path)
    before = Study.from_toml(p)._hashes()
    p.write_text(_set(p.read_text(), *change))
    after = Study.from_toml(p)._hashes()
    assert {s for s in before if before[s] != after[s]} == CHANGES[change]


def test_stage_results_are_loaded_not_refitted(done_study, tmp_path, monkeypatch):
    d = _copy(done_study, tmp_path)
    import bondcal.doe.anova

    def refit(*a, **k):
        raise AssertionError("the screening ANOVA was fitted again")

    monkeypatch.setattr(bondcal.doe.anova, "screening_anova", refit)
    html = build_report(d).read_text()  # Table 3 from the stage's anova.json
    assert html.count('<table class="anova">') == 2
    for r in ("crushing_displacement_m", "crushing_load_N"):  # the numbers the stage decided on
        table3 = (d / "report/tables" / f"table3_anova_{r}.csv").read_bytes()
        assert table3 == (d / "stages/screening" / f"anova_{r}.csv").read_bytes()
    res = StudyResults(d).screening()
    for fit in res.anova.values():  # the same ANOVA the stage wrote as text
        assert fit.to_text() in (d / "stages/screening/anova.txt").read_text()
    summary = Study.from_toml(d / "study.toml").run(from_="ascent", until="ascent")  # the steepest path: no refit
    assert summary["stages"]["ascent"] == "done"


def _paper_anova(y: np.ndarray):
    from bondcal.doe.anova import screening_anova
    from bondcal.doe.designs import plackett_burman_matrix

    coded = pd.DataFrame(plackett_burman_matrix(12), columns=[f"X{i}" for i in range(1, 6)] + [f"D{i}" for i in range(1, 7)])
    return screening_anova(coded, y, factors=[f"X{i}" for i in range(1, 6)], dummies=[f"D{i}" for i in range(1, 7)],
                           response_name="Y")


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(0.1, 100.0), min_size=12, max_size=12), st.booleans())
def test_anova_json_gives_back_the_same_result(y, exact):
    from bondcal.doe.designs import plackett_burman_matrix

    if exact:  # residual 0: infinite F values, written as text
        y = list(plackett_burman_matrix(12)[:, :5] @ np.array([1.0, -2.0, 0.5, 0.0, 3.0]) + 10.0)
    assume(np.ptp(y) > 1e-9 * max(y))  # a response equal in every run is refused (test_doe_anova)
    fit = _paper_anova(np.array(y))
    back = ScreeningResult.from_dict(json.loads(json.dumps(fit.to_dict())))
    assert back.to_text() == fit.to_text() and back.to_html() == fit.to_html()
    assert back.frame().to_csv() == fit.frame().to_csv()
    pd.testing.assert_frame_equal(back.table, fit.table)
    assert back.to_dict() == fit.to_dict()


def test_the_paper_anova_round_trips_through_its_pareto_chart(tmp_path):
    from bondcal.doe.plots import pareto_chart

    t2 = pd.read_csv(PAPER_TABLES / "table2_plackett_burman.csv")
    fits = [_paper_anova(t2[y].to_numpy(float)) for y in ("Y1", "Y2")]
    backs = [ScreeningResult.from_dict(json.loads(json.dumps(f.to_dict()))) for f in fits]
    pareto_chart(fits, tmp_path / "a.png")
    pareto_chart(backs, tmp_path / "b.png")
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()


def test_a_stage_reads_only_what_it_declares(tmp_path):
    config = load(write_study(tmp_path))
    view = ConfigView(config, ("screening.alpha", "factors"), "probe")
    assert view["screening"]["alpha"] == 0.05 and len(view.factors) == 5
    with pytest.raises(KeyError, match="runs"):
        view["screening"]["runs"]
    for read in (lambda: view["surrogate"], lambda: view.model, lambda: view.seed):
        with pytest.raises(KeyError, match="probe"):
            read()
    stage = Stage("probe", run=lambda ctx: None, load=lambda f: None, needs=("targets",), config=("factors",))
    ctx = StageContext(stage, view, StageFolder(tmp_path, "probe"), results=lambda s: s, campaign=None, events=None)
    assert ctx.result("targets") == "targets"
    with pytest.raises(KeyError, match="Stage.needs"):
        ctx.result("screening")
    with pytest.raises(KeyError, match="model"):  # simulating needs the simulation settings declared
        ctx.campaign([{}])


class _Sequential:
    """A stage of the kind issue 13 adds: batches proposed until a tolerance or a budget."""

    def __init__(self, tolerance: float, budget: int):
        self.tolerance, self.budget = tolerance, budget

    def run(self, ctx):
        c = ctx.config
        (lo, hi) = c.factors["bond.radius"]
        target = ctx.result("targets").values["crushing_load_N"]
        points: list[dict] = []
        while len(points) < self.budget:
            points += [{"bond.radius": lo + (hi - lo) * (len(points) + i + 0.5) / self.budget} for i in range(2)]
            runs = ctx.campaign(points)  # the earlier batches stay planned: their stored runs are reused
            err = (runs["crushing_load_N"] - target).abs() / target
            ctx.log("batch", n=len(points), best=float(err.min()))
            if err.min() < self.tolerance:
                break
        ctx.folder.write_csv("results.csv", runs)
        return _SequentialOutcome(runs)

    @staticmethod
    def load(folder):
        return _SequentialOutcome(folder.runs())


class _SequentialOutcome:
    def __init__(self, runs):
        self.runs = runs

    def summary(self):
        return {"runs": len(self.runs)}


def test_a_new_stage_fits_without_touching_the_runner(tmp_path):
    seq = _Sequential(tolerance=0.0, budget=6)  # never within tolerance: the budget stops it
    stage = Stage("sequential", run=seq.run, load=seq.load, needs=("targets",), config=("factors", "model", "engine"))
    pipeline = (PIPELINE[0], stage)
    p = write_study(tmp_path)
    assert Study.from_toml(p, pipeline=pipeline).run()["stages"] == {"targets": "done", "sequential": "done"}
    runs = _runs(tmp_path)
    assert len(runs) == 6 and (runs["attempts"] == 1).all()
    events = [json.loads(x) for x in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [e["n"] for e in events if e["event"] == "batch"] == [2, 4, 6]
    study = Study.from_toml(p, pipeline=pipeline)
    assert study.run()["stages"] == {"targets": "skipped", "sequential": "skipped"}
    assert study.status()["stages"]["sequential"] == {"done": True, "stale": False, "old": False, "runs": {"ok": 6}}
    with pytest.raises(ValueError, match="needs"):  # a stage must come after the stages it needs
        Study.from_toml(p, pipeline=(stage, PIPELINE[0]))


def test_a_study_folder_of_an_older_bondcal_runs_again_without_simulating(done_study, tmp_path, capsys):
    from bondcal.cli import main

    d = _copy(done_study, tmp_path)
    (d / "stages/screening/anova.json").unlink()
    for done in (d / "stages").glob("*/done.json"):  # the stage records of an older version
        rec = json.loads(done.read_text())
        done.write_text(json.dumps({**rec, "inputs_hash": "0123456789abcdef", "format": 1}))
    runs = _runs(d)
    assert main(["status", str(d)]) == 0
    assert capsys.readouterr().out.count(" old ") == len(PIPELINE) - 1  # the sequential stage is not used
    rc = main(["run", str(d / "study.toml"), "--no-progress"])
    reach = json.loads((d / "stages/uncertainty/uncertainty.json").read_text())
    assert rc == (0 if reach["within_tolerance"] else 4)  # 4: the calibrated set misses the tolerance
    out = capsys.readouterr().out
    assert "ran targets, screening, ascent, factorial, surrogate, inverse, verification, uncertainty, report" in out
    pd.testing.assert_frame_equal(_runs(d), runs)
    assert (d / "stages/screening/anova.json").is_file()


def test_without_a_report_builder_the_report_stage_does_not_run(done_study, tmp_path):
    d = _copy(done_study, tmp_path)
    done = (d / "stages/report/done.json").read_bytes()
    assert Study.from_toml(d / "study.toml").run(from_="report")["stages"]["report"] == "not run"
    assert (d / "stages/report/done.json").read_bytes() == done  # its last record stands
    (d / "stages/report/done.json").unlink()
    assert Study.from_toml(d / "study.toml").run()["stages"]["report"] == "not run"
    assert not (d / "stages/report/done.json").is_file()


def _imports(path: Path) -> set[str]:
    pkg = ".".join(path.relative_to(SRC.parent).with_suffix("").parts)
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = pkg.split(".")[: len(pkg.split(".")) - node.level] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out |= {mod} | {f"{mod}.{a.name}" for a in node.names}
    return out


def test_the_report_reads_the_study_only_through_its_results_interface():
    for path in (SRC / "report").rglob("*.py"):
        study = {m for m in _imports(path) if m.startswith("bondcal.study")}
        assert study <= {"bondcal.study.results", "bondcal.study.results.StudyResults",
                         "bondcal.study.results.Problem"}, (path, study)
    for path in (SRC / "study").rglob("*.py"):
        assert not {m for m in _imports(path) if m.startswith("bondcal.report")}, path

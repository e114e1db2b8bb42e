"""The test-design advisor (issue 20): the linear-Gaussian update against closed forms, the lines
for a factor no test moves and for a ridge, and ``bondcal advise`` on a finished analytic study."""

from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.engines.analytic import _EXPONENTS
from bondcal.inference.advisor import (
    MIN_REDUCTION,
    advise,
    jacobian,
    step_points,
    updated_covariance,
    width_ratio,
)
from bondcal.inference.loggp import Box
from bondcal.inference.posterior import PINNED_WIDTH, identifiability, summarise

from study_helpers import write_study

SEQUENTIAL = '[calibration]\nmethod = "sequential"\n[sequential]\nbatch_size = 2\n'
BOX = Box({"bond.radius": (0.16e-3, 0.24e-3), "bond.critical_normal_stress": (4e5, 6e5)})


# ------------------------------------------------------------------------------ the math ------
@settings(max_examples=60, deadline=None)
@given(s1=st.floats(0.02, 0.3), s2=st.floats(0.02, 0.3), rho=st.floats(-0.9, 0.9), a=st.floats(-5, 5),
       b=st.floats(-5, 5), r=st.floats(0.005, 0.2))
def test_update_is_the_information_form_of_two_factors_and_one_response(s1, s2, rho, a, b, r):
    # (S^-1 + J^T J / r^2)^-1 written out for 2 x 2 by hand
    c = rho * s1 * s2
    det = s1**2 * s2**2 - c**2
    p11, p12, p22 = s2**2 / det + a * a / r**2, -c / det + a * b / r**2, s1**2 / det + b * b / r**2
    detp = p11 * p22 - p12**2
    expected = np.array([[p22, -p12], [-p12, p11]]) / detp
    S = np.array([[s1**2, c], [c, s2**2]])
    got = updated_covariance(S, np.array([[a, b]]), np.array([r]))
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(width_ratio(S, got), np.sqrt(np.diag(expected) / np.diag(S)), rtol=1e-6)


def test_one_sensitive_factor_shrinks_by_the_scalar_formula_and_the_other_not_at_all():
    # S diagonal, the response sees factor 1 only: s1'^2 = 1 / (1 / s1^2 + a^2 / r^2); s2 unchanged
    s1, s2, a, r = 0.2, 0.1, 1.0, 0.1
    ratio = width_ratio(np.diag([s1**2, s2**2]), updated_covariance(np.diag([s1**2, s2**2]), [[a, 0.0]], [r]))
    assert ratio[0] == pytest.approx(1 / math.sqrt(1 + a**2 * s1**2 / r**2))  # 1 / sqrt(5)
    assert ratio[1] == pytest.approx(1.0)


@given(u=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=6), h=st.floats(0.01, 0.5))
def test_step_points_stay_in_the_box_and_step_one_factor_each(u, h):
    pts, steps = step_points(u, h)
    assert pts.shape == (len(u) + 1, len(u)) and np.all((pts >= 0) & (pts <= 1))
    np.testing.assert_allclose(pts[1:] - pts[0], np.diag(steps))
    assert np.all(np.abs(steps) == h)


def test_the_jacobian_of_a_power_law_is_its_exponents():
    b = np.array([[0.3, -0.2, 1.1], [0.7, 0.05, 2.0]])  # ln Y = c + b u: exact under forward differences
    pts, steps = step_points([0.2, 0.9, 0.5], 0.2)
    Y = np.exp(np.log([2e-4, 50.0]) + pts @ b.T)
    np.testing.assert_allclose(jacobian(Y, steps), b, rtol=1e-9)


def _posterior(chain: np.ndarray):
    return summarise(BOX, chain, names=["y1", "y2"])


def _grid_posterior():
    """Factor 1 narrow, factor 2 spread over the box, exactly uncorrelated (a full grid of samples)."""
    u1, u2 = np.meshgrid(np.linspace(0.42, 0.58, 40), np.linspace(0.0, 1.0, 40))
    return _posterior(np.column_stack([u1.ravel(), u2.ravel()]))


def test_a_candidate_blind_to_a_factor_gives_it_no_reduction_and_says_no_test_moves_it():
    post = _grid_posterior()
    assert post.status["bond.critical_normal_stress"] == "not identified"
    adv = advise(post, {"blind": np.array([[0.5, 0.0], [0.8, 0.0]])}, {"y1": 0.05, "y2": 0.05},
                 responses=["y1", "y2"])
    x3 = adv.factors[1]
    assert x3["reduction"] == pytest.approx(0.0, abs=1e-9) and x3["sensitivity"] == 0.0
    assert "no compression test in the list moves it" in x3["reason"]
    assert any(line.startswith("X3:") and "moves it" in line for line in adv.lines)


def test_a_ridge_is_said_and_the_candidate_that_crosses_it_wins():
    rng = np.random.default_rng(1)
    u1 = rng.uniform(0.05, 0.95, 4000)
    chain = np.column_stack([u1, np.clip(1.0 - u1 + rng.normal(0, 0.01, u1.size), 0, 1)])  # u1 + u2 fixed
    post = _posterior(chain)
    noise = {"y1": 0.05}
    along = advise(post, {"same": np.array([[3.0, 3.0]])}, noise, responses=["y1"])
    for row in along.factors:  # sensitive, yet the test sees only u1 + u2, which the posterior fixes already
        assert row["sensitivity"] >= 1 and row["reduction"] < MIN_REDUCTION
        assert "ridge" in row["reason"] and "X5" in row["reason"] and "X3" in row["reason"]
    both = advise(post, {"same": np.array([[3.0, 3.0]]), "across": np.array([[3.0, -3.0]])}, noise, responses=["y1"])
    for row in both.factors:
        assert row["best"] == "across" and row["reduction"] > 0.5 and not row["reason"]
        assert row["pinned_after"] == (row["width_after"] <= PINNED_WIDTH)


@given(st.floats(0.0, 1.0))
def test_pinned_means_at_most_half_the_box(w):
    s = identifiability(w)
    assert (s == "pinned down") == (w <= 0.5)
    assert (s == "not identified") == (w >= 0.75)


# ------------------------------------------------------------------------------ the study ------
@pytest.fixture(scope="module")
def advised(tmp_path_factory):
    """A sequential analytic study up to its posterior, then `bondcal advise` (text, then --json)."""
    import io
    from contextlib import redirect_stdout

    d = tmp_path_factory.mktemp("adv") / "study"
    write_study(d, extra=SEQUENTIAL)
    assert main(["run", str(d), "--no-progress", "--until", "uncertainty"]) == 0
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(["advise", str(d)])
    return d, rc, buf.getvalue()


def _runs(d: Path) -> list[tuple[str, str]]:
    con = sqlite3.connect(d / "store.sqlite")
    try:
        return con.execute("SELECT p.run_id, r.status FROM plan p JOIN runs r USING (run_key) "
                           "WHERE p.stage LIKE 'advise@%' ORDER BY p.run_id").fetchall()
    finally:
        con.close()


def test_advise_prints_each_factor_and_writes_the_files(advised):
    d, rc, out = advised
    assert rc == 0
    post = json.loads((d / "stages/uncertainty/posterior.json").read_text())
    doc = json.loads((d / "advice/advice.json").read_text())
    csv = pd.read_csv(d / "advice/advice.csv")
    assert [r["factor"] for r in doc["factors"]] == post["factors"] == csv["factor"].tolist()
    for r in doc["factors"]:  # the posterior's width and status, printed on the factor's line
        assert r["width_fraction"] == pytest.approx(post["width_fraction"][r["factor"]])
        assert r["status"] == post["status"][r["factor"]]
        line = next(ln for ln in out.splitlines() if f"({r['factor']})" in ln)
        assert f"{r['width_fraction']:.2f}" in line and r["status"] in line and r["best"] in line
        assert r["width_after"] <= r["width_fraction"] + 1e-12
    # the analytic engine honours neither the shape nor the speed: those defaults are dropped, said
    assert {x["name"] for x in doc["dropped"]} == {"ellipsoid", "faster"}
    assert "dropped ellipsoid" in out and "dropped faster" in out
    # one run at the median and one step per factor for each candidate, stored and ok
    n = len(post["factors"]) + 1
    assert len(_runs(d)) == n * len(doc["candidates"]) and {s for _, s in _runs(d)} == {"ok"}


def test_the_jacobian_is_the_analytic_engines_exponents(advised):
    d, _, _ = advised
    doc = json.loads((d / "advice/advice.json").read_text())
    box = json.loads((d / "stages/uncertainty/posterior.json").read_text())["box"]
    j = list(doc["median"]).index("bond.critical_normal_stress")  # no interaction term: exactly linear in ln
    lo, hi = box["bounds"]["bond.critical_normal_stress"]
    for c in doc["candidates"]:
        got = [row[j] for row in c["jacobian"]]
        assert got == pytest.approx([b[2] * math.log(hi / lo) for b in _EXPONENTS.values()], rel=1e-6)


def test_other_sizes_tell_the_analytic_engine_nothing_more_than_the_same_test(advised):
    # the granule diameter scales the analytic responses by a constant: every candidate has the same
    # sensitivities, so none beats the study's test repeated, and the advisor says so
    d, _, out = advised
    doc = json.loads((d / "advice/advice.json").read_text())
    ratios = np.array([c["width_ratio"] for c in doc["candidates"]])
    np.testing.assert_allclose(ratios, ratios[:1].repeat(len(ratios), 0), atol=1e-6)
    assert "No candidate shrinks an interval" in out and all(r["best"] == "repeat" for r in doc["factors"])


def test_advise_again_simulates_nothing_and_says_the_same(advised, capsys):
    d, _, _ = advised
    before = (d / "advice/advice.json").read_text()
    runs = _runs(d)
    assert main(["advise", str(d), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(before)
    assert _runs(d) == runs


def test_the_report_tables_the_advice_and_marks_it_stale_after_another_posterior(advised, tmp_path):
    import shutil

    from bondcal.report.context import ReportContext
    from bondcal.report.html import Section
    from bondcal.report.sections.uncertainty import _advice
    from bondcal.study.results import StudyResults

    d, _, _ = advised
    sec = Section("uncertainty", "t", "")
    _advice(ReportContext(StudyResults(d)), sec)
    html = "".join(sec.blocks)
    assert "test_design_advice" in html and "repeat" in html
    frame = pd.read_csv(d / "report/tables/test_design_advice.csv")
    assert frame["factor"].tolist() == [r["factor"] for r in json.loads((d / "advice/advice.json").read_text())["factors"]]
    e = tmp_path / "copy"
    shutil.copytree(d, e)
    p = e / "stages/uncertainty/posterior.json"
    p.write_text(p.read_text().replace('"version": 1', '"version":1'))  # another posterior file
    sec = Section("uncertainty", "t", "")
    _advice(ReportContext(StudyResults(e)), sec)
    assert "earlier posterior" in "".join(sec.blocks)


def test_a_study_without_a_posterior_exits_2_with_one_line(tmp_path, capsys):
    d = tmp_path / "s"
    write_study(d, extra=SEQUENTIAL)
    assert main(["run", str(d), "--no-progress", "--until", "targets"]) == 0
    capsys.readouterr()
    assert main(["advise", str(d)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no posterior" in err and "uncertainty stage has not run" in err
    assert not (d / "advice").exists()


def test_an_unknown_key_in_a_candidates_model_exits_2_naming_it(tmp_path, capsys):
    d = tmp_path / "s"
    write_study(d, extra=SEQUENTIAL + '[[advise.candidate]]\nname = "small"\n[advise.candidate.model]\n'
                                      '"granule.diamter" = 3e-3\n')
    for argv in (["advise", str(d)], ["run", str(d), "--no-progress"]):  # refused up front by both
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "granule.diamter" in err and "'small'" in err
        assert "granule.diameter" in err  # the nearest valid key
    assert not (d / "store.sqlite").exists()


def test_given_candidates_replace_the_defaults_and_leave_the_stages_done(advised, tmp_path, capsys):
    import shutil

    from bondcal.study import Study

    e = tmp_path / "copy"
    shutil.copytree(advised[0], e)
    with (e / "study.toml").open("a") as fh:
        fh.write('[advise]\nstep = 0.1\n[[advise.candidate]]\nname = "small"\n[advise.candidate.model]\n'
                 '"granule.diameter" = 3e-3\n')
    # [advise] is read by no stage: the study's stages stay done, its numbers as they were
    assert Study.from_toml(e).status()["stages"]["uncertainty"]["done"]
    assert main(["advise", str(e), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [c["name"] for c in doc["candidates"]] == ["small"] and doc["step"] == 0.1 and not doc["dropped"]
    assert doc["models"]["small"] == {"granule.diameter": 3e-3}


@pytest.mark.parametrize("diameter,builtin,match", [
    (1e-9, False, "not larger than the granule's largest sphere"),  # a size in mm given as m, say
    (1e9, True, "fraction spheres, above the limit"),  # the built-in engine could not afford it
])
def test_a_candidate_granule_no_run_can_make_exits_2_up_front(tmp_path, capsys, diameter, builtin, match):
    d = tmp_path / "s"
    p = write_study(d, extra=SEQUENTIAL + f'[[advise.candidate]]\nname = "odd"\n[advise.candidate.model]\n'
                                          f'"granule.diameter" = {diameter!r}\n')
    if builtin:
        p.write_text(p.read_text().replace('name = "analytic"', 'name = "builtin"'))
    for argv in (["advise", str(d)], ["run", str(d), "--no-progress"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "'odd'" in err and "granule.diameter" in err
        assert match in err
    assert not (d / "store.sqlite").exists()


def test_advise_on_an_engine_whose_runs_are_checked_for_unit_slips(tmp_path, monkeypatch, capsys):
    """The command engine's runs are checked against the study's target (bondcal.study.magnitudes);
    a candidate test is another test, whose 'advise@NAME' label was read as a test series the study
    lacks: advise stopped in one line instead of advising."""
    from bondcal.engines.analytic import AnalyticEngine

    monkeypatch.setattr(AnalyticEngine, "CHECK_MAGNITUDES", True, raising=False)
    d = tmp_path / "study"
    write_study(d, extra=SEQUENTIAL)
    assert main(["run", str(d), "--no-progress", "--until", "uncertainty"]) == 0
    capsys.readouterr()
    assert main(["advise", str(d), "--json"]) == 0, capsys.readouterr().err
    assert _runs(d) and all(status == "ok" for _, status in _runs(d))


def test_sensitivity_of_every_stored_run_leaves_out_the_candidates_of_another_granule(advised):
    """After `bondcal advise`, `bondcal sensitivity DIR` read the candidates' runs on granules of
    other sizes as the study's: the table over a mixture of sizes (R2 1.00 fell to 0.36, and factors
    that move the crushing point were said not to). The study's own model's runs (its stages and
    the 'repeat' candidate) make it now; the others are counted as left out."""
    from bondcal.study.sensitivity import study_sensitivity

    d, _, _ = advised
    con = sqlite3.connect(d / "store.sqlite")
    try:
        labels = dict(con.execute("SELECT stage, count(*) FROM plan GROUP BY stage").fetchall())
    finally:
        con.close()
    other = {lab: n for lab, n in labels.items() if lab.startswith("advise@") and lab != "advise@repeat"}
    assert other  # the analytic study's other sizes: smaller, larger
    own = [lab for lab in labels if lab not in other]
    everything = study_sensitivity(d)
    expected = study_sensitivity(d, stages=own)
    assert everything.runs == expected.runs
    from bondcal.study.sensitivity import OTHER_MODEL

    assert everything.skipped[OTHER_MODEL] == sum(other.values())
    pd.testing.assert_frame_equal(everything.table.to_csv_frame(), expected.table.to_csv_frame())


def test_the_reports_sensitivity_table_is_the_studys_own_after_advise(advised):
    """After `bondcal advise` the report had no sensitivity table of the study: each advise
    candidate's runs were tabled as a test series ("No sensitivity table of series repeat: 6 runs
    are too few ..."). A study without series keeps one table, over its own model's runs."""
    from bondcal.report.context import ReportContext
    from bondcal.report.html import Section
    from bondcal.report.sections.sensitivity import add_tables
    from bondcal.study.results import StudyResults

    d, _, _ = advised
    results = StudyResults(d)
    tables = results.sensitivity()
    assert [series for series, _ in tables] == [None]
    con = sqlite3.connect(d / "store.sqlite")
    try:  # the study's own model: its stages and the candidate that repeats its test
        own = {k for (k,) in con.execute("SELECT DISTINCT run_key FROM plan WHERE stage NOT LIKE 'advise@%' "
                                         "OR stage = 'advise@repeat'")}
    finally:
        con.close()
    assert tables[0][1].runs == len(own)
    sec = Section("uncertainty", "t", "")
    add_tables(ReportContext(results), sec)
    html = "".join(sec.blocks)
    assert "of series" not in html and f"({len(own)} runs)" in html


# ------------------------------------------------------------------------------ test series ------
def _series_config(tmp_path: Path, diameters_m: dict, base_m: float, extra: str = ""):
    """A study of test series of the given granules (analytic engine; no run), its [model] granule
    ``base_m`` (measured by none of them); the config as loaded."""
    from bondcal.experiment.synthetic import synthetic_curve, write_bluehill2
    from bondcal.study.config import load

    rng = np.random.default_rng(0)
    tables = ""
    for name, dm in diameters_m.items():
        (tmp_path / name).mkdir(parents=True, exist_ok=True)
        write_bluehill2(tmp_path / name / "a.csv", synthetic_curve(rng, 0.3e-3, 40.0), specimen="1")
        tables += (f'[[target.series]]\nname = "{name}"\ncurves = ["{name}/*.csv"]\n[target.series.model]\n'
                   f'"granule.diameter" = {dm!r}\n')
    p = write_study(tmp_path, extra=SEQUENTIAL + extra)
    text = p.read_text().replace("crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668\n", tables)
    p.write_text(text.replace("[target]\n", f'[model]\n"granule.diameter" = {base_m!r}\n[target]\n', 1))
    return load(p)


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(1.5e-3, 4.5e-3), min_size=1, max_size=3, unique=True), st.floats(5e-3, 6e-3))
def test_a_series_studys_default_candidates_are_its_series_and_the_classes_beyond_them(tmp_path_factory, sizes, base):
    """With test series the tests the study has are its series: the default candidates were
    built from [model]'s granule, which no series measured ('repeat', "the study's test again",
    was a 5-6 mm granule beside 2-3 mm classes; 'smaller' and 'larger' 0.75 and 1.25 times it)."""
    from bondcal.study.advise import default_candidates

    REPEAT = "repeat"
    names = {f"c{i}": d for i, d in enumerate(sizes)}
    config = _series_config(tmp_path_factory.mktemp("adv-series"), names, base)
    cands = {c.name: c for c in default_candidates(config)[0]}
    d_of = {n: c.config.model["granule.diameter"] for n, c in cands.items()}
    for name, dm in names.items():  # each series again, on its own model
        assert d_of[f"{REPEAT}-{name}"] == pytest.approx(dm)
        assert f"'{name}'" in cands[f"{REPEAT}-{name}"].description
    assert REPEAT not in cands and base not in d_of.values()
    assert d_of["smaller"] == pytest.approx(0.75 * min(sizes)) and d_of["larger"] == pytest.approx(1.25 * max(sizes))


def test_a_given_candidate_that_is_a_measured_series_is_said_to_be_a_repeat(tmp_path):
    """A candidate of a granule the study already measures (a series of the same model) is a repeat:
    it was described as a new test, and the 'no candidate beats the repeat' line ignored it."""
    from bondcal.study.advise import candidates

    extra = ('[[advise.candidate]]\nname = "again"\nmodel = { "granule.diameter" = 2.8e-3 }\n'
             '[[advise.candidate]]\nname = "new"\nmodel = { "granule.diameter" = 4.5e-3 }\n')
    config = _series_config(tmp_path, {"a": 2.25e-3, "b": 2.8e-3}, 5e-3, extra)
    given = {c.name: c.description for c in candidates(config)[0]}
    assert "the series 'b'" in given["again"] and "repeat" in given["again"]
    assert "repeat" not in given["new"]


def test_the_repeat_line_compares_with_the_best_of_several_repeats():
    """No candidate beats the study's tests repeated: with series there is one repeat per series,
    and the line is said against the best of them (it looked for one named 'repeat')."""
    post = _grid_posterior()
    noise = {"y1": 0.05, "y2": 0.05}
    jac = {"repeat-a": np.array([[0.5, 0.0], [0.8, 0.0]]), "repeat-b": np.array([[0.0, 0.6], [0.0, 0.2]]),
           "other": np.array([[0.5, 0.0], [0.8, 0.0]])}
    adv = advise(post, jac, noise, responses=["y1", "y2"], baselines=["repeat-a", "repeat-b"])
    assert any("'repeat-a', 'repeat-b'" in line for line in adv.lines)
    # a candidate that beats both repeats on a factor silences the line
    jac["other"] = np.array([[3.0, 0.0], [0.0, 3.0]])
    adv = advise(post, jac, noise, responses=["y1", "y2"], baselines=["repeat-a", "repeat-b"])
    assert not any(line.startswith("No candidate shrinks") for line in adv.lines)


def test_advise_says_an_old_work_root_once_not_once_a_candidate(tmp_path, monkeypatch, capsys):
    """A moved study whose [engine] work_root is an absolute path in its first folder: `bondcal
    advise` made one campaign per candidate test and each said the work_root line again (four
    copies); now advise says it once. (The analytic engine has no work_root: the study's config is
    shown one, as written in the first folder, to the real warning.)"""
    from types import SimpleNamespace

    import bondcal.study.campaign as C

    d = tmp_path / "study"
    write_study(d, extra=SEQUENTIAL)
    assert main(["run", str(d), "--no-progress", "--until", "uncertainty"]) == 0
    old = d.resolve()
    moved = tmp_path / "moved"
    d.rename(moved)
    real = C.warn_old_work_root

    def with_work_root(config, first_folder, events):
        shown = SimpleNamespace(engine_options={"work_root": str(old / "runs")}, dir=config.dir, path=config.path)
        real(shown, first_folder, events)

    monkeypatch.setattr(C, "warn_old_work_root", with_work_root)
    capsys.readouterr()
    assert main(["advise", str(moved), "--json"]) == 0
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "work_root" in ln]
    assert len(lines) == 1 and str(old) in lines[0], lines
    assert len(_runs(moved)) > len(lines)  # several candidates' runs were simulated

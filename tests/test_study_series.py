"""Several test series in one study (``[[target.series]]``, docs/series.md), as a user runs them:
through the CLI, on the analytic (closed-form) engine.

Two series of synthetic tester curves, the paper's 3.98 mm granule and a 3 mm one, made from one
parameter set: one parameter set is fitted to both, every design point runs once per series
(stored as ``sequential@<series>``), an interrupted study resumes without simulating anything
twice, the external engine gets each series' runs exported, and the study without series hashes
as before.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
import sqlite3
from contextlib import redirect_stdout
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.columns import RESPONSE_NAMES, series_column
from bondcal.core.model import Model
from bondcal.engines.analytic import AnalyticEngine
from bondcal.experiment import compute_targets, read_curves
from bondcal.experiment.synthetic import synthetic_curve, write_bluehill2

from study_helpers import write_study

#: The parameter set the curves are made from (inside the [factors] box of study_helpers).
TRUTH = {"bond.normal_stiffness_per_area": 8.5e9, "bond.shear_stiffness_per_area": 1.5e10,
         "bond.critical_normal_stress": 5e5, "bond.critical_shear_stress": 1.0e6, "bond.radius": 0.2e-3}
DIAMETERS_M = {"big": 3.98e-3, "small": 3.0e-3}
SERIES = ('[[target.series]]\nname = "big"\ncurves = ["big/*.csv"]\n'
          '[[target.series]]\nname = "small"\ncurves = ["small/*.csv"]\n[target.series.model]\n'
          '"granule.diameter" = 3.0e-3\n')
SEQUENTIAL = '[calibration]\nmethod = "sequential"\n[sequential]\nbatch_size = 2\nn_init = 6\nmax_runs = 24\n'


def _series_study(d: Path, engine: str = "analytic") -> Path:
    """A study of two series, four synthetic curves each (their crushing points 2 % apart)."""
    rng = np.random.default_rng(0)
    for name, diameter in DIAMETERS_M.items():
        y1, y2 = AnalyticEngine().responses({**TRUTH, "granule.diameter": diameter})
        (d / name).mkdir(parents=True, exist_ok=True)
        for i in range(4):
            f = 1 + 0.02 * (i - 1.5)
            write_bluehill2(d / name / f"s{i}.csv", synthetic_curve(rng, round(y1 * f / 1e-6) * 1e-6, y2 * f),
                            specimen=str(i + 1))
    p = write_study(d, extra=SEQUENTIAL)
    text = p.read_text().replace("crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668\n", SERIES)
    p.write_text(text.replace('name = "analytic"', f'name = "{engine}"'))
    return p


def _plan(d: Path) -> list[tuple[str, str, str]]:
    """(stage label, run id, point JSON) of every plan row, in order."""
    con = sqlite3.connect(d / "store.sqlite")
    try:
        return con.execute("SELECT p.stage, p.run_id, r.point FROM plan p JOIN runs r USING (run_key) "
                           "ORDER BY p.stage, p.run").fetchall()
    finally:
        con.close()


@pytest.fixture(scope="module")
def done(tmp_path_factory) -> tuple[Path, int, str]:
    """The two-series study run to the end (report included) through the CLI."""
    d = tmp_path_factory.mktemp("series") / "study"
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(["run", str(_series_study(d)), "--no-progress"])
    return d, rc, buf.getvalue()


def test_the_calibrated_point_fits_both_series(done):
    d, rc, out = done
    assert rc == 0, out
    best = json.loads((d / "stages/sequential/best.json").read_text())
    assert best["rel_error_weighted"] <= 0.01
    errors = []
    for name, diameter in DIAMETERS_M.items():  # simulated again here, measured again from the files
        y = AnalyticEngine().responses({**best["parameters"], "granule.diameter": diameter})
        t = compute_targets(read_curves(sorted((d / name).glob("*.csv"))))
        errors += [abs(y[0] - t.displacement_m) / t.displacement_m, abs(y[1] - t.load_N) / t.load_N]
    assert np.mean(errors) <= 0.01 + 1e-9 and max(errors) <= 0.04  # eq. 7, equal weights
    assert "-> small: crushing displacement" in out and "-> big: crushing displacement" in out


def test_every_point_runs_once_on_each_series_model(done):
    d, _, _ = done
    plan = _plan(d)
    by = {s: [(rid, pt) for st_, rid, pt in plan if st_ == s] for s in {p[0] for p in plan}}
    assert set(by) == {"sequential@big", "sequential@small"}  # no run stored under the bare stage
    big, small = by["sequential@big"], by["sequential@small"]
    assert [pt for _, pt in big] == [pt for _, pt in small] and big[0][0] == "sequential@big-001"
    runs = pd.read_csv(d / "stages/sequential/results.csv")
    assert len(runs) == len(big) and (runs["big:run_key"] != runs["small:run_key"]).all()
    # the 3 mm granule crushes earlier and at a lower load than the 3.98 mm one, point by point
    for r in RESPONSE_NAMES:
        assert (runs[series_column("small", r)] < runs[series_column("big", r)]).all()


def test_each_series_has_its_own_targets_and_the_report_shows_them(done):
    d, _, _ = done
    doc = json.loads((d / "stages/targets/targets.json").read_text())
    per = pd.read_csv(d / "stages/targets/per_curve.csv")
    assert doc["source"] == "series" and per["series"].value_counts().to_dict() == {"big": 4, "small": 4}
    for name in DIAMETERS_M:
        t = compute_targets(read_curves(sorted((d / name).glob("*.csv"))))
        assert doc[series_column(name, "crushing_load_N")] == pytest.approx(t.load_N, rel=1e-12)
        assert doc["series"][name]["crushing_displacement_m"] == pytest.approx(t.displacement_m, rel=1e-12)
    shown = pd.read_csv(d / "report/tables/targets.csv")
    assert shown["series"].tolist() == ["big", "small"]
    assert 'data-complete="false"' not in (d / "report/report.html").read_text()


def test_the_posterior_uses_every_series_column(done):
    d, _, _ = done
    post = json.loads((d / "stages/uncertainty/posterior.json").read_text())
    cols = [series_column(s, r) for s in DIAMETERS_M for r in RESPONSE_NAMES]
    assert list(post["targets"]) == cols
    for s in DIAMETERS_M:  # each column's spread is its own series' repeats (standard error of the mean)
        t = compute_targets(read_curves(sorted((d / s).glob("*.csv"))))
        sem = t.std_load_N / np.sqrt(t.n) / t.load_N
        assert post["diagnostics"]["obs_rel_sd"][series_column(s, "crushing_load_N")] == pytest.approx(sem, rel=1e-6)


def test_status_counts_the_runs_of_every_series(done, capsys):
    d, _, _ = done
    n = len(_plan(d))
    capsys.readouterr()
    assert main(["status", str(d)]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("sequential"))
    assert row.split()[2] == str(n)


def test_an_interrupted_series_study_resumes_without_simulating_again(done, tmp_path, monkeypatch):
    d0, _, _ = done
    from bondcal.study.campaign import Campaigns

    calls = {"n": 0}
    real = Campaigns.__call__

    def interrupted(self, stage, points, series=None):
        calls["n"] += 1
        if calls["n"] == 4:  # the start on both series stored; Ctrl-C in the first proposal on 'big'
            real(self, stage, points[:-1], series=series)
            raise KeyboardInterrupt
        return real(self, stage, points, series=series)

    d = tmp_path / "study"
    p = _series_study(d)
    monkeypatch.setattr(Campaigns, "__call__", interrupted)
    assert main(["run", str(p), "--no-progress", "--until", "sequential"]) == 130
    monkeypatch.setattr(Campaigns, "__call__", real)
    assert main(["run", str(p), "--no-progress", "--until", "sequential"]) == 0
    assert _plan(d) == _plan(d0)  # the same proposals on both series
    con = sqlite3.connect(d / "store.sqlite")
    assert {a for (a,) in con.execute("SELECT attempts FROM runs")} == {1}  # nothing simulated twice
    con.close()


def test_the_external_engine_exports_and_imports_each_series(tmp_path, capsys):
    d = tmp_path / "study"
    p = _series_study(d, engine="external")
    assert main(["run", str(p), "--no-progress"]) == 3
    assert main(["export-design", str(d), "--stage", "sequential"]) == 2  # the runs are per series
    assert "sequential@big" in capsys.readouterr().err
    for name, diameter in DIAMETERS_M.items():
        label = f"sequential@{name}"
        assert main(["export-design", str(d), "--stage", label]) == 0
        out = d / "external" / label
        assert json.loads((out / "model.json").read_text())["fixed_parameters"]["granule.diameter"] == diameter
        rows = list(csv.reader((out / "design.csv").open()))
        header, units, body = rows[0], rows[1], rows[2:]
        points = [{k: float(v) * {"mm": 1e-3}.get(u, 1.0) for k, u, v in zip(header[1:], units[1:], r[1:])}
                  for r in body]
        res = AnalyticEngine().evaluate(Model({"granule.diameter": diameter}), points)
        table = d / f"{name}.csv"
        table.write_text("run_id,crushing_displacement,crushing_load\nunit,m,N\n" + "".join(
            f"{r[0]},{x.crushing_displacement_m!r},{x.crushing_load_N!r}\n" for r, x in zip(body, res)))
        assert main(["import-results", str(d), str(table), "--stage", label]) == 0
    n = len(_plan(d))
    assert main(["run", str(p), "--no-progress"]) == 3  # the start is in: the next batch waits
    assert len(_plan(d)) > n


def test_declaring_series_leaves_a_study_without_series_hashed_as_before(tmp_path):
    from bondcal.study.config import load
    from bondcal.study.stages import pipeline

    c = load(write_study(tmp_path / "plain", extra=SEQUENTIAL))
    assert not c.series and not c.hashed("series") and "series" not in c.select("*")
    up: dict[str, str] = {}
    for s in pipeline():
        without = replace(s, config=tuple(x for x in s.config if x != "series"))
        assert s.inputs_hash(c, up) == without.inputs_hash(c, up)
        up[s.name] = s.inputs_hash(c, up)


def test_a_series_config_is_the_base_model_overridden(done):
    from bondcal.study.config import load

    c = load(done[0] / "study.toml")
    big, small = c.series
    assert small.config.model["granule.diameter"] == 3.0e-3 and big.config.model == c.model
    assert {k: v for k, v in small.config.model.items() if k != "granule.diameter"} == \
        {k: v for k, v in c.model.items() if k != "granule.diameter"}


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(1e-3, 1e3), min_size=1, max_size=4), st.tuples(st.floats(0, 1), st.floats(1e-3, 1)))
def test_eq7_weights_are_series_weight_times_response_weight(weights, response_w):
    from bondcal.study.series import Series, column_weights

    series = tuple(Series(f"s{i}", ("x",), {}, w, {}, None) for i, w in enumerate(weights))
    got = column_weights(series, list(response_w))
    assert sum(got.values()) == pytest.approx(1.0)
    total = sum(weights) * sum(response_w)
    for s in series:
        for r, w in zip(RESPONSE_NAMES, response_w):
            assert got[series_column(s.name, r)] == pytest.approx(s.weight * w / total, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("old, new, names", [
    ('name = "small"', 'name = "big"', ["'big'", "two series"]),
    ('"granule.diameter"', '"granule.diamter"', ["[target.series] small model", "granule.diamter"]),
    ('curves = ["small/*.csv"]\n', "", ["[target.series] small", "curves"]),
    ("small/*.csv", "smal/*.csv", ["[target.series] small", "smal/*.csv"])])
def test_a_bad_series_is_one_line_and_keeps_the_stored_runs(done, tmp_path, capsys, old, new, names):
    d = tmp_path / "copy"
    shutil.copytree(done[0], d)
    toml = d / "study.toml"
    good = toml.read_text()
    before = sqlite3.connect(d / "store.sqlite").execute("SELECT run_key, status FROM runs ORDER BY run_key").fetchall()
    capsys.readouterr()
    toml.write_text(good.replace(old, new, 1))
    assert main(["run", str(toml), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and all(n in err for n in names) and "Traceback" not in err, err
    toml.write_text(good)
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["run", str(toml), "--no-progress"]) == 0
    assert "ran nothing" in buf.getvalue()  # every stage still done from the same runs
    assert sqlite3.connect(d / "store.sqlite").execute("SELECT run_key, status FROM runs ORDER BY run_key").fetchall() \
        == before


@pytest.fixture(scope="module")
def series_toml(tmp_path_factory) -> Path:
    """The two-series study, written only (validation tests: nothing is run)."""
    return _series_study(tmp_path_factory.mktemp("names") / "study")


def _swap_some_case(data, name: str) -> str:
    """``name`` with the case of at least one of its letters swapped."""
    letters = [i for i, c in enumerate(name) if c.isalpha()]
    flip = set(data.draw(st.sets(st.sampled_from(letters), min_size=1)))
    return "".join(c.swapcase() if i in flip else c for i, c in enumerate(name))


@settings(max_examples=25, deadline=None)
@given(st.data(), st.sampled_from(["series", "candidate"]))
def test_names_that_differ_only_in_case_are_refused(series_toml, data, where):
    """``d3.98`` and ``D3.98`` are one file name on a case-insensitive file system
    (stages/targets/curves@NAME.npz, the export's tables): refused in one line naming both."""
    from bondcal.core.errors import ConfigError
    from bondcal.study.config import load

    name = data.draw(st.from_regex(r"[a-z][a-z0-9._-]{0,15}", fullmatch=True))
    twin = _swap_some_case(data, name)
    text = series_toml.read_text()
    if where == "series":
        text = text.replace('name = "big"', f'name = "{name}"').replace('name = "small"', f'name = "{twin}"')
    else:
        text += "".join(f'\n[[advise.candidate]]\nname = "{n}"\n' for n in (name, twin))
    p = series_toml.with_name(f"case-{where}.toml")
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load(p)
    line = str(exc.value)
    assert "\n" not in line and repr(name) in line and repr(twin) in line and "case" in line


@pytest.mark.parametrize("tail", ["\\n", "\\r\\n", "\\n\\n"])
def test_a_name_ending_in_a_newline_is_refused(series_toml, tail):
    """A series name is part of file and column names: ``"small\\n"`` is not a name (a regex ``$``
    let a final newline through)."""
    from bondcal.core.errors import ConfigError
    from bondcal.study.config import load

    p = series_toml.with_name("newline.toml")
    p.write_text(series_toml.read_text().replace('name = "small"', f'name = "small{tail}"'))
    with pytest.raises(ConfigError, match="'name' must be"):
        load(p)


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 6), st.lists(st.integers(1, 8), min_size=2, max_size=2), st.integers(0, 2**16))
def test_each_series_packing_spread_is_its_own_runs(n_runs, sizes, seed):
    """With series, each column's packing spread and log-variance are those of its series' runs alone."""
    from bondcal.study.ensemble import ENSEMBLE_SD, EnsembleSpread, SeriesSpread
    from bondcal.study.stages.uncertainty import packing_spread

    rng = np.random.default_rng(seed)
    Y = rng.uniform(1e-4, 100, (n_runs, 4))
    diag = {s: [{"ensemble_size": n, **{ENSEMBLE_SD[r]: float(rng.uniform(0, 1e-3 if r.endswith("_m") else 5))
                                        for r in RESPONSE_NAMES}} for _ in range(n_runs)]
            for s, n in zip(("big", "small"), sizes)}
    cols = [series_column(s, r) for s in diag for r in RESPONSE_NAMES]
    pack, n_pack, log_var = packing_spread(Y, cols, diag)
    parts = {s: EnsembleSpread.from_diagnostics(d) for s, d in diag.items()}
    if max(sizes) == 1:
        assert (pack, n_pack, log_var) == ({}, 1, None)
        return
    lv = SeriesSpread({s: p if p.any else None for s, p in parts.items()}).log_var(Y)
    np.testing.assert_allclose(log_var, lv)
    for i, (s, p) in enumerate(parts.items()):
        alone, _, alone_lv = packing_spread(Y[:, 2 * i:2 * i + 2], list(RESPONSE_NAMES), diag[s])
        if p.any:
            assert {series_column(s, r): v for r, v in alone.items()} == {k: pack[k] for k in cols[2 * i:2 * i + 2]}
            np.testing.assert_allclose(log_var[:, 2 * i:2 * i + 2], alone_lv)
        else:
            assert not log_var[:, 2 * i:2 * i + 2].any() and alone_lv is None


def test_the_report_draws_each_series_under_its_calibrated_run_and_tables_its_sensitivity(done):
    from bondcal.study.sensitivity import study_sensitivity

    d, _, _ = done
    best = json.loads((d / "stages/sequential/best.json").read_text())
    runs = pd.read_csv(d / "stages/sequential/results.csv")
    html = (d / "report/report.html").read_text()
    for name in DIAMETERS_M:
        for ext in ("png", "svg"):
            assert (d / f"report/figures/calibrated_curve@{name}.{ext}").stat().st_size > 0
        assert f'id="fig-calibrated_curve@{name}"' in html
        key = runs.loc[runs["run"] == best["run"], series_column(name, "run_key")].iloc[0]
        assert (d / "curves" / f"{key}.npz").is_file()  # the figure's DEM curve is that series' run
        shown = pd.read_csv(d / f"report/tables/sensitivity@{name}.csv")
        own = study_sensitivity(d, stages=[f"sequential@{name}"])  # what `bondcal sensitivity` computes
        assert shown["feature"].tolist() == own.table.features["feature"].tolist()
        assert (shown["n"] == own.runs).all() and own.runs == (runs[series_column(name, "status")] == "ok").sum()
        np.testing.assert_allclose(shown["r2"], own.table.features["r2"], rtol=1e-9)
    ident = pd.read_csv(d / "report/tables/identifiability.csv")
    assert (ident["pinned"] == (ident["width_fraction"] <= 0.5)).all()


@pytest.mark.parametrize("method", ["sequential", "paper"])
def test_a_series_whose_every_run_fails_is_named_by_the_run_and_the_report(tmp_path, capsys, monkeypatch, method):
    """Every run of the 3 mm series fails: the run stops with one line naming that series (it
    said "none of the 24 runs simulated ok", or named a screening point, while the other series
    ran ok), and the report says why its calibration and uncertainty sections are missing
    instead of "run the study up to this stage", which stops the same way."""
    from bondcal.engines.base import RunResult

    evaluate = AnalyticEngine.evaluate

    def small_fails(self, model, points):
        out = evaluate(self, model, points)
        if abs(float(model["granule.diameter"]) - DIAMETERS_M["small"]) < 1e-12:
            return [RunResult(r.point, "failed", message="solver blew up", diagnostics=r.diagnostics) for r in out]
        return out

    monkeypatch.setattr(AnalyticEngine, "evaluate", small_fails)
    p = _series_study(tmp_path)
    p.write_text(p.read_text().replace('method = "sequential"', f'method = "{method}"'))
    capsys.readouterr()
    assert main(["run", str(p), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "every run of series 'small' failed" in err and "series big ran ok" in err
    assert "Traceback" not in err
    if method == "sequential":  # stopped after the start design, not at the end of the budget
        from bondcal.study.config import load

        q = load(p)["sequential"]
        n_init = q["n_init"] or 2 * len(load(p).factors)
        assert f"({n_init} of {n_init}" in err and n_init < q["max_runs"]
    assert main(["report", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "the last run stopped in stage" in err and "series 'small'" in err and "Traceback" not in err
    page = (tmp_path / "report" / "report.html").read_text()
    assert "The last bondcal run stopped in stage" in page
    assert any(f"every run of series {q}small{q} failed" in page for q in ("'", "&#x27;", "&#39;"))


def test_export_notes_the_tables_of_a_series_renamed_since_the_run(done, tmp_path, capsys):
    """A series renamed after the run: the store keeps its runs (its table is exported), but the
    table was listed beside the current series' without a word, and no series' table got the
    stale-stage note (the status has 'sequential', the tables 'sequential@<series>')."""
    e = tmp_path / "study"
    shutil.copytree(done[0], e)
    p = e / "study.toml"
    p.write_text(p.read_text().replace('name = "small"', 'name = "little"'))
    capsys.readouterr()
    assert main(["export", str(e)]) == 0
    err = capsys.readouterr().err
    notes = {line.split(": ")[2]: line for line in err.splitlines() if line.startswith("bondcal export: note: /")}
    old, kept = str(e / "export" / "sequential@small_results.csv"), str(e / "export" / "sequential@big_results.csv")
    assert (e / "export" / "sequential@small_results.csv").exists()  # the runs are kept and exported
    assert "'small'" in notes[old] and "does not have" in notes[old]
    assert "stale" in notes[kept]


def test_sensitivity_of_a_study_whose_every_series_is_another_granule_names_the_labels(done, tmp_path, capsys):
    """Every series on its own granule, none [model]'s: the table of the study's own runs has none,
    and the line said "--stage LABEL" without naming a label a user could give."""
    e = tmp_path / "study"
    shutil.copytree(done[0], e)
    p = e / "study.toml"
    text = p.read_text().replace('name = "big"\ncurves = ["big/*.csv"]\n',
                                 'name = "big"\ncurves = ["big/*.csv"]\n[target.series.model]\n"granule.diameter" = 3.98e-3\n')
    p.write_text(text.replace("[target]\n", '[model]\n"granule.diameter" = 5e-3\n[target]\n', 1))
    capsys.readouterr()
    assert main(["sensitivity", str(e)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    for name in DIAMETERS_M:
        assert f"sequential@{name}" in err
    assert main(["sensitivity", str(e), "--stage", "sequential@small"]) == 0  # the label named works


def test_a_series_file_without_units_names_the_series_reader_key(tmp_path, capsys):
    """A series' files without units: the line said "give it with [target.reader] ...", the table
    of every series, not the series' own ``reader`` that the user needs for these files."""
    p = _series_study(tmp_path)
    for f in (tmp_path / "small").glob("*.csv"):
        f.write_text("travel,load\n" + "".join(f"{i * 0.01:.2f},{i * 1.0:.1f}\n" for i in range(40)))
    capsys.readouterr()
    assert main(["run", str(p), "--until", "targets", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "[target.series] small reader displacement_unit" in err and "[target.reader]" not in err


def test_a_series_crushing_displacement_beyond_its_granule_names_the_series_tables(tmp_path, capsys):
    """A series' curves crushing further than its granule is tall: the line pointed at
    [target.reader] and at [model] for the size, not at the series' reader and model tables."""
    p = _series_study(tmp_path)
    p.write_text(p.read_text().replace('"granule.diameter" = 3.0e-3', '"granule.diameter" = 0.6e-3'))
    rng = np.random.default_rng(1)
    for f in (tmp_path / "small").glob("*.csv"):  # crushing at 0.7 mm: further than 0.6 mm
        write_bluehill2(f, synthetic_curve(rng, 0.7e-3, 30.0), specimen="1")
    capsys.readouterr()
    rc = main(["run", str(p), "--until", "targets", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "not smaller than the granule's height" in err, err
    assert "[target.series] small reader displacement_unit" in err and "[target.series.model]" in err

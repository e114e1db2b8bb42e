"""The report, ``bondcal export`` and ``bondcal status`` at the size of a large study: what they read
and hold grows with what the page shows, not with every stored run (docs/report.md, Cost)."""

from __future__ import annotations

import shutil

import numpy as np
import pandas as pd

from bondcal.report import build_report


def _copy(finished_study, tmp_path):
    d = tmp_path / "study"
    shutil.copytree(finished_study, d)
    return d


def test_the_sensitivity_table_reads_the_curves_of_its_sample_only(finished_study, tmp_path, monkeypatch):
    """Every stored run's curve file was read for the table (100,000 runs: most of an 85 s report);
    now at most MAX_RUNS, the first ok runs by run key, and the page says how to get every run's."""
    import bondcal.report.sections.sensitivity as S
    from bondcal.study.sensitivity import study_sensitivity
    from bondcal.study.store import Store

    d = _copy(finished_study, tmp_path)
    monkeypatch.setattr(S, "MAX_RUNS", 20)
    real, opened = Store.read_result, []  # (Store.result reads through it too)

    def counting(self, key, curves=True):
        if curves:
            opened.append(key)
        return real(self, key, curves)

    monkeypatch.setattr(Store, "read_result", counting)
    html = build_report(d).read_text(encoding="utf-8")
    with Store.open(d, readonly=True) as store:
        runs = store.all_runs()
    ok = sorted(runs.loc[runs["status"] == "ok", "run_key"])
    assert len(ok) > 20
    shown = pd.read_csv(d / "report" / "tables" / "sensitivity.csv")
    assert (shown["n"] == 20).all() and "--max-runs 20" in html
    assert sorted(opened) == ok[:20]  # the sample's curves, each once, and no other run's
    own = study_sensitivity(d, max_runs=20)
    eff = own.table.effects.pivot(index="feature", columns="factor", values="effect").loc[shown["feature"]]
    np.testing.assert_allclose(shown["effect X5"], eff["bond.radius"], rtol=1e-9)  # the CSV keeps 10 digits


def _store_of(d, n: int, diagnostics: dict) -> None:
    """A store of ``n`` ok runs without curves (an import that gave the crushing point only), each
    with ``diagnostics``, planned by one stage: written with the store's own API."""
    from bondcal.core.results import RunResult
    from bondcal.study.store import Store

    d.mkdir()
    with Store.open(d) as store:
        planned = store.plan("screening", [{"bond.radius": 1e-4 * (1 + i / n)} for i in range(n)], "s")
        store.record([(p.run_key, RunResult(point=p.point, status="ok", crushing_displacement_m=4e-4 + i * 1e-9,
                                            crushing_load_N=50.0 + i * 1e-3, diagnostics=diagnostics))
                      for i, p in enumerate(planned)])


def test_export_holds_one_part_of_runs_csv_at_a_time(tmp_path, monkeypatch):
    """``bondcal export`` read every table, then made a formula-safe copy, the CSV text and its bytes
    of each: 330 MB held for the 85 MB runs.csv of 100,000 runs. Now each table is written as it is
    read and runs.csv in parts of EXPORT_ROWS rows; the files are the same text."""
    import tracemalloc

    import bondcal.study.store as S
    from bondcal.spreadsheet import csv_text

    d = tmp_path / "s"
    _store_of(d, 2000, {"engine": "x", "log": "-step " * 300})  # ~2 kB of diagnostics a run
    monkeypatch.setattr(S, "EXPORT_ROWS", 150, raising=False)
    with S.Store.open(d, readonly=True) as store:
        whole = {"runs.csv": csv_text(store.all_runs()), "screening_results.csv": csv_text(store.runs("screening"))}
        tracemalloc.start()
        try:
            store.export_csv(tmp_path / "out")
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    assert {p.name: p.read_text(encoding="utf-8") for p in (tmp_path / "out").iterdir()} == whole
    assert peak < 1.5 * len(whole["runs.csv"])  # a part of runs.csv (0.7 here), not the table over (3.7)


class _Model:
    """A fitted surrogate as the plots read it: its training runs, their split, its predictions."""

    kind = "bp"
    response_names_ = ["crushing_displacement_m", "crushing_load_N"]

    def __init__(self, n: int):
        rng = np.random.default_rng(0)
        self.X_train_ = rng.uniform(0, 1, (n, 3))
        self.Y_train_ = np.c_[4e-4 * (1 + self.X_train_[:, 0]), 50 * (1 + self.X_train_[:, 1])]
        idx = rng.permutation(n)
        self.split_ = {"train": idx[: n // 2], "validation": idx[n // 2: 3 * n // 4], "test": idx[3 * n // 4:]}

    def predict(self, X):
        return np.c_[4e-4 * (1 + X[:, 0] * 1.01), 50 * (1 + X[:, 1] * 0.99)]


def test_a_figure_with_a_marker_per_run_of_a_large_study_is_one_image_in_its_svg(tmp_path):
    """83,521 factorial runs: regression.svg 36 MB and convergence.svg 12 MB, one element per marker.
    Now a marker line of more than MAX_VECTOR_POINTS points is an embedded image in the SVG; the
    PNG is the same picture, and a small study's figures stay vectors."""
    import re as _re

    import bondcal.report.figures as F
    from bondcal.surrogate.plots import regression_plot, relative_error_plot

    n = 15_000  # runs: three times bondcal.plotting.MAX_VECTOR_POINTS
    conv = pd.DataFrame({"run": np.arange(1, n + 1), "stage": "factorial",
                         "rel_error_weighted": np.linspace(0.5, 0.01, n)})
    conv["best_rel_error_weighted"] = conv["rel_error_weighted"].cummin()
    ff = F.save_figure(F.convergence(conv), "convergence", tmp_path)
    svg = ff.svg.read_text(encoding="utf-8")
    assert "<image" in svg and len(_re.findall(r"<use ", svg)) < 100, len(_re.findall(r"<use ", svg))
    import io

    fig = F.convergence(conv)  # drawn again, saved as before: the PNG shows the same
    buf = io.BytesIO()
    with F.style():
        fig.savefig(buf, format="png")
    assert buf.getvalue() == ff.png_bytes
    for plot in (regression_plot, relative_error_plot):
        big = plot(_Model(n), tmp_path / f"big_{plot.__name__}", formats=("svg",))[0].read_text(encoding="utf-8")
        small = plot(_Model(200), tmp_path / f"small_{plot.__name__}", formats=("svg",))[0].read_text(encoding="utf-8")
        assert "<image" in big and len(big) < 2_000_000, (plot.__name__, len(big))
        assert "<image" not in small


def test_a_table_of_many_rows_shows_the_first_on_the_page_and_every_row_in_its_csv(tmp_path):
    """A table with a row per run (Table 2 of a 100,000-run LHS screening, the sequential runs) put
    every row on the page; now the first Table.max_rows and each highlighted row after them, with a
    note, and the CSV has every row."""
    import re as _re

    from bondcal.report.tables import Table

    n = 1234
    frame = pd.DataFrame({"run": np.arange(1, n + 1), "crushing_load_N": np.linspace(40, 60, n),
                          "best": np.arange(n) == 1000})
    t = Table("many", "Many runs", frame, highlight="best")
    html = t.to_html()
    body = _re.search(r"<tbody>(.*)</tbody>", html, _re.S).group(1)
    shown = _re.findall(r"<tr[^>]*>", body)
    assert len(shown) == t.max_rows + 1 < n and shown.count('<tr class="best">') == 1
    assert f"of {n} rows" in html and "tables/many.csv" in html
    assert len(t.to_text().splitlines()) < t.max_rows + 10
    back = pd.read_csv(t.to_csv(tmp_path / "many.csv"))
    assert len(back) == n and back["run"].tolist() == frame["run"].tolist()
    small = Table("few", "Few runs", frame.head(20))
    assert "rows; every row" not in small.to_html()


def test_the_failed_runs_csv_lists_every_failed_run(finished_study, tmp_path):
    """The run log's table of failed runs was cut to 200 rows, its CSV too: the others were in no file
    of the report. Now the page shows 200 and the CSV every one."""
    import sqlite3

    from bondcal.core.results import RunResult
    from bondcal.report.context import ReportContext
    from bondcal.report.sections import runlog
    from bondcal.study.results import StudyResults
    from bondcal.study.store import Store

    d = _copy(finished_study, tmp_path)
    with Store.open(d) as store:  # 250 more runs that failed, as an engine program's would be stored
        planned = store.plan("extra", [{"bond.radius": 1e-4 * (1 + i / 250)} for i in range(250)], "s")
        store.record([(p.run_key, RunResult(point=p.point, status="failed", message=f"exit {i}"))
                      for i, p in enumerate(planned)])
    with sqlite3.connect(d / "store.sqlite") as db:
        failed = {k for (k,) in db.execute("SELECT run_key FROM runs WHERE status != 'ok'")}
    assert len(failed) > 200
    sec = runlog.section(ReportContext(StudyResults(d)))
    table = pd.read_csv(d / "report" / "tables" / "failed_runs.csv")
    assert set(table["run_key"]) == failed
    page = "".join(sec.blocks)
    assert page.count('<tr>') < 260 and f"of {len(failed)} rows" in page


def test_the_sensitivity_table_reads_the_runs_statuses_not_the_whole_run_table(tmp_path, monkeypatch):
    """Every stored run's row, diagnostics and all (130 MB for 100,000 runs), was read to find the
    run keys and statuses of the sensitivity table; now those two columns."""
    from bondcal.cli import main
    from bondcal.study.sensitivity import study_sensitivity
    from bondcal.study.store import Store

    from study_helpers import write_study

    study = write_study(tmp_path / "s", extra='[screening]\ndesign = "lhs"\nruns = 12')
    assert main(["run", str(study), "--until", "screening", "--no-progress"]) == 0
    with Store.open(tmp_path / "s", readonly=True) as store:
        expected = int((store.all_runs()["status"] == "ok").sum())

    def refused(self, *a, **k):
        raise AssertionError("the whole run table was read")

    monkeypatch.setattr(Store, "all_runs", refused)
    assert study_sensitivity(tmp_path / "s").runs == expected


def test_the_summary_and_the_run_log_read_a_few_columns_not_every_runs_point_and_diagnostics(
        finished_study, tmp_path, monkeypatch):
    """The summary and the run log each read the whole run table, every run's point and diagnostics
    as text (190 MB of 480 MB resident for 100,000 runs), for counts and wall times; now the columns
    they show. Their tables are the store's counts."""
    import re as _re
    import sqlite3

    from bondcal.core.results import RunResult
    from bondcal.study.store import Store

    d = _copy(finished_study, tmp_path)
    with Store.open(d) as store:  # failed runs whose diagnostics are long, as an engine program's log
        planned = store.plan("extra", [{"bond.radius": 1e-4 * (1 + i / 30)} for i in range(30)], "s")
        store.record([(p.run_key, RunResult(point=p.point, status="failed", message=f"exit {i}",
                                            diagnostics={"engine": "command", "log": "x" * 5000, "wall_s": 0.5}))
                      for i, p in enumerate(planned)])
    real, read = Store.all_runs, []

    def spying(self, *a, **k):
        read.append(tuple(k.get("columns", a[1] if len(a) > 1 else ("point", "diagnostics"))))
        return real(self, *a, **k)

    monkeypatch.setattr(Store, "all_runs", spying)
    html = build_report(d).read_text(encoding="utf-8")
    assert read and not any({"point", "diagnostics"} & set(cols) for cols in read), read
    with sqlite3.connect(d / "store.sqlite") as db:
        groups = db.execute("SELECT engine, engine_version, status, count(*), sum(wall_s) FROM runs "
                            "GROUP BY engine, engine_version, status").fetchall()
        failed = {k for (k,) in db.execute("SELECT run_key FROM runs WHERE status != 'ok'")}
    shown = pd.read_csv(d / "report" / "tables" / "run_summary.csv", keep_default_na=False)
    for engine, version, status, n, wall in groups:
        row = shown[(shown["engine"] == engine) & (shown["engine_version"].astype(str) == version)
                    & (shown["status"] == status)]
        assert row["runs"].tolist() == [n] and np.isclose(float(row["wall_s"].iloc[0]), wall, rtol=1e-9)
    assert set(pd.read_csv(d / "report" / "tables" / "failed_runs.csv")["run_key"]) == failed
    total, nok = sum(g[3] for g in groups), sum(g[3] for g in groups if g[2] == "ok")
    card = _re.search(r'<div class="k">simulations</div><div class="v">(\d+)</div><div class="s">(\d+) ok', html)
    assert card and card.groups() == (str(total), str(nok))


def test_the_runs_of_the_sensitivity_table_are_held_as_columns_not_a_dict_each(finished_study, tmp_path, monkeypatch):
    """Every run read for the sensitivity table was kept as two dicts (its point, its features),
    1.8 kB resident a run of 100,000 (385 MB for the table of every run); now as numbers in
    columns, 8 bytes each. Measured as what is held when the table is fitted, at two sample sizes."""
    import tracemalloc

    import bondcal.study.sensitivity as S
    from bondcal.engines.analytic import AnalyticEngine
    from bondcal.study.config import load
    from bondcal.study.store import Store

    d = _copy(finished_study, tmp_path)
    c = load(d / "study.toml")
    rng = np.random.default_rng(1)
    lo, hi = (np.array([b[i] for b in c.factors.values()]) for i in (0, 1))
    points = [dict(zip(c.factors, map(float, row))) for row in lo + rng.uniform(size=(600, len(lo))) * (hi - lo)]
    with Store.open(d) as store:
        (sh,) = store._conn.execute("SELECT settings_hash FROM runs LIMIT 1").fetchone()
        planned = store.plan("extra", points, sh)
        store.record([(p.run_key, r) for p, r in zip(planned, AnalyticEngine().evaluate(c.model, points))])
    held, real = {}, S.sensitivity_table

    def measuring(points, features, *a, **k):
        held[len(features)] = tracemalloc.get_traced_memory()[0]
        return real(points, features, *a, **k)

    monkeypatch.setattr(S, "sensitivity_table", measuring)
    tracemalloc.start()
    try:
        for n in (100, 600):
            S.study_sensitivity(d, max_runs=n)
    finally:
        tracemalloc.stop()
    per_run = (held[600] - held[100]) / 500
    assert per_run < 400, per_run  # 12 numbers a run: 96 bytes in columns, ~850 as two dicts


def test_a_run_with_a_lost_curve_is_read_once_by_the_sensitivity_table_and_missing_curves(
        finished_study, tmp_path, monkeypatch):
    """A run whose curve file was gone was read twice (with its curve, then again without, to tell a
    lost curve from a run that failed): a run with 50 MB of diagnostics parsed twice. Now once, and
    it is still counted as lost."""
    from bondcal.study.sensitivity import CURVE_UNREADABLE, study_sensitivity
    from bondcal.study.store import Store

    d = _copy(finished_study, tmp_path)
    with Store.open(d, readonly=True) as store:
        ok = sorted(k for k, st in store.statuses().items() if st == "ok")
    (d / "curves" / f"{ok[0]}.npz").unlink()
    real, parsed = Store._loads, []

    def counting(self, text, key, column):
        if column == "diagnostics":
            parsed.append(key)
        return real(self, text, key, column)

    monkeypatch.setattr(Store, "_loads", counting)
    res = study_sensitivity(d)
    assert parsed.count(ok[0]) == 1 and len(parsed) == len(set(parsed)), parsed.count(ok[0])
    assert res.skipped[f"{CURVE_UNREADABLE}, first {ok[0]}.npz"] == 1
    parsed.clear()
    with Store.open(d, readonly=True) as store:
        lost = store.missing_curves()
    assert [k for k, _, _ in lost] == [ok[0]] and parsed.count(ok[0]) == 1
    assert lost[0][2].ok and lost[0][2].travel_m.size == 0


def test_a_long_text_cell_is_cut_on_the_page_and_whole_in_the_csv(finished_study, tmp_path):
    """A failed run's message is stored as an imported results table gives it, whatever its length:
    the run log put every such message whole on the page (200 runs of 1 MB: 200 MB of page). Now a
    text cell is cut on the page at MAX_CELL_CHARS, saying so, and tables/failed_runs.csv has it whole."""
    from bondcal.core.results import RunResult
    from bondcal.report.context import ReportContext
    from bondcal.report.sections import runlog
    from bondcal.report.tables import MAX_CELL_CHARS
    from bondcal.study.results import StudyResults
    from bondcal.study.store import Store

    d = _copy(finished_study, tmp_path)
    long = "=step " * 50_000  # 300,000 characters, formula-like: the CSV keeps it safe as ever
    with Store.open(d) as store:
        planned = store.plan("extra", [{"bond.radius": 1e-4 * (1 + i / 5)} for i in range(5)], "s")
        store.record([(p.run_key, RunResult(point=p.point, status="failed", message=long)) for p in planned])
    page = "".join(runlog.section(ReportContext(StudyResults(d))).blocks)
    assert len(page) < 5 * MAX_CELL_CHARS + 50_000 and f"more than {MAX_CELL_CHARS} characters is cut" in page
    assert f"{len(long):,} characters" in page
    table = pd.read_csv(d / "report" / "tables" / "failed_runs.csv", keep_default_na=False)
    assert (table.loc[table["status"] == "failed", "message"] == "'" + long).sum() == 5

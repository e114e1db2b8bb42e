"""The paper's workflow on several test series and curve features (docs/series.md, "The paper
method"), as a user runs it: through the CLI, on the analytic (closed-form) engine.

Screening, ascent, factorial, surrogate, inverse and verification run every design point on every
series (stored as ``<stage>@<series>``) and fit eq. 7 over every ``<series>:<feature>`` column,
each weighted by its series' weight x its feature's weight. The analytic engine's diameter only
scales its responses, so these tests check the method's plumbing, not identifiability.
"""

from __future__ import annotations

import io
import json
import sqlite3
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import test_study_series as series_study

from bondcal.cli import main
from bondcal.columns import RESPONSE_NAMES, series_column
from bondcal.core.features import curve_features
from bondcal.engines.analytic import AnalyticEngine
from bondcal.experiment import compute_targets, read_curves
from bondcal.experiment.synthetic import SyntheticCurve, write_bluehill2

K50 = "secant_stiffness_50_N_per_m"
PAPER_STAGES = ("screening", "ascent", "factorial", "verification")


def _engine_curves(d: Path) -> None:
    """Each series' four tester files made from the analytic engine's own curve at the truth
    (travel and force scaled together by 1 +- 3 %: the secant stiffness is the engine's)."""
    for name, diameter in series_study.DIAMETERS_M.items():
        r = AnalyticEngine().evaluate({"granule.diameter": diameter}, [series_study.TRUTH])[0]
        x, f = np.asarray(r.travel_m), np.asarray(r.force_top_N)
        for i in range(4):
            s = 1 + 0.02 * (i - 1.5)
            curve = SyntheticCurve(x * s / 5e-5, x * s, f * s, 0, int(np.argmax(f)))
            write_bluehill2(d / name / f"s{i}.csv", curve, specimen=str(i + 1))


def _paper_study(d: Path, *, weight_small: float = 3.0, features: bool = False) -> Path:
    """The two-series study of test_study_series with the paper method, the small series weighted
    ``weight_small`` and, with ``features``, the secant stiffness at half the crushing load (the
    curves then made by the engine itself, so that the stiffness is reachable)."""
    p = series_study._series_study(d)
    if features:
        _engine_curves(d)
    text = p.read_text().replace('method = "sequential"', 'method = "paper"')
    text = text.replace('name = "small"\n', f'name = "small"\nweight = {weight_small}\n')
    if features:
        text = text.replace("[target]\n", f'[target]\nfeatures = ["crushing_displacement_m", "crushing_load_N", '
                                          f'"{K50}"]\n')
    p.write_text(text)
    return p


def _run(p: Path, *args: str) -> tuple[int, str]:
    """``bondcal run`` through the CLI (``args``: e.g. ``--until uncertainty``): status, stdout."""
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(["run", str(p), *args, "--no-progress"])
    return rc, buf.getvalue()


def _labels(d: Path) -> dict[str, int]:
    con = sqlite3.connect(d / "store.sqlite")
    try:
        return dict(con.execute("SELECT stage, count(*) FROM plan GROUP BY stage").fetchall())
    finally:
        con.close()


@pytest.fixture(scope="module")
def done(tmp_path_factory) -> tuple[Path, int, str]:
    d = tmp_path_factory.mktemp("paper-series") / "study"
    rc, out = _run(_paper_study(d, features=True), "--until", "uncertainty")  # the report: its own test
    return d, rc, out


def _columns(features=(*RESPONSE_NAMES, K50)) -> list[str]:
    return [series_column(s, f) for s in ("big", "small") for f in features]


def _weights() -> dict[str, float]:
    """Series weight (big 1, small 3) x feature weight (equal), normalised."""
    raw = {c: (3.0 if c.startswith("small:") else 1.0) for c in _columns()}
    return {c: w / sum(raw.values()) for c, w in raw.items()}


def _measured(d: Path) -> dict[str, float]:
    """Each series' targets computed again from its files: the crushing point and the secant stiffness."""
    out = {}
    for name in ("big", "small"):
        curves = read_curves(sorted((d / name).glob("*.csv")))
        t = compute_targets(curves)
        out[series_column(name, "crushing_displacement_m")] = t.displacement_m
        out[series_column(name, "crushing_load_N")] = t.load_N
        k = [curve_features(c.displacement_m, c.force_N)[K50] for c in curves]
        out[series_column(name, K50)] = float(np.mean(k))
    return out


def _simulated(params: dict[str, float]) -> dict[str, float]:
    """The analytic engine's columns at ``params`` on each series' granule, from its own curve."""
    out = {}
    for name, diameter in series_study.DIAMETERS_M.items():
        r = AnalyticEngine().evaluate({"granule.diameter": diameter}, [params])[0]
        ft = curve_features(r.travel_m, r.force_top_N)
        for f in (*RESPONSE_NAMES, K50):
            out[series_column(name, f)] = ft[f]
    return out


def test_every_paper_stage_runs_each_point_on_every_series(done):
    d, rc, out = done
    assert rc == 0, out
    labels = _labels(d)
    for stage in PAPER_STAGES:
        assert labels.get(f"{stage}@big") == labels.get(f"{stage}@small") > 0, labels
        assert stage not in labels  # nothing under the bare stage
        runs = pd.read_csv(d / "stages" / stage / "results.csv")
        assert (runs["big:run_key"] != runs["small:run_key"]).all()
        for f in (*RESPONSE_NAMES, K50):  # the 3 mm granule is weaker and softer, point by point
            ok = runs[runs["status"] == "ok"]
            assert (ok[series_column("small", f)] < ok[series_column("big", f)]).all()


def test_the_calibrated_set_meets_every_series_column_in_dem(done):
    d, _, _ = done
    best = json.loads((d / "stages/verification/best.json").read_text())
    sim, meas, w = _simulated(best["parameters"]), _measured(d), _weights()
    eq7 = sum(w[c] * abs(sim[c] - meas[c]) / abs(meas[c]) for c in w)
    assert best["rel_error_weighted"] == pytest.approx(eq7, rel=1e-6)
    assert set(best["responses"]) == set(w)
    assert eq7 <= 0.01


def test_the_screening_fits_an_anova_per_column_and_carries_the_union(done):
    d, _, _ = done
    anova = json.loads((d / "stages/screening/anova.json").read_text())
    assert list(anova) == _columns()
    for c in _columns():  # one Design-Expert table per column, named without ':'
        series, feature = c.split(":")
        assert (d / "stages/screening" / f"anova_{feature}@{series}.csv").is_file()
    runs = pd.read_csv(d / "stages/screening/results.csv")
    union = set()
    for c in _columns():  # each column's own factor p-values, from its table
        assert np.isfinite(runs[c]).all()
        t = pd.read_csv(d / "stages/screening" / f"anova_{c.split(':')[1]}@{c.split(':')[0]}.csv")
        factors = t[t["source"].str.startswith("bond.")]
        union |= set(factors.loc[factors["p_value"] < 0.05, "source"])
    dec = json.loads((d / "stages/screening/decision.json").read_text())
    sig = next(x for x in dec.get("decisions", [dec]) if x["decision"] == "significant_factors")["value"]
    assert set(sig) == union and union


def test_eq7_of_every_stage_weighs_each_series_by_its_weight(done):
    d, _, _ = done
    w, meas = _weights(), _measured(d)
    steps = pd.read_csv(d / "stages/ascent/steps.csv")
    ver = pd.read_csv(d / "stages/verification/results.csv")
    for table in (steps, ver):
        ok = table[np.isfinite(table["rel_error_weighted"])]
        again = sum(w[c] * (ok[c] - meas[c]).abs() / abs(meas[c]) for c in w)
        np.testing.assert_allclose(ok["rel_error_weighted"], again, rtol=1e-6)


def test_the_surrogate_learns_every_column(done):
    d, _, _ = done
    model = json.loads((d / "stages/surrogate/model.json").read_text())
    assert model["data"]["response_names"] == _columns()
    factorial = pd.read_csv(d / "stages/factorial/results.csv")
    pred = pd.read_csv(d / "stages/surrogate/predictions.csv")
    assert len(pred) == int((factorial["status"] == "ok").sum())
    for c in _columns():
        series, feature = c.split(":")
        r = np.corrcoef(pred[c], pred[f"{series}:predicted_{feature}"])[0, 1]
        assert r > 0.9  # the network follows each column over the factorial


def test_the_report_tables_every_series_column(done, tmp_path, monkeypatch):
    """The report's paper tables (Tables 2, 3 and 6) carry every series' columns (its figures are
    drawn elsewhere: not rendered here, to keep the test fast)."""
    import shutil

    from bondcal.report import build_report
    from bondcal.report.context import ReportContext

    d, _, _ = done
    copy = tmp_path / "study"
    shutil.copytree(d, copy)
    monkeypatch.setattr(ReportContext, "figure", lambda self, *a, **k: "")
    build_report(copy)
    tables = copy / "report" / "tables"
    for c in _columns():
        series, feature = c.split(":")
        assert (tables / f"table3_anova_{feature}@{series}.csv").is_file()
    t2 = pd.read_csv(tables / "table2_plackett_burman.csv")
    t6 = pd.read_csv(tables / "table6_verification.csv")
    for c in _columns():
        assert c in t2.columns and c in t6.columns


def test_a_second_run_simulates_nothing_and_gives_the_same_set(done, tmp_path):
    import shutil

    d, _, _ = done
    copy = tmp_path / "study"
    shutil.copytree(d, copy)
    before = _labels(copy)
    best = json.loads((copy / "stages/verification/best.json").read_text())
    rc, out = _run(copy / "study.toml", "--until", "uncertainty")
    assert rc == 0, out
    assert _labels(copy) == before
    assert json.loads((copy / "stages/verification/best.json").read_text())["parameters"] == best["parameters"]


def test_the_crushing_point_alone_weighs_the_series_too(tmp_path):
    """Without features the columns are each series' crushing point; a heavier series pulls eq. 7."""
    d = tmp_path / "study"
    rc, out = _run(_paper_study(d, weight_small=1.0), "--until", "ascent")
    assert rc == 0, out
    steps = pd.read_csv(d / "stages/ascent/steps.csv")
    cols = _columns(RESPONSE_NAMES)
    assert [c for c in steps.columns if c in cols] == cols
    meas = {c: v for c, v in _measured(d).items() if c in cols}
    again = sum(0.25 * (steps[c] - meas[c]).abs() / abs(meas[c]) for c in cols)
    np.testing.assert_allclose(steps["rel_error_weighted"], again, rtol=1e-6)


def test_the_advisor_takes_a_series_study(done, tmp_path, capsys):
    """``bondcal advise`` on the two-series study: every factor gets its line, and a candidate test's
    noise is the median of the measured series' spreads of each response."""
    import shutil

    d, _, _ = done
    copy = tmp_path / "study"
    shutil.copytree(d, copy)
    capsys.readouterr()
    assert main(["advise", str(copy)]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    doc = json.loads((copy / "advice" / "advice.json").read_text())
    post = json.loads((copy / "stages/uncertainty/posterior.json").read_text())
    obs = post["diagnostics"]["obs_rel_sd"]
    for r in RESPONSE_NAMES:
        assert doc["noise_rel_sd"][r] == pytest.approx(np.median([obs[series_column(s, r)] for s in ("big", "small")]))
    assert [f["factor"] for f in doc["factors"]] == list(post["factors"])
    for label in ("X1", "X2", "X4", "X5"):
        assert label in out


def test_curve_features_without_series_run_the_paper_method(tmp_path):
    """One test with the secant stiffness: every paper stage and the posterior fit the three
    columns (a later stage reads the earlier runs' features from their stored curves)."""
    d = tmp_path / "study"
    p = _paper_study(d, features=True)
    text = p.read_text()
    tables = text[text.index("[[target.series]]"):text.index('[factors."bond.normal_stiffness_per_area"]')]
    p.write_text(text.replace(tables, 'curves = ["big/*.csv"]\n'))
    rc, out = _run(p, "--until", "uncertainty")
    assert rc == 0, out
    names = [*RESPONSE_NAMES, K50]
    assert list(json.loads((d / "stages/screening/anova.json").read_text())) == names
    best = json.loads((d / "stages/verification/best.json").read_text())
    sim = {c.split(":")[1]: v for c, v in _simulated(best["parameters"]).items() if c.startswith("big:")}
    meas = {c.split(":")[1]: v for c, v in _measured(d).items() if c.startswith("big:")}
    assert best["rel_error_weighted"] == pytest.approx(np.mean([abs(sim[c] - meas[c]) / meas[c] for c in names]),
                                                       rel=1e-6)
    post = json.loads((d / "stages/uncertainty/posterior.json").read_text())
    assert set(post["diagnostics"]["obs_rel_sd"]) == set(names)

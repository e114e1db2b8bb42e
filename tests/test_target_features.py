"""Curve features beyond the crushing point as calibration targets (``[target] features``,
docs/features.md), as a user runs them: through the CLI, on the analytic (closed-form) engine;
and a packing ensemble's features on the built-in engine (its smallest case).

The analytic engine's curve is closed form, so its secant stiffnesses are functions of its two
responses: these tests check the plumbing (targets, runs, GP columns, eq. 7, the posterior's
targets), not that the extra feature identifies anything.
"""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.columns import RESPONSE_NAMES, series_column
from bondcal.core.errors import ConfigError
from bondcal.core.features import FEATURE_NAMES, curve_features
from bondcal.engines.analytic import AnalyticEngine
from bondcal.experiment import read_curves
from bondcal.experiment.synthetic import synthetic_curve, write_bluehill2

from study_helpers import write_study

K50 = "secant_stiffness_50_N_per_m"
FEATURES = '["crushing_displacement_m", "crushing_load_N", "secant_stiffness_50_N_per_m"]'
TRUTH = {"bond.normal_stiffness_per_area": 8.5e9, "bond.shear_stiffness_per_area": 1.5e10,
         "bond.critical_normal_stress": 5e5, "bond.critical_shear_stress": 1.0e6, "bond.radius": 0.2e-3}
SEQUENTIAL = '[calibration]\nmethod = "sequential"\n[sequential]\nbatch_size = 2\nn_init = 4\nmax_runs = {runs}\n'
VALUES = "crushing_displacement_m = 0.45e-3\ncrushing_load_N = 58.668\n"


def _curves(d: Path, diameter_m: float = 3.98e-3) -> None:
    """Four synthetic tester curves of the analytic engine's crushing point at TRUTH."""
    rng = np.random.default_rng(0)
    y1, y2 = AnalyticEngine().responses({**TRUTH, "granule.diameter": diameter_m})
    d.mkdir(parents=True, exist_ok=True)
    for i in range(4):
        f = 1 + 0.02 * (i - 1.5)
        write_bluehill2(d / f"s{i}.csv", synthetic_curve(rng, round(y1 * f / 1e-6) * 1e-6, y2 * f),
                        specimen=str(i + 1))


def _study(d: Path, target: str, *, runs: int = 6, extra: str = "") -> Path:
    p = write_study(d, extra=SEQUENTIAL.format(runs=runs) + extra)
    p.write_text(p.read_text().replace(VALUES, target))
    return p


def _run(p: Path, *args: str) -> tuple[int, str]:
    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(["run", str(p), *args, "--no-progress"])
    return rc, buf.getvalue()


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A sequential study fitting the crushing point and the secant stiffness at 50 %."""
    d = tmp_path_factory.mktemp("features") / "study"
    _curves(d / "tests")
    p = _study(d, f'curves = ["tests/*.csv"]\nfeatures = {FEATURES}\n')
    rc, out = _run(p, "--until", "uncertainty")  # no test here reads its report (a build is ~7 CPU s)
    return d, rc, out


def test_targets_are_each_curves_features_mean(done):
    d, rc, _ = done
    assert rc in (0, 4)
    doc = json.loads((d / "stages" / "targets" / "targets.json").read_text())
    curves = read_curves(sorted((d / "tests").glob("*.csv")))
    k50 = [curve_features(c.displacement_m, c.force_N)[K50] for c in curves]
    assert doc[K50] == pytest.approx(np.mean(k50), rel=1e-12)
    assert doc["std"][K50] == pytest.approx(np.std(k50, ddof=1), rel=1e-9)
    assert doc["n"][K50] == len(curves)
    assert doc["sem"][K50] == pytest.approx(np.std(k50, ddof=1) / np.sqrt(len(curves)), rel=1e-9)
    lo, hi = doc["ci95"][K50]
    assert lo < doc[K50] < hi
    per = pd.read_csv(d / "stages" / "targets" / "per_curve.csv")
    assert per[K50].to_numpy() == pytest.approx(k50)


def test_every_run_carries_its_curves_feature_and_eq7_weighs_three_columns(done):
    from bondcal.study.store import Store

    d, _, out = done
    res = pd.read_csv(d / "stages" / "sequential" / "results.csv")
    targets = json.loads((d / "stages" / "targets" / "targets.json").read_text())
    ok = res[res["status"] == "ok"]
    assert len(ok) >= 4
    with Store.open(d, readonly=True) as store:
        for row in ok.itertuples(index=False):
            r = store.result(row.run_key)
            assert getattr(row, K50) == pytest.approx(curve_features(r.travel_m, r.force_top_N)[K50], rel=1e-9)
    # eq. 7 with equal weights (none written) over the three columns
    names = [*RESPONSE_NAMES, K50]
    rel = np.column_stack([np.abs(ok[n] - targets[n]) / targets[n] for n in names])
    assert ok["rel_error_weighted"].to_numpy() == pytest.approx(rel.mean(axis=1), rel=1e-6)
    assert ok["rel_error_secant_stiffness_50"].to_numpy() == pytest.approx(rel[:, 2], rel=1e-6)
    best = json.loads((d / "stages" / "sequential" / "best.json").read_text())
    assert list(best["responses"]) == names
    assert "secant_stiffness_50_N_per_m" in out  # the summary reports the third column


def test_posterior_takes_every_feature_as_a_target(done):
    d, _, _ = done
    conv = pd.read_csv(d / "stages" / "uncertainty" / "convergence.csv")
    assert K50 in conv.columns
    info = json.loads((d / "stages" / "uncertainty" / "uncertainty.json").read_text())
    assert info["posterior"]["ok"], info["posterior"]["note"]


def test_series_fit_every_feature_of_every_series(tmp_path):
    d = tmp_path / "s"
    _curves(d / "big")
    _curves(d / "small", 3.0e-3)
    series = ('[[target.series]]\nname = "big"\ncurves = ["big/*.csv"]\n[[target.series]]\nname = "small"\n'
              'curves = ["small/*.csv"]\n[target.series.model]\n"granule.diameter" = 3.0e-3\n')
    p = _study(d, f"features = {FEATURES}\n" + series, runs=4)
    p.write_text(p.read_text().replace("[inverse]\n", "[inverse]\nweights = [1, 1, 2]\n"))
    rc, out = _run(p)
    assert rc in (0, 4), out
    res = pd.read_csv(d / "stages" / "sequential" / "results.csv")
    targets = json.loads((d / "stages" / "targets" / "targets.json").read_text())
    cols = [series_column(s, n) for s in ("big", "small") for n in (*RESPONSE_NAMES, K50)]
    ok = res[res["status"] == "ok"]
    assert np.isfinite(ok[cols].to_numpy(float)).all()
    w = np.array([1, 1, 2, 1, 1, 2]) / 8  # series weight 1 each x the feature's, normalised
    rel = np.column_stack([np.abs(ok[c] - targets[c]) / targets[c] for c in cols])
    assert ok["rel_error_weighted"].to_numpy() == pytest.approx(rel @ w, rel=1e-6)
    assert "big:" + K50 in targets and "small:" + K50 in targets
    assert "big:" in out and K50 in out


def _load(tmp_path: Path, target: str, weights=None, method: str = "sequential"):
    from bondcal.study.config import load

    _curves(tmp_path / "tests")
    p = write_study(tmp_path, extra=f'[calibration]\nmethod = "{method}"\n')
    text = p.read_text().replace(VALUES, target)
    if weights is not None:
        text = text.replace("[inverse]\n", f"[inverse]\nweights = {weights}\n")
    p.write_text(text)
    return load(p)


@pytest.mark.parametrize("target, weights, method, words", [
    ('curves = ["tests/*.csv"]\nfeatures = ["crushing_load_N", "secant_stifness_50_N_per_m"]\n', None,
     "sequential", ["target.features", "secant_stifness_50_N_per_m", K50]),
    (f"{VALUES}features = {FEATURES}\n", None, "sequential", ["curves", K50]),
    (f'curves = ["tests/*.csv"]\nfeatures = {FEATURES}\n', [0.5, 0.5], "sequential",
     ["inverse.weights", "3 numbers"]),
    ('curves = ["tests/*.csv"]\nfeatures = ["crushing_load_N", "crushing_load_N"]\n', None, "sequential",
     ["target.features", "once"]),
])
def test_bad_features_are_one_line(tmp_path, target, weights, method, words):
    with pytest.raises(ConfigError) as exc:
        _load(tmp_path, target, weights, method)
    msg = str(exc.value)
    assert "\n" not in msg and "study.toml" in msg
    for w in words:
        assert w in msg


def test_bad_feature_name_exits_2_through_the_cli(tmp_path, capsys):
    _curves(tmp_path / "tests")
    p = _study(tmp_path, 'curves = ["tests/*.csv"]\nfeatures = ["crushing_load"]\n')
    assert main(["run", str(p), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "target.features" in err and "crushing_load_N" in err
    assert not (tmp_path / "store.sqlite").exists() or not (tmp_path / "stages" / "sequential").exists()


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(feats=st.lists(st.sampled_from(FEATURE_NAMES), min_size=1, max_size=len(FEATURE_NAMES), unique=True),
       data=st.data())
def test_weights_are_one_per_feature_normalised(tmp_path_factory, feats, data):
    d = tmp_path_factory.mktemp("w")
    given_w = data.draw(st.none() | st.lists(st.floats(0.1, 10), min_size=len(feats), max_size=len(feats)))
    c = _load(d, f'curves = ["tests/*.csv"]\nfeatures = {json.dumps(feats)}\n', given_w)
    assert c.features == tuple(feats)
    w = np.array(c["inverse"]["weights"])
    assert len(w) == len(feats) and w.sum() == pytest.approx(1.0)
    if given_w is None and len(feats) != 2:
        assert w == pytest.approx(np.full(len(feats), 1 / len(feats)))
    elif given_w is not None:
        assert w == pytest.approx(np.array(given_w) / sum(given_w))


def test_the_default_features_hash_as_a_study_without_the_key(tmp_path):
    """Writing the default ``features`` changes no stage's inputs hash: every stage of a study
    without the key stays done (and its files as they were)."""
    from bondcal.study.config import load
    from bondcal.study.stages import PIPELINE

    a = write_study(tmp_path / "a", extra='[calibration]\nmethod = "sequential"\n')
    b = write_study(tmp_path / "b", extra='[calibration]\nmethod = "sequential"\n')
    b.write_text(b.read_text().replace(VALUES, VALUES + 'features = ["crushing_displacement_m", "crushing_load_N"]\n'))
    ca, cb = load(a), load(b)
    assert cb.features == ca.features == RESPONSE_NAMES
    for stage in PIPELINE:
        up = {n: "x" for n in stage.needs}
        assert stage.inputs_hash(ca, up) == stage.inputs_hash(cb, up), stage.name


# ------------------------------------------------------------------ a packing ensemble ------

def test_an_ensembles_features_are_the_means_of_its_packings(tmp_path):
    """The built-in engine's smallest case on 2 packings: the stored ``features`` are the means of
    the members' own curves' features, their s.d. the sample s.d., and the run's curve file holds
    every member's curve."""
    from bondcal.dem.compression import run_batch
    from bondcal.dem.warm import WARM_MODEL
    from bondcal.study.ensemble import EnsembleSpread, sd_column
    from bondcal.study.run_features import detector, features_of
    from bondcal.study.store import Store

    model = {**WARM_MODEL, "loading.max_travel": 0.6e-3, "packing.ensemble": 2}  # both packings crush
    (r,) = run_batch(model, [{"bond.critical_normal_stress": 5e5}])
    assert r.ok, r.message
    assert len(r.member_curves) == 2
    settings_ = detector("builtin", {}, {**model, **r.point})
    members = [curve_features(t, f, **settings_) for t, f in r.member_curves]
    for name in FEATURE_NAMES:
        v = np.array([m[name] for m in members], float)
        v = v[np.isfinite(v)]
        if v.size:
            assert r.diagnostics["features"][name] == pytest.approx(v.mean(), rel=1e-12)
        if v.size > 1:
            assert r.diagnostics["ensemble_sd_features"][name] == pytest.approx(v.std(ddof=1), rel=1e-9)
    # the ensemble's crushing point is the mean of the members' own curves' crushing points
    assert r.crushing_load_N == pytest.approx(np.mean([m["crushing_load_N"] for m in members]), rel=1e-12)
    got = features_of(r, [K50], settings_, "r")
    assert got[K50] == pytest.approx(r.diagnostics["features"][K50], nan_ok=True)
    spread = EnsembleSpread.from_diagnostics([r.diagnostics], [*RESPONSE_NAMES, K50])
    assert spread.n[0] == 2
    assert spread.columns()[sd_column(K50)][0] == pytest.approx(r.diagnostics["ensemble_sd_features"][K50],
                                                                   nan_ok=True)
    with Store.open(tmp_path) as store:
        (planned,) = store.plan("s", [r.point], "h", {})
        store.record([(planned.run_key, r)])
    with np.load(tmp_path / "curves" / f"{planned.run_key}.npz") as z:
        assert {"travel_m", "force_top_N", "force_bottom_N"} <= set(z.files)
        for k, (t, f) in enumerate(r.member_curves):
            assert np.array_equal(z[f"member_travel_m_{k}"], t)
            assert np.array_equal(z[f"member_force_top_N_{k}"], f)


def test_a_run_without_a_curve_gives_its_crushing_point_only_and_says_so():
    from bondcal.core.errors import InputFileError
    from bondcal.core.results import RunResult
    from bondcal.study.run_features import features_of

    r = RunResult(point={}, status="ok", crushing_displacement_m=4.5e-4, crushing_load_N=58.0)
    settings_ = {"drop_fraction": 0.3, "contact_threshold_N": 0.05}
    assert features_of(r, list(RESPONSE_NAMES), settings_, "sequential-007") == r.responses()
    with pytest.raises(InputFileError) as exc:
        features_of(r, [*RESPONSE_NAMES, K50], settings_, "sequential-007")
    assert "\n" not in str(exc.value) and "sequential-007" in str(exc.value) and K50 in str(exc.value)


def test_the_report_tables_every_fitted_feature_against_its_target(done, tmp_path):
    """The calibrated-responses table of a study fitting the secant stiffness: it listed the
    crushing point only (the third fitted column was left out)."""
    import shutil

    e = tmp_path / "study"
    shutil.copytree(done[0], e)
    assert main(["report", str(e)]) == 0
    t = pd.read_csv(e / "report" / "tables" / "calibrated_responses.csv").set_index("response")
    doc = json.loads((e / "stages" / "targets" / "targets.json").read_text())
    best = json.loads((e / "stages" / "sequential" / "best.json").read_text())
    assert list(t.index) == ["crushing_displacement_m", "crushing_load_N", K50]
    assert t.loc[K50, "target"] == pytest.approx(doc[K50]) and t.loc[K50, "DEM"] == pytest.approx(best["responses"][K50])
    assert "N/m" in t.loc[K50, "label"]


def test_a_series_row_is_shown_in_its_features_display_unit():
    """A table of one response per row (``row_key``): a series' row ``<series>:<feature>`` was
    shown in SI under a label in mm ("s2.0-2.5: Y1 displacement (mm)  0.0002378")."""
    from bondcal.report.tables import Table, series_label

    u = 0.2378e-3  # m
    rows = [{"response": f"{s}:crushing_displacement_m", "label": series_label(f"{s}:crushing_displacement_m"),
             "target": u} for s in ("s2.0-2.5", "big")]
    text = Table("t", "t", pd.DataFrame(rows), row_key="response").to_text()
    assert "(mm)" in text and f"{u * 1e3:.4g}" in text and f"{u:.4g}" not in text


def test_the_advisor_weighs_every_fitted_feature_of_a_candidate_test(done, tmp_path):
    """A study fitting the secant stiffness: a candidate test measures it too, so its
    sensitivities and noise take it (the advisor took the crushing point only)."""
    import shutil

    from bondcal.inference.advisor import step_points
    from bondcal.inference.loggp import Box
    from bondcal.study.store import Store

    e = tmp_path / "study"
    shutil.copytree(done[0], e)
    assert main(["advise", str(e)]) == 0
    doc = json.loads((e / "advice" / "advice.json").read_text())
    post = json.loads((e / "stages" / "uncertainty" / "posterior.json").read_text())
    assert doc["noise_rel_sd"][K50] == pytest.approx(post["diagnostics"]["obs_rel_sd"][K50])
    box = Box.from_dict(post["box"])
    _, steps = step_points(box.encode(np.array([[post["median"][k] for k in post["factors"]]]))[0], doc["step"])
    assert doc["candidates"]
    with Store.open(e, readonly=True) as store:
        for c in doc["candidates"]:  # its K50 row: the differences of ln K50 measured on its stored curves
            runs = [store.result(k) for k in store.runs(f"advise@{c['name']}")["run_key"]]
            ln_k50 = np.log([curve_features(r.travel_m, r.force_top_N)[K50] for r in runs])
            J = np.array(c["jacobian"])
            assert J.shape == (3, len(post["factors"]))
            np.testing.assert_allclose(J[2], (ln_k50[1:] - ln_k50[0]) / steps, rtol=1e-6, atol=1e-9)


def test_the_run_summary_prints_no_unit_1_after_a_fraction():
    """The post-peak drop is a fraction: ``bondcal run`` printed ``post_peak_drop 0.4485 1``."""
    from bondcal.commands.run import _responses_text

    text = _responses_text({"crushing_load_N": 48.9, "post_peak_drop": 0.4485, K50: 1.0e5})
    assert text.endswith(f"post_peak_drop {0.4485:.4g}, {K50} {1.0e5:.4g} N/m")

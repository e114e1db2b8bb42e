"""PSO-BP surrogate, its baselines, the comparison and the model files."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.core.errors import ConfigError, InputFileError
from bondcal.surrogate import (
    KINDS,
    BPRegressor,
    GPRegressor,
    PSOBPRegressor,
    QuadraticRSM,
    compare_surrogates,
    load_surrogate,
    make_surrogate,
    network,
    pso,
    save_surrogate,
)
from bondcal.surrogate.data import split_sizes
from bondcal.surrogate.psobp import hidden_sizes, train_network

FACTORS = ["a", "b", "c", "d"]
RESPONSES = ["y1", "y2"]


def true_function(x: np.ndarray) -> np.ndarray:
    """A smooth nonlinear map of 4 inputs in [0, 1] to 2 positive responses."""
    a, b, c, d = x.T
    y1 = 1 + 0.6 * a + 0.4 * b**2 + 0.3 * a * c + 0.2 * np.sin(np.pi * d)
    y2 = np.exp(0.5 * a - 0.3 * b) + 0.5 * c * d + 0.3 * np.cos(1.5 * c)
    return np.column_stack([y1, y2])


def grid(levels: int = 4) -> np.ndarray:
    g = np.linspace(0.0, 1.0, levels)
    return np.array(np.meshgrid(g, g, g, g, indexing="ij")).reshape(4, -1).T


@pytest.fixture(scope="module")
def data():
    X = grid()
    return X, true_function(X)


@pytest.fixture(scope="module")
def psobp(data):
    X, Y = data
    return PSOBPRegressor(seed=0).fit(X, Y, FACTORS, RESPONSES, ["-"] * 4, ["m", "N"])


# -- network -------------------------------------------------------------------------------------
@settings(max_examples=15, deadline=None)
@given(i=st.integers(1, 5), j=st.integers(1, 8), k=st.integers(1, 3), seed=st.integers(0, 10_000))
def test_jacobian_matches_finite_differences(i, j, k, seed):
    rng = np.random.default_rng(seed)
    theta = rng.normal(size=network.n_weights(i, j, k))
    X = rng.uniform(-1, 1, (5, i))
    Y, J = network.jacobian(theta, X, j, k)
    assert J.shape == (5 * k, theta.size)
    np.testing.assert_allclose(Y, network.forward(theta, X, j, k))
    h = 1e-6
    for d in range(theta.size):
        tp, tm = theta.copy(), theta.copy()
        tp[d] += h
        tm[d] -= h
        fd = (network.forward(tp, X, j, k) - network.forward(tm, X, j, k)).ravel() / (2 * h)
        np.testing.assert_allclose(J[:, d], fd, atol=1e-6)


def test_batched_forward_equals_one_by_one():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(7, network.n_weights(4, 6, 2)))
    X = rng.uniform(-1, 1, (11, 4))
    batch = network.forward(P, X, 6, 2)
    for p in range(7):
        np.testing.assert_allclose(batch[p], network.forward(P[p], X, 6, 2), rtol=1e-12, atol=1e-12)


def test_mapminmax_maps_to_unit_interval_and_back(data):
    X, _ = data
    s = network.MinMaxScaling.fit(X * 1e10)
    S = s.forward(X * 1e10)
    assert S.min() == pytest.approx(-1.0) and S.max() == pytest.approx(1.0)
    np.testing.assert_allclose(s.inverse(S), X * 1e10, rtol=1e-12)


# -- PSO -----------------------------------------------------------------------------------------
def test_pso_finds_minimum_inside_bounds_and_is_seeded():
    def sphere(P):
        return np.sum((P - 0.3) ** 2, axis=1)

    r1 = pso.minimize(sphere, -np.ones(3), np.ones(3), n_particles=20, n_iterations=80, seed=5)
    r2 = pso.minimize(sphere, -np.ones(3), np.ones(3), n_particles=20, n_iterations=80, seed=5)
    assert r1.fun < 1e-6
    np.testing.assert_allclose(r1.x, 0.3, atol=1e-3)
    assert np.array_equal(r1.x, r2.x) and np.array_equal(r1.history, r2.history)
    assert np.all(np.diff(r1.history) <= 0)
    assert len(r1.history) == 81
    assert np.all(r1.personal_best >= -1) and np.all(r1.personal_best <= 1)
    # the optimum outside the box: the swarm ends on the wall
    r3 = pso.minimize(lambda P: np.sum((P - 3.0) ** 2, axis=1), -np.ones(2), np.ones(2), seed=0)
    np.testing.assert_allclose(r3.x, 1.0)


# -- PSO-BP ----------------------------------------------------------------------------------------
def test_split_is_the_papers_180_38_38(psobp):
    assert split_sizes(256, (0.7, 0.15, 0.15)) == (180, 38, 38)
    s = psobp.split_
    assert [len(s[k]) for k in ("train", "validation", "test")] == [180, 38, 38]
    assert sorted(np.concatenate(list(s.values()))) == list(range(256))


def test_psobp_fits_smooth_function_r_above_099(psobp):
    m = psobp.metrics_
    assert m["R"]["test"] >= 0.99
    for name in RESPONSES:
        assert m["R_by_output"]["test"][name] >= 0.99
    assert psobp.pso_history_.shape == (101,)
    assert psobp.weights_.size == network.n_weights(4, 10, 2)
    assert len(m["relative_error_pct"]["test"]["y1"]) == 38


def test_psobp_fits_noisy_function(data):
    X, Y = data
    noisy = Y * (1 + 0.01 * np.random.default_rng(3).normal(size=Y.shape))
    m = PSOBPRegressor(seed=1, max_epochs=200).fit(X, noisy)
    assert m.metrics_["R"]["test"] >= 0.99
    assert min(m.metrics_["R_by_output"]["test"].values()) >= 0.98


def test_same_seed_same_network_other_seed_other_network(data):
    X, Y = data
    kw = dict(hidden=5, pso_iterations=20, max_epochs=30)
    a = PSOBPRegressor(seed=4, **kw).fit(X, Y)
    b = PSOBPRegressor(seed=4, **kw).fit(X, Y)
    c = PSOBPRegressor(seed=5, **kw).fit(X, Y)
    assert np.array_equal(a.weights_, b.weights_)
    assert np.array_equal(a.split_["test"], b.split_["test"])
    assert not np.array_equal(a.weights_, c.weights_)


def test_early_stopping_keeps_best_validation_weights(psobp):
    rec = psobp.train_record_
    X, Y = psobp.X_train_, psobp.Y_train_
    sx, sy = psobp.scaling_["input"], psobp.scaling_["output"]
    v = psobp.split_["validation"]
    vmse = np.mean((network.forward(psobp.weights_, sx.forward(X[v]), 10, 2) - sy.forward(Y[v])) ** 2)
    assert vmse == pytest.approx(min(rec.vperf), rel=1e-9)
    assert rec.vperf[rec.best_epoch] == min(rec.vperf)
    if rec.stop == "validation_stop":
        assert len(rec.vperf) - 1 - rec.best_epoch == 6


def test_pso_start_beats_random_start_on_average_under_a_short_budget(data):
    """Cheap version of the benchmark's ``psoinit`` figure: mean final training MSE over 4 seeds
    with 60 LM epochs. With full training the advantage depends on the map (see
    docs/surrogate.md): clear on a rougher map, absent on this smooth one."""
    X, Y = data
    kw = dict(hidden=6, pso_iterations=40, max_epochs=60)
    pso_mse, rnd_mse = [], []
    for seed in range(4):
        for use, out in ((True, pso_mse), (False, rnd_mse)):
            m = PSOBPRegressor(seed=seed, use_pso=use, **kw).fit(X, Y)
            out.append(m.train_record_.perf[m.train_record_.best_epoch])
    assert np.mean(pso_mse) < np.mean(rnd_mse)


def test_gradient_descent_trainer_reduces_error(data):
    X, Y = data
    m = PSOBPRegressor(trainer="gd", learning_rate=0.3, hidden=6, pso_iterations=10, max_epochs=200, max_fail=1000).fit(X, Y)
    rec = m.train_record_
    assert rec.perf[-1] < rec.perf[0]
    assert m.metrics_["R"]["all"] > 0.9


def test_hidden_auto_tries_eq4_sizes_and_keeps_lowest_validation_error(data):
    X, Y = data
    m = PSOBPRegressor(hidden="auto", pso_particles=8, pso_iterations=5, max_epochs=15).fit(X, Y)
    t = m.hidden_trials_
    expected = [round(math.sqrt(4 + 2) + z) for z in range(1, 11)]
    assert list(t["hidden"]) == expected == [j for _, j in hidden_sizes(4, 2)]
    chosen = t[t["chosen"]]
    assert len(chosen) == 1
    assert chosen["mse_validation"].iloc[0] == t["mse_validation"].min()
    assert m.hidden_ == chosen["hidden"].iloc[0]
    g = PSOBPRegressor(hidden="auto", trainer="gd", learning_rates=(0.1, 0.3), pso_particles=4,
                       pso_iterations=2, max_epochs=3).fit(X, Y)
    assert len(g.hidden_trials_) == 20 and set(g.hidden_trials_["learning_rate"]) == {0.1, 0.3}


def test_train_network_without_validation_runs_all_epochs():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (30, 2))
    T = np.sin(X[:, :1]) * X[:, 1:]
    empty = (np.empty((0, 2)), np.empty((0, 1)))
    theta, rec = train_network(network.nguyen_widrow(2, 4, 1, rng), {"train": (X, T), "validation": empty, "test": empty}, 4, max_epochs=20)
    assert rec.best_epoch == len(rec.perf) - 1
    assert rec.perf[-1] < rec.perf[0]


# -- baselines -------------------------------------------------------------------------------------
def test_rsm_reproduces_an_exact_quadratic():
    X = grid(3) * 10 + 5
    y = 2 + X[:, 0] - 0.5 * X[:, 1] * X[:, 2] + 0.1 * X[:, 3] ** 2
    m = QuadraticRSM().fit(X, y)
    Xq = np.random.default_rng(0).uniform(5, 15, (20, 4))
    yq = 2 + Xq[:, 0] - 0.5 * Xq[:, 1] * Xq[:, 2] + 0.1 * Xq[:, 3] ** 2
    np.testing.assert_allclose(m.predict(Xq)[:, 0], yq, rtol=1e-9)


def test_gp_interpolates_and_bp_is_the_network_without_pso(data):
    X, Y = data
    gp = GPRegressor().fit(X[::3], Y[::3])
    assert np.max(np.abs(gp.predict(X) - Y) / Y) < 0.02
    bp = BPRegressor(hidden=4, max_epochs=10)
    assert bp.use_pso is False and bp.kind == "bp"
    bp.fit(X, Y)
    assert bp.pso_history_ is None


def test_compare_surrogates_scores_and_picks_best():
    X = grid(3)
    Y = np.column_stack([1 + X[:, 0] + X[:, 1] * X[:, 2], 2 + X[:, 3] ** 2])
    t = compare_surrogates(X, Y, kinds=("gp", "rsm", "bp"), k=3, seed=0,
                           params={"bp": {"hidden": 3, "max_epochs": 20}})
    assert list(t.index) == ["gp", "rsm", "bp"]
    assert t.attrs["best"] == t["score"].idxmin() and t.loc[t.attrs["best"], "best"]
    assert t.loc["rsm", "score"] < 1e-8  # the data are exactly quadratic
    assert {"R", "R_Y1", "RMSE_Y2", "MAPE_pct_Y1", "fit_seconds"} <= set(t.columns)


# -- model files -----------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", list(KINDS))
def test_json_round_trip_gives_identical_predictions(kind, data, psobp, tmp_path):
    X, Y = data
    if kind == "pso-bp":
        m = psobp
    else:
        params = {"hidden": 4, "max_epochs": 20} if kind == "bp" else {}
        m = make_surrogate(kind, **params).fit(X[::2], Y[::2], FACTORS, RESPONSES)
    path = save_surrogate(m, tmp_path / f"{kind}.json")
    doc = json.loads(path.read_text())
    assert doc["format"] == "bondcal-surrogate" and doc["version"] == 1 and doc["kind"] == kind
    m2 = load_surrogate(path)
    Xq = np.random.default_rng(2).uniform(0, 1, (40, 4))
    assert np.array_equal(m.predict(Xq), m2.predict(Xq))
    assert m2.factor_names_ == m.factor_names_ and m2.response_units_ == m.response_units_
    assert type(m2) is type(m) and m2.get_params() == m.get_params()


def test_loading_foreign_or_other_version_files_fails_in_one_line(psobp, tmp_path):
    doc = json.loads(save_surrogate(psobp, tmp_path / "m.json").read_text())
    (tmp_path / "v2.json").write_text(json.dumps({**doc, "version": 2}))
    (tmp_path / "other.json").write_text(json.dumps({"format": "keras", "weights": []}))
    (tmp_path / "junk.json").write_text("not json {")
    for name, words in (("v2.json", "version 2"), ("other.json", "not a bondcal surrogate"),
                        ("junk.json", "not JSON"), ("missing.json", "Cannot read")):
        with pytest.raises(InputFileError) as exc:
            load_surrogate(tmp_path / name)
        assert words in str(exc.value) and "\n" not in str(exc.value)


def _with(doc: dict, path: tuple, value) -> dict:
    """A copy of ``doc`` with the leaf at ``path`` (keys and list indices) set to ``value``."""
    doc = json.loads(json.dumps(doc))
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


@pytest.mark.parametrize("path", [("state", "weights", 0), ("data", "X", 3, 1), ("data", "input_min", 0),
                                  ("state", "split", "train", 0), ("state", "scaling", "output", "max", 1)])
@pytest.mark.parametrize("value", [True, False, "0.5"])
def test_a_number_written_as_a_bool_or_a_string_is_refused(psobp, tmp_path, path, value):
    """numpy reads true as 1.0, false as 0.0 and "0.5" as 0.5: such a file was used as if it held
    those numbers (a weight, a training run, a row of the split)."""
    doc = json.loads(save_surrogate(psobp, tmp_path / "m.json").read_text())
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_with(doc, path, value)))
    with pytest.raises(InputFileError) as exc:
        load_surrogate(bad)
    field = ".".join(k for k in path if isinstance(k, str))
    assert f"'{field}' must hold numbers only" in str(exc.value) and str(bad) in str(exc.value)
    assert json.dumps(value) in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("kind", ["rsm", "pso-bp"])
@pytest.mark.parametrize("edit", ["min above max", "min is max", "a run outside the range", "a narrower range",
                                  "a constant column"])
@pytest.mark.parametrize("side", ["input", "output"])
def test_a_data_range_that_is_not_the_range_of_the_runs_is_refused(data, psobp, tmp_path, kind, edit, side):
    """data.input_min/max is invert's search box and data.output_min/max the range its targets are
    checked against: a file whose range was not its runs' (min above max, a run outside it) was
    searched as given, exit 0."""
    model = psobp if kind == "pso-bp" else QuadraticRSM().fit(*data, FACTORS, RESPONSES)
    doc = json.loads(save_surrogate(model, tmp_path / "m.json").read_text())
    runs = "X" if side == "input" else "Y"
    col = np.array(doc["data"][runs])[:, 1]
    lo, hi = float(col.min()), float(col.max())
    if edit == "min above max":
        doc = _with(doc, ("data", f"{side}_min", 1), hi + 1.0)
    elif edit == "min is max":
        doc = _with(doc, ("data", f"{side}_max", 1), lo)
    elif edit == "a run outside the range":
        doc = _with(doc, ("data", runs, 0, 1), hi + 10 * (hi - lo))
    elif edit == "a narrower range":
        doc = _with(doc, ("data", f"{side}_max", 1), (lo + hi) / 2)
    else:
        doc["data"][runs] = [row[:1] + [lo] + row[2:] for row in doc["data"][runs]]
        doc = _with(doc, ("data", f"{side}_max", 1), lo)  # consistent with its runs, but constant
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(InputFileError) as exc:
        load_surrogate(bad)
    name = (FACTORS if side == "input" else RESPONSES)[1]
    assert f"'data.{side}_min/max' of '{name}'" in str(exc.value) and str(bad) in str(exc.value)


@pytest.mark.parametrize("kind, key", [("pso-bp", "weights"), ("rsm", "coef")])
@pytest.mark.parametrize("scale", [1e300, -1e300, 1e6])
def test_a_model_that_predicts_far_outside_its_own_runs_is_refused(data, psobp, tmp_path, kind, key, scale):
    """Weights or coefficients scaled by 1e300 still predict finite values at the corners of the
    box: invert printed candidates predicting -1.9e300 (with numpy overflow warnings), exit 0."""
    model = psobp if kind == "pso-bp" else QuadraticRSM().fit(*data, FACTORS, RESPONSES)
    doc = json.loads(save_surrogate(model, tmp_path / "m.json").read_text())
    doc["state"][key] = (np.asarray(doc["state"][key]) * scale).tolist()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(InputFileError) as exc:
        load_surrogate(bad)
    assert str(bad) in str(exc.value) and "training run" in str(exc.value) and "damaged" in str(exc.value)
    assert any(f"predicts {r} = " in str(exc.value) for r in RESPONSES)


@pytest.mark.parametrize("kind, side", [("pso-bp", "input"), ("pso-bp", "output"), ("rsm", "input"), ("gp", "input")])
@pytest.mark.parametrize("end, value", [("max", 1e308), ("min", -1e308), ("max", 2.0)])
def test_a_scaling_that_is_not_the_range_of_the_runs_is_refused(data, psobp, tmp_path, kind, side, end, value):
    """Every kind scales by the range of all its runs. An input scaling of 1e308 mapped every run
    to -1: invert searched a flat surface and printed 20 %-off candidates, exit 0."""
    X, Y = data
    model = {"pso-bp": psobp, "rsm": QuadraticRSM(), "gp": GPRegressor(seed=0)}[kind]
    if kind != "pso-bp":
        model.fit(X[::3], Y[::3], FACTORS, RESPONSES)
    doc = json.loads(save_surrogate(model, tmp_path / "m.json").read_text())
    assert doc["state"]["scaling"][side]["min"] == doc["data"][f"{side}_min"]  # what a fit writes
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_with(doc, ("state", "scaling", side, end, 0), value)))
    with pytest.raises(InputFileError) as exc:
        load_surrogate(bad)
    assert f"'state.scaling.{side}' is not the range" in str(exc.value) and str(bad) in str(exc.value)


def test_a_version_written_as_true_is_not_version_1(psobp, tmp_path):
    doc = json.loads(save_surrogate(psobp, tmp_path / "m.json").read_text())
    (tmp_path / "bad.json").write_text(json.dumps({**doc, "version": True}))
    with pytest.raises(InputFileError, match="version True"):
        load_surrogate(tmp_path / "bad.json")


def test_unknown_kind_and_parameter_are_named():
    with pytest.raises(ConfigError, match="Did you mean 'rsm'"):
        make_surrogate("rms")
    with pytest.raises(ConfigError, match="hiden"):
        make_surrogate("pso-bp", hiden=3)
    with pytest.raises(ConfigError, match="trainer"):
        PSOBPRegressor(trainer="adam").fit(grid(2), grid(2)[:, :1] + 1)


def test_predict_before_fit_refuses():
    from sklearn.exceptions import NotFittedError

    with pytest.raises(NotFittedError):
        PSOBPRegressor().predict(np.zeros((1, 4)))


# -- CLI -------------------------------------------------------------------------------------------
def _write(tmp_path, df, name="runs.csv"):
    p = tmp_path / name
    df.to_csv(p, index=False)
    return p


def test_cli_train_rsm_json_and_plots(data, tmp_path, capsys):
    X, Y = data
    df = pd.DataFrame(np.column_stack([X, Y]), columns=FACTORS + RESPONSES)
    p = _write(tmp_path, df)
    rc = main(["train", str(p), "--factors", "a,b,c,d", "--responses", "y1,y2", "--model", "rsm",
               "--out", str(tmp_path / "m.json"), "--json", "--plot", str(tmp_path / "plots")])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "rsm" and out["metrics"]["n"]["all"] == 256
    assert (tmp_path / "plots" / "regression.png").stat().st_size > 0
    assert (tmp_path / "plots" / "relative_error.svg").stat().st_size > 0
    assert load_surrogate(tmp_path / "m.json").kind == "rsm"


def test_cli_train_network_text_and_convergence_plot(data, tmp_path, capsys):
    X, Y = data
    df = pd.DataFrame(np.column_stack([X, Y]), columns=FACTORS + RESPONSES)
    p = _write(tmp_path, df.iloc[::3])
    rc = main(["train", str(p), "--factors", "a,b,c,d", "--responses", "y1,y2", "--hidden", "4",
               "--out", str(tmp_path / "m.json")])
    assert rc == 0
    out = capsys.readouterr().out
    assert "pso-bp surrogate" in out and "validation" in out and "4-4-2" in out
    from bondcal.surrogate.plots import convergence_plot

    (png,) = convergence_plot(load_surrogate(tmp_path / "m.json"), tmp_path / "pl" / "conv", formats=("png",))
    assert png.suffix == ".png" and png.stat().st_size > 0


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda df: df.assign(a=df["a"].astype(object).where(df.index != 3, "abc")), ["a", "abc", "row 5"]),
        (lambda df: df.assign(y1=df["y1"].where(df.index != 7)), ["y1", "row 9", "empty"]),
        (lambda df: df.assign(b=1.0), ["'b'", "constant"]),
        (lambda df: df.iloc[[0, 85, 170]], ["3 runs", "needs at least 4"]),
        (lambda df: df.drop(columns="c"), ["'c'", "missing"]),
    ],
)
def test_cli_train_bad_input_exits_2_with_one_line(edit, words, data, tmp_path, capsys):
    X, Y = data
    df = edit(pd.DataFrame(np.column_stack([X, Y]), columns=FACTORS + RESPONSES))
    p = _write(tmp_path, df)
    rc = main(["train", str(p), "--factors", "a,b,c,d", "--responses", "y1,y2", "--out", str(tmp_path / "m.json")])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert err.startswith("bondcal train: error: ") and "\n" not in err
    assert "runs.csv" in err
    for w in words:
        assert w in err


def test_cli_train_bad_hidden_exits_2(tmp_path, capsys):
    p = _write(tmp_path, pd.DataFrame({"a": [1.0, 2.0], "y": [1.0, 3.0]}))
    assert main(["train", str(p), "--factors", "a", "--responses", "y", "--hidden", "zero"]) == 2
    assert "--hidden" in capsys.readouterr().err


def test_cli_train_auto_compares_and_keeps_best(tmp_path, capsys):
    X = grid(3)
    Y = np.column_stack([1 + X[:, 0] + X[:, 1] * X[:, 2], 2 + X[:, 3] ** 2])
    p = _write(tmp_path, pd.DataFrame(np.column_stack([X, Y]), columns=FACTORS + RESPONSES))
    rc = main(["train", str(p), "--factors", "a,b,c,d", "--responses", "y1,y2", "--model", "auto",
               "--hidden", "3", "--folds", "3", "--out", str(tmp_path / "m.json"), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    table = {row["kind"]: row["score"] for row in out["comparison"]["table"]}
    assert set(table) == {"pso-bp", "bp", "gp", "rsm"}
    assert out["kind"] == out["comparison"]["best"] == min(table, key=table.get)
    assert load_surrogate(tmp_path / "m.json").kind == out["kind"]


def test_bp_takes_pso_bp_parameters_without_pso():
    from sklearn.base import clone

    from bondcal.surrogate import BPRegressor, PSOBPRegressor

    pso, bp = PSOBPRegressor().get_params(), BPRegressor().get_params()
    assert set(pso) == set(bp) and {k for k in pso if pso[k] != bp[k]} == {"use_pso"}
    assert bp["use_pso"] is False and clone(BPRegressor(hidden=4)).get_params()["hidden"] == 4


def test_r_of_fewer_than_three_points_is_undefined_not_plus_or_minus_one():
    from bondcal.surrogate.base import pearson_r

    rng = np.random.default_rng(0)
    for _ in range(5):  # two points correlate perfectly whatever they are
        a, b = rng.normal(size=2), rng.normal(size=2)
        assert abs(np.corrcoef(a, b)[0, 1]) == pytest.approx(1.0) and pearson_r(a, b) is None
    a = rng.normal(size=20)
    assert pearson_r(a, 2 * a + 1) == pytest.approx(1.0) and pearson_r(a, np.zeros(20)) is None


def test_a_gp_is_sized_before_its_n_by_n_matrices_are_allocated(tmp_path, capsys, monkeypatch):
    """train --model gp on a table of 20000 runs was a MemoryError traceback (a 3 GiB kernel
    matrix); the runs are counted against BONDCAL_MAX_GP_RUNS first."""
    monkeypatch.setenv("BONDCAL_MAX_GP_RUNS", "50")
    X = np.random.default_rng(0).uniform(0, 1, (51, 4))
    df = pd.DataFrame(np.column_stack([X, true_function(X)]), columns=FACTORS + RESPONSES)
    argv = ["train", "", "--factors", ",".join(FACTORS), "--responses", ",".join(RESPONSES), "--model", "gp",
            "--out", str(tmp_path / "m.json")]
    argv[1] = str(_write(tmp_path, df))
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "51 runs" in err and "BONDCAL_MAX_GP_RUNS" in err and argv[1] in err and err.count("\n") == 1, err
    argv[1] = str(_write(tmp_path, df.iloc[:50], "fifty.csv"))
    assert main(argv) == 0  # at the limit: fitted


def test_a_network_too_large_for_the_memory_limit_is_refused_before_training(monkeypatch):
    """3000 factor columns asked Levenberg-Marquardt for 30021 x 30021 matrices: a MemoryError
    traceback after 30 s of swarm. The largest network of the fit is sized first."""
    i, h, k, n = 40, 10, 1, 40
    D = h * i + h + k * h + k  # weights and thresholds of an i-h-k network
    monkeypatch.setenv("BONDCAL_MAX_MEMORY", str(int(8 * D * D)))  # not even one D x D matrix of float64 fits twice
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 1, (n, i))
    Y = X[:, :1] + X[:, 1:2] ** 2
    with pytest.raises(ConfigError) as exc:
        PSOBPRegressor(hidden=h, pso_particles=4, pso_iterations=2, max_epochs=3).fit(X, Y, source="wide.csv")
    assert f"{i}-{h}-{k} network has {D} weights" in str(exc.value) and "BONDCAL_MAX_MEMORY" in str(exc.value)
    assert "wide.csv" in str(exc.value) and "--trainer gd" in str(exc.value)
    m = PSOBPRegressor(hidden=h, trainer="gd", pso_particles=4, pso_iterations=2, max_epochs=3).fit(X, Y)
    assert m.weights_.size == D  # gradient descent keeps no D x D matrix: it trains under the same limit


def _in_a_child(code: str, tmp_path) -> subprocess.CompletedProcess:
    """``code`` run by a fresh interpreter on this bondcal under a 2 GiB address space."""
    import os
    import resource
    import sys
    from pathlib import Path

    import bondcal

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (2 * 1024**3, 2 * 1024**3))

    env = dict(os.environ, PYTHONPATH=str(Path(bondcal.__file__).parents[1]))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path,
                          preexec_fn=limit, timeout=120)


def test_the_terms_of_a_quadratic_are_counted_before_they_are_built(tmp_path):
    """An RSM of 20000 factors (a wide table, or a model.json that says so) built its 200 million
    terms before comparing their count: a MemoryError (or minutes) instead of one line."""
    i = 20000
    rows = np.random.default_rng(0).uniform(0, 1, (3, i))
    (tmp_path / "wide.csv").write_text(",".join(f"f{j}" for j in range(i)) + ",y\n"
                                       + "".join(",".join(f"{v:.3f}" for v in r) + f",{r[0]:.3f}\n" for r in rows))
    doc = json.loads(json.dumps(_doc_rsm()))
    X = [[0.0] * i, [1.0] * i]
    doc["data"].update(factor_names=[f"f{j}" for j in range(i)], factor_units=[""] * i, n_samples=2, X=X,
                       Y=[[1.0], [2.0]], response_names=["y"], response_units=[""], input_min=X[0], input_max=X[1],
                       output_min=[1.0], output_max=[2.0])
    doc["state"]["scaling"]["input"] = {"min": X[0], "max": X[1]}
    (tmp_path / "model.json").write_text(json.dumps(doc))
    code = ("import sys\nfrom bondcal.core.errors import InputFileError\n"
            "from bondcal.surrogate import load_surrogate, make_surrogate\nimport numpy as np\n"
            "A = np.loadtxt('wide.csv', delimiter=',', skiprows=1)\n"
            "for job in ('fit', 'load'):\n"
            "    try:\n"
            "        make_surrogate('rsm').fit(A[:, :-1], A[:, -1:], source='wide.csv') if job == 'fit' "
            "else load_surrogate('model.json')\n"
            "    except InputFileError as exc:\n"
            "        print(job, exc)\n")
    p = _in_a_child(code, tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    n_terms = 1 + 2 * i + i * (i - 1) // 2
    assert f"fit wide.csv has 3 runs; a quadratic surface in {i} factors needs at least {n_terms}." in p.stdout
    assert f"load model.json: not a usable bondcal surrogate: 'state.terms' must be the {n_terms} terms" in p.stdout


def _doc_rsm() -> dict:
    from bondcal.surrogate.serialize import surrogate_to_dict

    X = grid(3)
    return surrogate_to_dict(QuadraticRSM().fit(X, true_function(X)[:, :1], FACTORS, ["y"]))


@settings(max_examples=30, deadline=None)
@given(exponent=st.integers(min_value=-300, max_value=300), seed=st.integers(0, 2**16))
def test_pearson_r_does_not_depend_on_the_unit(exponent, seed):
    """The R of train's metrics was NaN, with a numpy RuntimeWarning, for responses in units of
    1e-300 (their squares underflowed), although a fit in other units has R close to 1."""
    import warnings

    from bondcal.surrogate.base import pearson_r

    rng = np.random.default_rng(seed)
    t = rng.uniform(1, 2, 20)
    y = t + rng.normal(0, 0.05, 20)
    s = 10.0**exponent
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = pearson_r(t * s, y * s)
    assert r == pytest.approx(pearson_r(t, y), abs=1e-9)


@pytest.mark.parametrize("edit, words", [
    ({"epochs": [1.0]}, "'state.train_record.epochs' is not a key of a training record"),
    ({"perf": "low"}, "'state.train_record.perf' must be a list of numbers"),
    ({"vperf": [True]}, "'state.train_record.vperf' must be a list of numbers"),
    ({"best_epoch": -1}, "'state.train_record.best_epoch' must be a whole number"),
    ({"stop": 3}, "'state.train_record.stop' must be a string"),
])
def test_a_training_record_with_an_unknown_key_or_kind_is_refused_naming_it(psobp, tmp_path, edit, words):
    """An unknown key of state.train_record gave a line quoting the record constructor's TypeError
    ("unexpected keyword argument"), naming no field; a string there was plotted by the report."""
    doc = json.loads(save_surrogate(psobp, tmp_path / "m.json").read_text())
    doc["state"]["train_record"].update(edit)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(InputFileError) as exc:
        load_surrogate(bad)
    assert words in str(exc.value) and str(bad) in str(exc.value) and "\n" not in str(exc.value)

"""Inverse calibration on a trained surrogate (paper eq. 7, Table 6)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bondcal.cli import main
from bondcal.core.errors import ConfigError
from bondcal.doe.objective import weighted_relative_error
from bondcal.inference.calibrate import CalibrationWarning, invert
from bondcal.surrogate import PSOBPRegressor, QuadraticRSM, save_surrogate

FACTORS = ["a", "b", "c", "d"]
RESPONSES = ["y1", "y2"]


def true_function(x: np.ndarray) -> np.ndarray:
    a, b, c, d = np.atleast_2d(x).T
    y1 = 1 + 0.6 * a + 0.4 * b**2 + 0.3 * a * c + 0.2 * np.sin(np.pi * d)
    y2 = np.exp(0.5 * a - 0.3 * b) + 0.5 * c * d + 0.3 * np.cos(1.5 * c)
    return np.column_stack([y1, y2])


@pytest.fixture(scope="module")
def model():
    g = np.linspace(0.0, 1.0, 4)
    X = np.array(np.meshgrid(g, g, g, g, indexing="ij")).reshape(4, -1).T
    return PSOBPRegressor(seed=0, max_epochs=300).fit(X, true_function(X), FACTORS, RESPONSES, None, ["m", "N"])


TARGET = true_function(np.array([0.3, 0.6, 0.4, 0.7]))[0]
TARGETS = {"y1": float(TARGET[0]), "y2": float(TARGET[1])}


@pytest.fixture(scope="module")
def result(model):
    return invert(model, TARGETS, n_candidates=5, seed=0)


def test_candidates_meet_targets_on_the_true_function(result):
    c = result.candidates
    assert len(c) == 5
    true_err = weighted_relative_error(true_function(c[FACTORS].to_numpy()), TARGET) * 100
    assert np.all(true_err < 1.0)
    assert np.all(c["error_pct"] < 0.1)  # on the surrogate itself


def test_candidates_are_distinct_ordered_and_inside_the_box(result):
    c = result.candidates
    assert list(c.index) == [1, 2, 3, 4, 5]
    assert np.all(np.diff(c["error_pct"]) >= 0)
    U = c[FACTORS].to_numpy() * 2 - 1  # coded units: the training range is [0, 1]
    d = np.linalg.norm(U[:, None] - U[None], axis=2)
    assert np.all(d[np.triu_indices(5, 1)] >= 0.1 - 1e-12)
    assert np.all((c[FACTORS] >= 0) & (c[FACTORS] <= 1))


def test_reported_errors_are_eq7(result, model):
    c = result.candidates
    Y = model.predict(c[FACTORS].to_numpy())
    np.testing.assert_allclose(c[RESPONSES].to_numpy(), Y)
    np.testing.assert_allclose(c["error_pct"], weighted_relative_error(Y, TARGET, [0.5, 0.5]) * 100)
    rel = np.abs(Y - TARGET) / TARGET * 100
    np.testing.assert_allclose(c["rel_error_pct_y1"], rel[:, 0])
    np.testing.assert_allclose(c["sum_error_pct"], rel.sum(axis=1))


def test_same_seed_same_candidates(model, result):
    again = invert(model, TARGETS, n_candidates=5, seed=0)
    assert again.candidates.equals(result.candidates)


def test_fixed_factor_and_bounds_are_held(model):
    r = invert(model, TARGETS, fixed={"a": 0.3}, bounds={"b": (0.4, 0.8)}, n_candidates=3, weights={"y1": 1, "y2": 3})
    c = r.candidates
    assert np.all(c["a"] == 0.3)
    assert np.all((c["b"] >= 0.4) & (c["b"] <= 0.8))
    assert r.weights == {"y1": 0.25, "y2": 0.75}
    true_err = weighted_relative_error(true_function(c[FACTORS].to_numpy()), TARGET, [1, 3]) * 100
    assert np.all(true_err < 1.0)


@pytest.mark.filterwarnings("ignore:Only 1 candidate")
def test_target_outside_training_range_warns_how_far(model):
    hi = float(model.output_max_[0])
    with pytest.warns(CalibrationWarning, match=r"above the training range .* by 1") as rec:
        r = invert(model, {"y1": hi + 1.0}, n_candidates=2, n_starts=4)
    assert any("extrapolates" in str(w.message) for w in rec)
    assert r.warnings and "above" in r.warnings[0]


def test_bad_arguments_are_named(model):
    with pytest.raises(ConfigError, match="Did you mean 'y1'"):
        invert(model, {"y_1": 1.0})
    with pytest.raises(ConfigError, match="non-zero"):
        invert(model, {"y1": 0.0})
    with pytest.raises(ConfigError, match="every factor is fixed"):
        invert(model, TARGETS, fixed=dict.fromkeys(FACTORS, 0.5))
    with pytest.raises(ConfigError, match="lo < hi"):
        invert(model, TARGETS, bounds={"a": (1.0, 0.0)})


def test_renderings(result):
    d = result.to_dict()
    json.dumps(d)
    assert len(d["candidates"]) == 5 and d["candidates"][0]["rank"] == 1
    text = result.to_text()
    assert "y1 (m)" in text and "error_pct (%)" in text
    assert result.to_html().startswith("<figure>") and "<table" in result.to_html()


def test_cli_invert_text_json_and_errors(model, tmp_path, capsys):
    path = save_surrogate(model, tmp_path / "m.json")
    rc = main(["invert", str(path), "--target", f"y1={TARGETS['y1']}", "--target", f"y2={TARGETS['y2']}",
               "--candidates", "3", "--json", "--out", str(tmp_path / "c.csv")])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["candidates"]) == 3 and (tmp_path / "c.csv").exists()
    rc = main(["invert", str(path), "--target", "y1=9", "--fix", "a=0.5", "--weights", "1", "--candidates", "2"])
    cap = capsys.readouterr()
    assert rc == 0 and "bondcal invert: warning: Target y1 = 9" in cap.err and "Fixed: a = 0.5" in cap.out
    for argv, words in (
        (["--target", "y1"], "NAME=VALUE"),
        (["--target", "y1=abc"], "expects a number"),
        (["--target", "zz=1"], "Unknown key 'zz'"),
        (["--target", "y1=1", "--bounds", "a=0"], "LO:HI"),
    ):
        assert main(["invert", str(path), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("bondcal invert: error: ") and words in err and "\n" not in err
    (tmp_path / "bad.json").write_text('{"format": "bondcal-surrogate", "version": 99}')
    assert main(["invert", str(tmp_path / "bad.json"), "--target", "y1=1"]) == 2
    assert "version 99" in capsys.readouterr().err


def test_rsm_surrogate_inverts_too():
    g = np.linspace(0.0, 1.0, 3)
    X = np.array(np.meshgrid(g, g, g, g, indexing="ij")).reshape(4, -1).T
    m = QuadraticRSM().fit(X, true_function(X), FACTORS, RESPONSES)
    r = invert(m, TARGETS, n_candidates=2, n_starts=6)
    assert r.surrogate_kind == "rsm" and r.candidates["error_pct"].iloc[0] < 0.01


@pytest.mark.parametrize("value", ["-5", "0"])
def test_cli_invert_refuses_a_crushing_target_that_is_not_positive(tmp_path, capsys, value):
    """--target crushing_load_N=-5 gave a "calibrated" set 1030 % off, with an extrapolation warning."""
    rng = np.random.default_rng(0)
    x = rng.uniform(1e-4, 3e-4, 20)
    data = tmp_path / "runs.csv"
    data.write_text("bond.radius,crushing_load_N\n" + "".join(f"{a:.6g},{3e5 * a + 1:.6g}\n" for a in x))
    assert main(["train", str(data), "--factors", "bond.radius", "--responses", "crushing_load_N",
                 "--model", "rsm", "--out", str(tmp_path / "m.json")]) == 0
    capsys.readouterr()
    assert main(["invert", str(tmp_path / "m.json"), "--target", f"crushing_load_N={value}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("bondcal invert: error: --target crushing_load_N=") and "positive" in err
    assert "\n" not in err


def _radius_model(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.uniform(1e-4, 3e-4, 20)
    data = tmp_path / "runs.csv"
    data.write_text("bond.radius,bond.critical_shear_stress,crushing_load_N\n"
                    + "".join(f"{a:.6g},{b:.6g},{3e5 * a + b * 1e-5 + 1:.6g}\n"
                              for a, b in zip(x, rng.uniform(8e5, 1.2e6, 20))))
    assert main(["train", str(data), "--factors", "bond.radius,bond.critical_shear_stress",
                 "--responses", "crushing_load_N", "--model", "rsm", "--out", str(tmp_path / "m.json")]) == 0
    return str(tmp_path / "m.json")


@pytest.mark.parametrize("extra, words", [
    (["--fix", "bond.radius=-1e-4"], ["'bond.radius'", "(0, inf)"]),  # searched with an extrapolation note
    (["--bounds", "bond.radius=-1e-4:2e-4"], ["'bond.radius'", "(0, inf)"]),
    (["--fix", "bond.radius=2e-4", "--bounds", "bond.radius=1e-4:3e-4"], ["held by --fix"]),  # both taken
    (["--weights", ""], ["--weights is empty"]),  # read as "not given"
    (["--weights", "-1,1"], ["weights"]),  # argparse: "expected one argument"
])
def test_cli_invert_refuses_values_no_parameter_can_take(tmp_path, capsys, extra, words):
    model = _radius_model(tmp_path)
    capsys.readouterr()
    assert main(["invert", model, "--target", "crushing_load_N=70", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "expected one argument" not in err, err
    for w in words:
        assert w in err, err


TRAIN_ROWS = "a,b,y\n" + "".join(f"{(i * 7) % 11 / 10},{(i * 5) % 13 / 12},{1 + (i * 7) % 11 / 10 + 2 * ((i * 5) % 13 / 12)}\n"
                                  for i in range(20))


@pytest.mark.parametrize("kind, base, first, second", [
    ("rsm", [], ["--learning-rate", "0.1"], ["--learning-rate", "0.5"]),
    ("rsm", [], ["--hidden", "3"], ["--hidden", "4"]),
    ("rsm", [], ["--folds", "3"], ["--folds", "4"]),
    ("gp", [], ["--trainer", "gd"], ["--trainer", "lm"]),
    ("pso-bp", ["--hidden", "3"], ["--learning-rate", "0.1"], ["--learning-rate", "0.5"]),
    ("pso-bp", ["--hidden", "3", "--trainer", "gd"], ["--learning-rate", "0.1"], ["--learning-rate", "0.5"]),
    ("pso-bp", [], ["--hidden", "3"], ["--hidden", "4"]),
])
def test_train_warns_of_an_option_the_surrogate_does_not_use(tmp_path, capsys, kind, base, first, second):
    """`train --model rsm --learning-rate 0.1` fitted the RSM without a word about the rate; now an
    option that changes nothing in the fitted surrogate is one warning line naming it; one that
    changes it says nothing."""
    import numpy as np

    from bondcal.surrogate.serialize import load_surrogate

    data = tmp_path / "runs.csv"
    data.write_text(TRAIN_ROWS)
    grid = np.array([[a, b] for a in (0.1, 0.5, 0.9) for b in (0.2, 0.8)])
    preds, warned = [], []
    for i, extra in enumerate((second, first)):
        out = tmp_path / f"m{i}.json"
        assert main(["train", str(data), "--factors", "a,b", "--responses", "y", "--model", kind, "--json",
                     "--out", str(out), *base, *extra]) == 0
        warned = [ln for ln in capsys.readouterr().err.splitlines() if "warning" in ln]
        preds.append(load_surrogate(out).predict(grid))
    if np.array_equal(preds[0], preds[1]):
        assert len(warned) == 1 and warned[0].startswith("bondcal train: warning: " + first[0]), warned
    else:
        assert warned == [], warned

"""Curve features (bondcal.core.features) on curves whose features are known in closed form."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.crushing import detect_crushing
from bondcal.core.errors import InputFileError
from bondcal.core.features import FEATURE_NAMES, FEATURES, curve_features


def _power_curve(load_N, peak_m, exponent, n=4001, approach_m=20e-6, residual=0.1, tail_m=0.1e-3):
    """Zeros, then ``F (u / u_p)^n`` from contact to the peak, then a fall to ``residual F``."""
    x = np.linspace(0.0, approach_m + peak_m + tail_m, n)
    u = x - approach_m
    f = np.where(u < 0, 0.0, load_N * np.clip(u / peak_m, 0, None) ** exponent)
    f = np.where(u > peak_m, residual * load_N, f)
    return x, f


def test_registry_matches_the_function_and_names_carry_units():
    x, f = _power_curve(50.0, 0.4e-3, 1.5)
    out = curve_features(x, f, contact_threshold_N=1e-9)
    assert tuple(out) == FEATURE_NAMES
    for feat in FEATURES:
        assert feat.meaning and feat.symbol
        assert feat.name == "post_peak_drop" or feat.name.endswith(
            {"m": "_m", "N": "_N", "N/m": "_N_per_m", "J": "_J"}[feat.unit])


@settings(max_examples=40, deadline=None)
@given(load=st.floats(1.0, 500.0), peak=st.floats(0.1e-3, 1e-3), exponent=st.floats(1.0, 2.5))
def test_work_and_secants_of_a_power_law_toe(load, peak, exponent):
    x, f = _power_curve(load, peak, exponent)
    out = curve_features(x, f, contact_threshold_N=1e-9)
    dx = x[1] - x[0]
    # closed form: W = F u_p / (n + 1); k_q = q F / (u_p q^(1/n))
    assert out["work_to_crushing_J"] == pytest.approx(load * peak / (exponent + 1), rel=5 * dx / peak)
    for q in (0.25, 0.5, 0.75):
        uq = peak * q ** (1 / exponent)
        # the origin is the first sample at the 1e-9 N threshold: off by one sample and a bit
        assert out[f"secant_stiffness_{round(q * 100)}_N_per_m"] == pytest.approx(q * load / uq, rel=3 * dx / uq)
    # the same at each end
    assert out["crushing_displacement_m"] == pytest.approx(peak, abs=3 * dx)


@settings(max_examples=40, deadline=None)
@given(slope=st.floats(1e4, 1e7), peak=st.floats(0.1e-3, 1e-3), n=st.integers(50, 3000))
def test_a_line_from_contact_has_equal_secant_stiffnesses(slope, peak, n):
    # the record starts at contact (threshold 0): the force is slope * travel exactly
    x = np.linspace(0.0, 1.2 * peak, n)
    f = np.where(x <= peak, slope * x, 0.2 * slope * peak)
    out = curve_features(x, f, contact_threshold_N=0.0)
    load = out["crushing_load_N"]
    ks = [out[f"secant_stiffness_{p}_N_per_m"] for p in (25, 50, 75)]
    assert ks == pytest.approx([slope] * 3, rel=1e-9)
    # a triangle: half the crushing load times the crushing displacement
    assert out["work_to_crushing_J"] == pytest.approx(0.5 * load * out["crushing_displacement_m"], rel=1e-9)


@settings(max_examples=30, deadline=None)
@given(power=st.integers(-10, 10), exponent=st.floats(1.0, 2.0), offset=st.floats(-1e-3, 1e-3))
def test_scaling_force_scales_stiffness_and_work_only(power, exponent, offset):
    x, f = _power_curve(60.0, 0.45e-3, exponent, n=1500)
    s = 2.0 ** power  # exact in floating point: the detector sees the same curve
    base = curve_features(x, f, contact_threshold_N=0.05)
    scaled = curve_features(x + offset, s * f, contact_threshold_N=0.05 * s)
    for name in FEATURE_NAMES:
        k = s if name.endswith(("_N", "_N_per_m", "_J")) else 1.0
        assert scaled[name] == pytest.approx(k * base[name], rel=1e-9), name


@settings(max_examples=30, deadline=None)
@given(residual=st.floats(0.0, 0.65), fall_um=st.floats(1.0, 30.0))
def test_post_peak_drop_is_the_load_lost_in_the_window(residual, fall_um):
    x = np.linspace(0.0, 1e-3, 5001)
    peak = 0.5e-3
    f = np.where(x <= peak, 100.0 * x / peak, 0.0)
    after = x > peak
    f[after] = 100.0 * np.maximum(residual, 1 - (1 - residual) * (x[after] - peak) / (fall_um * 1e-6))
    out = curve_features(x, f, contact_threshold_N=1e-6, post_peak_window_m=40e-6)
    assert out["post_peak_drop"] == pytest.approx(1 - residual, abs=1e-9)
    # a window longer than the record after the crushing point is undefined, not a number
    assert math.isnan(curve_features(x, f, contact_threshold_N=1e-6, post_peak_window_m=0.6e-3)["post_peak_drop"])


def test_secant_is_undefined_where_the_force_is_there_at_contact():
    # the force jumps to 60 % of the peak at the first contact sample: k25 and k50 have no travel
    x = np.linspace(0, 1e-3, 1001)
    f = np.zeros_like(x)
    f[100:600] = np.linspace(60.0, 100.0, 500)
    f[600:] = 10.0
    out = curve_features(x, f, contact_threshold_N=0.05)
    assert math.isnan(out["secant_stiffness_25_N_per_m"]) and math.isnan(out["secant_stiffness_50_N_per_m"])
    assert math.isfinite(out["secant_stiffness_75_N_per_m"]) and out["work_to_crushing_J"] > 0


def test_the_given_crushing_point_is_used_as_detected():
    x, f = _power_curve(58.0, 0.45e-3, 1.3)
    cp = detect_crushing(x, f, contact_threshold_N=0.05)
    assert curve_features(x, f, crushing=cp) == curve_features(x, f)


@pytest.mark.parametrize("force, words", [
    (np.linspace(0, 100, 500), ["my curve", "no crushing point", "no drop"]),
    (np.zeros(500), ["my curve", "contact threshold"]),
])
def test_an_unusable_curve_is_one_clear_error(force, words):
    x = np.linspace(0, 1e-3, 500)
    with pytest.raises(InputFileError) as e:
        curve_features(x, force, source="my curve")
    assert all(w in str(e.value) for w in words) and "\n" not in str(e.value)


@pytest.mark.parametrize("window", [0.0, -1e-5, math.nan, "4e-5"])
def test_a_bad_window_is_refused(window):
    x, f = _power_curve(58.0, 0.45e-3, 1.3)
    with pytest.raises(InputFileError, match="post_peak_window_m"):
        curve_features(x, f, post_peak_window_m=window)


# --- across repeats: compute_targets(features=True) and bondcal target --features --------------

def _repeats(seed=3, n=6):
    from bondcal.experiment import Curve

    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        x, f = _power_curve(rng.uniform(40, 80), rng.uniform(0.35e-3, 0.55e-3), rng.uniform(1.0, 1.6), n=1500)
        out.append(Curve(f"rep {i}", "mem", x, f))
    return out


def test_feature_statistics_are_the_targets_statistics_of_each_column():
    from bondcal.experiment import compute_targets

    curves = _repeats()
    plain = compute_targets(curves)
    r = compute_targets(curves, features=True)
    assert plain.features is None and list(r.per_curve.columns[: len(plain.per_curve.columns)]) == list(
        plain.per_curve.columns)
    st_ = r.features.set_index("feature")
    # the crushing point's own statistics, taken a second way, agree
    assert st_.at["crushing_load_N", "mean"] == pytest.approx(r.load_N)
    assert st_.at["crushing_displacement_m", "sd"] == pytest.approx(r.std_displacement_m)
    assert (st_.at["crushing_load_N", "ci95_low"], st_.at["crushing_load_N", "ci95_high"]) == pytest.approx(
        r.ci95_load_N)
    for name in FEATURE_NAMES:
        v = np.array([curve_features(c.displacement_m, c.force_N)[name] for c in curves])
        assert st_.at[name, "n"] == len(curves)
        assert st_.at[name, "mean"] == pytest.approx(v.mean())
        assert st_.at[name, "sd"] == pytest.approx(v.std(ddof=1))
        assert st_.at[name, "ci95_low"] < v.mean() < st_.at[name, "ci95_high"]


def test_json_round_trip_keeps_the_features():
    from bondcal.experiment import TargetResult, compute_targets

    r = compute_targets(_repeats(), features=True, post_peak_window_m=30e-6)
    back = TargetResult.from_dict(r.to_dict())
    assert back.to_dict() == r.to_dict() and back.settings["post_peak_window_m"] == 30e-6
    assert "features" not in compute_targets(_repeats()).to_dict()


def test_cli_features_in_table_json_and_csv(tmp_path, capsys):
    import json

    import pandas as pd

    from bondcal.cli import main

    for i, c in enumerate(_repeats(n=4)):
        np.savetxt(tmp_path / f"r{i}.csv", np.c_[c.displacement_m * 1e3, c.force_N], delimiter=",",
                   header="displacement_mm,force_N", comments="")
    files = sorted(str(p) for p in tmp_path.glob("r*.csv"))
    assert main(["target", *files]) == 0
    plain = capsys.readouterr().out
    assert "k25" not in plain and "secant" not in plain
    assert main(["target", *files, "--features", "--csv", str(tmp_path / "per.csv")]) == 0
    text = capsys.readouterr().out
    assert text.startswith(plain) and "secant_stiffness_50_N_per_m" in text
    per = pd.read_csv(tmp_path / "per.csv")
    assert set(FEATURE_NAMES) <= set(per.columns) and len(per) == 4
    assert main(["target", *files, "--features", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert list(d["features"]) == list(FEATURE_NAMES) and d["features"]["work_to_crushing_J"]["n"] == 4
    assert d["per_curve"][0]["work_to_crushing_J"] == pytest.approx(per["work_to_crushing_J"][0])
    assert main(["target", *files, "--features", "--post-peak-window", "0"]) == 2
    assert "--post-peak-window" in capsys.readouterr().err

"""Targets across repeats: shared detector, statistics, outliers, example data, figure."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from bondcal.core.crushing import detect_crushing
from bondcal.core.errors import ConfigError, InputFileError
from bondcal.experiment import (
    Curve,
    TargetResult,
    compute_targets,
    grubbs_outliers,
    iqr_outliers,
    plot_targets,
    read_curves,
)
from bondcal.experiment.synthetic import constrained_sample, synthetic_curve

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "coated-fertilizer" / "tests"


@pytest.fixture(scope="module")
def example_curves():
    return read_curves(EXAMPLE)


def test_example_mean_is_the_papers_target(example_curves):
    """The 20 synthetic repeats give the paper's 0.450 mm / 58.668 N to the printed precision."""
    assert len(example_curves) == 20
    r = compute_targets(example_curves)
    assert r.n == 20
    assert f"{r.displacement_m * 1e3:.3f}" == "0.450"
    assert f"{r.load_N:.3f}" == "58.668"


def test_example_files_say_they_are_synthetic(example_curves):
    for c in example_curves:
        assert any("SYNTHETIC" in v for v in c.metadata["header"].values())
        assert c.metadata["layout"] == "bluehill2"
        # 0.05 mm/s: travel over time is the crosshead speed
        speed = np.polyfit(c.time_s, c.displacement_m, 1)[0]
        assert speed == pytest.approx(0.05e-3, rel=1e-6)


def test_per_curve_points_are_the_shared_detector(example_curves):
    r = compute_targets(example_curves, drop_fraction=0.4, contact_threshold_N=0.1)
    for c, row in zip(example_curves, r.per_curve.itertuples()):
        cp = detect_crushing(c.displacement_m, c.force_N, drop_fraction=0.4, contact_threshold_N=0.1)
        assert (row.crushing_displacement_m, row.crushing_load_N) == (cp.displacement_m, cp.load_N)
        assert row.peak_index == cp.peak_index and row.name == c.name


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), disp_um=st.integers(150, 700), load=st.floats(5.0, 200.0))
def test_synthetic_curve_has_exactly_the_requested_crushing_point(seed, disp_um, load):
    c = synthetic_curve(np.random.default_rng(seed), disp_um * 1e-6, load)
    cp = detect_crushing(c.displacement_m, c.force_N)
    assert cp.found
    assert cp.displacement_m == pytest.approx(disp_um * 1e-6, abs=1e-12)
    assert cp.load_N == load


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(2, 40))
def test_constrained_sample_has_the_exact_mean(seed, n):
    q = constrained_sample(np.random.default_rng(seed), 58.668, 5.0, n, 1e-4, 1.0)
    assert int(q.sum()) == n * 586680


def _curves(points):
    """Curves whose crushing points are ``points`` (m, N), built to the detector's definition."""
    rng = np.random.default_rng(0)
    out = []
    for k, (d, f) in enumerate(points):
        c = synthetic_curve(rng, d, f, serrations=0, after_peak_m=20e-6)
        out.append(Curve(f"c{k}", "mem", c.displacement_m, c.force_N, {}))
    return out


@settings(max_examples=15, deadline=None)
@given(st.lists(st.tuples(st.integers(100, 600), st.floats(10.0, 100.0)), min_size=2, max_size=12))
def test_statistics_are_the_t_interval_of_the_crushing_points(points):
    pts = [(d * 1e-6, f) for d, f in points]
    r = compute_targets(_curves(pts), outlier=None)
    d = np.array([p[0] for p in pts])
    f = np.array([p[1] for p in pts])
    n = len(pts)
    assert r.n == n and not r.per_curve["outlier"].any()
    assert r.displacement_m == pytest.approx(d.mean(), rel=1e-9)
    assert r.std_load_N == pytest.approx(f.std(ddof=1), rel=1e-9, abs=1e-12)
    half = stats.t.ppf(0.975, n - 1) * f.std(ddof=1) / math.sqrt(n)
    assert r.ci95_load_N[0] == pytest.approx(r.load_N - half, rel=1e-9, abs=1e-9)
    assert r.ci95_load_N[0] <= r.load_N <= r.ci95_load_N[1]
    assert r.ci95_displacement_m[0] <= r.displacement_m <= r.ci95_displacement_m[1]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(8, 40), far=st.floats(8.0, 50.0))
def test_a_far_point_is_flagged_by_both_tests(seed, n, far):
    v = np.random.default_rng(seed).normal(0.0, 1.0, n)
    v = np.append(v, v.mean() + far * v.std(ddof=1))
    assert iqr_outliers(v)[-1]
    assert grubbs_outliers(v)[-1]


def test_grubbs_keeps_a_normal_sample_mostly_intact():
    rng = np.random.default_rng(3)
    rates = [grubbs_outliers(rng.normal(size=20)).any() for _ in range(400)]
    assert np.mean(rates) < 0.12  # each pass tests at 5 %


def test_outliers_can_be_left_out():
    pts = [(450e-6, 58.0), (452e-6, 59.0), (448e-6, 58.5), (451e-6, 57.5), (449e-6, 58.2),
           (450e-6, 110.0)]
    all_in = compute_targets(_curves(pts))
    left_out = compute_targets(_curves(pts), exclude_outliers=True)
    assert all_in.outliers == ["c5"] == left_out.outliers
    assert all_in.n == 6 and left_out.n == 5
    assert left_out.load_N == pytest.approx(np.mean([58.0, 59.0, 58.5, 57.5, 58.2]))


def test_to_dict_is_json_and_round_trips(example_curves):
    r = compute_targets(example_curves, outlier="grubbs")
    d = json.loads(json.dumps(r.to_dict()))
    back = TargetResult.from_dict(d)
    assert back.displacement_m == r.displacement_m and back.ci95_load_N == r.ci95_load_N
    assert back.per_curve["name"].tolist() == r.per_curve["name"].tolist()
    assert d["settings"]["outlier"] == "grubbs"
    assert "mean (n = 20)" in r.to_text()


def test_one_curve_has_no_spread():
    r = compute_targets(_curves([(400e-6, 50.0)]))
    assert r.n == 1 and math.isnan(r.std_load_N) and json.dumps(r.to_dict())


def test_curve_without_drop_names_the_curve_and_the_reason():
    x = np.linspace(0, 1e-3, 200)
    c = Curve("Specimen 7", "run7.csv", x, 100 * x / 1e-3, {})
    with pytest.raises(InputFileError, match=r"run7.csv: curve 'Specimen 7': no crushing point: no drop of 30%"):
        compute_targets([c])
    flat = Curve("flat", "run8.csv", x, np.zeros_like(x), {})
    with pytest.raises(InputFileError, match="never reaches the contact threshold 0.05 N"):
        compute_targets([flat])


@settings(max_examples=25, deadline=None)
@given(peak=st.floats(1.0, 200.0), tail=st.integers(1, 50), residual=st.floats(0.0, 0.5))
def test_a_record_starting_at_its_peak_has_no_crushing_point(peak, tail, residual):
    """No travel from first contact to the peak: 0 mm is no crushing displacement (it was taken)."""
    x = np.arange(tail + 1) * 1e-5
    f = np.r_[peak, np.full(tail, residual * peak)]
    c = Curve("S1", "s1.csv", x, f, {})
    with pytest.raises(InputFileError, match=r"s1.csv: curve 'S1': no crushing point: "):
        compute_targets([c])
    two = Curve("S2", "s2.csv", np.array([1e-4, 2e-4]), np.array([peak, residual * peak]), {})
    with pytest.raises(InputFileError, match=r"s2.csv: curve 'S2': no crushing point: the force is highest "
                                             r"at first contact \(sample 0"):
        compute_targets([two])


def test_bad_settings():
    with pytest.raises(ConfigError, match="'drop_fraction'.*range \\(0, 1\\)"):
        compute_targets(_curves([(4e-4, 5.0)]), drop_fraction=0.0)
    with pytest.raises(ConfigError, match="'outlier'"):
        compute_targets(_curves([(4e-4, 5.0)]), outlier="zscore")
    with pytest.raises(InputFileError, match="no curves"):
        compute_targets([])


def test_plot_is_a_png(example_curves, tmp_path):
    r = compute_targets(example_curves)
    out = plot_targets(r, example_curves, tmp_path / "targets.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    assert Image.open(out).size[0] > 500


@pytest.mark.parametrize("scale_x, scale_f, what", [(1e300, 1.0, "crushing displacement"),
                                                    (1e6, 1.0, "crushing displacement"),
                                                    (1.0, 1e6, "crushing load")])
def test_a_crushing_point_no_granule_has_is_refused_per_curve(scale_x, scale_f, what):
    """As the study's targets stage refuses the mean: travel beyond 1 m or a load beyond 1e7 N is
    a unit the file gets wrong (micrometres under a header in m: 0.45 mm became 450 m), not a
    granule."""
    x = np.linspace(0, 0.6e-3, 200)
    f = np.where(x < 0.45e-3, 1.3e5 * x, 5.0)
    c = Curve("S1", "s1.csv", x * scale_x, f * scale_f, {})
    with pytest.raises(InputFileError, match=rf"s1.csv: curve 'S1': the {what} .* is not within .*is its unit right"):
        compute_targets([c])
    assert compute_targets([Curve("S1", "s1.csv", x, f, {})]).load_N == pytest.approx(f[f.argmax()])

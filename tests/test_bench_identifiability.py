"""benchmarks/bench_identifiability.py (issue 20): its tester curves are detected where the engine
crushed, and its ``--quick --engine analytic`` path runs end to end with figures that agree with
the study folders it keeps."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.engines.analytic import AnalyticEngine
from bondcal.experiment import compute_targets, read_curves
from bondcal.experiment.synthetic import write_bluehill2

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_identifiability.py"
_spec = importlib.util.spec_from_file_location("bench_identifiability", _PATH)
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


@settings(max_examples=15, deadline=None)
@given(u=st.lists(st.floats(0, 1), min_size=5, max_size=5), d_mm=st.floats(3.0, 5.0), seed=st.integers(0, 2**16))
def test_a_dressed_engine_curve_is_read_back_at_the_engines_crushing_point(tmp_path_factory, u, d_mm, seed):
    box = bench.Box(bench.PAPER_FACTORS)
    point = box.points(box.decode(np.array([u])))[0]
    run = AnalyticEngine().evaluate({"granule.diameter": d_mm * 1e-3}, [point])[0]
    c = bench.tester_record(np.random.default_rng(seed), run.travel_m, run.force_top_N, scatter=0.0, noise_N=0.01)
    path = tmp_path_factory.mktemp("curve") / "s01.csv"
    write_bluehill2(path, c, specimen="1")
    t = compute_targets(read_curves([path]))
    # within one tester sample of travel, and the load within the noise and the resampling of the peak
    assert abs(t.displacement_m - run.crushing_displacement_m) <= 1.5 * bench.STEP_M
    assert t.load_N == pytest.approx(run.crushing_load_N, rel=0.01, abs=0.05)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "out"
    with contextlib.redirect_stdout(io.StringIO()) as buf:
        rc = bench.main(["--quick", "--engine", "analytic", "--repeats", "3", "--max-runs", "10", "--out", str(out)])
    return rc, out, buf.getvalue()


@pytest.mark.slow  # two small studies and the advisor: about 10 CPU s (40 s wall at load average 10)
def test_the_quick_path_runs_and_keeps_every_study(quick):
    rc, out, text = quick
    assert rc == 0, text
    doc = json.loads((out / "results.json").read_text())
    case = doc["cases"][0]
    sizes = [bench.class_name(d * 1e-3) for d in (3.2, 3.98, 4.75)]
    for name in sizes:  # three classes of 3 repeats each, every one read back
        assert len(read_curves(sorted((out / "case00" / "curves" / name).glob("*.csv")))) == 3
    assert case["held_out_class"] == sizes[2] and "gain:" in text
    for label in bench.STUDIES:  # coverage and pinned as the study's own intervals say
        iv = pd.read_csv(out / "case00" / label / "stages/uncertainty/intervals.csv").set_index("factor")
        inside = [iv.loc[k, "ci95_low"] <= case["truth"][k] <= iv.loc[k, "ci95_high"] for k in bench.PAPER_FACTORS]
        assert case[label]["covered"] == sum(inside)
        assert case[label]["pinned"] == int((iv["status"] == "pinned down").sum())
    assert len(pd.read_csv(out / "results.csv")) == 2 * len(bench.PAPER_FACTORS)


@pytest.mark.slow
def test_the_series_study_simulates_every_point_on_both_fitted_classes(quick):
    _, out, _ = quick
    runs = pd.read_csv(out / "case00" / "series" / "stages/sequential/results.csv")
    doc = json.loads((out / "results.json").read_text())["cases"][0]
    fitted = [bench.class_name(d * 1e-3) for d in (3.2, 3.98)]
    assert all(f"{s}:run_id" in runs for s in fitted)
    assert doc["series"]["runs"] == 2 * len(runs)  # one stored run per point and class
    # the smaller granule crushes earlier and lower at every point
    for r in ("crushing_displacement_m", "crushing_load_N"):
        assert (runs[f"{fitted[0]}:{r}"] < runs[f"{fitted[1]}:{r}"]).all()


@pytest.mark.slow  # the kept studies' posteriors sampled again: a few CPU s
def test_the_limits_benchmark_reproduces_the_stored_posterior_and_bounds_it(quick, capsys):
    """benchmarks/bench_identifiability_limits.py on the folders the quick path kept: its 'stored'
    variant gives the study's own widths, and the repeats-only likelihood does not widen them on
    average (beyond the sampler's noise)."""
    rc, out, _ = quick
    spec = importlib.util.spec_from_file_location("limits", _PATH.with_name("bench_identifiability_limits.py"))
    limits = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(limits)
    assert limits.main([str(out), "--json", str(out / "limits.json")]) == 0
    doc = json.loads((out / "limits.json").read_text())
    case = doc["cases"][0]
    stored = json.loads((out / "case00" / "series" / "stages" / "uncertainty" / "posterior.json").read_text())
    assert case["stored"]["width"] == pytest.approx(list(stored["width_fraction"].values()), abs=1e-12)
    assert np.mean(case["data only"]["width"]) <= np.mean(case["stored"]["width"]) + 0.02
    text = capsys.readouterr().out
    for name in ("stored", "N x 4", "exact GP", "data only"):
        assert f"| {name} |" in text

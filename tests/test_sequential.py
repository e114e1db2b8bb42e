"""Sequential calibration planner (bondcal.inference.sequential) on the closed-form analytic engine."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.errors import ConfigError
from bondcal.engines.analytic import AnalyticEngine
from bondcal.inference.loggp import Box
from bondcal.inference.sequential import SequentialPlanner, ensemble_log_var, ensemble_mean, eq7_errors, run_sequential
from bondcal.study.template import PAPER_FACTORS as BOX  # the paper's Table 2 box, SI

RESP = ["crushing_displacement_m", "crushing_load_N"]


def evaluator(engine):
    def evaluate(points):
        return [r.responses() if r.ok else None for r in engine.evaluate({}, points)]
    return evaluate


def engine_target(u, engine=None):
    """Responses of the analytic engine at coded point u of the box (a reachable target)."""
    engine = engine or AnalyticEngine()
    truth = Box(BOX).points(Box(BOX).decode(np.asarray(u)[None, :]))[0]
    return truth, engine.evaluate({}, [truth])[0].responses()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reaches_tolerance_on_engine_made_targets(seed):
    u = np.random.default_rng(100 + seed).random(5)
    _, target = engine_target(u)
    planner = SequentialPlanner(BOX, target, tolerance=0.01, max_runs=25, seed=seed)
    res = run_sequential(evaluator(AnalyticEngine()), planner)
    assert res.stop.reason == "tolerance"
    assert res.runs_to(0.01) is not None and res.runs_to(0.01) <= 25
    # the verified error is that of a real engine run, recomputed here from its responses
    r = AnalyticEngine().evaluate({}, [res.points[res.best_index]])[0].responses()
    Y = np.array([[r[k] for k in RESP]])
    assert eq7_errors(Y, np.array([target[k] for k in RESP]), np.array([0.5, 0.5]))[0] < 0.01
    # the convergence curve never rises
    assert np.all(np.diff(res.best_error) <= 0)


def test_initial_design_is_a_latin_hypercube_inside_the_box():
    p = SequentialPlanner(BOX, {"crushing_displacement_m": 4.5e-4, "crushing_load_N": 60.0}, seed=3)
    pts = p.initial_design()
    assert len(pts) == 2 * len(BOX)
    U = p.box.encode(p.box.matrix(pts))
    assert np.all((U >= 0) & (U <= 1))
    for j in range(U.shape[1]):  # one point per stratum of each factor
        assert sorted(np.floor(U[:, j] * len(pts)).astype(int)) == list(range(len(pts)))
    assert pts == SequentialPlanner(BOX, {"crushing_displacement_m": 4.5e-4, "crushing_load_N": 60.0}, seed=3).initial_design()
    assert pts != SequentialPlanner(BOX, {"crushing_displacement_m": 4.5e-4, "crushing_load_N": 60.0}, seed=4).initial_design()


def _runs(planner, n):
    ev = evaluator(AnalyticEngine())
    pts, ys = [], []
    while len(pts) < n:
        batch = planner.next_batch(pts, ys)
        pts += batch
        ys += ev(batch)
    return pts, ys


def test_resumed_planner_proposes_the_same_points_whatever_the_run_order():
    _, target = engine_target([0.3, 0.6, 0.5, 0.2, 0.7])
    a = SequentialPlanner(BOX, target, tolerance=1e-4, max_runs=30, seed=5, batch_size=2)
    pts, ys = _runs(a, 12)
    first = a.next_batch(pts, ys)
    # a new planner (a resumed study) with the runs in another order
    order = np.random.default_rng(0).permutation(len(pts))
    b = SequentialPlanner(BOX, target, tolerance=1e-4, max_runs=30, seed=5, batch_size=2)
    again = b.next_batch([pts[i] for i in order], [ys[i] for i in order])
    assert again == first
    assert len(first) == 2


def test_batch_points_are_distinct_and_away_from_done_runs():
    _, target = engine_target([0.5, 0.5, 0.5, 0.5, 0.5])
    p = SequentialPlanner(BOX, target, tolerance=1e-5, max_runs=40, seed=0, batch_size=4)
    pts, ys = _runs(p, 10)
    batch = p.next_batch(pts, ys)
    assert len(batch) == 4
    U = p.box.encode(p.box.matrix(batch))
    D = p.box.encode(p.box.matrix(pts))
    assert np.all((U >= 0) & (U <= 1))
    for i in range(4):
        assert np.min(np.linalg.norm(D - U[i], axis=1)) > 1e-3
        for j in range(i):
            assert np.linalg.norm(U[i] - U[j]) > 1e-3


def test_failed_runs_are_infeasible_not_fatal():
    engine = AnalyticEngine(failure_rate=0.3)
    _, target = engine_target([0.4, 0.4, 0.6, 0.6, 0.55])
    p = SequentialPlanner(BOX, target, tolerance=0.01, max_runs=25, seed=1)
    res = run_sequential(evaluator(engine), p)
    assert "failed" in res.status
    assert np.all(np.isnan(res.errors[np.array(res.status) == "failed"]))
    U = p.box.encode(p.box.matrix(res.points))
    for i in range(p.n_init, len(U)):  # no proposal repeats an earlier run, failed ones included
        assert np.min(np.linalg.norm(U[:i] - U[i], axis=1)) > 1e-3
    assert res.stop is not None


def test_stop_reasons():
    _, target = engine_target([0.5] * 5)
    p = SequentialPlanner(BOX, target, tolerance=0.01, max_runs=12, seed=0, stall_runs=3)
    X = p.initial_design()
    far = {k: v * 2.0 for k, v in target.items()}
    # budget: 12 runs, none within the tolerance
    assert p.stop(X + X[:2], [far] * 12).reason == "budget"
    assert p.next_batch(X + X[:2], [far] * 12) == []
    # stalled: no improvement in the last 3 runs after the start
    q = SequentialPlanner(BOX, target, tolerance=0.01, max_runs=40, seed=0, stall_runs=3)
    ys = [{k: v * (1.5 + 0.01 * i) for k, v in target.items()} for i in range(13)]
    assert q.stop(X + X[:3], ys).reason == "stalled"
    # tolerance: a run within it
    assert q.stop(X[:1], [target]).reason == "tolerance"
    assert q.stop(X[:1], [far]) is None
    # all failed: no crash, more space-filling points
    assert len(q.next_batch(X, [None] * len(X), ["failed"] * len(X))) == 1


@pytest.mark.parametrize("kw, match", [
    ({"tolerance": 0}, "tolerance"), ({"tolerance": -0.1}, "tolerance"),
    ({"max_runs": 5}, "smaller than its start"), ({"batch_size": 0}, "batch_size"),
    ({"n_init": 1}, "n_init"),
])
def test_bad_settings_get_one_line(kw, match):
    with pytest.raises(ConfigError, match=match) as exc:
        SequentialPlanner(BOX, {"crushing_load_N": 60.0}, **kw)
    assert "\n" not in str(exc.value)


def test_bad_targets_and_runs():
    with pytest.raises(ConfigError, match="target crushing_load_N"):
        SequentialPlanner(BOX, {"crushing_load_N": 0.0})
    with pytest.raises(ConfigError, match="lo < hi"):
        SequentialPlanner({"bond.radius": (2e-4, 1e-4)}, {"crushing_load_N": 1.0})
    p = SequentialPlanner(BOX, {"crushing_load_N": 60.0})
    with pytest.raises(ConfigError, match="lacks factor"):
        p.next_batch([{"bond.radius": 2e-4}], [{"crushing_load_N": 1.0}])


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 5), st.integers(1, 4), st.integers(1, 3),
       st.lists(st.floats(0.1, 10.0), min_size=60, max_size=60))
def test_ensemble_mean_and_spread(n_pack, n_pts, k, vals):
    A = np.array(vals[: n_pack * n_pts * k]).reshape(n_pack, n_pts, k)
    mean, sd, n = ensemble_mean(A)
    assert n == n_pack
    np.testing.assert_allclose(mean, A.mean(axis=0))
    np.testing.assert_allclose(sd, A.std(axis=0, ddof=1) if n_pack > 1 else 0.0, atol=1e-12)
    lv = ensemble_log_var(mean, sd, n)
    np.testing.assert_allclose(lv, (sd / mean) ** 2 / n_pack)


def test_ensemble_of_nothing_is_refused():
    with pytest.raises(ConfigError, match="at least one packing"):
        ensemble_mean(np.zeros((0, 3, 2)))


def test_box_coding_round_trip():
    b = Box(BOX)
    U = np.random.default_rng(0).random((7, 5))
    np.testing.assert_allclose(b.encode(b.decode(U)), U, atol=1e-12)
    assert np.all(b.log)
    lin = Box({"a": (-1.0, 1.0), "bond.radius": (1e-4, 2e-4)})
    assert list(lin.log) == [False, True]

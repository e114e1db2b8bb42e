"""The local search of verification rounds (inference/local_search.py; [verification] search)."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.cli import main
from bondcal.core.errors import ConfigError
from bondcal.doe.objective import eq7
from bondcal.inference.local_search import propose, region, trust_radius

sys.path.insert(0, str(Path(__file__).parent))
from study_helpers import write_study  # noqa: E402

W = np.array([0.5, 0.5])


def _plane(seed: int):
    """ln Y = a + B u: an exact log-linear response of 4 coded factors, 2 responses."""
    rng = np.random.default_rng(seed)
    a, B = rng.normal(0.0, 1.0, 2), rng.normal(0.0, 1.0, (2, 4))
    return lambda U: np.exp(a + np.atleast_2d(U) @ B.T)


def _rough(U):
    """A smooth log-linear pair of responses with a deterministic +-3 % ripple on the first
    (a jumping crushing point), as the built-in engine's displacement near a target."""
    U = np.atleast_2d(U)
    smooth = np.exp(np.column_stack([0.4 * U[:, 0] - 0.3 * U[:, 1] + 0.2 * U[:, 2], 0.5 * U[:, 1] + 0.3 * U[:, 3]]))
    ripple = 0.03 * np.sign(np.sin(40.0 * U.sum(axis=1) + 17.0 * U[:, 0]))
    return smooth * np.column_stack([1.0 + ripple, np.ones(len(U))])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_on_an_exact_log_linear_response_the_first_point_meets_the_targets(seed):
    f = _plane(seed)
    rng = np.random.default_rng([seed, 1])
    truth = rng.uniform(0.3, 0.7, 4)
    U = np.clip(truth + rng.uniform(-0.2, 0.2, (12, 4)), 0, 1)
    step = propose(U, f(U), np.zeros(12, int), f(truth)[0], W, 3, seed=seed, radius=1.0)
    # the model is exact here; the step's ridge (1e-3, min_norm_step) biases every point by up to
    # ~5e-6 (first point) and ~3.3e-6 (the others), over 3000 seeds: hence 2e-5 for both
    assert np.abs(f(step.points[0])[0] / f(truth)[0] - 1).max() < 2e-5
    assert step.predicted[0] == pytest.approx(f(step.points[0])[0], rel=1e-6)
    # the others move along the null space: predicted, and truly, on the target as well (unless clipped)
    inner = [p for p in step.points[1:] if (p > 1e-9).all() and (p < 1 - 1e-9).all()]
    for p in inner:
        assert np.abs(f(p)[0] / f(truth)[0] - 1).max() < 2e-5


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), radius=st.floats(0.01, 0.5), n=st.integers(1, 6))
def test_every_point_lies_in_the_trust_region_and_the_box_and_the_same_inputs_give_the_same_points(seed, radius, n):
    rng = np.random.default_rng(seed)
    U = rng.random((15, 4))
    Y = _rough(U)
    target = _rough(rng.random(4))[0] * rng.uniform(0.8, 1.2, 2)  # reachable or not
    step = propose(U, Y, np.zeros(15, int), target, W, n, seed=seed, radius=radius)
    assert step.points.shape == (n, 4) and step.radius == radius
    assert (step.centre == U[np.argmin(eq7(Y, target, W))]).all()
    lo, hi = region(step.centre, radius)
    assert (step.points >= lo - 1e-12).all() and (step.points <= hi + 1e-12).all()
    assert (step.points >= 0).all() and (step.points <= 1).all()
    again = propose(U.copy(), Y.copy(), np.zeros(15, int), target, W, n, seed=seed, radius=radius)
    assert np.array_equal(again.points, step.points) and np.array_equal(again.predicted, step.predicted)


def test_the_trust_radius_grows_after_a_round_that_improves_and_shrinks_after_one_that_does_not():
    before = [0.05, 0.04]
    assert trust_radius(before, [0, 0], 0.2) == 0.2  # no round yet
    assert trust_radius([*before, 0.03], [0, 0, 1], 0.2) > 0.2  # improved
    assert trust_radius([*before, 0.06], [0, 0, 1], 0.2) < 0.2  # did not
    # a round is judged against every earlier one, not only the start; the bounds hold
    r = [trust_radius([*before, 0.03, 0.035], [0, 0, 1, 2], 0.2), trust_radius([*before, 0.03], [0, 0, 1], 0.2)]
    assert r[0] < r[1]
    assert trust_radius([*before] + [0.9] * 20, [0, 0, *range(1, 21)], 0.2, min_radius=0.01) == 0.01
    assert trust_radius([1.0 / k for k in range(1, 30)], [0, *range(1, 29)], 0.2, max_radius=0.5) == 0.5
    assert trust_radius([0.05, np.nan, np.inf], [0, 1, 1], 0.2) < 0.2  # failed runs never improve


def test_on_a_rough_response_a_few_local_rounds_reach_one_percent_the_start_design_does_not():
    reached = 0
    for seed in range(5):
        rng = np.random.default_rng([seed, 2])
        target = _rough(rng.uniform(0.3, 0.7, 4))[0]
        U = np.array(np.meshgrid(*[[0.0, 0.5, 1.0]] * 4)).reshape(4, -1).T  # a 3-level factorial
        Y = _rough(U)
        start = eq7(Y, target, W).min()
        rounds = np.zeros(len(U), int)
        for j in range(1, 4):  # 3 rounds of 3 points: the quick profile's budget
            step = propose(U, Y, rounds, target, W, 3, seed=seed + j)
            U, Y = np.vstack([U, step.points]), np.vstack([Y, _rough(step.points)])
            rounds = np.concatenate([rounds, np.full(3, j)])
        assert start > 0.01  # the factorial alone misses (the grid is coarse)
        reached += eq7(Y, target, W).min() < 0.01
    assert reached >= 4


def test_too_few_runs_give_no_points_and_mismatched_inputs_one_clear_error():
    step = propose(np.random.default_rng(0).random((3, 4)), np.ones((3, 2)), [0, 0, 0], [1.0, 1.0], W, 3, seed=0)
    assert step.points.shape == (0, 4)
    with pytest.raises(ConfigError, match="local search: 3 runs, 2 response rows"):
        propose(np.zeros((3, 4)), np.ones((2, 2)), [0, 0, 0], [1.0, 1.0], W, 3, seed=0)


def test_a_study_with_local_search_proposes_in_the_trust_region_and_resumes_to_the_same_numbers(tmp_path):
    p = write_study(tmp_path / "s", extra='[calibration]\ntolerance = 1e-12\n'
                                          '[verification]\ncandidates = 2\nrounds = 3\nsearch = "local"\n')
    assert main(["run", str(p), "--no-progress", "--until", "verification"]) == 0
    ver = pd.read_csv(tmp_path / "s/stages/verification/results.csv")
    assert ver["round"].tolist() == [1, 1, 2, 2, 3, 3] and ver["candidate"].tolist() == list(range(1, 7))
    assert np.isfinite(ver[["predicted_crushing_displacement_m", "predicted_crushing_load_N"]].to_numpy(float)).all()
    keep = ver.copy()
    shutil.rmtree(tmp_path / "s/stages/verification")  # resumed: the same proposals from the same stored runs
    assert main(["run", str(p), "--no-progress", "--until", "verification"]) == 0
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "s/stages/verification/results.csv"), keep)


def test_a_search_that_is_not_known_is_one_clear_config_error(tmp_path, capsys):
    p = write_study(tmp_path / "t", extra='[verification]\nsearch = "lcoal"\n')
    assert main(["run", str(p), "--no-progress", "--until", "targets"]) == 2
    err = capsys.readouterr().err
    assert "search" in err and "lcoal" in err and "Traceback" not in err

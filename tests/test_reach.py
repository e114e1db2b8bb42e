"""Out-of-reach diagnosis (bondcal.inference.reach) on synthetic power-law runs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from bondcal.core.errors import ConfigError
from bondcal.engines.analytic import AnalyticEngine
from bondcal.inference.loggp import Box, lhs
from bondcal.inference.reach import diagnose_reach
from bondcal.study.template import PAPER_FACTORS as BOX  # the paper's Table 2 box, SI

RESP = ["crushing_displacement_m", "crushing_load_N"]


@pytest.fixture(scope="module")
def analytic_runs():
    box = Box(BOX)
    X = box.decode(lhs(5, 20, 1))
    Y = [r.responses() for r in AnalyticEngine().evaluate({}, box.points(X))]
    return X, Y


def test_load_far_above_the_box(analytic_runs):
    X, Y = analytic_runs
    d = diagnose_reach(BOX, X, Y, {"crushing_displacement_m": 0.45e-3, "crushing_load_N": 600.0})
    assert d.response == "crushing_load_N" and not d.reachable_in_model
    # the bond radius has the largest effect on the load (exponent 2.1): raise it out of the box
    assert d.factor == "bond.radius" and d.direction == "raise" and d.at_bound
    assert d.suggested_value > BOX["bond.radius"][1]
    assert "crushing_load_N cannot be reached" in d.line and "raising bond.radius (X5) above" in d.line
    assert "\n" not in d.line


def test_load_far_below_the_box(analytic_runs):
    X, Y = analytic_runs
    d = diagnose_reach(BOX, X, Y, {"crushing_displacement_m": 0.43e-3, "crushing_load_N": 5.3})
    assert d.response == "crushing_load_N" and d.factor == "bond.radius" and d.direction == "lower"
    assert d.suggested_value < BOX["bond.radius"][0]


def test_nothing_to_say_within_tolerance(analytic_runs):
    X, Y = analytic_runs
    assert diagnose_reach(BOX, X, Y, dict(Y[3])) is None


def test_reachable_by_the_model_but_not_by_the_runs(analytic_runs):
    X, Y = analytic_runs
    box = Box(BOX)
    t = AnalyticEngine().responses(dict(zip(box.keys, box.decode([[0.5, 0.5, 0.5, 0.5, 0.55]])[0])))
    d = diagnose_reach(BOX, X, Y, dict(zip(RESP, t)), tolerance=1e-9)
    assert d.best_error > 1e-9 and d.model_error < 0.01
    assert d.reachable_in_model and "looks reachable" in d.line


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0).filter(lambda b: abs(b) > 0.05), min_size=3, max_size=3),
       st.sampled_from([-1, 1]), st.floats(0.5, 3.0), st.integers(0, 10_000))
def test_one_response_names_the_strongest_factor_and_the_right_way(b, side, gap, seed):
    """Y = exp(b . v) on [-1, 1]^3: a target beyond the box's extreme by `gap` (log units) on
    `side` names the factor with the largest |b|, moved so that the response approaches it."""
    box = Box({"a": (1.0, 2.0), "b": (1.0, 2.0), "c": (1.0, 2.0)})
    U = np.random.default_rng(seed).random((12, 3))
    b = np.array(b)
    top = np.sort(np.abs(b))
    assume(top[-1] > 1.1 * top[-2])  # one strongest factor
    Y = np.exp((2 * U - 1) @ b)[:, None]
    edge = side * np.abs(b).sum()
    d = diagnose_reach(box, box.decode(U), Y, {"y": float(np.exp(edge + side * gap))}, units={"y": ""})
    j = int(np.argmax(np.abs(b)))
    assert d.response == "y" and d.factor == "abc"[j]
    assert d.direction == ("raise" if side * b[j] > 0 else "lower")
    assert d.at_bound


def test_bad_input(analytic_runs):
    X, Y = analytic_runs
    with pytest.raises(ConfigError, match="finite and > 0"):
        diagnose_reach(BOX, X, Y, {"crushing_displacement_m": 0.0, "crushing_load_N": 5.0})
    with pytest.raises(ConfigError, match="at least 2 ok runs"):
        diagnose_reach(BOX, X[:1], Y[:1], {"crushing_displacement_m": 4e-4, "crushing_load_N": 5.0})


def _cluster(scatter: float, seed: int = 4):
    """40 analytic runs in the cube of half-side 0.1 (coded) about the box's centre, each
    response times 1 +/- ``scatter`` (signs drawn per run and response: a DEM-like jump)."""
    box = Box(BOX)
    rng = np.random.default_rng(seed)
    U = 0.4 + 0.2 * rng.random((40, 5))
    Y = [r.responses() for r in AnalyticEngine().evaluate({}, box.points(box.decode(U)))]
    signs = rng.choice([-1.0, 1.0], size=(40, 2))
    Y = [{k: y[k] * (1.0 + scatter * s) for k, s in zip(RESP, row)} for y, row in zip(Y, signs)]
    target = AnalyticEngine().responses(dict(zip(box.keys, box.decode([[0.75] * 5])[0])))
    return box.decode(U), Y, dict(zip(RESP, target))


def test_a_smooth_response_has_no_local_scatter():
    X, Y, target = _cluster(0.0)
    d = diagnose_reach(BOX, X, Y, target, tolerance=0.01)
    assert d.reachable_in_model and d.local_scatter is not None and d.local_scatter < 1e-3
    assert "rough" not in d.line


def test_a_rough_response_is_named_with_its_scatter():
    """Runs that jump by +/- 5 % about a smooth trend: neighbours differ by 0 % (same signs) or
    about 10 % (opposite signs), half of each response's pairs each, so the eq. 7 median is near 5 %."""
    X, Y, target = _cluster(0.05)
    d = diagnose_reach(BOX, X, Y, target, tolerance=0.01)
    assert d.reachable_in_model and d.best_error > 0.01
    assert 0.02 < d.local_scatter < 0.1
    assert "rough at the tolerance's scale" in d.line and f"{100 * d.local_scatter:.2g} %" in d.line
    assert d.to_dict()["local_scatter"] == d.local_scatter


def test_units_of_series_columns_and_features_in_the_line():
    """A series' column and a curve feature carry their SI unit into the line's values."""
    from bondcal.inference.text import format_value, unit_of

    assert unit_of("small:crushing_displacement_m", None) == "m"
    assert unit_of("small:work_to_crushing_J", None) == "J"
    assert unit_of("secant_stiffness_50_N_per_m", None) == "N/m"
    assert unit_of("bond.radius", None) == "m"
    assert format_value(0.000366, unit_of("small:crushing_displacement_m", None), 3) == "0.366 mm"


def test_targets_each_reachable_alone_but_not_together_are_called_a_conflict():
    """Two responses moved alike by one factor, with targets on either side: each is inside the
    box's range, no point meets both, and the box is not to blame."""
    box = Box({"a": (1.0, 10.0), "b": (1.0, 10.0)})
    U = lhs(2, 16, 3)
    V = 2.0 * U - 1.0
    Y = np.exp(np.column_stack([1.0 + 0.8 * V[:, 0] + 0.05 * V[:, 1], 2.0 + 0.8 * V[:, 0] - 0.05 * V[:, 1]]))
    t = {"y1": float(np.exp(1.0 + 0.5)), "y2": float(np.exp(2.0 - 0.5))}  # v_a = +0.6 and -0.6
    d = diagnose_reach(box, box.decode(U), Y, t, tolerance=0.01)
    assert not d.reachable_in_model and d.model_error > 0.1
    assert d.line.startswith("The targets cannot all be met at once inside the box") and "disagree" in d.line
    far = diagnose_reach(box, box.decode(U), Y, {"y1": float(np.exp(1.0 + 3.0)), "y2": t["y2"]}, tolerance=0.01)
    assert "y1 cannot be reached inside the box" in far.line  # alone out of the box's range: as before

"""Steepest descent of the eq.-7 error: the paper's directions (Table 4) and range (Table 5)."""

import numpy as np
import pandas as pd
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from bondcal.core.errors import ConfigError
from bondcal.doe import designs as D
from bondcal.doe.anova import code_factors, screening_anova
from bondcal.doe.ascent import choose_range, steepest_ascent_path
from bondcal.doe.objective import weighted_relative_error

from paths import PAPER_TABLES

# The paper's tables, as CSV in tests/data/paper.
TABLES = PAPER_TABLES

T2 = str(TABLES / "table2_plackett_burman.csv")
T4 = str(TABLES / "table4_steepest_ascent.csv")
T5 = str(TABLES / "table5_factorial_levels.csv")
TARGETS = {"Y1": 0.450, "Y2": 58.668}
PAPER_BASE = {"X1": 8.0e9, "X2": 1.6e10, "X4": 1.0e6, "X5": 0.18}  # Table 4, step 1
PAPER_STEP = {"X1": 0.8e9, "X2": -0.16e10, "X4": 0.1e6, "X5": 0.01}


@pytest.fixture(scope="module")
def screening():
    t2 = pd.read_csv(T2)
    _, facs = code_factors(t2, ["X1", "X2", "X3", "X4", "X5"])
    return {r: screening_anova(t2, r, factors=facs) for r in ("Y1", "Y2")}, facs


def test_paper_directions_and_held_factor(screening):
    S, facs = screening
    plan = steepest_ascent_path(S, facs, TARGETS, base=PAPER_BASE)
    assert plan.moving == ["X1", "X2", "X4", "X5"]  # significant for Y1 or Y2
    assert plan.held == {"X3": pytest.approx(5e5)}  # insignificant for both: centre
    signs = np.sign(plan.direction)
    assert signs.to_dict() == {"X1": 1, "X2": -1, "X4": 1, "X5": 1}  # Table 4's directions
    steps = plan.steps
    assert steps.loc[0, list(PAPER_BASE)].to_dict() == pytest.approx(PAPER_BASE)
    for m in plan.moving:  # monotone along the path in the direction's sign
        assert np.all(np.sign(np.diff(steps[m])) == signs[m])


def test_paper_path_as_given_reproduces_table4(screening):
    S, facs = screening
    plan = steepest_ascent_path(S, facs, TARGETS, base=PAPER_BASE, step_size=PAPER_STEP)
    t4 = pd.read_csv(T4)
    for m in PAPER_BASE:
        assert np.allclose(plan.steps[m], t4[m], rtol=1e-12)
    pts = plan.points()
    assert len(pts) == 5 and all(p["X3"] == pytest.approx(5e5) for p in pts)


def test_paper_range_table5(screening):
    """Table 4's results: best step 3; the 4 steps 1..4 bracket both targets -> Table 5."""
    S, facs = screening
    plan = steepest_ascent_path(S, facs, TARGETS, base=PAPER_BASE, step_size=PAPER_STEP)
    res = choose_range(plan, pd.read_csv(T4))
    assert res.best_step == 3 and res.window == (1, 4)
    t5 = pd.read_csv(T5).set_index("factor")
    for m in PAPER_BASE:
        assert np.allclose(res.levels[m], t5.loc[m].to_numpy(), rtol=1e-9)
        assert res.range[m] == pytest.approx((t5.loc[m].min(), t5.loc[m].max()))
    assert np.allclose(res.table["error"], weighted_relative_error(pd.read_csv(T4)[["Y1", "Y2"]], [0.45, 58.668]))
    f = res.factors()
    assert D.full_factorial(f, levels=res.levels).n_runs == 256


def test_montgomery_proportional_steps(screening):
    S, facs = screening
    plan = steepest_ascent_path(S, facs, TARGETS, base=PAPER_BASE)
    sc = plan.step_coded
    ref = sc.abs().idxmax()
    assert abs(sc[ref]) == pytest.approx(1.0)  # a unit coded step for the largest |g|
    assert np.allclose(sc / sc[ref] * np.sign(sc[ref]), plan.direction)
    plan2 = steepest_ascent_path(S, facs, TARGETS, base=PAPER_BASE, step_factor="X1", step_size=0.8e9)
    assert plan2.steps["X1"].diff().iloc[1] == pytest.approx(0.8e9)


@settings(max_examples=20, deadline=None)
@given(st.floats(0.2, 0.7), st.floats(30.0, 90.0))
def test_first_step_lowers_predicted_error(screening, t1, t2):
    """A small step along the direction lowers the models' eq.-7 error (it is its gradient),
    unless a response passes its target within the step (a kink of eq. 7)."""
    S, facs = screening
    plan = steepest_ascent_path(S, facs, {"Y1": t1, "Y2": t2}, step_size=1e-3 * 0.04,
                                step_factor="X5")
    st_ = plan.steps
    for r, t in (("Y1", t1), ("Y2", t2)):
        assume(np.sign(st_[f"{r}_pred"][0] - t) == np.sign(st_[f"{r}_pred"][1] - t))
    e = st_["error_pred"].to_numpy()
    assert e[1] < e[0]


def test_single_response_is_montgomery(screening):
    S, facs = screening
    plan = steepest_ascent_path({"Y1": S["Y1"]}, facs, {"Y1": 10.0})  # far above: ascend
    b = S["Y1"].coefficients[plan.moving]
    assert np.allclose(plan.direction, b / b.abs().max())


def test_bad_input(screening):
    S, facs = screening
    with pytest.raises(ConfigError, match="non-zero"):
        steepest_ascent_path(S, facs, {"Y1": 0.0, "Y2": 58.668})
    with pytest.raises(ConfigError, match="No target"):
        steepest_ascent_path(S, facs, {"Y1": 0.45})
    plan = steepest_ascent_path(S, facs, TARGETS, base=PAPER_BASE, step_size=PAPER_STEP)
    with pytest.raises(ConfigError, match="missing"):
        choose_range(plan, pd.read_csv(T4).drop(columns="Y2"))


def test_weights_and_hold(screening):
    S, facs = screening
    only_y1 = steepest_ascent_path(S, facs, TARGETS, weights={"Y1": 1.0, "Y2": 0.0}, base=PAPER_BASE)
    alone = steepest_ascent_path({"Y1": S["Y1"]}, facs, {"Y1": 0.45}, base=PAPER_BASE,
                                 move=only_y1.moving)
    assert np.allclose(only_y1.direction, alone.direction)
    low = steepest_ascent_path(S, facs, TARGETS, hold="low")
    assert low.held == {"X3": pytest.approx(4e5)}
    with pytest.raises(ConfigError, match="Y3"):
        steepest_ascent_path(S, facs, TARGETS, weights={"Y1": 1, "Y3": 1})


@pytest.mark.parametrize("x5,match", [(float("inf"), r"base\[X5\]"), (float("nan"), r"base\[X5\]"),
                                      (-5.0, "must be > 0"), (0.0, "must be > 0")])
def test_base_outside_what_a_positive_factor_can_be_is_refused(screening, x5, match):
    S, facs = screening
    with pytest.raises(ConfigError, match=match):  # it gave a path of inf predictions
        steepest_ascent_path(S, facs, TARGETS, base={**PAPER_BASE, "X5": x5})

"""Paper eq. 7: weighted relative error."""

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bondcal.core.errors import ConfigError
from bondcal.doe.objective import eq7, normalise_weights, relative_error, weighted_relative_error

from paths import PAPER_TABLES

# The paper's tables, as CSV in tests/data/paper.
TABLES = PAPER_TABLES

TARGETS = [0.450, 58.668]


def test_table6_relative_errors():
    """Table 6 prints y1, y2 in percent and 'y' as their sum (= 2 x eq. 7 with w = 0.5)."""
    t6 = pd.read_csv(str(TABLES / "table6_verification.csv"))
    Y = t6[["Y1", "Y2"]].to_numpy()
    rel = relative_error(Y, np.array(TARGETS)) * 100
    assert np.allclose(rel[:, 0], t6["y1_pct"], atol=0.002)
    assert np.allclose(rel[:, 1], t6["y2_pct"], atol=0.002)
    y = weighted_relative_error(Y, TARGETS) * 100
    assert np.allclose(2 * y, t6["y_pct"], atol=0.003)


@given(
    st.lists(st.floats(-1e6, 1e6), min_size=2, max_size=2),
    st.floats(0.01, 100),
)
def test_zero_at_target_and_weights_normalised(y, scale):
    t = [v if abs(v) > 1e-3 else 1.0 for v in y]
    assert weighted_relative_error(t, t)[0] == 0.0
    Y = [[t[0] * 1.1, t[1]]]
    a = weighted_relative_error(Y, t, [1, 1])
    b = weighted_relative_error(Y, t, [scale, scale])
    assert np.allclose(a, b) and np.allclose(a, 0.05)


def test_zero_target_refused():
    with pytest.raises(ConfigError, match="non-zero"):
        weighted_relative_error([[1.0, 2.0]], [0.0, 1.0])
    with pytest.raises(ConfigError, match="2 weights"):
        weighted_relative_error([[1.0, 2.0]], [1.0, 1.0], [1.0])


@given(st.lists(st.floats(0, 1.7976931348623157e308), min_size=2, max_size=2).filter(lambda w: max(w) > 0))
def test_any_finite_weights_normalise_without_overflow(w):
    # [1e308, 1e308] summed to inf: every weight 0, and "weighted relative error 0 %" for a run 33 % off
    from bondcal.doe.objective import normalise_weights

    n = normalise_weights(w, 2)
    assert np.all(np.isfinite(n)) and np.isclose(n.sum(), 1.0) and np.all(n >= 0)
    assert n[np.argmax(w)] >= 0.5
    err = weighted_relative_error([[0.6e-3, 58.668]], [0.45e-3, 58.668], w)[0]
    assert np.isclose(err, n[0] * (0.6 - 0.45) / 0.45)


def test_huge_equal_weights_are_equal_weights():
    assert weighted_relative_error([[0.6, 1.0]], [0.45, 1.0], [1e308, 1e308])[0] == pytest.approx(1 / 6)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(1e-6, 1e6), min_size=2, max_size=5))
def test_weights_are_normalised_once(raw):
    # the config normalises [inverse] weights; every later call must leave them as they are
    w = normalise_weights(raw, len(raw))
    assert np.array_equal(normalise_weights(w, len(w)), w)


def test_bare_eq7_takes_any_leading_shape():
    rng = np.random.default_rng(1)
    Y = rng.uniform(0.5, 2.0, (4, 3, 2))
    t, w = np.array([1.0, 2.0]), np.array([0.3, 0.7])
    direct = eq7(Y, t, w)
    assert direct.shape == (4, 3)
    for i in range(4):
        assert np.array_equal(direct[i], weighted_relative_error(Y[i], t, w))

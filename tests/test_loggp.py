"""The shared pieces of inference: the geometric coding (bondcal.doe.coding) both the design's
coded units and the GP's unit cube use, and LogResponseGP's estimator contract."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from bondcal.doe.coding import geometric_coded, geometric_natural
from bondcal.inference.loggp import Box, LogResponseGP, lhs


@pytest.mark.parametrize("centred, ends", [(True, (-1.0, 1.0)), (False, (0.0, 1.0))])
def test_geometric_coding_ends_middle_and_inverse(centred, ends):
    lo, hi = 1e5, 3e7
    c = geometric_coded(np.array([lo, np.sqrt(lo * hi), hi]), lo, hi, centred=centred)
    assert c == pytest.approx([ends[0], 0.5 * (ends[0] + ends[1]), ends[1]], abs=1e-12)
    x = np.geomspace(1e3, 1e9, 13)
    assert geometric_natural(geometric_coded(x, lo, hi, centred=centred), lo, hi, centred=centred) \
        == pytest.approx(x, rel=1e-12)


def test_box_codes_positive_factors_geometrically():
    box = Box({"a": (1.0, 100.0), "b": (-1.0, 1.0)})
    U = box.encode([[10.0, 0.0]])
    assert U[0] == pytest.approx([0.5, 0.5])
    lo, hi = np.array([1.0]), np.array([100.0])
    assert U[0, 0] == geometric_coded(np.array([10.0]), lo, hi, centred=False)[0]


def test_log_response_gp_follows_the_estimator_contract():
    gp = LogResponseGP(restarts=0, seed=3)
    assert gp.get_params() == {"restarts": 0, "seed": 3, "nugget_bounds": (1e-8, 1e-1)}
    assert clone(gp).get_params() == gp.get_params()
    with pytest.raises(NotFittedError):
        gp.predict(np.zeros((1, 2)))
    U = lhs(2, 8, 0)
    Y = np.exp(np.column_stack([U @ [1.0, 0.5], U @ [-0.3, 0.2]]))
    assert gp.fit(U, Y) is gp and len(gp.models_) == 2
    mu, var = gp.predict(U[:3])
    assert mu.shape == var.shape == (3, 2)
    assert not hasattr(clone(gp), "models_")

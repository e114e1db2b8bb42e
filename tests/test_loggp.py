"""The shared pieces of inference: the geometric coding (bondcal.doe.coding) both the design's
coded units and the GP's unit cube use."""

from __future__ import annotations

import numpy as np
import pytest

from bondcal.doe.coding import geometric_coded, geometric_natural
from bondcal.inference.loggp import Box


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

